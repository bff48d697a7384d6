"""The application stage (Eq. 34-38) and the impedance study (Eq. 39-41) in closed loop on the simulator."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from itech_arm import Arm
from itech_arm.cli.main import main
from itech_arm.control.hybrid import (
    Delays,
    ForceGains,
    Hybrid,
    ReferenceUpdate,
    condition_reference,
    rate_limited,
    selection_matrices,
    unit_step,
)
from itech_arm.control.impedance import modification_gains
from itech_arm.control.reference import TaskReference
from itech_arm.control.surface import ContactModel, ForceLine, LocalQuadratic, SurfaceObserver, first_touch_bound
from itech_arm.control.task_space import Stage2Gains
from itech_arm.robot import Command, Robot, State
from itech_arm.run.backend import Backend
from itech_arm.sim import SceneConfig, SimRobot, Sine, Still
from itech_arm.sim.bus import BusTiming
from itech_arm.tasks.apply import ApplySetup, FirstTouch, apply, metrics_for, missed_targets
from itech_arm.tasks.demonstrations import word
from itech_arm.tasks.impedance_circle import CircleSetup, impedance_run
from itech_arm.tasks.two_stage import LearnSetup, TeachSetup, learn, teach

EXACT = Backend(ideal=True)  # the old exact sensing, where a test says so

ARM = Arm.default()


@pytest.fixture(scope="module")
def learned_IT(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("learn_IT")
    rec, _ = teach(ARM, TeachSetup(word("IT")))
    learned, _ = learn(ARM, rec, LearnSetup(K=1.0), out=out)
    return learned, out


@given(st.floats(-5, 5), st.floats(-5, 5))
def test_selection_matrices_complement_and_case_table(f_r: float, f_s: float) -> None:
    S, Sf = selection_matrices(f_r, f_s)
    np.testing.assert_array_equal(S + Sf, np.eye(6))
    assert np.diag(Sf).tolist()[:1] + np.diag(Sf).tolist()[2:] == [0.0] * 5  # only y switches
    assert Sf[1, 1] == float(unit_step(f_r) or unit_step(f_s))  # Eq. 37: OR
    assert S[1, 1] == float(not (unit_step(f_r) or unit_step(f_s)))  # Eq. 36: NOR


def _pd_spectral_radius(omega: float, dt: float, delay_periods: int) -> float:
    """The spectral radius of a critically damped PD at ``omega`` (rad/s) on a double integrator behind a
    zero-order hold of ``dt`` (s), its command acting ``delay_periods`` whole periods late."""
    kp, kd, d = omega * omega, 2.0 * omega, delay_periods
    n = 2 + d
    A = np.zeros((n, n))  # state: position, rate, then the d commands on their way (oldest last)
    A[0, :2], A[1, 1] = (1.0, dt), 1.0
    law = np.array([-kp, -kd])
    if d == 0:
        A[0, :2] += 0.5 * dt * dt * law
        A[1, :2] += dt * law
    else:
        A[0, n - 1], A[1, n - 1] = 0.5 * dt * dt, dt
        A[2, :2] = law
        for j in range(3, n):
            A[j, j - 1] = 1.0
    return float(np.abs(np.linalg.eigvals(A)).max())


def test_the_laws_are_kept_within_their_loops_reach() -> None:
    """At 1 kHz, and at 250 Hz with the bus's delays, the gains are the 1 kHz ones; at 100 Hz with a period of
    command delay and the sensor's 3 ms they are lowered (the force law's prediction is only as good as the
    sensors, the position law does not predict); at 50 Hz the force law's 60 rad/s and, a period late, the
    position law's 40 rad/s would diverge behind the hold, and the controller lowers them to frequencies that
    converge."""
    f0, g0 = ForceGains(), Stage2Gains()
    assert rate_limited(f0, g0, 0.001, 0.0) == (f0, g0) and rate_limited(f0, g0, 0.004, 0.0025, 0.0035) == (f0, g0)
    f, g = rate_limited(f0, g0, 0.01, 0.01, 0.003)
    assert f.omega < 40.0 and g.omega_p < 35.0 and g.omega_o <= g0.omega_o
    assert _pd_spectral_radius(f0.omega, 0.02, 0) > 1.0 and _pd_spectral_radius(g0.omega_p, 0.02, 1) > 1.0
    for dt, delay in ((0.02, 0.0), (0.02, 0.02), (0.04, 0.04), (0.02, 0.04)):
        f, g = rate_limited(f0, g0, dt, delay)
        assert f.zeta == f0.zeta and g.zeta == g0.zeta and g.integral == g0.integral  # only frequencies change
        assert f.omega * dt <= 0.6 + 1e-12 and _pd_spectral_radius(f.omega, dt, 0) < 1.0  # (predicted: no delay)
        assert _pd_spectral_radius(max(g.omega_p, g.omega_o), dt, round(delay / dt)) < 1.0
    # the controller runs with them, and says what it was asked
    ref = TaskReference.from_joints(ARM, np.arange(3) * 0.02, np.repeat(ARM.home[None], 3, axis=0), np.zeros((3, 6)))
    ctrl = Hybrid(ARM, ref, np.zeros(3), ContactModel(1e4, 100.0, 0.4), delays=Delays(command=0.02), dt=0.02)
    assert ctrl.gains_asked == (f0, g0) and ctrl.gains.omega == pytest.approx(0.65 / 0.03)
    assert ctrl.kp[0] == pytest.approx(15.0**2) and ctrl.kp[3] == pytest.approx(15.0**2)
    with pytest.raises(ValueError, match="period must be positive"):
        rate_limited(f0, g0, 0.0, 0.0)


def test_eq38_moves_the_reference_only_in_contact_and_beyond_eps() -> None:
    r = ReferenceUpdate(eps=0.002, dt=0.001)
    for _ in range(1000):
        r.update(e_y=0.001, f_s=3.0)  # inside the dead band
    assert r.offset == 0.0
    for _ in range(1000):
        r.update(e_y=0.01, f_s=0.0)  # no contact
    assert r.offset == 0.0
    for _ in range(1000):
        r.update(e_y=0.01, f_s=3.0)
    assert r.offset == pytest.approx(-0.01)


def test_reference_conditioning_clips_rates_both_ways() -> None:
    f = np.zeros(1000)
    f[400:420] = 10.0  # a 20 ms spike
    f[500:800] = 3.0
    g = condition_reference(f, 1000.0, 25.0)
    assert np.abs(np.diff(g)).max() <= 0.025 + 1e-12
    assert g.max() <= 3.0 + 1e-9 and g[650] == pytest.approx(3.0)
    assert (g >= 0).all()


def test_surface_observer_finds_a_sinusoidal_plate() -> None:
    cm = ContactModel(10_000.0, 100.0, 0.40)
    ob = SurfaceObserver(cm, 0.001)
    rng = np.random.default_rng(0)
    for k in range(8000):
        t = k * 0.001
        s = 0.02 * np.sin(1.7 * t + 0.3)
        sd = 0.02 * 1.7 * np.cos(1.7 * t + 0.3)
        touching = (k // 1500) % 2 == 0  # in contact 1.5 s out of 3: the gaps between letters
        f = 2.5 + rng.normal(0, 0.03) if touching else 0.0
        ob.observe(t, 0.40 + s + 2.5 / 10_000.0, sd, f)
    assert ob.confident and ob.omega == pytest.approx(1.7, rel=0.01)
    t = 9.0  # a prediction into a gap
    s, sd, _ = ob.predict(t)
    assert s == pytest.approx(0.02 * np.sin(1.7 * t + 0.3), abs=3e-4)
    assert sd == pytest.approx(0.02 * 1.7 * np.cos(1.7 * t + 0.3), abs=5e-3)


@settings(max_examples=8, deadline=None)
@given(w=st.floats(0.5, 4.0), phase=st.floats(0.0, 2.0 * np.pi), amplitude=st.floats(0.01, 0.04))
def test_the_observer_locks_a_plate_from_a_quarter_of_its_period(w: float, phase: float, amplitude: float) -> None:
    """One contact over 0.3 of the plate's period (and the fit's least 1 s of samples: 1.35 s of contact; on a slow
    plate the first stroke sees no more) is enough for the model, which then predicts the plate across a 2 s gap
    between letters to 1.5 mm (the tracker, held where the contact ended, is off by up to the plate's swing)."""
    cm = ContactModel(10_000.0, 100.0, 0.40)
    ob = SurfaceObserver(cm, 0.001)
    rng = np.random.default_rng(3)
    n = int(1000 * max(0.3 * 2.0 * np.pi / w, 1.25)) + 100

    def plate(t: float) -> tuple[float, float]:
        return amplitude * np.sin(w * t + phase), amplitude * w * np.cos(w * t + phase)

    for k in range(n + 1):
        s, sd = plate(k * 0.001)
        ob.observe(k * 0.001, 0.40 + s + 2.5e-4, sd, 2.5 + rng.normal(0, 0.03))
    ob.observe(n * 0.001 + 0.001, 0.40, 0.0, 0.0)  # the pen lifts
    assert ob.confident and ob.omega == pytest.approx(w, rel=0.02)
    errors = [abs(ob.predict(t)[0] - plate(t)[0]) for t in n * 0.001 + np.arange(0.0, 2.0, 0.05)]
    assert max(errors) < 1.5e-3


@pytest.mark.parametrize("seed", [1, 3])
def test_a_locked_model_refines_its_frequency_as_the_samples_lengthen(seed: int) -> None:
    """A model locked on its first second of contact has its frequency to about 0.1%; over the 8 s window that
    is 0.3 mm of phase on a 30 mm swing, which the held-out error counts against the model. Each refit of a
    locked model refines the frequency between its candidates (1.5% apart), so that after 12 s of contact it is
    within 1e-5 and the model was never dropped (with the candidates alone it kept the first fit's 0.16% and
    0.20% at these seeds until the held-out error dropped it, once each)."""
    cm = ContactModel(10_000.0, 100.0, 0.40)
    ob = SurfaceObserver(cm, 0.001)
    rng = np.random.default_rng(seed)
    drops = 0
    for k in range(12_000):
        t = k * 0.001
        was = ob.confident
        ob.observe(
            t, 0.40 + 0.03 * np.sin(2.0 * t + 0.3) + 2.5e-4, 0.06 * np.cos(2.0 * t + 0.3), 2.5 + rng.normal(0, 0.03)
        )
        drops += was and not ob.confident
    assert ob.confident and drops == 0
    assert ob.omega == pytest.approx(2.0, rel=1e-5)


@settings(max_examples=25, deadline=None)
@given(
    coef=st.tuples(st.floats(-0.05, 0.05), st.floats(-0.1, 0.1), st.floats(-2.0, 2.0), st.floats(-5.0, 5.0)),
    t0=st.floats(0.0, 100.0),
    n=st.integers(10, 900),
    window=st.floats(0.05, 0.5),
)
def test_the_recent_quadratic_is_the_least_squares_one_of_its_window(
    coef: tuple[float, float, float, float], t0: float, n: int, window: float
) -> None:
    """The running sums (moved to a new origin as time goes on) give numpy's least squares over the samples of
    the window, a straight line below the quadratic span; on a cubic with noise, irregular sampling."""
    rng = np.random.default_rng(n)
    t = t0 + np.cumsum(rng.uniform(0.0005, 0.002, n))
    y = coef[0] + coef[1] * (t - t0) + coef[2] * (t - t0) ** 2 + coef[3] * (t - t0) ** 3 + rng.normal(0, 2e-6, n)
    fit = LocalQuadratic(window, quadratic_span=0.03)
    for tk, yk in zip(t.tolist(), y.tolist(), strict=True):
        fit.add(tk, yk)
    got = fit.evaluate()
    inside = t >= t[-1] - window
    x = t[inside] - t[-1]
    if inside.sum() < 4:
        assert got is None
        return
    assert got is not None
    quadratic = x[-1] - x[0] >= 0.03
    A = np.stack((np.ones_like(x), x, 0.5 * x * x) if quadratic else (np.ones_like(x), x), axis=1)
    want = np.linalg.lstsq(A, y[inside], rcond=None)[0]
    assert got[0] == pytest.approx(want[0], abs=1e-9)
    assert got[1] == pytest.approx(want[1], abs=1e-6 * (1.0 + abs(want[1])) / min(window, 0.05))
    assert got[2] == pytest.approx(
        want[2] if quadratic else 0.0, abs=1e-5 * (1.0 + abs(want[2] if quadratic else 0)) / min(window, 0.05) ** 2
    )


def _touch_at_the_turning_point(ob: SurfaceObserver, contact_ms: list[tuple[int, int]], end_ms: int) -> None:
    """A 15 mm, 4 rad/s plate touched at t = 0, where it turns away from the pen (-15 mm, receding at 0.24 m/s^2),
    the pen pressing 1 N in the given spans of milliseconds and lifted otherwise."""
    rng = np.random.default_rng(5)
    for k in range(end_ms):
        t = k * 0.001
        s, sd = -0.015 * np.cos(4.0 * t), 0.06 * np.sin(4.0 * t)
        touching = any(a <= k < b for a, b in contact_ms)
        f = 1.0 + rng.normal(0, 0.03) if touching else 0.0
        ob.observe(t, 0.40 + s + (1e-4 if touching else -1e-3), sd, f)


def test_the_tracker_follows_a_plate_that_turns_away_from_the_pen() -> None:
    """Before the model: after 80 ms of contact at the plate's turning point the tracker has its acceleration
    (0.24 m/s^2) and, once the pen has lost it, says where the receding plate is for the next 0.1 s to 0.5 mm and
    for 0.1 s more to 2 mm (the triple-pole filter started from the impact's rate had -0.03 m/s^2 and
    the plate coming towards the pen at 10 mm/s: the pen waited where the plate had been)."""
    cm = ContactModel(10_000.0, 100.0, 0.40)
    ob = SurfaceObserver(cm, 0.001)
    _touch_at_the_turning_point(ob, [(0, 80)], 81)
    assert not ob.confident and ob.mode == "tracker"
    _, _, a = ob.predict(0.08)
    assert a == pytest.approx(0.24, rel=0.15)
    for t in np.arange(0.08, 0.30, 0.01):  # to 0.5 mm for 0.1 s, then to 2 mm (until 10 mm from where it was seen)
        assert abs(ob.predict(t)[0] - (-0.015 * np.cos(4.0 * t))) < (5e-4 if t < 0.18 else 2e-3)


def test_a_contact_that_resumes_continues_the_trackers_curve() -> None:
    """A touch of 3 ms (the impact's samples only) 40 ms after the contact ended does not restart the tracker
    from that touch's rate with no acceleration: the plate's curve goes on."""
    cm = ContactModel(10_000.0, 100.0, 0.40)
    ob = SurfaceObserver(cm, 0.001)
    _touch_at_the_turning_point(ob, [(0, 80), (120, 123)], 124)
    _, _, a = ob.predict(0.123)
    assert a == pytest.approx(0.24, rel=0.15)
    assert abs(ob.predict(0.2)[0] - (-0.015 * np.cos(4.0 * 0.2))) < 1e-3


def _slow_plate_touched(ob: SurfaceObserver, amplitude: float, phase: float, touch_ms: int, end_ms: int) -> None:
    """A plate at 0.5 rad/s, ``amplitude * sin(0.5 t + phase)`` (m), the pen pressing 1 N for the first
    ``touch_ms`` milliseconds and lifted 1 mm after."""
    rng = np.random.default_rng(7)
    for k in range(end_ms):
        t = k * 0.001
        s, sd = amplitude * np.sin(0.5 * t + phase), 0.5 * amplitude * np.cos(0.5 * t + phase)
        touching = k < touch_ms
        ob.observe(t, 0.40 + s + (1e-4 if touching else -1e-3), sd, 1.0 + rng.normal(0, 0.03) if touching else 0.0)


def test_a_touch_too_short_for_the_fit_is_not_followed_past_the_horizon() -> None:
    """A 10 ms touch of a 40 mm, 0.5 rad/s plate going down at 4 mm/s 0.4 s before it turns (the word's case at
    phase 0): the impact's force-derived rate is followed for the 0.3 s horizon, then the surface is held (it was
    followed while it moved less than the 5 mm reach, 1.2 s, past the plate's turn: 5.9 mm off in that run).
    A one-second stroke on a 10 mm plate receding at 5 mm/s is followed past the horizon, to 1 mm a second
    later (held, it would be 5 mm off)."""
    cm = ContactModel(10_000.0, 100.0, 0.40)
    short = SurfaceObserver(cm, 0.001)
    _slow_plate_touched(short, 0.040, -0.5 * np.pi - 0.2, 10, 11)
    assert short.ever_touched and short.tracker_horizon() == pytest.approx(short.horizon)
    assert short.predict(0.5)[1] == 0.0  # held
    stroke = SurfaceObserver(cm, 0.001)
    _slow_plate_touched(stroke, 0.010, 0.0, 1000, 1001)
    assert stroke.tracker_horizon() > 1.0
    for t in (1.5, 2.0):
        assert abs(stroke.predict(t)[0] - 0.010 * np.sin(0.5 * t)) < 1e-3


def _write_on_a_sloped_plate(ob: SurfaceObserver, slope: float, seconds: float) -> None:
    """The pen pressing 2 N while it moves 40 mm either way across a plate whose surface is ``slope`` (rad) off
    the observer's normal (y) along x and which moves 5 mm at 2 rad/s along that normal; then lifted 1 mm and
    carried to x = -30 mm in 0.2 s."""
    rng = np.random.default_rng(3)
    steps = int(seconds * 1000)
    for k in range(steps + 200):
        t = k * 0.001
        x = (
            0.04 * np.sin(0.7 * t)
            if k < steps
            else 0.04 * np.sin(0.7 * seconds) + (k - steps) / 200 * (-0.03 - 0.04 * np.sin(0.7 * seconds))
        )
        surface = 0.005 * np.sin(2.0 * t) + slope * x
        rate = 0.01 * np.cos(2.0 * t) + slope * 0.028 * np.cos(0.7 * t)
        y = 0.40 + surface + (2e-4 if k < steps else -1e-3)
        f = 2.0 + rng.normal(0, 0.03) if k < steps else 0.0
        ob.observe(t, y, rate, f, np.array([x, y, 0.0]))


def test_an_estimated_normal_s_error_is_fitted_as_the_plates_slope() -> None:
    """With the normal estimated (``estimated_normal``), the model takes the plate's slope across the normal in
    with its motion: after 8 s of writing on a plate 1 deg off the normal, the surface the pen is carried to
    (30 mm from the pivot, where the slope puts it 0.5 mm higher than at the pivot) is predicted to 0.1 mm. On the
    20 deg plate moving 30 mm at 2 rad/s the word gave 9.6 / 10.4 / 8.3% force RMS at seeds 2-4 without the
    slope (the model dropped 8 times a run), 6.1 / 7.5 / 7.1% with it."""
    cm = ContactModel(10_000.0, 100.0, 0.40)
    slope = np.tan(np.radians(1.0))
    ob = SurfaceObserver(cm, 0.001, estimated_normal=True)
    _write_on_a_sloped_plate(ob, slope, 8.0)
    t = ob.t_now
    assert ob.confident
    assert abs(ob.predict(t)[0] - (0.005 * np.sin(2.0 * t) + slope * -0.03)) < 1e-4
    assert float(np.hypot(*ob.slope)) == pytest.approx(slope, rel=0.05)
    # beyond the samples' extent the slope is not extrapolated: the surface at the extent's edge
    ob._p_now = np.array([-0.2, 0.4, 0.0])
    assert abs(ob.predict(t)[0] - (0.005 * np.sin(2.0 * t) - slope * 0.04)) < 2e-4


def test_the_observer_does_not_trust_a_sinusoid_seen_over_an_eighth_of_its_period() -> None:
    cm = ContactModel(10_000.0, 100.0, 0.40)
    ob = SurfaceObserver(cm, 0.001)
    rng = np.random.default_rng(4)
    for k in range(1500):  # 1.5 s of a 0.5 rad/s plate: 0.12 of its period
        t = k * 0.001
        ob.observe(t, 0.40 + 0.04 * np.sin(0.5 * t) + 2.5e-4, 0.02 * np.cos(0.5 * t), 2.5 + rng.normal(0, 0.03))
    assert not ob.confident and ob.mode == "tracker"


def _arc(ob: SurfaceObserver, amplitude: float, w: float, start: float, seconds: float, seed: int) -> float:
    """Feed the observer one contact over ``seconds`` of the plate ``amplitude sin(w t)`` from its phase ``start``
    (rad), then lift the pen; returns the time the pen lifted (s)."""
    rng = np.random.default_rng(seed)
    t0 = start / w
    n = int(1000 * seconds)
    for k in range(n + 1):
        t = t0 + k * 0.001
        s, sd = amplitude * np.sin(w * t), amplitude * w * np.cos(w * t)
        ob.observe(t, 0.40 + s + 2.5e-4, sd, 2.5 + rng.normal(0, 0.03))
    ob.observe(t0 + n * 0.001 + 0.001, 0.40, 0.0, 0.0)
    return t0 + n * 0.001


def test_a_short_arc_is_trusted_where_it_pins_the_plate_and_not_at_its_turning_point() -> None:
    """A first stroke over 0.15 of a slow plate's period: on the way between a crossing and a turning point it shows
    both the rate and the curvature and the sinusoid is trusted (it predicts the next 3 s to a millimetre); centred
    on the turning point it shows only the curvature ``A w^2`` (amplitude and frequency trade off), and it is not."""
    cm = ContactModel(10_000.0, 100.0, 0.40)
    pinned = SurfaceObserver(cm, 0.001)
    lift = _arc(pinned, 0.04, 0.5, 0.16, 1.9, seed=5)
    assert pinned.confident and pinned.omega == pytest.approx(0.5, rel=0.01)
    errors = [abs(pinned.predict(t)[0] - 0.04 * np.sin(0.5 * t)) for t in lift + np.arange(0.0, 3.0, 0.05)]
    assert max(errors) < 1e-3
    turning = SurfaceObserver(cm, 0.001)
    _arc(turning, 0.04, 0.5, np.pi / 2 - 0.47, 1.9, seed=5)  # the same length, centred on the plate's highest point
    assert not turning.confident and turning.mode == "tracker" and turning.horizon_std > turning.trust_std


@settings(max_examples=10, deadline=None)
@given(start=st.floats(0.0, 2.0 * np.pi), amplitude=st.floats(0.01, 0.04), w=st.floats(0.5, 1.0))
def test_a_sinusoid_trusted_from_a_short_arc_predicts_the_gap_between_letters(
    start: float, amplitude: float, w: float
) -> None:
    """Whatever the arc (0.18 of the period, any phase), a sinusoid the observer trusts from it predicts the plate
    across the next 3 s (the gaps between letters) to 1.5 mm."""
    cm = ContactModel(10_000.0, 100.0, 0.40)
    ob = SurfaceObserver(cm, 0.001)
    lift = _arc(ob, amplitude, w, start, max(0.18 * 2.0 * np.pi / w, 1.3), seed=7)
    if ob.confident:
        errors = [abs(ob.predict(t)[0] - amplitude * np.sin(w * t)) for t in lift + np.arange(0.0, 3.0, 0.05)]
        assert max(errors) < 1.5e-3
    else:
        assert ob.mode == "tracker"


def test_contact_identification() -> None:
    t = np.arange(2000) * 0.001
    y = 0.4 + 2e-4 * (1.2 - np.cos(3.0 * t))
    yd = 2e-4 * 3.0 * np.sin(3.0 * t)
    f = 9000 * (y - 0.4) + 80 * yd
    cm = ContactModel.identify(y, yd, f, np.array([0, 1.0, 0]))
    assert cm.stiffness == pytest.approx(9000, rel=1e-6) and cm.damping == pytest.approx(80, rel=1e-4)
    with pytest.raises(ValueError, match="fewer than 10"):
        ContactModel.identify(y, yd, np.zeros_like(y), np.array([0, 1.0, 0]))


def test_metrics_count_a_missed_stroke_fully() -> None:
    t = np.arange(2000) * 0.001
    f_ref = np.where((t > 0.5) & (t < 1.5), 2.0, 0.0)
    p = np.zeros((2000, 3))
    m = metrics_for(t, p, p, np.zeros(2000), f_ref, np.array([0, 1.0, 0]))
    assert m["force_rms_error_pct"] == pytest.approx(100.0) and m["out_of_contact_pct"] == pytest.approx(100.0)
    assert m["recontact_peak_ratio"] == float("inf")
    assert m["force_rms_error_all_pct"] == pytest.approx(100.0 * np.sqrt(0.5), rel=1e-3)  # 1 s of the 2 missed


def test_hybrid_on_a_still_plate(learned_IT, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    learned, _ = learned_IT
    m = apply(ARM, learned, ApplySetup(Still()), out=tmp_path)
    assert m["inplane_rms_mm"] < 1.0
    assert m["force_rms_error_pct"] < 15.0
    assert m["out_of_contact_pct"] < 2.0
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in ("x", "z", "x_ref", "z_ref", "f_ref", "f_contact"):
        assert col in header
    assert (tmp_path / "fig9.png").exists() and (tmp_path / "force.png").exists()


def test_hybrid_re_measures_the_sensors_zero_between_letters(learned_IT, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """Realistic sensing: the wrist sensor drifts after its tare. The controller re-measures its zero while the
    pen hangs free between letters, so the force it feels on the last stroke is off by the drift of that letter
    alone (IT, still plate: 18 mN); without that, by the whole drift since the tare (45 mN), which the true
    force then misses the reference by."""
    learned, _ = learned_IT
    bias = {}
    for rebias in (True, False):
        out = tmp_path / str(rebias)
        m = apply(ARM, learned, ApplySetup(Still(), rebias=rebias), out=out)
        d = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
        pressing = np.flatnonzero(d["f_ref"] > 1.0)
        last = pressing[pressing > pressing[-1] - 1500]  # the last 1.5 s of pressing
        bias[rebias] = float(np.mean(d["f_measured"][last] - d["f_contact"][last]))
        assert m["sensor_rebias"]["free_moments"] == (2 if rebias else 0)
    assert abs(bias[False]) > 0.03  # N
    assert abs(bias[True]) < 0.5 * abs(bias[False])


def test_hybrid_takes_the_friction_feedforward_at_the_rate_its_command_will_meet(learned_IT) -> None:  # type: ignore[no-untyped-def]
    """While the force law presses, the friction feedforward is taken at the measured joint rate plus the normal
    acceleration the law asks over the loop's reaction, along the normal only; otherwise at the measured rate.
    (On the measured rate alone, at the joints' reversal against a plate coming at the pen, the compensation
    pushed the old way: the star's first touch through 4 ms of command delay was 1.90x its bound, now 1.37x.)"""
    from itech_arm.control.hybrid import Phase
    from itech_arm.tasks.apply import build

    learned, _ = learned_IT
    a = build(ARM, learned, ApplySetup(Still(), bus=BusTiming(command_delay=0.004)))
    with a.opened:
        ctrl = a.controller
        k = ctrl.first_touch_index
        q, qd = a.reference.q[k], np.array([0.01, -0.02, 0.015, 0.0, 0.01, -0.005])
        ctrl.task_space.update(q, qd, a.reference.x[k, 3:])
        n = ctrl.normal
        assert ctrl._friction_rate(qd, 1, n, -0.4) is qd  # before the plate is found: the measured rate
        ctrl.phase = Phase.CONTACT
        assert ctrl._friction_rate(qd, 0, n, -0.4) is qd  # not pressing
        dx = ctrl.task_space.J @ (ctrl._friction_rate(qd, 1, n, -0.4) - qd)
        reaction = ctrl.dt + ctrl.delays.sensor + ctrl.delays.command  # 1 ms + 1 ms (sensor) + 4 ms
        assert reaction == pytest.approx(0.006)
        np.testing.assert_allclose(dx[:3], -0.4 * reaction * n, atol=1e-12)
        np.testing.assert_allclose(dx[3:], 0.0, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 5), st.floats(-0.05, 0.05))
def test_the_hybrid_friction_feedforward_moves_little_over_one_count_of_the_rate_estimate(j: int, v: float) -> None:
    """A joint rate estimated from encoder counts moves in steps of one count per window; the hybrid's Coulomb
    feedforward moves by at most 1 / FRICTION_COUNTS of the joint's Coulomb torque over such a step (plus the
    viscous part), anywhere, reversals included. Over the default smoothing (one count) it stepped by up to 0.8."""
    from itech_arm.control.actuation import FrictionCompensation
    from itech_arm.control.hybrid import FRICTION_COUNTS, friction_smoothing
    from itech_arm.kinematics.encoders import rate_resolution

    step = rate_resolution(ARM.description)[j]
    fc = FrictionCompensation(ARM, v_eps=friction_smoothing(ARM))
    qd = np.zeros(6)
    qd[j] = v
    before = fc(qd)[j]
    qd[j] = v + step
    jump = abs(fc(qd)[j] - before) - fc.b[j] * step
    assert jump <= fc.fc[j] / FRICTION_COUNTS + 1e-12
    coarse = FrictionCompensation(ARM)  # the default smoothing: a count near zero moves it by most of fc
    qd[j] = -0.5 * step
    low = coarse(qd)[j]
    qd[j] = 0.5 * step
    assert coarse(qd)[j] - low - coarse.b[j] * step > 0.4 * coarse.fc[j]


def test_a_touch_down_on_a_slow_plate_is_not_shaken_by_the_rate_estimates_counts(learned_IT) -> None:  # type: ignore[no-untyped-def]
    """The IT word on a slow, wide plate (40 mm, 0.5 rad/s, the plate's velocity at its phase 180 deg): the
    second stroke's touch-down meets the plate coming at 14 mm/s. With the friction feedforward's Coulomb sign
    smoothed over one count of the drives' rate estimate, the feedforward stepped by Nm on every count and the
    touch-down was late and shaken: 11.0% force RMS over the strokes (13% in that stroke); now about 5%."""
    learned, _ = learned_IT
    m = apply(ARM, learned, ApplySetup(plate=Sine(amplitude=0.04, omega=0.5, phase=np.pi), probe=0.0))
    assert m["force_rms_error_pct"] <= 8.0
    assert m["inplane_rms_mm"] <= 1.0
    assert not missed_targets(m)


def test_the_hybrid_at_100_hz_with_a_period_of_command_delay_keeps_contact_and_path(learned_IT) -> None:  # type: ignore[no-untyped-def]
    """The hil stack's FC23 cycle at 100 Hz in the simulator's bus model: a command acts a period (10 ms) after its
    state, the wrist sensor's reading is 3 ms old, realistic sensing. With the force law at 60 rad/s and the
    position law at 40 the prediction across the delays was not good enough on the realistic sensor (its filter,
    noise and the drives' rate estimate): the force chattered off the plate and back (the IT word, seeds 1 and 2:
    78, 52% force RMS, later touches 7.0, 6.0x, in-plane 0.45, 0.37 mm with the in-plane axes ringing at 12.5 Hz).
    Within reach of the delays (FORCE_DELAY_REACH, POSITION_REACH): 13.7, 12.9%, 3.0x, 0.18 mm. (Still above
    the 10% and 2x targets: docs/contact.md.)"""
    learned, _ = learned_IT
    bus = BusTiming(rate=100.0, ft_delay=0.003, command_delay=0.010, seed=1)
    m = apply(ARM, learned, ApplySetup(probe=5.0, bus=bus, seed=1))
    assert m["gains"]["rate_limited"]
    assert m["force_rms_error_pct"] <= 25.0, m["force_rms_error_pct"]
    assert m["inplane_rms_mm"] <= 0.3, m["inplane_rms_mm"]
    assert m["out_of_contact_pct"] <= 10.0, m["out_of_contact_pct"]


@pytest.fixture(scope="module")
def learned_I_100():  # type: ignore[no-untyped-def]
    """The word I taught at 100 Hz and learned at 100 Hz behind a period of command delay and the sensor's 3 ms."""
    rec, _ = teach(ARM, TeachSetup(word("I"), rate=100.0))
    learned, _ = learn(ARM, rec, LearnSetup(K=1.0, bus=BusTiming(rate=100.0, ft_delay=0.003, command_delay=0.010)))
    return learned


def test_a_slow_loop_lets_go_of_the_first_touch_gently_and_keeps_the_plate(learned_I_100) -> None:  # type: ignore[no-untyped-def]
    """The hil stack's FC23 cycle with its jitter (100 Hz, 12 ms of command delay, the sensor's 4 ms, 5 ms more
    drawn per cycle; seed 2): the moving plate strikes the hovering pen at 42 mm/s, 15 N. Aimed at the touch
    force (1.5 N) at once, the delayed law drove the pen off the plate it had just met, and the plate, its motion
    not known yet, was not found again (out of contact 100%, a later strike at 12.8x the reference). With the
    force aimed at let down from the touch's peak over ``touch_release`` = 6 loop reactions the pen rides the
    plate: 17.0% force RMS (the 10% target is missed at this delay: docs/contact.md), later contacts 1.16x."""
    bus = BusTiming(rate=100.0, ft_delay=0.004, command_delay=0.012, jitter=0.005, seed=2)
    at_once = apply(ARM, learned_I_100, ApplySetup(probe=5.0, bus=bus, seed=2, force=ForceGains(touch_release=0.0)))
    assert at_once["later_contact_peak_ratio"] > 2.0  # (the failure this guards against, shown)
    m = apply(ARM, learned_I_100, ApplySetup(probe=5.0, bus=bus, seed=2))
    assert m["later_contact_peak_ratio"] <= 2.0, m["later_contact_peak_ratio"]
    assert m["out_of_contact_pct"] <= 10.0, m["out_of_contact_pct"]
    assert m["force_rms_error_pct"] <= 25.0, m["force_rms_error_pct"]
    assert m["inplane_rms_mm"] <= 0.3, m["inplane_rms_mm"]


def test_a_touch_on_a_slow_loop_is_braked_by_the_room_left_before_the_force_aimed_at(learned_IT) -> None:  # type: ignore[no-untyped-def]
    """Where the loop's reaction cuts the touch's extra rate gain (250 Hz with 2 + 2 ms, jitter 1 ms: cut to
    nothing), a closing pen is braked by the deceleration that stops it within the penetration left before the
    force aimed at, ``v^2 / (2 room)``, up to ``stop_deceleration``; at 1 kHz (the extra rate gain whole) the law
    is the PD with it, unchanged. (On the bus-like loop the word's light first touch on a slow plate, 10 mm/s of
    closing, went 1.58 -> 1.41 x its one-period bound.)"""
    from itech_arm.tasks.apply import build

    learned, _ = learned_IT
    laws = {}
    bus_like = BusTiming(rate=250.0, ft_delay=0.002, command_delay=0.002, jitter=0.001)
    for name, bus in (("bus", bus_like), ("1kHz", None)):
        a = build(ARM, learned, ApplySetup(Still(), bus=bus))
        with a.opened:
            ctrl = a.controller
            ob, c, g = ctrl.observer, ctrl.contact, ctrl.gains
            k = ctrl.first_press_index
            ob.t_now, ob.contact_since = 1.0, 0.996  # a contact began 4 ms ago
            ob.penetration, ob.penetration_rate = 1.2 / c.stiffness, 0.010  # 1.2 N, closing at 10 mm/s
            ctrl._inflight.clear()
            f_cmd = 1.5
            v_cmd = float(ctrl.f_ref_rate[k]) / c.stiffness
            d_cmd = (f_cmd - c.damping * v_cmd) / c.stiffness
            w = g.omega
            pd = w * w * (d_cmd - ob.penetration) + 2.0 * g.zeta * w * (v_cmd - ob.penetration_rate)
            laws[name] = (ctrl.force_law(f_cmd, k, 0.0), pd, ctrl._touch_damping, g, d_cmd - ob.penetration, v_cmd)
    a_n, pd, damping, g, room, v_cmd = laws["1kHz"]
    assert damping == g.touch_damping
    assert a_n == pytest.approx(pd - damping * (0.010 - v_cmd), abs=1e-9)
    a_n, pd, damping, g, room, v_cmd = laws["bus"]
    assert damping < g.touch_damping
    stop = min((0.010 - v_cmd) ** 2 / (2.0 * room), g.stop_deceleration)
    assert stop > -(pd - damping * (0.010 - v_cmd)) + 0.2  # m/s^2: more than the PD's own braking asks
    assert a_n == pytest.approx(min(pd - damping * (0.010 - v_cmd), -stop), abs=1e-9)
    assert a_n < pd - damping * (0.010 - v_cmd) - 0.2


def test_hybrid_follows_the_moving_plate_after_the_probe(learned_IT) -> None:  # type: ignore[no-untyped-def]
    learned, _ = learned_IT
    m = apply(ARM, learned, ApplySetup(probe=5.0))
    assert m["surface_observer"]["confident"]
    assert m["surface_observer"]["omega"] == pytest.approx(2.0, rel=0.01)
    assert m["inplane_rms_mm"] < 1.0
    assert m["out_of_contact_pct"] < 5.0
    assert m["recontact_peak_ratio"] < 2.5
    assert m["force_rms_error_pct"] < 15.0


def test_eq38_alone_is_worse_than_prediction_on_the_moving_plate(learned_IT) -> None:  # type: ignore[no-untyped-def]
    learned, _ = learned_IT
    eq38 = apply(ARM, learned, ApplySetup(probe=5.0, reference_update="eq38"))
    pred = apply(ARM, learned, ApplySetup(probe=5.0, reference_update="predict"))
    assert pred["force_rms_error_pct"] < eq38["force_rms_error_pct"]


def test_impedance_gains_give_the_desired_stiffness() -> None:
    kf1, kf2 = modification_gains([100.0, np.inf], [50.0, 0.0], [20_000.0, 20_000.0], [2_000.0, 2_000.0])
    K1, K2 = 20_000.0, 2_000.0
    z0 = K1 / (1 + K1 * kf1[0])  # Z(0)
    assert z0 == pytest.approx(100.0)
    h = 1e-6
    z = lambda s: (K1 + K2 * s) / (1 + K1 * kf1[0] + K2 * kf2[0] * s)  # noqa: E731
    assert (z(h) - z(-h)) / (2 * h) == pytest.approx(50.0, rel=1e-4)
    assert kf1[1] == 0.0 and kf2[1] == 0.0


def test_impedance_circle_on_the_moving_plate(tmp_path: Path) -> None:
    m = impedance_run(ARM, CircleSetup(plate="sine", duration=8.0, plate_start=2.0, plate_stop=6.0), out=tmp_path)
    assert m["rms_error_mm"] < 2.0
    assert m["contact_fraction"] > 0.95
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in ("x", "y", "z", "x_ref", "y_ref", "z_ref"):
        assert col in header
    # beside the targets' figures after the first second, the whole run's: every sample, the approach included
    data = np.genfromtxt(tmp_path / "timeseries.csv", delimiter=",", names=True)
    whole = m["whole_run"]
    assert whole["contact_fraction"] == pytest.approx(float((data["f_contact"] > 0.05).mean()), abs=1e-6)
    assert whole["contact_fraction"] < m["contact_fraction"]  # the pen starts above the plate
    assert whole["max_error_mm"] >= m["max_error_mm"]
    assert whole["max_force"] == pytest.approx(float(data["f_contact"].max()), rel=1e-6)


@pytest.mark.parametrize(("rate", "delay_ms"), [(100.0, 10.0), (125.0, 8.0)])
def test_impedance_circle_at_the_buss_rate_with_a_period_of_command_delay(rate: float, delay_ms: float) -> None:
    """The hil stack's FC23 cycle: a command acts a control period after its state, the wrist sensor's reading
    3 ms old. With 1 kHz's gains and nothing predicted the circle chattered off the plate (16 s: 6.85 mm at
    100 Hz, 5.99 at 125, in contact 5% of the time, the torques saturated); the gains within the loop's reach
    (within_reach) and the delay predicted across (Impedance(predict=, contact=)): 0.81 and 0.78 mm, in contact
    98%; with the surface observed and the arm's mass fed forward 0.16 mm, 99-100%. Here 8 s with the plate
    moving throughout, from 0 s (those figures were measured so: until stop 27 the setup's start and stop never
    reached the plate; a plate that starts and stops is the next test's)."""
    bus = BusTiming(rate=rate, ft_delay=0.003, command_delay=delay_ms * 1e-3)
    setup = CircleSetup(plate="sine", duration=8.0, plate_start=0.0, plate_stop=20.0, rate=rate, bus=bus)
    m = impedance_run(ARM, setup)
    assert m["rms_error_mm"] < 2.0, m["rms_error_mm"]
    assert m["contact_fraction"] > 0.9, m["contact_fraction"]
    assert m["max_force"] < 30.0, m["max_force"]


@pytest.mark.parametrize(("rate", "delay_ms"), [(100.0, 10.0), (125.0, 8.0), (50.0, 20.0)])
def test_impedance_circle_at_a_slow_loop_holds_the_plate_that_starts_and_stops(rate: float, delay_ms: float) -> None:
    """The paper's Fig. 12 set-up, the plate still until 4 s, moving until 12 s, still again (the default), behind
    a bus with a period of command delay. Before, the pen sat on the still plate, and when the plate started (its
    rate a step to 60 mm/s) the observer's sinusoid, trusted on the still plate, went on predicting it at rest:
    the law took the pen's contact 18 mm into that surface for 200 N, bounced off at the torque limits (71 N) and
    the pen ended behind the plate: at 100 Hz in contact 23.5% of the 16 s, 0.96 mm (125 Hz: 23.5%, 74 N). Now a
    model the contact contradicts is dropped (SurfaceObserver(surprise=)), and off the plate the normal is
    sprung and damped on its own mass towards the surface last touched, whose contact is anticipated
    (Impedance._free_normal): 0.22 mm in contact 97% at 100 Hz, 0.20 mm 97% at 125 Hz, 0.77 mm 97% at 50 Hz,
    the peak force 10-20 N. At 1 kHz the same set-up gives 0.86 mm in contact 99.5%."""
    bus = BusTiming(rate=rate, ft_delay=0.003, command_delay=delay_ms * 1e-3)
    m = impedance_run(ARM, CircleSetup(plate="sine", rate=rate, bus=bus))
    assert m["rms_error_mm"] < 2.0, m["rms_error_mm"]
    assert m["contact_fraction"] > 0.95, m["contact_fraction"]
    assert m["max_force"] < 30.0, m["max_force"]


def test_the_surface_observer_drops_a_model_the_contact_contradicts() -> None:
    """A sinusoid trusted on a still plate (the circle's first 4 s) is dropped when the plate moves away and the
    pen, where the model has it pressing 1 mm and more, feels nothing; and when the contact resumes elsewhere
    the observer takes the surface where it is felt, not where the old fit had it. Without ``surprise`` (the
    hybrid's observer) the model stays trusted."""
    cm = ContactModel(10_000.0, 100.0, 0.40)
    for surprise in (1e-3, math.inf):
        ob = SurfaceObserver(cm, 0.01, surprise=surprise)
        y = 0.40 + 5.0 / 10_000.0  # pressing 5 N on the still plate
        for i in range(300):
            ob.observe(0.01 * i, y, 0.0, 5.0)
        assert ob.confident
        for i in range(300, 330):  # the plate recedes at 60 mm/s: no force, the pen following at 40 mm/s
            t = 0.01 * i
            ob.observe(t, y + 0.04 * (t - 3.0), 0.04, 0.0)
        assert ob.confident is not (surprise < math.inf)
        t = 3.3  # the pen catches the plate 18 mm on
        ob.observe(t, 0.40 + 0.018 + 5e-4, 0.0, 5.0)
        s = ob.predict(t)[0]
        if surprise < math.inf:
            assert s == pytest.approx(0.018, abs=1e-3), s  # (one sample: the first penetration from the force)
        else:
            assert abs(s - 0.018) > 0.01, s


def test_impedance_gains_within_a_slow_loops_reach_keep_the_impedance_the_1khz_loop_realizes() -> None:
    """within_reach lowers only what a 100 Hz loop cannot hold, and the stiffness and damping Eq. 41 realizes on
    a massless pen (realized_impedance: 141 N/m and 9.4 N s/m with the 1 kHz gains, the rate modification acting
    on F) are what they were; at 1 kHz the gains are the same object. (Before: the desired 80 N/m and 40 N s/m
    of modification_gains' Z(s) were kept, softer than the 1 kHz loop's, and at 50 Hz the impedance itself let
    go of the receding plate: F = 3.2 - 3.4 sin(2t + pi/4) N.)"""
    from itech_arm.control.impedance import ImpedanceGains, realized_impedance, within_reach

    g = ImpedanceGains.compliant_along(1, 80.0, 40.0)
    mu = np.array([0.13, 0.008, 0.105, 0.86, 0.84, 1.66])
    assert within_reach(g, mu, 0.001, 10_000.0) is g
    h = within_reach(g, mu, 0.01, 10_000.0)
    assert np.all(h.K1 <= g.K1) and np.all(h.K2 <= g.K2) and h.K1[1] < g.K1[1]
    assert np.all(h.K2 * mu * 0.01 <= 0.9 + 1e-12)
    assert realized_impedance(h, 1) == pytest.approx(realized_impedance(g, 1), rel=1e-12)
    assert realized_impedance(g, 1) == pytest.approx((141.18, 9.41), abs=0.01)
    assert h.contact_damping > 0.0 and g.contact_damping == 0.0


def test_impedance_gains_within_reach_count_the_coordinates_coupling() -> None:
    """With the full inverse operational inertia the coupled loops stay within reach: at 50 Hz the diagonal rule
    left the x-y pair's damping rate at 1.08 a period (beyond a held rate loop's deadbeat 1: the wrist rang at
    the Nyquist rate), and the contact damping adds to it."""
    from itech_arm.control.impedance import DAMPING_REACH, STIFFNESS_REACH, ImpedanceGains, within_reach
    from itech_arm.control.task_space import TaskSpace

    Minv = np.linalg.inv(TaskSpace(ARM).operational_inertia(ARM.home))
    g = ImpedanceGains.compliant_along(1, 80.0, 40.0)
    dt = 0.02
    diagonal = within_reach(g, np.diag(Minv), dt, 10_000.0)
    coupled = within_reach(g, Minv, dt, 10_000.0)

    def rate(h: ImpedanceGains) -> float:
        K2 = h.K2 + np.where(h.KF1 > 0.0, h.contact_damping, 0.0)
        return float(np.abs(np.linalg.eigvals(Minv @ np.diag(K2))).max()) * dt

    def frequency(h: ImpedanceGains) -> float:
        return float(np.sqrt(np.abs(np.linalg.eigvals(Minv @ np.diag(h.K1))).max())) * dt

    assert rate(diagonal) > 1.0
    assert rate(coupled) <= DAMPING_REACH + 1e-9 and frequency(coupled) <= STIFFNESS_REACH + 1e-9
    assert coupled.K1[1] == diagonal.K1[1] and coupled.K2[1] == diagonal.K2[1]  # the normal's impedance kept


def test_impedance_circle_at_50_hz_with_20_ms_of_command_delay_stays_on_the_plate() -> None:
    """The hil stack's rate on a loaded machine: 50 Hz, a command acting 20 ms after its state (FC23), the sensor
    3 ms old. Before, the normal's force feedback within reach hid only three quarters of its 125 kg, the pen
    rang on the plate (damping ratio 0.06) and the desired impedance itself let go of the receding plate: 1.84
    mm, in contact 24% of the time, 61.6 N. With the surface observed (SurfaceObserver), the arm's own mass fed
    forward, the pen damped on the surface and the 1 kHz loop's impedance kept: 0.55 mm, 97%, 11 N (16 s, the
    plate moving throughout: until stop 27 the setup's start and stop never reached the plate)."""
    bus = BusTiming(rate=50.0, ft_delay=0.003, command_delay=0.020)
    m = impedance_run(ARM, CircleSetup(plate="sine", rate=50.0, bus=bus, plate_start=0.0, plate_stop=20.0))
    assert m["rms_error_mm"] < 2.0, m["rms_error_mm"]
    assert m["contact_fraction"] > 0.95, m["contact_fraction"]
    assert m["max_force"] < 30.0, m["max_force"]


def test_the_surface_fit_survives_a_candidate_whose_normal_equations_are_singular() -> None:
    """A candidate frequency whose columns coincide on the samples (here 0 rad/s: its cosine is the constant)
    made np.linalg.solve raise and stopped the run (the 50 Hz circle's short contacts met one); it is now fitted
    by least squares and the other candidates are scored as before."""
    T = np.linspace(5.0, 7.0, 200)
    S = 0.01 * np.sin(2.0 * T)
    train = np.arange(200) < 150
    errs = SurfaceObserver._held_out_many(np.array([0.0, 2.0]), T, S, float(T.mean()), train, ~train, True)
    assert np.all(np.isfinite(errs)) and errs[1] < 1e-9 < errs[0]


def test_apply_cli(learned_IT, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    _, learn_dir = learned_IT
    code = main(["apply", str(learn_dir), "--plate", "still", "--probe", "0", "--out", str(tmp_path), "--json"])
    assert code == 0
    d = json.loads(capsys.readouterr().out)
    assert d["strokes"] >= 2
    assert main(["apply", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2


def test_estimated_normal_keeps_the_targets_on_a_tilted_plate(learned_IT) -> None:  # type: ignore[no-untyped-def]
    import math

    learned, _ = learned_IT
    # on exact sensing (--ideal): with the realistic default the estimated normal gives 1.27 mm in-plane RMS
    known = apply(ARM, learned, ApplySetup(Still(), probe=5.0, tilt=math.radians(20.0)), backend=EXACT)
    est = apply(
        ARM, learned, ApplySetup(Still(), probe=5.0, tilt=math.radians(20.0), estimate_normal=True), backend=EXACT
    )
    assert est["normal_error_deg_final"] < 1.0 and known["normal_error_deg_final"] == pytest.approx(20.0, abs=0.1)
    assert known["inplane_rms_mm"] > 1.0  # told the wrong normal, the pen slides across the tilted plate
    assert est["inplane_rms_mm"] < 1.0 and est["force_rms_error_pct"] < 12.0


def _quiet_run(n: int = 8000) -> dict[str, np.ndarray]:
    """A crafted run that meets every target: two strokes pressed exactly as referenced, a gentle first touch."""
    t = np.arange(n) * 0.001
    f_ref = np.where(((t > 2.0) & (t < 3.5)) | ((t > 5.0) & (t < 6.5)), 2.5, 0.0)
    f = f_ref.copy()
    closing = np.zeros(n)
    closing[1990:2000] = 0.004  # the first touch at 4 mm/s
    return {"t": t, "p": np.zeros((n, 3)), "f": f, "f_ref": f_ref, "closing": closing}


def _metrics(r: dict[str, np.ndarray]) -> dict:  # type: ignore[type-arg]
    ft = FirstTouch(ContactModel(10_000.0, 100.0, 0.0), 120.0, 3.6, 0.001, press=1.0)
    return metrics_for(
        r["t"], r["p"], r["p"], r["f"], r["f_ref"], np.array([0, 1.0, 0]), closing_speed=r["closing"], first_touch=ft
    )


def test_a_spike_during_the_approach_is_counted() -> None:
    """The stroke figures cannot see a spike before the first stroke (its reference is zero there): the
    whole-run figures must, and the run must fail."""
    quiet = _metrics(_quiet_run())
    assert quiet["targets_met"], missed_targets(quiet)
    r = _quiet_run()
    r["f"][1000:1057] = 34.0  # 57 ms at 34 N while hovering, 1 s before the first stroke (f_ref = 0)
    r["closing"][998:1000] = 0.045
    m = _metrics(r)
    for name in ("inplane_rms_mm", "force_rms_error_pct", "recontact_peak_ratio", "out_of_contact_pct"):
        assert m[name] == quiet[name]  # the stroke figures are blind to it
    assert m["peak_force_N"] == pytest.approx(34.0) and m["peak_force_time_s"] == pytest.approx(1.0)
    assert m["first_touch"]["peak_N"] == pytest.approx(34.0)
    assert m["force_rms_error_all_pct"] > quiet["force_rms_error_all_pct"] + 10.0  # the whole-run figure sees it
    assert m["first_touch"]["closing_speed_mm_s"] == pytest.approx(45.0)
    assert {"peak_force_N", "first_touch_peak_N", "first_touch_bound_ratio"} <= set(missed_targets(m))
    assert not m["targets_met"]


def test_the_first_touch_has_its_bound_at_the_loops_whole_reaction_beside_the_one_period_one() -> None:
    """A 60 mm/s first touch through a bus-like loop (250 Hz, 2 + 2 ms, 1 ms of jitter): beside the bound the
    target is judged by (one control period of reaction), the least peak at the loop's whole reaction (the period
    and the delays), which is above 10 N there: no controller meets the 10 N target at that speed on that loop.
    The targets are unchanged: the run still misses them."""
    r = _quiet_run()
    r["closing"][1990:2000] = 0.060
    r["f"][2000:2030] = 12.5
    cm = ContactModel(10_000.0, 100.0, 0.0)
    ft = FirstTouch(cm, 120.0, 3.6, 0.004, press=1.0, delay=0.005)
    m = metrics_for(
        r["t"], r["p"], r["p"], r["f"], r["f_ref"], np.array([0, 1.0, 0]), closing_speed=r["closing"], first_touch=ft
    )
    first = m["first_touch"]
    assert first["bound_N"] == pytest.approx(first_touch_bound(0.06, cm, 120.0, 3.6, 0.004))
    assert first["bound_at_delay_N"] == pytest.approx(first_touch_bound(0.06, cm, 120.0, 3.6, 0.009))
    assert first["bound_N"] < 10.0 < first["bound_at_delay_N"] < first["peak_N"]
    assert first["bound_at_delay_reaction_ms"] == pytest.approx(9.0)
    assert "first_touch_peak_N" in missed_targets(m) and not m["targets_met"]
    assert "bound_at_delay_N" not in _metrics(_quiet_run())["first_touch"]  # no delay: one bound


def test_the_first_touch_is_judged_by_its_bound_and_every_touch_after_it_as_a_re_contact() -> None:
    """Where the pen finds the plate the task's clock resumes, so the first stroke begins inside the first touch:
    that impact is held to its bound (and the whole-run peak), not counted again as the stroke's touch-down; the
    0.3 s after it, and every later touch-down, are still the stroke figure's."""
    r = _quiet_run()
    r["f"][2001:2030] = 6.0  # the first touch: an impact at 45 mm/s as the first stroke begins
    r["closing"][1990:2001] = 0.045
    m = _metrics(r)
    assert m["first_touch"]["peak_N"] == pytest.approx(6.0) and m["peak_force_N"] == pytest.approx(6.0)
    assert m["recontact_peaks"][0] == pytest.approx(1.0)  # the first stroke after its first touch: as referenced
    assert m["force_rms_error_pct"] > 0.5  # its samples still count in the strokes' force RMS
    r["f"][2350:2360] = 6.0  # a spike in the 0.3 s after the first touch's window: the stroke figure's
    assert _metrics(r)["recontact_peaks"][0] == pytest.approx(2.4)
    r = _quiet_run()
    r["f"][2001:2030] = 6.0
    r["f_ref"][2100:2200] = 0.0  # the reference's first 0.1 s a stroke of its own (a taught touch-down's blip)
    r["f"][2100:2200] = 0.3  # in light contact throughout
    m = _metrics(r)
    assert m["recontact_peaks"] == pytest.approx([1.0, 1.0])  # the blip's touch-down is the first touch itself
    r = _quiet_run()
    r["f"][5001:5030] = 6.0  # the same impact at the second stroke's touch-down: a later contact
    m = _metrics(r)
    assert m["recontact_peaks"][1] == pytest.approx(2.4) and m["later_contact_peak_ratio"] == pytest.approx(2.4)
    assert {"recontact_peak_ratio", "later_contact_peak_ratio"} <= set(missed_targets(m))


def test_a_later_contact_is_judged_sample_by_sample_by_the_reference_of_the_stroke_it_is_in() -> None:
    """A touch-down into a light stroke (1 N) that stays on the plate through a short dip of the reference into a
    heavy stroke (4 N): every sample as referenced, so no later contact is over its reference. Judged by the light
    stroke alone (as before) the heavy stroke's press in the touch-down's 0.3 s was a 4x touch-down (a hil demo:
    4.19x for a lift of 30 ms at a dip between two strokes). A real spike in the light stroke is still counted."""
    r = _quiet_run()
    r["f_ref"][5000:5150] = 1.0
    r["f_ref"][5150:5200] = 0.0  # the dip: the pen stays on the plate (0.3 N)
    r["f_ref"][5200:6500] = 4.0
    r["f"] = r["f_ref"].copy()
    r["f"][5150:5200] = 0.3
    m = _metrics(r)
    assert m["later_contact_peak_ratio"] == pytest.approx(1.0)
    assert m["later_contact_worst"]["peak_N"] == pytest.approx(4.0)  # the window's force, as before
    assert m["targets_met"], missed_targets(m)
    r["f"][5050:5060] = 2.5  # a spike in the light stroke: 2.5x its reference
    m = _metrics(r)
    assert m["later_contact_peak_ratio"] == pytest.approx(2.5)
    assert m["later_contact_worst"]["reference_N"] == pytest.approx(1.0)
    assert "later_contact_peak_ratio" in missed_targets(m)


@pytest.mark.parametrize(
    ("noise_um", "held_out_um", "trusted"),
    [(10.0, 100.0, True), (10.0, 200.0, False), (100.0, 200.0, True), (100.0, 400.0, False), (200.0, 250.0, False)],
)
def test_the_plate_model_on_noisy_samples_is_trusted_while_it_predicts_as_well_as_it_fits(
    noise_um: float, held_out_um: float, trusted: bool
) -> None:
    """The sinusoid's trust (SurfaceObserver._accept): on clean samples its held-out prediction must be within
    max_residual (150 um) as before; on samples as noisy as the hil stack's loaded 100 Hz loop made them (70-100 um)
    within HELD_OUT_NOISE (2.5) times its own residual, so that the right model is not dropped for the samples' noise
    (a hil demo lost its plate model for the last letter and struck the plate at 22 N); a model that predicts far
    worse than it fits, or samples beyond max_residual, are not trusted."""
    rng = np.random.default_rng(3)
    T = np.arange(0.0, 8.0, 0.01)
    S = 0.03 * np.sin(2.0 * T) + rng.normal(0.0, noise_um * 1e-6, T.shape)
    ob = SurfaceObserver(ContactModel(10_000.0, 100.0, 0.40), 0.01)
    ob._accept(T, S, float(T.mean()), float(T[-1] - T[0]), 2.0, held_out_um * 1e-6, drift=False)
    assert ob.residual == pytest.approx(noise_um * 1e-6, rel=0.15)
    assert ob.confident is trusted


class MeasuredOnly(Robot):
    """A robot that exposes only what the real arm measures: read, write, step (no truth channels)."""

    def __init__(self, inner: SimRobot) -> None:
        self._inner = inner
        self.dt = inner.dt

    def read(self) -> State:
        return self._inner.read()

    def write(self, command: Command) -> None:
        self._inner.write(command)

    def step(self) -> None:
        self._inner.step()


def test_hybrid_and_the_surface_observer_read_no_simulator_truth(learned_IT) -> None:  # type: ignore[no-untyped-def]
    from itech_arm.run.loop import Log, run

    learned, _ = learned_IT
    arm = ARM
    ref = TaskReference.from_joints(arm, learned["t"], learned["q"], learned["qd"])
    f_ref = condition_reference(learned["f_learned"], 1000.0)
    cm = ContactModel(10_000.0, 100.0, 0.40)
    n = 6000  # through the first touch and the first stroke's beginning

    def commands(robot_of: type | None) -> np.ndarray:
        sim = SimRobot(arm, SceneConfig(), plate_motion=Sine(), q0=learned["q"][0], seed=4)
        robot: Robot = sim if robot_of is None else robot_of(sim)
        if robot_of is not None:  # poison the truth: any use of it would change the run or raise
            sim.truth = None  # type: ignore[assignment, method-assign]
            sim.contact_force = None  # type: ignore[assignment, method-assign]
            sim.plate_displacement = None  # type: ignore[assignment, method-assign]
            sim.plate_normal = None  # type: ignore[assignment, method-assign]
        ctrl = Hybrid(arm, ref, f_ref, cm)
        log = Log.allocate(n)
        run(robot, ctrl, n, log=log)
        assert ctrl.observer.ever_touched
        return log.command[: log.n].copy()

    np.testing.assert_array_equal(commands(None), commands(MeasuredOnly))


def test_the_task_waits_at_the_first_touch_while_the_pen_brakes(learned_IT) -> None:  # type: ignore[no-untyped-def]
    """The task's clock stops while the pen looks for the plate and stays stopped for the first ``brake_time`` of
    the contact: the first stroke begins on a braked contact, not inside the impact."""
    from itech_arm.run.loop import Log, run

    learned, _ = learned_IT
    ref = TaskReference.from_joints(ARM, learned["t"], learned["q"], learned["qd"])
    f_ref = condition_reference(learned["f_learned"], 1000.0)
    sim = SimRobot(ARM, SceneConfig(), plate_motion=Sine(amplitude=0.02, omega=3.0), q0=learned["q"][0], seed=4)
    ctrl = Hybrid(ARM, ref, f_ref, ContactModel(10_000.0, 100.0, 0.40))
    log = Log.allocate(9000)
    run(sim, ctrl, 9000, log=log)
    assert np.isfinite(ctrl.first_touch_time)
    t, k = log.t[: log.n], log.diagnostic("reference_index")
    touch = int(np.searchsorted(t, ctrl.first_touch_time))
    held = k[touch : touch + int(ctrl.gains.brake_time / 0.001) - 1]
    assert len(held) > 90 and np.all(held == k[touch])  # where the pen found the plate
    assert k[touch + int(ctrl.gains.brake_time / 0.001) + 5] > k[touch]  # and then the task goes on


def test_the_observer_drops_a_model_that_stops_predicting() -> None:
    cm = ContactModel(10_000.0, 100.0, 0.40)
    ob = SurfaceObserver(cm, 0.001)
    rng = np.random.default_rng(1)
    dropped_at = None
    for k in range(16000):
        t = k * 0.001
        if t < 8.0:  # one sinusoid: the model locks
            s, sd = 0.02 * np.sin(2.0 * t), 0.04 * np.cos(2.0 * t)
        else:  # then a second one joins in: the model stops predicting
            s = 0.02 * np.sin(2.0 * t) + 0.01 * np.sin(4.7 * (t - 8.0))
            sd = 0.04 * np.cos(2.0 * t) + 0.047 * np.cos(4.7 * (t - 8.0))
        ob.observe(t, 0.40 + s + 2.5e-4, sd, 2.5 + rng.normal(0, 0.03))
        if t == 7.5:
            assert ob.confident and ob.mode == "model"
        if t > 8.0 and dropped_at is None and not ob.confident:
            dropped_at = t
    assert dropped_at is not None and dropped_at < 8.5  # noticed within half a second
    assert ob.fallbacks >= 1
    s_pred, _, _ = ob.predict(16.0)  # the tracker follows the surface while touching
    assert s_pred == pytest.approx(0.02 * np.sin(32.0) + 0.01 * np.sin(4.7 * 8.0), abs=2e-4)


def test_first_touch_of_an_unknown_moving_plate_without_a_probe(learned_IT) -> None:  # type: ignore[no-untyped-def]
    learned, _ = learned_IT
    m = apply(ARM, learned, ApplySetup())
    ft = m["first_touch"]
    assert ft["touched"] and ft["peak_N"] <= 10.0 and ft["bound_ratio"] <= 1.5 and ft["approach_s"] <= 10.0
    assert m["later_contact_peak_ratio"] <= 2.0 and m["peak_force_N"] <= 10.0
    assert m["inplane_rms_mm"] < 1.0 and m["force_rms_error_pct"] < 10.0


def test_hybrid_through_a_bus_of_250_hz_with_delays_and_jitter(learned_IT) -> None:  # type: ignore[no-untyped-def]
    learned, _ = learned_IT
    bus = BusTiming(rate=250.0, ft_delay=0.002, command_delay=0.002, jitter=0.001, seed=1)
    m = apply(ARM, learned, ApplySetup(probe=5.0, bus=bus))
    assert m["bus"]["rate_hz"] == 250.0
    assert m["inplane_rms_mm"] < 1.0 and m["force_rms_error_pct"] < 10.0
    assert m["later_contact_peak_ratio"] <= 2.0 and m["recontact_peak_ratio"] <= 2.0
    assert m["first_touch"]["bound_ratio"] <= 1.5


def test_apply_replays_a_recorded_plate_motion(learned_IT, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    _, learn_dir = learned_IT
    t = np.arange(0.0, 40.0, 0.01)
    y = 0.02 * np.sin(1.3 * t) + 0.01 * np.sin(3.0 * t)  # two sinusoids: up to 56 mm/s
    csv = tmp_path / "plate.csv"
    csv.write_text("t,y\n" + "\n".join(f"{a:.3f},{b:.6f}" for a, b in zip(t, y, strict=True)) + "\n")
    code = main(["apply", str(learn_dir), "--plate", str(csv), "--out", str(tmp_path / "o"), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert d["plate"]["kind"] == "recorded" and d["targets"]["force_rms_error_pct"]["limit"] == 15.0
    assert d["force_rms_error_pct"] <= 15.0 and d["inplane_rms_mm"] <= 1.0
    assert code == (0 if d["targets_met"] else 1)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,pos\n0,0\n")
    assert main(["apply", str(learn_dir), "--plate", str(bad), "--out", str(tmp_path / "b")]) == 2
    assert "columns t (s) and y (m)" in capsys.readouterr().err


def test_the_estimated_normal_on_realistic_sensing(learned_IT) -> None:  # type: ignore[no-untyped-def]
    import math

    learned, _ = learned_IT
    # the realistic default: the sensor's drift since the tare tilts the force direction by |drift| / f (about 1
    # deg at 2.5 N); ForceLine takes that offset out and positions along the normal are taken about the task's
    # pivot. Before: 1.27 mm in-plane RMS on this plate (measured 0.074 mm after)
    m = apply(ARM, learned, ApplySetup(Still(), probe=5.0, tilt=math.radians(20.0), estimate_normal=True))
    assert m["normal_error_deg_final"] < 1.0
    assert m["inplane_rms_mm"] < 1.0 and m["force_rms_error_pct"] < 10.0


@settings(max_examples=40, deadline=None)
@given(
    tilt=st.floats(-0.6, 0.6),
    azimuth=st.floats(0.0, 2.0 * 3.14159),
    offset=st.tuples(*[st.floats(-0.3, 0.3)] * 3),
    mean=st.floats(1.0, 5.0),
    spread=st.floats(0.6, 1.5),  # (the press varies by about half this, standard deviation)
)
def test_force_line_finds_the_sensor_offset_across_any_normal(
    tilt: float, azimuth: float, offset: tuple[float, float, float], mean: float, spread: float
) -> None:
    n = np.array([np.sin(tilt) * np.cos(azimuth), np.cos(tilt), np.sin(tilt) * np.sin(azimuth)])
    b = np.array(offset)
    line = ForceLine()
    rng = np.random.default_rng(0)
    for k in range(5000):  # a press varying over 5 s, with the sensor's noise
        f = mean + spread * np.sin(2.0 * k * 1e-3) * np.cos(0.7 * k * 1e-3)
        line.add(-f * n + b + rng.normal(0.0, 0.01, 3), f + float(b @ n), 1e-3)
    expected = b - (b @ n) * n
    got = line.offset(n)
    assert abs(float(got @ n)) < 1e-12  # along the normal an offset and a press look alike: none is claimed
    assert np.linalg.norm(got - expected) < 0.01
    # the direction of the readings, the offset taken out, is the normal
    F = -mean * n + b - got
    assert np.degrees(np.arccos(min(1.0, float(-F @ n) / np.linalg.norm(F)))) < 0.3


def test_force_line_claims_no_offset_from_a_steady_press() -> None:
    n = np.array([0.0, 1.0, 0.0])
    line = ForceLine()
    for _ in range(5000):
        line.add(-2.5 * n + np.array([0.1, 0.0, 0.0]), 2.5, 1e-3)
    assert np.array_equal(line.offset(n), np.zeros(3))  # one force: the line's direction is unknown


def test_force_line_moves_with_the_sensors_zero_at_once() -> None:
    """When the sensor's zero is re-measured (the readings to come lower by delta), the line's offset drops by
    delta's part across the normal at once, and the readings that follow agree with it (it stays put)."""
    n = np.array([0.0, np.sin(0.3), np.cos(0.3)])
    b = np.array([0.08, -0.05, 0.02])
    delta = np.array([0.05, 0.03, -0.01])
    line = ForceLine()
    k = 0
    for k in range(4000):
        f = 2.5 + np.sin(0.01 * k)
        line.add(-f * n + b, f, 1e-3)
    line.offset(n)
    line.shift(delta)
    across = (b - delta) - float((b - delta) @ n) * n
    np.testing.assert_allclose(line.offset(n), across, atol=1e-6)
    for k in range(4000, 4500):  # the readings after the new zero: the same line, lowered
        f = 2.5 + np.sin(0.01 * k)
        line.add(-f * n + b - delta, f, 1e-3)
    np.testing.assert_allclose(line.offset(n), across, atol=1e-6)


def test_the_observer_predicts_the_plate_at_rest_before_any_touch() -> None:
    ob = SurfaceObserver(ContactModel(10_000.0, 100.0, 0.4), 0.001)
    ob.set_pivot(np.array([0.1, 0.4, 0.2]))
    for k in range(50):  # hovering: no force
        ob.observe(k * 1e-3, 0.41, 0.0, 0.0, np.array([0.1, 0.41, 0.2]))
    assert ob.predict(0.05) == (0.0, 0.0, 0.0)  # (was -inf: the range seen was still empty)


def test_a_tilted_moving_plate_with_the_normal_estimated(learned_IT) -> None:  # type: ignore[no-untyped-def]
    import math

    learned, _ = learned_IT
    # on exact sensing (--ideal): with the realistic default the in-plane RMS is 1.12 mm (target 1 mm)
    m = apply(ARM, learned, ApplySetup(probe=5.0, tilt=math.radians(20.0), estimate_normal=True), backend=EXACT)
    assert m["normal_error_deg_final"] < 1.0
    assert m["inplane_rms_mm"] < 1.0 and m["force_rms_error_pct"] < 10.0 and m["later_contact_peak_ratio"] <= 2.0


def test_the_apply_setup_is_checked_when_made_in_domain_words() -> None:
    import math

    for kwargs, words in (
        ({"probe": -1.0}, "the probe must be 0-60 s, got -1 s"),
        ({"tilt": math.radians(95.0)}, "the plate's tilt must be above -90 and below 90 deg"),
        ({"reference_update": "magic"}, "the reference update must be predict or eq38"),
        ({"probe_force": 0.0}, "the probe's press force must be above 0"),
        ({"seed": -3}, "the simulator's seed must be"),
    ):
        with pytest.raises(ValueError, match="^" + words.replace("(", r"\(").replace(")", r"\)")) as e:
            ApplySetup(**kwargs)  # type: ignore[arg-type]
        assert "--" not in str(e.value)  # no flag names below the command line


def test_the_command_line_checks_the_plate_as_the_plate_does() -> None:
    from itech_arm.sim import plate
    from itech_arm.tasks import ranges

    assert ranges.PLATE_AMPLITUDE == plate.SINE_AMPLITUDE and ranges.PLATE_FREQUENCY == plate.SINE_FREQUENCY
    assert ranges.PLATE_PHASE == plate.SINE_PHASE


def test_the_contact_study_runs_its_cases_as_every_study_does(learned_IT, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """``study contact`` through run/cases.py (as every study): a row per case, the summary on disk, the count of
    cases meeting every target following the rows."""
    import shutil

    from itech_arm.tasks.contact_study import ContactCase, learned_path, study_contact

    _, out = learned_IT
    shutil.copytree(out, learned_path(tmp_path, "word").parent)  # the study's learned task: "IT"
    cases = [ContactCase("late_ft", amplitude=0.005, ft_delay=0.004)]
    seen: list[str] = []
    d = study_contact(ARM, out=tmp_path, sweep="delays", cases=cases, workers=1, on_case=lambda r: seen.append(
        r["case"]["name"]))  # fmt: skip
    assert seen == ["late_ft"] and [r["case"]["name"] for r in d["rows"]] == seen
    on_disk = json.loads((tmp_path / "study_contact_delays.json").read_text())
    assert on_disk["cases"] == 1 and on_disk["rows"][0]["case"]["ft_delay"] == 0.004
    assert d["cases_meeting_every_target"] == sum(1 for r in d["rows"] if not r["missed"])
    assert all(np.isfinite(r["inplane_rms_mm"]) and r["first_touch_peak_N"] > 0 for r in d["rows"])
    row = d["rows"][0]  # the 4 ms of F/T delay: the least peak at the loop's whole reaction is above the bound's
    assert row["first_touch_bound_at_delay_N"] > row["first_touch_bound_N"]


def test_the_contact_study_runs_a_sweep_through_a_bus_like_loop(learned_IT, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    """``--rate --ft-delay --command-delay --jitter`` put every case of the plates sweep on that loop; the
    delays sweep, which sets its own, refuses them (exit 2, one line)."""
    import shutil

    from itech_arm.cli.main import main
    from itech_arm.tasks.contact_study import learned_path

    _, out = learned_IT
    shutil.copytree(out, learned_path(tmp_path, "word").parent)
    bus = ["--rate", "250", "--ft-delay", "2", "--command-delay", "2", "--jitter", "1"]
    code = main(["study", "contact", "--sweep", "plates", "--shapes", "word", "--case", "word 10 mm 4 rad/s phase 0",
                 *bus, "--out", str(tmp_path), "--json"])  # fmt: skip
    assert code in (0, 1)
    row = json.loads((tmp_path / "study_contact_plates.json").read_text())["rows"][0]
    assert row["case"]["rate"] == 250.0 and row["case"]["ft_delay"] == 0.002 and row["case"]["jitter"] == 0.001
    assert row["first_touch_bound_at_delay_N"] > row["first_touch_bound_N"]
    capsys.readouterr()
    assert main(["study", "contact", "--sweep", "delays", *bus, "--out", str(tmp_path)]) == 2
    assert "the delays sweep sets its own loop" in capsys.readouterr().err
