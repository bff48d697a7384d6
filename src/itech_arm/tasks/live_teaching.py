"""Live teaching, as the paper did it: a person pushes a real ATI Net F/T sensor and the simulated arm follows
(stage 1 in simulation, the operator's wrench from UDP).

The sensor's reading is applied to the simulated pen as the operator's hand wrench (sensor frame to frame 0
through the simulated sensor's pose), so the simulated wrist sensor measures it together with any contact,
exactly as in simulated teaching. The loop is paced to the wall clock.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import urlparse

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.teaching import Stage1, Stage1Gains
from itech_arm.robot import State
from itech_arm.run.demo_file import Journal, Recording, journal_hook, save
from itech_arm.run.loop import Log, run
from itech_arm.run.rundir import prepare_out, run_info, write_json
from itech_arm.run.timeseries import timeseries, write_timeseries
from itech_arm.sim import PlateConfig, SceneConfig, SimRobot

FloatArray = NDArray[np.float64]


class WrenchSource(Protocol):
    """Anything that gives the latest wrench ``[fx, fy, fz, tx, ty, tz]`` (N, Nm) in its own frame."""

    def read(self) -> FloatArray: ...

    def close(self) -> None: ...


def parse_ft_url(url: str) -> tuple[str, int]:
    """``udp://HOST[:PORT]`` -> (host, port); the Net F/T's RDT port 49152 by default.

    >>> parse_ft_url("udp://192.168.1.1")
    ('192.168.1.1', 49152)
    """
    u = urlparse(url)
    if u.scheme != "udp" or not u.hostname:
        raise ValueError(f"--ft {url!r}: expected udp://HOST[:PORT]")
    return u.hostname, u.port or 49152


def open_wrench_source(url: str) -> WrenchSource:
    """The Net F/T client of the hardware backend, streaming from ``url`` (its software bias taken at start,
    with the sensor unloaded)."""
    from itech_arm.hardware.netft import NetFT

    host, port = parse_ft_url(url)
    ft = NetFT(host, port)
    try:
        ft.start()
        ft.bias()
    except BaseException:
        ft.close()
        raise
    return ft


def teach_live(
    arm: Arm,
    url: str,
    *,
    plate: PlateConfig | None = None,
    duration: float = 30.0,
    rate: float = 1000.0,
    gains: Stage1Gains | None = None,
    out: str | Path | None = None,
    source: WrenchSource | None = None,
    realtime: bool = True,
) -> dict[str, Any]:
    """Stage 1 with a live operator: ``duration`` seconds, the wrench from the Net F/T at ``url``."""
    plate = plate or PlateConfig()
    src = source or open_wrench_source(url)
    sim = SimRobot(arm, SceneConfig(plate=plate), control_rate=rate, q0=arm.home)
    ctrl = Stage1(arm, gains)
    n = int(round(duration * rate))
    log = Log.allocate(n)
    hand = np.zeros((n, 6))
    sensor = arm.model.getFrameId("ft_sensor")
    model, data = arm.model, arm.model.createData()
    import pinocchio as pin

    def before(k: int, s: State) -> None:
        w = src.read()
        pin.framesForwardKinematics(model, data, s.q)
        T = data.oMf[sensor]
        f0, t0 = T.rotation @ w[:3], T.rotation @ w[3:]
        hand[k, :3], hand[k, 3:] = f0, t0
        sim.apply_hand_wrench(f0, t0, T.translation)

    params = {"stage": 1, "live": url, "plate": asdict(plate), "plate_motion": {"kind": "still"}, "rate": rate}
    journal = None
    o = None
    if out is not None:
        o = prepare_out(out)
        journal = Journal(o / "demo.npz", {"kind": "stage1", "rate": rate, "parameters": params})

    after = journal_hook(journal, log, every=int(rate))

    try:
        stats = run(
            sim, ctrl, n, log=log, before=before, after=after, realtime=realtime, progress=True, label="live teaching"
        )
    finally:
        src.close()
        if journal is not None:
            journal.close()
    k = log.n
    arrays = {
        "t": log.t[:k].copy(),
        "q": log.q[:k].copy(),
        "qd": log.qd[:k].copy(),
        "wrench": log.wrench[:k].copy(),
        "f_contact": log.contact_force[:k].copy(),
        "plate_y": log.plate_y[:k].copy(),
        "hand": hand[:k].copy(),
    }
    rec = Recording("stage1", rate, arrays, params)
    fc = rec["f_contact"]
    metrics: dict[str, Any] = {
        "duration": rec.duration,
        "strokes": 0,
        "mean_force_in_strokes": float(fc[fc > 0.05].mean()) if (fc > 0.05).any() else 0.0,
        "planned_force": float("nan"),
        "peak_force": float(fc.max()),
        "hand_force_peak": float(np.linalg.norm(hand[:k, :3], axis=1).max()),
        "realtime_factor": stats.realtime_factor,
    }
    if o is not None:
        save(o / "demo.npz", rec)
        cols, dat = timeseries(arm, log)
        write_timeseries(o / "timeseries.csv", cols, dat)
        write_json(o / "metrics.json", {**metrics, "run": run_info("teach --ft", **params)})
        metrics["files"] = [str(o / f) for f in ("demo.npz", "timeseries.csv", "metrics.json")]
    return metrics
