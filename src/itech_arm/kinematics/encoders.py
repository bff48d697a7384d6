"""The joints as the motor encoders measure them: positions quantised to counts, the drive's velocity estimate
from those counts, and the tool-tip resolution the counts give (the paper's Section 8.2 asks for it).

Each joint's incremental quadrature encoder sits on the motor, before the Harmonic Drive, so one count is
``2 pi / (encoder_counts N)`` rad at the joint (``encoder_counts`` per motor revolution, gear ratio N): 4.8 urad
on joints 1-2 (8192 counts, 160:1) and 7.7 urad on joints 3-6 (8192, 100:1) for the shipped description.

The velocity a drive reports is not measured: it is estimated from the counts. The Keler drive (and its
emulation, :mod:`itech_arm.hardware.firmware`, and the simulator, :mod:`itech_arm.sim.robot`, which both use
:class:`VelocityEstimator`) takes the **windowed difference** of the counts: the counts now minus the counts
``window`` seconds ago, over ``window`` [ASSUMED: the paper does not describe the driver's estimator; a fixed
window of :data:`VELOCITY_WINDOW` = 4 ms, sampled every loop period, is the common choice of servo drives]. Its
resolution is one count per window (1.2 mrad/s on joints 1-2, 1.9 mrad/s on joints 3-6) and it lags the true
rate by half a window (2 ms).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from itech_arm.kinematics.jacobian import jacobian
from itech_arm.model.description import ArmDescription, DHRow

FloatArray = NDArray[np.float64]
VELOCITY_WINDOW = 0.004  # s: the drive's velocity estimate is the count difference over this window [ASSUMED]


def counts_per_radian(desc: ArmDescription) -> FloatArray:
    """Encoder counts per joint radian, per joint: ``encoder_counts N / (2 pi)``.

    >>> from itech_arm.model import load_description
    >>> [round(float(c)) for c in counts_per_radian(load_description())]
    [208608, 208608, 130380, 130380, 130380, 130380]
    """
    return np.array([j.actuator.encoder_counts * j.actuator.ratio / (2.0 * math.pi) for j in desc.joints])


def rate_resolution(desc: ArmDescription, window: float = VELOCITY_WINDOW) -> FloatArray:
    """One count of the drive's velocity estimate (rad/s), per joint: ``1 / (counts per radian x window)``, the
    step in which the windowed difference of the counts (:class:`VelocityEstimator`) reports a joint rate.

    >>> from itech_arm.model import load_description
    >>> (rate_resolution(load_description()) * 1e3).round(2).tolist()  # mrad/s, over the drives' 4 ms
    [1.2, 1.2, 1.92, 1.92, 1.92, 1.92]
    """
    return np.asarray(1.0 / (counts_per_radian(desc) * window), dtype=np.float64)


def quantise(q: ArrayLike, counts_per_rad: ArrayLike) -> FloatArray:
    """Joint angles (rad) as the encoders report them: rounded to whole counts.

    >>> quantise([1e-6, 3e-6], [208600.0, 208600.0]).round(9).tolist()  # one count is 4.79 urad
    [0.0, 4.794e-06]
    """
    c = np.asarray(counts_per_rad, dtype=np.float64)
    return np.asarray(np.round(np.asarray(q, dtype=np.float64) * c) / c, dtype=np.float64)


class VelocityEstimator:
    """The drive's velocity estimate: the windowed difference of the encoder counts (see the module docstring).

    ``counts_per_rad`` (scalar or per joint) converts counts to radians; :meth:`update` takes the counts at every
    loop period ``period`` (s) and returns the rate (rad/s) over the last ``window`` s (a whole number of periods,
    at least one). Works on scalars (one drive) and arrays (all joints).

    >>> est = VelocityEstimator(1000.0, period=0.001, window=0.004)
    >>> est.reset(0.0)
    >>> [round(float(est.update(c)), 3) for c in (1.0, 2.0, 3.0, 4.0, 5.0)]  # 1 count per ms = 1 rad/s
    [0.25, 0.5, 0.75, 1.0, 1.0]
    >>> est.window
    0.004
    """

    def __init__(self, counts_per_rad: Any, period: float, window: float = VELOCITY_WINDOW) -> None:
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f"the estimator's sampling period must be positive, got {period}")
        if not (window >= 0 and math.isfinite(window)):
            raise ValueError(f"the velocity window must be at least 0 s, got {window}")
        self.periods = max(1, round(window / period))
        self.window = self.periods * period
        self._scale = 1.0 / (np.asarray(counts_per_rad, dtype=np.float64) * self.window)
        if self._scale.ndim == 0:
            self._scale = float(self._scale)  # type: ignore[assignment]
        self._ring: list[Any] = []
        self._i = 0
        self.value: Any = 0.0

    def reset(self, counts: Any, rate_counts: Any = 0.0) -> None:
        """Start from ``counts``, as if moving at ``rate_counts`` (counts per period) until now."""
        n = self.periods
        self._ring = [counts - rate_counts * (n - k) for k in range(n)] + [counts]
        self._i = n
        self.value = rate_counts * n * self._scale

    def update(self, counts: Any) -> Any:
        """The estimate after a new sample of the counts (rad/s)."""
        n1 = self.periods + 1
        if not self._ring:
            self.reset(counts)
            return self.value
        i = (self._i + 1) % n1
        self._ring[i] = counts
        self._i = i
        self.value = (counts - self._ring[(i + 1) % n1]) * self._scale
        return self.value


def tool_resolution(dh: Sequence[DHRow], T_tool: FloatArray, Q: ArrayLike, counts_per_rad: ArrayLike) -> FloatArray:
    """The tool point's displacement (m) that one encoder count on each joint produces, per configuration:
    ``|J_v[:, i]| / counts_per_rad[i]`` (``(N, 6)`` for ``Q`` of shape ``(N, 6)``). Their sum is the worst-case
    position uncertainty of the tool point from the encoders' quantisation (each joint off by up to one count).

    >>> from itech_arm.model import load_description
    >>> d = load_description()
    >>> r = tool_resolution(d.dh, d.tool_transform(), [d.home], counts_per_radian(d))
    >>> [round(float(x) * 1e6, 2) for x in r[0]]  # um per count at home
    [2.1, 1.15, 2.8, 2.8, 0.0, 1.28]
    """
    Qa = np.atleast_2d(np.asarray(Q, dtype=np.float64))
    J = jacobian(dh, T_tool, Qa)
    return np.asarray(np.linalg.norm(J[:, :3, :], axis=1) / np.asarray(counts_per_rad, dtype=np.float64))
