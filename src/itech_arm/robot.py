"""The ``Robot`` interface: what every controller sees, on the simulator and on the real arm alike.

Shaped like a ros2_control hardware component: each control period a loop calls :meth:`Robot.read` (time,
encoders, wrist wrench), lets a controller compute a :class:`Command`, :meth:`Robot.write` s it, then
:meth:`Robot.step` s to the next period (the simulator integrates its physics; the hardware waits for the next
tick). A controller never sees anything a real arm could not measure: the simulator's ground truth (true
contact force, plate state) is exposed separately by the simulator backend, for evaluation only.

Conventions (SI units):

* ``q`` and ``qd``: joint angles (rad) and rates (rad/s) from the encoders, joints 1..6.
* ``wrench``: the wrist F/T sensor's reading ``[fx, fy, fz, tx, ty, tz]`` (N, Nm) in the sensor's own frame
  (``ft_sensor``: z along the tool, away from the wrist), with the ATI sign convention: the force and torque the
  tool side applies to the sensor. With the tool at rest and nothing touching it the sensor reads the tool's
  weight (the bias is whatever the last software bias removed).
* Commands follow the Keler driver's modes (torque is the research extension; see the hardware backend).

What a controller did at a tick (its sensed contact wrench, observer residual, thresholds, reference) is its
:attr:`Controller.diagnostics` record: a fixed set of named numbers, declared once with :func:`diagnostics`,
overwritten in place every tick, and copied by the control loop (:func:`itech_arm.run.loop.run`) into one
preallocated row of its log. No per-tick objects, and nothing a controller keeps only for plots.
"""

from __future__ import annotations

import abc
import enum
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class Mode(enum.Enum):
    """Command modes: joint torque, and the three modes of the paper's Keler drivers."""

    TORQUE = "torque"  # tau (Nm) at the joints
    POSITION = "position"  # closed-loop position: q_ref (rad), optional qd_ref feedforward (rad/s)
    VELOCITY = "velocity"  # closed-loop speed: qd_ref (rad/s)
    VELOCITY_OPEN_LOOP = "velocity_open_loop"  # open-loop speed: qd_ref (rad/s) mapped to motor voltage


class State(NamedTuple):
    """What the arm measures at one control tick (a tuple: cheap to make a thousand times a second).

    Like a ros2_control state interface, the arrays may be the backend's own buffers, overwritten at its next
    :meth:`Robot.step` (the simulator's are): read them during the tick, copy what you keep beyond it."""

    t: float
    q: FloatArray
    qd: FloatArray
    wrench: FloatArray


class Command(NamedTuple):
    """One control period's command. ``value`` is tau, q_ref or qd_ref by ``mode``; ``qd_ref`` is the
    optional velocity feedforward of a position command. A controller may return its own buffer (the same
    array every tick, overwritten at its next update): copy what you keep beyond the tick."""

    mode: Mode
    value: FloatArray
    qd_ref: FloatArray | None = None

    @staticmethod
    def torque(tau: FloatArray) -> Command:
        """Joint torques (Nm)."""
        return Command(Mode.TORQUE, np.asarray(tau, dtype=np.float64))

    @staticmethod
    def position(q_ref: FloatArray, qd_ref: FloatArray | None = None) -> Command:
        """Closed-loop position references (rad), with an optional velocity feedforward (rad/s)."""
        return Command(Mode.POSITION, np.asarray(q_ref, dtype=np.float64), qd_ref)

    @staticmethod
    def velocity(qd_ref: FloatArray, closed_loop: bool = True) -> Command:
        """Speed references (rad/s), closed or open loop."""
        return Command(Mode.VELOCITY if closed_loop else Mode.VELOCITY_OPEN_LOOP, np.asarray(qd_ref, dtype=np.float64))


@dataclass
class Saturation:
    """Counts of commands clipped at a limit, per joint, since the robot was opened."""

    torque: NDArray[np.int64] = field(default_factory=lambda: np.zeros(6, dtype=np.int64))
    velocity: NDArray[np.int64] = field(default_factory=lambda: np.zeros(6, dtype=np.int64))
    position: NDArray[np.int64] = field(default_factory=lambda: np.zeros(6, dtype=np.int64))


Record = NDArray[np.void]
"""A diagnostics record: a 0-d numpy structured array of float64 fields (see :func:`diagnostics`)."""


def diagnostics(**fields: int) -> Record:
    """A controller's per-tick diagnostics record, zeroed: one float64 field per name, of ``size`` values
    (1: a scalar). The controller assigns its fields every tick (``self.diagnostics["residual"] = r``); the
    loop logs the whole record in one copy.

    >>> rec = diagnostics(residual=6, force_mode=1)
    >>> rec["residual"] = np.arange(6.0); rec["force_mode"] = 1.0
    >>> rec["residual"].tolist(), float(rec["force_mode"])
    ([0.0, 1.0, 2.0, 3.0, 4.0, 5.0], 1.0)
    >>> rec.dtype.names
    ('residual', 'force_mode')
    """
    for name, size in fields.items():
        if size < 1:
            raise ValueError(f"diagnostics field {name!r} needs a size of at least 1, got {size}")
    dtype = np.dtype([(name, np.float64, (size,)) if size > 1 else (name, np.float64) for name, size in fields.items()])
    return np.zeros((), dtype=dtype)


NO_DIAGNOSTICS: Record = diagnostics()
"""The record of a controller that reports nothing beyond its command."""

TICK = np.dtype(
    [
        ("t", np.float64),
        ("q", np.float64, (6,)),
        ("qd", np.float64, (6,)),
        ("wrench", np.float64, (6,)),
        ("command", np.float64, (6,)),
        ("contact_force", np.float64),
        ("plate_y", np.float64),
        ("exchange_s", np.float64),
    ]
)
"""One tick of a run as the loop logs it: what :meth:`Robot.read` measured (s, rad, rad/s, N and Nm), the
command's value as written, the simulator's truth where there is one (contact force N, plate displacement m;
zero on the arm) and the bus time (s). A backend that keeps its tick in such a record (``robot.record``, a 0-d
array of this dtype, filled by ``read``/``write``/``step``) is logged with one copy per tick."""


class Robot(abc.ABC):
    """A 6-joint arm with a wrist F/T sensor, driven at a fixed control period ``dt`` (s)."""

    dt: float

    @abc.abstractmethod
    def read(self) -> State:
        """The measured state at the current tick."""

    @abc.abstractmethod
    def write(self, command: Command) -> None:
        """Set the command applied during the coming control period (limits are enforced by the backend)."""

    @abc.abstractmethod
    def step(self) -> None:
        """Advance to the next control tick."""

    def exchange_time(self) -> float:
        """Wall-clock seconds the last :meth:`step` spent exchanging commands and states with the arm (the
        bus round trip on the hardware; 0 where there is no bus). The loop logs it per tick: the timing hook."""
        return 0.0

    def idle(self) -> None:  # noqa: B027 - optional hook
        """The controller hands the arm back until its next :meth:`step` (a loop has ended, a task sets up the
        next one). A real arm is then held by the backend itself, as libfranka's robot is between ``control``
        calls; between two steps of a running loop nobody holds it but the drives' watchdog. The simulator's
        time stands still meanwhile: nothing to do."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release the backend's resources (stop motors, close ports)."""

    def __enter__(self) -> Robot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Controller(abc.ABC):
    """A control law: from a measured :class:`State` to a :class:`Command`, once per control period.

    ``diagnostics`` is the record the controller fills every tick (see :func:`diagnostics`); the default
    reports nothing. A wrapper that runs another controller shares the inner one's record.
    """

    diagnostics: Record = NO_DIAGNOSTICS

    @abc.abstractmethod
    def update(self, state: State) -> Command:
        """The command for this tick."""

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Clear internal state (integrators, filters) before a new run."""
