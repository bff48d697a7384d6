"""``itech-arm model | fk | ik | plan | export urdf|mjcf``: the arm, its kinematics, planning and exports."""

from __future__ import annotations

import argparse
import math
from typing import Any

from itech_arm.cli import common
from itech_arm.tasks.ranges import DURATION_PLAN, RATE_PLAN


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
    common.add_values(p, "q", help="joint angles q1..q6 (rad, or deg with --deg)")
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
    common.add_values(
        g, "--pose", what="values (X Y Z ALPHA BETA GAMMA)", metavar="V",
        help="position X Y Z (m) and ZYX Euler angles ALPHA BETA GAMMA (rad, or deg with --deg) in frame 0",
    )  # fmt: skip
    common.add_values(g, "--matrix", count=16, what="matrix entries", metavar="M", help="the 4x4 tool pose, row-major")
    p.add_argument("--all", action="store_true", help="print all 8 branches (exit code 3 when none exists)")
    common.add_values(p, "--near", help="previous joint angles for the least-motion choice (default: home)")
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
    common.add_values(p, "--from", dest="q_from", required=True, help="start angles (rad, or deg with --deg)")
    common.add_values(p, "--via", append=True, default=[], help="a via point (repeatable)")
    common.add_values(p, "--to", dest="q_to", required=True, help="end angles")
    p.add_argument("--profile", choices=("cubic", "trapezoid", "quintic"), default="cubic", help="motion profile")
    p.add_argument(
        "--rate", type=common.number(RATE_PLAN, "sample rate"), default=1000.0, metavar="HZ", help="sample rate (Hz)"
    )
    p.add_argument(
        "--duration", type=common.number(DURATION_PLAN, "segment duration"), metavar="S",
        help="duration of each segment (s); default: the minimum within the limits",
    )  # fmt: skip
    p.add_argument("--deg", action="store_true", help="angles in degrees (input and the printed table)")
    common.add_out(p, None, "plan.csv, plan.png and metrics.json")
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
    pm = esub.add_parser(
        "mjcf",
        help="MJCF: the MuJoCo scene (arm, F/T sensor, pen, plate)",
        description="Write the MuJoCo scene generated from the description file (to FILE, or stdout).",
    )
    pm.add_argument("file", nargs="?", metavar="FILE", help="output file (default: stdout)")
    pm.add_argument("--no-plate", action="store_true", help="the arm alone")
    common.add_arm(pm)
    pm.set_defaults(func=cmd_export_mjcf)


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
    import numpy as np

    from itech_arm.tasks.arm_queries import fk_report

    q = common.angles(args.q, args.deg)
    assert q is not None  # argparse requires 6 values
    arm = common.load_arm(args)
    data = fk_report(arm, q)

    def text(d: dict[str, Any]) -> str:
        T = np.array(d["tool"]["matrix"])
        s = d["singularity"]
        near = [n for n in ("shoulder", "elbow", "wrist") if s[n]]
        return "\n".join(
            [
                "tool position (m, frame 0): " + "  ".join(common.fixed(v) for v in d["tool"]["position"]),
                "tool ZYX angles ("
                + ("deg" if args.deg else "rad")
                + "): "
                + "  ".join(common.fixed(v) for v in _deg(d["tool"]["zyx"], args.deg)),
                "T_E^0 =",
                "\n".join("  " + "  ".join(common.fixed(v, 6, 10) for v in row) for row in T),
                f"branch {d['branch']}; |det J| = {s['manipulability']:.3e}, cond(J) = {s['condition']:.3g}"
                + (f"; near-singular: {', '.join(near)}" if near else ""),
                *_outside_limits(arm, d["q"], args.deg),
            ]
        )

    common.emit(args, data, text)
    return common.EXIT_OK


def _outside_limits(arm: Any, q: list[float], deg: bool) -> list[str]:
    """A line per joint outside its limits (fk answers anywhere; the arm cannot go there)."""
    lo, hi = arm.joint_limits
    f = math.degrees if deg else float
    unit = "deg" if deg else "rad"
    return [
        f"outside the joint limits: {arm.joint_names[j]} = {f(q[j]):.4f} {unit}, limits "
        f"[{f(lo[j]):.4f}, {f(hi[j]):.4f}] {unit}"
        for j in range(6)
        if not lo[j] - 1e-12 <= q[j] <= hi[j] + 1e-12
    ]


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
            + "  ".join(common.fixed(v) for v in _deg(d["q"], args.deg))
            + f"   (branch {d['branch']}, position error {d['error_m']:.1e} m)"
        )

    common.emit(args, data, text)
    if "branches" in data and all(b["q"] is None for b in data["branches"]):
        return common.EXIT_UNREACHABLE  # no branch reaches the pose
    return common.EXIT_OK


def cmd_plan(args: argparse.Namespace) -> int:
    import numpy as np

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

    f = math.degrees if args.deg else float
    unit = "deg" if args.deg else "rad"

    def lines(d: dict[str, Any]) -> list[str]:
        rows = [
            [
                f"joint {j + 1}",
                f(d["peak_velocity"][j]),
                f(d["velocity_limit"][j]),
                f(d["peak_acceleration"][j]),
                f(d["acceleration_limit"][j]),
            ]
            for j in range(6)
        ]
        head = ["", f"peak qd [{unit}/s]", f"vmax [{unit}/s]", f"peak qdd [{unit}/s^2]", f"amax [{unit}/s^2]"]
        return [
            f"{d['profile']} plan: {d['duration']:.4f} s, {d['samples']} samples at {d['rate']:g} Hz",
            common.table(head, rows),
        ]

    return common.finish(args, data, lines)


def cmd_export_mjcf(args: argparse.Namespace) -> int:
    from itech_arm.run.video import export_mjcf

    text = export_mjcf(common.load_arm(args), args.file, plate=not args.no_plate)
    if args.file is None:
        print(text, end="")
    else:
        print(f"wrote {args.file}")
    return common.EXIT_OK


def cmd_export_urdf(args: argparse.Namespace) -> int:
    from itech_arm.tasks.arm_queries import export_urdf

    text = export_urdf(common.load_arm(args), args.file)
    if args.file is None:
        print(text, end="")
    else:
        print(f"wrote {args.file}")
    return common.EXIT_OK
