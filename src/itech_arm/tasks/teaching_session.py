"""One teaching session in simulation: the recipe two-stage (:mod:`.two_stage`), one-stage
(:mod:`.one_stage_teaching`) and live teaching (:mod:`.live_teaching`) share.

A session is the simulated world (the arm at home, the plate), a *hand* that guides the pen every tick (the
virtual operator, the operator's hand on the flange, or a live F/T sensor), the guiding controller (stage 1 or
the observer's guidance), the loop's log and, when the session is written to a run directory, the journal that
keeps it if the session is cut short. :meth:`TeachingSession.run` runs it, always lets go of the pen and closes
the journal; Ctrl-C becomes :class:`SessionInterrupted`, which says what was kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.robot import Command, Controller, Robot, State
from itech_arm.run.backend import Backend, Opened, open_robot
from itech_arm.run.demo_file import Journal, journal_hook
from itech_arm.run.loop import Log, RunStats, run
from itech_arm.run.tare import TareResult
from itech_arm.sim import PlateConfig, SceneConfig, SimRobot

FloatArray = NDArray[np.float64]


class Hand(Protocol):
    """What guides the pen: called before the controller every tick (the loop's ``before`` hook), then let go."""

    def __call__(self, k: int, state: State) -> None: ...

    def release(self) -> None: ...


class PersonHand:
    """The operator on a real arm: a person guides the pen through the wrist sensor, so nothing is applied here
    and the hand's own wrench is not known apart from the sensor's reading (``wrench`` stays zero, ``ticks``
    rows, like :class:`~itech_arm.tasks.virtual_operator.VirtualOperator`'s)."""

    def __init__(self, ticks: int) -> None:
        self.wrench = np.zeros((ticks, 6))

    def __call__(self, k: int, state: State) -> None:
        return None

    def release(self) -> None:
        return None


class SessionInterrupted(KeyboardInterrupt):
    """A teaching session stopped by Ctrl-C: how long it ran, how much of it the journal keeps (s) and where."""

    def __init__(self, ran_s: float, kept_s: float, planned_s: float, journal: Path | None) -> None:
        super().__init__(f"interrupted after {ran_s:.1f} s of {planned_s:.1f} s")
        self.ran_s = ran_s
        self.kept_s = kept_s
        self.planned_s = planned_s
        self.journal = journal


def teaching_world(
    arm: Arm,
    plate: PlateConfig,
    rate: float,
    *,
    seed: int = 0,
    backend: Backend | None = None,
    operator: dict[str, Any] | None = None,
) -> Opened:
    """The world of a teaching session from ``backend`` (:func:`~itech_arm.run.backend.open_robot`): the arm at
    its home pose in front of ``plate``, controlled at ``rate`` (Hz), its wrist sensor tared with the pen free
    before the operator takes it (``arm`` is the controller's model). ``operator``: the virtual operator's
    scenario entry for a hil plant."""
    return open_robot(
        backend, arm, SceneConfig(plate=plate), rate=rate, q0=arm.home, seed=seed, operator=operator, label="teach"
    )


@dataclass
class TeachingSession:
    """A built session (see the module docstring); :meth:`open` makes one. ``robot`` is what the loop runs on
    (the world, its sensor tared), ``sim`` the simulator behind it (the virtual operator's hand acts on it)."""

    sim: SimRobot | None
    controller: Controller
    hand: Hand
    ticks: int
    log: Log
    journal: Journal | None = None
    robot: Robot | None = None
    tare: TareResult | None = None
    world: Opened | None = None

    @staticmethod
    def open(
        world: Opened,
        controller: Controller,
        hand: Hand,
        ticks: int,
        *,
        journal: Path | None = None,
        kind: str = "stage1",
        parameters: dict[str, Any] | None = None,
    ) -> TeachingSession:
        """A session of ``ticks`` control periods; with ``journal`` (the demonstration file's path) the session
        is journalled as it runs, a recording of ``kind`` with ``parameters``. Without a simulator (hardware) the
        hand must be a person's (:class:`PersonHand`)."""
        if world.sim is None and not isinstance(hand, PersonHand):
            raise ValueError("a virtual operator's hand acts on the simulator; on hardware a person guides the arm")
        j = None
        if journal is not None:
            rate = 1.0 / world.robot.dt
            meta = {"kind": kind, "rate": rate, "parameters": parameters or {}, "planned_samples": ticks}
            j = Journal(journal, meta)
        log = Log.allocate(ticks)
        return TeachingSession(world.sim, controller, hand, ticks, log, j, world.robot, world.tare, world)

    def close_robot(self) -> None:
        """Release the backend (on hardware: the arm holds, then its brakes; the sensor's stream stops)."""
        if self.world is not None:
            self.world.close()

    @property
    def rate(self) -> float:
        """The control rate (Hz)."""
        robot = self.robot if self.robot is not None else self.sim
        assert robot is not None
        return 1.0 / robot.dt

    def run(
        self,
        *,
        progress: bool = False,
        realtime: bool = False,
        label: str = "teach",
        after: Any = None,
    ) -> RunStats:
        """Run the whole session (``after(k, state, command)`` each tick, besides the journal's own hook)."""
        keep = journal_hook(self.journal, self.log, every=int(round(self.rate)))

        def after_tick(k: int, s: State, c: Command) -> None:
            keep(k, s, c)
            if after is not None:
                after(k, s, c)

        robot = self.robot if self.robot is not None else self.sim
        assert robot is not None
        try:
            return run(
                robot,
                self.controller,
                self.ticks,
                log=self.log,
                before=self.hand,
                after=after_tick,
                progress=progress,
                realtime=realtime,
                label=label,
            )
        except KeyboardInterrupt as exc:
            self._close()
            kept = self.journal.rows / self.rate if self.journal is not None else 0.0
            where = self.journal.path if self.journal is not None else None
            raise SessionInterrupted(self.log.n / self.rate, kept, self.ticks / self.rate, where) from exc
        finally:
            self._close()

    def _close(self) -> None:
        self.hand.release()
        if self.journal is not None:
            self.journal.close()

    def arrays(self) -> dict[str, NDArray[Any]]:
        """The recording's required arrays from the log (copies): ``t, q, qd, wrench, f_contact, plate_y``."""
        log, k = self.log, self.log.n
        return {
            "t": log.t[:k].copy(),
            "q": log.q[:k].copy(),
            "qd": log.qd[:k].copy(),
            "wrench": log.wrench[:k].copy(),
            "f_contact": log.contact_force[:k].copy(),
            "plate_y": log.plate_y[:k].copy(),
        }
