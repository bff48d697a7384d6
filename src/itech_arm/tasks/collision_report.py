"""Collision studies: what they write (CSV, JSON) and plot (PNG)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.collision import (
    Detection,
)
from itech_arm.run.loop import Log
from itech_arm.run.rundir import run_info, save_figure, write_csv, write_json
from itech_arm.tasks.collision_sessions import Push

if TYPE_CHECKING:
    from itech_arm.tasks.collide import MonitorLog

FloatArray = NDArray[np.float64]


def write_monitor(
    o: Path,
    arm: Arm,
    log: Log,
    ml: MonitorLog,
    detections: Sequence[Detection],
    title: str,
    metrics: dict[str, Any],
    name: str = "collision",
) -> None:
    k = log.n
    cols = ["t"] + [f"q{i}" for i in range(1, 7)] + [f"tau{i}" for i in range(1, 7)]
    parts = [log.t[:k, None], log.q[:k], log.command[:k]]
    for label, arr in (
        ("r", ml.residual),
        ("r_unexplained", ml.unexplained),
        ("threshold", ml.threshold),
        ("tau_ext_true", ml.true_external),
        ("tau_ext_elsewhere_true", ml.true_elsewhere),
    ):
        cols += [f"{label}{i}" for i in range(1, 7)]
        parts.append(arr[:k])
    cols += ["obstacle_force", "push_force", "f_contact"]
    parts += [ml.obstacle_force[:k, None], ml.push_force[:k, None], log.contact_force[:k, None]]
    write_csv(o / "timeseries.csv", cols, np.hstack(parts))
    plot_monitor(o / f"{name}.png", log, ml, detections, title)
    write_json(o / "metrics.json", {**metrics, "run": run_info("sim collide", title=title)})


def plot_monitor(path: Path, log: Log, ml: MonitorLog, detections: Sequence[Detection], title: str) -> None:
    k = log.n
    t = log.t[:k]
    from itech_arm.run import plots

    fig, ax = plots.figure(7, 1, (11.0, 14.0))
    for j in range(6):
        a = ax[j, 0]
        a.plot(t, ml.true_elsewhere[:k, j], "k", lw=1.4, label="true external (off the pen)")
        a.plot(t, ml.unexplained[:k, j], "r", lw=0.8, label="observer r - sensor share")
        a.plot(t, ml.residual[:k, j], "c", lw=0.5, alpha=0.7, label="observer r")
        a.fill_between(t, -ml.threshold[:k, j], ml.threshold[:k, j], color="0.85", label="threshold band")
        for d in detections:
            a.axvline(d.t, color="m", lw=0.8, ls="--")
        a.set_ylabel(f"joint {j + 1} [Nm]")
        a.grid(True, alpha=0.3)
    ax[0, 0].legend(fontsize=7, loc="upper right", ncol=2)
    ax[0, 0].set_title(title + (f": {len(detections)} detection(s)" if detections else ": no detection"))
    b = ax[6, 0]
    b.plot(t, ml.obstacle_force[:k], "k", label="obstacle force (truth)")
    b.plot(t, ml.push_force[:k], "b", label="test push (truth)")
    b.plot(t, log.contact_force[:k], "g", lw=0.6, label="pen on plate (truth)")
    for d in detections:
        b.axvline(d.t, color="m", lw=0.8, ls="--")
    b.set_ylabel("force [N]")
    b.set_xlabel("time [s]")
    b.legend(fontsize=7)
    b.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def plot_tradeoff(rows: list[dict[str, Any]], path: Path) -> None:
    from itech_arm.run import plots

    fig, ax = plots.figure(1, 1, (7.5, 5.0))
    a = ax[0, 0]
    for key in dict.fromkeys((r["slow_speed"], r["window"]) for r in rows):
        rr = [r for r in rows if (r["slow_speed"], r["window"]) == key]
        a.plot(
            [r["false_alarms"] / r["quiet_minutes"] * 10 for r in rr],
            [100 * r["within_20ms"] / r["pushes"] for r in rr],
            "o-",
            label=f"joint slow below {key[0] * 1e3:g} mrad/s within {key[1] * 1e3:g} ms",
        )
        for r in rr:
            a.annotate(
                f"x{r['margin']:g}",
                (r["false_alarms"] / r["quiet_minutes"] * 10, 100 * r["within_20ms"] / r["pushes"]),
                fontsize=6,
            )
    a.set_xlabel("false alarms per 10 min of writing")
    a.set_ylabel("20 N pushes detected within 20 ms [%]")
    a.set_title("collision thresholds: calibration margin (labels) and slow band")
    a.grid(True, alpha=0.3)
    a.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)


def write_impacts(
    o: Path, m: dict[str, Any], log: Log, ml: MonitorLog, pushes: Sequence[Push], dets: Sequence[Detection]
) -> None:
    rows = np.array(
        [
            [p.t0, p.link, p.magnitude, p.angle, -p.local[2], np.nan if r["delay_ms"] is None else r["delay_ms"]]
            for p, r in zip(pushes, m["rows"], strict=True)
        ]
    )
    write_csv(o / "pushes.csv", ["t0", "link", "force_N", "angle_rad", "distance_m", "delay_ms"], rows)
    write_json(o / "metrics.json", {**m, "run": run_info("sim collide (impacts)")})
    from itech_arm.run import plots

    fig, ax = plots.figure(2, 1, (10.0, 7.5))
    a = ax[0, 0]
    d = rows[:, 5]
    ok = np.isfinite(d)
    a.hist(d[ok], bins=np.arange(0, max(25.0, float(np.nanmax(d)) if ok.any() else 25.0) + 1, 1.0), color="tab:blue")
    a.axvline(20.0, color="r", ls="--", label="target 20 ms")
    a.set_xlabel("detection delay [ms]")
    a.set_ylabel("pushes")
    a.set_title(
        f"{m['force_N']:g} N pushes on the upper arm and forearm: {m['within_20ms']}/{m['pushes']} detected "
        f"within 20 ms, {m['pushes'] - m['detected']} missed"
    )
    a.legend(fontsize=8)
    b = ax[1, 0]
    k = log.n
    t = log.t[:k]
    ratio = np.max(np.abs(ml.unexplained[:k]) / ml.threshold[:k], axis=1)
    b.plot(t, ratio, "k", lw=0.5, label="max over joints |r - sensor share| / threshold")
    b.plot(t, ml.push_force[:k] / m["force_N"], "b", lw=0.8, label="push on (scaled)")
    for det in dets:
        b.axvline(det.t, color="m", lw=0.5, ls="--")
    b.axhline(1.0, color="r", lw=0.8)
    b.set_yscale("log")
    b.set_ylim(1e-2, 1e2)
    b.set_xlabel("time [s]")
    b.legend(fontsize=7)
    b.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, o / "impacts.png")


def write_false_alarms(o: Path, m: dict[str, Any], log: Log, ml: MonitorLog, every: int = 10) -> None:
    k = log.n
    ratio = np.abs(ml.unexplained[:k]) / ml.threshold[:k]
    sl = slice(0, k, every)
    cols = ["t"] + [f"ratio{i}" for i in range(1, 7)] + ["f_contact"]
    write_csv(o / "timeseries.csv", cols, np.hstack([log.t[sl, None], ratio[sl], log.contact_force[sl, None]]))
    write_json(
        o / "metrics.json",
        {
            **m,
            "columns": {"ratio1..6": "|observer r - sensor share| / threshold per joint (alarm at 1), every 10 ms"},
            "run": run_info("sim collide (false alarms)"),
        },
    )
    from itech_arm.run import plots

    fig, ax = plots.figure(2, 1, (11.0, 6.5))
    a = ax[0, 0]
    t = log.t[:k]
    # the envelope per 1 s, so ten minutes stay readable
    w = 1000
    nb = k // w
    env = ratio[: nb * w].reshape(nb, w, 6).max(axis=1)
    for j in range(6):
        a.plot(np.arange(nb) + 0.5, env[:, j], lw=0.8, label=f"joint {j + 1}", **plots.curve_style(j))
    a.axhline(1.0, color="r", lw=1.0, label="alarm")
    a.set_ylabel("max |r - sensor| / threshold per s")
    a.set_title(
        f"{m['duration_s'] / 60:.1f} min of writing and moving without collisions: {m['false_alarms']} false alarm(s)"
    )
    a.legend(fontsize=7, ncol=7)
    a.grid(True, alpha=0.3)
    b = ax[1, 0]
    b.plot(t[::every], log.contact_force[:k:every], "g", lw=0.5)
    b.set_ylabel("pen on plate [N]")
    b.set_xlabel("time [s]")
    b.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, o / "false_alarms.png")
