"""Joint-space position control: the paper's approximate computed-torque PD (Eq. 28) and PD + gravity.

Both read only the encoders and the clock (a :class:`~itech_arm.robot.State`) and output joint torques, so
the simulator and the hardware backend run them unchanged. Torques are clipped at each actuator's limit and
every clipped sample is counted in :attr:`saturation` (reported by the tasks that run them).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from itech_arm.addressed import Block, block_at, floats, ints, rows
from itech_arm.arm import Arm
from itech_arm.compiled import array, entry, kernel, vector
from itech_arm.control.actuation import TorqueLimits
from itech_arm.dynamics.native import call_rnea, native_rnea
from itech_arm.robot import Command, Controller, Mode, State, diagnostics

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
Reference = Callable[[float], tuple[FloatArray, FloatArray, FloatArray]]


class SampledReference:
    """A sampled :class:`~itech_arm.trajectory.profiles.Trajectory` as a reference ``t -> (q_ref, qd_ref,
    qdd_ref)``: linear interpolation between samples, held at the ends (zero rates there), O(1) when the samples
    are uniform. Callable like any reference; :class:`ComputedTorque` looks it up inside its compiled tick
    (:func:`sample_reference`) from the packed ``samples`` ``[q, qd, qdd]`` (N, 18)."""

    def __init__(self, t: FloatArray, q: FloatArray, qd: FloatArray, qdd: FloatArray) -> None:
        self.t = np.ascontiguousarray(t, dtype=np.float64)
        self.samples = np.ascontiguousarray(np.hstack([q, qd, qdd]), dtype=np.float64)
        dts = np.diff(self.t)
        self.uniform = len(dts) > 0 and bool(np.allclose(dts[:-1], dts[0], rtol=1e-9, atol=1e-12))
        self.rate = 1.0 / float(dts[0]) if len(dts) else 1.0

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        out = np.empty(18)
        sample_reference(self.t, self.samples, self.uniform, self.rate, t, out)
        return out[:6], out[6:12], out[12:]


@kernel
def sample_reference(
    ts: FloatArray, samples: FloatArray, uniform: bool, rate: float, t: float, out: FloatArray
) -> None:
    """``[q_ref, qd_ref, qdd_ref]`` at ``t`` into ``out`` (18,): linear interpolation between the samples
    (exact at them), the first and last held with zero rates outside."""
    last = len(ts) - 1
    if uniform:  # O(1) lookup; exact at the samples
        x = (t - ts[0]) * rate
        k = int(x)
        w = x - k
        if w > 1.0 - 1e-9:
            k, w = k + 1, 0.0
    else:
        k = int(np.searchsorted(ts, t, side="right")) - 1
        w = (t - ts[k]) / (ts[k + 1] - ts[k]) if 0 <= k < last else 0.0
    if k < 0 or k >= last:
        row = 0 if k < 0 else last
        for i in range(6):
            out[i] = samples[row, i]
        out[6:] = 0.0
    elif w < 1e-9:
        out[:] = samples[k]
    else:
        for i in range(18):
            out[i] = samples[k, i] + w * (samples[k + 1, i] - samples[k, i])


def reference_from(path: object) -> Reference:
    """A reference ``t -> (q_ref, qd_ref, qdd_ref)`` from a :class:`JointPath` (exact) or a sampled
    :class:`Trajectory` (a :class:`SampledReference`: linear interpolation, held at the ends)."""
    from itech_arm.trajectory.profiles import JointPath, Trajectory

    if isinstance(path, JointPath):
        jp = path

        def ref_path(t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
            q, qd, qdd = jp.evaluate(np.array([t]))
            return q[0], qd[0], qdd[0]

        return ref_path
    if isinstance(path, Trajectory):
        return SampledReference(path.t, path.q, path.qd, path.qdd)
    raise TypeError(f"cannot make a reference from {type(path).__name__}")


def gains_for_bandwidth(omega: ArrayLike, zeta: float = 1.0) -> tuple[FloatArray, FloatArray]:
    """``Kp = omega^2``, ``Kd = 2 zeta omega`` (1/s^2, 1/s): the error dynamics ``e'' + Kd e' + Kp e = 0`` of
    Eq. 28 with a natural frequency ``omega`` (rad/s) per joint.

    >>> kp, kd = gains_for_bandwidth([10.0] * 6)
    >>> float(kp[0]), float(kd[0])
    (100.0, 20.0)
    """
    w = np.broadcast_to(np.asarray(omega, dtype=np.float64), (6,)).copy()
    return w * w, 2.0 * zeta * w


# ComputedTorque's buffer: the reference it tracked [q_ref, qd_ref, qdd_ref] (its diagnostics record), the
# commanded acceleration, the command; its parameters: Kp, Kd, friction (b, fc, v_eps; flag), torque limits
REF, ACC, OUT, CT_BUFFER = 0, 18, 24, 30
KP, KD, FRICTION, VISCOUS, COULOMB, V_EPS, TAU_MAX, UNIFORM, RATE, CT_PARAMETERS = 0, 6, 12, 13, 19, 25, 26, 32, 33, 34


@kernel
def eq28_acceleration(q: FloatArray, qd: FloatArray, p: FloatArray, buf: FloatArray) -> None:
    """Eq. 28's commanded acceleration ``a = qdd_ref + Kp (q_ref - q) + Kd (qd_ref - qd)`` into ``buf[ACC:]``
    from the reference in ``buf[REF:]``."""
    for i in range(6):
        e = buf[REF + i] - q[i]
        e_dot = buf[REF + 6 + i] - qd[i]
        buf[ACC + i] = buf[REF + 12 + i] + p[KP + i] * e + p[KD + i] * e_dot


@kernel
def eq28_sampled(
    ts: FloatArray, samples: FloatArray, t: float, q: FloatArray, qd: FloatArray, p: FloatArray, buf: FloatArray
) -> None:
    """The reference looked up at ``t`` (:func:`sample_reference`; ``p[UNIFORM]``, ``p[RATE]`` its sampling) and
    Eq. 28's acceleration, in one call."""
    sample_reference(ts, samples, p[UNIFORM] != 0.0, p[RATE], t, buf[REF : REF + 18])
    eq28_acceleration(q, qd, p, buf)


@kernel
def eq28_torque(tau: FloatArray, p: FloatArray, buf: FloatArray, saturated: IntArray) -> None:
    """The command: ``tau`` (``D a + g`` from RNEA, with ``C qd`` for the full computed torque), plus the
    description's friction ``b qd_ref + fc tanh(qd_ref / v_eps)`` when ``p[FRICTION]``, clipped at the
    actuators' limits (each clipped joint counted) into ``buf[OUT:]``."""
    for i in range(6):
        x = tau[i]
        if p[FRICTION] != 0.0:
            v = buf[REF + 6 + i]
            x = x + (p[VISCOUS + i] * v + p[COULOMB + i] * np.tanh(v / p[V_EPS]))
        m = p[TAU_MAX + i]
        if abs(x) > m:
            saturated[i] += 1
            x = m if x > 0.0 else -m
        buf[OUT + i] = x


@kernel
def eq28_sampled_at(t: float, q: FloatArray, qd: FloatArray, own: int) -> None:
    """:func:`eq28_sampled` on the controller's own arrays found by address (``own``: the
    :class:`~itech_arm.addressed.Block` of the reference's times and samples, the parameters, the buffer)."""
    b = block_at(own, 4)
    eq28_sampled(floats(b, 0), rows(b, 1, 18), t, q, qd, floats(b, 2), floats(b, 3))


@kernel
def eq28_torque_at(tau: FloatArray, own: int) -> None:
    """:func:`eq28_torque` on the controller's own arrays found by address (``own``: the parameters, the buffer,
    the saturation counts)."""
    b = block_at(own, 3)
    eq28_torque(tau, floats(b, 0), floats(b, 1), ints(b, 2))


@kernel
def eq28_sampled_state_at(t: float, own: int) -> None:
    """:func:`eq28_sampled_at` with the state's ``q`` and ``qd`` found by address too (``own``'s entries 4 and 5:
    the backend's own arrays, the same every tick)."""
    b = block_at(own, 6)
    eq28_sampled(floats(b, 0), rows(b, 1, 18), t, floats(b, 4), floats(b, 5), floats(b, 2), floats(b, 3))


@kernel
def eq28_torque_data_at(own: int) -> None:
    """:func:`eq28_torque_at` on RNEA's result as Pinocchio's data holds it (``data.tau``, ``own``'s entry 3)."""
    b = block_at(own, 4)
    eq28_torque(floats(b, 3), floats(b, 0), floats(b, 1), ints(b, 2))


@kernel
def eq28_tick_at(t: float, own: int) -> None:
    """The whole tick of Eq. 28 in one call, Pinocchio's RNEA included (its C++ ``pinocchio::rnea`` through
    :func:`~itech_arm.dynamics.native.call_rnea`, no Python between): the reference at ``t`` and the commanded
    acceleration (:func:`eq28_sampled`), ``tau = RNEA(q, v, a)`` (``v`` the measured ``qd`` for the full computed
    torque, zeros for Eq. 28 as the paper writes it), friction and limits (:func:`eq28_torque`). ``own``: the
    :class:`~itech_arm.addressed.Block` of the reference's times and samples, the parameters, the buffer, the
    state's ``q`` and ``qd`` (the backend's own arrays), RNEA's ``v``, its result ``tau``, the saturation counts,
    ``[function, handle]`` of the :class:`~itech_arm.dynamics.native.NativeRnea`."""
    b = block_at(own, 10)
    p, buf, q, qd, v, tau = floats(b, 2), floats(b, 3), floats(b, 4), floats(b, 5), floats(b, 6), floats(b, 7)
    eq28_sampled(floats(b, 0), rows(b, 1, 18), t, q, qd, p, buf)
    native = ints(b, 9)
    call_rnea(native[0], native[1], q.ctypes.data, v.ctypes.data, buf.ctypes.data + 8 * ACC, tau.ctypes.data)
    eq28_torque(tau, p, buf, ints(b, 8))


def _eq28_tick_c(t: float, own: int) -> int:
    eq28_tick_at(t, own)
    return 0  # (the tick is done: nothing left to Python)


@functools.cache
def eq28_tick_address() -> int:
    """The address of :func:`eq28_tick_at` compiled as a C function ``int64 (double t, int64 own)`` (numba's
    ``cfunc``, cached on disk like the kernels), for the simulator's compiled loop over a block of ticks
    (:func:`~itech_arm.sim.stepping.ticks_from`); 0 under ``NUMBA_DISABLE_JIT=1`` (no compiled code to call)."""
    from numba import cfunc, config, types

    if getattr(config, "DISABLE_JIT", False):
        return 0
    compiled: Any = cfunc(types.int64(types.float64, types.int64), cache=True)(_eq28_tick_c)
    return int(compiled.address)


class ComputedTorque(Controller):
    """Eq. 28: ``tau = D(q) (qdd_ref + Kp e + Kd e_dot) + g(q)``, ``e = q_ref - q``.

    "Approximate" in the paper because the Coriolis term is left out; ``coriolis=True`` adds it back
    (``+ C(q, qd) qd``, the full computed torque, one RNEA call). Gains are per joint, in 1/s^2 and 1/s: the
    closed loop is ``e'' + Kd e' + Kp e = 0`` per joint when the model is exact.

    Args:
        arm: the arm (its model gives D and g).
        reference: ``t -> (q_ref, qd_ref, qdd_ref)``; see :func:`reference_from`.
        kp, kd: gains (6,) or scalars.
        payload_kg: the payload the model assumes at the tool point.
        coriolis: include ``C qd`` in the feedforward.
        friction: add the description's friction model as feedforward on ``qd_ref``.
        compiled: the tick's algebra in compiled kernels (:func:`eq28_sampled`, :func:`eq28_torque`); False
            runs :meth:`update_plain`, the numpy they are tested against.
        native: on the loop's path (a sampled reference, the backend's own state arrays), the whole tick in one
            kernel calling Pinocchio's C++ ``pinocchio::rnea`` (:func:`eq28_tick_at`,
            :mod:`itech_arm.dynamics.native`); where that library cannot be had (one warning says why), or False,
            the same tick with ``pin.rnea`` between two kernels.

    Per tick: the reference (looked up inside the kernel when it is a :class:`SampledReference`), one RNEA call
    on the controller's Pinocchio model, one kernel for friction and limits. The command's array is the
    controller's own, overwritten next tick.

    Diagnostics per tick: the reference it tracked, ``q_ref``, ``qd_ref``, ``qdd_ref`` (6,) (rad, rad/s, rad/s^2).
    """

    def __init__(
        self,
        arm: Arm,
        reference: Reference,
        kp: ArrayLike,
        kd: ArrayLike,
        *,
        payload_kg: float = 0.0,
        coriolis: bool = False,
        friction: bool = False,
        compiled: bool = True,
        native: bool = True,
    ) -> None:
        self.arm = arm
        self.reference = reference
        self.kp = np.broadcast_to(np.asarray(kp, dtype=np.float64), (6,)).copy()
        self.kd = np.broadcast_to(np.asarray(kd, dtype=np.float64), (6,)).copy()
        self.model = arm.dynamics.model_with_payload(payload_kg)
        self.data = self.model.createData()
        self.coriolis = coriolis
        self.friction = friction
        self.compiled = compiled
        self.limits = TorqueLimits(arm)
        self.saturation = self.limits.saturation
        self._zero = np.zeros(6)
        self._buf = np.zeros(CT_BUFFER)
        self.diagnostics = self._buf[REF : REF + 18].view(diagnostics(q_ref=6, qd_ref=6, qdd_ref=6).dtype).reshape(())
        self._ref = self._buf[REF : REF + 18]
        self._a = self._buf[ACC : ACC + 6]
        self._command = Command(Mode.TORQUE, self._buf[OUT : OUT + 6])
        desc = arm.description
        p = np.zeros(CT_PARAMETERS)
        p[KP : KP + 6], p[KD : KD + 6], p[FRICTION] = self.kp, self.kd, float(friction)
        p[VISCOUS : VISCOUS + 6] = [j.viscous for j in desc.joints]
        p[COULOMB : COULOMB + 6] = [j.coulomb for j in desc.joints]
        p[V_EPS] = 1e-3  # dynamics.model.friction_torque's smoothing of the Coulomb sign
        p[TAU_MAX : TAU_MAX + 6] = self.limits.tau_max
        if isinstance(reference, SampledReference):
            p[UNIFORM], p[RATE] = float(reference.uniform), reference.rate
        self._p = p
        # a sampled reference is looked up inside the compiled tick (the test made once, not every tick)
        self._sampled = reference if isinstance(reference, SampledReference) else None
        self._own: tuple[Block | None, Block] | None = None
        self._typed: tuple[Any, ...] = ()  # the kernels' typed entries and arrays by address (the first tick's)
        self._q_typed: FloatArray | None = None
        self._qd_typed: FloatArray | None = None
        self._fast: tuple[Any, ...] | None = None  # the tick on the backend's own arrays, by address (_typed_state)
        # Pinocchio's C++ RNEA on a copy of the model (None: pin.rnea), and the tick that calls it (_typed_state)
        self._native = native_rnea(self.model) if native and compiled and self._sampled is not None else None
        self._tau = np.zeros(6)
        self._tick: tuple[Any, ...] | None = None

    def update(self, state: State) -> Command:
        tick = self._tick
        if tick is not None and state.q is tick[0] and state.qd is tick[1]:  # the loop's path, one call
            tick[2](state.t, tick[3])  # eq28_tick_at: the reference, Eq. 28's acceleration, RNEA, friction, limits
            return tick[4]  # type: ignore[no-any-return]  # (self._command)
        fast = self._fast
        if fast is not None and state.q is fast[0] and state.qd is fast[1]:  # the loop's path
            _, _, sample, rnea, m, d, v, a, torque, own_sampling, own_torque, command = fast
            sample(state.t, own_sampling)  # eq28_sampled_state_at: the reference, Eq. 28's acceleration
            rnea(m, d, state.q, v, a)  # D(q) a + g(q) [+ C qd] (pin.rnea), into data.tau
            torque(own_torque)  # eq28_torque_data_at: friction, limits
            return command  # type: ignore[no-any-return]  # (self._command: one lookup fewer on this object)
        if not self.compiled:
            return self.update_plain(state)
        t, q, qd, _ = state
        if q is not self._q_typed or qd is not self._qd_typed:  # (a backend's own arrays: checked once)
            q, qd = self._typed_state(q, qd)
        sample_eq28, torque_eq28, own_sampling, own_torque = self._typed
        if self._sampled is not None:
            sample_eq28(t, q, qd, own_sampling)  # eq28_sampled, on the controller's own arrays by address
        else:
            buf, p = self._buf, self._p
            q_ref, qd_ref, qdd_ref = self.reference(t)
            r = self._ref
            r[:6], r[6:12], r[12:] = q_ref, qd_ref, qdd_ref
            eq28_acceleration(q, qd, p, buf)
        # One RNEA call: with zero velocity it returns D(q) a + g(q), exactly Eq. 28; with the measured
        # velocity it adds C(q, qd) qd (the full computed torque).
        tau = pin.rnea(self.model, self.data, q, qd if self.coriolis else self._zero, self._a)
        torque_eq28(tau, own_torque)  # eq28_torque
        return self._command

    def compiled_tick(self, q: FloatArray, qd: FloatArray) -> tuple[int, int, Command, None] | None:
        """This controller's whole tick as compiled code a backend's own compiled loop may call instead of
        :meth:`update` (``SimRobot.run_ticks``, :func:`~itech_arm.sim.stepping.ticks_from`): ``(function, own,
        command, None)``, the address of the C function ``int64 (double t, int64 own)`` (:func:`eq28_tick_address`:
        always 0, the tick done; no Python to finish it, the None), its argument (the block of
        :func:`eq28_tick_at`) and the command it writes, when the tick on the state
        arrays ``q`` and ``qd`` (the backend's own, read in place each tick) is the native one (Pinocchio's C++
        RNEA: the first :meth:`update` on those arrays set it up); else None. Calling the function at the state's
        time is :meth:`update` on that state, bit for bit."""
        tick = self._tick
        if tick is None or q is not tick[0] or qd is not tick[1]:
            return None
        function = eq28_tick_address()
        return (function, tick[3], tick[4], None) if function else None

    def _typed_state(self, q: FloatArray, qd: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The state's arrays as the kernels' typed entries take them (:func:`~itech_arm.compiled.vector`), kept
        to compare with the next tick's when they are that already (a backend's own buffers, the same arrays
        every tick); at the first tick, :func:`eq28_sampled_at` and :func:`eq28_torque_at` compiled for the
        types of their arguments (:func:`~itech_arm.compiled.entry`: called without numba's per-call dispatch) and
        the controller's own arrays packed by address (:class:`~itech_arm.addressed.Block`)."""
        if not self._typed:
            from numba import types

            A1, i64 = array(1), types.int64
            sampled = self._sampled
            own = (  # the controller's own arrays, found by address (itech_arm.addressed)
                Block(sampled.t, sampled.samples, self._p, self._buf) if sampled is not None else None,
                Block(self._p, self._buf, self.saturation.torque),
            )
            self._own = own
            self._typed = (
                entry(eq28_sampled_at, types.float64, A1, A1, i64),
                entry(eq28_torque_at, A1, i64),
                own[0].address if own[0] is not None else 0,
                own[1].address,
            )
        tq, tqd = vector(q), vector(qd)
        if tq is q and tqd is qd:
            self._q_typed, self._qd_typed = q, qd
            blocks = self._own
            if blocks is not None and blocks[0] is not None and q.flags.c_contiguous and qd.flags.c_contiguous:
                from numba import types

                i64 = types.int64
                v = qd if self.coriolis else self._zero
                nat = self._native
                if nat is not None:  # the whole tick in one kernel, Pinocchio's C++ RNEA inside
                    ts, samples, p, buf = blocks[0].arrays
                    link = np.array([nat.function, nat.handle], dtype=np.int64)
                    own_tick = Block(ts, samples, p, buf, q, qd, v, self._tau, self.saturation.torque, link)
                    tick = entry(eq28_tick_at, types.float64, i64)
                    self._tick = (q, qd, tick, own_tick.address, self._command)
                    self._own_tick = own_tick  # (keeps them alive with their addresses)
                    return tq, tqd
                own_state = (Block(*blocks[0].arrays, q, qd), Block(*blocks[1].arrays, self.data.tau))
                self._fast = (
                    q, qd, entry(eq28_sampled_state_at, types.float64, i64), pin.rnea, self.model, self.data,
                    v, self._a, entry(eq28_torque_data_at, i64),
                    own_state[0].address, own_state[1].address, self._command,
                )  # fmt: skip
                self._own_state = own_state  # (keeps them alive with their addresses)
        return tq, tqd

    def update_plain(self, state: State) -> Command:
        """Eq. 28 in numpy (what the compiled :meth:`update` is tested against)."""
        q_ref, qd_ref, qdd_ref = self.reference(state.t)
        self._report(q_ref, qd_ref, qdd_ref)
        a = qdd_ref + self.kp * (q_ref - state.q) + self.kd * (qd_ref - state.qd)
        tau = pin.rnea(self.model, self.data, state.q, state.qd if self.coriolis else self._zero, a)
        if self.friction:
            tau = tau + self.arm.dynamics.friction_torque(qd_ref)
        return Command(Mode.TORQUE, self._saturate(tau))

    def _report(self, q_ref: FloatArray, qd_ref: FloatArray, qdd_ref: FloatArray) -> None:
        d = self.diagnostics
        d["q_ref"], d["qd_ref"], d["qdd_ref"] = q_ref, qd_ref, qdd_ref

    def _saturate(self, tau: FloatArray) -> FloatArray:
        return self.limits(tau)


class PDGravity(ComputedTorque):
    """The plain variant: ``tau = Kp e + Kd e_dot + g(q)`` with Kp, Kd in Nm/rad and Nm s/rad (no D)."""

    def update(self, state: State) -> Command:
        q_ref, qd_ref, qdd_ref = self.reference(state.t)
        self._report(q_ref, qd_ref, qdd_ref)
        tau = (
            self.kp * (q_ref - state.q)
            + self.kd * (qd_ref - state.qd)
            + pin.computeGeneralizedGravity(self.model, self.data, state.q)
        )
        if self.friction:
            tau = tau + self.arm.dynamics.friction_torque(qd_ref)
        return Command.torque(self._saturate(np.asarray(tau, dtype=np.float64)))
