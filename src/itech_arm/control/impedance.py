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
from numpy.typing import ArrayLike, NDArray

from itech_arm.arm import Arm
from itech_arm.control.actuation import FrictionCompensation, TorqueLimits
from itech_arm.control.compensation import ToolCompensation
from itech_arm.control.task_space import TaskSpace
from itech_arm.robot import Command, Controller, Mode, State, diagnostics

FloatArray = NDArray[np.float64]
TaskRef = Callable[[float], tuple[FloatArray, FloatArray]]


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

    def __init__(self, arm: Arm, reference: TaskRef, gains: ImpedanceGains, *, friction: float = 1.0) -> None:
        self.arm = arm
        self.reference = reference
        self.g = gains
        self.ts = TaskSpace(arm)
        self.comp = ToolCompensation(arm)
        self.limits = TorqueLimits(arm)
        self.saturation = self.limits.saturation
        self.friction = FrictionCompensation(arm, friction)
        self.diagnostics = diagnostics(contact_wrench=6)

    def update(self, state: State) -> Command:
        ts, g = self.ts, self.g
        x_ref, xd_ref = self.reference(state.t)
        ts.update(state.q, state.qd, x_ref[3:])
        F = self.comp.external_frame0(state.wrench, ts.sensor_rotation())  # frame 0, moments about the sensor
        # the sensor reads what the world applies to the pen; the environment pushes back against the motion
        self.diagnostics["contact_wrench"] = F
        x_mod = x_ref + g.KF1 * F  # X_mod = X_ref - K_F1 F_env, with F_env = -F (the pen's push on the plate)
        xd_mod = xd_ref + g.KF2 * F
        gamma = g.K1 * (x_mod - ts.x) + g.K2 * (xd_mod - ts.x_dot)
        tau = ts.euler_force_torque(gamma, np.eye(6))  # Eq. 41 (orientation via T^-T, Eq. 32) + g(q)
        return Command(Mode.TORQUE, self.limits(tau + self.friction(state.qd)))
