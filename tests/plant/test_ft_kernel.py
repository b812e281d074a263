"""The compiled F/T sensor kernels against the numpy model they replaced (issue 14): every
output sample (time, wrench, saturation flag) the same, bit for bit, on random load paths
that saturate, repeat update times (steps), start off the output grid, and are read at
random times; and the plant's internal update path against the checked one."""

from __future__ import annotations

import math
import random

import ft_reference as reference
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from latsim.errors import DataError
from latsim.plant.ft_sensor import FTSample, FTSensorModel, FTSensorParams

R_TOOL = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0))
R_TILTED = np.array(
    [[0.36, -0.48, 0.8], [0.8, 0.6, 0.0], [-0.48, 0.64, 0.6]]
)  # a rotation (orthonormal rows)


def _params(rng: random.Random) -> FTSensorParams:
    internal, output = rng.choice(((3000.0, 60.0), (3000.0, 100.0), (1200.0, 60.0)))
    # a step this fine keeps the last bits the quantisation would otherwise round away
    resolution = (
        (1e-16,) * 6 if rng.random() < 0.5 else (0.0625, 0.0625, 0.125, 0.00375, 0.00375, 0.00375)
    )
    return FTSensorParams(
        resolution=resolution,
        payload_mass_kg=rng.uniform(1.0, 20.0),
        payload_com_m=(rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(0, 0.2)),
        noise_std=tuple(rng.choice((0.0, rng.uniform(0.0, 0.5))) for _ in range(6)),
        drift_std_per_sqrt_s=tuple(rng.uniform(0.0, 0.5) for _ in range(6)),
        filter_cutoff_hz=rng.choice((18.0, 35.0, 152.0)),
        internal_rate_hz=internal,
        output_rate_hz=output,
    )


def _samples(samples: list[FTSample]) -> list[tuple[float, tuple[float, ...], bool]]:
    return [(s.t_capture, s.wrench, s.saturated) for s in samples]


def _run(seed: int, updates: int) -> None:
    """One random path on both models: updates (sometimes two at one time), reads of both
    kinds at random moments; every answer compared exactly."""
    rng = random.Random(seed)
    params = _params(rng)
    new = FTSensorModel(params, np.random.default_rng(seed))
    old = reference.FTSensorModel(params, np.random.default_rng(seed))
    assert new.bias.tolist() == old.bias.tolist()
    t = rng.uniform(0.0, 0.2)
    amplitude = rng.choice((10.0, 400.0, 2000.0))  # the larger ones saturate Fx / Fz
    rotation = R_TOOL if rng.random() < 0.5 else R_TILTED
    recorded = -math.inf
    for k in range(updates):
        wrench = [amplitude * math.sin(0.7 * t + a) + rng.gauss(0.0, 1.0) for a in range(6)]
        accel = (rng.gauss(0.0, 1.0), rng.gauss(0.0, 1.0), rng.gauss(0.0, 3.0))
        assert new.update(t, wrench, rotation, accel) == old.update(t, wrench, rotation, accel)
        roll = rng.random()
        if roll < 0.05:
            query = rng.uniform(new.samples_after(-math.inf)[0].t_capture, t)
            assert new.output_at(query) == old.output_at(query)
        elif roll < 0.15:
            got = new.samples_after(recorded)
            assert _samples(got) == _samples(old.samples_after(recorded))
            recorded = got[-1].t_capture if got else recorded
        elif roll < 0.17:
            after = rng.uniform(-0.1, t)
            assert _samples(new.samples_after(after)) == _samples(old.samples_after(after))
        if rng.random() > 0.05 or k == 0:  # else a second update at the same time: a step
            t += rng.choice((0.004, 0.004, 0.004, rng.uniform(0.0, 0.05), rng.uniform(0.5, 2.5)))
    assert _samples(new.samples_after(-math.inf)) == _samples(old.samples_after(-math.inf))


@pytest.mark.parametrize("seed", range(12))
def test_every_sample_is_the_numpy_models(seed: int) -> None:
    _run(seed, 1500)


@settings(max_examples=30)
@given(st.integers(0, 2**32 - 1))
def test_every_sample_is_the_numpy_models_on_short_paths(seed: int) -> None:
    _run(seed, 120)


def test_the_internal_update_path_is_the_checked_one() -> None:
    """:meth:`FTSensorModel.update_trusted` (the plant's per-cycle path: tuples of floats,
    rotation as rows) gives the same load and samples as :meth:`FTSensorModel.update`."""
    rng = random.Random(3)
    params = _params(rng)
    checked = FTSensorModel(params, np.random.default_rng(1))
    trusted = FTSensorModel(params, np.random.default_rng(1))
    for k in range(2000):
        t = k * 0.004
        wrench = tuple(400.0 * math.sin(0.3 * t + a) + rng.gauss(0.0, 1.0) for a in range(6))
        accel = (rng.gauss(0.0, 1.0), rng.gauss(0.0, 1.0), rng.gauss(0.0, 3.0))
        load = checked.update(t, wrench, R_TOOL, accel)
        assert trusted.update_trusted(t, wrench, R_TOOL, accel) == load
    assert _samples(trusted.samples_after(-math.inf)) == _samples(checked.samples_after(-math.inf))


def test_the_internal_update_path_raises_what_the_checked_one_raises() -> None:
    model = FTSensorModel(_params(random.Random(0)), np.random.default_rng(0))
    model.update_trusted(0.0, (0.0,) * 6, R_TOOL, (0.0, 0.0, 0.0))
    with pytest.raises(DataError, match="contact wrench must be finite"):
        model.update_trusted(0.004, (0.0, math.nan, 0.0, 0.0, 0.0, 0.0), R_TOOL, (0.0,) * 3)
    with pytest.raises(DataError, match="payload acceleration must be finite"):
        model.update_trusted(0.004, (0.0,) * 6, R_TOOL, (0.0, 0.0, math.inf))
    assert model.last_update_time == 0.0  # nothing was added
