"""Joint-space point-to-point profiles (Section 4): cubic (Eq. 26), trapezoidal velocity and quintic, with all
joints synchronised so that they finish together, and multi-waypoint paths made of such segments.

Units: rad, rad/s, rad/s^2, s. A profile is a function of time returning ``(q, qd, qdd)``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    FloatArray = NDArray[np.float64]

Profile = Literal["cubic", "trapezoid", "quintic"]
PROFILES: tuple[Profile, ...] = ("cubic", "trapezoid", "quintic")


def cubic(theta0: ArrayLike, thetaf: ArrayLike, tf: float, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eq. 26, the rest-to-rest cubic the Keler drivers run:
    ``theta(t) = theta0 + 3 (thetaf - theta0) t^2 / tf^2 - 2 (thetaf - theta0) t^3 / tf^3``, ``0 <= t <= tf``.

    Returns position, velocity and acceleration, each of shape ``t.shape + theta0.shape``; ``t`` is clamped to
    ``[0, tf]`` so the profile holds its end points outside it.

    >>> q, qd, qdd = cubic(0.0, 1.0, 2.0, [0.0, 1.0, 2.0])
    >>> q.tolist(), qd.tolist()  # half way at tf/2, peak speed 1.5 delta / tf there
    ([0.0, 0.5, 1.0], [0.0, 0.75, 0.0])
    """
    th0, d, s, inside = _prep(theta0, thetaf, tf, t)
    q = th0 + d * (3.0 * s**2 - 2.0 * s**3)
    qd = d * (6.0 * s - 6.0 * s**2) / tf
    qdd = d * (6.0 - 12.0 * s) / tf**2 * inside
    return q, qd, qdd


def quintic(theta0: ArrayLike, thetaf: ArrayLike, tf: float, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Rest-to-rest quintic with zero end accelerations: ``theta0 + delta (10 s^3 - 15 s^4 + 6 s^5)``, s = t/tf.

    >>> q, qd, qdd = quintic(0.0, 1.0, 1.0, [0.0, 0.5, 1.0])
    >>> q.tolist(), qd.tolist(), qdd.tolist()
    ([0.0, 0.5, 1.0], [0.0, 1.875, 0.0], [0.0, 0.0, 0.0])
    """
    th0, d, s, _ = _prep(theta0, thetaf, tf, t)
    q = th0 + d * (10 * s**3 - 15 * s**4 + 6 * s**5)
    qd = d * (30 * s**2 - 60 * s**3 + 30 * s**4) / tf
    qdd = d * (60 * s - 180 * s**2 + 120 * s**3) / tf**2
    return q, qd, qdd


def trapezoid(
    theta0: ArrayLike, thetaf: ArrayLike, tf: float, t: ArrayLike, amax: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Trapezoidal velocity profile lasting exactly ``tf``: accelerate at ``amax``, cruise, decelerate.

    The cruise speed is the one that makes the move last ``tf`` under ``amax`` (per joint),
    ``v = (amax tf - sqrt(amax^2 tf^2 - 4 amax |delta|)) / 2``; ``tf`` must be at least
    ``2 sqrt(|delta| / amax)``. A joint whose cruise phase vanishes follows a triangular profile.

    >>> q, qd, qdd = trapezoid(0.0, 1.0, 2.0, [0.0, 1.0, 2.0], amax=2.0)
    >>> [round(x, 6) for x in q.tolist()], [round(x, 6) for x in qd.tolist()]
    ([0.0, 0.5, 1.0], [0.0, 0.585786, 0.0])
    """
    th0, d, s, inside = _prep(theta0, thetaf, tf, t)
    tt = s * tf
    a = np.broadcast_to(np.asarray(amax, dtype=np.float64), np.shape(d)).astype(np.float64)
    D = np.abs(d)
    disc = a * a * tf * tf - 4.0 * a * D
    if (disc < -1e-9 * np.maximum(a * a * tf * tf, 1e-300)).any():
        raise ValueError(f"trapezoid: duration {tf:.4f} s is shorter than the acceleration limit allows")
    v = (a * tf - np.sqrt(np.maximum(disc, 0.0))) / 2.0
    ta = np.where(a > 0, v / np.where(a > 0, a, 1.0), 0.0)  # time spent accelerating
    sign = np.sign(d)
    acc = tt < ta
    dec = tt > tf - ta
    td = tf - tt
    q = np.where(acc, 0.5 * a * tt**2, np.where(dec, D - 0.5 * a * td**2, 0.5 * a * ta**2 + v * (tt - ta)))
    qd = np.where(acc, a * tt, np.where(dec, a * td, v))
    qdd = np.where(acc, a, np.where(dec, -a, 0.0)) * inside
    return th0 + sign * q, sign * qd, sign * qdd


def min_duration(delta: ArrayLike, vmax: ArrayLike, amax: ArrayLike, profile: Profile) -> float:
    """The shortest duration for which every joint stays within ``vmax`` and ``amax`` (the slowest joint sets it).

    cubic (from Eq. 26): peak |qd| = 1.5 |delta| / tf and peak |qdd| = 6 |delta| / tf^2;
    quintic: 1.875 |delta| / tf and 5.7735 |delta| / tf^2; trapezoid: |delta| / vmax + vmax / amax, or
    2 sqrt(|delta| / amax) when the move is too short to reach vmax.

    >>> round(min_duration([1.0, 0.5], [1.0, 1.0], [10.0, 10.0], "cubic"), 4)
    1.5
    """
    D = np.abs(np.asarray(delta, dtype=np.float64))
    v = np.broadcast_to(np.asarray(vmax, dtype=np.float64), D.shape)
    a = np.broadcast_to(np.asarray(amax, dtype=np.float64), D.shape)
    if (v <= 0).any() or (a <= 0).any():
        raise ValueError("vmax and amax must be positive")
    if profile == "cubic":
        t = np.maximum(1.5 * D / v, np.sqrt(6.0 * D / a))
    elif profile == "quintic":
        t = np.maximum(1.875 * D / v, np.sqrt(10.0 / math.sqrt(3.0) * D / a))
    elif profile == "trapezoid":
        t = np.where(v * v / a <= D, D / v + v / a, 2.0 * np.sqrt(D / a))
    else:
        raise ValueError(f"unknown profile {profile!r}; choose one of {', '.join(PROFILES)}")
    return float(t.max()) if t.size else 0.0


@dataclass(frozen=True)
class Trajectory:
    """A sampled joint trajectory: times ``t (N,)`` (s), ``q, qd, qdd (N, 6)``."""

    t: FloatArray
    q: FloatArray
    qd: FloatArray
    qdd: FloatArray

    @property
    def duration(self) -> float:
        """Last sample time minus first (s)."""
        return float(self.t[-1] - self.t[0]) if self.t.size else 0.0

    def __len__(self) -> int:
        return int(self.t.size)


@dataclass(frozen=True)
class Segment:
    """One synchronised rest-to-rest move from ``q0`` to ``qf`` lasting ``duration`` s."""

    q0: FloatArray
    qf: FloatArray
    duration: float
    profile: Profile
    amax: FloatArray

    def evaluate(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(q, qd, qdd)`` at times ``t`` measured from the start of the segment."""
        if self.duration <= 0.0:
            tt = np.asarray(t, dtype=np.float64)
            z = np.zeros(tt.shape + self.q0.shape)
            return z + self.q0, z.copy(), z.copy()
        if self.profile == "cubic":
            return cubic(self.q0, self.qf, self.duration, t)
        if self.profile == "quintic":
            return quintic(self.q0, self.qf, self.duration, t)
        return trapezoid(self.q0, self.qf, self.duration, t, self.amax)


@dataclass(frozen=True)
class JointPath:
    """Rest-to-rest segments through waypoints; every joint of a segment starts and ends together."""

    segments: tuple[Segment, ...]
    starts: FloatArray = field(repr=False)

    @property
    def duration(self) -> float:
        """Total duration (s)."""
        return float(self.starts[-1] + self.segments[-1].duration) if self.segments else 0.0

    def evaluate(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(q, qd, qdd)`` at times ``t`` (s from the start), shape ``t.shape + (6,)``."""
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
        n = len(self.segments)
        idx = np.clip(np.searchsorted(self.starts, tt, side="right") - 1, 0, n - 1)
        dof = self.segments[0].q0.shape[0]
        q, qd, qdd = (np.empty(tt.shape + (dof,)) for _ in range(3))
        for k, seg in enumerate(self.segments):
            m = idx == k
            if m.any():
                q[m], qd[m], qdd[m] = seg.evaluate(tt[m] - self.starts[k])
        shape = np.shape(t) + (dof,)
        return q.reshape(shape), qd.reshape(shape), qdd.reshape(shape)

    def sample(self, rate: float) -> Trajectory:
        """Samples at ``rate`` Hz from 0 to the end, both included."""
        if not rate > 0:
            raise ValueError(f"rate must be positive, got {rate}")
        n = int(math.floor(self.duration * rate + 1e-9)) + 1
        t = np.arange(n) / rate
        if t[-1] < self.duration - 1e-12:
            t = np.append(t, self.duration)
        q, qd, qdd = self.evaluate(t)
        return Trajectory(t, q, qd, qdd)


def plan(
    waypoints: Sequence[ArrayLike] | ArrayLike,
    *,
    profile: Profile = "cubic",
    vmax: ArrayLike,
    amax: ArrayLike,
    duration: float | Sequence[float] | None = None,
) -> JointPath:
    """Plan a synchronised joint-space path through ``waypoints`` (at least 2 configurations, rad).

    Each segment lasts the minimum time the slowest joint needs within ``vmax``/``amax`` (or the given
    ``duration``, per segment or for all; it must not be shorter than that minimum), and all joints of a
    segment start and stop together (Section 4.1). The arm comes to rest at each waypoint.

    >>> path = plan([[0.0] * 6, [0.5] * 6], vmax=[1.0] * 6, amax=[4.0] * 6)
    >>> round(path.duration, 4)
    0.866
    """
    W = np.asarray(waypoints, dtype=np.float64)
    if W.ndim != 2 or W.shape[0] < 2:
        raise ValueError(f"waypoints must be at least 2 configurations, got shape {W.shape}")
    if not np.isfinite(W).all():
        raise ValueError("waypoints contain NaN or infinite values")
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; choose one of {', '.join(PROFILES)}")
    v = np.broadcast_to(np.asarray(vmax, dtype=np.float64), W.shape[1:]).copy()
    a = np.broadcast_to(np.asarray(amax, dtype=np.float64), W.shape[1:]).copy()
    nseg = W.shape[0] - 1
    if duration is None:
        durs: list[float | None] = [None] * nseg
    elif isinstance(duration, int | float):
        durs = [float(duration)] * nseg
    else:
        durs = [float(x) for x in duration]
        if len(durs) != nseg:
            raise ValueError(f"need {nseg} segment durations, got {len(durs)}")
    segs: list[Segment] = []
    starts: list[float] = []
    t0 = 0.0
    for k in range(nseg):
        q0, qf = W[k], W[k + 1]
        tmin = min_duration(qf - q0, v, a, profile)
        dk = durs[k]
        if dk is None:
            dk = tmin
        elif dk < tmin * (1 - 1e-9):
            raise ValueError(f"segment {k + 1}: duration {dk:.4f} s is below the {tmin:.4f} s the joint limits allow")
        segs.append(Segment(q0.copy(), qf.copy(), dk, profile, a))
        starts.append(t0)
        t0 += dk
    return JointPath(tuple(segs), np.array(starts))


def _prep(
    theta0: ArrayLike, thetaf: ArrayLike, tf: float, t: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``(theta0, delta, s, inside)``: s = clip(t, 0, tf) / tf and inside = [0 <= t <= tf], shaped
    ``t.shape + (1,) * theta0.ndim`` to broadcast against the joints."""
    if not tf > 0 or not math.isfinite(tf):
        raise ValueError(f"tf must be a positive finite duration, got {tf}")
    th0 = np.asarray(theta0, dtype=np.float64)
    d = np.asarray(thetaf, dtype=np.float64) - th0
    tt = np.asarray(t, dtype=np.float64)
    shape = tt.shape + (1,) * th0.ndim
    s = (np.clip(tt, 0.0, tf) / tf).reshape(shape)
    inside = ((tt >= 0.0) & (tt <= tf)).astype(np.float64).reshape(shape)
    return th0, d, s, inside
