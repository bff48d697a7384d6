"""The compiled per-tick kernels against the plain numpy they replace, to 1e-12 (issue 16).

Each controller runs once in closed loop on the simulator; the states it saw (perturbed, so that every branch
is taken: saturation, contact, the Euler branch) are replayed into a compiled and a plain (``compiled=False``)
instance, which must give the same commands and diagnostics. The simulator's data path (one compiled call per
tick, MuJoCo stepped from numba) must give the same records as the same path through the Python bindings, and
the loop's fused path the same log as its step-by-step path.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from itech_arm import Arm
from itech_arm.compiled import kernel
from itech_arm.control import ComputedTorque, gains_for_bandwidth, hybrid, reference_from, surface
from itech_arm.control import task_space as ts_mod
from itech_arm.control.actuation import (
    FrictionCompensation,
    TorqueLimits,
    actuate,
    actuate_plain,
    actuation_parameters,
)
from itech_arm.control.compensation import ToolCompensation
from itech_arm.control.hybrid import Delays, Hybrid, Phase, friction_rate
from itech_arm.control.impedance import Impedance, ImpedanceGains
from itech_arm.control.reference import TaskReference
from itech_arm.control.surface import ContactModel
from itech_arm.control.teaching import Stage1, Stage2
from itech_arm.kinematics import euler
from itech_arm.robot import Command, Controller, Mode, State
from itech_arm.run.loop import Log, run
from itech_arm.sim import PlateConfig, SceneConfig, SensorConfig, SimRobot, Sine
from itech_arm.trajectory import plan

ARM = Arm.default()
TICKS = 500
finite = st.floats(-50.0, 50.0, allow_nan=False)
vec6 = arrays(np.float64, 6, elements=finite)


def _pressing(compiled: bool = True, motion: Sine | None = None, sensor: SensorConfig | None = None) -> SimRobot:
    """The pen half a millimetre into the plate, which moves (1 mm at 2 rad/s unless told)."""
    T = ARM.fk(ARM.home)
    T[1, 3] = 0.4005
    return SimRobot(
        ARM,
        SceneConfig(plate=PlateConfig()),
        plate_motion=motion or Sine(amplitude=0.001, omega=2.0),
        sensor=sensor,
        q0=ARM.ik(T),
        seed=3,
        compiled=compiled,
    )


def _reference() -> TaskReference:
    t = np.arange(TICKS + 1) / 1000.0
    q0 = _pressing().read().q.copy()
    w = np.arange(1, 7)
    Q = q0[None] + 0.02 * np.sin(np.outer(t, w))
    return TaskReference.from_joints(ARM, t, Q, 0.02 * np.cos(np.outer(t, w)) * w)


def _replay_agrees(make: Callable[[bool], Controller], scale_noise: float = 0.5) -> None:
    sim = _pressing()
    log = Log.allocate(TICKS)
    run(sim, make(True), TICKS, log=log)
    fast, plain = make(True), make(False)
    rng = np.random.default_rng(7)
    for k in range(TICKS):
        s = State(
            float(log.t[k]),
            log.q[k] + rng.normal(0.0, 1e-3, 6),
            log.qd[k] + rng.normal(0.0, 1e-2, 6),
            log.wrench[k] + rng.normal(0.0, scale_noise, 6),
        )
        a = fast.update(s).value.copy()
        b = plain.update(s).value
        scale = max(1.0, float(np.abs(b).max()))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * scale, err_msg=f"tick {k}")
        for name in fast.diagnostics.dtype.names or ():
            np.testing.assert_allclose(fast.diagnostics[name], plain.diagnostics[name], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(fast.saturation.torque, plain.saturation.torque)  # type: ignore[attr-defined]


def test_eq28_kernels_equal_plain() -> None:
    q = _pressing().read().q.copy()
    path = plan([q, q + 0.2], vmax=ARM.description.velocity_limits, amax=ARM.description.acceleration_limits)
    kp, kd = gains_for_bandwidth(50.0)
    for reference in (reference_from(path.sample(1000.0)), reference_from(path)):
        for friction in (False, True):
            for coriolis in (False, True):
                _replay_agrees(
                    lambda c, r=reference, f=friction, co=coriolis: ComputedTorque(
                        ARM, r, kp, kd, friction=f, coriolis=co, compiled=c
                    )
                )


def test_eq29_kernel_equals_plain() -> None:
    _replay_agrees(lambda c: Stage1(ARM, compiled=c))


@pytest.mark.parametrize("compensate", [True, False])
def test_eq30_33_kernels_equal_plain(compensate: bool) -> None:
    ref = _reference()
    _replay_agrees(lambda c: Stage2(ARM, ref, 1.0, compensate_contact=compensate, compiled=c))


@pytest.mark.parametrize("hold", [None, 0.0005])
def test_eq30_33_kernels_equal_plain_behind_a_bus(hold: float | None) -> None:
    """Stage 2 predicting across a command delay, and with ``hold`` its friction at the recording's joint rate:
    the compiled tick against numpy (the chain's one-pass tick once compensated the friction at the predicted
    encoders' rate there, a merge's slip: stage 2 at 100 Hz + 10 ms went 1.50 -> 3.36% on seed 2)."""
    ref = _reference()
    _replay_agrees(lambda c: Stage2(ARM, ref, 1.0, command_delay=0.002, hold=hold, compiled=c))


def test_eq41_kernel_equals_plain() -> None:
    x0 = _reference().x[0]
    gains = ImpedanceGains.compliant_along()
    _replay_agrees(lambda c: Impedance(ARM, lambda t: (x0, np.zeros(6)), gains, compiled=c))


def native_library_missing() -> bool:
    """Whether Pinocchio's native library cannot be had here (no compiler: the controllers keep the binding)."""
    from itech_arm.dynamics import native

    try:
        native.library()
    except native.NativeUnavailableError:
        return True
    return False


def _hybrid(compiled: bool, **options: object) -> Hybrid:
    """Hybrid on the test's reference, pressing 2.5 N but lifting for 80 ms every 250 ms (the position law, the
    sensor re-bias and the approach run too)."""
    ref = _reference()
    f_ref = np.where((np.arange(len(ref.t)) % 250) < 170, 2.5, 0.0)
    return Hybrid(ARM, ref, f_ref, ContactModel(10_000.0, 100.0, 0.40), compiled=compiled, **options)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "options",
    [{}, {"estimate_normal": True}, {"delays": Delays(sensor=0.002, command=0.002)}, {"reference_update": "eq38"}],
    ids=["default", "estimated normal", "delays", "eq38"],
)
def test_eq34_38_kernels_equal_plain(options: dict[str, object]) -> None:
    """Hybrid's compiled tick (hybrid_sensed, hybrid_acceleration, hybrid_actuate, hybrid_record) gives the
    commands and diagnostics of its numpy tick (update_plain) on the replayed states."""
    _replay_agrees(lambda c: _hybrid(c, **options), scale_noise=0.2)


@pytest.mark.parametrize(
    "options",
    [
        {}, {"delays": Delays(sensor=0.003, command=0.002)}, {"reference_update": "eq38"}, {"estimate_normal": True},
        {"dt": 0.01, "delays": Delays(sensor=0.004, command=0.012)},
    ],
    ids=["default", "delays", "eq38", "estimated normal", "slow loop"],
)  # fmt: skip
def test_eq34_38_closed_loop_compiled_equals_plain_bit_for_bit(
    options: dict[str, object], block_ticks: list[int]
) -> None:
    """In closed loop on the simulator over 1,500 ticks (touch-down, pressing, no force asked for 80 ms every
    250 ms: the position law; the observer's samples and refits, its tracker's ring grown), the compiled and the numpy
    tick give the same log, bit for bit: the whole tick on Pinocchio's C++ inside the simulator's compiled block of
    ticks (hybrid_native_tick_at through stepping.ticks_from, leaving the observer's lists and refits, the clipped
    joints and the re-bias to Python), the whole compiled tick on the robot's own arrays through Pinocchio's binding
    (native=False: hybrid_tick_at, hybrid_normal_at, hybrid_finish_state_at, hybrid_log_at; with delays the commands
    in flight), and with the normal estimated the compiled tick whose observer and normal axis stay Python; on a
    slow loop (a 10 ms period, 12 + 4 ms of delay) the first touch let go of from its peak
    (ForceGains.touch_release)."""
    blocks = block_ticks
    logs = []
    for compiled, native in ((True, True), (True, False), (False, False)):
        sim = _pressing()
        log = Log.allocate(1500)
        ctrl = _hybrid(compiled, native=native, **options)
        ctrl.observer.recent._ring = np.zeros((16, 2))  # (small: the compiled tick's ring grows, OBS_ROOM)
        run(sim, ctrl, 1500, log=log)
        logs.append((log, ctrl))
        if native:
            in_blocks, blocks[:] = sum(blocks), []
    assert not blocks  # (native=False and the numpy tick: tick by tick)
    (b, cb) = logs[-1]
    for a, ca in logs[:-1]:
        np.testing.assert_array_equal(a.rows, b.rows)
        np.testing.assert_array_equal(a.diagnostics, b.diagnostics)
        np.testing.assert_array_equal(ca.saturation.torque, cb.saturation.torque)
        state = np.r_[0 : hybrid.HS_H, hybrid.HS_TOUCH_PEAK : len(ca._hs)]  # (not the tick's own numbers)
        np.testing.assert_array_equal(ca._hs[state], cb._hs[state])  # the clock, the phase, the laws', the commands
        np.testing.assert_array_equal(ca.observer._ob[: surface.OB_SAMPLE_TS], cb.observer._ob[: surface.OB_SAMPLE_TS])
        assert ca.observer._sample_t == cb.observer._sample_t
        assert ca.observer.ever_touched and len(ca.observer._sample_t) > 40 and ca.observer._last_fit > 0.0
        assert (ca._fast is not None) is not options.get("estimate_normal", False)  # (the path this case is about)
        assert len(ca.observer.recent._ring) > 16
        assert (ca.touch_peak > ca.touch_force) is ("dt" in options)  # (a slow loop lets go of its first touch)
    ca = logs[0][1]
    if ca._native_tick is not None:  # (the library built: the native tick ran most of the loop in blocks)
        assert in_blocks > 1200, in_blocks
        assert not options.get("estimate_normal", False)
    else:
        assert options.get("estimate_normal", False) or native_library_missing()
        assert in_blocks == 0


def test_eq34_38_a_lift_between_strokes_through_the_native_block_is_the_plain_loop() -> None:
    """Two strokes with the pen lifted 4 mm off the plate between them (no force asked for 1.2 s): the pen hangs
    free, the sensor's offset is re-measured (SensorRebias: the native tick leaves that to Python, NATIVE_REBIAS,
    and takes the new offset at the next tick) and the second stroke presses with it. The native tick inside the
    simulator's block of ticks, the binding's tick and numpy's give the same log, bit for bit."""
    T = ARM.fk(ARM.home)
    T[1, 3] = 0.4005
    q_press = ARM.ik(T)
    T[1, 3] = 0.396
    q_lift = ARM.ik(T)
    n = 3200
    t = np.arange(n + 1) / 1000.0
    up = np.clip((t - 1.0) / 0.3, 0.0, 1.0) - np.clip((t - 1.9) / 0.3, 0.0, 1.0)  # (a ramp up, a hold, a ramp down)
    s = 0.5 - 0.5 * np.cos(np.pi * up)
    rate = np.gradient(s, t)
    Q = q_press[None] + s[:, None] * (q_lift - q_press)[None]
    ref = TaskReference.from_joints(ARM, t, Q, rate[:, None] * (q_lift - q_press)[None])
    f_ref = np.where((t > 0.95) & (t < 2.25), 0.0, 2.5)
    logs = []
    for compiled, native in ((True, True), (True, False), (False, False)):
        ctrl = Hybrid(ARM, ref, f_ref, ContactModel(10_000.0, 100.0, 0.40), compiled=compiled, native=native)
        log = Log.allocate(n)
        run(_pressing(), ctrl, n, log=log)
        logs.append((log, ctrl))
        assert ctrl.rebias is not None and ctrl.rebias.moments >= 1  # (the offset re-measured while lifted)
    (b, cb) = logs[-1]
    for a, ca in logs[:-1]:
        np.testing.assert_array_equal(a.rows, b.rows)
        np.testing.assert_array_equal(a.diagnostics, b.diagnostics)
        np.testing.assert_array_equal(ca.rebias.offset, cb.rebias.offset)  # type: ignore[union-attr]
    free = logs[0][0].diagnostic("f_measured") < 0.1
    assert free[1200:1900].all() and not free[2600:].any()  # (lifted off, then pressing again)
    assert logs[0][1]._native_tick is not None or native_library_missing()


def test_a_failed_solve_inside_the_native_block_raises_numbas_error() -> None:
    """A NaN in the reference's second half makes Eq. 31's right-hand side NaN: numba's np.linalg.solve raised
    LinAlgError there. The allocation-free solve (lapack.solve6) reports it instead, and the tick raises the same
    error from Python: inside the simulator's compiled block (where a compiled callback cannot raise: the tick
    returns NATIVE_ERROR) as on the binding's path, after the same ticks, logged alike."""
    ended = []
    for native in (True, False):
        ctrl = _hybrid(True, native=native)
        ctrl.reference.samples[300:, 12:] = np.nan
        log = Log.allocate(1500)
        sim = _pressing()
        with pytest.raises(np.linalg.LinAlgError, match="infs or NaNs"):
            run(sim, ctrl, 1500, log=log)
        ended.append((log.n, log.rows[: log.n].copy(), ctrl._native_tick is not None))
        assert ctrl._hbuf[hybrid.HB_STATUS] == 0.0  # (reported once)
    (n, rows, blocked), (n2, rows2, _) = ended
    assert n == n2 and 250 < n < 400
    np.testing.assert_array_equal(rows, rows2)
    assert blocked or native_library_missing()


def test_solve6_is_numbas_solve_bit_for_bit() -> None:
    """lapack.solve6 (LAPACK's gesv as numba's np.linalg.solve calls it, on the caller's scratch) gives numba's
    solve's bits on random 6x6 systems, C-ordered, Fortran-ordered and transposed views; a non-finite matrix or
    right-hand side and a singular matrix set the status numba's errors correspond to (lapack.error)."""
    from itech_arm.control import lapack

    @kernel
    def numba_solve(J: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.linalg.solve(J, b)

    rng = np.random.default_rng(17)
    x, scratch, status = np.zeros(6), np.zeros(lapack.SCRATCH), np.zeros(1)
    for k in range(3000):
        J = rng.normal(size=(6, 6)) * 10.0 ** rng.uniform(-3, 3)
        J = (J, np.asfortranarray(J), J.T)[k % 3]
        b = rng.normal(size=6)
        lapack.solve6(J, b, x, scratch, status)
        assert status[0] == 0.0
        np.testing.assert_array_equal(x, numba_solve(J, b))
    for J, b, want in (
        (np.eye(6), np.r_[np.nan, np.zeros(5)], lapack.NOT_FINITE),
        (np.diag([1.0, 1.0, np.inf, 1.0, 1.0, 1.0]), np.ones(6), lapack.NOT_FINITE),
        (np.zeros((6, 6)), np.ones(6), lapack.SINGULAR),
    ):
        status[0] = 0.0
        lapack.solve6(J, b, x, scratch, status)
        assert status[0] == want
        with pytest.raises(np.linalg.LinAlgError) as e:
            numba_solve(J, b)
        assert str(e.value) == str(lapack.error(want))


def test_friction_rate_kernel_equals_plain() -> None:
    """The compiled friction rate (Hybrid's, while pressing) equals Hybrid._friction_rate."""
    ctrl = _hybrid(False)
    ctrl.phase = Phase.CONTACT
    rng = np.random.default_rng(11)
    q0 = _pressing().read().q
    out = np.empty(6)
    for _ in range(200):
        q, qd = q0 + rng.normal(0.0, 0.1, 6), rng.normal(0.0, 0.5, 6)
        ctrl.task_space.update(q, qd)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        a_n = float(rng.normal(0.0, 5.0))
        friction_rate(qd, ctrl.task_space.J, n, a_n, ctrl._reaction, out, ctrl._hbuf)
        np.testing.assert_allclose(out, ctrl._friction_rate(qd, 1, n, a_n), rtol=0, atol=1e-12)


def test_local_quadratic_kernels_equal_plain() -> None:
    """LocalQuadratic's compiled running sums (quadratic_add, quadratic_evaluate, on a ring that grows) give what
    LocalQuadraticPlain gives, over irregular samples with gaps (re-origins, the straight line, too few)."""
    rng = np.random.default_rng(4)
    fast, plain = surface.LocalQuadratic(min_samples=8), surface.LocalQuadraticPlain(min_samples=8)
    fast._ring = np.zeros((16, 2))  # (small, so that it grows)
    t = 0.0
    for k in range(6000):
        t += float(rng.choice([0.001, 0.0005, 0.002])) if k % 700 else 0.4  # a gap now and then
        y = 1e-3 * math.sin(2.0 * t) + float(rng.normal(0.0, 1e-6))
        fast.add(t, y)
        plain.add(t, y)
        assert fast.evaluate() == plain.evaluate(), k
        assert (fast.t_last, fast.span) == (plain.t_last, plain.span), k
        if k == 3000:
            fast.clear()
            plain.clear()
    assert len(fast._ring) > 16


@pytest.mark.parametrize("delay", [0.0, 0.003])
@pytest.mark.parametrize("surprise", [math.inf, 1e-3])
def test_the_observers_compiled_tick_equals_observe_plain(delay: float, surprise: float) -> None:
    """SurfaceObserver's compiled tick (observer_observe, the samples, drops and refits left to Python) against
    observe_plain on the same readings: a pen that touches a plate moving at 2 rad/s and lifts off now and then,
    with noise on the force, the plate stopping after 4 s (a trusted model the contact contradicts, with
    ``surprise``), a tracker ring small enough to grow, the tool's position given or not. Every state, the
    samples, the model and the predictions (observer_predict, observer_stale, against predict and stale) equal bit
    for bit at every tick."""
    cm = ContactModel(10_000.0, 100.0, 0.40)
    make = lambda c: surface.SurfaceObserver(cm, 0.001, sensor_delay=delay, surprise=surprise, compiled=c)  # noqa: E731
    fast, plain = make(True), make(False)
    fast.recent._ring = np.zeros((16, 2))  # (small, so that it grows)
    rng = np.random.default_rng(21)
    kept = [i for i in range(surface.OB_STATE) if not surface.OB_SAMPLE_TS <= i < surface.OB_SAMPLE_P + 3]
    fitted = drops = 0
    y_prev = 0.0
    for k in range(7000):
        t = k * 1e-3
        plate = 1e-3 * math.sin(2.0 * t) if t < 4.0 else 1e-3 * math.sin(8.0)
        pen = plate + 2.5e-4 - (3e-3 if (k % 1500) > 1300 else 0.0) * math.sin(math.pi * ((k % 1500) - 1300) / 200.0)
        y = cm.y0 + pen
        yd = (y - y_prev) / 1e-3 if k else 0.0
        y_prev = y
        f = max(cm.stiffness * (pen - plate), 0.0) + float(rng.normal(0.0, 0.02))
        p = np.array([0.1 + 1e-3 * t, y, 0.3]) if delay else None  # (the tool's position: samples as 3-D points)
        for ob in (fast, plain):
            ob.observe(t, y, yd, f, p)
        np.testing.assert_array_equal(fast._ob[kept], plain._ob[kept], err_msg=f"tick {k}")
        assert fast.predict(t) == plain.predict(t) == surface.observer_predict(fast._ob, t), k
        assert fast.stale(t) == plain.stale(t) == surface.observer_stale(fast._ob, t), k
        assert fast._sample_t == plain._sample_t and fast.model == plain.model and fast.second == plain.second, k
        assert all(np.array_equal(a, b) for a, b in zip(fast._sample_p, plain._sample_p, strict=True)), k
        np.testing.assert_array_equal(fast.recent._st, plain.recent._st)
        fitted += fast.confident
        drops = fast.fallbacks
    assert fitted > 1000 and len(fast.recent._ring) > 16  # (the model was trusted; the ring grew)
    if surprise < math.inf:
        assert drops > 0


@pytest.mark.parametrize("surprise", [math.inf, 1e-3])
def test_the_observers_kept_samples_reach_its_lists_as_observe_plains(
    surprise: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The compiled observer keeps its samples in its own rows (observer_keep) and Python's lists take them when
    they are read, when the rows are full (OBS_SAMPLE) and at a refit: with refits seconds apart and the lists
    read only every 997 ticks, the rows fill up many times (and with ``surprise``, the plate jumping by 2 mm, a drop
    forgets the rows' samples with the lists'); the samples, their normals, the fits and the whole state are
    observe_plain's, bit for bit."""
    cm = ContactModel(10_000.0, 100.0, 0.40)
    make = lambda c: surface.SurfaceObserver(cm, 0.001, refit_every=2.0, surprise=surprise, compiled=c)  # noqa: E731
    fast, plain = make(True), make(False)
    full = []
    after = surface.SurfaceObserver.after_tick

    dropped = []

    def counted(self: surface.SurfaceObserver, flags: int, *args: Any) -> None:
        if flags & surface.OBS_SAMPLE:
            full.append(int(self._ob[surface.OB_PENDING]))
        if flags & surface.OBS_DROP and self is fast:
            dropped.append(len(self._samples_t))  # (the lists' samples; the rows' were forgotten in the kernel)
        after(self, flags, *args)

    monkeypatch.setattr(surface.SurfaceObserver, "after_tick", counted)
    rng = np.random.default_rng(5)
    kept = [i for i in range(surface.OB_STATE) if not surface.OB_SAMPLE_TS <= i < surface.OB_SAMPLE_P + 3]
    y_prev, fitted = 0.0, 0
    for k in range(9000):
        t = k * 1e-3
        plate = 1e-3 * math.sin(2.0 * t) + (2e-3 if t > 6.5 else 0.0)
        pen = plate + 2.5e-4 - (3e-3 if (k % 2500) > 2300 else 0.0) * math.sin(math.pi * ((k % 2500) - 2300) / 200.0)
        y = cm.y0 + pen
        yd = (y - y_prev) / 1e-3 if k else 0.0
        y_prev = y
        f = max(cm.stiffness * (pen - plate), 0.0) + float(rng.normal(0.0, 0.02))
        for ob in (fast, plain):
            ob.observe(t, y, yd, f)
        np.testing.assert_array_equal(fast._ob[kept], plain._ob[kept], err_msg=f"tick {k}")
        if k % 997 == 0 or k == 8999:
            assert fast._sample_t == plain._sample_t and fast.model == plain.model, k
            assert all(np.array_equal(a, b) for a, b in zip(fast._sample_p, plain._sample_p, strict=True)), k
            assert [id(n) for n in fast._sample_n] == [id(fast.normal)] * len(fast._sample_n), k
        fitted += fast.confident
    assert len(full) >= 3 and set(full) == {surface.PENDING}  # (the rows filled up, and went to the lists)
    assert fitted > 1000 and len(fast._sample_t) > 100  # (the model was trusted)
    assert bool(dropped) is (surprise < math.inf)  # (the jump: the trusted model dropped, samples in the rows)


def test_held_out_error_kernel_equals_plain() -> None:
    """The refit's held-out error, compiled (numba's gelsd and numpy's pairwise summation), equals numpy's."""
    rng = np.random.default_rng(9)
    for k in range(300):
        m = int(rng.integers(5, 900))
        T = np.sort(rng.uniform(0.0, 8.0, m))
        S = 1e-3 * np.sin(2.0 * T) + 1e-4 * T + rng.normal(0.0, 2e-6, m)
        trend = T - T.mean() if k % 2 else np.zeros(m)
        n_train = int(rng.integers(1, m + 1))
        w = float(rng.uniform(0.3, 8.0))
        fast = surface.held_out_error(T, S, trend, n_train, w)
        plain = surface.held_out_error_plain(T, S, trend, n_train, w)
        assert fast == pytest.approx(plain, rel=1e-12, abs=1e-18), (m, n_train, w)
        a = rng.normal(size=m)
        assert surface.pairwise_sum(a, m) == pytest.approx(float(np.add.reduce(a)), rel=0, abs=1e-12)


def test_simulator_data_path_compiled_equals_bindings() -> None:
    """One compiled call per tick (MuJoCo's mj_step through its C API) steps exactly as the Python bindings do:
    the same records, bit for bit, over torque commands, the fused tick and a second read between steps."""
    noisy = SensorConfig(force_noise=0.05, torque_noise=0.002)
    sims = [_pressing(c, Sine(amplitude=0.03, omega=2.0), noisy) for c in (True, False)]
    g = ARM.gravity_torque(sims[0].read().q)
    sims[1].read()
    for k in range(1500):  # past the plate's block of 1024 ticks: it is drawn again
        for s in sims:
            tau = g + 2.0 * np.sin(0.01 * k)
            if k % 3 == 0:
                s.tick(Command.torque(tau))
            else:
                s.write(Command.torque(tau))
                s.step()
            if k % 7 == 0:
                s.read()
        np.testing.assert_array_equal(sims[0].record, sims[1].record, err_msg=f"tick {k}")
        np.testing.assert_array_equal(sims[0].last_tick, sims[1].last_tick)
    np.testing.assert_array_equal(sims[0].saturation.torque, sims[1].saturation.torque)
    assert sims[0].truth().plate_y == sims[1].truth().plate_y != 0.0


def test_fused_loop_logs_what_the_step_by_step_loop_logs() -> None:
    logs = []
    for after in (None, lambda k, s, c: None):  # an after-hook forces read, write, log, step one by one
        sim = _pressing()
        log = Log.allocate(TICKS)
        run(sim, Stage1(ARM), TICKS, log=log, after=after)
        logs.append(log)
    np.testing.assert_array_equal(logs[0].rows, logs[1].rows)
    np.testing.assert_array_equal(logs[0].diagnostics, logs[1].diagnostics)
    assert logs[0].n == logs[1].n == TICKS


def test_the_robot_logs_each_tick_in_its_compiled_call_as_the_loop_copied_it() -> None:
    """run()'s common path lets the robot log its ticks (stepping.log_tick, inside the data path's call): the
    same log and diagnostics as the loop's own copies (``rows[k] = last_tick``, ``diagnostics[k] = record``) and
    as the plain twin (stepping.log_tick_plain, a ``compiled=False`` robot), past the plate block's refill."""
    ticks = 1100
    for make in (lambda: Stage1(ARM), lambda: Stage2(ARM, _reference(), 1.0)):
        sim = _pressing()
        log = Log.allocate(ticks)
        run(sim, make(), ticks, log=log)
        assert log.n == ticks
        # the loop's copies, by hand
        by_hand, ctrl = _pressing(), make()
        rows = Log.allocate(ticks).rows
        diag = ctrl.diagnostics
        diags = np.zeros(ticks, dtype=diag.dtype)
        s = by_hand.read()
        for k in range(ticks):
            s = by_hand.tick(ctrl.update(s))
            rows[k] = by_hand.last_tick
            diags[k] = diag
        np.testing.assert_array_equal(log.rows, rows)
        if diag.dtype.names:
            np.testing.assert_array_equal(log.diagnostics, diags)
        plain = _pressing(compiled=False)
        plain_log = Log.allocate(ticks)
        run(plain, make(), ticks, log=plain_log)
        assert plain_log.n == ticks
        np.testing.assert_allclose(plain_log.rows.view(np.float64), log.rows.view(np.float64), rtol=0, atol=1e-12)


def test_logging_ticks_takes_only_arrays_it_can_fill_and_stops_with_its_block() -> None:
    sim = _pressing()
    rows = Log.allocate(3).rows
    assert sim.can_log_ticks(rows)
    assert not sim.can_log_ticks(Log.allocate(6).rows[::2])  # strided rows: the loop copies them itself
    record = Stage1(ARM).diagnostics
    assert sim.can_log_ticks(rows, np.zeros(3, record.dtype), record)
    assert not sim.can_log_ticks(rows, np.zeros(2, record.dtype), record)  # fewer rows than the log's
    odd = np.zeros((), dtype=[("a", np.float64), ("n", np.int64)])
    assert not sim.can_log_ticks(rows, np.zeros(3, odd.dtype), odd)  # not float64 fields only
    with pytest.raises(ValueError), sim.logging_ticks(rows[::2]):
        pass
    hold = Command.torque(ARM.gravity_torque(sim.read().q))
    with sim.logging_ticks(rows) as logged:
        for _ in range(5):  # a full log takes no more
            sim.tick(hold)
        assert logged() == 3
    np.testing.assert_allclose(rows["t"], [0.0, 0.001, 0.002], rtol=0, atol=1e-12)
    before = rows.copy()
    sim.tick(hold)  # after the block: nothing logged
    np.testing.assert_array_equal(rows, before)
    strided = Log(Log.allocate(20).rows[::2])  # run() on rows the robot refuses: the loop's own copies
    run(_pressing(), Stage1(ARM), 10, log=strided)
    same = Log.allocate(10)
    run(_pressing(), Stage1(ARM), 10, log=same)
    np.testing.assert_array_equal(strided.rows, same.rows)
    assert strided.n == same.n == 10


def test_the_robots_own_loop_keeps_its_clock_however_the_block_ends() -> None:
    """SimRobot.run_ticks (run()'s blocks): the same states as tick by tick, the clock in step after a block,
    after a controller that raises mid-block, and with a new command object every few ticks."""
    g = ARM.gravity_torque(_pressing().read().q)
    same, fresh = Command.torque(g.copy()), Command.torque(g.copy())

    class Raises(Controller):
        def __init__(self, at: int) -> None:
            self.at, self.n = at, 0

        def update(self, state: State) -> Command:
            self.n += 1
            if self.n == self.at:
                raise RuntimeError("stop")
            return same if self.n % 7 else fresh

    a, b = _pressing(), _pressing()
    s_a, s_b = a.read(), b.read()
    c_a, c_b = Raises(0), Raises(0)
    s_a = a.run_ticks(c_a.update, s_a, 1100)
    for _ in range(1100):
        s_b = b.tick(c_b.update(s_b))
    assert a.t == b.t == s_a.t == s_b.t
    np.testing.assert_array_equal(a.record, b.record)
    sim = _pressing()
    with pytest.raises(RuntimeError, match="stop"):
        sim.run_ticks(Raises(40).update, sim.read(), 100)
    assert sim.t == pytest.approx(0.039, abs=1e-12)  # 39 ticks done


def test_a_refused_command_stops_the_fused_tick_before_the_physics() -> None:
    sim = _pressing()
    before = sim.record.copy()
    with pytest.raises(ValueError, match="NaN"):
        sim.tick(Command.torque(np.full(6, np.nan)))
    np.testing.assert_array_equal(sim.record["q"], before["q"])
    assert sim.t == 0.0


def test_the_typed_tick_takes_any_1d_float64_command_and_other_commands_the_step_path() -> None:
    """SimRobot.tick calls the kernel's compiled code without numba's dispatch for a 1-D float64 command (any
    layout: a strided view too); an integer command goes the step-by-step way: the same records throughout."""
    sims = [_pressing() for _ in range(3)]
    g = np.round(ARM.gravity_torque(sims[0].read().q))
    for s in sims[1:]:
        s.read()
    strided = np.zeros(12)
    for k in range(1100):  # past a refill of the plate's block
        tau = g + np.round(3.0 * np.sin(0.01 * k))
        strided[::2] = tau
        states = [
            sims[0].tick(Command.torque(tau)),
            sims[1].tick(Command(Mode.TORQUE, strided[::2])),
            sims[2].tick(Command(Mode.TORQUE, tau.astype(np.int64))),
        ]
        for s, got in zip(sims[1:], states[1:], strict=True):
            np.testing.assert_array_equal(s.record, sims[0].record, err_msg=f"tick {k}")
            np.testing.assert_array_equal(s.last_tick, sims[0].last_tick)
            assert got.t == states[0].t
            np.testing.assert_array_equal(got.wrench, states[0].wrench)
    for s in sims[1:]:
        np.testing.assert_array_equal(s.saturation.torque, sims[0].saturation.torque)


def test_the_typed_tick_counts_saturation_in_the_robots_record_even_a_replaced_one() -> None:
    """The tick kernel finds the saturation counts by address: a record put in place of the robot's is the one
    counted from the next tick on, and the old one is left as it was."""
    from itech_arm.robot import Saturation

    sim = _pressing()
    over = Command.torque(np.full(6, 1e3))
    sim.tick(over)
    old = sim.saturation
    np.testing.assert_array_equal(old.torque, np.ones(6))
    sim.saturation = Saturation()
    sim.tick(over)
    sim.tick(over)
    np.testing.assert_array_equal(sim.saturation.torque, np.full(6, 2))
    np.testing.assert_array_equal(old.torque, np.ones(6))


def test_the_fused_loop_logs_the_ticks_done_when_a_tick_fails() -> None:
    """The fused loop sets the log's count in blocks; a failing tick leaves it at the ticks done and logged."""

    class FailsAt(Controller):
        def __init__(self, k: int) -> None:
            self.k, self.n, self.tau = k, 0, ARM.gravity_torque(_pressing().read().q)

        def update(self, state: State) -> Command:
            self.n += 1
            return Command.torque(self.tau if self.n <= self.k else np.full(6, np.nan))

    for k in (0, 999, 1000, 1234):
        log = Log.allocate(2000)
        with pytest.raises(ValueError, match="NaN"):
            run(_pressing(), FailsAt(k), 2000, log=log)
        assert log.n == k
        np.testing.assert_allclose(log.t[:k], np.arange(k) * 1e-3, rtol=0, atol=1e-9)  # (the times read)
        assert not log.rows[k:].view(np.float64).any()


def test_the_controllers_typed_kernels_take_the_state_at_any_layout_and_dtype() -> None:
    """The controllers call their kernels' typed entries on the state's arrays: the same commands from the
    robot's own buffers (the same arrays every tick, checked once), strided views, and float32 copies of values
    float32 holds exactly."""
    q0 = _pressing().read().q
    path = plan([q0, q0 + 0.2], vmax=ARM.description.velocity_limits, amax=ARM.description.acceleration_limits)
    kp, kd = gains_for_bandwidth(50.0)
    ref = _reference()
    makes: list[Callable[[], Controller]] = [
        lambda: ComputedTorque(ARM, reference_from(path.sample(1000.0)), kp, kd, friction=True),
        lambda: Stage1(ARM),
        lambda: Stage2(ARM, ref, 1.0),
        lambda: _hybrid(True),
    ]
    rng = np.random.default_rng(5)
    for make in makes:
        ctrls = [make() for _ in range(3)]
        own = [np.zeros(6) for _ in range(3)]  # one set of arrays, refilled every tick (a backend's buffers)
        wide = np.zeros((3, 12))
        for k in range(50):
            x = np.round(np.r_[q0, np.zeros(12)] + rng.normal(0.0, [1e-2] * 6 + [0.1] * 6 + [2.0] * 6), 7)
            x = x.astype(np.float32).astype(np.float64)  # (values float32 holds exactly)
            for i in range(3):
                own[i][:] = x[6 * i : 6 * i + 6]
                wide[i, ::2] = own[i]
            t = k * 1e-3
            got = [
                ctrls[0].update(State(t, *own)).value.copy(),
                ctrls[1].update(State(t, wide[0, ::2], wide[1, ::2], wide[2, ::2])).value.copy(),
                ctrls[2].update(State(t, *(a.astype(np.float32) for a in own))).value.copy(),
            ]
            np.testing.assert_array_equal(got[1], got[0], err_msg=f"{type(ctrls[0]).__name__} tick {k}")
            np.testing.assert_array_equal(got[2], got[0], err_msg=f"{type(ctrls[0]).__name__} tick {k}")


_COMMANDS = """
import json, sys
import numpy as np
from itech_arm import Arm
from itech_arm.control import ComputedTorque, gains_for_bandwidth, reference_from
from itech_arm.control.reference import TaskReference
from itech_arm.control.hybrid import Hybrid
from itech_arm.control.surface import ContactModel
from itech_arm.control.teaching import Stage1, Stage2
from itech_arm.robot import State
from itech_arm.trajectory import plan

a = Arm.default()
path = plan([a.home, a.home + 0.1], vmax=a.description.velocity_limits, amax=a.description.acceleration_limits)
t = np.arange(3) * 1e-3
Q = np.repeat(a.home[None], 3, axis=0)
ref = TaskReference.from_joints(a, t, Q, np.zeros_like(Q))
ct = ComputedTorque(a, reference_from(path.sample(1000.0)), *gains_for_bandwidth(50.0))
made = [ct, Stage1(a), Stage2(a, ref, 1.0), Hybrid(a, ref, np.full(3, 2.5), ContactModel(10_000.0, 100.0, 0.40))]
s = State(0.001, a.home + 0.01, np.full(6, 0.1), np.arange(6.0))
json.dump([c.update(s).value.tolist() for c in made], sys.stdout)
"""


def test_the_controllers_kernels_run_as_plain_python_without_the_jit() -> None:
    """With NUMBA_DISABLE_JIT=1 every kernel runs as the Python it is written in, the arrays found by address
    (itech_arm.addressed) through ctypes: the same commands as compiled."""
    import json
    import os
    import subprocess
    import sys

    out = []
    for plain in (False, True):
        env = {**os.environ, "NUMBA_DISABLE_JIT": "1" if plain else "0"}
        done = subprocess.run([sys.executable, "-c", _COMMANDS], env=env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        out.append(np.array(json.loads(done.stdout)))
    np.testing.assert_allclose(out[1], out[0], rtol=0, atol=1e-12 * max(1.0, float(np.abs(out[0]).max())))


def _chain_cases(seed: int) -> Iterator[tuple[Any, Any, Any, int, Any, np.ndarray, np.ndarray]]:
    """The chain tests' cases: the arm with and without a payload, its tool's and its sensor's frame ``f`` (their
    chain on ``data``; ``ref``, a second data for Pinocchio's own calls), 300 random states ``q``, ``qd`` each."""
    rng = np.random.default_rng(seed)
    for payload in (0.0, 0.4):
        model = ARM.dynamics.model_with_payload(payload)
        data, ref = model.createData(), model.createData()
        for name in ("tool", "ft_sensor"):
            f = model.getFrameId(name)
            chain = ts_mod.Chain.of(model, data, f)
            assert chain is not None and chain.n == 6
            for _ in range(300):
                yield model, data, ref, f, chain, rng.uniform(-3.0, 3.0, 6), rng.uniform(-6.0, 6.0, 6)


def test_the_chain_kinematics_are_pinocchios_to_the_last_bit() -> None:
    """task_space.chain_forward and frame_kinematics (what stage 1 and 2 compose from one Pinocchio pass) against
    the calls they replace, on random states of the arm with and without a payload, for the tool and the sensor:
    the placements of forwardKinematics and updateFramePlacement, computeFrameJacobian in LOCAL_WORLD_ALIGNED,
    getFrameClassicalAcceleration there at qdd = 0: to 1e-12, and here bit for bit (Eigen's order of sums)."""
    lwa = pin.LOCAL_WORLD_ALIGNED
    for model, data, ref, f, chain, q, qd in _chain_cases(11):
        pin.computeGeneralizedGravity(model, data, q)  # (leaves the joints' local placements only)
        ts_mod.chain_forward(chain.address, chain.n)
        ts_mod.frame_kinematics(chain.address, chain.n, False)
        J = pin.computeFrameJacobian(model, ref, q, f, lwa)
        for k in range(1, 7):
            np.testing.assert_array_equal(data.oMi[k].homogeneous, ref.oMi[k].homogeneous)
        np.testing.assert_array_equal(chain.rotation, ref.oMf[f].rotation)
        np.testing.assert_array_equal(chain.translation, ref.oMf[f].translation)
        np.testing.assert_allclose(chain.J, J, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(chain.J, J)
        pin.forwardKinematics(model, data, q, qd, np.zeros(6))
        ts_mod.frame_kinematics(chain.address, chain.n, True)
        pin.forwardKinematics(model, ref, q, qd, np.zeros(6))
        bias = pin.getFrameClassicalAcceleration(model, ref, f, lwa).vector
        np.testing.assert_allclose(chain.bias, bias, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(chain.bias, bias)
        np.testing.assert_array_equal(chain.J, J)


def test_the_chain_kinematics_of_joints_are_getframejacobians_to_the_last_bit() -> None:
    """task_space.frame_kinematics_of_joints (what the hybrid composes from one forwardKinematics pass) against
    the calls it replaces (computeJointJacobians, updateFramePlacements, getFrameJacobian in LOCAL_WORLD_ALIGNED
    for the tool and the sensor, getFrameClassicalAcceleration), bit for bit; computeFrameJacobian's order
    (frame_kinematics) is not that Jacobian to the last bit on every state, which is why it has its own kernel."""
    lwa = pin.LOCAL_WORLD_ALIGNED
    differ = 0
    for model, data, ref, f, chain, q, qd in _chain_cases(12):
        pin.forwardKinematics(model, data, q, qd, np.zeros(6))
        ts_mod.frame_kinematics(chain.address, chain.n, False)
        other = chain.J.copy()
        chain.J[:] = np.nan
        ts_mod.frame_kinematics_of_joints(chain.address, chain.n, True)
        pin.forwardKinematics(model, ref, q, qd, np.zeros(6))
        pin.computeJointJacobians(model, ref)
        pin.updateFramePlacements(model, ref)
        J = pin.getFrameJacobian(model, ref, f, lwa)
        np.testing.assert_array_equal(chain.J, J)
        np.testing.assert_array_equal(chain.rotation, ref.oMf[f].rotation)
        np.testing.assert_array_equal(chain.translation, ref.oMf[f].translation)
        np.testing.assert_array_equal(chain.bias, pin.getFrameClassicalAcceleration(model, ref, f, lwa).vector)
        differ += not np.array_equal(other, J)
    assert differ > 0  # (the two orders round differently somewhere: the test tells them apart)


def test_a_model_that_is_not_a_serial_revolute_chain_keeps_pinocchios_calls() -> None:
    model = ARM.dynamics.model_with_payload(0.0)
    data = model.createData()
    assert ts_mod.Chain.of(model, data, model.getFrameId("tool")) is not None
    on_a_middle_link = next(f for f in range(model.nframes) if 0 < model.frames[f].parentJoint < 6)
    assert ts_mod.Chain.of(model, data, on_a_middle_link) is None
    prismatic = pin.Model()
    j = prismatic.addJoint(0, pin.JointModelPZ(), pin.SE3.Identity(), "slide")
    prismatic.appendBodyToJoint(j, pin.Inertia.Random(), pin.SE3.Identity())
    f = prismatic.addFrame(pin.Frame("end", j, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    assert ts_mod.Chain.of(prismatic, prismatic.createData(), f) is None


def test_the_one_pass_ticks_log_what_pinocchios_own_calls_give() -> None:
    """Stage 1, stage 2 and impedance on the chain (one Pinocchio pass fewer, the frame's kinematics composed in
    the kernel; on the backend's own arrays by address, and on copies of the state each tick) against their
    ticks with Pinocchio's frame calls, in closed loop: the same log and diagnostics, bit for bit."""
    T0 = ARM.fk(_pressing().read().q)
    x0 = np.r_[T0[:3, 3], euler.zyx_from_matrix(T0[:3, :3])]
    makes: list[Callable[[], Controller]] = [
        lambda: Stage1(ARM),
        lambda: Stage2(ARM, _reference(), 1.0),
        lambda: Impedance(ARM, lambda t: (x0, np.zeros(6)), ImpedanceGains.compliant_along()),
    ]

    class Copies(Controller):  # the state's arrays new every tick: the kernels take them as arguments
        def __init__(self, inner: Controller) -> None:
            self.inner, self.diagnostics = inner, inner.diagnostics

        def update(self, state: State) -> Command:
            return self.inner.update(State(state.t, state.q.copy(), state.qd.copy(), state.wrench.copy()))

    for make in makes:
        logs = []
        for variant in ("chain", "copies", "calls"):
            ctrl = make()
            assert ctrl._chain is not None  # type: ignore[attr-defined]
            if variant == "calls":
                ctrl._chain = None  # type: ignore[attr-defined]
            log = Log.allocate(TICKS)
            run(_pressing(), Copies(ctrl) if variant == "copies" else ctrl, TICKS, log=log)
            logs.append(log)
        for other in logs[1:]:
            np.testing.assert_array_equal(other.rows, logs[0].rows)
            np.testing.assert_array_equal(other.diagnostics, logs[0].diagnostics)


# --- the shared pieces, on wide inputs ---------------------------------------------------------------------------
def _rotation(a: float, b: float, c: float) -> np.ndarray:
    return euler.matrix_from_zyx(np.array([a, b, c]))


angles = st.tuples(*(st.floats(-math.pi, math.pi),) * 3)


@settings(max_examples=60, deadline=None)
@given(angles, vec6)
def test_external_frame0_kernel_equals_plain(phi: tuple[float, float, float], wrench: np.ndarray) -> None:
    comp = ToolCompensation(ARM, 0.3)
    R = np.asfortranarray(_rotation(*phi))  # Pinocchio's rotations are column-major views
    np.testing.assert_allclose(comp.external_frame0(wrench, R), comp.external_frame0_plain(wrench, R), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(vec6, arrays(np.float64, 6, elements=st.floats(-3.0, 3.0)), st.floats(0.0, 1.0))
def test_actuate_kernel_equals_plain(tau: np.ndarray, qd: np.ndarray, fraction: float) -> None:
    tau = tau * 3.0
    act = actuation_parameters(FrictionCompensation(ARM, fraction), TorqueLimits(ARM))
    out_a, out_b = np.empty(6), np.empty(6)
    sat_a, sat_b = np.zeros(6, np.int64), np.zeros(6, np.int64)
    actuate(tau, qd, act, sat_a, out_a)
    actuate_plain(tau, qd, act, sat_b, out_b)
    np.testing.assert_allclose(out_a, out_b, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sat_a, sat_b)


joint_states = st.tuples(
    arrays(np.float64, 6, elements=st.floats(-1.5, 1.5)), arrays(np.float64, 6, elements=st.floats(-2.0, 2.0))
)


@settings(max_examples=40, deadline=None)
@given(joint_states, arrays(np.float64, 3, elements=st.floats(-12.0, 12.0)), vec6, vec6)
def test_task_space_kernels_equal_plain(
    qs: tuple[np.ndarray, np.ndarray], phi_near: np.ndarray, a_euler: np.ndarray, F: np.ndarray
) -> None:
    """Eq. 30-33 (pose vector and its rate), Eq. 31 (joint accelerations), Eq. 32 (Euler-space force as a
    wrench) and the sensor wrench through the tool's Jacobian, compiled against numpy."""
    dq, qd = qs
    q = np.clip(ARM.home + dq, *ARM.joint_limits)
    ts = ts_mod.TaskSpace(ARM)
    ts.evaluate(q, qd)
    bias = ts.bias_acceleration()
    if abs(math.cos(math.asin(max(-1.0, min(1.0, -float(ts.R[2, 0])))))) < 1e-3 or np.linalg.cond(ts.J) > 1e6:
        return  # the Euler representation or the arm is singular here: neither version is meaningful
    bufs = [np.zeros(ts_mod.TASK), np.zeros(ts_mod.TASK)]
    ts_mod.task_state(ts.J, ts.p, ts.R, qd, phi_near, True, bufs[0])
    ts_mod.task_state_plain(ts.J, ts.p, ts.R, qd, phi_near, True, bufs[1])
    np.testing.assert_allclose(bufs[0], bufs[1], rtol=1e-12, atol=1e-12)
    qdd = [np.zeros(6), np.zeros(6)]
    ts_mod.joint_acceleration(a_euler, bufs[0], ts.R, bias, ts.J, qdd[0])
    ts_mod.joint_acceleration_plain(a_euler, bufs[1], ts.R, bias, ts.J, qdd[1])
    np.testing.assert_allclose(qdd[0], qdd[1], rtol=1e-10, atol=1e-12 * max(1.0, float(np.abs(qdd[1]).max())))
    w = [np.zeros(6), np.zeros(6)]
    ts_mod.euler_wrench(a_euler, bufs[0], ts.R, w[0])
    ts_mod.euler_wrench_plain(a_euler, bufs[1], ts.R, w[1])
    np.testing.assert_allclose(w[0], w[1], rtol=1e-12, atol=1e-12 * max(1.0, float(np.abs(w[1]).max())))
    tau = [np.zeros(6), np.zeros(6)]
    R_s = np.zeros((3, 3))
    ts_mod.sensor_rotation(ts.R, ts.R_ts, R_s)
    pin.updateFramePlacements(ts.model, ts.data)
    np.testing.assert_allclose(R_s, ts.R_s, atol=1e-14)
    ts_mod.sensor_wrench_torque(ts.J, R_s, ts.c_tool, F, tau[0])
    ts_mod.sensor_wrench_torque_plain(ts.sensor_jacobian(), F, tau[1])
    np.testing.assert_allclose(tau[0], tau[1], rtol=0, atol=1e-12 * max(1.0, float(np.abs(tau[1]).max())))


def test_sampled_reference_interpolates_and_holds() -> None:
    q = ARM.home
    path = plan([q, q + 0.3], vmax=ARM.description.velocity_limits, amax=ARM.description.acceleration_limits)
    tr = path.sample(1000.0)
    ref = reference_from(tr)
    for t in np.linspace(tr.t[0], tr.t[-2], 97):  # (the last interval may be shorter: it is held as the rest)
        got = np.concatenate(ref(float(t)))
        want = np.concatenate([[np.interp(t, tr.t, col) for col in x.T] for x in (tr.q, tr.qd, tr.qdd)])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    after = ref(float(tr.t[-1]) + 1.0)
    np.testing.assert_array_equal(after[0], tr.q[-1])
    assert not after[1].any() and not after[2].any()
