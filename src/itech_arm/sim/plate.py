"""Prescribed motions of the writing plate along its normal: still, a sinusoid, a ramp, or a user function.

Each motion gives the plate's displacement ``y(t)`` (m) and rate ``yd(t)`` (m/s) along the normal. The paper
moves the plate sinusoidally with 30 mm amplitude at 2 rad/s (Section 5.1.3). A motion's name (the command
line's ``still``, ``sine``) becomes a motion in :func:`motion_from_name` only, and a recorded run's plate is
rebuilt by :func:`plate_from_parameters`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.sim.scene import PlateConfig

FloatArray = NDArray[np.float64]


class PlateMotion:
    """Base class: ``state(t) -> (y, yd)`` (m, m/s), the displacement along the plate normal."""

    def state(self, t: float) -> tuple[float, float]:
        """Displacement and rate at time ``t`` (s)."""
        raise NotImplementedError

    def states(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """:meth:`state` at many times at once (the simulator fills its physics steps ahead in blocks);
        motions with a closed form override it with array arithmetic."""
        yy = np.array([self.state(float(x)) for x in np.ravel(t)], dtype=np.float64).reshape(-1, 2)
        return yy[:, 0].reshape(np.shape(t)), yy[:, 1].reshape(np.shape(t))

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

    def states(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.zeros(np.shape(t)), np.zeros(np.shape(t))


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

    def states(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """:meth:`state` over an array of times.

        >>> m = Sine(stop=1.0)
        >>> tt = np.array([-1.0, 0.3, 0.9, 1.5])
        >>> y, yd = m.states(tt)
        >>> bool(np.allclose(np.c_[y, yd], [m.state(float(x)) for x in tt], rtol=0, atol=1e-15))
        True
        """
        t = np.asarray(t, dtype=np.float64)
        a, w = self.amplitude, self.omega
        te = t if self.stop is None else np.minimum(t, self.stop)
        s = w * (te - self.start) + self.phase
        y = a * (np.sin(s) - math.sin(self.phase))
        yd = a * w * np.cos(s)
        if self.stop is not None:
            yd = np.where(t < self.stop, yd, 0.0)
        before = t <= self.start
        return np.where(before, 0.0, y), np.where(before, 0.0, yd)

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

    def states(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        t = np.asarray(t, dtype=np.float64)
        moving = (t > self.start) & (t < self.start + self.duration)
        held = self.rate * self.duration if math.isfinite(self.duration) else 0.0  # (never reached when endless)
        y = np.where(t <= self.start, 0.0, np.where(moving, self.rate * (t - self.start), held))
        return y, np.where(moving, self.rate, 0.0)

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


MOTIONS = ("still", "sine", "ramp")


def motion_from_name(name: str, **parameters: float | None) -> PlateMotion:
    """The one place a plate motion's name becomes a motion: ``still`` | ``sine`` | ``ramp`` with the keyword
    parameters of :class:`Sine` or :class:`Ramp`. A sine's amplitude must be 0-100 mm and its frequency
    0-20 rad/s (the plate's travel and the spring's bandwidth).

    >>> motion_from_name("sine", amplitude=0.02).describe()["amplitude"]
    0.02
    >>> motion_from_name("wobble")
    Traceback (most recent call last):
    ...
    ValueError: unknown plate motion 'wobble'; choose still, sine or ramp
    """
    if name == "still":
        return Still()
    if name == "sine":
        sine = Sine(**parameters)  # type: ignore[arg-type]
        if not (math.isfinite(sine.amplitude) and 0.0 <= sine.amplitude <= 0.1):
            raise ValueError(f"plate sine amplitude must be 0-100 mm, got {sine.amplitude * 1e3:g} mm")
        if not (math.isfinite(sine.omega) and 0.0 < sine.omega <= 20.0):
            raise ValueError(f"plate sine frequency must be within 0-20 rad/s, got {sine.omega:g} rad/s")
        return sine
    if name == "ramp":
        return Ramp(**parameters)  # type: ignore[arg-type]
    raise ValueError(f"unknown plate motion {name!r}; choose {', '.join(MOTIONS[:-1])} or {MOTIONS[-1]}")


def plate_from_parameters(params: Mapping[str, Any]) -> PlateConfig:
    """The plate a run was made with, from its recorded parameters (``params["plate"]``, as a recording's
    ``parameters`` hold it); the defaults of :class:`~itech_arm.sim.scene.PlateConfig` for what is missing.

    >>> plate_from_parameters({"plate": {"stiffness": 2000.0}}).stiffness
    2000.0
    """
    p = params.get("plate", {})
    base = PlateConfig()
    return PlateConfig(
        center=tuple(p.get("center", base.center)),
        tilt=tuple(p.get("tilt", base.tilt)),
        half_size=tuple(p.get("half_size", base.half_size)),
        thickness=float(p.get("thickness", base.thickness)),
        stiffness=float(p.get("stiffness", base.stiffness)),
        damping=float(p.get("damping", base.damping)),
        surface_mass=float(p.get("surface_mass", base.surface_mass)),
        contact_timeconst=float(p.get("contact_timeconst", base.contact_timeconst)),
    )
