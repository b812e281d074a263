"""The F/T sensor model: load, bias, noise, quantisation, clipping, IIR filter, 60 Hz hold."""

from __future__ import annotations

import bisect
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from latsim.errors import ConfigError, DataError, LatsimError, TimeWentBackwards
from latsim.geometry.gravity import compensate_gravity, gravity_wrench_in_sensor
from latsim.geometry.se3 import se3_from_rp
from latsim.geometry.so3 import so3_exp
from latsim.plant.ft_sensor import FTSample, FTSensorModel, FTSensorParams

MASS = 10.0
COM = (0.01, -0.02, 0.15)
R_TILTED = so3_exp(np.array([0.3, -0.5, 1.1]))
T_TILTED = se3_from_rp(R_TILTED, np.array([1.2, 0.3, 0.8]))
ZERO3 = (0.0, 0.0, 0.0)
ZERO6 = (0.0,) * 6


def params(**changes: object) -> FTSensorParams:
    base: dict[str, object] = {"payload_mass_kg": MASS, "payload_com_m": COM}
    base.update(changes)
    return FTSensorParams(**base)  # type: ignore[arg-type]


def quiet_params(**changes: object) -> FTSensorParams:
    """No noise, bias or drift, and a negligible quantisation step."""
    return params(
        noise_std=ZERO6,
        bias_std=ZERO6,
        drift_std_per_sqrt_s=ZERO6,
        resolution=(1e-9,) * 6,
        **changes,
    )


def run_constant(
    model: FTSensorModel, contact: tuple[float, ...], R: np.ndarray, seconds: float
) -> list[FTSample]:
    """Update every 4 ms (12 ticks) for *seconds* and return every output sample."""
    for k in range(round(seconds * 250) + 1):
        model.update(k * 12 / 3000, contact, R, ZERO3)
    return model.samples_after(-math.inf)


def compensated(samples: list[FTSample], T_wf: np.ndarray) -> np.ndarray:
    return np.array([compensate_gravity(s.wrench, MASS, COM, T_wf) for s in samples])


def test_payload_load_matches_the_geometry_gravity_wrench() -> None:
    model = FTSensorModel(params(), np.random.default_rng(0))
    load = model.true_load(ZERO6, R_TILTED, ZERO3)
    expected = gravity_wrench_in_sensor(MASS, COM, T_TILTED)
    np.testing.assert_allclose(load, expected, atol=1e-12)


def test_inertial_term_is_minus_mass_times_acceleration_in_sensor_frame() -> None:
    model = FTSensorModel(params(), np.random.default_rng(0))
    accel = np.array([1.5, -2.0, 0.5])
    still = np.array(model.true_load(ZERO6, R_TILTED, ZERO3))
    moving = np.array(model.true_load(ZERO6, R_TILTED, accel))
    f = -MASS * R_TILTED.T @ accel
    np.testing.assert_allclose(moving - still, np.concatenate((f, np.cross(COM, f))), atol=1e-12)


def test_at_rest_the_compensated_output_is_bias_plus_noise() -> None:
    model = FTSensorModel(params(), np.random.default_rng(7))
    samples = run_constant(model, ZERO6, R_TILTED, 3.0)
    ext = compensated(samples, T_TILTED)
    bias = model.bias
    assert np.linalg.norm(bias[:3]) > 0.1  # a real offset was drawn
    np.testing.assert_allclose(ext.mean(axis=0)[:3], bias[:3], atol=0.1)
    np.testing.assert_allclose(ext.mean(axis=0)[3:], bias[3:], atol=0.005)
    assert np.all(ext.std(axis=0)[:3] < 0.05)
    assert np.all(np.linalg.norm(ext[:, :3] - bias[:3], axis=1) < 0.3)
    # Before compensation the payload's ~98 N weight is in the reading.
    raw = np.array([s.wrench for s in samples])
    assert np.linalg.norm(raw[:, :3].mean(axis=0)) == pytest.approx(MASS * 9.81, abs=2.0)


def test_a_constant_contact_wrench_is_reproduced_after_the_filter_settles() -> None:
    contact = (12.0, -7.0, 60.0, 0.5, -0.3, 0.1)
    model = FTSensorModel(params(), np.random.default_rng(3))
    samples = run_constant(model, contact, R_TILTED, 1.0)
    settled = [s for s in samples if s.t_capture >= 0.2]
    ext = compensated(settled, T_TILTED) - model.bias
    # Noise after the filter is ~0.01 N, quantisation 0.125 N before it, drift ~0.02 N/s^0.5.
    np.testing.assert_allclose(ext[:, :3], np.broadcast_to(contact[:3], (len(ext), 3)), atol=0.1)
    np.testing.assert_allclose(ext[:, 3:], np.broadcast_to(contact[3:], (len(ext), 3)), atol=0.01)


def test_output_is_held_and_changes_only_at_multiples_of_one_sixtieth() -> None:
    model = FTSensorModel(params(), np.random.default_rng(1))
    for j in range(0, 1201, 12):  # 4 ms updates, 0.4 s
        model.update(j / 3000, (0.0, 0.0, 20.0 * j / 1200, 0.0, 0.0, 0.0), np.eye(3), ZERO3)
    previous = None
    for j in range(1201):  # every internal tick
        sample = model.output_at(j / 3000)
        assert sample.t_capture * 3000 == pytest.approx((j // 50) * 50, abs=1e-9)
        if previous is not None:
            if j % 50 == 0:
                assert sample.t_capture > previous.t_capture
                assert sample.wrench != previous.wrench  # the ramp moved it
            else:
                assert sample == previous
        previous = sample


def test_step_response_has_the_filter_time_constant() -> None:
    p = quiet_params()
    model = FTSensorModel(p, np.random.default_rng(0))
    step = (100.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for j in range(1500, 3001, 12):  # start at 0.5 s: no batch ends at the step
        model.update(j / 3000, ZERO6, np.eye(3), ZERO3)
    model.update(1.0, step, np.eye(3), ZERO3)  # a step at an output tick: 0 at, 100 after
    for j in range(3012, 3601, 12):
        model.update(j / 3000, step, np.eye(3), ZERO3)
    before = model.output_at(1.0).wrench[0]
    assert before == pytest.approx(0.0, abs=1e-6)
    tau = p.filter_time_constant_s
    assert tau == pytest.approx(1.0 / (2 * math.pi * 18.0))
    for k in range(1, 13):
        y = model.output_at(1.0 + k / 60).wrench[0]
        assert y == pytest.approx(100.0 * (1.0 - math.exp(-k / 60 / tau)), abs=1e-4)


def test_same_seed_gives_identical_output_and_another_seed_differs() -> None:
    def run(seed: int) -> list[tuple[float, ...]]:
        model = FTSensorModel(params(), np.random.default_rng(seed))
        return [s.wrench for s in run_constant(model, (1.0, 2.0, 3.0, 0.0, 0.0, 0.0), R_TILTED, 1)]

    assert run(5) == run(5)
    assert run(5) != run(6)


def test_extra_updates_on_the_same_line_and_reads_change_nothing() -> None:
    def load(t: float) -> tuple[float, ...]:
        return (3.0 * t, -2.0 * t, 40.0 * t, 0.1 * t, 0.0, -0.05 * t)

    plain = FTSensorModel(params(), np.random.default_rng(11))
    busy = FTSensorModel(params(), np.random.default_rng(11))
    extra = np.random.default_rng(99)
    for k in range(300):
        t0, t1 = k * 0.004, (k + 1) * 0.004
        plain.update(t0, load(t0), R_TILTED, ZERO3)
        busy.update(t0, load(t0), R_TILTED, ZERO3)
        for t in np.sort(extra.uniform(t0, t1, size=extra.integers(0, 3))):
            busy.update(float(t), load(float(t)), R_TILTED, ZERO3)
            busy.output_at(float(t))
    a = np.array([s.wrench for s in plain.samples_after(-math.inf)])
    b = np.array([s.wrench for s in busy.samples_after(-math.inf)])
    assert a.shape == b.shape == (72, 6)
    np.testing.assert_allclose(a, b, rtol=0.0, atol=1e-9)


def test_samples_after_returns_only_newer_samples() -> None:
    model = FTSensorModel(params(), np.random.default_rng(2))
    run_constant(model, ZERO6, np.eye(3), 0.5)
    newer = model.samples_after(0.25)
    assert [round(s.t_capture * 60) for s in newer] == list(range(16, 31))


def test_saturation_clips_at_the_range_and_is_flagged() -> None:
    model = FTSensorModel(params(), np.random.default_rng(4))
    samples = run_constant(model, (500.0, 0.0, 0.0, 0.0, 0.0, 0.0), np.eye(3), 0.5)
    late = samples[-1]
    assert late.saturated
    assert late.wrench[0] == pytest.approx(330.0, abs=1e-9)
    quiet = run_constant(FTSensorModel(params(), np.random.default_rng(4)), ZERO6, np.eye(3), 0.5)
    assert not any(s.saturated for s in quiet)


def test_noise_at_the_35_hz_setting_matches_the_measured_0_013_newton() -> None:
    p = params(filter_cutoff_hz=35.0, drift_std_per_sqrt_s=ZERO6, bias_std=ZERO6)
    samples = run_constant(FTSensorModel(p, np.random.default_rng(8)), ZERO6, np.eye(3), 10.0)
    fz = np.array([s.wrench[2] for s in samples])
    assert fz.std() == pytest.approx(0.013, rel=0.15)


def test_time_going_backwards_is_an_error() -> None:
    model = FTSensorModel(params(), np.random.default_rng(0))
    model.update(0.1, ZERO6, np.eye(3), ZERO3)
    with pytest.raises(TimeWentBackwards, match="before the previous update"):
        model.update(0.05, ZERO6, np.eye(3), ZERO3)


def test_reading_before_or_beyond_the_updates_is_an_error() -> None:
    model = FTSensorModel(params(), np.random.default_rng(0))
    with pytest.raises(LatsimError, match="call update"):
        model.output_at(0.0)
    model.update(0.1, ZERO6, np.eye(3), ZERO3)
    with pytest.raises(LatsimError, match="updated only up to"):
        model.output_at(0.2)
    with pytest.raises(LatsimError, match="before the first sample"):
        model.output_at(0.05)


def test_bad_inputs_are_rejected() -> None:
    model = FTSensorModel(params(), np.random.default_rng(0))
    with pytest.raises(DataError, match="6 entries"):
        model.update(0.0, (1.0, 2.0), np.eye(3), ZERO3)
    with pytest.raises(DataError, match="finite"):
        model.update(0.0, (math.nan,) * 6, np.eye(3), ZERO3)
    with pytest.raises(DataError, match=r"shape \(3, 3\)"):
        model.update(0.0, ZERO6, np.eye(2), ZERO3)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"payload_mass_kg": -1.0}, "payload_mass_kg"),
        ({"payload_com_m": (0.0, 0.0)}, "payload_com_m"),
        ({"resolution": (0.0,) * 6}, r"resolution\[Fx\]"),
        ({"noise_std": (0.1,) * 5}, "6 entries"),
        ({"output_rate_hz": 70.0}, "whole number"),
        ({"filter_cutoff_hz": 2000.0}, "Nyquist"),
        ({"filter_cutoff_hz": -1.0}, "filter_cutoff_hz"),
    ],
)
def test_bad_parameters_raise_config_error(changes: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        params(**changes)


def reference_outputs(
    p: FTSensorParams, seed: int, knots: list[tuple[float, list[float]]]
) -> list[tuple[float, tuple[float, ...], bool]]:
    """The model written out one internal sample at a time, as the module docstring says.

    :param knots: ``(t, true load)`` of every update. Returns the first sample and every
        output period ending at or before the last update.
    """
    fs, spo = p.internal_rate_hz, p.samples_per_output
    a = p.filter_coefficient
    rng = np.random.default_rng(seed)
    bias = (rng.standard_normal(6) * np.array(p.bias_std)).tolist()
    times = [t for t, _ in knots]

    def load_at(tau: float) -> list[float]:
        i1 = min(max(bisect.bisect_left(times, tau), 1), len(times) - 1)
        (t0, w0), (t1, w1) = knots[i1 - 1], knots[i1]
        w = 1.0 if t1 - t0 <= 0.0 else min((tau - t0) / (t1 - t0), 1.0)
        return [v0 + w * (v1 - v0) for v0, v1 in zip(w0, w1, strict=True)]

    tick = math.floor(knots[0][0] * fs + 1e-6)
    last_tick = math.floor(knots[-1][0] * fs + 1e-6)
    y = [v + b for v, b in zip(knots[0][1], bias, strict=True)]
    out = [((tick - tick % spo) / fs, tuple(y), False)]
    drift = [0.0] * 6
    while (tick // spo + 1) * spo <= last_tick:
        end_tick = (tick // spo + 1) * spo
        m = end_tick - tick
        # One period: 6 noise numbers per internal sample, then 6 drift steps.
        z = rng.standard_normal(6 * m + 6).tolist()
        steps = [
            z[6 * m + ax] * (p.drift_std_per_sqrt_s[ax] * math.sqrt(m / fs)) for ax in range(6)
        ]
        ends = [d + s for d, s in zip(drift, steps, strict=True)]
        saturated = False
        for j in range(1, m + 1):
            load = load_at((tick + j) / fs)
            for ax in range(6):
                d = (ends[ax] - steps[ax]) + (j / m) * steps[ax]
                x = load[ax] + bias[ax] + d + z[6 * (j - 1) + ax] * p.noise_std[ax]
                q = round(x / p.resolution[ax]) * p.resolution[ax]
                if abs(q) > p.range_limit[ax]:
                    saturated = True
                    q = math.copysign(p.range_limit[ax], q)
                y[ax] = a * y[ax] + (1.0 - a) * q
        drift = ends
        tick = end_tick
        out.append((tick / fs, tuple(y), saturated))
    return out


def irregular_contacts(seconds: float) -> list[tuple[float, list[float]]]:
    """Contact wrenches at jittered ~4 ms updates from t = 0.0123 s (a partial first
    period): Fx ramps through the 330 N range and back, every axis moves, and Fz steps by
    15 N at t = 0.5 s (two updates at that time). Updates at 0.3 s and at the end are a
    hair before an output tick, so that tick lies after the last update when it is read;
    the one at the end is a step too."""
    rng = np.random.default_rng(42)

    def contact(t: float, stepped: bool) -> list[float]:
        s = t / seconds
        fz = 80.0 * s + (15.0 if stepped else 0.0)
        return [450.0 * math.sin(math.pi * s), -20.0 * s, fz, 1.5 * s, -0.8 * s, 0.3 * t]

    contacts = []
    t = 0.0123
    while t < seconds:
        contacts.append((t, contact(t, t > 0.5)))
        next_t = t + 0.004 * float(rng.uniform(0.3, 1.7))
        if t < 0.5 <= next_t:
            contacts += [(0.5, contact(0.5, False)), (0.5, contact(0.5, True))]
        if t < 0.3 - 1e-13 < next_t:
            contacts.append((0.3 - 1e-13, contact(0.3, False)))
        t = next_t
    end = seconds - 1e-13
    return [*contacts, (end, contact(end, True)), (end, [0.0, 0.0, 200.0, 0.0, 0.0, 0.0])]


def run_irregular(
    model: FTSensorModel, contacts: list[tuple[float, list[float]]], read_every: int
) -> list[FTSample]:
    """Update with every contact (R tilted, no acceleration); read after every
    *read_every*-th update (0: only at the end), but never between two updates at the same
    time (a tick within the tick tolerance after the first would count as reached); return
    every sample."""
    for k, (t, contact) in enumerate(contacts):
        model.update(t, contact, R_TILTED, ZERO3)
        at_a_step = k + 1 < len(contacts) and contacts[k + 1][0] == t
        if read_every and k % read_every == 0 and not at_a_step:
            model.samples_after(t - 0.05)
    return model.samples_after(-math.inf)


@pytest.mark.parametrize("read_every", [1, 7, 0])
def test_output_equals_a_sample_by_sample_reference(read_every: int) -> None:
    p = params()
    model = FTSensorModel(p, np.random.default_rng(21))
    contacts = irregular_contacts(1.4)  # read_every=0: 1.4 s unread, update-driven batches
    samples = run_irregular(model, contacts, read_every)
    loads = [(t, model.true_load(c, R_TILTED, ZERO3)) for t, c in contacts]
    expected = reference_outputs(p, 21, loads)
    assert [s.t_capture for s in samples] == [e[0] for e in expected]
    assert len(samples) == 85  # 0 to 1.4 s at 60 Hz
    assert [s.saturated for s in samples] == [e[2] for e in expected]
    assert 5 < sum(s.saturated for s in samples) < 80  # the check ran both ways
    np.testing.assert_allclose(
        [s.wrench for s in samples], [e[1] for e in expected], rtol=0.0, atol=1e-9
    )


def test_reads_and_block_size_do_not_change_the_output(monkeypatch: pytest.MonkeyPatch) -> None:
    contacts = irregular_contacts(1.4)

    def run(read_every: int) -> list[FTSample]:
        return run_irregular(
            FTSensorModel(params(), np.random.default_rng(5)), contacts, read_every
        )

    reference = run(0)
    assert run(1) == reference
    assert run(3) == reference
    monkeypatch.setattr(FTSensorModel, "BLOCK_PERIODS", 1)
    assert run(1) == reference
    monkeypatch.setattr(FTSensorModel, "BLOCK_PERIODS", 7)
    assert run(0) == reference


def test_fast_and_general_input_paths_give_the_same_load_and_errors() -> None:
    model = FTSensorModel(params(), np.random.default_rng(0))
    contact = (12.5, -3.0, 40.0, 0.25, -0.5, 0.125)
    accel = (0.5, -1.0, 2.0)
    from_tuples = model.true_load(contact, R_TILTED, accel)
    assert model.true_load(list(contact), R_TILTED.tolist(), list(accel)) == from_tuples
    assert model.true_load(np.array(contact), R_TILTED, np.array(accel)) == from_tuples
    as_numpy_scalars = tuple(np.float64(v) for v in contact)
    assert model.true_load(as_numpy_scalars, R_TILTED, accel) == from_tuples
    assert all(type(v) is float for v in from_tuples)
    with pytest.raises(DataError, match="payload acceleration must be finite"):
        model.true_load(contact, R_TILTED, (0.0, math.inf, 0.0))
    with pytest.raises(DataError, match="payload acceleration must have 3 entries"):
        model.true_load(contact, R_TILTED, [0.0, 0.0])
    with pytest.raises(DataError, match="R_wf must be finite"):
        model.true_load(contact, np.full((3, 3), math.nan), accel)
    with pytest.raises(DataError, match=r"shape \(3, 3\)"):
        model.true_load(contact, [[1.0, 0.0, 0.0]], accel)
    with pytest.raises(DataError, match="contact wrench must be finite"):
        model.true_load([0.0, 0.0, -math.inf, 0.0, 0.0, 0.0], R_TILTED, accel)


@st.composite
def update_schedules(draw: st.DrawFn) -> list[tuple[float, str, float]]:
    """Update times with what to read after each update: ``(t, read, x)``.

    Steps between updates: repeated times (a load step), a hair, the 4 ms cycle, an output
    period, gaps longer than the pending limit, and anything in between. Reads: ``"none"``,
    ``"record"`` (:meth:`samples_after` of the newest sample read so far, as the cell
    does), ``"after"`` (:meth:`samples_after` of ``t - x``) and ``"at"`` (:meth:`output_at`
    of ``t - x``).
    """
    t = draw(st.sampled_from([0.0, 0.0123, 1 / 60]) | st.floats(0.0, 0.1))
    steps = st.sampled_from([0.0, 1e-13, 0.004, 1 / 60, 1.5]) | st.floats(0.0, 0.03)
    reads = st.sampled_from(["none", "record", "after", "at"])
    schedule = []
    for _ in range(draw(st.integers(2, 80))):
        schedule.append((t, draw(reads), draw(st.sampled_from([0.0, 1e-9, 0.02, 1.0]))))
        t += draw(steps)
    return schedule


def swept_contact(t: float, amplitude: float) -> list[float]:
    return [amplitude * math.sin(3.0 * t + axis) for axis in range(6)]


def tick_of(t: float) -> int:
    """The internal tick a time counts as (3 kHz, the model's tolerance)."""
    return math.floor(t * 3000 + 1e-6)


@given(schedule=update_schedules(), amplitude=st.sampled_from([50.0, 400.0]))
def test_reads_return_slices_of_the_full_stream_and_change_nothing(
    schedule: list[tuple[float, str, float]], amplitude: float
) -> None:
    read = FTSensorModel(params(), np.random.default_rng(9))
    unread = FTSensorModel(params(), np.random.default_rng(9))
    first_tick = tick_of(schedule[0][0]) // 50 * 50
    recorded: list[FTSample] = []
    reads: list[tuple[str, float, int, object]] = []  # kind, t, tick of the last update, result
    for t, kind, back in schedule:
        contact = swept_contact(t, amplitude)
        read.update(t, contact, R_TILTED, ZERO3)
        unread.update(t, contact, R_TILTED, ZERO3)
        if kind == "record":
            recorded += read.samples_after(recorded[-1].t_capture if recorded else -math.inf)
        elif kind == "after":
            reads.append((kind, t - back, tick_of(t), read.samples_after(t - back)))
        elif kind == "at" and tick_of(t - back) >= first_tick:
            reads.append((kind, t - back, tick_of(t), read.output_at(t - back)))
    full = read.samples_after(-math.inf)
    assert recorded + read.samples_after(recorded[-1].t_capture if recorded else -math.inf) == full
    assert unread.samples_after(-math.inf) == full
    # Reads draw nothing of their own: both generators are at the same place.
    assert read._rng.bit_generator.state == unread._rng.bit_generator.state
    ticks = [round(s.t_capture * 3000) for s in full]
    for kind, t, last_tick, got in reads:
        if kind == "after":
            # "after t" by the model's tick rule: a time within its tolerance of a sample's
            # tick is that sample's time (t = 1.5333333333333332 is tick 4600, whose sample's
            # t_capture is 1.5333333333333334: not after it)
            assert got == [
                s
                for s, k in zip(full, ticks, strict=True)
                if k > tick_of(t) and k <= last_tick
            ]
        else:
            assert got == [s for s, k in zip(full, ticks, strict=True) if k <= tick_of(t)][-1]
