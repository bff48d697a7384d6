"""``itech-arm apply | impedance | demo``: the application stage, the impedance study and the headline demo."""

from __future__ import annotations

import argparse
import math
from typing import Any

from itech_arm.cli import common


def register(sub: Any) -> None:
    """Add this group's subcommands."""
    p = sub.add_parser(
        "apply",
        help="write the taught task on a still or moving plate (adaptive hybrid control)",
        description="Replay a learned task (the output of `itech-arm learn`) with adaptive hybrid "
        "force/position control (Eq. 34-38): force control along the plate normal while writing, "
        "position control between letters, the plate's motion predicted from what the arm measured in "
        "contact. Nothing is known of the plate before the pen touches it: the pen approaches it compliantly. "
        "Every sample counts: the whole-run peak force, the first touch (its peak, closing speed and "
        "the computed bound), every later contact, the strokes' figures. Writes timeseries.csv "
        "(x z x_ref z_ref f_ref f_contact ...), metrics.json, fig9.png and force.png. Exit code 1 if any "
        "target is missed.",
    )
    p.add_argument("learned_dir", metavar="LEARNED_DIR", help="a learn run directory (or its learned.npz)")
    p.add_argument(
        "--plate",
        default="sine",
        metavar="MOTION",
        help="plate motion: still, sine (default), sines (two sinusoids) or FILE.csv (columns t [s], y [m]: "
        "a recorded normal motion, replayed)",
    )
    p.add_argument("--amplitude", type=float, default=0.030, metavar="M", help="sine amplitude (default 30 mm)")
    p.add_argument("--omega", type=float, default=2.0, metavar="RAD_S", help="sine frequency (default 2 rad/s)")
    p.add_argument("--phase", type=float, default=0.0, metavar="RAD", help="phase of the sine's velocity at t = 0")
    p.add_argument(
        "--probe",
        type=float,
        default=5.0,
        metavar="S",
        help="touch and follow the plate this long before the first stroke (default 5 s; 0: none)",
    )
    p.add_argument(
        "--update",
        choices=("predict", "eq38"),
        default="predict",
        help="reference update between letters: the surface predictor, or the paper's Eq. 38",
    )
    p.add_argument("--tilt", type=float, default=0.0, metavar="DEG", help="plate tilted about its vertical axis")
    p.add_argument(
        "--tilt-rate", type=float, default=0.0, metavar="DEG_S", help="plate tilting during the task (up to 20 deg)"
    )
    p.add_argument("--estimate-normal", action="store_true", help="estimate the plate normal from the force direction")
    p.add_argument("--seed", type=int, default=2, help="sensor noise and jitter seed")
    common.add_bus(p)
    common.add_out(p, "runs/apply", "timeseries.csv, metrics.json, fig9.png and force.png")
    common.add_realtime(p)
    common.add_backend(p)
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_apply)

    p = sub.add_parser(
        "impedance",
        help="the impedance study: a circle on a plate that starts and stops moving",
        description="First-order impedance control (Eq. 39-41) drawing a circle on the plate while it "
        "starts, moves sinusoidally and stops (Fig. 11-12). Writes timeseries.csv (x y z x_ref y_ref "
        "z_ref ...), metrics.json, fig11.png and fig12.png. Exit code 1 if the RMS target is missed.",
    )
    p.add_argument(
        "--plate", choices=("still", "sine"), default="sine",
        help="still, or sine: 30 mm at 2 rad/s from 4 s to 12 s (Fig. 12's start and stop)",
    )  # fmt: skip
    p.add_argument("--radius", type=float, default=0.04, metavar="M", help="the circle's radius (m)")
    p.add_argument("--period", type=float, default=4.0, metavar="S", help="time for one circle (s)")
    p.add_argument("--duration", type=float, default=16.0, metavar="S", help="length of the run (s)")
    p.add_argument("--stiffness", type=float, default=80.0, metavar="N_M", help="desired normal stiffness K")
    p.add_argument("--damping", type=float, default=40.0, metavar="NS_M", help="desired normal damping D")
    p.add_argument(
        "--rate", type=float, default=None, metavar="HZ",
        help="control rate (default 1000 Hz in the simulator, whose physics keeps 1 kHz; 200 Hz on hardware)",
    )  # fmt: skip
    common.add_out(p, "runs/impedance", "timeseries.csv, metrics.json, fig11.png and fig12.png")
    common.add_realtime(p)
    common.add_backend(p)
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_impedance)

    p = sub.add_parser(
        "demo",
        help="the whole paper in simulation: teach, learn, write on the moving plate, impedance",
        description="Teach the word with the virtual operator (stage 1), learn its force (stage 2), "
        "write it on the moving plate with hybrid control, draw the impedance circle; prints our "
        "figures beside the paper's and writes the plots and a rendered picture into --out.",
    )
    p.add_argument("--out", metavar="DIR", default="runs/demo", help="run directory (default runs/demo)")
    p.add_argument("--text", default="ITECH", help="the word to teach (default ITECH)")
    p.add_argument("--no-render", action="store_true", help="skip the rendered picture (no OpenGL needed)")
    common.add_backend(p)
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_demo)


def apply_rows(d: dict[str, Any]) -> list[list[Any]]:
    """The apply summary's table rows: every figure beside its target."""
    ft = d["first_touch"]
    tg = d["targets"]

    def mark(name: str) -> str:
        return "ok" if tg[name]["met"] else "MISSED"

    rows: list[list[Any]] = [
        ["strokes: in-plane RMS [mm]", d["inplane_rms_mm"], tg["inplane_rms_mm"]["limit"], mark("inplane_rms_mm")],
        [
            "strokes: force RMS [% of ref]",
            d["force_rms_error_pct"],
            tg["force_rms_error_pct"]["limit"],
            mark("force_rms_error_pct"),
        ],
        ["strokes: re-contact peak [x ref]", d["recontact_peak_ratio"], 2.0, mark("recontact_peak_ratio")],
        ["strokes: out of contact [s]", d["out_of_contact_s"], "-", ""],
        ["whole run: peak force [N]", d["peak_force_N"], tg["peak_force_N"]["limit"], mark("peak_force_N")],
        ["whole run: later contacts [x ref]", d["later_contact_peak_ratio"], 2.0, mark("later_contact_peak_ratio")],
        ["whole run: in-plane RMS [mm]", d["inplane_rms_all_mm"], "-", ""],
    ]
    if ft["touched"]:
        rows += [
            ["first touch: peak [N]", ft["peak_N"], 10.0, mark("first_touch_peak_N")],
            ["first touch: closing speed [mm/s]", ft["closing_speed_mm_s"], "-", ""],
            ["first touch: bound [N]", ft.get("bound_N", float("nan")), "-", ""],
            ["first touch: peak / bound", ft.get("bound_ratio", float("nan")), 1.5, mark("first_touch_bound_ratio")],
            ["first touch: approach [s]", ft["approach_s"], 10.0, mark("approach_s")],
        ]
    else:
        rows.append(["first touch", "never", "-", "MISSED"])
    sat = d["torque_saturation_s"]
    rows.append(["torque saturation [s], joints 1-6", " ".join(f"{x:.3f}" for x in sat), "-", ""])
    return rows


def figure_table(rows: list[list[Any]]) -> str:
    """Rows of (figure, ours, target, mark) as aligned text."""

    def cell(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.3f}" if abs(v) < 100 else f"{v:.1f}"
        return str(v)

    w = max(len(r[0]) for r in rows)
    cells = [[cell(x) for x in r[1:]] for r in rows]
    w1 = max(max(len(c[0]) for c in cells), 4)
    w2 = max(max(len(c[1]) for c in cells), 6)
    lines = [f"{'':{w}}  {'ours':>{w1}}  {'target':>{w2}}"]
    lines += [f"{r[0]:{w}}  {c[0]:>{w1}}  {c[1]:>{w2}}  {c[2]}".rstrip() for r, c in zip(rows, cells, strict=True)]
    return "\n".join(lines)


def cmd_apply(args: argparse.Namespace) -> int:
    from itech_arm.run.demo_file import load
    from itech_arm.tasks.apply import apply, missed_targets, plate_motion

    arm = common.load_arm(args)
    rec = load(args.learned_dir)
    if args.probe < 0:
        raise ValueError("--probe must not be negative")
    if not (-90.0 < args.tilt < 90.0) or not math.isfinite(args.tilt_rate):
        raise ValueError("--tilt must be within -90..90 deg and --tilt-rate a number")
    try:
        motion = plate_motion(args.plate, args.amplitude, args.omega, args.phase)
    except ValueError as e:
        raise ValueError(f"--plate: {e}") from None
    data = apply(
        arm,
        rec,
        motion=motion,
        probe=args.probe,
        reference_update=args.update,
        tilt=math.radians(args.tilt),
        tilt_rate=math.radians(args.tilt_rate),
        estimate_normal=args.estimate_normal,
        bus=common.bus_timing(args, args.seed),
        seed=args.seed,
        out=args.out,
        progress=not args.json,
        realtime=args.realtime,
        backend=common.backend(args),
    )

    def text(d: dict[str, Any]) -> str:
        lines = [
            f"hybrid control on a {d['plate']['kind']} plate ({d['strokes']} strokes, probe {d['probe_s']:g} s; "
            f"control {d['bus']['rate_hz']:g} Hz, F/T delay {d['bus']['ft_delay_ms']:g} ms, command delay "
            f"{d['bus']['command_delay_ms']:g} ms, jitter {d['bus']['jitter_ms']:g} ms):",
            figure_table(apply_rows(d)),
        ]
        missed = missed_targets(d)
        lines.append("every target met" if not missed else "missed: " + ", ".join(missed))
        lines += common.wrote(d)
        return "\n".join(lines)

    common.emit(args, data, text)
    return common.EXIT_OK if not missed_targets(data) else common.EXIT_FAILED


def cmd_impedance(args: argparse.Namespace) -> int:
    from itech_arm.tasks.impedance_circle import CircleSetup, impedance_run

    rate = args.rate or (200.0 if args.backend == "hardware" else 1000.0)
    setup = CircleSetup(
        args.plate, args.radius, args.period, args.duration, stiffness=args.stiffness, damping=args.damping, rate=rate
    )
    data = impedance_run(
        common.load_arm(args),
        setup,
        out=args.out,
        progress=not args.json,
        realtime=args.realtime,
        backend=common.backend(args),
    )

    def text(d: dict[str, Any]) -> str:
        lines = [
            f"impedance circle on a {d['plate']['kind']} plate: RMS error {d['rms_error_mm']:.3f} mm after the first "
            f"second (target 2 mm), max {d['max_error_mm']:.3f} mm; in contact {100 * d['contact_fraction']:.1f}%,"
            f" mean force {d['mean_force']:.2f} N"
        ]
        lines += common.wrote(d)
        return "\n".join(lines)

    common.emit(args, data, text)
    return common.EXIT_OK if data["rms_error_mm"] <= 2.0 else common.EXIT_FAILED


def cmd_demo(args: argparse.Namespace) -> int:
    from itech_arm.tasks.demo import demo, summary_table

    data = demo(
        common.load_arm(args),
        out=args.out,
        text=args.text,
        render=not args.no_render,
        progress=not args.json,
        backend=common.backend(args),
    )
    common.emit(args, data, summary_table)
    return common.EXIT_OK if data["targets_met"] else common.EXIT_FAILED
