"""First-order impedance control (Section 5.2, Fig. 10; Eq. 39-41).

The mechanical impedance relates the force on the end effector to its motion (Eq. 39, read as force over
velocity): ``Z_m(s) = F(s) / (s X(s))`` with ``s Z_m(s) = M s^2 + D s + K`` (Eq. 40). The paper's loop shapes
damping and stiffness, not inertia (M = 0, "first-order impedance"): the position and velocity references are
modified by the measured contact wrench,

    X_mod = X_ref - K_F1 F,    X_dot_mod = X_dot_ref - K_F2 F,

and the joint torques come from a task-space PD through the transposed Jacobian (Eq. 41),

    tau = J^T (K_1 dX + K_2 dX_dot) + g(q),    dX = X_mod - X,

with ``X = [p; phi]`` (ZYX Euler angles, the orientation part turned into a moment by T^-T as in Eq. 32).
:func:`modification_gains` picks K_F1, K_F2 for a desired stiffness K_d and damping D_d along each axis.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from itech_arm.arm import Arm
from itech_arm.compiled import kernel
from itech_arm.control import task_space
from itech_arm.control.actuation import FrictionCompensation, TorqueLimits, actuate, actuation_parameters
from itech_arm.control.compensation import ToolCompensation, external_frame0
from itech_arm.control.task_space import TaskSpace
from itech_arm.robot import Command, Controller, Mode, State, diagnostics

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
TaskRef = Callable[[float], tuple[FloatArray, FloatArray]]

# Impedance's buffer: F (its diagnostics record), the command; its parameters: K_1, K_2, K_F1, K_F2, the tool,
# the actuation
IM_F, IM_OUT, IM_BUFFER = 0, 6, 12
IM_K1, IM_K2, IM_KF1, IM_KF2, IM_RTS, IM_TOOL, IM_ACT = 0, 6, 12, 18, 24, 33, 39


@kernel
def eq41_torque(
    x_ref: FloatArray, xd_ref: FloatArray, qd: FloatArray, wrench: FloatArray, J: FloatArray, p_tool: FloatArray,
    R: FloatArray, g: FloatArray, p: FloatArray, ts: FloatArray, buf: FloatArray, saturated: IntArray,
) -> None:  # fmt: skip
    """Fig. 10 and Eq. 41: the sensed wrench ``F`` (pen's weight removed, frame 0) into ``buf[IM_F:]``, the
    modified references ``X_mod = X_ref + K_F1 F``, ``X_dot_mod = X_dot_ref + K_F2 F`` (``F`` is what the world
    applies to the pen: the environment's push is ``-F``), ``gamma = K_1 (X_mod - X) + K_2 (X_dot_mod - X_dot)``
    with ``X = [p; phi]`` (:func:`~itech_arm.control.task_space.task_state`, Euler branch nearest ``x_ref``),
    ``tau = J^T w(gamma) + g(q)`` (the orientation part through ``T^-T``, Eq. 32:
    :func:`~itech_arm.control.task_space.euler_wrench`), then friction compensation and the torque limits into
    ``buf[IM_OUT:]``."""
    R_s = np.empty((3, 3))  # the sensor's orientation, from the tool's
    task_space.sensor_rotation(R, p[IM_RTS : IM_RTS + 9].reshape(3, 3), R_s)
    F = buf[IM_F : IM_F + 6]
    external_frame0(wrench, R_s, p[IM_TOOL : IM_TOOL + 6], F)
    task_space.task_state(J, p_tool, R, qd, x_ref[3:6], True, ts)
    gamma = np.empty(6)
    for i in range(6):
        x_mod = x_ref[i] + p[IM_KF1 + i] * F[i]
        xd_mod = xd_ref[i] + p[IM_KF2 + i] * F[i]
        gamma[i] = p[IM_K1 + i] * (x_mod - ts[task_space.X + i]) + p[IM_K2 + i] * (xd_mod - ts[task_space.XD + i])
    w = np.empty(6)
    task_space.euler_wrench(gamma, ts, R, w)
    tau = np.empty(6)
    for j in range(6):
        acc = 0.0
        for i in range(6):
            acc += J[i, j] * w[i]
        tau[j] = acc + g[j]
    actuate(tau, qd, p[IM_ACT:], saturated, buf[IM_OUT : IM_OUT + 6])


def modification_gains(K_d: ArrayLike, D_d: ArrayLike, K1: ArrayLike, K2: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """K_F1 (m/N) and K_F2 (m/(N s)) that give the first-order impedance ``F = K_d dx + D_d dx_dot`` (Eq. 40
    with M = 0) at low frequency, for the PD gains K1 (N/m) and K2 (N s/m) of Eq. 41, per axis.

    With the modified references the loop's impedance is ``Z(s) = (K1 + K2 s) / (1 + K1 K_F1 + K2 K_F2 s)``;
    matching its value and slope at s = 0 to ``K_d + D_d s`` gives ``K_F1 = 1/K_d - 1/K1`` and
    ``K_F2 = (K2 (1 + K1 K_F1) - D_d (1 + K1 K_F1)^2) / (K1 K2)``. ``K_d = inf`` keeps an axis stiff (zeros).

    >>> kf1, kf2 = modification_gains([100.0], [50.0], [20000.0], [2000.0])
    >>> round(float(kf1[0]), 5), round(float(kf2[0]), 4)
    (0.00995, -0.04)
    """
    Kd = np.asarray(K_d, dtype=np.float64)
    Dd = np.asarray(D_d, dtype=np.float64)
    k1 = np.asarray(K1, dtype=np.float64)
    k2 = np.asarray(K2, dtype=np.float64)
    stiff = ~np.isfinite(Kd)
    with np.errstate(divide="ignore", invalid="ignore"):
        kf1 = np.where(stiff, 0.0, 1.0 / Kd - 1.0 / k1)
        g = 1.0 + k1 * kf1
        kf2 = np.where(stiff, 0.0, (k2 * g - Dd * g * g) / (k1 * k2))
    return np.asarray(kf1, dtype=np.float64), np.asarray(kf2, dtype=np.float64)


@dataclass(frozen=True)
class ImpedanceGains:
    """Eq. 41's PD gains per task coordinate ([x, y, z] in N/m and N s/m; [alpha, beta, gamma] in Nm/rad and
    Nm s/rad) and the reference modification gains K_F1, K_F2 per coordinate (the contact wrench's
    [f; moment] components act on the same coordinate)."""

    K1: FloatArray
    K2: FloatArray
    KF1: FloatArray
    KF2: FloatArray

    @staticmethod
    def compliant_along(normal_axis: int = 1, K_d: float = 80.0, D_d: float = 40.0) -> ImpedanceGains:
        """Stiff in the plate's plane and in orientation; along the plate normal (task axis ``normal_axis``)
        the first-order impedance ``K_d`` (N/m), ``D_d`` (N s/m)."""
        K1 = np.array([30_000.0, 30_000.0, 30_000.0, 150.0, 150.0, 150.0])
        K2 = np.array([2_000.0, 2_000.0, 2_000.0, 6.0, 6.0, 6.0])
        Kd = np.full(6, np.inf)
        Dd = np.zeros(6)
        Kd[normal_axis], Dd[normal_axis] = K_d, D_d
        KF1, KF2 = modification_gains(Kd, Dd, K1, K2)
        return ImpedanceGains(K1, K2, KF1, KF2)


class Impedance(Controller):
    """Eq. 41 with the modified references of Fig. 10: ``tau = J^T (K_1 dX + K_2 dX_dot) + g(q)``, plus the
    description's friction model as compensation (the real arm's harmonic drives would otherwise dominate).

    Diagnostics per tick: ``contact_wrench`` (6,), the sensed wrench F (N, Nm; frame 0, pen's weight removed).
    """

    def __init__(
        self, arm: Arm, reference: TaskRef, gains: ImpedanceGains, *, friction: float = 1.0, compiled: bool = True
    ) -> None:
        self.arm = arm
        self.reference = reference
        self.g = gains
        self.compiled = compiled
        self.ts = TaskSpace(arm, compiled=compiled)
        self.comp = ToolCompensation(arm)
        self.limits = TorqueLimits(arm)
        self.saturation = self.limits.saturation
        self.friction = FrictionCompensation(arm, friction)
        self._buf = np.zeros(IM_BUFFER)
        self.diagnostics = self._buf[IM_F : IM_F + 6].view(diagnostics(contact_wrench=6).dtype).reshape(())
        self._command = Command(Mode.TORQUE, self._buf[IM_OUT : IM_OUT + 6])
        g = gains
        self._p = np.r_[
            g.K1, g.K2, g.KF1, g.KF2, self.ts.R_ts.ravel(), self.comp.packed,
            actuation_parameters(self.friction, self.limits),
        ]  # fmt: skip
        self._g = self.ts.data.g  # a view of Pinocchio's data

    def update(self, state: State) -> Command:
        if not self.compiled:
            return self.update_plain(state)
        ts = self.ts
        m, d, q = ts.model, ts.data, state.q
        x_ref, xd_ref = self.reference(state.t)
        J = pin.computeFrameJacobian(m, d, q, ts.tool_frame, pin.LOCAL_WORLD_ALIGNED)  # (and the tool's placement)
        pin.computeGeneralizedGravity(m, d, q)
        eq41_torque(
            x_ref, xd_ref, state.qd, state.wrench, J, ts.p, ts.R, self._g, self._p, ts._buf, self._buf,
            self.saturation.torque,
        )  # fmt: skip
        return self._command

    def update_plain(self, state: State) -> Command:
        """Eq. 41 in numpy (what the compiled :meth:`update` is tested against)."""
        ts, g = self.ts, self.g
        x_ref, xd_ref = self.reference(state.t)
        ts.update(state.q, state.qd, x_ref[3:])
        F = self.comp.external_frame0_plain(state.wrench, ts.sensor_rotation())  # frame 0, moments about the sensor
        # the sensor reads what the world applies to the pen; the environment pushes back against the motion
        self.diagnostics["contact_wrench"] = F
        x_mod = x_ref + g.KF1 * F  # X_mod = X_ref - K_F1 F_env, with F_env = -F (the pen's push on the plate)
        xd_mod = xd_ref + g.KF2 * F
        gamma = g.K1 * (x_mod - ts.x) + g.K2 * (xd_mod - ts.x_dot)
        tau = ts.euler_force_torque(gamma, np.eye(6))  # Eq. 41 (orientation via T^-T, Eq. 32) + g(q)
        return Command(Mode.TORQUE, self.limits(tau + self.friction.plain(state.qd)))
