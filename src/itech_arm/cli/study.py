"""``itech-arm study teaching | normal | regions``: the paper's parameter studies, and beyond."""

from __future__ import annotations

import argparse
from typing import Any

from itech_arm.bounds import Range
from itech_arm.cli import common
from itech_arm.cli.teach import STAGES
from itech_arm.tasks.ranges import CONTACT_STIFFNESS, STIFFNESS_SCALE

REGIONS = ("centre", "upper left", "lower right")
WORKERS = Range(1, 256, "", integer=True)  # processes running a study's cases
CASE_LIMIT = Range(1, 100_000, "", integer=True)


def register(sub: Any) -> None:
    """Add ``study`` and its studies."""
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
    t.add_argument(
        "--k", type=common.number(STIFFNESS_SCALE, "stage-2 stiffness scale"), nargs="+",
        default=[0.1, 0.2, 0.5, 1.0], metavar="K", help="stage-2 stiffness scales to learn at",
    )  # fmt: skip
    t.add_argument(
        "--stiffness", type=common.number(CONTACT_STIFFNESS, "contact stiffness"), nargs="+",
        default=[10_000.0, 2_000.0], metavar="N_M", help="contact stiffnesses to teach on (N/m)",
    )  # fmt: skip
    t.add_argument("--demo", default="word", metavar="WHAT", help="word, star, or a .csv / .svg path")
    t.add_argument("--text", default="ITECH", help="the word, written in separate letters")
    t.add_argument("--law", choices=("ct", "pid"), default="ct", help="stage 2's law: computed torque or the PID")
    common.add_parallel(t)
    common.add_out(t, "runs/study_teaching", "study.json, study.png and a run directory per case")
    common.add_arm(t)
    common.add_json(t)
    t.set_defaults(func=cmd_study_teaching)
    common.add_view(t, live=False, background=False)  # --no-rrd: no run.rrd in the cases' run directories
    nrm = ssub.add_parser(
        "normal",
        help="an unknown surface normal: known against estimated, tilted plates",
        description="Beyond the paper: the plate tilted by 20 deg, and tilting slowly during the "
        "task; the hybrid controller told the taught normal against the one that estimates it from "
        "the measured force direction.",
    )
    nrm.add_argument("learned_dir", metavar="LEARNED_DIR", help="a learn run directory")
    common.add_parallel(nrm)
    common.add_out(nrm, "runs/study_normal", "study_normal.json and a run directory per case")
    common.add_arm(nrm)
    common.add_json(nrm)
    nrm.set_defaults(func=cmd_study_normal)
    common.add_view(nrm, live=False, background=False)
    reg = ssub.add_parser(
        "regions",
        help="shapes of several sizes in several regions of the workspace",
        description="Section 5.1.4: the word and the star, small and large, in the centre and two "
        "corners of the plate; each taught, learned (K = 1) and written on the moving plate.",
    )
    reg.add_argument("--shapes", nargs="+", default=["word", "star"], choices=["word", "star"], help="shapes")
    reg.add_argument("--sizes", nargs="+", default=["small", "large"], choices=["small", "large"], help="sizes")
    reg.add_argument(
        "--regions", nargs="+", default=["centre", "upper left", "lower right"], choices=list(REGIONS),
        help="regions of the plate",
    )  # fmt: skip
    common.add_parallel(reg)
    common.add_out(reg, "runs/study_regions", "study_regions.json and a run directory per case")
    common.add_arm(reg)
    common.add_json(reg)
    reg.set_defaults(func=cmd_study_regions)
    common.add_view(reg, live=False, background=False)
    _register_contact(ssub)


def cmd_study_teaching(args: argparse.Namespace) -> int:
    from itech_arm.tasks.demonstrations import resolve
    from itech_arm.tasks.two_stage import study

    arm = common.load_arm(args)
    demo = resolve(args.demo, text=args.text)
    data = common.run_study(
        lambda: study(
            arm,
            demo,
            Ks=tuple(args.k),
            stiffnesses=tuple(args.stiffness),
            law=args.law,
            out=args.out,
            progress=not args.json,
            workers=args.workers,
            cluster=args.cluster,
        )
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

    arm, learned = common.load_arm(args), load(args.learned_dir)
    data = common.run_study(
        lambda: study_normal(
            arm, learned, out=args.out, progress=not args.json, workers=args.workers, cluster=args.cluster
        )
    )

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

    arm = common.load_arm(args)
    data = common.run_study(
        lambda: study_regions(
            arm,
            out=args.out,
            sizes=tuple(args.sizes),
            regions=tuple(args.regions),
            shapes=tuple(args.shapes),
            progress=not args.json,
            workers=args.workers,
            cluster=args.cluster,
        )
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


def _register_contact(ssub: Any) -> None:
    """``study contact``: the contact sweep."""
    p = ssub.add_parser(
        "contact",
        help="the contact controller on plates it knows nothing about, and across bus delays",
        description="Teach and learn the word and the star once (K = 1), then write them with hybrid control on "
        "many plates and loop timings, one independent case each: --sweep plates (sinusoids 10-40 mm, 0.5-4 "
        "rad/s, up to 60 mm/s, four phases, no probe), delays (F/T and command delays 0-8 ms, 500 and 250 Hz, "
        "the bus-like case) or plates-extra (two sinusoids, tilted and tilting plates with the normal "
        "estimated). --rate, --ft-delay, --command-delay and --jitter run every case of the plates and "
        "plates-extra sweeps through that loop (the bus-like one: --rate 250 --ft-delay 2 --command-delay 2 "
        "--jitter 1). Writes study_contact_SWEEP.json with every case's figures and targets and the worst of "
        "each. Exit code 1 if any case misses a target.",
    )
    p.add_argument("--sweep", choices=("plates", "delays", "plates-extra"), default="plates", help="which sweep to run")
    p.add_argument("--shapes", nargs="+", choices=("word", "star"), default=["word", "star"], help="the taught shapes")
    p.add_argument(
        "--workers", type=common.number(WORKERS, "worker processes"), default=1, metavar="N",
        help="cases in parallel processes",
    )  # fmt: skip
    p.add_argument(
        "--limit", type=common.number(CASE_LIMIT, "case count"), metavar="N",
        help="run only the first N cases (of those --case selects); default: all",
    )  # fmt: skip
    p.add_argument(
        "--case", action="append", metavar="TEXT",
        help="run only the cases whose name contains TEXT (repeatable: any of them); default: all",
    )  # fmt: skip
    common.add_bus(p)
    common.add_out(p, "runs/study_contact", "study_contact_SWEEP.json, the learned tasks and a run per case")
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_study_contact)
    common.add_view(p, live=False, background=False)


def cmd_study_contact(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from itech_arm.tasks.contact_study import cases_for, study_contact

    cases = cases_for(args.sweep, args.shapes)
    bus = common.bus_timing(args)
    if not bus.ideal:
        if args.sweep == "delays":
            raise common.UsageError("--rate, --ft-delay, --command-delay, --jitter: the delays sweep sets its own loop")
        cases = [
            replace(c, rate=bus.rate, ft_delay=bus.ft_delay, command_delay=bus.command_delay, jitter=bus.jitter)
            for c in cases
        ]
    if args.case:
        cases = [c for c in cases if any(text in c.name for text in args.case)]
        if not cases:
            raise common.UsageError(f"--case {' '.join(args.case)}: no case of the {args.sweep} sweep is named so")
    if args.limit is not None:
        cases = cases[: args.limit]

    def say(r: dict[str, Any]) -> None:
        if not args.json:
            miss = ", ".join(r["missed"]) or "every target met"
            late = r.get("first_touch_bound_at_delay_N", float("nan"))
            at_delay = f", {late:.1f} N least at the loop's delays" if late > r["first_touch_bound_N"] + 1e-9 else ""
            print(
                f"{r['case']['name']}: first touch {r['first_touch_peak_N']:.1f} N at "
                f"{r['first_touch_closing_mm_s']:.0f} mm/s ({r['first_touch_bound_ratio']:.2f}x bound{at_delay}), "
                f"later "
                f"{r['later_contact_peak_ratio']:.2f}x, force {r['force_rms_error_pct']:.1f}%, plane "
                f"{r['inplane_rms_mm']:.3f} mm; {miss}",
                flush=True,
            )

    data = study_contact(
        common.load_arm(args),
        out=args.out,
        sweep=args.sweep,
        shapes=args.shapes,
        cases=cases,
        workers=args.workers,
        arm_file=args.arm,
        progress=not args.json,
        on_case=say,
    )

    def text(d: dict[str, Any]) -> str:
        lines = [f"{d['cases_meeting_every_target']} of {d['cases']} cases meet every target; the worst:"]
        for key, w in d["worst"].items():
            if w is not None:
                lines.append(f"  {key}: {w['value']:.3f} ({w['case']})")
        return "\n".join(lines)

    common.emit(args, data, text)
    return common.EXIT_OK if data["cases_meeting_every_target"] == data["cases"] else common.EXIT_FAILED
