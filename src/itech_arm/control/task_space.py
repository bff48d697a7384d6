"""Task-space quantities one control tick needs, for the pose vector ``x = [p; phi]`` of the paper (tool
position and ZYX Euler angles, frame 0), and the task-space computed-torque map.

One :meth:`TaskSpace.update` per tick evaluates Pinocchio once and gives: ``x``, ``x_dot = H^-1 [p_dot;
omega_body]`` (Eq. 30, 33), the tool and sensor Jacobians, and :meth:`TaskSpace.torque` turns a commanded
Euler-space acceleration into joint torques, ``qdd = J^-1 ([p_ddot; R T(phi) phi_ddot] - Jdot qd)``,
``tau = D qdd + C qd + g`` (Eq. 27 through RNEA). The algebra between the Pinocchio calls is compiled
(:func:`task_state`, :func:`joint_acceleration`, :func:`euler_wrench`, :func:`sensor_wrench_torque`); each has
its plain numpy version beside it (``*_plain``), and ``TaskSpace(..., compiled=False)`` runs on those.

Pinocchio's results are read through views of its own data (the frames' placements, ``data.g``), taken once:
they are overwritten by the next evaluation, as are :attr:`TaskSpace.x` and :attr:`TaskSpace.x_dot`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from itech_arm.addressed import Block, block_at, floats, fmatrix, ints, rows
from itech_arm.arm import Arm
from itech_arm.compiled import kernel
from itech_arm.kinematics import euler

FloatArray = NDArray[np.float64]
TWO_PI = 2.0 * math.pi

# TaskSpace's buffer: x (6), x_dot (6), sin/cos of beta and gamma (4)
X, XD, TRIG, TASK = 0, 6, 12, 16


@kernel
def task_state(
    J: FloatArray, p: FloatArray, R: FloatArray, qd: FloatArray, phi_near: FloatArray, near: bool, buf: FloatArray
) -> None:
    """``x = [p; phi]`` with ``phi`` the ZYX angles of ``R`` (alpha and gamma shifted by 2 pi to the branch
    nearest ``phi_near`` if ``near``), and ``x_dot = H^-1 [p_dot; omega_body]`` (Eq. 30, 33) from the tool's
    geometric Jacobian ``J`` (frame 0) and the joint rates, into ``buf[X:]``, ``buf[XD:]``; sin and cos of beta
    and gamma into ``buf[TRIG:]`` (for Eq. 31)."""
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    al = math.atan2(r10, r00)
    be = math.asin(max(-1.0, min(1.0, -r20)))
    ga = math.atan2(r21, r22)
    if near:
        al += TWO_PI * round((phi_near[0] - al) / TWO_PI)
        ga += TWO_PI * round((phi_near[2] - ga) / TWO_PI)
    sb, cb, sg, cg = math.sin(be), math.cos(be), math.sin(ga), math.cos(ga)
    v0 = v1 = v2 = wx = wy = wz = 0.0
    for j in range(6):
        v0 += J[0, j] * qd[j]
        v1 += J[1, j] * qd[j]
        v2 += J[2, j] * qd[j]
        wx += J[3, j] * qd[j]
        wy += J[4, j] * qd[j]
        wz += J[5, j] * qd[j]
    bx = r00 * wx + r10 * wy + r20 * wz  # omega in the tool frame
    by = r01 * wx + r11 * wy + r21 * wz
    bz = r02 * wx + r12 * wy + r22 * wz
    u = (sg * by + cg * bz) / cb
    buf[X], buf[X + 1], buf[X + 2], buf[X + 3], buf[X + 4], buf[X + 5] = p[0], p[1], p[2], al, be, ga
    buf[XD], buf[XD + 1], buf[XD + 2] = v0, v1, v2
    buf[XD + 3], buf[XD + 4], buf[XD + 5] = u, cg * by - sg * bz, bx + u * sb  # Eq. 30, 33
    buf[TRIG], buf[TRIG + 1], buf[TRIG + 2], buf[TRIG + 3] = sb, cb, sg, cg


def task_state_plain(
    J: FloatArray, p: FloatArray, R: FloatArray, qd: FloatArray, phi_near: FloatArray, near: bool, buf: FloatArray
) -> None:
    """:func:`task_state` in numpy (``kinematics.euler``'s Eq. 30-33)."""
    phi = euler.zyx_from_matrix(R)
    if near:
        phi[0] += TWO_PI * round((float(phi_near[0]) - phi[0]) / TWO_PI)
        phi[2] += TWO_PI * round((float(phi_near[2]) - phi[2]) / TWO_PI)
    v = J @ qd
    buf[X : X + 3], buf[X + 3 : X + 6] = p, phi
    buf[XD : XD + 3] = v[:3]
    buf[XD + 3 : XD + 6] = euler.euler_rate_matrix_inv(phi) @ (R.T @ v[3:])  # Eq. 33
    buf[TRIG : TRIG + 4] = math.sin(phi[1]), math.cos(phi[1]), math.sin(phi[2]), math.cos(phi[2])


@kernel
def joint_acceleration(
    a_euler: FloatArray, buf: FloatArray, R: FloatArray, bias: FloatArray, J: FloatArray, qdd: FloatArray
) -> None:
    """``qdd = J^-1 ([p_ddot; R T(phi) phi_ddot] - Jdot qd)``: the commanded Euler-space acceleration as a body
    angular acceleration (Eq. 31, the ``T(phi)`` of ``buf[TRIG:]``, with ``T_dot phi_dot`` left out as the
    paper does), in frame 0, less the tool's bias acceleration ``Jdot qd`` (``bias``), through J^-1."""
    sb, cb, sg, cg = buf[TRIG], buf[TRIG + 1], buf[TRIG + 2], buf[TRIG + 3]
    ea, eb, eg = a_euler[3], a_euler[4], a_euler[5]
    ox = -sb * ea + eg
    oy = sg * cb * ea + cg * eb
    oz = cg * cb * ea - sg * eb
    a = np.empty(6)
    for i in range(3):
        a[i] = a_euler[i] - bias[i]
        a[3 + i] = R[i, 0] * ox + R[i, 1] * oy + R[i, 2] * oz - bias[3 + i]
    qdd[:] = np.linalg.solve(J, a)


def joint_acceleration_plain(
    a_euler: FloatArray, buf: FloatArray, R: FloatArray, bias: FloatArray, J: FloatArray, qdd: FloatArray
) -> None:
    """:func:`joint_acceleration` in numpy."""
    sb, cb, sg, cg = buf[TRIG : TRIG + 4]
    T = np.array([[-sb, 0.0, 1.0], [sg * cb, cg, 0.0], [cg * cb, -sg, 0.0]])  # Eq. 31
    a = np.r_[a_euler[:3], R @ (T @ a_euler[3:])] - bias
    qdd[:] = np.linalg.solve(J, a)


@kernel
def euler_wrench(gamma: FloatArray, buf: FloatArray, R: FloatArray, w: FloatArray) -> None:
    """The paper's Euler-space generalised force ``gamma = [f; gamma_phi]`` as a wrench in frame 0: the
    orientation part turned into a body moment by ``T(phi)^-T`` (Eq. 32, closed form), then by ``R``."""
    sb, cb, sg, cg = buf[TRIG], buf[TRIG + 1], buf[TRIG + 2], buf[TRIG + 3]
    g0, g1, g2 = gamma[3], gamma[4], gamma[5]
    m0 = g2
    m1 = (sg / cb) * g0 + cg * g1 + (sg * sb / cb) * g2
    m2 = (cg / cb) * g0 - sg * g1 + (cg * sb / cb) * g2
    for i in range(3):
        w[i] = gamma[i]
        w[3 + i] = R[i, 0] * m0 + R[i, 1] * m1 + R[i, 2] * m2


def euler_wrench_plain(gamma: FloatArray, buf: FloatArray, R: FloatArray, w: FloatArray) -> None:
    """:func:`euler_wrench` in numpy (Eq. 32 by a linear solve)."""
    phi = np.array([0.0, math.atan2(buf[TRIG], buf[TRIG + 1]), math.atan2(buf[TRIG + 2], buf[TRIG + 3])])
    w[:3], w[3:] = gamma[:3], R @ np.linalg.solve(euler.euler_rate_matrix(phi).T, gamma[3:])


@kernel
def sensor_rotation(R: FloatArray, R_ts: FloatArray, R_s: FloatArray) -> None:
    """``R_s = R R_ts``: the sensor's orientation in frame 0 from the tool's (same body; ``R_ts`` constant)."""
    for i in range(3):
        for j in range(3):
            R_s[i, j] = R[i, 0] * R_ts[0, j] + R[i, 1] * R_ts[1, j] + R[i, 2] * R_ts[2, j]


@kernel
def sensor_wrench_torque(J: FloatArray, R_s: FloatArray, c_tool: FloatArray, F: FloatArray, tau: FloatArray) -> None:
    """``tau += J_s^T F``: the joint torques of a wrench ``F = [f; m]`` (frame 0, moment about the sensor origin)
    from the tool's Jacobian ``J`` alone. Sensor and tool sit on the same body, so ``J_s^T F = J^T [f; m + r x f]``
    with ``r = p_s - p_tool = -R_s c_tool`` (``c_tool``: the tool point in the sensor frame): the moment moved
    to the tool point."""
    rx = -(R_s[0, 0] * c_tool[0] + R_s[0, 1] * c_tool[1] + R_s[0, 2] * c_tool[2])
    ry = -(R_s[1, 0] * c_tool[0] + R_s[1, 1] * c_tool[1] + R_s[1, 2] * c_tool[2])
    rz = -(R_s[2, 0] * c_tool[0] + R_s[2, 1] * c_tool[1] + R_s[2, 2] * c_tool[2])
    f0, f1, f2 = F[0], F[1], F[2]
    m0 = F[3] + (ry * f2 - rz * f1)
    m1 = F[4] + (rz * f0 - rx * f2)
    m2 = F[5] + (rx * f1 - ry * f0)
    for j in range(6):
        tau[j] += J[0, j] * f0 + J[1, j] * f1 + J[2, j] * f2 + J[3, j] * m0 + J[4, j] * m1 + J[5, j] * m2


def sensor_wrench_torque_plain(J_s: FloatArray, F: FloatArray, tau: FloatArray) -> None:
    """:func:`sensor_wrench_torque` in numpy, from the sensor's own Jacobian: ``tau += J_s^T F``."""
    tau += J_s.T @ F


# --- Pinocchio's kinematics of a serial chain, to the last bit -------------------------------------------------
# Each Pinocchio call from Python costs 0.2-1 us of binding before its arithmetic (more between two physics steps),
# so a controller that needs a frame's placement, Jacobian and bias acceleration besides the dynamics pays for
# three or four calls where one pass of the model would do. The kernels below take what one Pinocchio pass left
# in its data (the joints' local placements liMi, from any algorithm that runs the joints: the gravity, RNEA,
# forwardKinematics; or the world placements oMi and the joints' velocities and accelerations, from
# forwardKinematics) and do the rest as Pinocchio's own code does it, in its order of operations: the frame's
# placement (updateFramePlacement), its Jacobian in LOCAL_WORLD_ALIGNED (computeFrameJacobian) and its classical
# acceleration there (getFrameClassicalAcceleration). Eigen sums a 3x3 product's rows 0 and 1 as k = 0, 1, 2 and
# row 2 as k = 1, 2, then 0 (its two-double packets, then the odd row; measured on the PyPI wheel, pin 4.1): with
# that order, and no fused multiply-adds, every result is Pinocchio's bit for bit (tests/test_kernels.py checks
# them against the calls they replace, bit for bit and to 1e-12). The model is the controller's Pinocchio model:
# the kernels only compose the placements Pinocchio computed. :class:`Chain` says when a model is such a chain.
# A chain's block (:class:`Chain`, by address): for joints 1..n liMi (rotation, translation), then oMi, then the
# frame's constant placement in its joint, its world placement (views of data.oMf), the joint's velocity and
# acceleration (linear, angular; views of data.v, data.a), the joints' axes (0, 1, 2: x, y, z), the Jacobian and
# the bias acceleration (the kernels' outputs).


@kernel
def rotate(R: FloatArray, v: FloatArray, out: FloatArray) -> None:
    """``out = R v`` (3x3 times 3) with Eigen's roundings (rows 0, 1 summed in order; row 2 as 1, 2, then 0)."""
    v0, v1, v2 = v[0], v[1], v[2]
    out[0] = (R[0, 0] * v0 + R[0, 1] * v1) + R[0, 2] * v2
    out[1] = (R[1, 0] * v0 + R[1, 1] * v1) + R[1, 2] * v2
    out[2] = (R[2, 1] * v1 + R[2, 2] * v2) + R[2, 0] * v0


@kernel
def se3_product(Ra: FloatArray, pa: FloatArray, Rb: FloatArray, pb: FloatArray, R: FloatArray, p: FloatArray) -> None:
    """Pinocchio's ``(Ra, pa) * (Rb, pb) = (Ra Rb, Ra pb + pa)``, Eigen's roundings (``R``, ``p``: other arrays)."""
    for c in range(3):
        b0, b1, b2 = Rb[0, c], Rb[1, c], Rb[2, c]
        R[0, c] = (Ra[0, 0] * b0 + Ra[0, 1] * b1) + Ra[0, 2] * b2
        R[1, c] = (Ra[1, 0] * b0 + Ra[1, 1] * b1) + Ra[1, 2] * b2
        R[2, c] = (Ra[2, 1] * b1 + Ra[2, 2] * b2) + Ra[2, 0] * b0
    rotate(Ra, pb, p)
    for i in range(3):
        p[i] += pa[i]


@kernel
def chain_forward(address: int, n: int) -> None:
    """forwardKinematics' placements from the local ones: ``oMi[1] = liMi[1]``, ``oMi[k] = oMi[k-1] liMi[k]``."""
    b = block_at(address, 4 * n + 11)
    fmatrix(b, 2 * n, 3)[:, :] = fmatrix(b, 0, 3)
    floats(b, 2 * n + 1)[:] = floats(b, 1)
    for k in range(1, n):
        se3_product(
            fmatrix(b, 2 * n + 2 * k - 2, 3), floats(b, 2 * n + 2 * k - 1), fmatrix(b, 2 * k, 3),
            floats(b, 2 * k + 1), fmatrix(b, 2 * n + 2 * k, 3), floats(b, 2 * n + 2 * k + 1),
        )  # fmt: skip


@kernel
def frame_kinematics(address: int, n: int, bias: bool) -> None:
    """From the world placements oMi (and, with ``bias``, the last joint's velocity and acceleration): the
    frame's placement ``oMf = oMi[n] M_frame`` (updateFramePlacement), its Jacobian in LOCAL_WORLD_ALIGNED,
    column k ``[(p_k - p_f) x a_k; a_k]`` with ``a_k`` the joint's axis in the world (computeFrameJacobian: the
    joint's motion subspace acted on by its placement shifted to the frame's origin), and its classical
    acceleration there (getFrameClassicalAcceleration: the joint's velocity and acceleration moved to the frame's
    origin and rotated to the world, plus ``omega x v``): ``Jdot qd`` when the acceleration was taken at qdd = 0."""
    b = block_at(address, 4 * n + 11)
    R_n, p_n = fmatrix(b, 4 * n - 2, 3), floats(b, 4 * n - 1)
    R_f, p_f = fmatrix(b, 4 * n + 2, 3), floats(b, 4 * n + 3)
    se3_product(R_n, p_n, fmatrix(b, 4 * n, 3), floats(b, 4 * n + 1), R_f, p_f)
    axes = ints(b, 4 * n + 8)
    J = rows(b, 4 * n + 9, n)
    for k in range(n):
        R, p = fmatrix(b, 2 * n + 2 * k, 3), floats(b, 2 * n + 2 * k + 1)
        ax = axes[k]
        z0, z1, z2 = R[0, ax], R[1, ax], R[2, ax]
        d0, d1, d2 = p[0] - p_f[0], p[1] - p_f[1], p[2] - p_f[2]
        J[0, k], J[1, k], J[2, k] = d1 * z2 - d2 * z1, d2 * z0 - d0 * z2, d0 * z1 - d1 * z0
        J[3, k], J[4, k], J[5, k] = z0, z1, z2
    if not bias:
        return
    pl = floats(b, 4 * n + 1)
    out = floats(b, 4 * n + 10)
    t, vl, va, al = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for src in range(2):  # the velocity, then the acceleration, at the frame's origin, in the world's axes
        lin, ang = floats(b, 4 * n + 4 + 2 * src), floats(b, 4 * n + 5 + 2 * src)
        t[0] = lin[0] + (ang[1] * pl[2] - ang[2] * pl[1])
        t[1] = lin[1] + (ang[2] * pl[0] - ang[0] * pl[2])
        t[2] = lin[2] + (ang[0] * pl[1] - ang[1] * pl[0])
        if src == 0:
            rotate(R_n, t, vl)
            rotate(R_n, ang, va)
        else:
            rotate(R_n, t, al)
            rotate(R_n, ang, out[3:6])
    out[0] = al[0] + (va[1] * vl[2] - va[2] * vl[1])
    out[1] = al[1] + (va[2] * vl[0] - va[0] * vl[2])
    out[2] = al[2] + (va[0] * vl[1] - va[1] * vl[0])


@kernel
def frame_kinematics_of_joints(address: int, n: int, bias: bool) -> None:
    """:func:`frame_kinematics` in the order of operations of ``computeJointJacobians`` + ``updateFramePlacements``
    + ``getFrameJacobian`` (LOCAL_WORLD_ALIGNED): each joint's world column first, ``[p_k x a_k; a_k]`` (the
    revolute joint's motion subspace acted on by its placement), then shifted to the frame's origin,
    ``p_k x a_k - p_f x a_k`` (translateJointJacobian), where :func:`frame_kinematics` takes ``(p_k - p_f) x a_k``
    as ``computeFrameJacobian`` does: the same Jacobian up to the roundings, Pinocchio's bit for bit. The
    placement and, with ``bias``, the classical acceleration are :func:`frame_kinematics`'s."""
    b = block_at(address, 4 * n + 11)
    p_f = floats(b, 4 * n + 3)
    axes = ints(b, 4 * n + 8)
    J = rows(b, 4 * n + 9, n)
    frame_kinematics(address, n, bias)
    for k in range(n):
        R, p = fmatrix(b, 2 * n + 2 * k, 3), floats(b, 2 * n + 2 * k + 1)
        ax = axes[k]
        z0, z1, z2 = R[0, ax], R[1, ax], R[2, ax]
        J[0, k] = (p[1] * z2 - p[2] * z1) - (p_f[1] * z2 - p_f[2] * z1)
        J[1, k] = (p[2] * z0 - p[0] * z2) - (p_f[2] * z0 - p_f[0] * z2)
        J[2, k] = (p[0] * z1 - p[1] * z0) - (p_f[0] * z1 - p_f[1] * z0)


_AXES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2}


class Chain:
    """A Pinocchio model and data as :func:`chain_forward` and :func:`frame_kinematics` take them, for one frame:
    the views of the data (joints' placements, the frame's placement, the last joint's velocity and
    acceleration), the frame's placement in its joint, the joints' axes, and the outputs :attr:`J` (6 x n) and
    :attr:`bias` (6), packed by address (:attr:`address`, :attr:`n`). :meth:`of` gives None unless the model is
    a serial chain of revolute joints about a joint axis (x, y or z), one velocity each, with the frame on the
    last link: a controller then keeps Pinocchio's own calls."""

    def __init__(self, model: pin.Model, data: pin.Data, frame_id: int, axes: list[int]) -> None:
        n = len(axes)
        frame = model.frames[frame_id]
        placement = frame.placement
        self.n = n
        self.J = np.zeros((6, n))
        self.bias = np.zeros(6)
        self.rotation = data.oMf[frame_id].rotation  # (views of Pinocchio's data: the frame's placement)
        self.translation = data.oMf[frame_id].translation
        v, a = data.v[n], data.a[n]
        arrays = [x for k in range(1, n + 1) for x in (data.liMi[k].rotation, data.liMi[k].translation)]
        arrays += [x for k in range(1, n + 1) for x in (data.oMi[k].rotation, data.oMi[k].translation)]
        arrays += [np.asfortranarray(placement.rotation), np.array(placement.translation, dtype=np.float64)]
        arrays += [self.rotation, self.translation, v.linear, v.angular, a.linear, a.angular]
        if any(x.ndim == 2 and not x.flags.f_contiguous for x in arrays):
            raise TypeError("expected Pinocchio's rotations as Fortran-ordered views of its data")
        arrays += [np.array(axes, dtype=np.int64), self.J, self.bias]
        self._block = Block(*arrays)
        self.address = self._block.address

    @staticmethod
    def of(model: pin.Model, data: pin.Data, frame_id: int) -> Chain | None:
        """The chain of ``model`` up to ``frame_id`` (see the class), or None if it is not one."""
        n = model.njoints - 1
        if n < 1 or model.nq != n or model.nv != n or model.frames[frame_id].parentJoint != n:
            return None
        if list(model.parents) != [0, *range(n)]:
            return None
        axes = []
        for k in range(1, n + 1):
            joint = model.joints[k]
            if joint.shortname() not in _AXES or joint.idx_v != k - 1 or joint.nv != 1:
                return None
            axes.append(_AXES[joint.shortname()])
        return Chain(model, data, frame_id, axes)


class TaskSpace:
    """Per-tick task-space kinematics and dynamics of the tool (frame E) on a Pinocchio model of the arm."""

    def __init__(self, arm: Arm, payload_kg: float = 0.0, *, compiled: bool = True) -> None:
        self.arm = arm
        self.model = arm.dynamics.model_with_payload(payload_kg)
        self.data = d = self.model.createData()
        self.tool_frame = self.model.getFrameId("tool")
        self.sensor_frame = self.model.getFrameId("ft_sensor")
        self.compiled = compiled
        self._zero = np.zeros(6)
        self.q = self._zero
        self.qd = self._zero
        self._buf = np.zeros(TASK)
        self._buf[TRIG + 1] = self._buf[TRIG + 3] = 1.0
        self.x = self._buf[X : X + 6]
        self.x_dot = self._buf[XD : XD + 6]
        self.J = np.zeros((6, 6))
        # views of Pinocchio's own frame placements (updated by every evaluation)
        self.R = d.oMf[self.tool_frame].rotation
        self.p = d.oMf[self.tool_frame].translation
        self.R_s = d.oMf[self.sensor_frame].rotation
        placement = self.model.frames[self.sensor_frame].placement.actInv(self.model.frames[self.tool_frame].placement)
        self.c_tool = np.array(placement.translation)  # the tool point in the sensor frame (same body)
        self.R_ts = np.ascontiguousarray(placement.rotation.T)  # the sensor's orientation in the tool frame
        self._qdd = np.zeros(6)
        self._w = np.zeros(6)

    def evaluate(self, q: FloatArray, qd: FloatArray) -> None:
        """Pinocchio's part of :meth:`update`: placements, velocities and bias accelerations (qdd = 0) of every
        joint, their Jacobians, the frames, and the tool's Jacobian (``J``, frame 0)."""
        m, d = self.model, self.data
        self.q, self.qd = q, qd
        pin.forwardKinematics(m, d, q, qd, self._zero)
        pin.computeJointJacobians(m, d)
        pin.updateFramePlacements(m, d)
        self.J = pin.getFrameJacobian(m, d, self.tool_frame, pin.LOCAL_WORLD_ALIGNED)

    def update(self, q: FloatArray, qd: FloatArray, phi_near: FloatArray | None = None) -> None:
        """Evaluate the kinematics at ``(q, qd)``; Euler angles on the branch nearest ``phi_near`` (alpha, gamma
        shifted by 2 pi)."""
        self.evaluate(q, qd)
        near = phi_near is not None
        state = task_state if self.compiled else task_state_plain
        state(self.J, self.p, self.R, qd, phi_near if phi_near is not None else self._zero, near, self._buf)

    def bias_acceleration(self) -> FloatArray:
        """``Jdot qd`` of the tool (frame 0, classical: m/s^2 and rad/s^2), valid after :meth:`update`."""
        m, d = self.model, self.data
        return np.asarray(
            pin.getFrameClassicalAcceleration(m, d, self.tool_frame, pin.LOCAL_WORLD_ALIGNED).vector, dtype=np.float64
        )

    def torque(self, a_euler: FloatArray) -> FloatArray:
        """Joint torques (Nm) that give the Euler-space acceleration ``a_euler`` = [p_ddot; phi_ddot]:
        ``omega_dot_body = T(phi) phi_ddot`` (Eq. 31), then ``qdd = J^-1 (a - Jdot qd)`` and RNEA."""
        accel = joint_acceleration if self.compiled else joint_acceleration_plain
        accel(a_euler, self._buf, self.R, self.bias_acceleration(), self.J, self._qdd)
        return np.asarray(pin.rnea(self.model, self.data, self.q, self.qd, self._qdd), dtype=np.float64)

    def euler_force_torque(self, gamma: FloatArray, Lambda: FloatArray) -> FloatArray:
        """The paper's PID form: an Euler-space generalised force ``gamma`` (orientation part turned into a body
        moment by ``T^-T``, Eq. 32), scaled by the operational inertia ``Lambda``, through ``J^T``, plus g(q)."""
        (euler_wrench if self.compiled else euler_wrench_plain)(gamma, self._buf, self.R, self._w)
        g = pin.computeGeneralizedGravity(self.model, self.data, self.q)
        return np.asarray(self.J.T @ (Lambda @ self._w) + g, dtype=np.float64)

    def sensor_jacobian(self) -> FloatArray:
        """Geometric Jacobian of the sensor origin, frame 0 (valid after :meth:`update`)."""
        return np.asarray(
            pin.getFrameJacobian(self.model, self.data, self.sensor_frame, pin.LOCAL_WORLD_ALIGNED), dtype=np.float64
        )

    def sensor_rotation(self) -> FloatArray:
        """The sensor frame's orientation in frame 0 (valid after :meth:`update`; a view of Pinocchio's data)."""
        return self.R_s  # type: ignore[no-any-return]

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
