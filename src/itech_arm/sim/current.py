"""What the arm measures as motor current: the joint torque seen through the driver's current sensing.

A joint torque ``tau`` (Nm) is a motor current ``i = tau / (k_t N)`` (A; torque constant k_t in Nm/A, gear
ratio N). The Keler driver measures that current with noise and an ADC of finite resolution, so the torque the
identification and the momentum observer can use is ``tau_m = k_t N quantise(i + noise)``.

Assumed sensing [ASSUMED; the paper gives none]: a 12-bit converter over the driver's +-5 A (2.44 mA per
count) and 10 mA of white noise (one standard deviation per 1 kHz sample). At the joint that is 0.11 Nm of noise
on joints 1-2 (k_t N = 11.3 Nm/A) and 0.053 Nm on joints 3-6 (5.34 Nm/A).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from itech_arm.model.description import ArmDescription

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CurrentSensing:
    """Current noise (A, one standard deviation per sample) and ADC resolution (A per count; 0 for none)."""

    noise: float = 0.010
    lsb: float = 10.0 / 4096

    def __post_init__(self) -> None:
        if not (np.isfinite(self.noise) and self.noise >= 0 and np.isfinite(self.lsb) and self.lsb >= 0):
            raise ValueError(f"current noise and resolution must be >= 0 A, got {self.noise}, {self.lsb}")


class CurrentSensor:
    """Turns commanded joint torques into the torques the drivers' current measurement reports.

    >>> from itech_arm.model import load_description
    >>> s = CurrentSensor(load_description(), CurrentSensing(noise=0.0), seed=0)
    >>> t = s.measure(np.array([10.0, 0, 0, 0, 0, 1.0]))
    >>> round(float(t[0]), 4), round(float(t[5]), 4)  # quantised to 2.44 mA x k_t N
    (9.9967, 1.0039)
    """

    def __init__(self, desc: ArmDescription, sensing: CurrentSensing | None = None, seed: int = 0) -> None:
        self.sensing = sensing or CurrentSensing()
        self.gain = np.array([j.actuator.torque_constant * j.actuator.ratio for j in desc.joints])  # Nm/A
        self.limit = desc.torque_limits
        self._rng = np.random.default_rng(seed)
        self._buf = np.empty((0, 6))
        self._k = 0

    def measure(self, tau: FloatArray) -> FloatArray:
        """The measured joint torques (Nm) for commanded torques ``tau`` (clamped at the actuator limits, as the
        driver does)."""
        if self._k >= len(self._buf):
            self._buf = self._rng.standard_normal((4096, 6)) * self.sensing.noise
            self._k = 0
        i = np.clip(tau, -self.limit, self.limit) / self.gain + self._buf[self._k]
        self._k += 1
        lsb = self.sensing.lsb
        if lsb > 0:
            i = np.round(i / lsb) * lsb
        return np.asarray(i * self.gain, dtype=np.float64)

    def measure_many(self, tau: FloatArray) -> FloatArray:
        """:meth:`measure` over rows (N, 6)."""
        return np.array([self.measure(row) for row in tau])
