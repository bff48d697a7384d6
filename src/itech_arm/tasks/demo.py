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
from itech_arm.tasks.impedance_circle import CircleSetup, circle_missed, impedance_run
from itech_arm.tasks.ranges import RATE
from itech_arm.tasks.two_stage import LearnSetup, TeachSetup, learn, teach


@dataclass(frozen=True)
class DemoSetup:
    """The demo: the word taught (any text of the Hershey face), whether to render the picture of the arm
    writing (OpenGL), and the control rate of every stage (Hz; None: 1 kHz, the paper's, or on the hil backend
    the fastest rate its line carries, :func:`hil_rate`). Checked when made."""

    text: str = "ITECH"
    render: bool = True
    rate: float | None = None

    def __post_init__(self) -> None:
        if not self.text.strip():
            raise ValueError("the demo's word must not be empty")
        if self.rate is not None:
            RATE.check(self.rate, "the demo's control rate")
            if abs(1000.0 / self.rate - round(1000.0 / self.rate)) > 1e-9:
                raise ValueError(
                    f"the demo's control rate must divide 1000 Hz (1000, 500, 250, ...), got {self.rate:g}"
                )


def hil_rate(carried: float, watchdog_s: float = 0.0) -> float:
    """The fastest whole control rate (Hz) that divides 1 kHz (the physics' step) and keeps within 90% of the
    cycles per second a line carried (``carried``), and at which a task accepts drives commissioned with a
    ``watchdog_s`` watchdog (:func:`~itech_arm.run.backend.accepted_watchdog`: the hil stack's 500 ms serves up
    to 100 Hz); at least 20 Hz.

    >>> hil_rate(300.0), hil_rate(31.0), hil_rate(5.0), hil_rate(165.0, watchdog_s=0.5)
    (250.0, 25.0, 20.0, 100.0)
    """
    from itech_arm.run.backend import accepted_watchdog

    for n in (1, 2, 4, 5, 8, 10, 20, 25, 40):
        if 1000.0 / n <= 0.9 * carried and watchdog_s <= accepted_watchdog(1000.0 / n):
            return 1000.0 / n
    return 20.0


def _given(x: Any) -> Any:
    """A stage's input, which the stage before it produced (:class:`_Stages` runs nothing whose input failed)."""
    assert x is not None
    return x


class _Stages:
    """The demo's stages run in turn; one that fails is recorded (its error) and those that need it are skipped,
    so the summary still says how far the run got."""

    def __init__(self) -> None:
        self.failed: dict[str, str] = {}

    def run(self, name: str, needs: tuple[str, ...], f: Any) -> Any:
        missing = [n for n in needs if n in self.failed]
        if missing:
            self.failed[name] = f"not run: {missing[0]} failed"
            return None
        try:
            return f()
        except (OSError, RuntimeError, ValueError) as exc:  # a failed run (a refusal, an emergency stop)
            self.failed[name] = f"{type(exc).__name__}: {exc}"
            return None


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
    ``out/summary.json``). A stage that fails is recorded in the summary (``failed``) and the stages that need
    its output are skipped."""
    setup = setup or DemoSetup()
    text = setup.text
    o = prepare_out(out)
    t0 = time.perf_counter()
    b = backend
    line: dict[str, Any] | None = None
    rate = setup.rate
    if b is not None and b.hil is not None:
        carried = b.hil.probe()
        rate = rate or hil_rate(carried, b.hil.line.watchdog_ms / 1e3)
        line = {**b.hil.line.as_dict(), "carried_hz": carried, "rate": rate, "started_s": b.hil.started_s}
    rate = rate or 1000.0
    st = _Stages()
    r1 = st.run(
        "teach",
        (),
        lambda: teach(arm, TeachSetup(word(text), rate=rate), out=o / "teach", progress=progress, backend=b),
    )
    rec1, m1 = r1 if r1 is not None else (None, None)
    r2 = st.run(
        "learn", ("teach",),
        lambda: learn(arm, _given(rec1), LearnSetup(K=1.0), out=o / "learn", progress=progress, backend=b),
    )  # fmt: skip
    learned, m2 = r2 if r2 is not None else (None, None)
    r2b = st.run(
        "learn_K0.1", ("teach",),
        lambda: learn(arm, _given(rec1), LearnSetup(K=0.1), out=o / "learn_K0.1", progress=progress, backend=b),
    )  # fmt: skip
    m2b = r2b[1] if r2b is not None else None
    m3 = st.run(
        "apply", ("learn",),
        lambda: apply(arm, _given(learned), ApplySetup(probe=5.0), out=o / "apply", progress=progress, backend=b),
    )  # fmt: skip
    m4 = st.run(
        "impedance", (),
        lambda: impedance_run(
            arm, CircleSetup(plate="sine", rate=rate), out=o / "impedance", progress=progress, backend=b
        ),
    )  # fmt: skip
    files = [
        str(o / f)
        for f, stage in (
            ("teach/stage1.png", m1),
            ("learn/learning.png", m2),
            ("apply/fig9.png", m3),
            ("apply/force.png", m3),
            ("impedance/fig12.png", m4),
        )
        if stage is not None
    ]
    if setup.render and m3 is not None:
        files.append(str(_picture(arm, o)))

    def row(figure: str, paper: str, m: dict[str, Any] | None, stage: str, ours: Any) -> list[str]:
        return [figure, paper, ours(m) if m is not None else f"failed ({st.failed[stage]})"]

    rows = [
        row(
            "stage 1: operator's peak force [N]", "10-15 to back-drive by hand", m1, "teach",
            lambda m: _known(m["hand_force_peak"], "{:.1f} (active guiding)"),
        ),
        row(
            "stage 2: learned-force error, K = 0.1", "4%", m2b, "learn_K0.1",
            lambda m: _known(m["mean_relative_error"], "{:.2%}"),
        ),
        row(
            "stage 2: learned-force error, K = 1", "falls as K rises", m2, "learn",
            lambda m: _known(m["mean_relative_error"], "{:.2%}"),
        ),
        row(
            "hybrid, moving plate: in-plane RMS", "small (Fig. 9)", m3, "apply",
            lambda m: f"{m['inplane_rms_mm']:.3f} mm (target 1 mm)",
        ),
        row(
            "hybrid, moving plate: force RMS", "not given", m3, "apply",
            lambda m: f"{m['force_rms_error_pct']:.1f}% (target 10%); whole run {m['force_rms_error_all_pct']:.1f}%",
        ),
        row(
            "hybrid, moving plate: re-contact peak", "spikes with P, none with PD", m3, "apply",
            lambda m: f"{m['recontact_peak_ratio']:.2f}x ref (target 2x)",
        ),
        row(
            "hybrid, whole run: peak contact force", "not given", m3, "apply",
            lambda m: f"{m['peak_force_N']:.1f} N at {m['peak_force_time_s']:.2f} s (target {_limit(m, 'peak_force_N')} N)",  # noqa: E501
        ),
        row("hybrid, whole run: first touch", "not given", m3, "apply", _first_touch),
        row(
            "hybrid, whole run: later contacts", "not given", m3, "apply",
            lambda m: f"{m['later_contact_peak_ratio']:.2f}x ref (target 2x)",
        ),
        row(
            "impedance circle: RMS after 1 s", "small (Fig. 12)", m4, "impedance",
            _circle,
        ),
    ]  # fmt: skip
    if line is not None:  # the bus figures: what the line carried while each stage ran
        for name, m in (("teach", m1), ("learn", m2), ("apply", m3), ("impedance", m4)):
            rows.append(row(f"line: {name}", "not given", m, name, lambda m: _line(m, float(rate))))
    missed = [f"{name}: {why}" for name, why in st.failed.items()]
    if m3 is not None:
        missed += [f"apply: {name}" for name in missed_targets(m3)]
    if m2 is not None:
        if m2["mean_relative_error"] is None:
            missed.append("stage 2: learned-force error at K = 1 not measured (it needs the true contact force)")
        elif not m2["mean_relative_error"] <= 0.04:
            missed.append("stage 2: learned-force error at K = 1 (target 4%)")
    if m4 is not None:
        missed += [f"impedance: {name}" for name in circle_missed(m4)]
    summary: dict[str, Any] = {
        "word": text,
        "backend": (backend or Backend()).as_dict(),
        "rate": rate,
        "line": line,
        "rows": [{"figure": r[0], "paper": r[1], "ours": r[2]} for r in rows],
        "stage1": m1,
        "stage2": m2,
        "stage2_K0.1": m2b,
        "apply": m3,
        "impedance": m4,
        "failed": st.failed,
        "wall_time_s": time.perf_counter() - t0,
        "files": files,
        "missed": missed,
        "targets_met": not missed,
    }
    write_json(o / "summary.json", {**summary, "run": run_info("demo", text=text, rate=rate)})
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
    line = d.get("line")
    if line:
        gap = "t3.5 1.75 ms" if line["gap_ms"] is None else f"gap {line['gap_ms']:g} ms"
        lines += [
            "",
            f"hardware in the loop: the line ({line['baud']} baud, {gap}) carried {line['carried_hz']:.0f} full "
            f"cycles/s when probed; every stage ran at {d['rate']:g} Hz. The controllers are tuned for 1 kHz; in the "
            "simulator's bus model the demo meets its targets at 100 Hz without delay. On the bus the FC23 cycle "
            "delays a command one period, the read-write cycle (where its two exchanges fit the period) a read's "
            "tail and a write; stage 2, the application and the impedance circle are told the delays the robot "
            "measured (in the simulator's bus model stage 2 and the circle meet their targets at 100-125 Hz with a "
            "period of delay; through the stack the application's first touch stays within 10 N with the "
            "read-write cycle's 7 ms of delay, not with the FC23 cycle's 12 ms, and only where the plate meets "
            "the pen at about 40 mm/s, as this demo's does: over the plate's phases the first touch peaks at "
            "10-22 N at 100 Hz, 8-17 N at 250 Hz and 5-11 N at 1 kHz: README, issue 12 section; "
            "docs/hardware.md section 9).",
        ]
    lines += ["", "every target met" if d["targets_met"] else "MISSED: " + "; ".join(d["missed"]), ""]
    return "\n".join(lines)  # (the "wrote FILES" line is the command's, after this table)


def _circle(m: dict[str, Any]) -> str:
    """The circle's row: its targets' figures after the first second, and the whole run's beside them."""
    w = m["whole_run"]
    return (
        f"{m['rms_error_mm']:.3f} mm (target 2 mm); in contact {100 * m['contact_fraction']:.1f}% (95%); whole run "
        f"{w['rms_error_mm']:.3f} mm, in contact {100 * w['contact_fraction']:.1f}%"
    )


def _known(value: float | None, fmt: str) -> str:
    """A figure, or why there is none (on hardware the figures that need the simulator's truth are None).

    >>> _known(0.0123, "{:.2%}"), _known(None, "{:.2%}")
    ('1.23%', 'not known (no truth on hardware)')
    """
    return "not known (no truth on hardware)" if value is None else fmt.format(value)


def _line(m: dict[str, Any], rate: float) -> str:
    """What the line carried in a stage: the control rate achieved against the rate asked, the exchange's
    median and 99th percentile, the cycles with a failed transaction; the robot's cycle and the loop's delay from
    a state to its command (the encoders' age and the command's, measured over the stage), and what the
    controllers were told of it.

    >>> _line({"realtime_factor": 0.9, "line": {"exchange_ms_median": 7.0, "exchange_ms_p99": 9.0,
    ...     "missed_cycles": 0, "timing": {"cycle": "fc23", "encoder_delay_ms": 4.0, "command_delay_ms": 7.5},
    ...     "told": None}}, 100.0)
    '90.0 of 100 Hz, exchange 7.0 / 9.0 ms (median / p99), 0 missed cycles; fc23, delay 11.5 ms, told none'
    """
    f = m.get("line") or {}
    carried = rate * float(m.get("realtime_factor") or 0.0)
    ex = f.get("exchange_ms_median")
    lat = f"exchange {ex:.1f} / {f['exchange_ms_p99']:.1f} ms (median / p99)" if ex is not None else "no exchanges"
    out = f"{carried:.1f} of {rate:g} Hz, {lat}, {f.get('missed_cycles', 0)} missed cycles"
    tm = f.get("timing")
    if tm:
        told = f.get("told")
        said = (
            "none"
            if not told
            else f"{told['encoder_delay_ms'] + told['command_delay_ms'] + told['jitter_ms'] / 2:.1f} ms"
        )
        out += f"; {tm['cycle']}, delay {tm['encoder_delay_ms'] + tm['command_delay_ms']:.1f} ms, told {said}"
    return out


def _limit(m: dict[str, Any], name: str) -> str:
    return f"{m['targets'][name]['limit']:g}"


def _first_touch(m: dict[str, Any]) -> str:
    """The demo's first-touch row: the peak, its closing speed and its one-period bound, and, where the loop's
    delays make its whole reaction longer than a period, the bound at that reaction (full braking after it).

    >>> ft = {"touched": True, "peak_N": 9.8, "closing_speed_mm_s": 41.0, "bound_N": 8.1, "bound_reaction_ms": 10.0}
    >>> _first_touch({"first_touch": {**ft, "bound_at_delay_N": 10.9, "bound_at_delay_reaction_ms": 17.2}})
    "9.8 N at 41 mm/s, bound 8.1 N (target 10 N, 1.5x bound); braking fully after the loop's 17 ms reaction: 10.9 N"
    >>> _first_touch({"first_touch": {**ft, "bound_at_delay_N": 8.1, "bound_at_delay_reaction_ms": 10.0}})
    '9.8 N at 41 mm/s, bound 8.1 N (target 10 N, 1.5x bound)'
    """
    ft = m["first_touch"]
    if not ft["touched"]:
        return "never touched the plate"
    out = (
        f"{ft['peak_N']:.1f} N at {ft['closing_speed_mm_s']:.0f} mm/s, bound {ft['bound_N']:.1f} N "
        f"(target 10 N, 1.5x bound)"
    )
    late, reaction = ft.get("bound_at_delay_N"), ft.get("bound_at_delay_reaction_ms", 0.0)
    if late is not None and reaction > ft.get("bound_reaction_ms", 0.0) + 0.5:  # a loop with delays beyond its period
        out += f"; braking fully after the loop's {reaction:.0f} ms reaction: {late:.1f} N"
    return out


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
