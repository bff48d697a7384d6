"""The control loop every scenario runs: read, update, write, log, step; with a progress bar, optional
real-time pacing and the measured real-time factor.

Logging goes into preallocated arrays (no per-tick Python lists); derived quantities (tool pose, references)
are computed afterwards, vectorised.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from itech_arm.robot import Command, Controller, Robot, State

FloatArray = NDArray[np.float64]


@dataclass
class Log:
    """Per-tick records of a run: time, encoders, commands, wrench, and (simulator only) truth."""

    t: FloatArray
    q: FloatArray
    qd: FloatArray
    command: FloatArray
    wrench: FloatArray
    contact_force: FloatArray
    plate_y: FloatArray
    n: int = 0
    extra: dict[str, FloatArray] = field(default_factory=dict)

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
        )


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
    True. With a :class:`~itech_arm.sim.SimRobot`, the contact force and plate position are logged too.
    """
    sim_truth = getattr(robot, "contact_force", None)
    plate = getattr(robot, "plate_displacement", None)
    bar = None
    if progress and ticks * robot.dt > 5.0:  # a bar only on runs longer than a few seconds
        from tqdm import tqdm

        bar = tqdm(total=ticks, desc=label, unit="tick", unit_scale=True, leave=False, mininterval=0.5)
    dt = robot.dt
    t_wall0 = time.perf_counter()
    k = 0
    read, write, step, update = robot.read, robot.write, robot.step, controller.update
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
                log.n = k + 1
            if after is not None:
                after(k, s, cmd)
            if stop is not None and stop(k, s):
                step()
                k += 1
                break
            step()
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
    wall = time.perf_counter() - t_wall0
    return RunStats(ticks=k, sim_time=k * dt, wall_time=wall)
