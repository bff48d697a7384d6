"""Taring the wrist sensor before a task, as a user does on the real arm: hold still with the pen free, take the
sensor's zero offset, and remove it from every reading that follows.

A strain-gauge sensor reads an offset that is not zero and wanders (temperature, mounting), so no task may take
its raw reading at face value. Before the first contact, with nothing but the pen on the sensor, the task holds
the arm where it is for :data:`TARE_S` seconds (closed-loop position), and takes the offset as the mean of the
readings minus the pen's weight as the encoders say the sensor is oriented
(:meth:`~itech_arm.control.compensation.ToolCompensation.weight_wrench`): afterwards a reading is the pen's
weight plus whatever touches the pen, with the noise of the sensor and the drift since the tare. This is the
Net F/T's software bias, but keeping the tool's weight in the reading (every controller here removes the weight
itself, at the orientation of the moment).

The tare runs before the task's clock starts: on the simulator in the pre-roll before t = 0 (the plate still at
rest, see :class:`~itech_arm.sim.SimRobot`), on a backend with a scenario of its own (the hardware-in-the-loop
plant) before it is told to start (its ``start_scenario()`` hook).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.compensation import ToolCompensation
from itech_arm.robot import Command, Robot, State

FloatArray = NDArray[np.float64]
TARE_S = 0.2  # s of holding still with the pen free: the offset's noise is the sensor's over sqrt(samples)


@dataclass(frozen=True)
class TareResult:
    """A tare: the offset removed from every reading (sensor frame, N and Nm), the number of samples it
    averaged, their spread (standard deviation per axis) and how far the arm moved while it was taken (rad)."""

    offset: FloatArray
    samples: int
    spread: FloatArray
    motion: float

    def as_dict(self) -> dict[str, Any]:
        """For run records."""
        return {
            "offset": self.offset.tolist(),
            "samples": self.samples,
            "spread": self.spread.tolist(),
            "motion_rad": self.motion,
        }


class Tared(Robot):
    """``inner`` with the tare's offset removed from the wrist sensor's readings (``result``; None: no tare) and
    its clock started at ``t0`` (s of ``inner``'s clock; a real arm's clock runs from its activation, so a task
    that began with a move and a tare would otherwise not start at t = 0); everything else (and any
    evaluation-only attribute of the inner backend, such as the simulator's ``contact_force``) passes through."""

    def __init__(self, inner: Robot, result: TareResult | None, t0: float = 0.0) -> None:
        self.inner = inner
        self.tare = result
        self.dt = inner.dt
        self._offset = result.offset if result is not None else np.zeros(6)
        self._t0 = t0
        bias = getattr(inner, "set_software_bias", None)
        if bias is not None and result is not None:  # a sensor that subtracts it itself (the simulator's, the
            bias(result.offset)  # Net F/T's software bias): its record and the loop's fused path are then tared too
            self._offset = np.zeros(6)

    @property
    def t0(self) -> float:
        """The inner robot's time (s) at this robot's ``t = 0``."""
        return self._t0

    def read(self) -> State:
        s = self.inner.read()
        return s._replace(t=s.t - self._t0, wrench=s.wrench - self._offset)

    def write(self, command: Command) -> None:
        self.inner.write(command)

    def step(self) -> None:
        self.inner.step()

    def exchange_time(self) -> float:
        return self.inner.exchange_time()

    def idle(self) -> None:
        self.inner.idle()

    def close(self) -> None:
        self.inner.close()

    def __getattr__(self, name: str) -> Any:  # evaluation-only attributes of the inner backend
        if name.startswith("__") or name in ("inner", "tare", "dt", "_offset", "_t0"):
            raise AttributeError(name)
        fused = ("tick", "last_tick", "record", "logging_ticks", "can_log_ticks", "run_ticks")
        if name in fused and (self._offset.any() or self._t0 != 0.0):
            raise AttributeError(name)  # the inner data path would bypass this tare: the loop takes the steps
        return getattr(self.inner, name)


def tare_offset(arm: Arm, q: FloatArray, wrench: FloatArray, payload_kg: float = 0.0) -> FloatArray:
    """The sensor's offset from readings ``wrench`` (N, 6) taken at joint angles ``q`` (N, 6) with nothing but
    the tool on the sensor: the mean of the readings minus the tool's weight at each sample's orientation.

    >>> arm = Arm.default()
    >>> R = arm.frame_pose(arm.home, "ft_sensor")[:3, :3]
    >>> w = ToolCompensation(arm).weight_wrench(R) + np.array([1.0, -2.0, 0.5, 0.01, 0.0, -0.02])
    >>> tare_offset(arm, arm.home[None], w[None]).round(9).tolist()
    [1.0, -2.0, 0.5, 0.01, 0.0, -0.02]
    """
    comp = ToolCompensation(arm, payload_kg)
    q = np.atleast_2d(q)
    w = np.atleast_2d(wrench)
    weights = np.array([comp.weight_wrench(arm.frame_pose(qk, "ft_sensor")[:3, :3]) for qk in q])
    return np.asarray((w - weights).mean(axis=0), dtype=np.float64)


def tare(robot: Robot, arm: Arm, seconds: float = TARE_S, payload_kg: float = 0.0) -> Tared:
    """Hold the arm where it is for ``seconds`` (closed-loop position), take the sensor's offset with the pen
    free (:func:`tare_offset`), then start the backend's scenario if it has one; returns the tared robot."""
    if not 0.0 < seconds <= 10.0:
        raise ValueError(f"the tare must last 0-10 s, got {seconds:g} s")
    n = max(1, int(round(seconds / robot.dt)))
    q_hold = robot.read().q.copy()
    Q = np.empty((n, 6))
    W = np.empty((n, 6))
    hold = Command.position(q_hold)
    for k in range(n):
        robot.write(hold)
        robot.step()
        s = robot.read()
        Q[k] = s.q
        W[k] = s.wrench
    offset = tare_offset(arm, Q, W, payload_kg)
    result = TareResult(offset, n, W.std(axis=0), float(np.abs(Q - q_hold).max()))
    start = getattr(robot, "start_scenario", None)
    if start is not None:
        start()
    return Tared(robot, result)
