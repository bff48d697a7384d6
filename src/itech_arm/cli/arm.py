"""``itech-arm model | fk | ik | plan | export urdf``."""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from itech_arm.cli import common


def register(sub: Any) -> None:
    """Add this group's subcommands."""
    p = sub.add_parser(
        "model",
        help="print the arm description (DH table, limits, masses, actuators)",
        description="Print the arm's description file: Table 1 (modified DH), lengths, joint "
        "limits, masses, actuators and mounting.",
    )
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_model)

    p = sub.add_parser(
        "fk",
        help="forward kinematics: tool pose at joint angles",
        description="Tool pose in frame 0 (Eq. 1-4) at six joint angles, with the singularity report.",
    )
    p.add_argument("q", nargs=6, type=float, metavar="Q", help="joint angles q1..q6 (rad, or deg with --deg)")
    p.add_argument("--deg", action="store_true", help="angles in degrees")
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_fk)

    p = sub.add_parser(
        "ik",
        help="closed-form inverse kinematics: all 8 branches or the paper's choice",
        description="Closed-form IK (Eq. 5-24, corrected). Without --all: among the branches within "
        "the joint limits, the one with the least joint motion from --near (default: home). Exit "
        "code 3 when the pose is out of reach, outside the limits or singular.",
    )
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument(
        "--pose",
        nargs=6,
        type=float,
        metavar=("X", "Y", "Z", "ALPHA", "BETA", "GAMMA"),
        help="position (m) and ZYX Euler angles (rad, or deg with --deg) in frame 0",
    )
    g.add_argument("--matrix", nargs=16, type=float, metavar="M", help="the 4x4 tool pose, row-major")
    p.add_argument("--all", action="store_true", help="print all 8 branches")
    p.add_argument("--near", nargs=6, type=float, metavar="Q", help="previous joint angles for the least-motion choice")
    p.add_argument("--deg", action="store_true", help="angles (input and output) in degrees")
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_ik)

    p = sub.add_parser(
        "plan",
        help="joint-space trajectory: cubic (Eq. 26), trapezoid or quintic; CSV + PNG",
        description="Plan a synchronised joint-space path through waypoints (all joints finish "
        "together; the slowest sets the time) within the velocity and acceleration limits.",
    )
    p.add_argument("--from", dest="q_from", nargs=6, type=float, required=True, metavar="Q", help="start angles")
    p.add_argument(
        "--via", nargs=6, type=float, action="append", default=[], metavar="Q", help="a via point (repeatable)"
    )
    p.add_argument("--to", dest="q_to", nargs=6, type=float, required=True, metavar="Q", help="end angles")
    p.add_argument("--profile", choices=("cubic", "trapezoid", "quintic"), default="cubic")
    p.add_argument("--rate", type=float, default=1000.0, help="sample rate (Hz), default 1000")
    p.add_argument("--duration", type=float, help="duration of each segment (s); default: the minimum")
    p.add_argument("--deg", action="store_true", help="angles in degrees")
    p.add_argument("--out", metavar="DIR", help="write plan.csv, plan.png and metrics.json here")
    common.add_arm(p)
    common.add_json(p)
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser(
        "export",
        help="export the arm as a URDF (or, with the simulator, MJCF)",
        description="Write a model of the arm generated from its description file.",
    )
    esub = p.add_subparsers(dest="format", metavar="FORMAT", required=True)
    pu = esub.add_parser(
        "urdf",
        help="URDF: body -> frame0 -> link1..link6 -> ft_sensor, tool",
        description="Write the arm as URDF (to FILE, or stdout without it).",
    )
    pu.add_argument("file", nargs="?", metavar="FILE", help="output file (default: stdout)")
    common.add_arm(pu)
    pu.set_defaults(func=cmd_export_urdf)
    from itech_arm.cli.sim import register_export

    register_export(esub)


def _deg(values: list[float], deg: bool) -> list[float]:
    return [math.degrees(v) for v in values] if deg else values


def cmd_model(args: argparse.Namespace) -> int:
    from itech_arm.tasks.arm_queries import model_summary

    data = model_summary(common.load_arm(args))

    def text(d: dict[str, Any]) -> str:
        rows = [
            [j["name"], j["alpha"], j["a"], j["d"], j["lower"], j["upper"], j["torque_limit"], j["mass"]]
            for j in d["joints"]
        ]
        return "\n".join(
            [
                f"{d['name']}  ({d['source']})",
                f"LA = {d['LA']} m, LF = {d['LF']} m, LE = {d['LE']} m, total {d['total_length']:.5f} m; "
                f"links {d['link_mass_total']:.2f} kg + tool {d['tool_mass']:.3f} kg",
                f"gravity in frame 0: {d['gravity_frame0']} m/s^2",
                "",
                "Table 1 (Craig's modified DH) with limits (rad), torque limit (Nm) and link mass (kg):",
                common.table(["joint", "alpha", "a", "d", "lower", "upper", "tau_max", "mass"], rows),
                "",
                "actuators: "
                + "; ".join(sorted({f"{j['motor']} + {j['gear']} (ratio {j['ratio']:g})" for j in d["joints"]})),
            ]
        )

    common.emit(args, data, text)
    return common.EXIT_OK


def cmd_fk(args: argparse.Namespace) -> int:
    from itech_arm.tasks.arm_queries import fk_report

    q = common.angles(args.q, args.deg)
    assert q is not None  # argparse requires 6 values
    data = fk_report(common.load_arm(args), q)

    def text(d: dict[str, Any]) -> str:
        T = np.array(d["tool"]["matrix"])
        s = d["singularity"]
        near = [n for n in ("shoulder", "elbow", "wrist") if s[n]]
        return "\n".join(
            [
                "tool position (m, frame 0): " + "  ".join(f"{v:.6f}" for v in d["tool"]["position"]),
                "tool ZYX angles ("
                + ("deg" if args.deg else "rad")
                + "): "
                + "  ".join(f"{v:.6f}" for v in _deg(d["tool"]["zyx"], args.deg)),
                "T_E^0 =",
                "\n".join("  " + "  ".join(f"{v:10.6f}" for v in row) for row in T),
                f"branch {d['branch']}; |det J| = {s['manipulability']:.3e}, cond(J) = {s['condition']:.3g}"
                + (f"; near-singular: {', '.join(near)}" if near else ""),
            ]
        )

    common.emit(args, data, text)
    return common.EXIT_OK


def cmd_ik(args: argparse.Namespace) -> int:
    from itech_arm.tasks.arm_queries import ik_report, pose_from_args

    pose = args.pose
    zyx = None
    if pose is not None:
        zyx = [math.radians(v) for v in pose[3:]] if args.deg else pose[3:]
    T = pose_from_args(pose[:3] if pose else None, zyx, args.matrix)
    near = common.angles(args.near, args.deg, "--near")
    data = ik_report(common.load_arm(args), T, all_branches=args.all, q_near=near)

    def text(d: dict[str, Any]) -> str:
        unit = "deg" if args.deg else "rad"
        if "branches" in d:
            rows = []
            for b in d["branches"]:
                if b["q"] is None:
                    rows.append([b["branch"], *(["-"] * 6), "no solution"])
                else:
                    rows.append([b["branch"], *_deg(b["q"], args.deg), "yes" if b["within_limits"] else "no"])
            return f"all branches ({unit}):\n" + common.table(
                ["branch", "q1", "q2", "q3", "q4", "q5", "q6", "in limits"], rows
            )
        return (
            f"q ({unit}): "
            + "  ".join(f"{v:.6f}" for v in _deg(d["q"], args.deg))
            + f"   (branch {d['branch']}, position error {d['error_m']:.1e} m)"
        )

    common.emit(args, data, text)
    return common.EXIT_OK


def cmd_plan(args: argparse.Namespace) -> int:
    from itech_arm.tasks.arm_queries import plan_run

    wps = [
        common.angles(args.q_from, args.deg),
        *[common.angles(v, args.deg) for v in args.via],
        common.angles(args.q_to, args.deg),
    ]
    data = plan_run(
        common.load_arm(args),
        [np.array(w) for w in wps],
        profile=args.profile,
        rate=args.rate,
        duration=args.duration,
        out=args.out,
    )

    def text(d: dict[str, Any]) -> str:
        rows = [
            [
                f"joint {j + 1}",
                d["peak_velocity"][j],
                d["velocity_limit"][j],
                d["peak_acceleration"][j],
                d["acceleration_limit"][j],
            ]
            for j in range(6)
        ]
        lines = [
            f"{d['profile']} plan: {d['duration']:.4f} s, {d['samples']} samples at {d['rate']:g} Hz",
            common.table(["", "peak qd", "vmax", "peak qdd", "amax"], rows),
        ]
        lines += common.wrote(d)
        return "\n".join(lines)

    common.emit(args, data, text)
    return common.EXIT_OK


def cmd_export_urdf(args: argparse.Namespace) -> int:
    from itech_arm.tasks.arm_queries import export_urdf

    text = export_urdf(common.load_arm(args), args.file)
    if args.file is None:
        print(text, end="")
    else:
        print(f"wrote {args.file}")
    return common.EXIT_OK
