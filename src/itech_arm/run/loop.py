"""The one control loop, for every backend: read, update, write, log, step; with a progress bar, optional
real-time pacing and the measured real-time factor.

The same :func:`run` drives the simulator and the real arm. What differs is the backend's business: the
simulator's ``step`` integrates the physics (``realtime=True`` paces it to the wall clock here), the hardware's
``step`` waits for its tick and exchanges with the drives, and reports that exchange's duration through
:meth:`~itech_arm.robot.Robot.exchange_time`, the timing hook the loop logs each tick (``Log.exchange_s``).

Logging goes into preallocated arrays (no per-tick Python lists or objects): the encoders, the command, the
wrench, the exchange time, the simulator's truth where the backend has it, and the controller's diagnostics
record (:attr:`~itech_arm.robot.Controller.diagnostics`) as one structured row per tick. Derived quantities
(tool pose, references) are computed afterwards, vectorised.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from itech_arm.robot import NO_DIAGNOSTICS, Command, Controller, Robot, State
from itech_arm.run import recording

FloatArray = NDArray[np.float64]


@dataclass
class Log:
    """Per-tick records of a run: time (s), encoders (rad, rad/s), commands, wrench (N, Nm), the exchange
    time (s, 0 on the simulator), (simulator only) the true contact force (N) and plate displacement (m), and
    the controller's diagnostics (a structured array, one row per tick: ``log.diagnostics["residual"]``)."""

    t: FloatArray
    q: FloatArray
    qd: FloatArray
    command: FloatArray
    wrench: FloatArray
    contact_force: FloatArray
    plate_y: FloatArray
    n: int = 0
    extra: dict[str, FloatArray] = field(default_factory=dict)
    exchange_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    diagnostics: NDArray[np.void] = field(default_factory=lambda: np.zeros(0, NO_DIAGNOSTICS.dtype))

    @staticmethod
    def allocate(n: int) -> Log:
        """Room for ``n`` ticks."""
        return Log(
            t=np.zeros(n),
            q=np.zeros((n, 6)),
            qd=np.zeros((n, 6)),
            command=np.zeros((n, 6)),
            wrench=np.zeros((n, 6)),
            contact_force=np.zeros(n),
            plate_y=np.zeros(n),
            exchange_s=np.zeros(n),
        )

    def trimmed(self) -> Log:
        """The filled part only."""
        k = self.n
        return Log(
            self.t[:k],
            self.q[:k],
            self.qd[:k],
            self.command[:k],
            self.wrench[:k],
            self.contact_force[:k],
            self.plate_y[:k],
            k,
            {name: v[:k] for name, v in self.extra.items()},
            self.exchange_s[:k],
            self.diagnostics[:k],
        )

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
    (and re-raises) on the first error; the robot is left to its owner to close.
    """
    sim_truth = getattr(robot, "contact_force", None)
    plate = getattr(robot, "plate_displacement", None)
    diag = controller.diagnostics
    if log is not None and len(log.exchange_s) < len(log.t):
        log.exchange_s = np.zeros(len(log.t))
    if log is not None and diag.dtype.names:
        log.diagnostics = np.zeros(len(log.t), dtype=diag.dtype)
    logs_diag = log is not None and bool(diag.dtype.names)
    live = recording.note_run(robot, controller, robot.dt, label)  # None unless a live view is on
    bar = None
    if progress and ticks * robot.dt > 5.0:  # a bar only on runs longer than a few seconds
        from tqdm import tqdm

        bar = tqdm(total=ticks, desc=label, unit="tick", unit_scale=True, leave=False, mininterval=0.5)
    dt = robot.dt
    t_wall0 = time.perf_counter()
    k = 0
    read, write, step, update, exchange = robot.read, robot.write, robot.step, controller.update, robot.exchange_time
    try:
        for k in range(ticks):
            s = read()
            if before is not None:
                before(k, s)
            cmd = update(s)
            write(cmd)
            if log is not None:
                log.t[k] = s.t
                log.q[k] = s.q
                log.qd[k] = s.qd
                log.command[k] = cmd.value
                log.wrench[k] = s.wrench
                if sim_truth is not None:
                    log.contact_force[k] = sim_truth()
                    log.plate_y[k] = plate()  # type: ignore[misc]
                if logs_diag:
                    log.diagnostics[k] = diag
                log.n = k + 1
            if live is not None:
                live.tick(s, cmd)
            if after is not None:
                after(k, s, cmd)
            if stop is not None and stop(k, s):
                step()
                if log is not None:
                    log.exchange_s[k] = exchange()
                k += 1
                break
            step()
            if log is not None:
                log.exchange_s[k] = exchange()
            if bar is not None and k % 1000 == 999:
                bar.update(1000)
            if realtime:
                lag = (k + 1) * dt - (time.perf_counter() - t_wall0)
                if lag > 0:
                    time.sleep(lag)
        else:
            k = ticks
    finally:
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
