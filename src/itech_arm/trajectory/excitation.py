"""Excitation trajectories for dynamic identification: finite Fourier series within the joint limits.

Each joint follows a periodic sum of ``L`` harmonics of the base frequency ``omega`` (rad/s)::

    q_i(t)   = c_i + sum_l [ a_il / (l omega) sin(l omega t) - b_il / (l omega) cos(l omega t) ]
    qd_i(t)  = sum_l [ a_il cos(l omega t) + b_il sin(l omega t) ]
    qdd_i(t) = sum_l l omega [ -a_il sin(l omega t) + b_il cos(l omega t) ]

(Swevers et al.'s parametrisation). The trajectory starts at rest with zero acceleration,
``sum_l a_il = 0`` and ``sum_l l b_il = 0``, which :meth:`FourierTrajectory.from_free` builds in by solving
for the first harmonic. Periodicity lets the data of several periods be averaged, and the trajectory is smooth,
so the accelerations estimated from the encoders are clean.

:func:`fit_to_limits` scales each joint's coefficients so that position, velocity and acceleration stay within
the limits (with margins), checked on a dense time grid. The choice of coefficients that makes the regressor
well conditioned is :func:`itech_arm.dynamics.identification.optimise_excitation` (it needs the model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FourierTrajectory:
    """A finite Fourier series per joint: base frequency ``omega`` (rad/s), centres ``c`` (6,) rad and
    coefficients ``a``, ``b`` (6, L) rad/s.

    >>> tr = FourierTrajectory.from_free(0.5, np.zeros(6), np.ones((6, 2)), np.ones((6, 2)))
    >>> q, qd, qdd = tr.evaluate(np.array([0.0]))
    >>> bool(np.allclose(qd, 0.0) and np.allclose(qdd, 0.0))  # starts at rest
    True
    >>> round(tr.period, 4)
    12.5664
    """

    omega: float
    c: FloatArray
    a: FloatArray
    b: FloatArray

    def __post_init__(self) -> None:
        if not (math.isfinite(self.omega) and self.omega > 0):
            raise ValueError(f"base frequency must be a positive number of rad/s, got {self.omega}")
        if self.c.shape != (6,) or self.a.ndim != 2 or self.a.shape[0] != 6 or self.a.shape != self.b.shape:
            raise ValueError("a Fourier trajectory needs c (6,) and a, b of the same shape (6, L)")
        if not (np.isfinite(self.c).all() and np.isfinite(self.a).all() and np.isfinite(self.b).all()):
            raise ValueError("Fourier coefficients must be finite")

    @staticmethod
    def from_free(omega: float, c: ArrayLike, a_free: ArrayLike, b_free: ArrayLike) -> FourierTrajectory:
        """Build from the free coefficients of harmonics 2..L+1 (6, L): the first harmonic is solved for so
        that the trajectory starts at rest with zero acceleration."""
        af = np.asarray(a_free, dtype=np.float64).reshape(6, -1)
        bf = np.asarray(b_free, dtype=np.float64).reshape(6, -1)
        L = af.shape[1] + 1
        ls = np.arange(2, L + 1)
        a = np.hstack([-af.sum(axis=1, keepdims=True), af])
        b = np.hstack([-(bf * ls).sum(axis=1, keepdims=True), bf])
        return FourierTrajectory(float(omega), np.asarray(c, dtype=np.float64).copy(), a, b)

    @property
    def harmonics(self) -> int:
        """Number of harmonics L."""
        return int(self.a.shape[1])

    @property
    def period(self) -> float:
        """The period ``2 pi / omega`` (s)."""
        return 2.0 * math.pi / self.omega

    def evaluate(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Position, velocity and acceleration at times ``t`` (N,): three (N, 6) arrays."""
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
        ls = np.arange(1, self.harmonics + 1, dtype=np.float64)
        w = self.omega * ls  # (L,)
        ph = tt[:, None] * w[None, :]  # (N, L)
        s, c = np.sin(ph), np.cos(ph)
        q = self.c + s @ (self.a / w).T - c @ (self.b / w).T
        qd = c @ self.a.T + s @ self.b.T
        qdd = -s @ (self.a * w).T + c @ (self.b * w).T
        return q, qd, qdd

    def scaled(self, k: ArrayLike) -> FourierTrajectory:
        """Each joint's coefficients times ``k`` (6,), about the same centres."""
        kk = np.broadcast_to(np.asarray(k, dtype=np.float64), (6,))[:, None]
        return FourierTrajectory(self.omega, self.c.copy(), self.a * kk, self.b * kk)

    def start(self) -> FloatArray:
        """The configuration at t = 0 (rad)."""
        return np.asarray(self.evaluate(np.array([0.0]))[0][0], dtype=np.float64)

    def to_dict(self) -> dict[str, object]:
        """Plain values, for run records."""
        return {"omega": self.omega, "c": self.c.tolist(), "a": self.a.tolist(), "b": self.b.tolist()}

    @staticmethod
    def from_dict(d: dict[str, object]) -> FourierTrajectory:
        """The inverse of :meth:`to_dict`."""
        return FourierTrajectory(
            float(d["omega"]),  # type: ignore[arg-type]
            np.asarray(d["c"], dtype=np.float64),
            np.asarray(d["a"], dtype=np.float64),
            np.asarray(d["b"], dtype=np.float64),
        )


@dataclass(frozen=True)
class Limits:
    """Joint limits for an excitation: position box (rad), velocity and acceleration bounds (rad/s, rad/s^2)."""

    lower: FloatArray
    upper: FloatArray
    velocity: FloatArray
    acceleration: FloatArray

    @staticmethod
    def of(
        lower: ArrayLike,
        upper: ArrayLike,
        velocity: ArrayLike,
        acceleration: ArrayLike,
        *,
        margin: float = 0.15,
        speed: float = 0.8,
    ) -> Limits:
        """The arm's limits shrunk by ``margin`` rad at each end and with ``speed`` times the velocity and
        acceleration limits."""
        lo, hi = np.asarray(lower, dtype=np.float64) + margin, np.asarray(upper, dtype=np.float64) - margin
        if not (lo < hi).all():
            raise ValueError(f"a margin of {margin} rad leaves no room inside the joint limits")
        return Limits(
            lo,
            hi,
            speed * np.asarray(velocity, dtype=np.float64),
            speed * np.asarray(acceleration, dtype=np.float64),
        )


def fit_to_limits(
    tr: FourierTrajectory, limits: Limits, samples: int = 2000, safety: float = 0.995
) -> FourierTrajectory:
    """Scale each joint's coefficients (up or down) until its motion just fits the limits, checked on
    ``samples`` points per period: ``|q - c|`` within the box around the centre, ``|qd|`` and ``|qdd|`` within
    their bounds, with ``safety`` (< 1) for the peaks between samples. A centre outside the box is moved to the
    box's middle.

    >>> lim = Limits.of(-np.ones(6), np.ones(6), np.ones(6), np.full(6, 4.0), margin=0.1, speed=1.0)
    >>> tr = fit_to_limits(FourierTrajectory.from_free(1.0, np.zeros(6), np.ones((6, 3)), np.ones((6, 3))), lim)
    >>> q, qd, qdd = tr.evaluate(np.linspace(0, tr.period, 4000))
    >>> bool((np.abs(q) <= 0.9 + 1e-9).all() and (np.abs(qd) <= 1 + 1e-9).all() and (np.abs(qdd) <= 4 + 1e-9).all())
    True
    """
    c = np.where((tr.c > limits.lower) & (tr.c < limits.upper), tr.c, (limits.lower + limits.upper) / 2)
    base = FourierTrajectory(tr.omega, c, tr.a, tr.b)
    t = np.linspace(0.0, base.period, samples, endpoint=False)
    q, qd, qdd = base.evaluate(t)
    dq = q - c
    up = np.where(dq.max(axis=0) > 0, (limits.upper - c) / np.maximum(dq.max(axis=0), 1e-12), np.inf)
    dn = np.where(dq.min(axis=0) < 0, (c - limits.lower) / np.maximum(-dq.min(axis=0), 1e-12), np.inf)
    kv = limits.velocity / np.maximum(np.abs(qd).max(axis=0), 1e-12)
    ka = limits.acceleration / np.maximum(np.abs(qdd).max(axis=0), 1e-12)
    k = np.minimum.reduce([up, dn, kv, ka])
    k = np.where(np.isfinite(k), k, 0.0)
    return base.scaled(k * safety)
