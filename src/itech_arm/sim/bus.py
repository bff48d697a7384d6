"""What the bus and the sensor stream do to a control loop: a slower control rate, delayed readings, delayed
commands and jitter, as a :class:`~itech_arm.robot.Robot` wrapped around any other.

The real arm reads its encoders and writes its commands over one RS485 line (a full cycle of six FC23
transactions occupies a 1 Mbaud line for about 3.2 ms: about 250 cycles/s), and its wrist sensor streams over
UDP: neither is instantaneous. :class:`Bus` models that around an inner robot stepping at a finer period (the
simulator at its physics step, or anything else that implements the interface):

* the control period is ``1 / rate`` (a whole number of the inner robot's periods);
* each control cycle, the F/T reading is ``ft_delay`` old, the encoder reading ``encoder_delay`` old, and the
  command written reaches the drives ``command_delay`` later, each delay drawn anew per cycle within
  ``jitter`` more (uniformly); commands are delivered in the order they were sent;
* delays round up to the inner robot's period (a reading is the newest inner sample at least that old; a command
  takes effect at the first inner tick at least that late): the model never errs on the fast side.

The inner robot's time, encoders and sensor are all it uses; it does not look at simulator truth. For
evaluation, :meth:`contact_force` forwards the inner simulator's true contact force, as the largest value seen
during the last control period (so that a peak between two control ticks is still counted).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from itech_arm.robot import Command, Robot, State

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class BusTiming:
    """Control rate (Hz) and the delays (s) of the sensor stream, the encoders and the commands, with the jitter
    (s) each cycle's delays may add; ``seed`` makes the jitter reproducible.

    >>> BusTiming(rate=250.0, ft_delay=0.002, command_delay=0.002, jitter=0.001).describe()
    'control 250 Hz, F/T 2.0 ms, command 2.0 ms, encoders 0.0 ms, jitter 1.0 ms'
    """

    rate: float = 1000.0
    ft_delay: float = 0.0
    command_delay: float = 0.0
    jitter: float = 0.0
    encoder_delay: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"the control rate must be a positive number of Hz, got {self.rate}")
        for name in ("ft_delay", "command_delay", "jitter", "encoder_delay"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 0.5):
                raise ValueError(f"{name.replace('_', ' ')} must be 0-500 ms, got {v * 1e3:g} ms")

    @property
    def ideal(self) -> bool:
        """True if there is nothing to model at a control rate of 1 kHz (no delay, no jitter)."""
        return self.rate == 1000.0 and not (self.ft_delay or self.command_delay or self.jitter or self.encoder_delay)

    def describe(self) -> str:
        """One line for reports."""
        return (
            f"control {self.rate:g} Hz, F/T {self.ft_delay * 1e3:.1f} ms, command {self.command_delay * 1e3:.1f} ms, "
            f"encoders {self.encoder_delay * 1e3:.1f} ms, jitter {self.jitter * 1e3:.1f} ms"
        )

    def as_dict(self) -> dict[str, float]:
        """For run records (ms and Hz)."""
        return {
            "rate_hz": self.rate,
            "ft_delay_ms": self.ft_delay * 1e3,
            "command_delay_ms": self.command_delay * 1e3,
            "encoder_delay_ms": self.encoder_delay * 1e3,
            "jitter_ms": self.jitter * 1e3,
        }


class Bus(Robot):
    """``inner`` seen through a bus and a sensor stream with ``timing`` (see the module docstring).

    >>> from itech_arm import Arm
    >>> from itech_arm.sim import SimRobot
    >>> arm = Arm.default()
    >>> bus = Bus(SimRobot(arm), BusTiming(rate=250.0, ft_delay=0.002))
    >>> bus.dt, bus.inner_steps
    (0.004, 4)
    >>> bus.write(Command.torque(arm.gravity_torque(bus.read().q)))
    >>> bus.step(); round(bus.read().t, 3)
    0.004
    """

    def __init__(self, inner: Robot, timing: BusTiming) -> None:
        self.inner = inner
        self.timing = timing
        ratio = 1.0 / (timing.rate * inner.dt)
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-6:
            raise ValueError(
                f"the control period ({1e3 / timing.rate:g} ms) must be a whole number of the inner robot's "
                f"period ({inner.dt * 1e3:g} ms)"
            )
        self.inner_steps = n
        self.dt = n * inner.dt
        self._rng = np.random.default_rng(timing.seed)
        longest = max(timing.ft_delay, timing.encoder_delay) + timing.jitter
        self._history: deque[State] = deque(maxlen=int(math.ceil(longest / inner.dt)) + 2)
        self._pending: deque[tuple[float, Command]] = deque()
        self._last_delivery = -math.inf
        self._active: Command | None = None
        self._sim_force = getattr(inner, "contact_force", None)
        self._peak = 0.0
        self._history.append(inner.read())

    # --- Robot interface --------------------------------------------------------------------------------
    def read(self) -> State:
        """Time now, the encoders ``encoder_delay`` old and the wrench ``ft_delay`` old (plus jitter)."""
        now = self._history[-1]
        tm = self.timing
        jitter = tm.jitter
        d_ft = tm.ft_delay + (self._rng.uniform(0.0, jitter) if jitter else 0.0)
        d_enc = tm.encoder_delay + (self._rng.uniform(0.0, jitter) if jitter and tm.encoder_delay else 0.0)
        ft = self._sample(now.t - d_ft)
        enc = self._sample(now.t - d_enc) if d_enc > 0 else now
        return State(now.t, enc.q, enc.qd, ft.wrench)

    def write(self, command: Command) -> None:
        """Send ``command``; it takes effect ``command_delay`` (plus jitter) from now, after those sent before."""
        tm = self.timing
        d = tm.command_delay + (self._rng.uniform(0.0, tm.jitter) if tm.jitter else 0.0)
        at = max(self._history[-1].t + d, self._last_delivery)
        self._last_delivery = at
        # a copy: a controller may return its own buffer, overwritten at its next update (Command's contract),
        # and a command still on its way must not turn into a later one
        ff = None if command.qd_ref is None else np.array(command.qd_ref, dtype=np.float64)
        self._pending.append((at, Command(command.mode, np.array(command.value, dtype=np.float64), ff)))

    def step(self) -> None:
        """One control period: the inner robot's steps, delivering commands when they arrive."""
        inner, pending, eps = self.inner, self._pending, 1e-9
        peak = 0.0
        for _ in range(self.inner_steps):
            t = self._history[-1].t
            while pending and pending[0][0] <= t + eps:
                self._active = pending.popleft()[1]
            if self._active is not None:
                inner.write(self._active)
            inner.step()
            self._history.append(inner.read())
            if self._sim_force is not None:
                peak = max(peak, self._sim_force())
        self._peak = peak

    def close(self) -> None:
        self.inner.close()

    # --- evaluation only (simulator truth, forwarded) ------------------------------------------------------
    def contact_force(self) -> float:
        """The inner simulator's true contact force (N), the largest of the last control period."""
        return self._peak

    def plate_displacement(self) -> float:
        """The inner simulator's plate displacement (m)."""
        f = getattr(self.inner, "plate_displacement", None)
        return float(f()) if f is not None else 0.0

    # --- internals ----------------------------------------------------------------------------------
    def _sample(self, t: float) -> State:
        """The newest inner sample taken at or before ``t`` (the oldest kept, if none is that old)."""
        for s in reversed(self._history):
            if s.t <= t + 1e-9:
                return s
        return self._history[0]
