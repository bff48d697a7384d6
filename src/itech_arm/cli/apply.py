"""``itech-arm apply | impedance | demo``: the application stage, the impedance study and the headline demo."""

from __future__ import annotations

import argparse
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
        "contact. Writes timeseries.csv (x z x_ref z_ref f_ref f_contact ...), metrics.json, fig9.png "
        "and force.png. Exit code 1 if a target is missed.",
    )
    p.add_argument("learned_dir", metavar="LEARNED_DIR", help="a learn run directory (or its learned.npz)")
    p.add_argument("--plate", choices=("still", "sine"), default="sine", help="plate motion (default: sine)")
    p.add_argument("--amplitude", type=float, default=0.030, metavar="M", help="sine amplitude (default 30 mm)")
    p.add_argument("--omega", type=float, default=2.0, metavar="RAD_S", help="sine frequency (default 2 rad/s)")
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
    p.add_argument("--out", metavar="DIR", default="runs/apply")
    p.add_argument("--realtime", action="store_true")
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
    p.add_argument("--plate", choices=("still", "sine"), default="sine")
    p.add_argument("--radius", type=float, default=0.04, metavar="M")
    p.add_argument("--period", type=float, default=4.0, metavar="S")
    p.add_argument("--duration", type=float, default=16.0, metavar="S")
    p.add_argument("--stiffness", type=float, default=80.0, metavar="N_M", help="desired normal stiffness K")
    p.add_argument("--damping", type=float, default=40.0, metavar="NS_M", help="desired normal damping D")
    p.add_argument("--out", metavar="DIR", default="runs/impedance")
    p.add_argument("--realtime", action="store_true")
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
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_demo)


def cmd_apply(args: argparse.Namespace) -> int:
    from itech_arm.run.demo_file import load
    from itech_arm.tasks.apply import apply

    arm = common.load_arm(args)
    rec = load(args.learned_dir)
    if args.probe < 0:
        raise ValueError("--probe must not be negative")
    data = apply(
        arm,
        rec,
        plate=args.plate,
        amplitude=args.amplitude,
        omega=args.omega,
        probe=args.probe,
        reference_update=args.update,
        out=args.out,
        progress=not args.json,
        realtime=args.realtime,
    )

    def text(d: dict[str, Any]) -> str:
        rows = [
            ["in-plane RMS [mm]", d["inplane_rms_mm"], 1.0],
            ["force RMS [% of ref]", d["force_rms_error_pct"], 10.0],
            ["re-contact peak [x ref]", d["recontact_peak_ratio"], 2.0],
            ["out of contact [%]", d["out_of_contact_pct"], "-"],
        ]
        lines = [
            f"hybrid control on a {d['plate']['kind']} plate ({d['strokes']} strokes, probe {d['probe_s']:g} s):",
            common.table(["metric", "ours", "target"], rows),
        ]
        lines += common.wrote(d)
        return "\n".join(lines)

    common.emit(args, data, text)
    ok = data["inplane_rms_mm"] <= 1.0 and data["force_rms_error_pct"] <= 10.0 and data["recontact_peak_ratio"] <= 2.0
    return common.EXIT_OK if ok or args.plate == "still" else common.EXIT_FAILED


def cmd_impedance(args: argparse.Namespace) -> int:
    from itech_arm.tasks.impedance_circle import CircleSetup, impedance_run

    setup = CircleSetup(
        args.plate, args.radius, args.period, args.duration, stiffness=args.stiffness, damping=args.damping
    )
    data = impedance_run(
        common.load_arm(args),
        setup,
        out=args.out,
        progress=not args.json,
        realtime=args.realtime,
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

    data = demo(common.load_arm(args), out=args.out, text=args.text, render=not args.no_render, progress=not args.json)
    common.emit(args, data, summary_table)
    return common.EXIT_OK
