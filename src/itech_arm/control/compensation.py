"""The wrist sensor's reading with the tool's weight removed: what the world applies to the pen.

The pen (and any payload) hangs on the wrist F/T sensor, so at rest the sensor reads the tool's weight. Every
controller that feeds the measured contact back (stage 1, stage 2, hybrid, impedance, the collision monitor)
removes it first, with the sensor's orientation from the encoders.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.kinematics.chain import tool_inertias

FloatArray = NDArray[np.float64]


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


def normal_forces(arm: Arm, q: FloatArray, wrench: FloatArray, normal: FloatArray) -> FloatArray:
    """The normal contact force (N, compression positive) the wrist sensor measured at every sample: the pen's
    weight removed, the force the plate applies to the pen projected on ``-normal`` (frame 0).

    ``q`` (N, 6) rad are the encoders, ``wrench`` (N, 6) the sensor's readings (sensor frame), ``normal`` (3,)
    the plate's normal, away from the robot.

    >>> arm = Arm.default()
    >>> R_s = arm.frame_pose(arm.home, "ft_sensor")[:3, :3]
    >>> push = ToolCompensation(arm).weight_wrench(R_s) + np.r_[R_s.T @ [0.0, -2.0, 0.0], 0, 0, 0]
    >>> normal_forces(arm, arm.home[None], push[None], np.array([0.0, 1.0, 0.0])).round(9).tolist()
    [2.0]
    """
    comp = ToolCompensation(arm)
    out = np.empty(len(q))
    for k in range(len(q)):
        R_s = arm.frame_pose(q[k], "ft_sensor")[:3, :3]
        out[k] = -normal @ (R_s @ comp.external(wrench[k], R_s)[:3])
    return out
