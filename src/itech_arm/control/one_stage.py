"""One-stage kinesthetic teaching: stage 1's guiding law driven by the momentum observer, not the wrist sensor.

The paper's Section 6 suggestion (SPEC.md 8.2): with an identified dynamic model, the operator's force can be
estimated from the motor currents, so the wrist sensor is free to measure the contact force while the operator
guides, and one demonstration records motion and contact force together. For that the operator must hold the
arm on the *arm side* of the sensor (a handle on the hand flange, link 6): a hand on the pen would load the
sensor exactly as the contact does, and no sensor or observer could tell the two apart.

:class:`ObserverGuidance` is :class:`~itech_arm.control.teaching.Stage1`'s law (Eq. 29 with integral action,
virtual damping, gravity and friction compensation) with the sensed joint torque ``J_s^T F_k`` replaced by the
observer's estimate of the external joint torque::

    tau = K tau_k + integral(Ki tau_k - leak) - K_v qd + g(q) + friction compensation,
    tau_k = deadband(r)

``r`` holds the operator's torque and the contact's (the plate pushing on the pen), just as the sensed wrench
does in stage 1, so the arm settles where the contact balances the operator's push, as in stage 1. The
deadband (per joint, Nm) keeps the model's errors (friction at reversals above all) from moving the arm on
their own. Only encoders, motor currents (``measure``: what the drivers report for the last command) and time
are read; the wrist sensor is not used for control here.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from itech_arm.arm import Arm
from itech_arm.control.teaching import Stage1Gains
from itech_arm.dynamics.observer import MomentumObserver
from itech_arm.robot import Command, Controller, Mode, Saturation, State, diagnostics

FloatArray = NDArray[np.float64]


def deadband(x: FloatArray, width: FloatArray) -> FloatArray:
    """Soft threshold: ``sign(x) max(|x| - width, 0)`` per element.

    >>> deadband(np.array([0.5, -2.0, 1.5]), np.array([1.0, 1.0, 1.0])).tolist()
    [0.0, -1.0, 0.5]
    """
    return np.asarray(np.sign(x) * np.maximum(np.abs(x) - width, 0.0), dtype=np.float64)


class ObserverGuidance(Controller):
    """Stage-1 guiding from the momentum observer (see the module docstring).

    Args:
        arm: the model arm (identified description): gravity and friction compensation.
        observer: a :class:`~itech_arm.dynamics.observer.MomentumObserver` on the same model.
        measure: the drivers' report of the torque (Nm) applied for a command (current x k_t x ratio).
        gains: :class:`~itech_arm.control.teaching.Stage1Gains` (the same defaults as stage 1).
        band: deadband on the residual (Nm), a scalar or per joint.
        dt: control period (s).

    Diagnostics per tick: ``residual`` (6,) Nm, the observer's estimate of the external joint torque, and
    ``measured_torque`` (6,) Nm, the drivers' report it was computed from.
    """

    def __init__(
        self,
        arm: Arm,
        observer: MomentumObserver,
        measure: Callable[[FloatArray], FloatArray],
        gains: Stage1Gains | None = None,
        band: ArrayLike = 0.3,
        dt: float = 1e-3,
    ) -> None:
        self.arm = arm
        self.observer = observer
        self.measure = measure
        self.gains = gains or Stage1Gains.default()
        self.band = np.broadcast_to(np.asarray(band, dtype=np.float64), (6,)).copy()
        if not (np.isfinite(self.band).all() and (self.band >= 0).all()):
            raise ValueError(f"deadband must be >= 0 Nm, got {self.band.tolist()}")
        self.model = arm.dynamics.model
        self.data = self.model.createData()
        self.tau_max = arm.description.torque_limits
        self.saturation = Saturation()
        self._dt = dt
        self._integral = np.zeros(6)
        self._fc = np.array([j.coulomb for j in arm.description.joints]) * self.gains.friction
        self._fv = np.array([j.viscous for j in arm.description.joints]) * self.gains.friction
        self._last: FloatArray | None = None
        self.diagnostics = diagnostics(residual=6, measured_torque=6)

    def reset(self) -> None:
        self._integral[:] = 0.0
        self._last = None
        self.observer.reset()

    def update(self, state: State) -> Command:
        q, qd = state.q, state.qd
        g_q = pin.computeGeneralizedGravity(self.model, self.data, q)
        if self._last is None:
            tau_meas = self.measure(g_q)  # first tick: nothing applied yet; the observer only stores
        else:
            tau_meas = self.measure(self._last)
        self.diagnostics["measured_torque"] = tau_meas
        r = self.observer.update(q, qd, tau_meas)
        self.diagnostics["residual"] = r
        tau_k = deadband(r, self.band)
        g = self.gains
        tau = g.K * tau_k
        if g.Ki is not None:
            self._integral += (g.Ki * tau_k - g.leak * self._integral) * self._dt
            tau = tau + self._integral
        tau = tau - g.Kv * qd + g_q + self._fc * np.tanh(qd * 500.0) + self._fv * qd
        over = np.abs(tau) > self.tau_max
        if over.any():
            self.saturation.torque += over
            tau = np.clip(tau, -self.tau_max, self.tau_max)
        self._last = tau
        return Command(Mode.TORQUE, tau)
