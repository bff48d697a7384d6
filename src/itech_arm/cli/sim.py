"""``itech-arm sim track | view | excite | collide``: scenarios on the simulated arm (MuJoCo)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from itech_arm.bounds import Range
from itech_arm.cli import common
from itech_arm.cli.identify import WORKFLOW
from itech_arm.tasks.ranges import RATE, SEED

PAYLOAD = Range(0.0, 20.0, "kg")
BANDWIDTH = Range(0.0, 500.0, "rad/s", lo_open=True)
MOVE_TIME = Range(0.0, 600.0, "s", lo_open=True)
TRUTH_ERROR = Range(0.0, 0.9, "")
PERIODS = Range(1, 1000, "", integer=True)
PERIOD = Range(2.0, 120.0, "s")
HARMONICS = Range(2, 50, "", integer=True)
CANDIDATES = Range(1, 10_000, "", integer=True)
ITERATIONS = Range(0, 10_000, "", integer=True)
OBSTACLE_STIFFNESS = Range(0.0, 1e6, "N/m")
IMPACTS = Range(0, 10_000, "", integer=True)
IMPACT_FORCE = Range(0.0, 500.0, "N", lo_open=True)
MINUTES = Range(0.0, 600.0, "min")
MARGIN = Range(1.0, 100.0, "")


def register(sub: Any) -> None:
    """Add this group's subcommands."""
    p = sub.add_parser(
        "sim",
        help="run scenarios in the MuJoCo simulator",
        description="Scenarios on the simulated arm (MuJoCo): see each subcommand's --help.",
    )
    ssub = p.add_subparsers(dest="scenario", metavar="SCENARIO", required=True)

    t = ssub.add_parser(
        "track",
        help="a planned joint move under the computed-torque PD law (Eq. 28)",
        description="Plan a synchronised joint move (cubic, trapezoid or quintic) and track it with "
        "Eq. 28, tau = D(q)(qdd_ref + Kp e + Kd e') + g(q). Writes timeseries.csv, metrics.json and "
        "tracking.png into --out.",
    )
    common.add_values(t, "--from", dest="q_from", help="start angles (default: home)")
    common.add_values(t, "--to", dest="q_to", help="target angles (default: a move from home)")
    t.add_argument("--deg", action="store_true", help="angles in degrees")
    t.add_argument("--profile", choices=("cubic", "trapezoid", "quintic"), default="cubic", help="motion profile")
    t.add_argument(
        "--duration", type=common.number(MOVE_TIME, "move duration"), metavar="S",
        help="move duration (s); default: the minimum within the limits",
    )  # fmt: skip
    t.add_argument(
        "--payload", type=common.number(PAYLOAD, "payload"), default=0.0, metavar="KG",
        help="payload at the tool point (kg)",
    )  # fmt: skip
    t.add_argument(
        "--model-payload", type=common.number(PAYLOAD, "model payload"), metavar="KG",
        help="payload the controller assumes (default: --payload)",
    )  # fmt: skip
    t.add_argument(
        "--bandwidth", type=common.number(BANDWIDTH, "bandwidth"), default=50.0, metavar="RAD_S",
        help="closed-loop bandwidth (rad/s), Kp = w^2, Kd = 2w",
    )  # fmt: skip
    t.add_argument("--coriolis", action="store_true", help="add C(q, qd) qd (full computed torque)")
    t.add_argument(
        "--plate", choices=("none", "still", "sine", "ramp"), default="none", help="writing plate in the scene"
    )
    t.add_argument(
        "--rate", type=common.number(RATE, "control rate"), metavar="HZ",
        help="control rate (Hz; default 1000 in simulation, 200 on the hardware)",
    )  # fmt: skip
    common.add_out(t, "runs/track", "timeseries.csv, metrics.json and tracking.png")
    t.add_argument("--render", action="store_true", help="also render run.mp4 (offscreen)")
    common.add_realtime(t)
    common.add_backend(t, ft=False)
    common.add_arm(t)
    common.add_json(t)
    t.set_defaults(func=cmd_track)
    common.add_view(t, live=False)  # --no-rrd

    v = ssub.add_parser(
        "view",
        help="open the interactive MuJoCo viewer on the scene (needs a display)",
        description="Open MuJoCo's interactive viewer on the generated scene.",
    )
    common.add_arm(v)
    v.set_defaults(func=cmd_view)
    _register_excite_collide(ssub)


def _register_excite_collide(ssub: Any) -> None:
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
        "--truth-error", type=common.number(TRUTH_ERROR, "truth error"), default=0.2, metavar="X",
        help="perturb the nominal arm's parameters by this fraction (0: the simulated arm is the nominal one)",
    )  # fmt: skip
    e.add_argument(
        "--periods", type=common.number(PERIODS, "periods"), default=4, metavar="N", help="excitation periods"
    )
    e.add_argument(
        "--period", type=common.number(PERIOD, "excitation period"), default=10.0, metavar="S",
        help="excitation period (s)",
    )  # fmt: skip
    e.add_argument(
        "--harmonics", type=common.number(HARMONICS, "harmonics"), default=5, metavar="N",
        help="Fourier harmonics per joint",
    )  # fmt: skip
    e.add_argument(
        "--candidates", type=common.number(CANDIDATES, "candidates"), default=40, metavar="N",
        help="random starts of the optimisation",
    )  # fmt: skip
    e.add_argument(
        "--iterations", type=common.number(ITERATIONS, "iterations"), default=40, metavar="N",
        help="L-BFGS-B iterations",
    )  # fmt: skip
    common.add_current_noise(e)
    common.add_sensing(e)
    e.add_argument("--seed", type=common.number(SEED, "seed"), default=0, metavar="N", help="random seed")
    common.add_arm(e)
    common.add_json(e)
    e.set_defaults(func=cmd_excite)
    common.add_view(e, live=False)  # --no-rrd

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
    common.add_truth_model(c)
    c.add_argument(
        "--reaction", choices=("stop", "compliant", "none"), default="stop",
        help="what the arm does on a detection: hold, float, or only record",
    )  # fmt: skip
    c.add_argument(
        "--stiffness", type=common.number(OBSTACLE_STIFFNESS, "obstacle stiffness"), default=3000.0, metavar="N_M",
        help="the obstacle's spring (N/m; 0: rigid)",
    )  # fmt: skip
    c.add_argument("--impacts", type=common.number(IMPACTS, "test pushes"), default=20, metavar="N", help="test pushes")
    c.add_argument(
        "--impact-force", type=common.number(IMPACT_FORCE, "push force"), default=20.0, metavar="N",
        help="each test push's force (N)",
    )  # fmt: skip
    c.add_argument(
        "--false-alarm-minutes", type=common.number(MINUTES, "false-alarm session"), default=0.0, metavar="MIN",
        help="minutes of collision-free writing, counting false alarms (0: none)",
    )  # fmt: skip
    c.add_argument("--thresholds", metavar="FILE", help="thresholds.json of an earlier run (default: calibrate)")
    c.add_argument(
        "--margin", type=common.number(MARGIN, "calibration margin"), default=1.5, metavar="X",
        help="calibration margin over the largest collision-free residual",
    )  # fmt: skip
    common.add_current_noise(c)
    common.add_backend(c)
    c.add_argument("--seed", type=common.number(SEED, "seed"), default=0, metavar="N", help="random seed")
    common.add_parallel(c)
    common.add_arm(c, "the simulated arm's description when --truth is not given")
    common.add_json(c)
    c.set_defaults(func=cmd_collide)
    common.add_view(c, live=False, background=False)  # --no-rrd (the parts are cases: each records its own)


def cmd_track(args: argparse.Namespace) -> int:
    import numpy as np

    from itech_arm.tasks.track import TrackSetup, backend_factory, track

    arm = common.load_arm(args)
    q_from = common.angles(args.q_from, args.deg, "--from")
    q_to = common.angles(args.q_to, args.deg, "--to")
    hardware = args.backend == "hardware"
    if hardware and args.render:
        raise ValueError("--render is for the simulator backend")
    factory = backend_factory(common.backend(args), args.plate, args.payload)
    setup = TrackSetup(
        q_from=None if q_from is None else np.array(q_from),
        q_to=None if q_to is None else np.array(q_to),
        profile=args.profile,
        payload_kg=args.payload,
        model_payload_kg=args.model_payload,
        duration=args.duration,
        bandwidth=args.bandwidth,
        coriolis=args.coriolis,
        control_rate=args.rate or (200.0 if hardware else 1000.0),
    )
    data = track(
        arm,
        setup,
        robot_factory=factory,
        out=args.out,
        progress=not args.json,
        realtime=args.realtime,
        render=args.render,
        plan_from_robot=hardware,
    )

    def lines(d: dict[str, Any]) -> list[str]:
        rows = [
            [
                f"joint {j + 1}",
                d["rms_error_rad"][j] * 1e3,
                d["peak_torque"][j],
                d["torque_limit"][j],
                d["torque_saturated_ticks"][j],
            ]
            for j in range(6)
        ]
        return [
            f"Eq. 28 tracking, {d['profile']} move of {d['duration']:.3f} s, payload {d['payload_kg']:g} kg: "
            f"RMS {d['rms_error_mrad']:.3f} mrad, max {d['max_error_mrad']:.3f} mrad, "
            f"real-time factor {d['realtime_factor']:.0f}x",
            common.table(["", "RMS [mrad]", "peak tau [Nm]", "limit [Nm]", "saturated [ticks]"], rows),
        ]

    return common.finish(args, data, lines)


def cmd_view(args: argparse.Namespace) -> int:  # pragma: no cover - needs a display
    import os

    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise OSError("no display: the interactive viewer needs one (use `sim track --render` for video)")
    from itech_arm.sim import SimRobot
    from itech_arm.sim.render import view

    sim = SimRobot(common.load_arm(args))
    view(sim.model, sim.data)
    return common.EXIT_OK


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
    data = excite(
        arm,
        truth=truth,
        out=args.out,
        periods=args.periods,
        period=args.period,
        harmonics=args.harmonics,
        candidates=args.candidates,
        iterations=args.iterations,
        sensing=common.current_sensing(args),
        seed=args.seed,
        progress=not args.json,
        backend=common.backend(args),
    )

    def lines(d: dict[str, Any]) -> list[str]:
        e, v = d["excitation"], d["validation"]
        return [
            f"excitation: {e['duration']:.0f} s, condition number {e['condition']:.1f} (best random "
            f"{e['condition_random_best']:.1f}), tracking {e['tracking_rms_mrad']:.2f} mrad RMS; validation "
            f"{v['duration']:.0f} s; simulated arm: {d['truth']}"
        ]

    return common.finish(args, data, lines)


def cmd_collide(args: argparse.Namespace) -> int:

    from itech_arm.control.collision import Thresholds
    from itech_arm.tasks.collide import study

    truth, model = common.truth_and_model(args)
    th = None
    if args.thresholds:
        try:
            th = Thresholds.from_dict(json.loads(Path(args.thresholds).read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"--thresholds {args.thresholds}: cannot read: {exc}") from None
    data = common.run_study(
        lambda: study(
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
            sensing=common.current_sensing(args),
            seed=args.seed,
            progress=not args.json,
            backend=common.backend(args),
            workers=args.workers,
            cluster=args.cluster,
        )
    )

    def lines(d: dict[str, Any]) -> list[str]:
        c = d["collision"]
        delay = "not detected" if c["delay_ms"] is None else f"{c['delay_ms']:.0f} ms after contact"
        at = c["force_at_detection_N"]
        if c.get("truth_missing"):  # hardware: what the monitor saw, nothing about the obstacle itself
            seen = "no detection" if c["detected_s"] is None else f"a detection at {c['detected_s']:.3f} s"
            delay = f"{seen} (joints {c['detection_joints']}); the obstacle's force and onset are not known"
        out = [
            f"obstacle on the forearm: detected {delay} (contact force then {at:.1f} N); reaction "
            f"{c['reaction']}: peak {c['peak_force_N']:.1f} N, final {c['final_force_N']:.1f} N"
            if at is not None
            else f"obstacle on the forearm: {delay}"
            + (f"; peak {c['peak_force_N']:.1f} N" if c["peak_force_N"] is not None else "")
        ]
        if "impacts" in d:
            i = d["impacts"]
            med = "-" if i["delay_ms_median"] is None else f"{i['delay_ms_median']:.1f}"
            out.append(
                f"{i['pushes']} pushes of {i['force_N']:g} N: {i['within_20ms']} detected within 20 ms, "
                f"{i['detected']} in all, median delay {med} ms; {i['false_alarms_outside_pushes']} alarms outside"
            )
        if "false_alarms" in d:
            f = d["false_alarms"]
            out.append(
                f"{f['duration_s'] / 60:.1f} min of writing without collisions: {f['false_alarms']} false alarm(s); "
                f"largest residual {max(f['max_residual_over_threshold']):.2f} x its threshold"
            )
        return [*out, "wrote " + str(args.out)]

    common.emit(args, data, lambda d: "\n".join(lines(d)))
    return common.EXIT_OK
