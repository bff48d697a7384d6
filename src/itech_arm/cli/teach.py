"""``itech-arm teach | learn``: kinesthetic teaching in simulation (two-stage, one-stage, or with a live F/T
sensor) and stage 2, the learned force."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path
from typing import Any

from itech_arm.bounds import Range
from itech_arm.cli import common
from itech_arm.tasks.ranges import (
    CONTACT_DAMPING,
    CONTACT_STIFFNESS,
    FILTER,
    PRESS_FORCE,
    RATE,
    SEED,
    STIFFNESS_SCALE,
)

STAGES = """Teaching takes two stages because the arm has one force sensor, at the wrist, and cannot be back-driven
by hand. Stage 1 (teach): the operator guides the pen; the arm follows the wrench the sensor measures (Eq. 29),
and the encoders record the motion. Stage 2 (learn): the arm replays that motion stiffly under the same
conditions (Eq. 30-33) and the now-free sensor records the contact force: the learned force reference."""

SIZE = Range(0.005, 0.2, "m")
SESSION = Range(0.0, 3600.0, "s", lo_open=True)
DEADBAND = Range(0.0, 10.0, "Nm")
OBSERVER_GAIN = Range(0.0, 1000.0, "rad/s", lo_open=True, hi_open=True)


def register(sub: Any) -> None:
    """Add ``teach`` and ``learn``."""
    p = sub.add_parser(
        "teach",
        help="stage 1: guide the arm through a demonstration (virtual operator, live F/T, or one stage)",
        description=STAGES + "\n\nThis command runs stage 1. Writes demo.npz (the demonstration file), "
        "timeseries.csv, metrics.json and stage1.png into --out.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    common.add_out(p, "runs/teach", "demo.npz, timeseries.csv, metrics.json and the plots")
    p.add_argument("--demo", default="word", metavar="WHAT", help="word, star, or a .csv / .svg path")
    p.add_argument("--text", default="ITECH", help="the word, written in separate letters")
    p.add_argument("--font", default="futural", help="Hershey face of --text (e.g. rowmans, scripts, timesr)")
    p.add_argument(
        "--size", type=common.number(SIZE, "letter height or star radius"), metavar="M",
        help="letter height or star radius (m); default: the demonstration's own",
    )  # fmt: skip
    p.add_argument(
        "--force", type=common.number(PRESS_FORCE, "press force"), default=2.5, metavar="N",
        help="the operator's press force (N)",
    )  # fmt: skip
    _add_contact(p)
    p.add_argument("--ft", metavar="URL", help="live operator: an ATI Net F/T sensor, udp://HOST[:PORT]")
    p.add_argument(
        "--duration", type=common.number(SESSION, "session length"), default=30.0, metavar="S",
        help="live teaching: session length (s)",
    )  # fmt: skip
    p.add_argument("--seed", type=common.number(SEED, "seed"), default=0, metavar="N", help="the simulator's seed")
    p.add_argument("--realtime", action="store_true", help="pace to the wall clock (always on with --ft)")
    p.add_argument(
        "--rate", type=common.number(RATE, "control rate"), default=1000.0, metavar="HZ",
        help="control rate of the teaching session (Hz; the recording's rate, which learn and apply keep)",
    )  # fmt: skip
    common.add_backend(p, ft=False)
    common.add_arm(p)
    common.add_json(p)
    _add_one_stage(p)
    p.set_defaults(func=cmd_teach)
    common.add_view(p)

    p = sub.add_parser(
        "learn",
        help="stage 2: replay a demonstration stiffly and learn its contact force",
        description=STAGES + "\n\nThis command runs stage 2 on DEMO_DIR (a teach run directory). Writes "
        "learned.npz, timeseries.csv (f_contact: the true stage-1 force; f_learned: the learned one), "
        "metrics.json and learning.png (Fig. 8) into --out. A demonstration that never pressed on the plate "
        "is refused (exit code 2); one recovered from its journal is said so.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("demo_dir", metavar="DEMO_DIR", help="a teach run directory (or its demo.npz)")
    p.add_argument(
        "--k", type=common.number(STIFFNESS_SCALE, "stage-2 stiffness scale"), default=1.0, metavar="K",
        help="stage-2 stiffness scale (1 = nominal gains)",
    )  # fmt: skip
    p.add_argument("--law", choices=("ct", "pid"), default="ct", help="task-space computed torque or the plain PID")
    p.add_argument(
        "--filter", type=common.number(FILTER, "low-pass"), default=40.0, metavar="HZ",
        help="zero-phase low-pass of the learned force (Hz)",
    )  # fmt: skip
    p.add_argument(
        "--no-rebias", dest="rebias", action="store_false",
        help="keep the wrist sensor's drift since its tare in the learned force (default: removed, measured "
        "at every lift of the pen)",
    )  # fmt: skip
    common.add_out(p, "runs/learn", "learned.npz, timeseries.csv, metrics.json and learning.png")
    common.add_realtime(p)
    common.add_bus(p)
    common.add_backend(p)
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_learn)
    common.add_view(p, live=False)


def _add_contact(p: argparse.ArgumentParser) -> None:
    """``--stiffness`` and ``--damping`` of the pen-plate contact."""
    p.add_argument(
        "--stiffness", type=common.number(CONTACT_STIFFNESS, "contact stiffness"), default=10_000.0, metavar="N_M",
        help="contact stiffness (N/m)",
    )  # fmt: skip
    p.add_argument(
        "--damping", type=common.number(CONTACT_DAMPING, "contact damping"), default=100.0, metavar="NS_M",
        help="contact damping (N s/m)",
    )  # fmt: skip


def _add_one_stage(p: argparse.ArgumentParser) -> None:
    """The ``--one-stage`` options of ``itech-arm teach``."""
    g = p.add_argument_group(
        "one-stage teaching",
        "--one-stage: the operator holds a handle on the hand flange; the arm follows the momentum observer's "
        "estimate of the operator's force (identified model, motor currents) and the wrist sensor records the "
        "contact force in the same session. Writes demo.npz (kind one_stage), timeseries.csv, metrics.json, "
        "one_stage.png and observer.png.",
    )
    g.add_argument("--one-stage", action="store_true", help="teach motion and force in one session")
    common.add_truth_model(g)  # type: ignore[arg-type]
    g.add_argument(
        "--band", type=common.number(DEADBAND, "deadband"), default=0.1, metavar="NM",
        help="deadband on the observer's residual (Nm)",
    )  # fmt: skip
    g.add_argument(
        "--observer-gain", type=common.number(OBSERVER_GAIN, "observer gain"), default=100.0, metavar="RAD_S",
        help="the observer's gain K_O (rad/s)",
    )  # fmt: skip
    common.add_current_noise(g)  # type: ignore[arg-type]
    g.add_argument("--compare", action="store_true", help="also the two-stage pipeline on the same demonstrations")
    g.add_argument("--sweep", action="store_true", help="degradation with friction, model error, current noise")


def _plate(args: argparse.Namespace) -> Any:
    from itech_arm.sim import PlateConfig

    return replace(PlateConfig(), stiffness=args.stiffness, damping=args.damping)


def _demo(args: argparse.Namespace) -> Any:
    from itech_arm.tasks.demonstrations import resolve

    return resolve(args.demo, text=args.text, size=args.size, force=args.force, font=args.font)


def cmd_teach(args: argparse.Namespace) -> int:
    if args.one_stage:
        return cmd_teach_one_stage(args)
    arm = common.load_arm(args)
    if args.ft and args.backend == "sim":  # a live operator's hand on the simulated arm
        from itech_arm.tasks.live_teaching import LiveSetup, teach_live

        data = teach_live(arm, LiveSetup(args.ft, _plate(args), args.duration), out=args.out)
    else:
        from itech_arm.tasks.two_stage import TeachSetup, teach

        setup = TeachSetup(_demo(args), plate=_plate(args), seed=args.seed, rate=args.rate)
        _, data = teach(
            arm, setup, out=args.out, progress=not args.json, realtime=args.realtime, backend=common.backend(args)
        )

    def lines(d: dict[str, Any]) -> list[str]:
        if d.get("truth_missing"):  # hardware: what the sensors saw
            return [
                f"stage 1 on the arm: {d['duration']:.1f} s guided by hand; wrist-sensor normal force in the planned "
                f"strokes {d['mean_force_in_strokes']:.2f} N, peak {d['peak_force']:.2f} N (no truth on hardware: "
                + ", ".join(d["truth_missing"])
                + ")"
            ]
        return [
            f"stage 1: {d['duration']:.1f} s, {common.plural(d.get('strokes', 0), 'stroke')}; contact force in "
            f"strokes {d['mean_force_in_strokes']:.2f} N (operator presses {d['planned_force']:.2f} N), peak "
            f"{d['peak_force']:.2f} N; real-time factor {d['realtime_factor']:.1f}x"
        ]

    return common.finish(args, data, lines)


def cmd_learn(args: argparse.Namespace) -> int:
    from itech_arm.run.demo_file import load, recovery_note
    from itech_arm.tasks.two_stage import LearnSetup, learn

    arm = common.load_arm(args)
    rec = load(args.demo_dir)
    note = recovery_note(rec)
    if note is not None:
        common.note(note)
    setup = LearnSetup(K=args.k, law=args.law, filter_hz=args.filter, bus=common.bus_timing(args), rebias=args.rebias)
    _, data = learn(
        arm, rec, setup, out=args.out, progress=not args.json, realtime=args.realtime, backend=common.backend(args)
    )
    if note is not None:
        data["recovered"] = note

    def lines(d: dict[str, Any]) -> list[str]:
        if d.get("truth_missing"):  # hardware: the learned force is what the sensor saw; its error is unknown
            f = d["learned_force_N"]
            return [
                f"stage 2 on the arm (K = {d['K']:g}, {d['law']}): learned force {f['mean_above_1N']:.2f} N mean over "
                f"{f['samples_above_1N']} samples above 1 N, peak {f['max']:.2f} N; position tracking "
                f"{d['position_tracking_rms_mm']:.2f} mm RMS (the error against the true force needs the truth)"
            ]
        return [
            f"stage 2 (K = {d['K']:g}, {d['law']}): learned-force mean relative error "
            f"{100 * d['mean_relative_error']:.2f}% over {d['samples_above_1N']} samples above 1 N "
            f"(unfiltered {100 * d['mean_relative_error_unfiltered']:.2f}%); normal tracking "
            f"{d['normal_tracking_rms_um']:.1f} um RMS at {d['contact_stiffness']:,.0f} N/m; "
            f"real-time factor {d['realtime_factor']:.1f}x"
        ]

    return common.finish(args, data, lines)


def cmd_teach_one_stage(args: argparse.Namespace) -> int:
    from itech_arm.tasks.one_stage_teaching import OneStageSetup, compare, sweep, teach_one_stage

    if args.ft and args.backend == "sim":
        raise common.UsageError("--one-stage has no live operator (--ft on the simulator); that is two-stage")
    truth, model = common.truth_and_model(args)
    sens = common.current_sensing(args)
    setup = OneStageSetup(
        _demo(args),
        plate=_plate(args),
        band=args.band,
        observer_gain=args.observer_gain,
        sensing=sens,
        seed=args.seed,
    )
    _, data = teach_one_stage(
        truth, model, setup, out=args.out, progress=not args.json, realtime=args.realtime, backend=common.backend(args)
    )
    if args.compare:
        data["compare"] = compare(
            truth, model, [setup.demo], out=Path(args.out) / "compare", sensing=sens, progress=not args.json
        )
    if args.sweep:
        data["sweep"] = sweep(truth, model, setup.demo, out=Path(args.out) / "sweep", progress=not args.json)

    def lines(d: dict[str, Any]) -> list[str]:
        out = [
            f"one-stage teaching: {d['duration']:.1f} s; learned-force mean relative error "
            f"{100 * d['mean_relative_error']:.2f}% (> 1 N); contact in strokes "
            f"{100 * d['contact_fraction_in_strokes']:.0f}% at {d['mean_force_in_strokes']:.2f} N (operator presses "
            f"{d['planned_force']:.2f} N); path lag {d['hand_path_lag_rms_mm']:.1f} mm RMS; operator's hand force "
            f"peak {d['hand_force_peak']:.1f} N"
        ]
        for r in d.get("compare", {}).get("rows", []):
            a, b = r["two_stage"], r["one_stage"]
            out.append(
                f"  {r['demonstration']}: two-stage {100 * a['mean_relative_error']:.2f}% error, "
                f"{100 * a['contact_fraction_in_strokes']:.0f}% contact, {a['hand_path_lag_rms_mm']:.1f} mm lag, "
                f"{a['session_time_s']:.0f} s session | one-stage {100 * b['mean_relative_error']:.2f}%, "
                f"{100 * b['contact_fraction_in_strokes']:.0f}%, {b['hand_path_lag_rms_mm']:.1f} mm, "
                f"{b['session_time_s']:.0f} s"
            )
        if "sweep" in d:
            out.append(f"  degradation study: {len(d['sweep']['rows'])} runs in {args.out}/sweep")
        return out

    return common.finish(args, data, lines)
