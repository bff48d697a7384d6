"""``itech-arm apply | impedance | demo``: the application stage, the impedance study and the headline demo."""

from __future__ import annotations

import argparse
import math
from typing import Any

from itech_arm.cli import common
from itech_arm.tasks.ranges import (
    CIRCLE_PERIOD,
    CIRCLE_RADIUS,
    DESIRED_DAMPING,
    DESIRED_STIFFNESS,
    IMPEDANCE_DURATION,
    PLATE_AMPLITUDE,
    PLATE_FREQUENCY,
    PLATE_PHASE,
    PROBE,
    RATE,
    SEED,
    TILT,
    TILT_RATE,
)

REFERENCE_UPDATES = ("predict", "eq38")  # tasks.apply.REFERENCE_UPDATES (not imported here: start-up stays short)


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
    p.add_argument(
        "--amplitude", type=common.number(PLATE_AMPLITUDE, "plate sine amplitude"), default=0.030, metavar="M",
        help="the plate's sine amplitude (m)",
    )  # fmt: skip
    p.add_argument(
        "--omega", type=common.number(PLATE_FREQUENCY, "plate sine frequency"), default=2.0, metavar="RAD_S",
        help="the plate's sine frequency (rad/s)",
    )  # fmt: skip
    p.add_argument(
        "--phase", type=common.number(PLATE_PHASE, "plate sine phase"), default=0.0, metavar="RAD",
        help="phase of the sine's velocity at t = 0 (rad)",
    )  # fmt: skip
    p.add_argument(
        "--probe", type=common.number(PROBE, "probe duration"), default=5.0, metavar="S",
        help="touch and follow the plate this long before the first stroke (s; 0: none)",
    )  # fmt: skip
    p.add_argument(
        "--update",
        choices=REFERENCE_UPDATES,
        default="predict",
        help="reference update between letters: the surface predictor, or the paper's Eq. 38",
    )
    p.add_argument(
        "--tilt", type=common.number(TILT, "plate tilt"), default=0.0, metavar="DEG",
        help="plate tilted about its vertical axis (deg)",
    )  # fmt: skip
    p.add_argument(
        "--tilt-rate", type=common.number(TILT_RATE, "plate tilt rate"), default=0.0, metavar="DEG_S",
        help="plate tilting during the task, up to 20 deg (deg/s)",
    )  # fmt: skip
    p.add_argument("--estimate-normal", action="store_true", help="estimate the plate normal from the force direction")
    p.add_argument(
        "--no-rebias", dest="rebias", action="store_false",
        help="leave the wrist sensor's drift since its tare in the force the controller feels (default: its zero "
        "re-measured whenever the pen hangs free between letters)",
    )  # fmt: skip
    p.add_argument(
        "--seed", type=common.number(SEED, "seed"), default=2, metavar="N", help="sensor noise and jitter seed"
    )
    common.add_bus(p)
    common.add_out(p, "runs/apply", "timeseries.csv, metrics.json, fig9.png and force.png")
    common.add_realtime(p)
    common.add_backend(p)
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_apply)
    common.add_view(p)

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
    p.add_argument(
        "--radius", type=common.number(CIRCLE_RADIUS, "circle radius"), default=0.04, metavar="M",
        help="the circle's radius (m)",
    )  # fmt: skip
    p.add_argument(
        "--period", type=common.number(CIRCLE_PERIOD, "circle period"), default=4.0, metavar="S",
        help="time for one circle (s)",
    )  # fmt: skip
    p.add_argument(
        "--duration", type=common.number(IMPEDANCE_DURATION, "run length"), default=16.0, metavar="S",
        help="length of the run (s)",
    )  # fmt: skip
    p.add_argument(
        "--stiffness", type=common.number(DESIRED_STIFFNESS, "desired normal stiffness"), default=80.0,
        metavar="N_M", help="desired normal stiffness K (N/m)",
    )  # fmt: skip
    p.add_argument(
        "--damping", type=common.number(DESIRED_DAMPING, "desired normal damping"), default=40.0,
        metavar="NS_M", help="desired normal damping D (N s/m)",
    )  # fmt: skip
    p.add_argument(
        "--rate", type=common.number(RATE, "control rate"), default=None, metavar="HZ",
        help="control rate (default 1000 Hz in the simulator, whose physics keeps 1 kHz; 200 Hz on hardware)",
    )  # fmt: skip
    common.add_bus(p, rate=False)
    common.add_out(p, "runs/impedance", "timeseries.csv, metrics.json, fig11.png and fig12.png")
    common.add_realtime(p)
    common.add_backend(p)
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_impedance)
    common.add_view(p)

    p = sub.add_parser(
        "demo",
        help="the whole paper in simulation (or through the hardware stack): teach, learn, write on the moving "
        "plate, impedance",
        description="Teach the word with the virtual operator (stage 1), learn its force (stage 2), "
        "write it on the moving plate with hybrid control, draw the impedance circle; prints our "
        "figures beside the paper's and writes the plots and a rendered picture into --out.",
    )
    p.add_argument("--out", metavar="DIR", default="runs/demo", help="run directory (default runs/demo)")
    p.add_argument("--text", default="ITECH", help="the word to teach (default ITECH)")
    p.add_argument("--no-render", action="store_true", help="skip the rendered picture (no OpenGL needed)")
    p.add_argument(
        "--rate", type=float, metavar="HZ",
        help="control rate of every stage, a divisor of 1000 Hz (default 1000; with --backend hil the fastest "
        "rate the line carries, measured when the stack is up)",
    )  # fmt: skip
    common.add_backend(p)
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_demo)
    common.add_view(p)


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
        ["whole run: force RMS [% of ref]", d.get("force_rms_error_all_pct", float("nan")), "-", ""],
    ]
    if ft["touched"]:
        rows += [
            ["first touch: peak [N]", ft["peak_N"], 10.0, mark("first_touch_peak_N")],
            ["first touch: closing speed [mm/s]", ft["closing_speed_mm_s"], "-", ""],
            ["first touch: bound [N]", ft.get("bound_N", float("nan")), "-", ""],
            *(
                [["first touch: bound at the loop's delays [N]", ft["bound_at_delay_N"], "-", ""]]
                if "bound_at_delay_N" in ft
                else []
            ),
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
    from itech_arm.tasks.apply import ApplySetup, apply, missed_targets, plate_motion

    arm = common.load_arm(args)
    rec = load(args.learned_dir)
    try:
        motion = plate_motion(args.plate, args.amplitude, args.omega, args.phase)
    except ValueError as e:
        raise common.UsageError(f"--plate {args.plate}: {e}") from None
    setup = ApplySetup(
        motion,
        probe=args.probe,
        reference_update=args.update,
        tilt=math.radians(args.tilt),
        tilt_rate=math.radians(args.tilt_rate),
        estimate_normal=args.estimate_normal,
        bus=common.bus_timing(args, args.seed),
        seed=args.seed,
        rebias=args.rebias,
    )
    data = apply(
        arm, rec, setup, out=args.out, progress=not args.json, realtime=args.realtime, backend=common.backend(args)
    )

    def lines(d: dict[str, Any]) -> list[str]:
        bus = d["bus"]
        missed = missed_targets(d)
        return [
            f"hybrid control on a {d['plate']['kind']} plate ({common.plural(d['strokes'], 'stroke')}, probe "
            f"{d['probe_s']:g} s; control {bus['rate_hz']:g} Hz, F/T delay {bus['ft_delay_ms']:g} ms, command delay "
            f"{bus['command_delay_ms']:g} ms, jitter {bus['jitter_ms']:g} ms):",
            figure_table(apply_rows(d)),
            "every target met" if not missed else "missed: " + ", ".join(missed),
        ]

    return common.finish(args, data, lines, ok=not missed_targets(data))


def cmd_impedance(args: argparse.Namespace) -> int:
    from itech_arm.tasks.impedance_circle import CircleSetup, impedance_run

    rate = args.rate or (200.0 if args.backend in ("hardware", "hil") else 1000.0)
    delayed = args.ft_delay or args.command_delay or args.jitter
    bus = common.bus_timing(argparse.Namespace(**{**vars(args), "rate": rate})) if delayed else None
    setup = CircleSetup(
        args.plate, args.radius, args.period, args.duration, stiffness=args.stiffness, damping=args.damping, rate=rate,
        bus=bus,
    )  # fmt: skip
    data = impedance_run(
        common.load_arm(args), setup, out=args.out, progress=not args.json, realtime=args.realtime,
        backend=common.backend(args),
    )  # fmt: skip
    from itech_arm.tasks.impedance_circle import OUT_OF_CONTACT_TARGET_PCT, RMS_TARGET_MM, circle_missed

    table, _ = common.targets(
        [
            ("RMS error after 1 s [mm]", data["rms_error_mm"], RMS_TARGET_MM),
            ("largest error [mm]", data["max_error_mm"], None),
            ("out of contact after 1 s [%]", 100 * (1.0 - data["contact_fraction"]), OUT_OF_CONTACT_TARGET_PCT),
            ("mean force [N]", data["mean_force"], None),
            ("whole run: RMS error [mm]", data["whole_run"]["rms_error_mm"], None),
            ("whole run: out of contact [%]", 100 * (1.0 - data["whole_run"]["contact_fraction"]), None),
            ("whole run: peak force [N]", data["whole_run"]["max_force"], None),
        ]
    )
    ok = not circle_missed(data)

    def lines(d: dict[str, Any]) -> list[str]:
        return [f"impedance circle on a {d['plate']['kind']} plate:", table]

    return common.finish(args, data, lines, ok=ok)


def cmd_demo(args: argparse.Namespace) -> int:
    from itech_arm.tasks.demo import DemoSetup, demo, summary_table

    data = demo(
        common.load_arm(args), DemoSetup(args.text, render=not args.no_render, rate=args.rate), out=args.out,
        progress=not args.json, backend=common.backend(args),
    )  # fmt: skip
    return common.finish(args, data, lambda d: [summary_table(d)], ok=data["targets_met"])
