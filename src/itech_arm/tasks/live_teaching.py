"""Live teaching, as the paper did it: a person pushes a real ATI Net F/T sensor and the simulated arm follows
(stage 1 in simulation, the operator's wrench from UDP).

The sensor's reading is applied to the simulated pen as the operator's hand wrench (sensor frame to frame 0
through the simulated sensor's pose), so the simulated wrist sensor measures it together with any contact,
exactly as in simulated teaching. The loop is paced to the wall clock.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.checks import Range
from itech_arm.control.teaching import Stage1, Stage1Gains
from itech_arm.robot import State
from itech_arm.run.backend import open_wrench_source as open_ft
from itech_arm.run.backend import parse_ft_url
from itech_arm.run.demo_file import Recording, save, stroke_count
from itech_arm.run.rundir import prepare_out, run_info, write_json
from itech_arm.run.timeseries import timeseries, write_timeseries
from itech_arm.sim import PlateConfig, SimRobot
from itech_arm.tasks.ranges import CONTACT_DAMPING, CONTACT_STIFFNESS, RATE
from itech_arm.tasks.teaching_session import TeachingSession, teaching_world

FloatArray = NDArray[np.float64]


class WrenchSource(Protocol):
    """Anything that gives the latest wrench ``[fx, fy, fz, tx, ty, tz]`` (N, Nm) in its own frame."""

    def read(self) -> FloatArray: ...

    def close(self) -> None: ...


def open_wrench_source(url: str) -> WrenchSource:
    """The live operator's Net F/T, streaming from ``url`` (:func:`~itech_arm.run.backend.open_wrench_source`),
    its software bias taken at start with the sensor unloaded."""
    return open_ft(url, bias=True)  # type: ignore[no-any-return]


DURATION = Range(0.0, 3600.0, "s", lo_open=True)


@dataclass(frozen=True)
class LiveSetup:
    """Live teaching: the Net F/T's address (``udp://HOST[:PORT]``), the plate, the session's length (s), the
    control rate (Hz) and the stage-1 gains. Checked when made."""

    url: str
    plate: PlateConfig = field(default_factory=PlateConfig)
    duration: float = 30.0
    rate: float = 1000.0
    gains: Stage1Gains = field(default_factory=Stage1Gains.default)

    def __post_init__(self) -> None:
        parse_ft_url(self.url)
        DURATION.check(self.duration, "session length")
        RATE.check(self.rate, "control rate")
        CONTACT_STIFFNESS.check(self.plate.stiffness, "contact stiffness")
        CONTACT_DAMPING.check(self.plate.damping, "contact damping")


class LiveHand:
    """The operator's hand is the live sensor: each tick its latest reading, turned from the sensor's frame into
    frame 0 through the simulated sensor's pose, is applied to the simulated pen (and recorded, frame 0)."""

    def __init__(self, arm: Arm, sim: SimRobot, source: WrenchSource, ticks: int) -> None:
        import pinocchio as pin

        self._fk = pin.framesForwardKinematics
        self.sim = sim
        self.source = source
        self.model, self.data = arm.model, arm.model.createData()
        self.sensor = arm.model.getFrameId("ft_sensor")
        self.wrench = np.zeros((ticks, 6))

    def __call__(self, k: int, state: State) -> None:
        w = self.source.read()
        self._fk(self.model, self.data, state.q)
        T = self.data.oMf[self.sensor]
        f0, t0 = T.rotation @ w[:3], T.rotation @ w[3:]
        self.wrench[k, :3], self.wrench[k, 3:] = f0, t0
        self.sim.apply_hand_wrench(f0, t0, T.translation)

    def release(self) -> None:
        """Let go of the pen and close the sensor's stream."""
        self.sim.apply_hand_wrench(np.zeros(3))
        self.source.close()


def teach_live(
    arm: Arm,
    setup: LiveSetup,
    *,
    out: str | Path | None = None,
    source: WrenchSource | None = None,
    realtime: bool = True,
) -> dict[str, Any]:
    """Stage 1 with a live operator: ``setup.duration`` seconds, the wrench from the Net F/T at ``setup.url``
    (or from ``source``, anything with ``read()`` and ``close()``)."""
    o = prepare_out(out) if out is not None else None
    params = {
        "stage": 1,
        "live": setup.url,
        "plate": asdict(setup.plate),
        "plate_motion": {"kind": "still"},
        "rate": setup.rate,
    }
    n = int(round(setup.duration * setup.rate))
    world = teaching_world(arm, setup.plate, setup.rate)  # built and tared first: the operator's stream is live
    src = source or open_wrench_source(setup.url)
    assert world.sim is not None
    hand = LiveHand(arm, world.sim, src, n)
    session = TeachingSession.open(
        world, Stage1(arm, setup.gains), hand, n, journal=o / "demo.npz" if o else None, parameters=params
    )
    stats = session.run(realtime=realtime, progress=True, label="live teaching")
    k = session.log.n
    rec = Recording("stage1", setup.rate, {**session.arrays(), "hand": hand.wrench[:k].copy()}, params)
    fc = rec["f_contact"]
    metrics: dict[str, Any] = {
        "duration": rec.duration,
        "strokes": stroke_count(rec),
        "mean_force_in_strokes": float(fc[fc > 0.05].mean()) if (fc > 0.05).any() else 0.0,
        "planned_force": float("nan"),
        "peak_force": float(fc.max()),
        "hand_force_peak": float(np.linalg.norm(hand.wrench[:k, :3], axis=1).max()),
        "realtime_factor": stats.realtime_factor,
    }
    if o is not None:
        save(o / "demo.npz", rec)
        cols, dat = timeseries(arm, session.log)
        write_timeseries(o / "timeseries.csv", cols, dat)
        write_json(o / "metrics.json", {**metrics, "run": run_info("teach --ft", **params)})
        metrics["files"] = [str(o / f) for f in ("demo.npz", "timeseries.csv", "metrics.json")]
    return metrics
