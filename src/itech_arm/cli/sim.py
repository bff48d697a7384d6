"""``itech-arm sim track | view`` and ``itech-arm export mjcf``."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from itech_arm.cli import common
from itech_arm.cli import identify as observer_cli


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
    t.add_argument("--from", dest="q_from", nargs=6, type=float, metavar="Q", help="start angles (default: home)")
    t.add_argument(
        "--to", dest="q_to", nargs=6, type=float, metavar="Q", help="target angles (default: a move from home)"
    )
    t.add_argument("--deg", action="store_true", help="angles in degrees")
    t.add_argument("--profile", choices=("cubic", "trapezoid", "quintic"), default="cubic")
    t.add_argument("--duration", type=float, help="move duration (s); default: the minimum within the limits")
    t.add_argument("--payload", type=float, default=0.0, metavar="KG", help="payload at the tool point (kg)")
    t.add_argument(
        "--model-payload", type=float, metavar="KG", help="payload the controller assumes (default: --payload)"
    )
    t.add_argument(
        "--bandwidth", type=float, default=50.0, metavar="RAD_S", help="closed-loop bandwidth, Kp = w^2, Kd = 2w"
    )
    t.add_argument("--coriolis", action="store_true", help="add C(q, qd) qd (full computed torque)")
    t.add_argument(
        "--plate", choices=("none", "still", "sine", "ramp"), default="none", help="writing plate in the scene"
    )
    t.add_argument("--rate", type=float, help="control rate (Hz; default 1000 in simulation, 200 on the hardware)")
    t.add_argument("--out", metavar="DIR", default="runs/track", help="run directory (default runs/track)")
    t.add_argument("--render", action="store_true", help="also render run.mp4 (offscreen)")
    t.add_argument("--realtime", action="store_true", help="pace the run to the wall clock")
    t.add_argument("--backend", choices=("sim", "hardware"), default="sim", help="the simulator or the real arm")
    t.add_argument("--mdport", metavar="ENDPOINT", help="mdport endpoint for --backend hardware")
    common.add_arm(t)
    common.add_json(t)
    t.set_defaults(func=cmd_track)

    v = ssub.add_parser(
        "view",
        help="open the interactive MuJoCo viewer on the scene (needs a display)",
        description="Open MuJoCo's interactive viewer on the generated scene.",
    )
    common.add_arm(v)
    v.set_defaults(func=cmd_view)
    observer_cli.register_sim(ssub)


def register_export(esub: Any) -> None:
    """``itech-arm export mjcf``."""
    pm = esub.add_parser(
        "mjcf",
        help="MJCF: the MuJoCo scene (arm, F/T sensor, pen, plate)",
        description="Write the MuJoCo scene generated from the description file (to FILE, or stdout).",
    )
    pm.add_argument("file", nargs="?", metavar="FILE", help="output file (default: stdout)")
    pm.add_argument("--no-plate", action="store_true", help="the arm alone")
    common.add_arm(pm)
    pm.set_defaults(func=cmd_export_mjcf)


def cmd_track(args: argparse.Namespace) -> int:
    from itech_arm.tasks.track import track

    arm = common.load_arm(args)
    q_from = common.angles(args.q_from, args.deg, "--from")
    q_to = common.angles(args.q_to, args.deg, "--to")
    factory = None
    if args.backend == "hardware":
        from itech_arm.tasks.track import hardware_robot_factory

        if args.render or args.plate != "none" or args.payload:
            raise ValueError("--render, --plate and --payload are for the simulator backend")
        factory = hardware_robot_factory(args.mdport)
    elif args.plate != "none" or args.payload:
        from itech_arm.tasks.track import sim_robot_factory

        factory = sim_robot_factory(args.plate, args.payload)
    data = track(
        arm,
        q_from=None if q_from is None else np.array(q_from),
        q_to=None if q_to is None else np.array(q_to),
        profile=args.profile,
        payload_kg=args.payload,
        model_payload_kg=args.model_payload,
        duration=args.duration,
        bandwidth=args.bandwidth,
        coriolis=args.coriolis,
        control_rate=args.rate or (200.0 if args.backend == "hardware" else 1000.0),
        robot_factory=factory,
        out=args.out,
        progress=not args.json,
        realtime=args.realtime,
        render=args.render,
        plan_from_robot=args.backend == "hardware",
    )

    def text(d: dict[str, Any]) -> str:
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
        lines = [
            f"Eq. 28 tracking, {d['profile']} move of {d['duration']:.3f} s, payload {d['payload_kg']:g} kg: "
            f"RMS {d['rms_error_mrad']:.3f} mrad, max {d['max_error_mrad']:.3f} mrad, "
            f"real-time factor {d['realtime_factor']:.0f}x",
            common.table(["", "RMS [mrad]", "peak tau", "limit", "saturated"], rows),
        ]
        lines += common.wrote(d)
        return "\n".join(lines)

    common.emit(args, data, text)
    return common.EXIT_OK


def cmd_view(args: argparse.Namespace) -> int:  # pragma: no cover - needs a display
    import os

    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise OSError("no display: the interactive viewer needs one (use `sim track --render` for video)")
    from itech_arm.sim import SimRobot
    from itech_arm.sim.render import view

    sim = SimRobot(common.load_arm(args))
    view(sim.model, sim.data)
    return common.EXIT_OK


def cmd_export_mjcf(args: argparse.Namespace) -> int:
    from itech_arm.run.video import export_mjcf

    text = export_mjcf(common.load_arm(args), args.file, plate=not args.no_plate)
    if args.file is None:
        print(text, end="")
    else:
        print(f"wrote {args.file}")
    return common.EXIT_OK
