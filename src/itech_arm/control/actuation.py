"""What every torque controller does last: friction feedforward and clipping at the actuators' limits.

Both are per joint and cheap (they run in every control tick): the friction model's coefficients are read from
the description once, and the torque check screens with one dot product before looking at each joint.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.robot import Saturation

FloatArray = NDArray[np.float64]


class FrictionCompensation:
    """``fraction`` of the description's joint friction, ``fc tanh(qd / v_eps) + b qd`` (Nm), as feedforward
    on a joint rate (the measured one, or a reference). The smooth sign keeps it from chattering at rest.

    >>> fc = FrictionCompensation(Arm.default(), fraction=0.5)
    >>> np.round(fc(np.array([1.0, 0, 0, 0, 0, 0]))[:2], 3)  # half of 5 Nm Coulomb + 2 Nm s/rad viscous
    array([3.5, 0. ])
    """

    def __init__(self, arm: Arm, fraction: float = 1.0, v_eps: float = 2e-3) -> None:
        self.fc = np.array([j.coulomb for j in arm.description.joints]) * fraction
        self.b = np.array([j.viscous for j in arm.description.joints]) * fraction
        self._inv_eps = 1.0 / v_eps

    def __call__(self, qd: FloatArray) -> FloatArray:
        return np.asarray(self.fc * np.tanh(qd * self._inv_eps) + self.b * qd, dtype=np.float64)


class TorqueLimits:
    """Clips joint torques at each actuator's limit and counts the clipped samples per joint (``saturation``).

    >>> lim = TorqueLimits(Arm.default())
    >>> lim(np.array([100.0, 0, 0, 0, 0, -40.0])).tolist(), lim.saturation.torque.tolist()
    ([71.0, 0.0, 0.0, 0.0, 0.0, -28.9], [1, 0, 0, 0, 0, 1])
    """

    def __init__(self, arm: Arm) -> None:
        self.tau_max = arm.description.torque_limits
        self._screen = float(self.tau_max.min() ** 2)  # below this |tau|^2 no joint can be over its limit
        self.saturation = Saturation()

    def __call__(self, tau: FloatArray) -> FloatArray:
        if float(tau @ tau) <= self._screen:
            return tau
        over = np.abs(tau) > self.tau_max
        if over.any():
            self.saturation.torque += over
            return np.asarray(np.clip(tau, -self.tau_max, self.tau_max), dtype=np.float64)
        return tau
