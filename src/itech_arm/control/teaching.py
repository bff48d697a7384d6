"""Two-stage kinesthetic teaching through one wrist F/T sensor (Section 5.1.1, Fig. 4 and 6).

Stage 1 (:class:`Stage1`, Eq. 29): the operator guides the pen; the arm, which cannot be back-driven by hand,
follows the wrench measured at the wrist through the transposed Jacobian, scaled by the force-sensitivity gains
K, with virtual damping and gravity compensation:

    tau = K (J_s^T F_k) - K_v qd + g(q)  [+ friction compensation]

Stage 2 (:class:`Stage2`, Eq. 30-33): the arm replays the recorded motion stiffly, in task space with ZYX Euler
angles, and the measured contact force is fed back through J^T; the now-free sensor records the contact force.

Both read only the encoders, the wrist sensor and the clock. The pieces they share with the other controllers
live in modules of their own: the pen's weight removed from the sensor's reading (:mod:`.compensation`), the
taught motion as a task-space reference (:mod:`.reference`), the task-space gains (:mod:`.task_space`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.actuation import FrictionCompensation, TorqueLimits
from itech_arm.control.compensation import ToolCompensation
from itech_arm.control.reference import TaskReference
from itech_arm.control.task_space import Stage2Gains, TaskSpace
from itech_arm.robot import Command, Controller, Mode, State, diagnostics

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Stage1Gains:
    """Stage-1 gains per joint: force sensitivity K (dimensionless: joint torque per J^T-mapped sensed wrench),
    virtual damping K_v (Nm s/rad), and the fraction of the modelled joint friction compensated (0..1)."""

    K: FloatArray
    Kv: FloatArray
    friction: float = 0.8
    Ki: FloatArray | None = None  # 1/s: integral force sensitivity (None: none)
    leak: float = 0.5  # 1/s: the integral forgets, so it cannot wind up while the arm is blocked

    @staticmethod
    def default() -> Stage1Gains:
        """K = 10 on every joint with an integral at 8/s; damping 120 Nm s/rad at the shoulder, 24 at the
        elbow, 8 at the wrist; 80% of the modelled friction compensated."""
        return Stage1Gains(
            K=np.full(6, 10.0), Kv=np.array([120.0, 120.0, 24.0, 24.0, 8.0, 8.0]), friction=0.8, Ki=np.full(6, 80.0)
        )


class Stage1(Controller):
    """Eq. 29 with the gains of Fig. 4: ``tau = K (J_s^T F_k) - K_v qd + g(q) + friction compensation``.

    ``F_k`` is the wrench measured at the wrist sensor with the pen's weight removed, expressed in frame 0 with
    moments about the sensor origin, and ``J_s`` the geometric Jacobian of the sensor origin, so that ``J_s^T F_k``
    are the joint torques the operator's wrench produces (the moment arms at each instant). Inertia and Coriolis
    are not compensated (the paper's choice). Friction is compensated with the description's friction model at the
    measured joint rate (the real arm would use its identified friction) so that guiding does not stall.

    Diagnostics per tick: ``sensed_wrench`` (6,), ``F_k`` (N, Nm; frame 0, moments about the sensor origin).
    """

    def __init__(self, arm: Arm, gains: Stage1Gains | None = None, payload_kg: float = 0.0, dt: float = 1e-3) -> None:
        self.arm = arm
        self._integral = np.zeros(6)
        self._dt = dt
        self.gains = gains or Stage1Gains.default()
        self.model = arm.dynamics.model_with_payload(payload_kg)
        self.data = self.model.createData()
        self.sensor_frame = self.model.getFrameId("ft_sensor")
        self.tool = ToolCompensation(arm, payload_kg)
        self.limits = TorqueLimits(arm)
        self.saturation = self.limits.saturation
        self.friction = FrictionCompensation(arm, self.gains.friction)
        self.diagnostics = diagnostics(sensed_wrench=6)

    def update(self, state: State) -> Command:
        m, d = self.model, self.data
        q, qd = state.q, state.qd
        J = pin.computeFrameJacobian(m, d, q, self.sensor_frame, pin.LOCAL_WORLD_ALIGNED)
        Fk = self.tool.external_frame0(state.wrench, d.oMf[self.sensor_frame].rotation)
        self.diagnostics["sensed_wrench"] = Fk
        g = self.gains
        tau_k = J.T @ Fk  # Eq. 29: the operator's wrench as joint torques
        tau = g.K * tau_k  # scaled by the force sensitivity K
        if g.Ki is not None:
            self._integral += (g.Ki * tau_k - g.leak * self._integral) * self._dt
            tau += self._integral
        tau -= g.Kv * qd  # virtual damping
        tau += pin.computeGeneralizedGravity(m, d, q)
        return Command(Mode.TORQUE, self.limits(tau + self.friction(qd)))  # friction compensation, limits


class Stage2(Controller):
    """Stiff task-space replay (Fig. 6; Eq. 30-33) with contact-force compensation through J^T.

    The error is taken in ``x = [p; phi]`` with ZYX Euler angles: ``dx = x_ref - f(q)``, ``x_dot = H^-1 [p_dot;
    omega_body]`` (Eq. 30, 33). ``law="pid"`` is the paper's structure: a PID gives the equivalent force
    ``gamma = H^-T (K_P dx + K_I int dx + K_D dx_dot)`` (the orientation part is Eq. 32, ``T^-T K_c dphi``),
    scaled by the arm's operational-space inertia at the home pose, and ``tau = J^T gamma + J^T F_s + g(q)``.
    ``law="ct"`` (default) is the same PID on the task-space error, with the arm's dynamics compensated
    (task-space computed torque): the PID sets the task acceleration, ``qdd = J^-1 (a - Jdot qd)``,
    ``tau = D qdd + C qd + g + J^T F_s``. ``F_s`` is the measured contact wrench (pen weight removed), which
    actively compensates the contact force acting on the motion.

    Diagnostics per tick: ``contact_wrench`` (6,), ``F_s`` (N, Nm; frame 0, moments about the sensor origin;
    zeros without ``compensate_contact``).
    """

    def __init__(
        self,
        arm: Arm,
        reference: TaskReference,
        K: float = 1.0,
        gains: Stage2Gains | None = None,
        *,
        law: str = "ct",
        compensate_contact: bool = True,
        friction: float = 1.0,
        payload_kg: float = 0.0,
        dt: float | None = None,
    ) -> None:
        if law not in ("ct", "pid"):
            raise ValueError(f"stage-2 law must be 'ct' or 'pid', got {law!r}")
        if not K > 0:
            raise ValueError(f"stiffness scale K must be positive, got {K}")
        self.arm = arm
        self.ref = reference
        self.K = K
        self.gains = gains or Stage2Gains()
        self.kp, self.kd, self.ki = self.gains.matrices(K)
        self.law = law
        self.compensate_contact = compensate_contact
        self.ts = TaskSpace(arm, payload_kg)
        self.comp = ToolCompensation(arm, payload_kg)
        self.limits = TorqueLimits(arm)
        self.saturation = self.limits.saturation
        self._integral = np.zeros(6)
        if dt is None:  # the control period: the reference's sampling unless told otherwise
            dt = float(reference.t[1] - reference.t[0]) if len(reference.t) > 1 else 1e-3
        self._dt = dt
        self.friction = FrictionCompensation(arm, friction)
        self._Lambda0 = self.ts.operational_inertia(reference.q[0])  # for the pid law
        self.diagnostics = diagnostics(contact_wrench=6)

    def reset(self) -> None:
        self._integral[:] = 0.0

    def update(self, state: State) -> Command:
        ts = self.ts
        x_ref, xd_ref, xdd_ref = self.ref.at(state.t)
        ts.update(state.q, state.qd, x_ref[3:])
        e = x_ref - ts.x
        self._integral += e * self._dt
        pid = self.kp * e + self.kd * (xd_ref - ts.x_dot) + self.ki * self._integral
        if self.law == "ct":
            tau = ts.torque(xdd_ref + pid)  # the PID sets the task acceleration; the model supplies D, C, g
        else:
            tau = ts.euler_force_torque(pid, self._Lambda0)  # Eq. 32 form: gamma = H^-T (PID), tau = J^T gamma + g
        if self.compensate_contact:
            Fs = self.comp.external_frame0(state.wrench, ts.sensor_rotation())
            self.diagnostics["contact_wrench"] = Fs
            tau -= ts.sensor_jacobian().T @ Fs  # the sensor reads what the world applies to the pen: cancel it
        return Command(Mode.TORQUE, self.limits(tau + self.friction(state.qd)))
