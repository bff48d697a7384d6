"""``itech-arm teach | learn | study teaching``: two-stage kinesthetic teaching in simulation."""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

from itech_arm.cli import apply as apply_cli
from itech_arm.cli import common
from itech_arm.cli import observer as observer_cli

STAGES = """Teaching takes two stages because the arm has one force sensor, at the wrist, and cannot be back-driven
by hand. Stage 1 (teach): the operator guides the pen; the arm follows the wrench the sensor measures (Eq. 29),
and the encoders record the motion. Stage 2 (learn): the arm replays that motion stiffly under the same
conditions (Eq. 30-33) and the now-free sensor records the contact force: the learned force reference."""


def register(sub: Any) -> None:
    """Add this group's subcommands."""
    p = sub.add_parser(
        "teach",
        help="stage 1: guide the arm through a demonstration (virtual operator or live F/T)",
        description=STAGES + "\n\nThis command runs stage 1. Writes demo.npz (the demonstration file), "
        "timeseries.csv, metrics.json and stage1.png into --out.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", metavar="DIR", default="runs/teach", help="run directory (default runs/teach)")
    p.add_argument("--demo", default="word", metavar="WHAT", help="word (default), star, or a .csv / .svg path")
    p.add_argument("--text", default="ITECH", help="the word, written in separate letters (default ITECH)")
    p.add_argument("--size", type=float, metavar="M", help="letter height or star radius (m)")
    p.add_argument("--force", type=float, default=2.5, metavar="N", help="the operator's press force (N)")
    p.add_argument("--stiffness", type=float, default=10_000.0, metavar="N_M", help="contact stiffness (N/m)")
    p.add_argument("--damping", type=float, default=100.0, metavar="NS_M", help="contact damping (N s/m)")
    p.add_argument("--ft", metavar="URL", help="live operator: an ATI Net F/T sensor, udp://HOST[:PORT]")
    p.add_argument("--duration", type=float, default=30.0, help="live teaching: session length (s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--realtime", action="store_true", help="pace to the wall clock (always on with --ft)")
    common.add_arm(p)
    common.add_json(p)
    observer_cli.add_teach_arguments(p)
    p.set_defaults(func=cmd_teach)

    p = sub.add_parser(
        "learn",
        help="stage 2: replay a demonstration stiffly and learn its contact force",
        description=STAGES + "\n\nThis command runs stage 2 on DEMO_DIR (a teach run directory). Writes "
        "learned.npz, timeseries.csv (f_contact: the true stage-1 force; f_learned: the learned one), "
        "metrics.json and learning.png (Fig. 8) into --out.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("demo_dir", metavar="DEMO_DIR", help="a teach run directory (or its demo.npz)")
    p.add_argument("--k", type=float, default=1.0, metavar="K", help="stage-2 stiffness scale (1 = nominal gains)")
    p.add_argument("--law", choices=("ct", "pid"), default="ct", help="task-space computed torque or the plain PID")
    p.add_argument("--filter", type=float, default=40.0, metavar="HZ", help="zero-phase low-pass of the learned force")
    p.add_argument("--out", metavar="DIR", default="runs/learn", help="run directory (default runs/learn)")
    p.add_argument("--realtime", action="store_true")
    apply_cli.add_bus(p)
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_learn)

    p = sub.add_parser(
        "study",
        help="studies: the teaching study of Section 5.1.4 (Fig. 8)",
        description="Parameter studies that reproduce the paper's figures.",
    )
    ssub = p.add_subparsers(dest="study", metavar="STUDY", required=True)
    t = ssub.add_parser(
        "teaching",
        help="learned-force error against the stage-2 stiffness K",
        description=STAGES + "\n\nTeach once per contact stiffness, learn at every K, report the mean "
        "relative error of the learned force (samples above 1 N), as the paper's Section 5.1.4.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    t.add_argument("--k", type=float, nargs="+", default=[0.1, 0.2, 0.5, 1.0], metavar="K")
    t.add_argument("--stiffness", type=float, nargs="+", default=[10_000.0, 2_000.0], metavar="N_M")
    t.add_argument("--demo", default="word", metavar="WHAT")
    t.add_argument("--text", default="ITECH")
    t.add_argument("--law", choices=("ct", "pid"), default="ct")
    t.add_argument("--out", metavar="DIR", default="runs/study_teaching")
    common.add_arm(t)
    common.add_json(t)
    t.set_defaults(func=cmd_study_teaching)
    nrm = ssub.add_parser(
        "normal",
        help="an unknown surface normal: known against estimated, tilted plates",
        description="Beyond the paper: the plate tilted by 20 deg, and tilting slowly during the "
        "task; the hybrid controller told the taught normal against the one that estimates it from "
        "the measured force direction.",
    )
    nrm.add_argument("learned_dir", metavar="LEARNED_DIR", help="a learn run directory")
    nrm.add_argument("--out", metavar="DIR", default="runs/study_normal")
    common.add_arm(nrm)
    common.add_json(nrm)
    nrm.set_defaults(func=cmd_study_normal)
    reg = ssub.add_parser(
        "regions",
        help="shapes of several sizes in several regions of the workspace",
        description="Section 5.1.4: the word and the star, small and large, in the centre and two "
        "corners of the plate; each taught, learned (K = 1) and written on the moving plate.",
    )
    reg.add_argument("--shapes", nargs="+", default=["word", "star"], choices=["word", "star"])
    reg.add_argument("--sizes", nargs="+", default=["small", "large"], choices=["small", "large"])
    reg.add_argument("--regions", nargs="+", default=["centre", "upper left", "lower right"])
    reg.add_argument("--out", metavar="DIR", default="runs/study_regions")
    common.add_arm(reg)
    common.add_json(reg)
    reg.set_defaults(func=cmd_study_regions)
    apply_cli.register_study(ssub)


def _plate(args: argparse.Namespace) -> Any:
    from itech_arm.sim import PlateConfig

    if not args.stiffness > 0 or args.damping < 0:
        raise ValueError("--stiffness must be positive and --damping not negative")
    return replace(PlateConfig(), stiffness=args.stiffness, damping=args.damping)


def cmd_teach(args: argparse.Namespace) -> int:
    if args.one_stage:
        return observer_cli.cmd_teach_one_stage(args)
    arm = common.load_arm(args)
    if args.ft:
        from itech_arm.tasks.live_teaching import teach_live

        data = teach_live(arm, args.ft, plate=_plate(args), duration=args.duration, out=args.out)
    else:
        from itech_arm.tasks.demonstrations import resolve
        from itech_arm.tasks.two_stage import teach

        demo = resolve(args.demo, text=args.text, size=args.size, force=args.force)
        _, data = teach(
            arm, demo, plate=_plate(args), seed=args.seed, out=args.out, progress=not args.json, realtime=args.realtime
        )

    def text(d: dict[str, Any]) -> str:
        lines = [
            f"stage 1: {d['duration']:.1f} s, {d.get('strokes', 0)} strokes; contact force in strokes "
            f"{d['mean_force_in_strokes']:.2f} N (operator presses {d['planned_force']:.2f} N), peak "
            f"{d['peak_force']:.2f} N; real-time factor {d['realtime_factor']:.1f}x"
        ]
        lines += common.wrote(d)
        return "\n".join(lines)

    common.emit(args, data, text)
    return common.EXIT_OK


def cmd_learn(args: argparse.Namespace) -> int:
    from itech_arm.run.demo_file import load
    from itech_arm.tasks.two_stage import learn

    arm = common.load_arm(args)
    rec = load(args.demo_dir)
    _, data = learn(
        arm,
        rec,
        K=args.k,
        law=args.law,
        filter_hz=args.filter,
        bus=apply_cli.bus_timing(args),
        out=args.out,
        progress=not args.json,
        realtime=args.realtime,
    )

    def text(d: dict[str, Any]) -> str:
        lines = [
            f"stage 2 (K = {d['K']:g}, {d['law']}): learned-force mean relative error "
            f"{100 * d['mean_relative_error']:.2f}% over {d['samples_above_1N']} samples above 1 N "
            f"(unfiltered {100 * d['mean_relative_error_unfiltered']:.2f}%); normal tracking "
            f"{d['normal_tracking_rms_um']:.1f} um RMS at {d['contact_stiffness']:,.0f} N/m; "
            f"real-time factor {d['realtime_factor']:.1f}x"
        ]
        lines += common.wrote(d)
        return "\n".join(lines)

    common.emit(args, data, text)
    return common.EXIT_OK


def cmd_study_teaching(args: argparse.Namespace) -> int:
    from itech_arm.tasks.demonstrations import resolve
    from itech_arm.tasks.two_stage import study

    arm = common.load_arm(args)
    demo = resolve(args.demo, text=args.text)
    if any(k <= 0 for k in args.k) or any(s <= 0 for s in args.stiffness):
        raise ValueError("--k and --stiffness values must be positive")
    data = study(
        arm,
        demo,
        Ks=tuple(args.k),
        stiffnesses=tuple(args.stiffness),
        law=args.law,
        out=args.out,
        progress=not args.json,
    )

    def text(d: dict[str, Any]) -> str:
        rows = [
            [f"{r['stiffness']:,.0f}", r["K"], 100 * r["mean_relative_error"], r["normal_tracking_rms_um"]]
            for r in d["rows"]
        ]
        return (
            f"teaching study ({d['demonstration']}, {d['law']}): mean relative error of the learned force\n"
            + common.table(["N/m", "K", "error [%]", "normal [um]"], rows)
            + "\npaper: 4% at K = 0.1 (units not given); wrote "
            + str(args.out)
        )

    common.emit(args, data, text)
    return common.EXIT_OK


def cmd_study_normal(args: argparse.Namespace) -> int:
    from itech_arm.run.demo_file import load
    from itech_arm.tasks.studies import study_normal

    data = study_normal(common.load_arm(args), load(args.learned_dir), out=args.out, progress=not args.json)

    def text(d: dict[str, Any]) -> str:
        rows = [
            [r["case"], r["normal"], r["inplane_rms_mm"], r["force_rms_error_pct"], r["recontact_peak_ratio"]]
            for r in d["rows"]
        ]
        return "unknown surface normal (targets: 1 mm, 10%, 2x):\n" + common.table(
            ["plate", "normal", "plane [mm]", "force [%]", "peak [x]"], rows
        )

    common.emit(args, data, text)
    return common.EXIT_OK


def cmd_study_regions(args: argparse.Namespace) -> int:
    from itech_arm.tasks.studies import study_regions

    data = study_regions(
        common.load_arm(args),
        out=args.out,
        sizes=tuple(args.sizes),
        regions=tuple(args.regions),
        shapes=tuple(args.shapes),
        progress=not args.json,
    )

    def text(d: dict[str, Any]) -> str:
        rows = [
            [
                r["shape"],
                r["size"],
                r["region"],
                r["learned_error_pct"],
                r["inplane_rms_mm"],
                r["force_rms_error_pct"],
                r["recontact_peak_ratio"],
            ]
            for r in d["rows"]
        ]
        return "shapes, sizes and regions (moving plate, probe 5 s):\n" + common.table(
            ["shape", "size", "region", "learned [%]", "plane [mm]", "force [%]", "peak [x]"], rows
        )

    common.emit(args, data, text)
    return common.EXIT_OK
