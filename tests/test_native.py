"""Pinocchio's C++ RNEA called from the compiled ticks (itech_arm.dynamics.native; issue 16, Eq. 28).

The native path must give ``pin.rnea``'s torques to 1e-12 on random states of the arm's model (with and without
a payload, with and without the Coriolis term), and the closed loop of Eq. 28 through it (the whole tick in one
kernel, the simulator's block of ticks in one compiled call) the same log as the ``pin.rnea`` tick and as the
plain numpy version; without the library (no compiler) the controller falls back to ``pin.rnea`` with one
warning, and the loop is the same.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from itech_arm import Arm
from itech_arm.compiled import kernel
from itech_arm.control import ComputedTorque, gains_for_bandwidth, reference_from
from itech_arm.control.computed_torque import SampledReference
from itech_arm.control.hybrid import Hybrid
from itech_arm.control.reference import TaskReference
from itech_arm.control.surface import ContactModel
from itech_arm.dynamics import native
from itech_arm.dynamics.native import NativeRnea, NativeUnavailableError, call_forward_kinematics, call_rnea
from itech_arm.run.loop import Log, run
from itech_arm.sim import PlateConfig, SceneConfig, SimRobot, Sine
from itech_arm.trajectory import plan

ARM = Arm.default()


def _library() -> None:
    try:
        native.library()
    except NativeUnavailableError as e:  # pragma: no cover  (set-up builds it; a machine without g++ skips)
        pytest.skip(f"the native RNEA is not available here: {e}")


@pytest.fixture(scope="module")
def models() -> list[tuple[pin.Model, pin.Data, NativeRnea]]:
    _library()
    out = []
    for payload in (0.0, 0.35):
        m = ARM.dynamics.model_with_payload(payload)
        out.append((m, m.createData(), NativeRnea(m)))
    return out


angles = arrays(np.float64, 6, elements=st.floats(-np.pi, np.pi, allow_nan=False))
rates = arrays(np.float64, 6, elements=st.floats(-20.0, 20.0, allow_nan=False))


@settings(max_examples=300, deadline=None)
@given(q=angles, v=rates, a=arrays(np.float64, 6, elements=st.floats(-500.0, 500.0, allow_nan=False)))
def test_the_native_rnea_is_pin_rnea(
    models: list[tuple[pin.Model, pin.Data, NativeRnea]], q: np.ndarray, v: np.ndarray, a: np.ndarray
) -> None:
    """To 1e-12 of the torques' size (here bit for bit: the same Pinocchio source, the same order of sums), with
    the measured velocity (the full computed torque, C qd included) and without (Eq. 28: D a + g)."""
    for m, d, r in models:
        for vel in (v, np.zeros(6)):
            want = pin.rnea(m, d, q, vel, a).copy()
            got = r(q, vel, a)
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(1.0, float(np.abs(want).max())))


@kernel
def _rnea_in_a_kernel(function: int, handle: int, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    tau = np.empty(6)
    call_rnea(function, handle, q.ctypes.data, v.ctypes.data, a.ctypes.data, tau.ctypes.data)
    return tau


def test_call_rnea_from_a_kernel_is_pin_rnea(models: list[tuple[pin.Model, pin.Data, NativeRnea]]) -> None:
    rng = np.random.default_rng(3)
    for m, d, r in models:
        for _ in range(50):
            q, v, a = rng.uniform(-3, 3, 6), rng.normal(0, 5, 6), rng.normal(0, 100, 6)
            want = pin.rnea(m, d, q, v, a)
            np.testing.assert_allclose(_rnea_in_a_kernel(r.function, r.handle, q, v, a), want, rtol=0, atol=1e-12)


def test_the_native_model_checks_its_arguments(models: list[tuple[pin.Model, pin.Data, NativeRnea]]) -> None:
    r = models[0][2]
    assert (r.nq, r.nv) == (6, 6)
    with pytest.raises(ValueError, match="expected"):
        r(np.zeros(5), np.zeros(6), np.zeros(6))


def _kinematics(d: pin.Data) -> list[np.ndarray]:
    """What forwardKinematics leaves in a data: each joint's local and world placement, velocity, acceleration."""
    parts = [(d.liMi[k].homogeneous, d.oMi[k].homogeneous, d.v[k].vector, d.a[k].vector) for k in range(1, len(d.oMi))]
    return [x.copy() for joint in parts for x in joint]


@settings(max_examples=300, deadline=None)
@given(q=angles, v=rates)
def test_the_native_forward_kinematics_is_pin_forward_kinematics(
    models: list[tuple[pin.Model, pin.Data, NativeRnea]], q: np.ndarray, v: np.ndarray
) -> None:
    """``itech_forward_kinematics`` (the hybrid's native tick) leaves in a Python data, through its views' addresses,
    what ``pin.forwardKinematics(q, v, 0)`` leaves there: every joint's placements, velocity and acceleration, bit for
    bit (the same Pinocchio source), with and without a payload; a RNEA on the library's own data in between
    changes nothing of it."""
    for m, d, r in models:
        pin.forwardKinematics(m, d, q, v, np.zeros(6))
        want = _kinematics(d)
        mine = m.createData()
        out = r.outputs(mine)
        r(q, v, np.ones(6))  # (the library's data: another pass in between)
        r.forward_kinematics(q, v, out)
        for got, expected in zip(_kinematics(mine), want, strict=True):
            np.testing.assert_array_equal(got, expected)


@kernel
def _kinematics_in_a_kernel(function: int, handle: int, q: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    call_forward_kinematics(function, handle, q.ctypes.data, v.ctypes.data, out.ctypes.data)


def test_call_forward_kinematics_from_a_kernel(models: list[tuple[pin.Model, pin.Data, NativeRnea]]) -> None:
    rng = np.random.default_rng(8)
    m, d, r = models[1]
    mine = m.createData()
    out = r.outputs(mine)
    assert out.shape == (8 * 6,) and out.dtype == np.int64
    for _ in range(50):
        q, v = rng.uniform(-3, 3, 6), rng.normal(0, 5, 6)
        pin.forwardKinematics(m, d, q, v, np.zeros(6))
        _kinematics_in_a_kernel(r.kinematics, r.handle, q, v, out)
        for got, expected in zip(_kinematics(mine), _kinematics(d), strict=True):
            np.testing.assert_array_equal(got, expected)
    with pytest.raises(ValueError, match="joints"):
        r.outputs(pin.Model().createData())


def _sim() -> SimRobot:
    T = ARM.fk(ARM.home)
    T[1, 3] = 0.4005  # the pen half a millimetre into the plate
    plate = Sine(amplitude=0.001, omega=2.0)
    return SimRobot(ARM, SceneConfig(plate=PlateConfig()), plate_motion=plate, q0=ARM.ik(T), seed=3)


TICKS = 2300  # (three of run()'s 1000-tick blocks; the plate's block drawn ahead refilled after 1024 ticks)


def _reference(omega: float = 50.0) -> tuple[SampledReference, np.ndarray, np.ndarray]:
    q = _sim().read().q.copy()
    path = plan([q, q + 0.2], vmax=ARM.description.velocity_limits, amax=ARM.description.acceleration_limits)
    ref = reference_from(path.sample(1000.0))
    assert isinstance(ref, SampledReference)
    return (ref, *gains_for_bandwidth(omega))


def _loop(**options: object) -> tuple[Log, ComputedTorque, SimRobot]:
    omega = float(options.pop("omega", 50.0))  # type: ignore[arg-type]
    ref, kp, kd = _reference(omega)
    if options.pop("jump", False):  # a step of 0.5 rad in the reference for 60 ms: the command saturates
        k = len(ref.samples) // 2
        ref.samples[k : k + 60, :6] += 0.5
    c = ComputedTorque(ARM, ref, kp, kd, **options)  # type: ignore[arg-type]
    sim = _sim()
    log = Log.allocate(TICKS)
    run(sim, c, TICKS, log=log)
    return log, c, sim


@pytest.mark.parametrize("coriolis", [False, True])
@pytest.mark.parametrize("friction", [False, True])
def test_the_closed_loop_through_the_native_tick_is_the_plain_loop(
    coriolis: bool, friction: bool, block_ticks: list[int]
) -> None:
    """Eq. 28 in closed loop on the simulator: the native tick (the simulator's block of ticks with the
    controller's compiled tick inside it), the pin.rnea tick and the plain numpy version give the same log, the
    same diagnostics (the reference tracked) and the same saturation counts (here bit for bit)."""
    _library()
    blocks = block_ticks
    o = {"coriolis": coriolis, "friction": friction, "jump": friction}  # (with friction, some ticks saturate)
    runs = [_loop(**o)]
    assert sum(blocks) > TICKS - 10, blocks  # (the native tick ran the loop: all but a few ticks in blocks)
    native_blocks = len(blocks)
    runs += [_loop(**o, native=False), _loop(**o, compiled=False)]
    assert len(blocks) == native_blocks  # (the others tick by tick)
    (log, c, _), others = runs[0], runs[1:]
    for other, ctrl, _ in others:
        assert other.n == log.n == TICKS
        np.testing.assert_allclose(other.rows.view(np.float64), log.rows.view(np.float64), rtol=0, atol=1e-12)
        for name in ("q_ref", "qd_ref", "qdd_ref"):
            np.testing.assert_allclose(other.diagnostic(name), log.diagnostic(name), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(ctrl.saturation.torque, c.saturation.torque)
    assert (c.saturation.torque.sum() > 0) == friction


def test_a_refused_command_in_the_native_block_stops_the_loop_where_the_plain_one_stops() -> None:
    """A NaN in the reference's second half makes a NaN command: the simulator refuses it, inside the
    compiled block as outside, and the loop stops with the same ticks done and logged."""
    _library()
    ended = []
    for options in ({}, {"native": False}, {"compiled": False}):
        ref, kp, kd = _reference()
        ref.samples[len(ref.samples) // 2 :, 12:] = np.nan
        c = ComputedTorque(ARM, ref, kp, kd, **options)  # type: ignore[arg-type]
        log = Log.allocate(TICKS)
        sim = _sim()
        with pytest.raises(ValueError, match="NaN"):
            run(sim, c, TICKS, log=log)
        ended.append((log.n, sim.t, log.rows[: log.n].copy()))
    for n, t, rows in ended[1:]:
        assert (n, t) == ended[0][:2]
        np.testing.assert_array_equal(rows, ended[0][2])
    assert 200 < ended[0][0] < 350  # (the samples span 0.55 s: the NaN from 0.27 s)


_FALLBACK = """
import json, sys, warnings
import numpy as np
from itech_arm import Arm
from itech_arm.control import ComputedTorque, gains_for_bandwidth, reference_from
from itech_arm.control.hybrid import Hybrid
from itech_arm.control.reference import TaskReference
from itech_arm.control.surface import ContactModel
from itech_arm.run.loop import Log, run
from itech_arm.sim import PlateConfig, SceneConfig, SimRobot, Sine, stepping
from itech_arm.trajectory import plan

arm = Arm.default()
T = arm.fk(arm.home)
T[1, 3] = 0.4005
def sim():
    return SimRobot(arm, SceneConfig(plate=PlateConfig()), plate_motion=Sine(amplitude=0.001, omega=2.0),
                    q0=arm.ik(T), seed=3)
q = sim().read().q.copy()
path = plan([q, q + 0.2], vmax=arm.description.velocity_limits, amax=arm.description.acceleration_limits)
t = np.arange(1501) / 1000.0
Q = np.repeat(q[None], 1501, axis=0)
ref = TaskReference.from_joints(arm, t, Q, np.zeros_like(Q))
with warnings.catch_warnings(record=True) as seen:
    warnings.simplefilter("always")
    cs = [ComputedTorque(arm, reference_from(path.sample(1000.0)), *gains_for_bandwidth(50.0)) for _ in range(2)]
    hybrid = Hybrid(arm, ref, np.full(1501, 2.5), ContactModel(10_000.0, 100.0, 0.40))
log, hybrid_log = Log.allocate(1500), Log.allocate(1500)
run(sim(), cs[0], 1500, log=log)
run(sim(), hybrid, 1500, log=hybrid_log)
print(json.dumps({"native": cs[0]._native is not None, "warnings": [str(w.message) for w in seen],
                  "rows": log.rows.view(np.float64).tolist(), "hybrid_native": hybrid._native_tick is not None,
                  "hybrid_rows": hybrid_log.rows.view(np.float64).tolist()}))
"""


def test_without_the_library_the_controller_falls_back_to_pin_rnea_and_the_loop_is_the_same(tmp_path: Path) -> None:
    """No compiler (CXX a command that fails) and an empty cache: one warning naming why (for Eq. 28's controllers
    and the hybrid together), ``pin.rnea`` in Eq. 28's tick, the binding's tick in the hybrid's, and the same logs
    as with the library."""
    _library()
    out = {}
    for name, env in (
        ("native", {}),
        ("fallback", {"ITECH_ARM_NATIVE_CACHE": str(tmp_path / "empty"), "CXX": "/bin/false"}),
    ):
        done = subprocess.run(
            [sys.executable, "-c", _FALLBACK], env={**os.environ, **env}, capture_output=True, text=True, timeout=600
        )
        assert done.returncode == 0, done.stderr[-2000:]
        out[name] = json.loads(done.stdout.splitlines()[-1])
    assert out["native"]["native"] and not out["native"]["warnings"]
    assert not out["fallback"]["native"]
    assert len(out["fallback"]["warnings"]) == 1, out["fallback"]["warnings"]  # (once per process)
    assert "native RNEA unavailable, using pin.rnea" in out["fallback"]["warnings"][0]
    np.testing.assert_allclose(np.array(out["fallback"]["rows"]), np.array(out["native"]["rows"]), rtol=0, atol=1e-12)
    assert out["native"]["hybrid_native"] and not out["fallback"]["hybrid_native"]
    np.testing.assert_array_equal(np.array(out["fallback"]["hybrid_rows"]), np.array(out["native"]["hybrid_rows"]))


def test_itech_arm_native_0_turns_it_off_quietly(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ITECH_ARM_NATIVE", "0")
    ref, kp, kd = _reference()
    c = ComputedTorque(ARM, ref, kp, kd)
    assert c._native is None
    t = np.arange(11) / 1000.0
    q = np.repeat(_sim().read().q[None], 11, axis=0)
    task = TaskReference.from_joints(ARM, t, q, np.zeros_like(q))
    assert Hybrid(ARM, task, np.full(11, 2.5), ContactModel(10_000.0, 100.0, 0.40))._native is None


def test_the_library_is_named_by_its_inputs_and_built_once() -> None:
    _library()
    path = native.library_path()
    assert path.is_file() and path.name.startswith("rnea-") and path.parent == native.cache_dir()
    assert native.build() == path  # (already there: nothing built)
