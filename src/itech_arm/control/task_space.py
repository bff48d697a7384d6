"""Task-space quantities one control tick needs, for the pose vector ``x = [p; phi]`` of the paper (tool
position and ZYX Euler angles, frame 0), and the task-space computed-torque map.

One :meth:`TaskSpace.update` per tick evaluates Pinocchio once and gives: ``x``, ``x_dot = H^-1 [p_dot;
omega_body]`` (Eq. 30, 33), the tool and sensor Jacobians, and :meth:`TaskSpace.torque` turns a commanded
Euler-space acceleration into joint torques, ``qdd = J^-1 ([p_ddot; R T(phi) phi_ddot] - Jdot qd)``,
``tau = D qdd + C qd + g`` (Eq. 27 through RNEA). Scalar Python does the 3x3 algebra: for one tick it is faster
than numpy's per-call overhead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from itech_arm.arm import Arm

FloatArray = NDArray[np.float64]
TWO_PI = 2.0 * math.pi


class TaskSpace:
    """Per-tick task-space kinematics and dynamics of the tool (frame E) on a Pinocchio model of the arm."""

    def __init__(self, arm: Arm, payload_kg: float = 0.0) -> None:
        self.arm = arm
        self.model = arm.dynamics.model_with_payload(payload_kg)
        self.data = self.model.createData()
        self.tool_frame = self.model.getFrameId("tool")
        self.sensor_frame = self.model.getFrameId("ft_sensor")
        self._zero = np.zeros(6)
        self.q = self._zero
        self.qd = self._zero
        self.x = np.zeros(6)
        self.x_dot = np.zeros(6)
        self.J = np.zeros((6, 6))
        self.R = np.eye(3)
        self._rows = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
        self._trig = (0.0, 1.0, 0.0, 1.0)

    def update(self, q: FloatArray, qd: FloatArray, phi_near: FloatArray | None = None) -> None:
        """Evaluate the kinematics at ``(q, qd)``; Euler angles on the branch nearest ``phi_near`` (alpha, gamma
        shifted by 2 pi)."""
        m, d = self.model, self.data
        self.q, self.qd = q, qd
        pin.forwardKinematics(m, d, q, qd, self._zero)
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        self.J = J = pin.getFrameJacobian(m, d, self.tool_frame, pin.LOCAL_WORLD_ALIGNED)
        oMt = d.oMf[self.tool_frame]
        p = oMt.translation
        self.R = oMt.rotation
        rows = self.R.tolist()
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = rows
        self._rows = rows  # type: ignore[assignment]
        al = math.atan2(r10, r00)
        be = math.asin(max(-1.0, min(1.0, -r20)))
        ga = math.atan2(r21, r22)
        if phi_near is not None:
            al += TWO_PI * round((float(phi_near[0]) - al) / TWO_PI)
            ga += TWO_PI * round((float(phi_near[2]) - ga) / TWO_PI)
        sb, cb, sg, cg = math.sin(be), math.cos(be), math.sin(ga), math.cos(ga)
        self._trig = (sb, cb, sg, cg)
        v = (J @ qd).tolist()
        wx, wy, wz = v[3], v[4], v[5]
        bx = r00 * wx + r10 * wy + r20 * wz  # omega in the tool frame
        by = r01 * wx + r11 * wy + r21 * wz
        bz = r02 * wx + r12 * wy + r22 * wz
        u = (sg * by + cg * bz) / cb
        self.x = np.array([p[0], p[1], p[2], al, be, ga])
        self.x_dot = np.array([v[0], v[1], v[2], u, cg * by - sg * bz, bx + u * sb])  # Eq. 30, 33

    def torque(self, a_euler: FloatArray) -> FloatArray:
        """Joint torques (Nm) that give the Euler-space acceleration ``a_euler`` = [p_ddot; phi_ddot]:
        ``omega_dot_body = T(phi) phi_ddot`` (Eq. 31), then ``qdd = J^-1 (a - Jdot qd)`` and RNEA."""
        m, d = self.model, self.data
        sb, cb, sg, cg = self._trig
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._rows
        a0, a1, a2, ea, eb, eg = a_euler.tolist()
        ox = -sb * ea + eg
        oy = sg * cb * ea + cg * eb
        oz = cg * cb * ea - sg * eb
        a = np.array(
            [a0, a1, a2, r00 * ox + r01 * oy + r02 * oz, r10 * ox + r11 * oy + r12 * oz, r20 * ox + r21 * oy + r22 * oz]
        )
        a -= pin.getFrameClassicalAcceleration(m, d, self.tool_frame, pin.LOCAL_WORLD_ALIGNED).vector
        return np.asarray(pin.rnea(m, d, self.q, self.qd, np.linalg.solve(self.J, a)), dtype=np.float64)

    def euler_force_torque(self, gamma: FloatArray, Lambda: FloatArray) -> FloatArray:
        """The paper's PID form: an Euler-space generalised force ``gamma`` (orientation part turned into a body
        moment by ``T^-T``, Eq. 32), scaled by the operational inertia ``Lambda``, through ``J^T``, plus g(q)."""
        from itech_arm.kinematics import euler

        m, d = self.model, self.data
        phi = self.x[3:]
        mb = np.linalg.solve(euler.euler_rate_matrix(phi).T, gamma[3:])
        w = np.concatenate([gamma[:3], self.R @ mb])
        return np.asarray(self.J.T @ (Lambda @ w) + pin.computeGeneralizedGravity(m, d, self.q), dtype=np.float64)

    def sensor_jacobian(self) -> FloatArray:
        """Geometric Jacobian of the sensor origin, frame 0 (valid after :meth:`update`)."""
        return np.asarray(
            pin.getFrameJacobian(self.model, self.data, self.sensor_frame, pin.LOCAL_WORLD_ALIGNED), dtype=np.float64
        )

    def sensor_rotation(self) -> FloatArray:
        """The sensor frame's orientation in frame 0 (valid after :meth:`update`)."""
        return np.asarray(self.data.oMf[self.sensor_frame].rotation, dtype=np.float64)

    def operational_inertia(self, q: FloatArray) -> FloatArray:
        """``Lambda = (J D^-1 J^T)^-1`` at ``q`` (kg, kg m^2)."""
        m, d = self.model, self.data
        D = pin.crba(m, d, q)
        J = pin.computeFrameJacobian(m, d, q, self.tool_frame, pin.LOCAL_WORLD_ALIGNED)
        return np.asarray(np.linalg.inv(J @ np.linalg.solve(D, J.T)), dtype=np.float64)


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
