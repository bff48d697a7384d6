"""Prescribed motions of the writing plate along its normal: still, a sinusoid, a sum of sinusoids, a ramp, a
recorded motion replayed from a CSV file, or a user function.

Each motion gives the plate's displacement ``y(t)`` (m) and rate ``yd(t)`` (m/s) along the normal. The paper
moves the plate sinusoidally with 30 mm amplitude at 2 rad/s (Section 5.1.3). A motion's name (the command
line's ``still``, ``sine``, a CSV file) becomes a motion in :func:`motion_from_name` only, and a recorded run's plate is
rebuilt by :func:`plate_from_parameters`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.checks import Range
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


@dataclass(frozen=True)
class SumOfSines(PlateMotion):
    """``y = sum_i a_i (sin(w_i t + p_i) - sin(p_i))``: several sinusoids at once (a plate that is not one
    sinusoid), starting at rest position like :class:`Sine`.

    >>> m = SumOfSines(amplitudes=(0.02, 0.01), omegas=(1.0, 3.1))
    >>> y, yd = m.state(0.0); round(y, 6), round(yd, 6)  # at rest position, moving at 20 + 31 mm/s
    (0.0, 0.051)
    """

    amplitudes: tuple[float, ...] = (0.02, 0.01)
    omegas: tuple[float, ...] = (1.3, 3.1)
    phases: tuple[float, ...] = field(default=())

    def state(self, t: float) -> tuple[float, float]:
        y = yd = 0.0
        for i, (a, w) in enumerate(zip(self.amplitudes, self.omegas, strict=True)):
            p = self.phases[i] if i < len(self.phases) else 0.0
            y += a * (math.sin(w * t + p) - math.sin(p))
            yd += a * w * math.cos(w * t + p)
        return y, yd

    def describe(self) -> dict[str, object]:
        return {
            "kind": "sum_of_sines",
            "amplitudes": list(self.amplitudes),
            "omegas": list(self.omegas),
            "phases": list(self.phases),
        }


class Recorded(PlateMotion):
    """A recorded motion replayed: samples ``t`` (s, increasing) and ``y`` (m, the displacement along the normal,
    the quantity of the timeseries' ``plate_y``), linearly interpolated and held at the ends; the rate is the
    slope of the segment.

    >>> m = Recorded([0.0, 1.0, 2.0], [0.0, 0.01, 0.0])
    >>> m.state(0.5), m.state(1.5), m.state(5.0)
    ((0.005, 0.01), (0.005, -0.01), (0.0, 0.0))
    """

    def __init__(
        self, t: NDArray[np.float64] | list[float], y: NDArray[np.float64] | list[float], source: str = ""
    ) -> None:
        T = np.asarray(t, dtype=np.float64)
        Y = np.asarray(y, dtype=np.float64)
        if T.ndim != 1 or T.shape != Y.shape or len(T) < 2:
            raise ValueError("a recorded plate motion needs at least two samples of t and y")
        if not (np.isfinite(T).all() and np.isfinite(Y).all()):
            raise ValueError("a recorded plate motion must not contain NaN or infinite values")
        if not (np.diff(T) > 0).all():
            raise ValueError("a recorded plate motion's times must increase strictly")
        if np.abs(Y).max() > 0.2:
            raise ValueError(f"a recorded plate motion moves {np.abs(Y).max() * 1e3:.0f} mm: more than 200 mm")
        self.t = T
        self.y = Y
        self.source = source
        self._slope = np.diff(Y) / np.diff(T)

    @staticmethod
    def from_csv(path: str | Path) -> Recorded:
        """Read a CSV with a header naming columns ``t`` (s) and ``y`` (m); other columns are ignored."""
        p = Path(path)
        try:
            lines = p.read_text().splitlines()
        except OSError as e:
            raise ValueError(f"{p}: cannot read the plate motion ({e.strerror})") from None
        if not lines:
            raise ValueError(f"{p}: empty file")
        header = [h.strip() for h in lines[0].split(",")]
        if "t" not in header or "y" not in header:
            raise ValueError(f"{p}: needs a header with columns t (s) and y (m), got {', '.join(header)}")
        it, iy = header.index("t"), header.index("y")
        T: list[float] = []
        Y: list[float] = []
        for i, line in enumerate(lines[1:], start=2):
            if not line.strip():
                continue
            cells = line.split(",")
            try:
                T.append(float(cells[it]))
                Y.append(float(cells[iy]))
            except (ValueError, IndexError):
                raise ValueError(f"{p}: line {i}: t and y must be numbers") from None
        try:
            return Recorded(np.array(T), np.array(Y), source=str(p))
        except ValueError as e:
            raise ValueError(f"{p}: {e}") from None

    def state(self, t: float) -> tuple[float, float]:
        T = self.t
        if t <= T[0]:
            return float(self.y[0]), 0.0
        if t >= T[-1]:
            return float(self.y[-1]), 0.0
        i = int(np.searchsorted(T, t, side="right")) - 1
        v = float(self._slope[i])
        return float(self.y[i] + v * (t - T[i])), v

    def describe(self) -> dict[str, object]:
        return {
            "kind": "recorded",
            "source": self.source,
            "samples": len(self.t),
            "duration": float(self.t[-1] - self.t[0]),
            "peak_speed": float(np.abs(self._slope).max()),
        }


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


MOTIONS = ("still", "sine", "sines", "ramp")
SINE_AMPLITUDE = Range(0.0, 0.1, "m")  # the plate's travel
SINE_FREQUENCY = Range(0.0, 20.0, "rad/s", lo_open=True)  # within the spring's bandwidth
SINE_PHASE = Range(unit="rad")  # any finite phase


def motion_from_name(name: str, **parameters: float | None) -> PlateMotion:
    """The one place a plate motion's name becomes a motion: ``still`` | ``sine`` | ``sines`` | ``ramp`` with
    keyword parameters, or the path of a CSV file (a recorded motion, :meth:`Recorded.from_csv`).

    ``sine`` takes :class:`Sine`'s ``amplitude`` (m), ``omega`` (rad/s), ``phase`` (rad), ``start`` and ``stop``
    (s: still before and after); ``sines`` is two sinusoids, ``amplitude`` at ``omega`` and half of it at 2.3 times
    the frequency (a smooth motion that is not one sinusoid); ``ramp`` takes :class:`Ramp`'s fields. A sine's
    amplitude must be 0-0.1 m and its frequency 0-20 rad/s (the plate's travel and the spring's bandwidth:
    :data:`SINE_AMPLITUDE`, :data:`SINE_FREQUENCY`). A parameter the motion does not take is an error (it used to
    be dropped: the impedance circle's plate never stopped).

    >>> motion_from_name("sine", amplitude=0.02).describe()["amplitude"]
    0.02
    >>> motion_from_name("sine", start=4.0, stop=12.0).state(2.0)  # still before it starts
    (0.0, 0.0)
    >>> motion_from_name("wobble")
    Traceback (most recent call last):
    ...
    ValueError: unknown plate motion 'wobble'; choose still, sine, sines, ramp or a .csv file
    >>> motion_from_name("sines", stop=3.0)
    Traceback (most recent call last):
    ...
    ValueError: the plate motion 'sines' takes amplitude, omega, phase; got stop
    """
    given = {k: v for k, v in parameters.items() if v is not None}
    takes = {
        "still": (),
        "sine": ("amplitude", "omega", "phase", "start", "stop"),
        "sines": ("amplitude", "omega", "phase"),
    }
    if name in takes:
        extra = sorted(set(given) - set(takes[name]))
        if extra:
            raise ValueError(
                f"the plate motion {name!r} takes {', '.join(takes[name]) or 'no parameters'}; got {', '.join(extra)}"
            )
    if name == "still":
        return Still()
    if name in ("sine", "sines"):
        amplitude = SINE_AMPLITUDE.check(float(given.get("amplitude", 0.030)), "the plate's sine amplitude")
        omega = SINE_FREQUENCY.check(float(given.get("omega", 2.0)), "the plate's sine frequency")
        phase = SINE_PHASE.check(float(given.get("phase", 0.0)), "the plate's sine phase")
        if name == "sine":
            start = float(given.get("start", 0.0))
            stop = given.get("stop")
            if not (math.isfinite(start) and start >= 0.0 and (stop is None or float(stop) > start)):
                raise ValueError(
                    f"the plate's sine must start at 0 s or later and stop after it starts, got {start}, {stop}"
                )
            return Sine(
                amplitude=amplitude, omega=omega, phase=phase, start=start, stop=None if stop is None else float(stop)
            )
        return SumOfSines(amplitudes=(amplitude, amplitude / 2), omegas=(omega, 2.3 * omega), phases=(phase, 0.0))
    if name == "ramp":
        return Ramp(**given)
    if name.lower().endswith(".csv"):
        return Recorded.from_csv(name)
    raise ValueError(f"unknown plate motion {name!r}; choose {', '.join(MOTIONS)} or a .csv file")


def plate_from_parameters(params: Mapping[str, Any]) -> PlateConfig:
    """The plate a run was made with, from its recorded parameters (``params["plate"]``, as a recording's
    ``parameters`` hold it); the defaults of :class:`~itech_arm.sim.scene.PlateConfig` for what is missing.

    >>> plate_from_parameters({"plate": {"stiffness": 2000.0}}).stiffness
    2000.0
    """
    p = params.get("plate", {})
    given: dict[str, Any] = {}
    for f in fields(PlateConfig):
        if f.name in p:
            v = p[f.name]
            given[f.name] = tuple(v) if isinstance(v, (list, tuple)) else float(v)
    return PlateConfig(**given)
