"""Prescribed motions of the writing plate along its normal: still, a sinusoid, a ramp, or a user function.

Each motion gives the plate's displacement ``y(t)`` (m) and rate ``yd(t)`` (m/s) along the normal. The paper
moves the plate sinusoidally with 30 mm amplitude at 2 rad/s (Section 5.1.3).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass


class PlateMotion:
    """Base class: ``state(t) -> (y, yd)`` (m, m/s), the displacement along the plate normal."""

    def state(self, t: float) -> tuple[float, float]:
        """Displacement and rate at time ``t`` (s)."""
        raise NotImplementedError

    def describe(self) -> dict[str, object]:
        """Parameters, for run records."""
        return {"kind": type(self).__name__.lower()}


@dataclass(frozen=True)
class Still(PlateMotion):
    """The plate does not move.

    >>> Still().state(3.0)
    (0.0, 0.0)
    """

    def state(self, t: float) -> tuple[float, float]:
        return 0.0, 0.0


@dataclass(frozen=True)
class Sine(PlateMotion):
    """``y = amplitude sin(omega (t - start) + phase) - amplitude sin(phase)`` between ``start`` and ``stop``
    (s; ``stop`` None runs for ever), held still before and after. Defaults: the paper's 30 mm at 2 rad/s.

    >>> m = Sine()
    >>> round(m.state(math.pi / 4)[0], 6)
    0.03
    """

    amplitude: float = 0.030
    omega: float = 2.0
    phase: float = 0.0
    start: float = 0.0
    stop: float | None = None

    def state(self, t: float) -> tuple[float, float]:
        a, w = self.amplitude, self.omega
        if t <= self.start:
            return 0.0, 0.0
        te = t if self.stop is None else min(t, self.stop)
        s = w * (te - self.start) + self.phase
        y = a * (math.sin(s) - math.sin(self.phase))
        yd = a * w * math.cos(s) if (self.stop is None or t < self.stop) else 0.0
        return y, yd

    def describe(self) -> dict[str, object]:
        return {
            "kind": "sine",
            "amplitude": self.amplitude,
            "omega": self.omega,
            "phase": self.phase,
            "start": self.start,
            "stop": self.stop,
        }


@dataclass(frozen=True)
class Ramp(PlateMotion):
    """Constant rate ``rate`` (m/s) from ``start`` for ``duration`` s, then held.

    >>> Ramp(rate=0.01, start=1.0, duration=2.0).state(2.0)
    (0.01, 0.01)
    """

    rate: float = 0.01
    start: float = 0.0
    duration: float = math.inf

    def state(self, t: float) -> tuple[float, float]:
        if t <= self.start:
            return 0.0, 0.0
        if t >= self.start + self.duration:
            return self.rate * self.duration, 0.0
        return self.rate * (t - self.start), self.rate

    def describe(self) -> dict[str, object]:
        return {"kind": "ramp", "rate": self.rate, "start": self.start, "duration": self.duration}


class Custom(PlateMotion):
    """A user function ``f(t) -> y`` (m); the rate is a central difference of ``f`` unless ``rate`` is given."""

    def __init__(self, f: Callable[[float], float], rate: Callable[[float], float] | None = None) -> None:
        self.f = f
        self.rate = rate

    def state(self, t: float) -> tuple[float, float]:
        y = float(self.f(t))
        if self.rate is not None:
            return y, float(self.rate(t))
        h = 1e-5
        return y, (float(self.f(t + h)) - float(self.f(t - h))) / (2 * h)


def motion_from_name(name: str, **kw: float) -> PlateMotion:
    """``still`` | ``sine`` | ``ramp`` with keyword parameters (for the command line)."""
    if name == "still":
        return Still()
    if name == "sine":
        return Sine(**kw)
    if name == "ramp":
        return Ramp(**kw)
    raise ValueError(f"unknown plate motion {name!r}; choose still, sine or ramp")
