"""The compiled part of :mod:`latsim.plant.ft_sensor`: the noise and drift of a block of
output periods and the conditioning of internal samples (numba, cached on disk).

Each function is the numpy code it replaced, operation for operation and element by
element, so every sample is bit-identical to it (tests/plant/test_ft_kernel.py runs both on
random load paths; ``scripts/reference_traces.py`` on whole rollouts): the same expressions
in the same order, no ``fastmath`` (numba then neither reassociates nor contracts into fused
multiply-adds), ``np.rint`` as numpy's (round half to even), a cumulative sum that is
sequential like numpy's ``add.accumulate``. The filter's weighted sum over a period is not
here: numpy's ``matmul`` calls BLAS, whose summation order (blocked, fused multiply-adds)
no plain loop reproduces, so :class:`~latsim.plant.ft_sensor.FTSensorModel` keeps that one
call in numpy.

The random numbers are drawn by the caller from its numpy Generator; the kernels check
nothing (the model validates every input before it gets here).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

Floats = npt.NDArray[np.float64]


@njit(cache=True)
def draw(
    z: Floats,
    m: int,
    step_scale: Floats,
    drift: Floats,
    noise_std: Floats,
    noise: Floats,
    drift_out: Floats,
) -> None:  # pragma: no cover - compiled
    """Noise and drift of ``P = len(z)`` periods of *m* internal samples.

    :param z: ``(P, 6 m + 6)`` standard normals: per period the 6 m noise numbers (sample
        by sample, axis by axis), then the 6 drift steps.
    :param step_scale: per axis, the drift step's std over a period.
    :param drift: per axis, the drift at the end of the previous period; updated in place
        to the drift at the end of the last one.
    :param noise_std: per axis, the white noise's std.
    :param noise: ``(P m, 6)`` out: the white noise per internal sample.
    :param drift_out: ``(P m, 6)`` out: the drift per internal sample, linear within a
        period from its start to its end.
    """
    periods = z.shape[0]
    for a in range(6):
        end = drift[a]
        for p in range(periods):
            step = z[p, 6 * m + a] * step_scale[a]
            # numpy: the steps (the first plus the previous drift), cumulated one period
            # after the other (add.accumulate is sequential; a + b is b + a in IEEE 754)
            end = end + step
            # numpy: frac * step + (end - step), with frac = (j + 1) / m
            base = end - step
            for j in range(m):
                frac = (j + 1) / m
                drift_out[p * m + j, a] = frac * step + base
                noise[p * m + j, a] = z[p, 6 * j + a] * noise_std[a]
        drift[a] = end


@njit(cache=True)
def condition(
    knot_t: Floats,
    knot_w: Floats,
    start: int,
    periods: int,
    m: int,
    fs: float,
    noise: Floats,
    drift: Floats,
    offset: int,
    bias: Floats,
    resolution: Floats,
    limit: Floats,
    raw: Floats,
    saturated: npt.NDArray[np.bool_],
) -> int:  # pragma: no cover - compiled
    """The internal samples of ticks ``start + 1 .. start + periods m``, conditioned.

    Per sample: the load interpolated linearly between the knots (``knot_t`` the times,
    ``knot_w`` their loads, 6 per knot one after the other) + bias + drift + noise (rows
    from *offset* on), quantised to *resolution*, clipped at *limit*. Writes the samples to
    ``raw[:periods m]`` and per period whether any was clipped to ``saturated[:periods]``;
    returns how many periods were.
    """
    n = periods * m
    k = knot_t.shape[0]
    clamped = (start + 1) / fs <= knot_t[0] or (start + n) / fs > knot_t[k - 1]
    i = 0
    s = 0
    w = 0.0
    count = 0
    for p in range(periods):
        over = False
        for j in range(m):
            r = p * m + j
            t = (start + 1 + r) / fs
            if k > 1:
                # numpy: searchsorted(knot_t[1:], t, side="left"); t does not decrease
                while i < k - 1 and knot_t[i + 1] < t:
                    i += 1
                s = i
                if clamped and s > k - 2:
                    s = k - 2
                t0 = knot_t[s]
                span = knot_t[s + 1] - t0
                w = t - t0
                if clamped:
                    w = w / (span if span > 0.0 else 1.0)
                    if w > 1.0:
                        w = 1.0
                    if span <= 0.0:
                        w = 1.0
                else:
                    w = w / span
            for a in range(6):
                if k > 1:
                    lo = knot_w[6 * s + a]
                    x = lo + (knot_w[6 * s + 6 + a] - lo) * w
                else:
                    x = knot_w[a]
                x = x + bias[a]
                x = x + drift[offset + r, a]
                x = x + noise[offset + r, a]
                x = np.rint(x / resolution[a]) * resolution[a]
                if abs(x) > limit[a]:
                    over = True
                raw[r, a] = x
        saturated[p] = over
        if over:
            count += 1
    if count:
        # numpy clipped every sample of the call once any was over: min, then max
        for r in range(n):
            for a in range(6):
                x = raw[r, a]
                lim = limit[a]
                if x > lim:
                    x = lim
                if x < -lim:
                    x = -lim
                raw[r, a] = x
    return count
