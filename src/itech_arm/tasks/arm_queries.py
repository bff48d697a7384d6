"""Kinematics tasks behind ``itech-arm model | fk | ik | plan | export urdf``: they compose the arm, the
kinematics and the planner, and return plain dictionaries the CLI prints as text or JSON."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from itech_arm.arm import Arm
from itech_arm.kinematics.euler import matrix_from_zyx, zyx_from_matrix
from itech_arm.kinematics.inverse import branch_of
from itech_arm.tasks.ranges import DURATION_PLAN, RATE_PLAN, check_in_limits

if TYPE_CHECKING:  # (the planner, run directories, the URDF writer: imported where plan and export use them)
    from numpy.typing import ArrayLike, NDArray

    from itech_arm.trajectory.profiles import Profile

    FloatArray = NDArray[np.float64]


def model_summary(arm: Arm) -> dict[str, Any]:
    """The description file's content: DH table, lengths, limits, masses, actuators, mounting."""
    d = arm.description
    joints = []
    for j, link in zip(d.joints, d.links, strict=True):
        a = j.actuator
        joints.append(
            {
                "name": j.name,
                "alpha": j.dh.alpha,
                "a": j.dh.a,
                "d": j.dh.d,
                "lower": j.lower,
                "upper": j.upper,
                "velocity_limit": a.velocity_limit,
                "acceleration_limit": a.acceleration_limit,
                "torque_limit": a.torque_limit,
                "motor": a.motor,
                "gear": a.gear,
                "ratio": a.ratio,
                "armature": a.armature,
                "coulomb": j.coulomb,
                "viscous": j.viscous,
                "link": link.name,
                "mass": link.mass,
                "com": list(link.com),
            }
        )
    return {
        "name": d.name,
        "source": d.source,
        "LA": d.LA,
        "LF": d.LF,
        "LE": d.LE,
        "total_length": d.LA + d.LF + d.LE,
        "link_mass_total": sum(link.mass for link in d.links),
        "tool_mass": d.sensor.mass + d.pen.mass,
        "gravity_frame0": d.mounting.gravity.tolist(),
        "home": list(d.home),
        "tool_translation": list(d.tool_translation),
        "sensor": d.sensor.model,
        "joints": joints,
    }


def pose_dict(T: FloatArray) -> dict[str, Any]:
    """A pose as position (m), ZYX Euler angles (rad) and the 4x4 matrix."""
    return {
        "position": T[:3, 3].tolist(),
        "zyx": zyx_from_matrix(T[:3, :3]).tolist(),
        "matrix": T.tolist(),
    }


def fk_report(arm: Arm, q: ArrayLike) -> dict[str, Any]:
    """Tool pose, wrist point and singularity report at ``q`` (rad)."""
    qa = np.asarray(q, dtype=np.float64)
    frames = arm.fk_frames(qa)  # the closed form (Eq. 1-4), numpy only
    T = frames[7]
    out = {
        "q": qa.tolist(),
        "tool": pose_dict(T),
        "wrist_point": frames[5, :3, 3].tolist(),
        "elbow_point": frames[3, :3, 3].tolist(),
        "branch": branch_of(qa),
    }
    out["singularity"] = arm.singularity(qa).as_dict()
    return out


def pose_from_args(position: ArrayLike | None, zyx: ArrayLike | None, matrix: ArrayLike | None) -> FloatArray:
    """A 4x4 target from a position + ZYX angles, or from 16 matrix entries (row-major)."""
    if matrix is not None:
        M = np.asarray(matrix, dtype=np.float64)
        if M.size != 16:
            raise ValueError(f"a target pose matrix needs 16 numbers (row-major 4x4), got {M.size}")
        return M.reshape(4, 4)
    if position is None:
        raise ValueError("give the target pose as a position and ZYX angles, or as a 4x4 matrix")
    T = np.eye(4)
    T[:3, 3] = np.asarray(position, dtype=np.float64)
    T[:3, :3] = matrix_from_zyx(np.zeros(3) if zyx is None else np.asarray(zyx, dtype=np.float64))
    return T


def _position_error(arm: Arm, q: FloatArray, T: FloatArray) -> float:
    """How far (m, largest coordinate) the tool at ``q`` is from ``T``'s position, by the closed-form forward
    kinematics (Eq. 1-4, numpy only: ik starts without loading Pinocchio)."""
    return float(np.abs(arm.fk_frames(q)[7, :3, 3] - T[:3, 3]).max())


def ik_report(arm: Arm, T: FloatArray, *, all_branches: bool, q_near: ArrayLike | None) -> dict[str, Any]:
    """All branches (with their pose error and whether they fit the limits) or the selected solution."""
    if all_branches:
        Q = arm.ik_all(T)
        lo, hi = arm.joint_limits
        from itech_arm.kinematics.inverse import wrap_into_limits

        W = wrap_into_limits(Q, lo, hi)
        rows: list[dict[str, Any]] = []
        for b in range(8):
            q = Q[b]
            if np.isnan(q).any():
                rows.append({"branch": b, "q": None, "within_limits": False, "error_m": None})
                continue
            err = _position_error(arm, q, T)
            rows.append({"branch": b, "q": q.tolist(), "within_limits": bool(not np.isnan(W[b]).any()), "error_m": err})
        return {"target": pose_dict(T), "branches": rows}
    q = arm.ik(T, q_near=q_near)
    return {
        "target": pose_dict(T),
        "q": q.tolist(),
        "branch": branch_of(q),
        "error_m": _position_error(arm, q, T),
    }


def plan_run(
    arm: Arm,
    waypoints: list[FloatArray],
    *,
    profile: Profile,
    rate: float,
    duration: float | None,
    out: str | Path | None,
) -> dict[str, Any]:
    """Plan a synchronised joint path, sample it and (with ``out``) write ``plan.csv`` and ``plan.png``."""
    from itech_arm.trajectory.profiles import plan

    d = arm.description
    lo, hi = arm.joint_limits
    check_in_limits(arm, waypoints)
    RATE_PLAN.check(rate, "sample rate")
    if duration is not None:
        DURATION_PLAN.check(duration, "segment duration")
    path = plan(waypoints, profile=profile, vmax=d.velocity_limits, amax=d.acceleration_limits, duration=duration)
    traj = path.sample(rate)
    vmax, amax = d.velocity_limits, d.acceleration_limits
    result: dict[str, Any] = {
        "profile": profile,
        "duration": path.duration,
        "samples": len(traj),
        "rate": rate,
        "segment_durations": [s.duration for s in path.segments],
        "peak_velocity": np.abs(traj.qd).max(axis=0).tolist(),
        "peak_acceleration": np.abs(traj.qdd).max(axis=0).tolist(),
        "velocity_limit": vmax.tolist(),
        "acceleration_limit": amax.tolist(),
    }
    if out is not None:
        from itech_arm.run.rundir import prepare_out, run_info, write_csv, write_json

        o = prepare_out(out)
        cols = (
            ["t"] + [f"q{i}" for i in range(1, 7)] + [f"qd{i}" for i in range(1, 7)] + [f"qdd{i}" for i in range(1, 7)]
        )
        write_csv(o / "plan.csv", cols, np.column_stack([traj.t, traj.q, traj.qd, traj.qdd]))
        from itech_arm.run import plots  # matplotlib only when a plot is written

        plots.joint_plot(
            o / "plan.png",
            traj.t,
            [("q", "rad", traj.q), ("qd", "rad/s", traj.qd), ("qdd", "rad/s²", traj.qdd)],
            f"{profile} plan, {path.duration:.3f} s",
            [(lo, hi), (-vmax, vmax), (-amax, amax)],
        )
        write_json(o / "metrics.json", {**result, "run": run_info("plan", profile=profile, rate=rate)})
        result["files"] = [str(o / "plan.csv"), str(o / "plan.png"), str(o / "metrics.json")]
    return result


def export_urdf(arm: Arm, out: str | Path | None) -> str:
    """The URDF text; written atomically to ``out`` when given."""
    from itech_arm.kinematics.urdf import to_urdf

    text = to_urdf(arm.description)
    if out is not None:
        from itech_arm.files import write_text  # (and tempfile: not needed for stdout)

        write_text(out, text)
    return text
