"""The momentum observer against the simulator's true external torque, and the truth itself against Pinocchio."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from itech_arm import Arm
from itech_arm.control.computed_torque import ComputedTorque, gains_for_bandwidth
from itech_arm.dynamics.observer import FirstOrder, MomentumObserver
from itech_arm.sim import SceneConfig, Sensing, SimRobot
from itech_arm.sim.current import CurrentSensing, CurrentSensor
from itech_arm.sim.external import ExternalTorque, link_point, push_link
from itech_arm.trajectory.excitation import FourierTrajectory, Limits, fit_to_limits

# The observer's equations, checked on exact encoders (Sensing.ideal()): with the realistic default (whole counts,
# the drive's 4 ms velocity estimate) a computed-torque hold at 30 rad/s limit-cycles by about one count, the
# estimated rate is off by about 2 mrad/s RMS, and the residual (K = 100 /s) carries about 1 Nm of it (measured:
# 3.9 against 4.8 Nm on joint 1 at the end of the first test); test_sensing measures the realistic case.
EXACT = Sensing.ideal()


def _point_jacobian(arm: Arm, q: np.ndarray, joint: int, p: np.ndarray) -> np.ndarray:
    m = arm.model
    d = m.createData()
    pin.computeJointJacobians(m, d, q)
    J = pin.getJointJacobian(m, d, joint, pin.WORLD)  # spatial velocity at the origin of frame 0
    return np.asarray(J[:3] - pin.skew(p) @ J[3:])


def test_true_external_torque_is_jacobian_transpose_of_the_push(arm: Arm) -> None:
    sim = SimRobot(arm, SceneConfig(plate=None), q0=arm.home, sensing=EXACT)
    f = np.array([3.0, -20.0, 7.0])
    p = link_point(sim, 5, [0.0, 0.0, -0.1])
    push_link(sim, 5, f, p)
    tau = ExternalTorque(sim)()
    ref = _point_jacobian(arm, arm.home, 5, p).T @ f
    np.testing.assert_allclose(tau[0], ref, atol=1e-9)
    np.testing.assert_allclose(tau[1], 0.0)  # nothing on the pen
    push_link(sim, 5, np.zeros(3))
    np.testing.assert_allclose(ExternalTorque(sim)()[0], 0.0)


def _hold(arm: Arm, sim: SimRobot, obs: MomentumObserver, ticks: int, push: tuple[int, np.ndarray] | None):
    """Hold home with computed torque; push from tick ``push[0]``. Returns residuals and true torques."""
    kp, kd = gains_for_bandwidth(30.0)
    home = arm.home
    ctrl = ComputedTorque(arm, lambda t: (home, np.zeros(6), np.zeros(6)), kp, kd)
    R = np.zeros((ticks, 6))
    T = np.zeros((ticks, 6))
    ext = ExternalTorque(sim)
    last = None
    for k in range(ticks):
        s = sim.read()
        if push is not None and k == push[0]:
            push_link(sim, 5, push[1], link_point(sim, 5, [0.0, 0.0, -0.12]))
        cmd = ctrl.update(s)
        R[k] = obs.update(s.q, s.qd, cmd.value if last is None else last)
        sim.write(cmd)
        sim.step()
        last = cmd.value.copy()  # the controller's array is overwritten at its next update
        T[k] = ext()[0]
    return R, T


def test_residual_is_a_first_order_filter_of_the_external_torque(arm: Arm) -> None:
    sim = SimRobot(arm, SceneConfig(plate=None, friction=False), q0=arm.home, sensing=EXACT)
    K = 100.0
    obs = MomentumObserver(arm.description, K, sim.dt, friction=False)
    k0 = 200
    R, T = _hold(arm, sim, obs, 900, (k0, np.array([0.0, 20.0, 5.0])))
    tau = T[-1]
    j = int(np.argmax(np.abs(tau)))
    assert abs(tau[j]) > 2.0
    np.testing.assert_allclose(R[-1], tau, atol=0.02 * np.abs(tau).max())  # 7 time constants: settled
    # the discrete first-order response: r_k0+n = (1 - (1 - K dt)^n) tau, about 1 - 1/e after 1/K
    for n in (1, 5, 10, 30):
        assert R[k0 + n, j] / tau[j] == pytest.approx(1 - (1 - K * sim.dt) ** n, abs=0.01)
    assert np.abs(R[:k0]).max() < 0.05  # no push, no residual (model exact, no friction)


def test_tool_wrench_estimate_recovers_a_push_on_the_pen(arm: Arm) -> None:
    sim = SimRobot(arm, SceneConfig(plate=None, friction=False), q0=arm.home, sensing=EXACT)
    obs = MomentumObserver(arm.description, 100.0, sim.dt, friction=False)
    f = np.array([4.0, -6.0, 2.0])
    tool = arm.fk(arm.home)[:3, 3]
    kp, kd = gains_for_bandwidth(30.0)
    home = arm.home
    ctrl = ComputedTorque(arm, lambda t: (home, np.zeros(6), np.zeros(6)), kp, kd)
    sim.apply_hand_wrench(f, point=tool)
    last = None
    for _ in range(800):
        s = sim.read()
        cmd = ctrl.update(s)
        obs.update(s.q, s.qd, cmd.value if last is None else last)
        sim.write(cmd)
        sim.step()
        last = cmd.value.copy()  # the controller's array is overwritten at its next update
    s = sim.read()
    w = obs.tool_wrench(s.q)
    np.testing.assert_allclose(w[:3], f, atol=0.05 * np.linalg.norm(f))
    np.testing.assert_allclose(w[3:], 0.0, atol=0.05)


def test_friction_compensation_removes_friction_from_the_residual(arm: Arm) -> None:
    d = arm.description
    lim = Limits.of(d.lower, d.upper, d.velocity_limits, d.acceleration_limits, margin=0.3, speed=0.4)
    rng = np.random.default_rng(3)
    c = np.clip(arm.home, lim.lower, lim.upper)
    tr = fit_to_limits(FourierTrajectory.from_free(1.0, c, rng.normal(size=(6, 3)), rng.normal(size=(6, 3))), lim)

    def ref(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q, qd, qdd = tr.evaluate(np.array([t]))
        return q[0], qd[0], qdd[0]

    sim = SimRobot(arm, SceneConfig(plate=None), q0=tr.start(), sensing=EXACT)
    kp, kd = gains_for_bandwidth(20.0)
    ctrl = ComputedTorque(arm, ref, kp, kd, coriolis=True, friction=True)
    with_f = MomentumObserver(arm.description, 100.0, sim.dt)
    without = MomentumObserver(arm.description, 100.0, sim.dt, friction=False)
    sensor = CurrentSensor(d, CurrentSensing(), seed=1)
    n = 3000
    R1, R0, QD = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6))
    last = None
    for k in range(n):
        s = sim.read()
        cmd = ctrl.update(s)
        m = sensor.measure(cmd.value if last is None else last)
        R1[k], R0[k], QD[k] = with_f.update(s.q, s.qd, m), without.update(s.q, s.qd, m), s.qd
        sim.write(cmd)
        sim.step()
        last = cmd.value.copy()  # the controller's array is overwritten at its next update
    moving = np.abs(QD) > 0.05  # per joint: away from its reversals, where it may stick
    moving[:100] = False
    assert (moving.sum(axis=0) > 300).all()
    rms1 = np.array([np.sqrt(np.mean(R1[moving[:, j], j] ** 2)) for j in range(6)])
    rms0 = np.array([np.sqrt(np.mean(R0[moving[:, j], j] ** 2)) for j in range(6)])
    assert (rms1 < 0.2).all(), rms1  # in steady motion the identified-friction model explains it all
    assert (rms0 > 0.8).all()  # left in, friction is the residual: Coulomb 1.2-5 Nm


def test_first_order_filter_and_bad_gains() -> None:
    f = FirstOrder(np.full(6, 200.0), 1e-3)
    for _ in range(2000):
        y = f.update(np.arange(6.0))
    np.testing.assert_allclose(y, np.arange(6.0), atol=1e-9)
    with pytest.raises(ValueError, match="below 1/dt"):
        MomentumObserver(Arm.default().description, 2000.0, 1e-3)
    with pytest.raises(ValueError, match="positive"):
        MomentumObserver(Arm.default().description, 100.0, 0.0)


def test_command_with_observer_on_hardware_shaped_state(arm: Arm) -> None:
    """The observer reads only a State and a torque: it runs on a plain sequence of measurements."""
    obs = MomentumObserver(arm.description, 50.0, 1e-3)
    q = arm.home
    g = arm.gravity_torque(q)
    for _ in range(5):
        r = obs.update(q, np.zeros(6), g + np.array([1.0, 0, 0, 0, 0, 0]))
    # holding still while the motors push 1 Nm more than gravity needs: something outside pushes back
    assert r[0] < 0 and abs(r[0]) < 1.0
    for _ in range(1000):  # 20 time constants: the residual settles on the external torque, -1 Nm on joint 1
        r = obs.update(q, np.zeros(6), g + np.array([1.0, 0, 0, 0, 0, 0]))
    np.testing.assert_allclose(r, [-1.0, 0, 0, 0, 0, 0], atol=1e-6)
