"""Two-stage kinesthetic teaching through one wrist F/T sensor (Section 5.1.1, Fig. 4 and 6).

Stage 1 (:class:`Stage1`, Eq. 29): the operator guides the pen; the arm, which cannot be back-driven by hand,
follows the wrench measured at the wrist through the transposed Jacobian, scaled by the force-sensitivity gains
K, with virtual damping and gravity compensation:

    tau = K (J_s^T F_k) - K_v qd + g(q)  [+ friction compensation]

Stage 2 (:class:`Stage2`, Eq. 30-33): the arm replays the recorded motion stiffly, in task space with ZYX Euler
angles, and the measured contact force is fed back through J^T; the now-free sensor records the contact force.

Both read only the encoders, the wrist sensor and the clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.actuation import FrictionCompensation, TorqueLimits
from itech_arm.control.task_space import TaskSpace
from itech_arm.kinematics import euler
from itech_arm.kinematics.chain import tool_inertias
from itech_arm.robot import Command, Controller, Mode, State

FloatArray = NDArray[np.float64]
TWO_PI = 2.0 * math.pi


class ToolCompensation:
    """The pen's weight as the wrist sensor sees it, to subtract from readings (sensor frame, N and Nm).

    The pen (mass m, centre of mass c in the sensor frame) hangs on the sensor: at rest the sensor reads
    ``f = R_s^T m g`` and ``t = c x f``, with ``R_s`` the sensor's orientation in frame 0 from the encoders.

    >>> arm = Arm.default()
    >>> comp = ToolCompensation(arm)
    >>> w = comp.weight_wrench(arm.frame_pose(arm.home, "ft_sensor")[:3, :3])
    >>> round(float(np.linalg.norm(w[:3])), 4)  # 30 g of pen
    0.2943
    """

    def __init__(self, arm: Arm, extra_mass: float = 0.0) -> None:
        d = arm.description
        (_, _, _), (mp, cp, _) = tool_inertias(d)
        from itech_arm.kinematics.chain import sensor_placement

        Ts = sensor_placement(d)
        self.mass = mp + extra_mass
        self.com = Ts[:3, :3].T @ (cp - Ts[:3, 3])  # in the sensor frame
        self.gravity = arm.gravity
        self._mg = (self.mass * self.gravity).tolist()
        self._c = self.com.tolist()

    def weight_wrench(self, R_s: FloatArray) -> FloatArray:
        """The reading the pen's weight alone produces, sensor frame (6,)."""
        f = R_s.T @ (self.mass * self.gravity)
        return np.concatenate([f, np.cross(self.com, f)])

    def external(self, wrench: FloatArray, R_s: FloatArray) -> FloatArray:
        """The reading with the pen's weight removed: what the world applies to the pen (sensor frame)."""
        return np.asarray(wrench - self.weight_wrench(R_s), dtype=np.float64)

    def external_frame0(self, wrench: FloatArray, R_s: FloatArray) -> FloatArray:
        """:meth:`external` expressed in frame 0 (moments about the sensor origin), in one pass of scalar code:
        ``f = R_s f_s - m g``, ``t = R_s t_s - (R_s c) x m g``."""
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = R_s.tolist()
        fx, fy, fz, tx, ty, tz = wrench.tolist()
        gx, gy, gz = self._mg
        cx, cy, cz = self._c
        px, py, pz = a0 * cx + a1 * cy + a2 * cz, b0 * cx + b1 * cy + b2 * cz, c0 * cx + c1 * cy + c2 * cz
        return np.array(
            [
                a0 * fx + a1 * fy + a2 * fz - gx,
                b0 * fx + b1 * fy + b2 * fz - gy,
                c0 * fx + c1 * fy + c2 * fz - gz,
                a0 * tx + a1 * ty + a2 * tz - (py * gz - pz * gy),
                b0 * tx + b1 * ty + b2 * tz - (pz * gx - px * gz),
                c0 * tx + c1 * ty + c2 * tz - (px * gy - py * gx),
            ]
        )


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
        self.last_Fk = np.zeros(6)

    def update(self, state: State) -> Command:
        m, d = self.model, self.data
        q, qd = state.q, state.qd
        J = pin.computeFrameJacobian(m, d, q, self.sensor_frame, pin.LOCAL_WORLD_ALIGNED)
        Fk = self.tool.external_frame0(state.wrench, d.oMf[self.sensor_frame].rotation)
        self.last_Fk = Fk
        g = self.gains
        tau_k = J.T @ Fk  # Eq. 29: the operator's wrench as joint torques
        tau = g.K * tau_k  # scaled by the force sensitivity K
        if g.Ki is not None:
            self._integral += (g.Ki * tau_k - g.leak * self._integral) * self._dt
            tau += self._integral
        tau -= g.Kv * qd  # virtual damping
        tau += pin.computeGeneralizedGravity(m, d, q)
        return Command(Mode.TORQUE, self.limits(tau + self.friction(qd)))  # friction compensation, limits


@dataclass(frozen=True)
class TaskReference:
    """A task-space reference sampled at the control rate: tool position (m) and ZYX angles (rad), their rates
    and accelerations, frame 0, from the stage-1 recording through forward kinematics."""

    t: FloatArray
    x: FloatArray  # (N, 6): p, phi
    xd: FloatArray  # (N, 6): p_dot, phi_dot
    xdd: FloatArray  # (N, 6)
    q: FloatArray  # (N, 6): the recorded joint angles (a warm start for nothing but plots)

    @staticmethod
    def from_joints(arm: Arm, t: FloatArray, q: FloatArray, qd: FloatArray) -> TaskReference:
        """x = f(q), x_dot = J_A(q) qd, x_ddot by differentiating x_dot (central differences)."""
        n = len(t)
        x = np.empty((n, 6))
        xd = np.empty((n, 6))
        T = arm.fk_batch(q)
        x[:, :3] = T[:, :3, 3]
        x[:, 3:] = np.unwrap(euler.zyx_from_matrix(T[:, :3, :3]), axis=0)
        for k in range(n):
            xd[k] = arm.jacobian_analytic(q[k]) @ qd[k]
        xdd = np.asarray(np.gradient(xd, t, axis=0), dtype=np.float64) if n > 1 else np.zeros_like(xd)
        return TaskReference(t, x, xd, xdd, q)

    def index(self, t: float) -> int:
        """The index of the sample nearest to time ``t`` (s), held at the ends.

        >>> ref = TaskReference(np.arange(4) * 0.001, *(np.zeros((4, 6)),) * 4)
        >>> ref.index(0.0012), ref.index(-1.0), ref.index(9.0)
        (1, 0, 3)
        """
        t0, rate, last = self._index
        k = int((t - t0) * rate + 0.5)
        return 0 if k < 0 else (last if k > last else k)

    def at(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The sample nearest to time ``t`` (the reference is sampled at the control rate), held at the ends."""
        k = self.index(t)
        return self.x[k], self.xd[k], self.xdd[k]

    @property
    def _index(self) -> tuple[float, float, int]:
        idx = self.__dict__.get("_idx")
        if idx is None:
            rate = 1.0 / float(self.t[1] - self.t[0]) if len(self.t) > 1 else 1.0
            idx = (float(self.t[0]), rate, len(self.t) - 1)
            object.__setattr__(self, "_idx", idx)
        return idx


@dataclass(frozen=True)
class Stage2Gains:
    """Nominal stage-2 gains (K = 1): task-space natural frequencies (rad/s) for position and orientation and an
    integral corner; ``K`` scales stiffness and integral gain, the derivative gain with sqrt(K) so that the damping
    ratio is the same at every K (our reading of the paper's "stiffness" K = 0.1-1)."""

    omega_p: float = 40.0
    omega_o: float = 30.0
    zeta: float = 1.0
    integral: float = 0.1  # K_I = integral * omega^3

    def matrices(self, K: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Diagonal K_P (1/s^2), K_D (1/s), K_I (1/s^3) for the 6 task coordinates at stiffness scale ``K``."""
        w = np.array([self.omega_p] * 3 + [self.omega_o] * 3)
        kp = K * w * w
        kd = np.sqrt(K) * 2.0 * self.zeta * w
        ki = K * self.integral * w**3
        return kp, kd, ki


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
        self.last_contact = np.zeros(6)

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
            self.last_contact = Fs
            tau -= ts.sensor_jacobian().T @ Fs  # the sensor reads what the world applies to the pen: cancel it
        return Command(Mode.TORQUE, self.limits(tau + self.friction(state.qd)))
