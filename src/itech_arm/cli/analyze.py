"""``itech-arm analyze torque | payload | workspace``: the paper's design analyses (Section 2.1)."""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from itech_arm.cli import common

PROFILES = ("cubic", "trapezoid", "quintic")
POINTS = ("tool", "wrist")
MASSES = ("given", "paper_total")
LIMITS = ("torque_limit", "driver", "gear_repeated_peak", "gear_momentary_peak")


def _add_config(p: argparse.ArgumentParser, flag: str, what: str, default: str) -> None:
    g = p.add_mutually_exclusive_group()
    common.add_values(g, f"--{flag}", dest=f"q_{flag}", help=f"{what} joint angles (default: {default})")
    common.add_values(
        g, f"--{flag}-pose", dest=f"pose_{flag}", what="values (X Y Z ALPHA BETA GAMMA)", metavar="V",
        help=f"{what} tool pose: position X Y Z (m) and ZYX angles, solved by the closed-form IK",
    )  # fmt: skip


def _add_torque_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--friction", action="store_true", help="add the description's joint friction to the torque")
    p.add_argument(
        "--no-armature",
        dest="armature",
        action="store_false",
        help="leave the rotor inertias (J_rotor ratio^2) out, as a model of the links alone would",
    )


def register(sub: Any) -> None:
    """Add the ``analyze`` group."""
    p = sub.add_parser(
        "analyze",
        help="design analyses: torque along a move, largest payload, workspace",
        description="The paper's design analyses (Section 2.1) on the dynamic model: joint torques along a "
        "trajectory against the actuators' ratings, the largest payload, the reachable workspace.",
    )
    asub = p.add_subparsers(dest="analysis", metavar="ANALYSIS", required=True)

    t = asub.add_parser(
        "torque",
        help="torques, speeds and power a planned move needs, against each actuator's ratings",
        description="Plan a synchronised joint move (cubic Eq. 26, trapezoid or quintic), then report per "
        "joint the peak and RMS torque (joint side: Eq. 27 with the rotor inertia, and gear side), peak "
        "speed and mechanical power against the motor x ratio (the paper's 71 Nm), the 5 A driver, and the "
        "Harmonic Drive's ratings. Friction is not included unless --friction. Exit code 1 with --check "
        "when a joint exceeds its torque limit, its gear's repeated peak torque or its speed limit.",
    )
    _add_config(t, "from", "start", "the most extended pose within the limits, (0, 5, 0, 5, 0, 0) deg")
    common.add_values(t, "--via", append=True, default=[], help="a via point (repeatable)")
    _add_config(t, "to", "end", "the home pose")
    t.add_argument("--profile", choices=PROFILES, default="cubic", help="motion profile (default cubic, Eq. 26)")
    t.add_argument("--duration", type=float, help="duration of each segment (s); default: the minimum")
    t.add_argument("--payload", type=float, default=0.0, metavar="KG", help="payload (kg), default 0")
    t.add_argument("--point", choices=POINTS, default="tool", help="where the payload sits (default: tool point)")
    _add_torque_options(t)
    t.add_argument("--rate", type=float, default=500.0, help="samples per second (default 500)")
    t.add_argument("--deg", action="store_true", help="angles (joints and pose) in degrees")
    t.add_argument("--check", action="store_true", help="exit 1 if a limit is exceeded")
    t.add_argument("--out", metavar="DIR", help="write timeseries.csv, metrics.json and torque.png here")
    common.add_arm(t)
    common.add_json(t)
    t.set_defaults(func=cmd_torque)
    common.add_view(t, live=False)  # --no-rrd (with --out)

    y = asub.add_parser(
        "payload",
        help="largest payload (bisection) and holding torque, beside the paper's figures",
        description="Holding torque at the most extended pose; the largest payload (bisection) with one "
        "joint moving at a time and with all joints moving together, under the given profiles; the paper's "
        "figures beside ours under each reading of where the payload sits (tool or wrist point) and of the "
        "masses (as given, 8.43 kg, or scaled to the paper's 7.2 kg). Moves: STROKE from the start pose and "
        "back, rest to rest, minimum time within the velocity and acceleration limits.",
    )
    y.add_argument("--payload", type=float, default=2.0, metavar="KG", help="payload for the torques (default 2)")
    y.add_argument("--profile", choices=PROFILES, action="append", help="profile (repeatable; default all three)")
    y.add_argument("--point", choices=POINTS, action="append", help="payload point (repeatable; default both)")
    y.add_argument(
        "--masses", choices=MASSES, action="append", help="mass reading (repeatable; default both): "
        "given = the module masses, paper_total = scaled to 7.2 kg",
    )  # fmt: skip
    common.add_values(
        y, "--from", dest="q_from", append=True,
        help="a start pose (repeatable; default: the most extended pose within the limits, with theta1 = 0 and "
        "turned about the arm's axis to theta1 = 175 deg, so that the moves lower and raise the arm)",
    )  # fmt: skip
    y.add_argument("--stroke", type=float, default=90.0, metavar="DEG", help="joint travel of each move (deg)")
    y.add_argument("--limit", choices=LIMITS, default="torque_limit", help="the rating checked (default torque_limit)")
    _add_torque_options(y)
    y.add_argument("--rate", type=float, default=250.0, help="samples per second (default 250)")
    y.add_argument("--tol", type=float, default=1e-3, metavar="KG", help="bisection tolerance (default 0.001 kg)")
    y.add_argument("--ceiling", type=float, default=50.0, metavar="KG", help="largest payload tried (default 50)")
    y.add_argument("--deg", action="store_true", help="--from in degrees")
    y.add_argument("--out", metavar="DIR", help="write metrics.json, payload.csv and payload.png here")
    common.add_arm(y)
    common.add_json(y)
    y.set_defaults(func=cmd_payload)

    w = asub.add_parser(
        "workspace",
        help="reachable volume of the tool point and a manipulability map",
        description="Sample the tool point's reachable workspace within the joint limits on a voxel grid "
        "(uniform samples, then a flood from the frontier), report its volume and bounding box, and map the "
        "manipulability |det J| (Eq. 25) with the singular surfaces theta2 = 0, theta4 = 0, theta5 = +-90 deg.",
    )
    w.add_argument("--samples", type=int, default=500_000, help="uniform samples to start with (default 500000)")
    w.add_argument("--voxel", type=float, default=0.02, metavar="M", help="voxel edge (m, default 0.02)")
    w.add_argument("--seed", type=int, default=0, help="random seed")
    w.add_argument("--out", metavar="DIR", help="write metrics.json and workspace.png here")
    common.add_arm(w)
    common.add_json(w)
    w.set_defaults(func=cmd_workspace)


def _progress(args: argparse.Namespace) -> bool:
    return not args.json and sys.stderr.isatty()


def _pose(values: list[float] | None, deg: bool) -> Any:
    if values is None:
        return None
    from itech_arm.tasks.arm_queries import pose_from_args

    zyx = [math.radians(v) for v in values[3:]] if deg else values[3:]
    return pose_from_args(values[:3], zyx, None)


def cmd_torque(args: argparse.Namespace) -> int:
    import numpy as np

    from itech_arm.dynamics.analysis import most_extended_pose
    from itech_arm.tasks.analyze import joint_target, torque_run

    arm = common.load_arm(args)
    if args.q_from is None and args.pose_from is None:
        q_from = most_extended_pose(arm.description)
    else:
        q_from = joint_target(arm, common.angles(args.q_from, args.deg, "--from"), _pose(args.pose_from, args.deg))
    if args.q_to is None and args.pose_to is None:
        q_to = arm.home
    else:
        q_to = joint_target(arm, common.angles(args.q_to, args.deg, "--to"), _pose(args.pose_to, args.deg), q_from)
    vias = [np.array(common.angles(v, args.deg, "--via")) for v in args.via]
    data = torque_run(
        arm,
        [q_from, *vias, q_to],
        profile=args.profile,
        duration=args.duration,
        payload_kg=args.payload,
        point=args.point,
        friction=args.friction,
        armature=args.armature,
        rate=args.rate,
        out=args.out,
    )

    def text(d: dict[str, Any]) -> str:
        rows = []
        for j in d["joints"]:
            r = j["ratings"]
            rows.append(
                [
                    j["joint"],
                    j["peak_torque"],
                    j["rms_torque"],
                    r["torque_limit"],
                    r["driver"],
                    j["peak_gear_torque"],
                    r["gear_repeated_peak"],
                    j["rms_gear_torque"],
                    r["gear_rated"],
                    j["peak_speed"],
                    r["velocity_limit"],
                    j["peak_power"],
                ]
            )
        head = ["joint", "peak tau", "RMS tau", "tau max", "5 A drive", "peak gear", "gear peak", "RMS gear"]
        head += ["gear rated", "peak qd", "vmax", "peak P"]
        lu = d["largest_utilisation"]
        lines = [
            f"{d['profile']} move, {d['duration']:.3f} s ({d['samples']} samples), {d['payload_kg']:g} kg at the "
            f"{d['payload_point']} point; torque: {d['torque']}",
            "torques in Nm (joint side; gear = through the Harmonic Drive), speed rad/s, power W",
            common.table(head, rows, fmt="{:>10.2f}"),
            f"within limits: {'yes' if d['within_limits'] else 'NO'} (largest: {lu['joint']} at "
            f"{100 * lu['of_torque_limit']:.0f}% of its torque limit)",
        ]
        over = [f"{j['joint']}: {k}" for j in d["joints"] for k, ok in j["checks"].items() if not ok]
        if over:
            lines.append("not met: " + "; ".join(over))
        lines += common.wrote(d)
        return "\n".join(lines)

    common.emit(args, data, text)
    if args.check and not data["within_limits"]:
        return common.EXIT_FAILED
    return common.EXIT_OK


def cmd_payload(args: argparse.Namespace) -> int:
    import numpy as np

    from itech_arm.tasks.analyze import payload_run

    starts = None if args.q_from is None else [np.array(common.angles(q, args.deg, "--from")) for q in args.q_from]
    profiles: Any = tuple(dict.fromkeys(args.profile or PROFILES))  # argparse checked the choices
    points: Any = tuple(dict.fromkeys(args.point or POINTS))
    data = payload_run(
        common.load_arm(args),
        payload_kg=args.payload,
        profiles=profiles,
        points=points,
        masses=tuple(dict.fromkeys(args.masses or MASSES)),
        starts=starts,
        stroke=math.radians(args.stroke),
        limit=args.limit,
        friction=args.friction,
        armature=args.armature,
        rate=args.rate,
        tol_kg=args.tol,
        ceiling_kg=args.ceiling,
        out=args.out,
        progress=_progress(args),
    )
    common.emit(args, data, payload_text)
    return common.EXIT_OK


def payload_text(d: dict[str, Any]) -> str:
    """The paper-vs-ours table of :func:`~itech_arm.tasks.analyze.payload_run` as text."""
    import numpy as np

    labels = [r["label"] for r in d["readings"]]
    width = max(len(r["figure"]) + len(r["unit"]) + 3 for r in d["paper"])
    cw = max(17, *(len(x) for x in labels))
    lines = [
        f"payload analyses; torque: {d['torque']}; limit: {d['limit']} "
        f"({', '.join(f'{v:g}' for v in d['limits_nm'])} Nm)",
        f"moves: {math.degrees(d['stroke']):g} deg and back, rest to rest in minimum time within vmax and amax, "
        "from each start (deg): " + "; ".join(str(np.degrees(q).round(1).tolist()) for q in d["starts"]),
        "each figure is the worst over the starts",
        "",
        "figure".ljust(width) + "paper".rjust(7) + "".join(x.rjust(cw + 2) for x in labels),
    ]
    short = {name: name for name in d["joint_names"]}
    for r in d["paper"]:
        cells = []
        lim = r.get("limiting_joint", {})
        for x in labels:
            v = r["ours"][x]
            cell = "" if v is None else (">= " if r["unit"] == "kg" and v >= d["ceiling_kg"] else "") + f"{v:.2f}"
            if lim.get(x):
                cell += f" ({short[lim[x]]})"
            cells.append(cell.rjust(cw + 2))
        paper = "" if r["paper"] is None else f"{r['paper']:g}"
        lines.append(f"{r['figure']} [{r['unit']}]".ljust(width) + paper.rjust(7) + "".join(cells))
    lines.append("(in parentheses: the joint that limits the payload; >= marks the search ceiling, --ceiling)")
    lines += common.wrote(d)
    return "\n".join(lines)


def cmd_workspace(args: argparse.Namespace) -> int:
    from itech_arm.tasks.analyze import workspace_run

    data = workspace_run(
        common.load_arm(args),
        samples=args.samples,
        voxel=args.voxel,
        seed=args.seed,
        out=args.out,
        progress=_progress(args),
    )

    def text(d: dict[str, Any]) -> str:
        lo, hi = d["bbox_min"], d["bbox_max"]
        q = d["manipulability_quantiles"]
        ns = d["near_singular_share"]
        lines = [
            f"reachable workspace of the tool point (joint limits only, no self-collision): "
            f"{d['volume_m3']:.3f} m^3 (between {d['volume_inner_m3']:.3f} and {d['volume_outer_m3']:.3f}; "
            f"{100 * d['voxel']:g} cm voxels; a ball of the arm's length: {d['ball_m3']:.3f})",
            f"{d['evaluations']:,} configurations ({d['samples']:,} uniform, then {d['rounds']} rounds from the "
            "frontier)",
            "bounding box (m, frame 0): "
            + ", ".join(f"{a} {lo[i]:+.3f} .. {hi[i]:+.3f}" for i, a in enumerate(("x0", "y0", "z0")))
            + f"; largest reach {d['reach_max']:.4f} m of {d['reach_nominal']:.4f}",
            f"manipulability |det J| / (LA^2 LF = {d['manipulability_max']:.5f}): 5% {q['5%']:.3f}, median "
            f"{q['50%']:.3f}, 95% {q['95%']:.3f}; below 0.05 in {100 * d['share_below_5_percent']:.1f}% of "
            f"the samples; smallest within the limits {d['manipulability_min_within_limits']:.1e}",
            f"within {d['near_singular_threshold']:g} of a singular surface (|sin|, |sin|, |cos|): "
            + ", ".join(f"{k} {100 * v:.2f}%" for k, v in ns.items())
            + f"; the theta5 limits keep |cos theta5| >= {d['cos_theta5_at_limits']:.3f}",
        ]
        r = d["encoder_resolution"]
        w = r["worst_case_um"]
        lines.append(
            f"tool-point resolution of the encoders (one count on every joint, the worst case; "
            f"{r['configurations']:,} configurations): median {w['50%']:.1f} um, 95% {w['95%']:.1f} um, "
            f"max {w['max']:.1f} um; at home {r['home_worst_case_um']:.1f} um (one count = "
            + ", ".join(f"{x:.2f}" for x in r["joint_count_urad"])
            + " urad at joints 1-6)"
        )
        lines += common.wrote(d)
        return "\n".join(lines)

    common.emit(args, data, text)
    return common.EXIT_OK
