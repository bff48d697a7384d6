"""Joint-space position control: the paper's approximate computed-torque PD (Eq. 28) and PD + gravity.

Both read only the encoders and the clock (a :class:`~itech_arm.robot.State`) and output joint torques, so
the simulator and the hardware backend run them unchanged. Torques are clipped at each actuator's limit and
every clipped sample is counted in :attr:`saturation` (reported by the tasks that run them).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from itech_arm.arm import Arm
from itech_arm.control.actuation import TorqueLimits
from itech_arm.robot import Command, Controller, Mode, State, diagnostics

FloatArray = NDArray[np.float64]
Reference = Callable[[float], tuple[FloatArray, FloatArray, FloatArray]]


def reference_from(path: object) -> Reference:
    """A reference ``t -> (q_ref, qd_ref, qdd_ref)`` from a :class:`JointPath` (exact) or a sampled
    :class:`Trajectory` (linear interpolation, held at the ends)."""
    from itech_arm.trajectory.profiles import JointPath, Trajectory

    if isinstance(path, JointPath):
        jp = path

        def ref_path(t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
            q, qd, qdd = jp.evaluate(np.array([t]))
            return q[0], qd[0], qdd[0]

        return ref_path
    if isinstance(path, Trajectory):
        tr = path
        zero = np.zeros(6)
        dts = np.diff(tr.t)
        uniform = len(dts) > 0 and bool(np.allclose(dts[:-1], dts[0], rtol=1e-9, atol=1e-12))
        rate = 1.0 / dts[0] if len(dts) else 1.0
        last = len(tr.t) - 1

        def ref_traj(t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
            if uniform:  # O(1) lookup; exact at the samples
                x = (t - tr.t[0]) * rate
                k = int(x)
                w = x - k
                if w > 1.0 - 1e-9:
                    k, w = k + 1, 0.0
            else:
                k = int(np.searchsorted(tr.t, t, side="right")) - 1
                w = (t - tr.t[k]) / (tr.t[k + 1] - tr.t[k]) if 0 <= k < last else 0.0
            if k < 0:
                return tr.q[0], zero, zero
            if k >= last:
                return tr.q[last], zero, zero
            if w < 1e-9:
                return tr.q[k], tr.qd[k], tr.qdd[k]
            return (
                tr.q[k] + w * (tr.q[k + 1] - tr.q[k]),
                tr.qd[k] + w * (tr.qd[k + 1] - tr.qd[k]),
                tr.qdd[k] + w * (tr.qdd[k + 1] - tr.qdd[k]),
            )

        return ref_traj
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
    ) -> None:
        self.arm = arm
        self.reference = reference
        self.kp = np.broadcast_to(np.asarray(kp, dtype=np.float64), (6,)).copy()
        self.kd = np.broadcast_to(np.asarray(kd, dtype=np.float64), (6,)).copy()
        self.model = arm.dynamics.model_with_payload(payload_kg)
        self.data = self.model.createData()
        self.coriolis = coriolis
        self.friction = friction
        self.limits = TorqueLimits(arm)
        self.saturation = self.limits.saturation
        self._zero = np.zeros(6)
        self.diagnostics = diagnostics(q_ref=6, qd_ref=6, qdd_ref=6)

    def update(self, state: State) -> Command:
        q_ref, qd_ref, qdd_ref = self.reference(state.t)
        self._report(q_ref, qd_ref, qdd_ref)
        a = qdd_ref + self.kp * (q_ref - state.q) + self.kd * (qd_ref - state.qd)
        # One RNEA call: with zero velocity it returns D(q) a + g(q), exactly Eq. 28; with the measured
        # velocity it adds C(q, qd) qd (the full computed torque).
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
