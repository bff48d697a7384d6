"""The one control loop, for every backend: read, update, write, log, step; with a progress bar, optional
real-time pacing and the measured real-time factor.

The same :func:`run` drives the simulator and the real arm. What differs is the backend's business: the
simulator's ``step`` integrates the physics (``realtime=True`` paces it to the wall clock here), the hardware's
``step`` waits for its tick and exchanges with the drives, and reports that exchange's duration through
:meth:`~itech_arm.robot.Robot.exchange_time`, the timing hook the loop logs each tick (``Log.exchange_s``).

Logging goes into preallocated arrays (no per-tick Python lists or objects): one :data:`~itech_arm.robot.TICK`
row per tick (the encoders, the command, the wrench, the exchange time, the simulator's truth where the backend
has it) and the controller's diagnostics record (:attr:`~itech_arm.robot.Controller.diagnostics`) as one
structured row. A backend that keeps its tick in a record (``robot.record``, as the simulator does) is logged
with one copy; otherwise the row is filled field by field. Derived quantities (tool pose, references) are
computed afterwards, vectorised.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from itech_arm.robot import NO_DIAGNOSTICS, TICK, Command, Controller, Robot, State
from itech_arm.run import recording

FloatArray = NDArray[np.float64]


@dataclass
class Log:
    """Per-tick records of a run, one :data:`~itech_arm.robot.TICK` row per tick (``rows``): time (s), encoders
    (rad, rad/s), commands, wrench (N, Nm), the exchange time (s, 0 on the simulator), (simulator only) the true
    contact force (N) and plate displacement (m); and the controller's diagnostics (a structured array, one row
    per tick: ``log.diagnostics["residual"]``). ``log.q`` and the others are views of the rows' fields."""

    rows: NDArray[np.void]
    n: int = 0
    extra: dict[str, FloatArray] = field(default_factory=dict)
    diagnostics: NDArray[np.void] = field(default_factory=lambda: np.zeros(0, NO_DIAGNOSTICS.dtype))

    @staticmethod
    def allocate(n: int) -> Log:
        """Room for ``n`` ticks."""
        return Log(np.zeros(n, dtype=TICK))

    @staticmethod
    def of(**fields: FloatArray) -> Log:
        """A filled log from arrays of the :data:`~itech_arm.robot.TICK` fields (``t=..., q=..., ...``; those
        not given are zero), e.g. a log resampled onto other times.

        >>> log = Log.of(t=np.array([0.0, 0.5]), contact_force=np.array([0.0, 2.0]))
        >>> log.n, log.contact_force.tolist(), log.q.shape
        (2, [0.0, 2.0], (2, 6))
        """
        n = len(fields["t"])
        log = Log.allocate(n)
        for name, values in fields.items():
            log.rows[name] = values
        log.n = n
        return log

    @property
    def t(self) -> FloatArray:
        return self.rows["t"]

    @property
    def q(self) -> FloatArray:
        return self.rows["q"]

    @property
    def qd(self) -> FloatArray:
        return self.rows["qd"]

    @property
    def command(self) -> FloatArray:
        return self.rows["command"]

    @property
    def wrench(self) -> FloatArray:
        return self.rows["wrench"]

    @property
    def contact_force(self) -> FloatArray:
        return self.rows["contact_force"]

    @property
    def plate_y(self) -> FloatArray:
        return self.rows["plate_y"]

    @property
    def exchange_s(self) -> FloatArray:
        return self.rows["exchange_s"]

    def trimmed(self) -> Log:
        """The filled part only."""
        k = self.n
        return Log(self.rows[:k], k, {name: v[:k] for name, v in self.extra.items()}, self.diagnostics[:k])

    def diagnostic(self, name: str) -> FloatArray:
        """One field of the controller's diagnostics over the filled ticks, ``(n,)`` or ``(n, size)``."""
        if name not in (self.diagnostics.dtype.names or ()):
            have = ", ".join(self.diagnostics.dtype.names or ()) or "none"
            raise KeyError(f"the controller logged no diagnostic {name!r} (it logs: {have})")
        return np.asarray(self.diagnostics[name][: self.n], dtype=np.float64)


@dataclass
class RunStats:
    """Wall-clock figures of a run."""

    ticks: int
    sim_time: float
    wall_time: float

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.sim_time / self.wall_time if self.wall_time > 0 else float("inf")


TickHook = Callable[[int, State], None]
_tick_sink: Callable[[int], None] | None = None  # where runs report their ticks instead of a bar (a study's)


def report_ticks(sink: Callable[[int], None] | None) -> None:
    """From now on every :func:`run` in this process reports its progress as ``sink(ticks)`` (every 1000
    ticks) instead of drawing a bar of its own: a study's one bar (:mod:`itech_arm.run.cases`). None: bars."""
    global _tick_sink
    _tick_sink = sink


@contextlib.contextmanager
def reporting_ticks(sink: Callable[[int], None] | None) -> Iterator[None]:
    """:func:`report_ticks` for the duration of a ``with`` block."""
    before = _tick_sink
    report_ticks(sink)
    try:
        yield
    finally:
        report_ticks(before)


def ticks_for(duration: float, dt: float) -> int:
    """The number of control periods that cover ``duration`` seconds (at least one).

    >>> ticks_for(1.0, 0.005), ticks_for(0.0, 0.001)
    (200, 1)
    """
    return max(1, int(math.ceil(duration / dt - 1e-9)))


def run(
    robot: Robot,
    controller: Controller,
    ticks: int,
    *,
    log: Log | None = None,
    before: TickHook | None = None,
    after: Callable[[int, State, Command], None] | None = None,
    stop: Callable[[int, State], bool] | None = None,
    progress: bool = False,
    realtime: bool = False,
    label: str = "run",
) -> RunStats:
    """Run ``controller`` on ``robot`` for ``ticks`` control periods.

    ``before(k, state)`` runs after the read and before the controller (e.g. a virtual operator applying its
    force), ``after(k, state, command)`` after the write; ``stop(k, state)`` ends the run early when it returns
    True. With a :class:`~itech_arm.sim.SimRobot`, the contact force and plate position are logged too. Stops
    (and re-raises) on the first error; at the end, however it ends, the robot is handed back
    (:meth:`~itech_arm.robot.Robot.idle`: the real arm's backend holds it) and left to its owner to close.
    """
    diag = controller.diagnostics
    rows = log.rows if log is not None else None
    if log is not None and diag.dtype.names:
        log.diagnostics = np.zeros(len(rows), dtype=diag.dtype)  # type: ignore[arg-type]
    diags = log.diagnostics if log is not None and diag.dtype.names else None
    record = getattr(robot, "record", None)
    if record is not None and record.dtype != TICK:
        record = None
    # without a record (the real arm): the tick assembled field by field, and the simulator's truth if it has any
    sim_truth = getattr(robot, "contact_force", None)
    plate = getattr(robot, "plate_displacement", None)
    live = recording.note_run(robot, controller, robot.dt, label)  # None unless a live view is on
    bar = None
    report = _tick_sink
    if report is None and progress and ticks * robot.dt > 5.0:  # a bar only on runs longer than a few seconds
        from tqdm import tqdm

        bar = tqdm(total=ticks, desc=label, unit="tick", unit_scale=True, leave=False, mininterval=0.5)
        report = bar.update
    dt = robot.dt
    t_wall0 = time.perf_counter()
    k = 0
    read, write, step, update, exchange = robot.read, robot.write, robot.step, controller.update, robot.exchange_time
    fused = getattr(robot, "tick", None)
    last = getattr(robot, "last_tick", None)
    if (
        fused is None or last is None or last.dtype != TICK or after is not None or stop is not None or realtime
        or live is not None
    ):  # fmt: skip
        fused = None
    logs = getattr(robot, "logging_ticks", None) if fused is not None and rows is not None else None
    loggable = getattr(robot, "can_log_ticks", None)
    if logs is not None and (loggable is None or not loggable(rows, diags, diag if diags is not None else None)):
        logs = None
    try:
        if logs is not None and fused is not None and before is None and ticks <= len(rows):  # type: ignore[arg-type]
            # the common case, as tight as it goes: the robot logs each tick itself, in its data path's call
            s = read()
            block = getattr(robot, "run_ticks", None)  # (a backend's own loop over a block of ticks)
            with logs(rows, diags, diag if diags is not None else None) as logged:
                try:
                    for k0 in range(0, ticks, 1000):  # (in blocks of the progress report's 1000 ticks)
                        k1 = min(k0 + 1000, ticks)
                        if block is not None:
                            s = block(update, s, k1 - k0)  # s = fused(update(s)), k1 - k0 times
                        else:
                            for _ in range(k0, k1):
                                s = fused(update(s))  # the backend's write-step-read (and log) in one call
                        log.n = k1  # type: ignore[union-attr]
                        if report is not None and k1 - k0 == 1000:
                            report(1000)
                finally:
                    log.n = k = logged()  # type: ignore[union-attr]  # the ticks done and logged
        elif fused is not None and before is None and rows is not None:  # the same, the loop logging each tick
            s = read()
            k = 0
            try:
                for k0 in range(0, ticks, 1000):  # (in blocks of the progress report's 1000 ticks)
                    k1 = min(k0 + 1000, ticks)
                    if diags is None:
                        for k in range(k0, k1):
                            s = fused(update(s))  # the backend's write-step-read in one call
                            rows[k] = last  # the tick it did, logged with one copy
                    else:
                        for k in range(k0, k1):
                            s = fused(update(s))
                            rows[k] = last
                            diags[k] = diag
                    log.n = k = k1  # type: ignore[union-attr]
                    if report is not None and k1 - k0 == 1000:
                        report(1000)
            except BaseException:
                log.n = k  # type: ignore[union-attr]  # the ticks done and logged before the one that failed
                raise
            k = ticks
        elif fused is not None:  # the same with a hook before each tick, or without a log
            s = read()
            for k in range(ticks):
                if before is not None:
                    before(k, s)
                s = fused(update(s))
                if rows is not None:
                    rows[k] = last
                    if diags is not None:
                        diags[k] = diag
                    log.n = k + 1  # type: ignore[union-attr]
                if report is not None and k % 1000 == 999:
                    report(1000)
            k = ticks
        else:  # the tick by its steps (hooks after the write, pacing, the real arm)
            for k in range(ticks):
                s = read()
                if before is not None:
                    before(k, s)
                cmd = update(s)
                write(cmd)
                if rows is not None:
                    if record is not None:
                        rows[k] = record  # the backend's tick, command included: one copy
                    else:
                        row = rows[k]
                        row["t"], row["q"], row["qd"], row["wrench"], row["command"] = (
                            s.t,
                            s.q,
                            s.qd,
                            s.wrench,
                            cmd.value,
                        )
                        if sim_truth is not None:
                            row["contact_force"] = sim_truth()
                            row["plate_y"] = plate()  # type: ignore[misc]
                    if diags is not None:
                        diags[k] = diag
                    log.n = k + 1  # type: ignore[union-attr]
                if live is not None:
                    live.tick(s, cmd)
                if after is not None:
                    after(k, s, cmd)
                if stop is not None and stop(k, s):
                    step()
                    if rows is not None and record is None:
                        rows[k]["exchange_s"] = exchange()
                    k += 1
                    break
                step()
                if rows is not None and record is None:
                    rows[k]["exchange_s"] = exchange()
                if report is not None and k % 1000 == 999:
                    report(1000)
                if realtime:
                    lag = (k + 1) * dt - (time.perf_counter() - t_wall0)
                    if lag > 0:
                        time.sleep(lag)
            else:
                k = ticks
    finally:
        robot.idle()  # the loop hands the arm back: a real arm is held by its backend until the next loop
        if bar is not None:
            bar.close()
        if live is not None:
            live.end()
    wall = time.perf_counter() - t_wall0
    return RunStats(ticks=k, sim_time=k * dt, wall_time=wall)


def run_for(robot: Robot, controller: Controller, duration: float, **options: object) -> Log:
    """Run ``controller`` on ``robot`` for ``duration`` seconds (:func:`ticks_for` periods) and return the
    filled log; ``options`` are :func:`run`'s hooks and flags."""
    n = ticks_for(duration, robot.dt)
    log = Log.allocate(n)
    run(robot, controller, n, log=log, **options)  # type: ignore[arg-type]
    return log.trimmed()
