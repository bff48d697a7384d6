"""``itech-arm identify``, ``itech-arm sim excite | collide`` and ``itech-arm teach --one-stage``: identified
dynamics, the momentum observer, one-stage teaching and collision detection (docs/observer.md)."""

from __future__ import annotations

import argparse
from typing import Any

from itech_arm.cli import common

WORKFLOW = """Workflow in simulation:
  itech-arm sim excite --out runs/excite            # excite the (perturbed) simulated arm, log q, qd, currents
  itech-arm identify runs/excite                    # -> runs/excite/identified.toml, validation error
  itech-arm sim collide --truth runs/excite/truth.toml --model runs/excite/identified.toml
  itech-arm teach --one-stage --truth runs/excite/truth.toml --model runs/excite/identified.toml --compare"""


def register(sub: Any) -> None:
    """``itech-arm identify``."""
    p = sub.add_parser(
        "identify",
        help="identify the arm's dynamics from an excitation run (base parameters and friction)",
        description="Least-squares identification of the base inertial parameters and the viscous and Coulomb "
        "friction per joint from RUN_DIR/excitation.npz (made by `itech-arm sim excite`, or logged on the arm: "
        "time, encoders and motor-current torques). Writes RUN_DIR/identified.toml (a description file "
        "`--arm` and `Arm.from_file` read) next to RUN_DIR/nominal.toml, and RUN_DIR/identify/ (metrics.json, "
        "timeseries.csv, validation.png, parameters.png): the torque prediction error on RUN_DIR/validation.npz, "
        "a trajectory the fit never saw (target below 5%), and with RUN_DIR/truth.toml each parameter's distance "
        "from the simulator's truth. Exit code 1 when the 5% target is missed.\n\n" + WORKFLOW,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="an excitation run directory")
    p.add_argument("--cutoff", type=float, default=5.0, metavar="HZ", help="zero-phase low-pass (default 5 Hz)")
    p.add_argument("--decimate", type=int, default=10, metavar="N", help="keep every N-th sample (default 10)")
    p.add_argument("--out", metavar="DIR", help="results directory (default RUN_DIR/identify)")
    common.add_json(p)
    p.set_defaults(func=cmd_identify)


def register_sim(ssub: Any) -> None:
    """``itech-arm sim excite`` and ``itech-arm sim collide``."""
    e = ssub.add_parser(
        "excite",
        help="run an optimised excitation trajectory for identification",
        description="An excitation (finite Fourier series within the joint limits, optimised for the condition "
        "number of the base regressor) and a different validation trajectory, tracked by computed torque on "
        "the nominal model, on a simulated arm whose true parameters are off from the nominal file "
        "(--truth-error, or --truth FILE). Logs time, encoders and the torque seen through the drivers' "
        "current sensing (noise --current-noise, 12-bit over +-5 A). Writes excitation.npz, validation.npz, "
        "nominal.toml, truth.toml, timeseries.csv, metrics.json and excitation.png into --out.\n\n" + WORKFLOW,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    e.add_argument("--out", metavar="DIR", default="runs/excite", help="run directory (default runs/excite)")
    e.add_argument("--truth", metavar="FILE", help="the simulated arm's description (default: perturbed --arm)")
    e.add_argument(
        "--truth-error", type=float, default=0.2, metavar="X", help="perturb the nominal arm by X (default 0.2)"
    )
    e.add_argument("--periods", type=int, default=4, help="excitation periods (default 4)")
    e.add_argument("--period", type=float, default=10.0, metavar="S", help="excitation period (default 10 s)")
    e.add_argument("--harmonics", type=int, default=5, help="Fourier harmonics per joint (default 5)")
    e.add_argument("--candidates", type=int, default=40, help="random starts of the optimisation (default 40)")
    e.add_argument("--iterations", type=int, default=40, help="L-BFGS-B iterations (default 40)")
    _add_sensing(e)
    e.add_argument("--seed", type=int, default=0)
    common.add_arm(e)
    common.add_json(e)
    e.set_defaults(func=cmd_excite)

    c = ssub.add_parser(
        "collide",
        help="collision detection: an obstacle hits the forearm, 20 N test pushes, false alarms",
        description="Collision detection on the momentum observer's residual (identified model, motor "
        "currents), with the wrist sensor's share removed, per-joint thresholds with an acceleration band and a "
        "band where a joint sticks in its friction, calibrated on a writing session. Runs: the forearm hitting "
        "a sphere held by a spring (--stiffness; 0 for a rigid one) during a joint move, with a reaction "
        "(stop or compliant); --impacts test pushes of --impact-force N on the upper arm and forearm during "
        "writing (detection delay); --false-alarm-minutes of writing without collisions (the issue's target is "
        "10). Writes thresholds.json, metrics.json and collision/, impacts/, false_alarms/ into --out.\n\n" + WORKFLOW,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    c.add_argument("--out", metavar="DIR", default="runs/collide", help="run directory (default runs/collide)")
    _add_truth_model(c)
    c.add_argument("--reaction", choices=("stop", "compliant", "none"), default="stop")
    c.add_argument("--stiffness", type=float, default=3000.0, metavar="N_M", help="obstacle spring (0: rigid)")
    c.add_argument("--impacts", type=int, default=20, metavar="N", help="test pushes (default 20)")
    c.add_argument("--impact-force", type=float, default=20.0, metavar="N", help="push force (default 20 N)")
    c.add_argument("--false-alarm-minutes", type=float, default=0.0, metavar="MIN", help="collision-free session")
    c.add_argument("--thresholds", metavar="FILE", help="thresholds.json of an earlier run (default: calibrate)")
    c.add_argument("--margin", type=float, default=1.5, help="calibration margin over the largest residual")
    _add_sensing(c)
    c.add_argument("--seed", type=int, default=0)
    common.add_json(c)
    c.set_defaults(func=cmd_collide)


def add_teach_arguments(p: argparse.ArgumentParser) -> None:
    """The ``--one-stage`` options of ``itech-arm teach``."""
    g = p.add_argument_group(
        "one-stage teaching",
        "--one-stage: the operator holds a handle on the hand flange; the arm follows the momentum observer's "
        "estimate of the operator's force (identified model, motor currents) and the wrist sensor records the "
        "contact force in the same session. Writes demo.npz (kind one_stage), timeseries.csv, metrics.json, "
        "one_stage.png and observer.png.",
    )
    g.add_argument("--one-stage", action="store_true", help="teach motion and force in one session")
    g.add_argument("--truth", metavar="FILE", help="the simulated arm's description (default: --arm)")
    g.add_argument("--model", metavar="FILE", help="the observer's description, e.g. identified.toml")
    g.add_argument("--band", type=float, default=0.1, metavar="NM", help="deadband on the residual (default 0.1)")
    g.add_argument("--observer-gain", type=float, default=100.0, metavar="RAD_S", help="K_O (default 100)")
    g.add_argument("--current-noise", type=float, default=10.0, metavar="MA", help="current noise (default 10 mA)")
    g.add_argument("--compare", action="store_true", help="also the two-stage pipeline on the same demonstrations")
    g.add_argument("--sweep", action="store_true", help="degradation with friction, model error, current noise")


def _add_sensing(p: argparse.ArgumentParser) -> None:
    p.add_argument("--current-noise", type=float, default=10.0, metavar="MA", help="current noise (default 10 mA)")


def _add_truth_model(p: argparse.ArgumentParser) -> None:
    p.add_argument("--truth", metavar="FILE", help="the simulated arm's description (default: the shipped arm)")
    p.add_argument("--model", metavar="FILE", help="the model's description, e.g. identified.toml (default: --truth)")


def _sensing(args: argparse.Namespace) -> Any:
    from itech_arm.sim.current import CurrentSensing

    if not (0.0 <= args.current_noise <= 1000.0):
        raise ValueError("--current-noise must be 0-1000 mA")
    return CurrentSensing(noise=args.current_noise * 1e-3)


def _arms(args: argparse.Namespace, default: str | None = None) -> tuple[Any, Any]:
    from itech_arm.arm import Arm

    base = getattr(args, "arm", None) or default
    truth = Arm.from_file(args.truth) if args.truth else (Arm.from_file(base) if base else Arm.default())
    model = Arm.from_file(args.model) if args.model else truth
    return truth, model


def cmd_excite(args: argparse.Namespace) -> int:
    from itech_arm.model import load_description
    from itech_arm.model.writer import perturbed
    from itech_arm.tasks.identify import excite

    arm = common.load_arm(args)
    if args.truth:
        truth = load_description(args.truth)
    elif args.truth_error > 0:
        truth = perturbed(arm.description, args.truth_error, seed=args.seed)
    else:
        truth = None
    if args.harmonics < 2 or args.candidates < 1 or args.iterations < 0:
        raise ValueError("--harmonics must be >= 2, --candidates >= 1 and --iterations >= 0")
    data = excite(
        arm,
        truth=truth,
        out=args.out,
        periods=args.periods,
        period=args.period,
        harmonics=args.harmonics,
        candidates=args.candidates,
        iterations=args.iterations,
        sensing=_sensing(args),
        seed=args.seed,
        progress=not args.json,
    )

    def text(d: dict[str, Any]) -> str:
        e, v = d["excitation"], d["validation"]
        return (
            f"excitation: {e['duration']:.0f} s, condition number {e['condition']:.1f} (best random "
            f"{e['condition_random_best']:.1f}), tracking {e['tracking_rms_mrad']:.2f} mrad RMS; validation "
            f"{v['duration']:.0f} s; simulated arm: {d['truth']}\nwrote " + ", ".join(d["files"])
        )

    common.emit(args, data, text)
    return common.EXIT_OK


def cmd_identify(args: argparse.Namespace) -> int:
    from itech_arm.tasks.identify import identify_run

    data = identify_run(args.run_dir, cutoff=args.cutoff, decimate=args.decimate, out=args.out)

    def text(d: dict[str, Any]) -> str:
        e, n = d["validation_error_identified"], d["validation_error_nominal"]
        rows = [
            [f"joint {j + 1}", 100 * e["relative"][j], 100 * n["relative"][j], e["rms_Nm"][j], e["measured_rms_Nm"][j]]
            for j in range(6)
        ]
        lines = [
            f"identified {d['base_parameters']} base parameters from {d['samples']} samples (condition "
            f"{d['condition_number']:.1f}); validation torque error {100 * e['overall_relative']:.2f}% of the "
            f"measured torque (nominal file {100 * n['overall_relative']:.2f}%; target < 5%: "
            f"{'met' if d['meets_target'] else 'MISSED'})",
            common.table(["", "identified %", "nominal %", "RMS err Nm", "RMS tau Nm"], rows),
        ]
        p = d["parameters"]
        if "median_relative_error" in p:
            lines.append(
                f"distance from the simulator's truth: median {100 * p['median_relative_error']:.2f}% over the base "
                f"parameters; the worst error is worth {100 * p['max_torque_share']:.2f}% of the measured torque "
                f"(nominal file {100 * p['nominal_max_torque_share']:.2f}%); friction within "
                f"{100 * max(p['friction_relative_error']):.2f}%"
            )
        lines.append("wrote " + ", ".join(d["files"]))
        return "\n".join(lines)

    common.emit(args, data, text)
    return common.EXIT_OK if data["meets_target"] else common.EXIT_FAILED


def cmd_collide(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from itech_arm.control.collision import Thresholds
    from itech_arm.tasks.collide import study

    truth, model = _arms(args)
    th = None
    if args.thresholds:
        try:
            th = Thresholds.from_dict(json.loads(Path(args.thresholds).read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"--thresholds {args.thresholds}: cannot read: {exc}") from None
    if args.impacts < 0 or args.false_alarm_minutes < 0 or not args.margin >= 1.0 or args.stiffness < 0:
        raise ValueError("--impacts, --false-alarm-minutes and --stiffness must be >= 0 and --margin >= 1")
    if not (0 < args.impact_force <= 500):
        raise ValueError("--impact-force must be 0-500 N")
    data = study(
        truth,
        model,
        out=args.out,
        reaction=args.reaction,
        stiffness=args.stiffness or None,
        thresholds=th,
        margin=args.margin,
        impact_count=args.impacts,
        impact_force=args.impact_force,
        false_alarm_minutes=args.false_alarm_minutes,
        sensing=_sensing(args),
        seed=args.seed,
        progress=not args.json,
    )

    def text(d: dict[str, Any]) -> str:
        c = d["collision"]
        delay = "not detected" if c["delay_ms"] is None else f"{c['delay_ms']:.0f} ms after contact"
        at = c["force_at_detection_N"]
        lines = [
            f"obstacle on the forearm: detected {delay} (contact force then {at:.1f} N); reaction "
            f"{c['reaction']}: peak {c['peak_force_N']:.1f} N, final {c['final_force_N']:.1f} N"
            if at is not None
            else f"obstacle on the forearm: {delay}; peak {c['peak_force_N']:.1f} N"
        ]
        if "impacts" in d:
            i = d["impacts"]
            med = "-" if i["delay_ms_median"] is None else f"{i['delay_ms_median']:.1f}"
            lines.append(
                f"{i['pushes']} pushes of {i['force_N']:g} N: {i['within_20ms']} detected within 20 ms, "
                f"{i['detected']} in all, median delay {med} ms; {i['false_alarms_outside_pushes']} alarms outside"
            )
        if "false_alarms" in d:
            f = d["false_alarms"]
            lines.append(
                f"{f['duration_s'] / 60:.1f} min of writing without collisions: {f['false_alarms']} false alarm(s); "
                f"largest residual {max(f['max_residual_over_threshold']):.2f} x its threshold"
            )
        lines.append("wrote " + str(args.out))
        return "\n".join(lines)

    common.emit(args, data, text)
    return common.EXIT_OK


def cmd_teach_one_stage(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from itech_arm.sim import PlateConfig
    from itech_arm.tasks.demonstrations import resolve
    from itech_arm.tasks.one_stage_teaching import compare, sweep, teach_one_stage

    if args.ft:
        raise ValueError("--one-stage runs in simulation; live teaching (--ft) is two-stage")
    truth, model = _arms(args)
    if not (0 <= args.band <= 10) or not (0 < args.observer_gain < 1000):
        raise ValueError("--band must be 0-10 Nm and --observer-gain 0-1000 rad/s")
    if not args.stiffness > 0 or args.damping < 0:
        raise ValueError("--stiffness must be positive and --damping not negative")
    plate = replace(PlateConfig(), stiffness=args.stiffness, damping=args.damping)
    demo = resolve(args.demo, text=args.text, size=args.size, force=args.force)
    sens = _sensing(args)
    _, data = teach_one_stage(
        truth,
        model,
        demo,
        plate=plate,
        band=args.band,
        observer_gain=args.observer_gain,
        sensing=sens,
        seed=args.seed,
        out=args.out,
        progress=not args.json,
        realtime=args.realtime,
    )
    from pathlib import Path

    if args.compare:
        data["compare"] = compare(
            truth, model, [demo], out=Path(args.out) / "compare", sensing=sens, progress=not args.json
        )
    if args.sweep:
        data["sweep"] = sweep(truth, model, demo, out=Path(args.out) / "sweep", progress=not args.json)

    def text(d: dict[str, Any]) -> str:
        lines = [
            f"one-stage teaching: {d['duration']:.1f} s; learned-force mean relative error "
            f"{100 * d['mean_relative_error']:.2f}% (> 1 N); contact in strokes "
            f"{100 * d['contact_fraction_in_strokes']:.0f}% at {d['mean_force_in_strokes']:.2f} N (operator presses "
            f"{d['planned_force']:.2f} N); path lag {d['hand_path_lag_rms_mm']:.1f} mm RMS; operator's hand force "
            f"peak {d['hand_force_peak']:.1f} N"
        ]
        for r in d.get("compare", {}).get("rows", []):
            a, b = r["two_stage"], r["one_stage"]
            lines.append(
                f"  {r['demonstration']}: two-stage {100 * a['mean_relative_error']:.2f}% error, "
                f"{100 * a['contact_fraction_in_strokes']:.0f}% contact, {a['hand_path_lag_rms_mm']:.1f} mm lag, "
                f"{a['session_time_s']:.0f} s session | one-stage {100 * b['mean_relative_error']:.2f}%, "
                f"{100 * b['contact_fraction_in_strokes']:.0f}%, {b['hand_path_lag_rms_mm']:.1f} mm, "
                f"{b['session_time_s']:.0f} s"
            )
        if "sweep" in d:
            lines.append(f"  degradation study: {len(d['sweep']['rows'])} runs in {args.out}/sweep")
        lines += common.wrote(d)
        return "\n".join(lines)

    common.emit(args, data, text)
    return common.EXIT_OK
