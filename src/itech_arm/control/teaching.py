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

Each tick is a few Pinocchio calls on the controller's own model with the algebra between them compiled
(:func:`eq29_torque`; :func:`eq30_33_acceleration` and :func:`stage2_torque`); ``update_plain`` is the same law
in numpy, the reference the kernels are tested against (``compiled=False`` runs it).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from itech_arm.addressed import Block, block_at, floats, fmatrix, ints, rows
from itech_arm.arm import Arm
from itech_arm.compiled import array, entry, kernel, vector
from itech_arm.control import task_space
from itech_arm.control.actuation import FrictionCompensation, TorqueLimits, actuate, actuation_parameters
from itech_arm.control.compensation import ToolCompensation, external_frame0
from itech_arm.control.reference import TaskReference, sample_between
from itech_arm.control.task_space import Stage2Gains, TaskSpace
from itech_arm.robot import Command, Controller, Mode, State, diagnostics

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
_LWA = pin.LOCAL_WORLD_ALIGNED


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


# Stage1's buffer: F_k (its diagnostics record), the integral, the command; its parameters: K, K_v, K_i (with a
# flag), leak, dt, the tool ([m g; c], compensation.py), the actuation (actuation.py)
S1_FK, S1_INTEGRAL, S1_OUT, S1_BUFFER = 0, 6, 12, 18
S1_K, S1_KV, S1_KI, S1_HAS_KI, S1_LEAK, S1_DT, S1_TOOL, S1_ACT = 0, 6, 12, 18, 19, 20, 21, 27


@kernel
def eq29_torque(
    J: FloatArray, R_s: FloatArray, wrench: FloatArray, qd: FloatArray, g: FloatArray, p: FloatArray,
    buf: FloatArray, saturated: IntArray,
) -> None:  # fmt: skip
    """Eq. 29 with the gains of Fig. 4: ``tau = K (J_s^T F_k) [+ int(K_i J_s^T F_k - leak) dt] - K_v qd + g(q)``,
    then friction compensation and the torque limits; ``F_k`` (the sensed wrench, pen's weight removed, frame 0)
    into ``buf[S1_FK:]``, the command into ``buf[S1_OUT:]``."""
    Fk = buf[S1_FK : S1_FK + 6]
    external_frame0(wrench, R_s, p[S1_TOOL : S1_TOOL + 6], Fk)
    tau = np.empty(6)
    for j in range(6):
        tau_k = 0.0  # Eq. 29: the operator's wrench as joint torques, (J_s^T F_k)_j
        for i in range(6):
            tau_k += J[i, j] * Fk[i]
        x = p[S1_K + j] * tau_k  # scaled by the force sensitivity K
        if p[S1_HAS_KI] != 0.0:
            integral = buf[S1_INTEGRAL + j]
            integral += (p[S1_KI + j] * tau_k - p[S1_LEAK] * integral) * p[S1_DT]
            buf[S1_INTEGRAL + j] = integral
            x += integral
        x -= p[S1_KV + j] * qd[j]  # virtual damping
        tau[j] = x + g[j]
    actuate(tau, qd, p[S1_ACT:], saturated, buf[S1_OUT : S1_OUT + 6])


@kernel
def eq29_torque_at(J: FloatArray, wrench: FloatArray, qd: FloatArray, own: int) -> None:
    """:func:`eq29_torque` on the controller's own arrays found by address (``own``: the
    :class:`~itech_arm.addressed.Block` of the sensor's rotation and ``g(q)``, views of its Pinocchio data, the
    parameters, the buffer, the saturation counts)."""
    b = block_at(own, 5)
    eq29_torque(J, fmatrix(b, 0, 3), wrench, qd, floats(b, 1), floats(b, 2), floats(b, 3), ints(b, 4))


@kernel
def eq29_chain_at(wrench: FloatArray, qd: FloatArray, own: int, chain: int) -> None:
    """:func:`eq29_torque` after a single Pinocchio pass, the gravity's (``g(q)``; its forward pass leaves the
    joints' local placements): the sensor's placement and Jacobian ``J_s`` (frame 0) composed from them
    (:func:`~itech_arm.control.task_space.chain_forward`, :func:`~itech_arm.control.task_space.frame_kinematics`:
    what ``computeFrameJacobian`` gives, to the last bit) into the ``chain``'s block, then Eq. 29 (``own``: the
    :class:`~itech_arm.addressed.Block` of :func:`eq29_torque_at` and the chain's Jacobian)."""
    task_space.chain_forward(chain, 6)
    task_space.frame_kinematics(chain, 6, False)
    b = block_at(own, 6)
    eq29_torque(rows(b, 5, 6), fmatrix(b, 0, 3), wrench, qd, floats(b, 1), floats(b, 2), floats(b, 3), ints(b, 4))


@kernel
def eq29_state_at(own: int, chain: int) -> None:
    """:func:`eq29_chain_at` with the state's joint rates and wrench found by address too (``own``'s last two:
    the backend's own arrays, the same every tick)."""
    b = block_at(own, 8)
    eq29_chain_at(floats(b, 7), floats(b, 6), own, chain)


class Stage1(Controller):
    """Eq. 29 with the gains of Fig. 4: ``tau = K (J_s^T F_k) - K_v qd + g(q) + friction compensation``.

    ``F_k`` is the wrench measured at the wrist sensor with the pen's weight removed, expressed in frame 0 with
    moments about the sensor origin, and ``J_s`` the geometric Jacobian of the sensor origin, so that ``J_s^T F_k``
    are the joint torques the operator's wrench produces (the moment arms at each instant). Inertia and Coriolis
    are not compensated (the paper's choice). Friction is compensated with the description's friction model at the
    measured joint rate (the real arm would use its identified friction) so that guiding does not stall.

    Diagnostics per tick: ``sensed_wrench`` (6,), ``F_k`` (N, Nm; frame 0, moments about the sensor origin).
    """

    def __init__(
        self,
        arm: Arm,
        gains: Stage1Gains | None = None,
        payload_kg: float = 0.0,
        dt: float = 1e-3,
        *,
        compiled: bool = True,
    ) -> None:
        self.arm = arm
        self._dt = dt
        self.gains = gains or Stage1Gains.default()
        self.model = arm.dynamics.model_with_payload(payload_kg)
        self.data = self.model.createData()
        self.sensor_frame = self.model.getFrameId("ft_sensor")
        self.tool = ToolCompensation(arm, payload_kg)
        self.limits = TorqueLimits(arm)
        self.saturation = self.limits.saturation
        self.friction = FrictionCompensation(arm, self.gains.friction)
        self.compiled = compiled
        self._buf = np.zeros(S1_BUFFER)
        self.diagnostics = self._buf[S1_FK : S1_FK + 6].view(diagnostics(sensed_wrench=6).dtype).reshape(())
        self._integral = self._buf[S1_INTEGRAL : S1_INTEGRAL + 6]
        self._command = Command(Mode.TORQUE, self._buf[S1_OUT : S1_OUT + 6])
        g = self.gains
        self._p = np.r_[
            g.K, g.Kv, g.Ki if g.Ki is not None else np.zeros(6), float(g.Ki is not None), g.leak, dt,
            self.tool.packed, actuation_parameters(self.friction, self.limits),
        ]  # fmt: skip
        self._R_s = self.data.oMf[self.sensor_frame].rotation  # views of Pinocchio's data, updated by each call
        self._g = self.data.g
        self._own: Block | None = None
        self._typed: tuple[Any, ...] = ()  # eq29_torque_at's typed entry, its arrays' address (the first tick's)
        self._qd_typed: FloatArray | None = None
        self._wrench_typed: FloatArray | None = None
        chain = task_space.Chain.of(self.model, self.data, self.sensor_frame)  # (None: Pinocchio's Jacobian)
        self._chain = chain if chain is not None and chain.n == 6 else None
        self._fast: tuple[Any, ...] | None = None  # the tick on the backend's own arrays, by address (_typed_state)

    def update(self, state: State) -> Command:
        fast = self._fast
        if fast is not None and state.qd is fast[0] and state.wrench is fast[1]:  # the loop's path
            _, _, gravity, m, d, eq29, own, chain, command = fast
            gravity(m, d, state.q)  # one Pinocchio pass: g(q) (pin.computeGeneralizedGravity)
            eq29(own, chain)  # eq29_state_at: J_s composed from that pass, then Eq. 29
            return command  # type: ignore[no-any-return]  # (self._command: one lookup fewer on this object)
        if not self.compiled:
            return self.update_plain(state)
        _, q, qd, wrench = state
        if qd is not self._qd_typed or wrench is not self._wrench_typed:  # (a backend's own arrays: checked once)
            qd, wrench = self._typed_state(qd, wrench)
        m, d = self.model, self.data
        eq29, own, chain = self._typed
        if chain:  # one Pinocchio pass: g(q), and J_s composed from its placements in the kernel
            pin.computeGeneralizedGravity(m, d, q)
            eq29(wrench, qd, own, chain)  # eq29_chain_at
            return self._command
        J = pin.computeFrameJacobian(m, d, q, self.sensor_frame, _LWA)
        pin.computeGeneralizedGravity(m, d, q)
        eq29(J, wrench, qd, own)  # eq29_torque, on the controller's own arrays by address
        return self._command

    def _typed_state(self, qd: FloatArray, wrench: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The state's arrays as the kernel's typed entry takes them (:func:`~itech_arm.compiled.vector`), kept
        to compare with the next tick's when they are that already (a backend's own buffers); at the first tick,
        :func:`eq29_torque_at` compiled for the types of its arguments (:func:`~itech_arm.compiled.entry`) and
        the controller's own arrays packed by address (:class:`~itech_arm.addressed.Block`)."""
        if not self._typed:
            from numba import types

            if not self._R_s.flags.f_contiguous:  # (Pinocchio's rotations: Eigen's column-major matrices)
                raise TypeError("expected the sensor's rotation as a Fortran-ordered view of Pinocchio's data")
            A1, A2, i64 = array(1), array(2), types.int64
            own = [self._R_s, self._g, self._p, self._buf, self.saturation.torque]
            chain = self._chain
            if chain is not None:
                self._own = Block(*own, chain.J)
                self._typed = (entry(eq29_chain_at, A1, A1, i64, i64), self._own.address, chain.address)
            else:
                self._own = Block(*own)
                self._typed = (entry(eq29_torque_at, A2, A1, A1, i64), self._own.address, 0)
        tqd, tw = vector(qd), vector(wrench)
        if tqd is qd and tw is wrench:
            self._qd_typed, self._wrench_typed = qd, wrench
            chain = self._chain
            if chain is not None and qd.flags.c_contiguous and wrench.flags.c_contiguous:
                from numba import types

                assert self._own is not None
                own_state = Block(*self._own.arrays, qd, wrench)  # (keeps them alive with their addresses)
                kernel_ = entry(eq29_state_at, types.int64, types.int64)
                m, d, gravity = self.model, self.data, pin.computeGeneralizedGravity
                self._fast = (qd, wrench, gravity, m, d, kernel_, own_state.address, chain.address, self._command)
                self._own_state = own_state
        return tqd, tw

    def update_plain(self, state: State) -> Command:
        """Eq. 29 in numpy (what the compiled :meth:`update` is tested against)."""
        m, d = self.model, self.data
        q, qd = state.q, state.qd
        J = pin.computeFrameJacobian(m, d, q, self.sensor_frame, pin.LOCAL_WORLD_ALIGNED)
        Fk = self.tool.external_frame0_plain(state.wrench, d.oMf[self.sensor_frame].rotation)
        self.diagnostics["sensed_wrench"] = Fk
        g = self.gains
        tau_k = J.T @ Fk  # Eq. 29: the operator's wrench as joint torques
        tau = g.K * tau_k  # scaled by the force sensitivity K
        if g.Ki is not None:
            self._integral += (g.Ki * tau_k - g.leak * self._integral) * self._dt
            tau += self._integral
        tau -= g.Kv * qd  # virtual damping
        tau += pin.computeGeneralizedGravity(m, d, q)
        return Command(Mode.TORQUE, self.limits(tau + self.friction.plain(qd)))  # friction compensation, limits


# Stage2's buffer: F_s (its diagnostics record), the integral of the task error, qdd, the command; its parameters:
# K_P, K_D, K_I, dt, the reference's (t0, rate, last), whether it is interpolated (hold given), compensate_contact,
# the tool, the actuation
S2_FS, S2_INTEGRAL, S2_QDD, S2_OUT, S2_BUFFER = 0, 6, 12, 18, 24
S2_KP, S2_KD, S2_KI, S2_DT, S2_T0, S2_RATE, S2_LAST, S2_BETWEEN, S2_COMPENSATE, S2_CTOOL, S2_RTS, S2_TOOL, S2_ACT = (
    0, 6, 12, 18, 19, 20, 21, 22, 23, 24, 27, 36, 42,
)  # fmt: skip


@kernel
def eq30_33_acceleration(
    t: float, qd: FloatArray, J: FloatArray, p_tool: FloatArray, R: FloatArray, bias: FloatArray,
    samples: FloatArray, p: FloatArray, ts: FloatArray, buf: FloatArray,
) -> None:  # fmt: skip
    """Stage 2's law up to the joint accelerations: the reference at ``t`` (``samples``: [x, x_dot, x_ddot] per
    tick; the sample nearest ``t``, or with ``p[S2_BETWEEN]`` interpolated between the two around it,
    :func:`~itech_arm.control.reference.sample_between`), the pose vector and its rate
    (:func:`~itech_arm.control.task_space.task_state`, Eq. 30, 33, Euler branch nearest the reference's), the
    task error ``dx = x_ref - x`` and its integral, the PID acceleration ``a = x_ddot_ref + K_P dx + K_D
    (x_dot_ref - x_dot) + K_I int dx`` and ``qdd = J^-1 ([p_ddot; R T(phi) phi_ddot] - Jdot qd)`` (Eq. 31) into
    ``buf[S2_QDD:]``."""
    s = (t - p[S2_T0]) * p[S2_RATE]
    last = int(p[S2_LAST])
    r = np.empty(18)
    if p[S2_BETWEEN] != 0.0:
        sample_between(samples, s, last, r)
    else:
        k = int(s + 0.5)
        k = 0 if k < 0 else (last if k > last else k)
        r[:] = samples[k]
    task_space.task_state(J, p_tool, R, qd, r[3:6], True, ts)
    a = np.empty(6)
    for i in range(6):
        e = r[i] - ts[task_space.X + i]
        integral = buf[S2_INTEGRAL + i] + e * p[S2_DT]
        buf[S2_INTEGRAL + i] = integral
        pid = p[S2_KP + i] * e + p[S2_KD + i] * (r[6 + i] - ts[task_space.XD + i]) + p[S2_KI + i] * integral
        a[i] = r[12 + i] + pid  # the PID sets the task acceleration
    task_space.joint_acceleration(a, ts, R, bias, J, buf[S2_QDD : S2_QDD + 6])


@kernel
def stage2_torque(
    tau: FloatArray, wrench: FloatArray, qd: FloatArray, J: FloatArray, R: FloatArray, p: FloatArray,
    buf: FloatArray, saturated: IntArray,
) -> None:  # fmt: skip
    """The command from RNEA's ``tau = D qdd + C qd + g``: the measured contact wrench ``F_s`` (pen's weight
    removed, frame 0, into ``buf[S2_FS:]``; the sensor's orientation from the tool's ``R``) cancelled through the
    sensor's Jacobian, ``tau - J_s^T F_s``, then friction compensation and the torque limits into
    ``buf[S2_OUT:]``."""
    out = np.empty(6)
    for i in range(6):
        out[i] = tau[i]
    if p[S2_COMPENSATE] != 0.0:
        R_s = np.empty((3, 3))
        task_space.sensor_rotation(R, p[S2_RTS : S2_RTS + 9].reshape(3, 3), R_s)
        Fs = buf[S2_FS : S2_FS + 6]
        external_frame0(wrench, R_s, p[S2_TOOL : S2_TOOL + 6], Fs)
        JsF = np.zeros(6)
        task_space.sensor_wrench_torque(J, R_s, p[S2_CTOOL : S2_CTOOL + 3], Fs, JsF)
        for i in range(6):
            out[i] -= JsF[i]  # the sensor reads what the world applies to the pen: cancel it
    actuate(out, qd, p[S2_ACT:], saturated, buf[S2_OUT : S2_OUT + 6])


@kernel
def eq30_33_acceleration_at(t: float, qd: FloatArray, J: FloatArray, bias: FloatArray, own: int) -> None:
    """:func:`eq30_33_acceleration` on the controller's own arrays found by address (``own``: the
    :class:`~itech_arm.addressed.Block` of the tool's position and rotation, views of its Pinocchio data, the
    reference's samples, the parameters, the task-space buffer, the buffer)."""
    b = block_at(own, 6)
    eq30_33_acceleration(
        t, qd, J, floats(b, 0), fmatrix(b, 1, 3), bias, rows(b, 2, 18), floats(b, 3), floats(b, 4), floats(b, 5)
    )


@kernel
def stage2_torque_at(tau: FloatArray, wrench: FloatArray, qd: FloatArray, J: FloatArray, own: int) -> None:
    """:func:`stage2_torque` on the controller's own arrays found by address (``own``: the tool's rotation, the
    parameters, the buffer, the saturation counts)."""
    b = block_at(own, 4)
    stage2_torque(tau, wrench, qd, J, fmatrix(b, 0, 3), floats(b, 1), floats(b, 2), ints(b, 3))


@kernel
def stage2_acceleration_chain_at(t: float, qd: FloatArray, own: int, chain: int) -> None:
    """:func:`eq30_33_acceleration` after a single kinematics pass of Pinocchio's (``forwardKinematics`` at
    ``(q, qd, 0)``): the tool's placement, Jacobian and bias acceleration ``Jdot qd`` composed from it
    (:func:`~itech_arm.control.task_space.frame_kinematics`: what ``computeFrameJacobian`` and
    ``getFrameClassicalAcceleration`` give, to the last bit) into the ``chain``'s block, then Eq. 30-33 and 31
    (``own``: the :class:`~itech_arm.addressed.Block` of :func:`eq30_33_acceleration_at` and the chain's
    Jacobian and bias)."""
    task_space.frame_kinematics(chain, 6, True)
    b = block_at(own, 8)
    eq30_33_acceleration(
        t, qd, rows(b, 6, 6), floats(b, 0), fmatrix(b, 1, 3), floats(b, 7), rows(b, 2, 18), floats(b, 3),
        floats(b, 4), floats(b, 5),
    )  # fmt: skip


@kernel
def stage2_torque_chain_at(tau: FloatArray, wrench: FloatArray, qd: FloatArray, own: int) -> None:
    """:func:`stage2_torque` with the chain's Jacobian (``own``: :func:`stage2_torque_at`'s block and it)."""
    b = block_at(own, 5)
    stage2_torque(tau, wrench, qd, rows(b, 4, 6), fmatrix(b, 0, 3), floats(b, 1), floats(b, 2), ints(b, 3))


@kernel
def stage2_acceleration_state_at(t: float, own: int, chain: int) -> None:
    """:func:`stage2_acceleration_chain_at` with the state's joint rates found by address too (``own``'s entry
    8: the backend's own array, the same every tick)."""
    b = block_at(own, 9)
    stage2_acceleration_chain_at(t, floats(b, 8), own, chain)


@kernel
def stage2_torque_state_at(own: int) -> None:
    """:func:`stage2_torque_chain_at` on RNEA's result as Pinocchio's data holds it (``data.tau``) and the
    state's joint rates and wrench, all found by address (``own``'s entries 5-7)."""
    b = block_at(own, 8)
    stage2_torque_chain_at(floats(b, 5), floats(b, 7), floats(b, 6), own)


def rolled_forward(
    q: FloatArray, qd: FloatArray, inflight: Sequence[FloatArray], delay: float, dt: float
) -> tuple[FloatArray, FloatArray]:
    """Joint positions (rad) and rates (rad/s) ``delay`` s on, when the commands on their way to the drives
    (``inflight``, oldest first, one per control period ``dt``) give the joint accelerations (rad/s^2) of the
    controller's own model: each acts for a period, the oldest for what remains of the delay (beyond the paper:
    a Smith predictor for :class:`Stage2`).

    >>> q, qd = rolled_forward(np.zeros(6), np.full(6, 0.1), [np.full(6, 10.0)] * 2, 0.002, 0.001)
    >>> round(float(q[0]), 6), round(float(qd[0]), 6)  # 0.1 t + 10 t^2 / 2 and 0.1 + 10 t, t = 2 ms
    (0.00022, 0.12)
    """
    q, qd = q.copy(), qd.copy()
    first = delay - (len(inflight) - 1) * dt
    for j, a in enumerate(inflight):
        h = dt if j else max(min(first, dt), 0.0)
        q += qd * h + 0.5 * a * (h * h)
        qd += a * h
    return q, qd


def held_forward(
    q: FloatArray, qd: FloatArray, inflight: Sequence[FloatArray], delay: float, hold: float, dt: float
) -> tuple[FloatArray, FloatArray]:
    """Joint positions (rad) and rates (rad/s) ``delay + hold`` s on: :func:`rolled_forward` over the commands
    in flight for exactly the command's transport ``delay`` (with a delay of ``m`` periods or less, the newest
    ``m`` commands: the oldest acts for what remains of it, each other for a period; nothing else acts before
    the new command arrives), then ``hold`` s at the rate reached (how far into its own period the new
    command is aimed; its own acceleration is what the law is about to choose, so none is assumed). With one
    period of delay and half a period of hold the law aims at the middle of the period its command will act
    in; a PD at omega on the double integrator so predicted is the delay-free loop behind a zero-order hold,
    stable for omega T < 1 (beyond the paper: stage 2's predictor, :class:`Stage2` with ``hold``).

    >>> q, qd = held_forward(np.zeros(6), np.full(6, 0.1), [np.full(6, 10.0)], 0.01, 0.005, 0.01)
    >>> round(float(q[0]), 6), round(float(qd[0]), 6)  # 10 ms: 0.1 t + 10 t^2 / 2, then 5 ms at 0.2 rad/s
    (0.0025, 0.2)
    >>> held_forward(np.zeros(6), np.ones(6), [], 0.0, 0.005, 0.01)[0][0]  # no delay: only the hold
    np.float64(0.005)
    """
    if delay > 0.0 and inflight:
        q, qd = rolled_forward(q, qd, inflight, delay, dt)
    else:
        q, qd = q.copy(), qd.copy()
    q += qd * hold
    return q, qd


STAGE2_REACH = 0.4  # stage 2's natural frequencies x control period at most, predicted across its delay


def held_gains(gains: Stage2Gains, dt: float) -> Stage2Gains:
    """Stage 2's gains (Eq. 30-33's PID, natural frequencies in rad/s) as a loop of period ``dt`` (s) holds them,
    predicted across its delay (:func:`held_forward`): each natural frequency within ``STAGE2_REACH / dt``, the
    damping ratio and the integral corner kept (as the hybrid controller's ``rate_limited``; beyond the paper).
    Unchanged at 100 Hz and faster. The word I at 50 Hz with 20 ms of command delay and 3 ms of sensor delay
    (K = 1): 40 and 30 rad/s diverged (the torques NaN, as on main), 30 gave 10.2%, 25 10.8%, 20 3.92%.

    >>> g = held_gains(Stage2Gains(), 0.01)
    >>> g.omega_p, g.omega_o, g is held_gains(g, 0.001)
    (40.0, 30.0, True)
    >>> g = held_gains(Stage2Gains(), 0.02)  # 50 Hz
    >>> round(g.omega_p, 6), round(g.omega_o, 6), g.zeta, g.integral
    (20.0, 20.0, 1.0, 0.1)
    """
    w = STAGE2_REACH / dt
    if gains.omega_p <= w and gains.omega_o <= w:
        return gains
    return replace(gains, omega_p=min(gains.omega_p, w), omega_o=min(gains.omega_o, w))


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

    ``command_delay`` (s, beyond the paper): how long a command takes to reach the drives (a bus, a UDP link).
    The law then acts on the state the command will meet: the encoders' state rolled forward over that delay
    with the joint accelerations of the commands already on their way (a Smith predictor on the controller's
    own model), against the reference at that time. Without it the stiff replay's loop, at K = 1, sees a 4 ms
    command delay as phase lag: 2.52 -> 3.04% learned-force error (realistic sensing, 1 kHz).

    ``hold`` (s, beyond the paper): how far into its own period (a zero-order hold) the command is aimed, half
    a period for its mean. Given, ``command_delay`` is the transport alone and the prediction is
    :func:`held_forward`: the commands in flight over exactly that delay (they are all that acts on the arm
    until the new one arrives), then the hold at the rate reached (the new command's own share is not known
    yet), against the reference interpolated to that time (:meth:`TaskReference.between`). ``None`` (default)
    keeps the first form, which learn uses for the ideal 1 kHz loop (its figures unchanged bit for bit): the
    whole ``command_delay`` rolled over the newest commands, the oldest first, against the nearest sample. At
    one 1 ms period that is close to the same thing; at 100 Hz with a period of command delay it is not: it
    rolls a command that has already acted, the new one's stand-in two periods stale, and asks the reference
    half a period off its samples (the nearest: 5 ms early or late). The word I at 100 Hz with 10 ms of
    command delay and 3 ms of sensor delay: 3.05 -> 1.75%; 125 Hz, 8 ms: 2.12 -> 1.34% (K = 1, realistic
    sensing). (The newest command as the stand-in for the new one over the hold, the first form's choice at
    1 kHz, diverged there.) With ``hold`` the friction is also compensated at the recording's joint rate at
    that time, not at the predicted one: the replay follows the recording, and a rate estimated from the
    encoders' counts and rolled across the delay flips the Coulomb term's sign with their noise around every
    velocity reversal (the word I at 100 Hz, 10 + 3 ms, seeds 1-3: 1.75, 3.36, 2.04 -> 1.39, 1.50, 1.23%; the
    second seed's two 0.25 N steps in the replay's contact force were such reversals).
    ``recorded_rate_friction`` says so explicitly (None: with ``hold``).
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
        command_delay: float = 0.0,
        hold: float | None = None,
        recorded_rate_friction: bool | None = None,
        compiled: bool = True,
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
        self.compiled = compiled
        self.ts = TaskSpace(arm, payload_kg, compiled=compiled)
        self.comp = ToolCompensation(arm, payload_kg)
        self.limits = TorqueLimits(arm)
        self.saturation = self.limits.saturation
        self._buf = np.zeros(S2_BUFFER)
        self._integral = self._buf[S2_INTEGRAL : S2_INTEGRAL + 6]
        if dt is None:  # the control period: the reference's sampling unless told otherwise
            dt = float(reference.t[1] - reference.t[0]) if len(reference.t) > 1 else 1e-3
        self._dt = dt
        self.command_delay = max(float(command_delay), 0.0)
        self.hold = None if hold is None else max(float(hold), 0.0)
        self._predicts = self.command_delay > 0.0 or bool(self.hold)
        # the joint accelerations (rad/s^2) of the commands on their way to the drives, oldest first
        self._inflight: deque[FloatArray] = deque(maxlen=max(1, math.ceil(self.command_delay / dt - 1e-9)))
        self.friction = FrictionCompensation(arm, friction)
        self._Lambda0 = self.ts.operational_inertia(reference.q[0])  # for the pid law
        self.diagnostics = self._buf[S2_FS : S2_FS + 6].view(diagnostics(contact_wrench=6).dtype).reshape(())
        self._qdd = self._buf[S2_QDD : S2_QDD + 6]
        self._zero = np.zeros(6)
        # behind a bus (hold): the recording's joint rates (rad/s), where the friction is compensated
        n = len(reference.t)
        self._rates = (
            np.ascontiguousarray(np.gradient(reference.q, reference.t, axis=0), dtype=np.float64)
            if (self.hold is not None if recorded_rate_friction is None else recorded_rate_friction) and n > 1
            else None
        )
        self._friction_rate = np.zeros(6)
        self._command = Command(Mode.TORQUE, self._buf[S2_OUT : S2_OUT + 6])
        t0, rate, last = reference._index
        self._samples = reference.samples  # (packed once; the compiled tick looks its rows up)
        self._own: tuple[Block, Block] | None = None
        self._typed: tuple[Any, ...] = ()  # the kernels' typed entries and arrays by address (the first tick's)
        self._qd_typed: FloatArray | None = None
        self._wrench_typed: FloatArray | None = None
        chain = task_space.Chain.of(self.ts.model, self.ts.data, self.ts.tool_frame)  # (None: Pinocchio's calls)
        self._chain = chain if chain is not None and chain.n == 6 else None
        self._fast: tuple[Any, ...] | None = None  # the tick on the backend's own arrays, by address (_typed_state)
        self._p = np.r_[
            self.kp, self.kd, self.ki, self._dt, t0, rate, last, float(self.hold is not None),
            float(compensate_contact), self.ts.c_tool,
            self.ts.R_ts.ravel(), self.comp.packed, actuation_parameters(self.friction, self.limits),
        ]  # fmt: skip

    def reset(self) -> None:
        self._integral[:] = 0.0
        self._inflight.clear()

    def predicted(self, state: State) -> State:
        """The state the next command will meet, ``command_delay`` s on (itself without a delay):
        :func:`rolled_forward` over the commands on their way; with ``hold``, :func:`held_forward`, that much
        further on."""
        d = self.command_delay
        if self.hold is not None:
            q, qd = held_forward(state.q, state.qd, self._inflight, d, self.hold, self._dt)
            return State(state.t + d + self.hold, q, qd, state.wrench)
        if d <= 0.0:
            return state
        q, qd = rolled_forward(state.q, state.qd, self._inflight, d, self._dt)
        return State(state.t + d, q, qd, state.wrench)

    def update(self, state: State) -> Command:
        fast = self._fast
        if fast is not None and state.qd is fast[0] and state.wrench is fast[1]:  # the loop's path
            _, _, fk, rnea, m, d, zero, qdd, acceleration, torque, own_acceleration, own_torque, chain, command = fast
            q, qd = state.q, state.qd
            fk(m, d, q, qd, zero)  # one kinematics pass (pin.forwardKinematics at qdd = 0)
            acceleration(state.t, own_acceleration, chain)  # stage2_acceleration_state_at: J, Jdot qd, Eq. 30-33
            rnea(m, d, q, qd, qdd)  # D qdd + C qd + g: the model's dynamics (pin.rnea)
            torque(own_torque)  # stage2_torque_state_at
            return command  # type: ignore[no-any-return]  # (self._command: one lookup fewer on this object)
        if not self.compiled or self.law != "ct":
            return self.update_plain(state)
        if self._predicts:
            state = self.predicted(state)
        t, q, qd, wrench = state
        if qd is not self._qd_typed or wrench is not self._wrench_typed:  # (a backend's own arrays: checked once)
            qd, wrench = self._typed_state(qd, wrench)
        acceleration, torque, own_acceleration, own_torque, chain = self._typed
        ts = self.ts
        m, d, tool = ts.model, ts.data, ts.tool_frame
        pin.forwardKinematics(m, d, q, qd, self._zero)  # joint velocities and bias accelerations (qdd = 0)
        if chain:  # the tool's placement, J and Jdot qd composed from that pass in the kernel; then the dynamics
            acceleration(t, qd, own_acceleration, chain)  # stage2_acceleration_chain_at
            tau = pin.rnea(m, d, q, qd, self._qdd)  # D qdd + C qd + g: the model's dynamics
            torque(tau, wrench, self._friction_at(t, qd), own_torque)  # stage2_torque_chain_at
            if self.command_delay > 0.0:
                self._inflight.append(self._qdd.copy())
            return self._command
        J = pin.computeFrameJacobian(m, d, q, tool, _LWA)  # (and the tool's placement)
        bias = pin.getFrameClassicalAcceleration(m, d, tool, _LWA).vector  # Jdot qd
        acceleration(t, qd, J, bias, own_acceleration)  # eq30_33_acceleration, own arrays by address
        tau = pin.rnea(m, d, q, qd, self._qdd)  # D qdd + C qd + g: the model's dynamics
        torque(tau, wrench, self._friction_at(t, qd), J, own_torque)  # stage2_torque
        if self.command_delay > 0.0:
            self._inflight.append(self._qdd.copy())
        return self._command

    def _friction_at(self, t: float, qd: FloatArray) -> FloatArray:
        """The joint rates (rad/s) the friction is compensated at: behind a bus (``hold``) the recording's at
        ``t`` (s, interpolated), else ``qd``."""
        if self._rates is None:
            return qd
        t0, rate, last = self.ref._index
        sample_between(self._rates, (t - t0) * rate, last, self._friction_rate)
        return self._friction_rate

    def _typed_state(self, qd: FloatArray, wrench: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The state's arrays as the kernels' typed entries take them (:func:`~itech_arm.compiled.vector`), kept
        to compare with the next tick's when they are that already (a backend's own buffers); at the first tick,
        :func:`eq30_33_acceleration_at` and :func:`stage2_torque_at` compiled for the types of their arguments
        (:func:`~itech_arm.compiled.entry`: called without numba's per-call dispatch) and the controller's own
        arrays packed by address (:class:`~itech_arm.addressed.Block`)."""
        if not self._typed:
            from numba import types

            ts = self.ts
            if not ts.R.flags.f_contiguous:  # (Pinocchio's rotations: Eigen's column-major matrices)
                raise TypeError("expected the tool's rotation as a Fortran-ordered view of Pinocchio's data")
            A1, A2, i64 = array(1), array(2), types.int64
            own = (
                [ts.p, ts.R, self._samples, self._p, ts._buf, self._buf],
                [ts.R, self._p, self._buf, self.saturation.torque],
            )
            chain = self._chain
            if chain is not None:
                self._own = (Block(*own[0], chain.J, chain.bias), Block(*own[1], chain.J))
                self._typed = (
                    entry(stage2_acceleration_chain_at, types.float64, A1, i64, i64),
                    entry(stage2_torque_chain_at, A1, A1, A1, i64),
                    self._own[0].address,
                    self._own[1].address,
                    chain.address,
                )
            else:
                self._own = (Block(*own[0]), Block(*own[1]))
                self._typed = (
                    entry(eq30_33_acceleration_at, types.float64, A1, A2, A1, i64),
                    entry(stage2_torque_at, A1, A1, A1, A2, i64),
                    self._own[0].address,
                    self._own[1].address,
                    0,
                )
        tqd, tw = vector(qd), vector(wrench)
        if tqd is qd and tw is wrench:
            self._qd_typed, self._wrench_typed = qd, wrench
            chain = self._chain
            fast = not self._predicts and self._rates is None  # (the friction at the state's own rate)
            if chain is not None and fast and qd.flags.c_contiguous and wrench.flags.c_contiguous:
                from numba import types

                assert self._own is not None
                ts, i64 = self.ts, types.int64
                own_state = (
                    Block(*self._own[0].arrays, qd),
                    Block(*self._own[1].arrays, ts.data.tau, qd, wrench),
                )  # (keeps them alive with their addresses)
                self._fast = (
                    qd, wrench, pin.forwardKinematics, pin.rnea, ts.model, ts.data, self._zero, self._qdd,
                    entry(stage2_acceleration_state_at, types.float64, i64, i64), entry(stage2_torque_state_at, i64),
                    own_state[0].address, own_state[1].address, chain.address, self._command,
                )  # fmt: skip
                self._own_state = own_state
        return tqd, tw

    def update_plain(self, state: State) -> Command:
        """Eq. 30-33 in numpy (what the compiled :meth:`update` is tested against; the ``pid`` law runs here)."""
        if self._predicts:
            state = self.predicted(state)
        ts = self.ts
        x_ref, xd_ref, xdd_ref = self.ref.at(state.t) if self.hold is None else self.ref.between(state.t)
        ts.update(state.q, state.qd, x_ref[3:])
        e = x_ref - ts.x
        self._integral += e * self._dt
        pid = self.kp * e + self.kd * (xd_ref - ts.x_dot) + self.ki * self._integral
        if self.law == "ct":
            tau = ts.torque(xdd_ref + pid)  # the PID sets the task acceleration; the model supplies D, C, g
        else:
            tau = ts.euler_force_torque(pid, self._Lambda0)  # Eq. 32 form: gamma = H^-T (PID), tau = J^T gamma + g
        if self.compensate_contact:
            Fs = self.comp.external_frame0_plain(state.wrench, ts.sensor_rotation())
            self.diagnostics["contact_wrench"] = Fs
            tau -= ts.sensor_jacobian().T @ Fs  # the sensor reads what the world applies to the pen: cancel it
        if self.command_delay > 0.0:  # (the pid law sets no joint acceleration of its own: rolled at zero)
            self._inflight.append(ts._qdd.copy() if self.law == "ct" else np.zeros(6))
        return Command(Mode.TORQUE, self.limits(tau + self.friction.plain(self._friction_at(state.t, state.qd))))
