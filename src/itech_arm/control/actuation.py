"""What every torque controller does last: friction feedforward and clipping at the actuators' limits.

Both are per joint and cheap (they run in every control tick): the friction model's coefficients are read from
the description once, and each is one compiled call (:func:`friction_feedforward`, :func:`count_over`). A
controller whose tick is compiled ends it with :func:`actuate`, both in one kernel on the packed parameters of
:func:`actuation_parameters`; the ``*_plain`` functions are the numpy they are tested against.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.compiled import kernel
from itech_arm.robot import Saturation

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

V_EPS = 2e-3  # rad/s: the Coulomb sign's smoothing, fc tanh(qd / V_EPS), by default

# actuation_parameters(): Coulomb fc (6), viscous b (6), 1 / v_eps, the torque limits (6)
FC, B, INV_EPS, TAU_MAX, ACTUATION = 0, 6, 12, 13, 19


@kernel
def friction_feedforward(qd: FloatArray, fc: FloatArray, b: FloatArray, inv_eps: float, out: FloatArray) -> None:
    """``out = fc tanh(qd / v_eps) + b qd`` (Nm), per joint."""
    for i in range(6):
        out[i] = fc[i] * np.tanh(qd[i] * inv_eps) + b[i] * qd[i]


@kernel
def count_over(tau: FloatArray, tau_max: FloatArray, saturated: IntArray) -> bool:
    """Count every joint of ``tau`` beyond ``+-tau_max`` in ``saturated``; True if there was any."""
    over = False
    for i in range(6):
        if abs(tau[i]) > tau_max[i]:
            saturated[i] += 1
            over = True
    return over


@kernel
def actuate(tau: FloatArray, qd: FloatArray, act: FloatArray, saturated: IntArray, out: FloatArray) -> None:
    """What every torque controller does last, in one pass: ``out = clip(tau + fc tanh(qd / v_eps) + b qd,
    -tau_max, tau_max)``, each clipped joint counted (:class:`FrictionCompensation`, then :class:`TorqueLimits`;
    ``act`` from :func:`actuation_parameters`)."""
    for i in range(6):
        x = tau[i] + (act[FC + i] * np.tanh(qd[i] * act[INV_EPS]) + act[B + i] * qd[i])
        m = act[TAU_MAX + i]
        if abs(x) > m:
            saturated[i] += 1
            x = m if x > 0.0 else -m
        out[i] = x


def actuate_plain(tau: FloatArray, qd: FloatArray, act: FloatArray, saturated: IntArray, out: FloatArray) -> None:
    """:func:`actuate` in numpy."""
    x = tau + (act[FC : FC + 6] * np.tanh(qd * act[INV_EPS]) + act[B : B + 6] * qd)
    m = act[TAU_MAX : TAU_MAX + 6]
    saturated += np.abs(x) > m
    out[:] = np.clip(x, -m, m)


class FrictionCompensation:
    """``fraction`` of the description's joint friction, ``fc tanh(qd / v_eps) + b qd`` (Nm), as feedforward
    on a joint rate (the measured one, or a reference). The smooth sign keeps it from chattering at rest.

    >>> fc = FrictionCompensation(Arm.default(), fraction=0.5)
    >>> np.round(fc(np.array([1.0, 0, 0, 0, 0, 0]))[:2], 3)  # half of 5 Nm Coulomb + 2 Nm s/rad viscous
    array([3.5, 0. ])
    """

    def __init__(self, arm: Arm, fraction: float = 1.0, v_eps: float = V_EPS) -> None:
        self.fc = np.array([j.coulomb for j in arm.description.joints]) * fraction
        self.b = np.array([j.viscous for j in arm.description.joints]) * fraction
        self._inv_eps = 1.0 / v_eps

    def __call__(self, qd: FloatArray) -> FloatArray:
        out = np.empty(6)
        friction_feedforward(qd, self.fc, self.b, self._inv_eps, out)
        return out

    def plain(self, qd: FloatArray) -> FloatArray:
        """The same in numpy (what the kernel is tested against)."""
        return np.asarray(self.fc * np.tanh(qd * self._inv_eps) + self.b * qd, dtype=np.float64)


class TorqueLimits:
    """Clips joint torques at each actuator's limit and counts the clipped samples per joint (``saturation``).

    >>> lim = TorqueLimits(Arm.default())
    >>> lim(np.array([100.0, 0, 0, 0, 0, -40.0])).tolist(), lim.saturation.torque.tolist()
    ([71.0, 0.0, 0.0, 0.0, 0.0, -28.9], [1, 0, 0, 0, 0, 1])
    """

    def __init__(self, arm: Arm) -> None:
        self.tau_max = arm.description.torque_limits
        self.saturation = Saturation()

    def __call__(self, tau: FloatArray) -> FloatArray:
        if count_over(tau, self.tau_max, self.saturation.torque):
            return np.asarray(np.clip(tau, -self.tau_max, self.tau_max), dtype=np.float64)
        return tau


def actuation_parameters(friction: FrictionCompensation, limits: TorqueLimits) -> FloatArray:
    """The friction model and the torque limits packed for :func:`actuate` (``FC``, ``B``, ``INV_EPS``,
    ``TAU_MAX``)."""
    act = np.zeros(ACTUATION)
    act[FC : FC + 6], act[B : B + 6], act[INV_EPS] = friction.fc, friction.b, friction._inv_eps
    act[TAU_MAX : TAU_MAX + 6] = limits.tau_max
    return act
