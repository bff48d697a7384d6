"""``itech-arm demo``: the whole paper in simulation, in one go.

1. teach the word with the virtual operator (stage 1, Eq. 29);
2. learn its contact force by stiff replay (stage 2, Eq. 30-33) at the nominal stiffness K = 1, and at K = 0.1;
3. write it on the plate moving sinusoidally (30 mm, 2 rad/s) with adaptive hybrid control (Eq. 34-38);
4. draw the impedance circle on a plate that starts and stops moving (Eq. 39-41);
5. print our figures beside the paper's, and write the plots and a rendered picture of the arm writing.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from itech_arm.arm import Arm
from itech_arm.run.backend import Backend
from itech_arm.run.rundir import prepare_out, run_info, write_json
from itech_arm.tasks.apply import ApplySetup, apply, missed_targets
from itech_arm.tasks.demonstrations import word
from itech_arm.tasks.impedance_circle import CircleSetup, impedance_run
from itech_arm.tasks.two_stage import LearnSetup, TeachSetup, learn, teach


@dataclass(frozen=True)
class DemoSetup:
    """The demo: the word taught (any text of the Hershey face), and whether to render the picture of the arm
    writing (OpenGL). Checked when made."""

    text: str = "ITECH"
    render: bool = True

    def __post_init__(self) -> None:
        if not self.text.strip():
            raise ValueError("the demo's word must not be empty")


def demo(
    arm: Arm,
    setup: DemoSetup | None = None,
    *,
    out: str | Path,
    progress: bool = False,
    backend: Backend | None = None,
) -> dict[str, Any]:
    """Run the demo (teach, learn at K = 1 and 0.1, apply on the moving plate, the impedance circle) on
    ``backend`` (default: the simulator with realistic sensing); returns the summary (also written to
    ``out/summary.json``)."""
    setup = setup or DemoSetup()
    text = setup.text
    o = prepare_out(out)
    t0 = time.perf_counter()
    b = backend
    rec1, m1 = teach(arm, TeachSetup(word(text)), out=o / "teach", progress=progress, backend=b)
    learned, m2 = learn(arm, rec1, LearnSetup(K=1.0), out=o / "learn", progress=progress, backend=b)
    _, m2b = learn(arm, rec1, LearnSetup(K=0.1), out=o / "learn_K0.1", progress=progress, backend=b)
    m3 = apply(arm, learned, ApplySetup(probe=5.0), out=o / "apply", progress=progress, backend=b)
    m4 = impedance_run(arm, CircleSetup(plate="sine"), out=o / "impedance", progress=progress, backend=b)
    files = [
        str(o / "teach" / "stage1.png"),
        str(o / "learn" / "learning.png"),
        str(o / "apply" / "fig9.png"),
        str(o / "apply" / "force.png"),
        str(o / "impedance" / "fig12.png"),
    ]
    if setup.render:
        files.append(str(_picture(arm, o)))
    rows = [
        [
            "stage 1: operator's peak force [N]",
            "10-15 to back-drive by hand",
            _known(m1["hand_force_peak"], "{:.1f} (active guiding)"),
        ],
        ["stage 2: learned-force error, K = 0.1", "4%", _known(m2b["mean_relative_error"], "{:.2%}")],
        ["stage 2: learned-force error, K = 1", "falls as K rises", _known(m2["mean_relative_error"], "{:.2%}")],
        ["hybrid, moving plate: in-plane RMS", "small (Fig. 9)", f"{m3['inplane_rms_mm']:.3f} mm (target 1 mm)"],
        [
            "hybrid, moving plate: force RMS",
            "not given",
            f"{m3['force_rms_error_pct']:.1f}% (target 10%); whole run {m3['force_rms_error_all_pct']:.1f}%",
        ],
        [
            "hybrid, moving plate: re-contact peak",
            "spikes with P, none with PD",
            f"{m3['recontact_peak_ratio']:.2f}x ref (target 2x)",
        ],
        [
            "hybrid, whole run: peak contact force",
            "not given",
            f"{m3['peak_force_N']:.1f} N at {m3['peak_force_time_s']:.2f} s (target {_limit(m3, 'peak_force_N')} N)",
        ],
        [
            "hybrid, whole run: first touch",
            "not given",
            _first_touch(m3),
        ],
        [
            "hybrid, whole run: later contacts",
            "not given",
            f"{m3['later_contact_peak_ratio']:.2f}x ref (target 2x)",
        ],
        ["impedance circle: RMS after 1 s", "small (Fig. 12)", f"{m4['rms_error_mm']:.3f} mm (target 2 mm)"],
    ]
    missed = [f"apply: {name}" for name in missed_targets(m3)]
    if m2["mean_relative_error"] is None:
        missed.append("stage 2: learned-force error at K = 1 not measured (it needs the true contact force)")
    elif not m2["mean_relative_error"] <= 0.04:
        missed.append("stage 2: learned-force error at K = 1 (target 4%)")
    if not m4["rms_error_mm"] <= 2.0:
        missed.append("impedance: RMS error (target 2 mm)")
    summary: dict[str, Any] = {
        "word": text,
        "backend": (backend or Backend()).as_dict(),
        "rows": [{"figure": r[0], "paper": r[1], "ours": r[2]} for r in rows],
        "stage1": m1,
        "stage2": m2,
        "stage2_K0.1": m2b,
        "apply": m3,
        "impedance": m4,
        "wall_time_s": time.perf_counter() - t0,
        "files": files,
        "missed": missed,
        "targets_met": not missed,
    }
    write_json(o / "summary.json", {**summary, "run": run_info("demo", text=text)})
    return summary


def summary_table(d: dict[str, Any]) -> str:
    """The demo's summary as a text table."""
    w0 = max(len(r["figure"]) for r in d["rows"])
    w1 = max(len(r["paper"]) for r in d["rows"])
    lines = [
        f"itech-arm demo: the word {d['word']!r} taught, learned and written on the moving plate "
        f"({d['wall_time_s']:.0f} s)",
        "",
        f"{'':{w0}}  {'paper':{w1}}  ours",
        f"{'-' * w0}  {'-' * w1}  {'-' * 30}",
    ]
    lines += [f"{r['figure']:{w0}}  {r['paper']:{w1}}  {r['ours']}" for r in d["rows"]]
    lines += ["", "every target met" if d["targets_met"] else "MISSED: " + "; ".join(d["missed"]), ""]
    return "\n".join(lines)  # (the "wrote FILES" line is the command's, after this table)


def _known(value: float | None, fmt: str) -> str:
    """A figure, or why there is none (on hardware the figures that need the simulator's truth are None).

    >>> _known(0.0123, "{:.2%}"), _known(None, "{:.2%}")
    ('1.23%', 'not known (no truth on hardware)')
    """
    return "not known (no truth on hardware)" if value is None else fmt.format(value)


def _limit(m: dict[str, Any], name: str) -> str:
    return f"{m['targets'][name]['limit']:g}"


def _first_touch(m: dict[str, Any]) -> str:
    ft = m["first_touch"]
    if not ft["touched"]:
        return "never touched the plate"
    return (
        f"{ft['peak_N']:.1f} N at {ft['closing_speed_mm_s']:.0f} mm/s, bound {ft['bound_N']:.1f} N "
        f"(target 10 N, 1.5x bound)"
    )


def _picture(arm: Arm, o: Path) -> Path:
    """The arm at the end of the moving-plate run, with the ink it left on the plate."""
    from itech_arm.run.rundir import read_csv
    from itech_arm.run.timeseries import BASE_COLUMNS  # noqa: F401 - the columns are documented there
    from itech_arm.run.video import render_still
    from itech_arm.sim import SceneConfig

    cols, data = read_csv(o / "apply" / "timeseries.csv")
    idx = {c: i for i, c in enumerate(cols)}
    ink = data[:, idx["f_contact"]] > 0.05
    P = data[:, [idx["x"], idx["y"], idx["z"]]]
    plate_y = data[:, idx["plate_y"]]
    # the ink sits on the plate: draw it where the plate is at the end, so the word reads on its surface
    P_ink = P[ink].copy()
    P_ink[:, 1] += plate_y[-1] - plate_y[ink] - 0.0015  # a hair in front of the surface, so it shows
    k = int(np.flatnonzero(ink)[-1]) if ink.any() else len(data) - 1
    q = data[k, [idx[f"q{i}"] for i in range(1, 7)]]
    return render_still(
        arm, SceneConfig(), q, o / "arm_writing.png", plate_y=float(plate_y[k]), trace=P_ink[::3], camera="writer"
    )
