"""Collision detection on the momentum observer's residual, and the reaction to a collision.

The residual ``r`` of :class:`~itech_arm.dynamics.observer.MomentumObserver` estimates the external joint
torque. A contact at the pen is *expected* (writing) and the wrist sensor measures it, so its joint torques
``J_s^T F_s`` (sensor wrench with the pen's weight removed, frame 0), passed through the observer's own
first-order filter, are subtracted; what remains is a contact somewhere else on the arm, which the paper notes a
wrist sensor alone cannot see (SPEC.md 8.2). A collision is declared when, on any joint,

    |r_i - (J_s^T F_s)_i| > base_i + accel_i |qdd_ref_i| + stick_i [joint i slow]

* ``base`` (Nm) covers current noise and the model's error in steady motion;
* ``accel`` (Nm per rad/s^2) is the acceleration-dependent band of Franka-style arms: the model's inertia
  error makes a torque proportional to the acceleration, so the threshold grows with the commanded one;
* ``stick`` (Nm) is added while the joint's reference rate is near zero (``slow``, from the reference a little
  before and after): a joint that sticks in its harmonic drive's friction holds whatever torque it is given up
  to the Coulomb level, and neither the currents nor the encoders show it. That joint is blind then; the others
  still see the collision.

The thresholds are calibrated from collision-free runs (:meth:`Thresholds.calibrate`). Reactions
(:class:`CollisionMonitor`): ``stop`` holds the pose where the collision was detected (joint PD on the model,
gravity compensated), ``compliant`` floats (gravity and friction compensation with light damping) so the arm
yields to the obstacle, ``none`` only records.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from itech_arm.arm import Arm
from itech_arm.control.compensation import ToolCompensation
from itech_arm.dynamics.observer import FirstOrder, MomentumObserver
from itech_arm.robot import Command, Controller, Mode, State, diagnostics

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
REACTIONS = ("stop", "compliant", "none")


def slow_mask(qd_ref: FloatArray, rate: float, speed: float = 0.01, window: float = 0.04) -> BoolArray:
    """Per sample and joint, whether the reference rate ``|qd_ref|`` drops below ``speed`` (rad/s) within
    ``window`` (s) before or after the sample: (N, 6) booleans.

    >>> qd = np.zeros((100, 6)); qd[:, 0] = np.linspace(-1, 1, 100)
    >>> m = slow_mask(qd, rate=100.0, speed=0.05, window=0.05)
    >>> bool(m[50, 0]), bool(m[20, 0]), bool(m[20, 1])
    (True, False, True)
    """
    from scipy.ndimage import minimum_filter1d

    k = max(1, int(round(window * rate)))
    lo = minimum_filter1d(np.abs(np.asarray(qd_ref, dtype=np.float64)), 2 * k + 1, axis=0, mode="nearest")
    return np.asarray(lo < speed, dtype=np.bool_)


@dataclass(frozen=True)
class Thresholds:
    """Per-joint collision thresholds (see the module docstring): ``base`` (Nm), ``accel`` (Nm s^2/rad),
    ``stick`` (Nm), and the ``slow`` speed (rad/s) and ``window`` (s) of :func:`slow_mask`."""

    base: FloatArray
    accel: FloatArray
    stick: FloatArray
    slow: float = 0.01
    window: float = 0.04

    def at(self, qdd_ref: FloatArray, slow: BoolArray) -> FloatArray:
        """The thresholds (Nm, (6,)) for one tick."""
        return np.asarray(self.base + self.accel * np.abs(qdd_ref) + self.stick * slow, dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        """Plain values (for thresholds.json)."""
        return {
            "base": self.base.tolist(),
            "accel": self.accel.tolist(),
            "stick": self.stick.tolist(),
            "slow": self.slow,
            "window": self.window,
        }

    @staticmethod
    def from_dict(d: dict[str, Any]) -> Thresholds:
        """The inverse of :meth:`to_dict`; one-line ``ValueError`` on a malformed table."""
        try:
            th = Thresholds(
                np.asarray(d["base"], dtype=np.float64),
                np.asarray(d["accel"], dtype=np.float64),
                np.asarray(d["stick"], dtype=np.float64),
                float(d.get("slow", 0.01)),
                float(d.get("window", 0.04)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"collision thresholds: malformed ({exc})") from None
        for name in ("base", "accel", "stick"):
            v = getattr(th, name)
            if v.shape != (6,) or not np.isfinite(v).all() or (v < 0).any():
                raise ValueError(f"collision thresholds: {name} must be 6 numbers >= 0")
        return th

    @staticmethod
    def calibrate(
        residual: FloatArray,
        qdd_ref: FloatArray,
        slow: BoolArray,
        *,
        accel: ArrayLike,
        margin: float = 1.5,
        floor: float = 0.05,
        slow_speed: float = 0.01,
        window: float = 0.04,
    ) -> Thresholds:
        """Thresholds from collision-free samples: ``base`` is ``margin`` times the largest ``|residual| -
        accel |qdd_ref|`` where the joint is not slow (at least ``floor`` Nm), ``stick`` the extra needed,
        with the same margin, where it is slow. ``accel`` (per joint, Nm s^2/rad) comes from the model's
        inertia uncertainty (see :func:`accel_band`).

        >>> res = np.array([[0.1] * 6, [2.0] * 6, [0.2] * 6])
        >>> slow = np.array([[False] * 6, [True] * 6, [False] * 6])
        >>> th = Thresholds.calibrate(res, np.zeros((3, 6)), slow, accel=np.zeros(6))
        >>> round(float(th.base[0]), 3), round(float(th.stick[0]), 3)
        (0.3, 2.7)
        """
        a = np.broadcast_to(np.asarray(accel, dtype=np.float64), (6,)).copy()
        ex = np.abs(residual) - a * np.abs(qdd_ref)
        base = np.empty(6)
        stick = np.empty(6)
        for j in range(6):
            fast = ~slow[:, j]
            base[j] = max(floor, margin * float(ex[fast, j].max())) if fast.any() else floor
            need = margin * float(ex[~fast, j].max()) if (~fast).any() else 0.0
            stick[j] = max(0.0, need - base[j])
        return Thresholds(base, a, stick, slow_speed, window)


def accel_band(arm: Arm, relative: float = 0.02, samples: int = 200, seed: int = 0) -> FloatArray:
    """The acceleration gain (Nm s^2/rad, per joint) for an inertia known to ``relative`` (0.02 = 2%): that
    fraction of the largest diagonal entry of D(q) over random configurations in the limits."""
    rng = np.random.default_rng(seed)
    lo, hi = arm.joint_limits
    Dmax = np.zeros(6)
    for q in rng.uniform(lo, hi, (samples, 6)):
        Dmax = np.maximum(Dmax, np.diag(arm.mass_matrix(q)))
    return np.asarray(relative * Dmax, dtype=np.float64)


@dataclass(frozen=True)
class Detection:
    """A detected collision: time (s), the joints over their thresholds, and the residual and thresholds then."""

    t: float
    joints: tuple[int, ...]
    residual: FloatArray
    threshold: FloatArray


class CollisionDetector:
    """Compares the unexplained residual with the thresholds every tick; latches the first detection."""

    def __init__(self, thresholds: Thresholds) -> None:
        self.thresholds = thresholds
        self.detection: Detection | None = None
        self.threshold = np.zeros(6)  # Nm: the thresholds of the latest check

    def reset(self) -> None:
        """Re-arm."""
        self.detection = None

    def check(self, t: float, residual: FloatArray, qdd_ref: FloatArray, slow: BoolArray) -> bool:
        """True from the first tick where any joint's residual exceeds its threshold (latched)."""
        th = self.thresholds.at(qdd_ref, slow)
        self.threshold = th
        if self.detection is None:
            over = np.abs(residual) > th
            if over.any():
                self.detection = Detection(t, tuple(int(j) for j in np.nonzero(over)[0]), residual.copy(), th)
        return self.detection is not None


ReferenceInfo = Callable[[float], tuple[FloatArray, BoolArray]]


class CollisionMonitor(Controller):
    """Runs ``inner`` while watching for collisions; reacts when one is detected.

    Each tick: the drivers' measured torque for the last command (``measure``), the observer's residual, the
    wrist sensor's share (its joint torques, filtered like the residual), the thresholds for the reference's
    acceleration and slowness (``reference(t) -> (qdd_ref, slow)``), and then either ``inner``'s command or the
    reaction. Reads encoders, currents, the wrist sensor and time only.

    Diagnostics per tick (6,) Nm each: the observer's ``residual``, the wrist sensor's filtered ``sensor_torque``,
    the ``unexplained`` residual (their difference) and the ``threshold`` it was compared with.
    """

    def __init__(
        self,
        arm: Arm,
        inner: Controller,
        observer: MomentumObserver,
        detector: CollisionDetector,
        measure: Callable[[FloatArray], FloatArray],
        reference: ReferenceInfo,
        *,
        reaction: str = "stop",
        sensor: bool = True,
        stop_bandwidth: float = 30.0,
        float_damping: ArrayLike = (20.0, 20.0, 5.0, 5.0, 2.0, 2.0),
        rearm: float | None = None,
    ) -> None:
        if reaction not in REACTIONS:
            raise ValueError(f"reaction must be one of {', '.join(REACTIONS)}, got {reaction!r}")
        self.arm = arm
        self.inner = inner
        self.observer = observer
        self.detector = detector
        self.measure = measure
        self.reference = reference
        self.reaction = reaction
        self.sensor = sensor
        self.model = arm.dynamics.model
        self.data = self.model.createData()
        self._fs = self.model.getFrameId("ft_sensor")
        self.comp = ToolCompensation(arm)
        self.filter = FirstOrder(observer.gain, observer.dt)
        self._w2 = stop_bandwidth**2
        self._2w = 2.0 * stop_bandwidth
        self._damp = np.broadcast_to(np.asarray(float_damping, dtype=np.float64), (6,)).copy()
        self._fc = np.array([j.coulomb for j in arm.description.joints]) * 0.8
        self._fv = np.array([j.viscous for j in arm.description.joints]) * 0.8
        self.tau_max = arm.description.torque_limits
        self.rearm = rearm
        self._last: FloatArray | None = None
        self._hold: FloatArray | None = None
        self._tripped_at: float | None = None
        self.detections: list[Detection] = []
        self.diagnostics = diagnostics(residual=6, sensor_torque=6, unexplained=6, threshold=6)
        self.reacting = False

    def reset(self) -> None:
        self.inner.reset()
        self.observer.reset()
        self.filter.reset()
        self.detector.reset()
        self._last = None
        self._hold = None
        self._tripped_at = None
        self.detections = []
        self.reacting = False

    def update(self, state: State) -> Command:
        m, d = self.model, self.data
        q, qd = state.q, state.qd
        g = pin.computeGeneralizedGravity(m, d, q)
        tau_meas = self.measure(g if self._last is None else self._last)
        r = self.observer.update(q, qd, tau_meas)
        if self.sensor:
            J = pin.computeFrameJacobian(m, d, q, self._fs, pin.LOCAL_WORLD_ALIGNED)
            F = self.comp.external_frame0(state.wrench, d.oMf[self._fs].rotation)
            s = self.filter.update(J.T @ F)
        else:
            s = np.zeros(6)
        unexplained = r - s
        qdd_ref, slow = self.reference(state.t)
        was = self.detector.detection
        hit = self.detector.check(state.t, unexplained, qdd_ref, slow)
        d = self.diagnostics
        d["residual"], d["sensor_torque"], d["unexplained"], d["threshold"] = r, s, unexplained, self.detector.threshold
        if hit and was is None and self.detector.detection is not None:
            self.detections.append(self.detector.detection)
            self._tripped_at = state.t
            if self.reaction != "none":
                self.reacting = True
                self._hold = q.copy()
        if (
            hit
            and self.reaction == "none"
            and self.rearm is not None
            and self._tripped_at is not None
            and state.t - self._tripped_at >= self.rearm
            and not (np.abs(unexplained) > self.detector.threshold).any()
        ):
            self.detector.reset()
        if self.reacting:
            tau = self._react(q, qd, g)
        else:
            cmd = self.inner.update(state)
            if cmd.mode is not Mode.TORQUE:
                raise ValueError("the collision monitor needs a torque-mode inner controller")
            tau = cmd.value
        self._last = tau.copy()  # (an inner controller's command array is its own, overwritten next tick)
        return Command(Mode.TORQUE, tau)

    def _react(self, q: FloatArray, qd: FloatArray, g: FloatArray) -> FloatArray:
        if self.reaction == "stop":
            assert self._hold is not None
            D = pin.crba(self.model, self.data, q)
            tau = D @ (self._w2 * (self._hold - q) - self._2w * qd) + g
        else:  # compliant: float, yielding to the obstacle
            tau = g + self._fc * np.tanh(qd * 500.0) + self._fv * qd - self._damp * qd
        return np.asarray(np.clip(tau, -self.tau_max, self.tau_max), dtype=np.float64)
