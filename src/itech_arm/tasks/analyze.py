"""Design analyses behind ``itech-arm analyze torque | payload | workspace`` (the paper's Section 2.1, which used
ANSYS): they compose the arm, the planner and :mod:`itech_arm.dynamics.analysis`, return plain dictionaries the
CLI prints as text or JSON, and with ``out`` write a run directory (CSV, ``metrics.json``, PNG).

What the torque figures include, by default: Eq. 27 with the rotor inertia reflected through each gear
(armature), no friction (``friction=True`` adds the description's Coulomb + viscous model; ``armature=False``
leaves the rotors out, as a structural model of the links alone would).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from itech_arm.arm import Arm
from itech_arm.dynamics.analysis import (
    LIMIT_KINDS,
    PAPER_TOTAL_MASS,
    PAYLOAD_POINTS,
    LimitKind,
    LoadModel,
    PayloadLimit,
    PayloadPoint,
    Ratings,
    TorqueMetrics,
    TorqueProfile,
    accelerating_torque,
    accelerating_utilisation,
    extended_starts,
    largest_payload,
    most_extended_pose,
    move_target,
    sample_segments,
    trajectory_utilisation,
    with_link_mass_total,
)
from itech_arm.files import write_text
from itech_arm.kinematics.workspace import Workspace, manipulability, reachable_workspace
from itech_arm.model.description import ArmDescription
from itech_arm.run.rundir import prepare_out, run_info, save_figure, write_csv, write_json
from itech_arm.tasks.ranges import check_in_limits
from itech_arm.trajectory.profiles import PROFILES, Profile, Trajectory, plan

FloatArray = NDArray[np.float64]
MASS_READINGS = ("given", "paper_total")
"""``given``: the module masses as printed (8.43 kg); ``paper_total``: scaled to the stated 7.2 kg."""

# The paper's figures (Section 2.1; SPEC.md 1.6).
PAPER_HOLDING_TORQUE = 20.0  # Nm, shoulder 2, 2 kg, most extended pose, one joint moving
PAPER_HOLDING_PAYLOAD = 2.0  # kg
PAPER_ONE_JOINT_PAYLOAD = 6.0  # kg, one joint driven up to 71 Nm
PAPER_ALL_JOINTS_TORQUE = 50.0  # Nm, shoulder 1, all joints moving
PAPER_ALL_JOINTS_PAYLOAD = 3.5  # kg


@contextmanager
def _bar(total: int, desc: str, enabled: bool) -> Iterator[Any]:
    from tqdm import tqdm

    with tqdm(total=total, desc=desc, disable=not enabled, leave=False, unit="step") as bar:
        yield bar


def joint_target(arm: Arm, q: ArrayLike | None, pose: FloatArray | None, near: ArrayLike | None = None) -> FloatArray:
    """A configuration given as joint angles (rad) or as a tool pose (4x4, frame 0) solved by the closed-form IK
    (the paper's choice: within the limits, least motion from ``near``, the home pose if None)."""
    if q is not None:
        qa = np.asarray(q, dtype=np.float64)
        if qa.shape != (6,) or not np.isfinite(qa).all():
            raise ValueError(f"joint angles must be 6 finite numbers, got {np.asarray(q).tolist()!r}")
        return qa
    if pose is None:
        raise ValueError("give a configuration as joint angles or as a tool pose")
    return arm.ik(pose, q_near=near)


def _joint_rows(arm: Arm, m: TorqueMetrics, r: Ratings) -> list[dict[str, Any]]:
    rows = []
    for j, name in enumerate(arm.joint_names):
        rows.append(
            {
                "joint": name,
                "peak_torque": float(m.peak_torque[j]),
                "rms_torque": float(m.rms_torque[j]),
                "peak_gear_torque": float(m.peak_gear_torque[j]),
                "rms_gear_torque": float(m.rms_gear_torque[j]),
                "peak_speed": float(m.peak_speed[j]),
                "peak_power": float(m.peak_power[j]),
                "ratings": r.joint(j),
                "checks": {
                    "peak_torque <= torque_limit": bool(m.peak_torque[j] <= r.torque_limit[j]),
                    "peak_torque <= driver": bool(m.peak_torque[j] <= r.driver[j]),
                    "rms_torque <= motor_continuous": bool(m.rms_torque[j] <= r.motor_continuous[j]),
                    "peak_gear_torque <= gear_repeated_peak": bool(m.peak_gear_torque[j] <= r.gear_repeated_peak[j]),
                    "rms_gear_torque <= gear_rated": bool(m.rms_gear_torque[j] <= r.gear_rated[j]),
                    "peak_speed <= velocity_limit": bool(m.peak_speed[j] <= r.velocity_limit[j] * (1 + 1e-9)),
                },
            }
        )
    return rows


# --- itech-arm analyze torque -----------------------------------------------------------------------------------
def torque_run(
    arm: Arm,
    waypoints: Sequence[FloatArray],
    *,
    profile: Profile = "cubic",
    duration: float | None = None,
    payload_kg: float = 0.0,
    point: PayloadPoint = "tool",
    friction: bool = False,
    armature: bool = True,
    rate: float = 500.0,
    out: str | Path | None = None,
) -> dict[str, Any]:
    """The torques a planned move needs: per joint peak and RMS torque (joint and gear side), peak speed and
    peak mechanical power, against every rating of the actuator (:class:`Ratings`).

    With ``out``: ``timeseries.csv`` (t, q, qd, qdd, tau, tau_gear, P per joint), ``metrics.json`` and
    ``torque.png``.
    """
    d = arm.description
    W = [np.asarray(w, dtype=np.float64) for w in waypoints]
    check_in_limits(arm, W)
    path = plan(W, profile=profile, vmax=d.velocity_limits, amax=d.acceleration_limits, duration=duration)
    traj = sample_segments(path, rate)
    load = LoadModel(d, point=point, armature=armature, friction=friction, payload_kg=payload_kg)
    prof = load.torques(traj)
    m = TorqueMetrics.of(prof)
    r = Ratings.of(d)
    rows = _joint_rows(arm, m, r)
    util = m.utilisation(r, "torque_limit")
    worst = int(np.argmax(util))
    within = all(all(row["checks"][k] for k in _HARD_CHECKS) for row in rows)
    result: dict[str, Any] = {
        "profile": profile,
        "duration": path.duration,
        "samples": len(traj),
        "waypoints": [w.tolist() for w in W],
        "payload_kg": float(payload_kg),
        "payload_point": point,
        "friction": friction,
        "armature": armature,
        "torque": "Eq. 27"
        + (" + rotor inertia" if armature else " (links only)")
        + (" + friction" if friction else " (no friction)"),
        "joints": rows,
        "within_limits": within,
        "largest_utilisation": {"joint": arm.joint_names[worst], "of_torque_limit": float(util[worst])},
    }
    if out is not None:
        o = prepare_out(out)
        _write_timeseries(o / "timeseries.csv", prof)
        _torque_plot(o / "torque.png", prof, r, f"{profile} move, {payload_kg:g} kg at the {point} point")
        write_json(
            o / "metrics.json",
            {
                **result,
                "run": run_info(
                    "analyze torque", profile=profile, payload_kg=payload_kg, point=point, friction=friction,
                    armature=armature, rate=rate, duration=duration,
                ),
            },
        )  # fmt: skip
        result["files"] = [str(o / f) for f in ("timeseries.csv", "metrics.json", "torque.png")]
    return result


_HARD_CHECKS = ("peak_torque <= torque_limit", "peak_gear_torque <= gear_repeated_peak", "peak_speed <= velocity_limit")
"""The checks ``within_limits`` needs; the thermal (RMS) and driver checks are reported beside them."""


def _write_timeseries(path: Path, p: TorqueProfile) -> None:
    cols = ["t"]
    for k in ("q", "qd", "qdd", "tau", "tau_gear", "P"):
        cols += [f"{k}{i}" for i in range(1, 7)]
    write_csv(path, cols, np.column_stack([p.t, p.q, p.qd, p.qdd, p.tau, p.tau_gear, p.power]))


def _torque_plot(path: Path, p: TorqueProfile, r: Ratings, title: str) -> None:
    from itech_arm.run import plots  # matplotlib only when a plot is written

    fig, axes = plots.figure(3, 1, (9.5, 8.5))
    for j in range(6):
        style = plots.curve_style(j)
        (line,) = axes[0, 0].plot(p.t, p.tau[:, j], label=f"joint {j + 1}", **style)
        c = line.get_color()
        axes[0, 0].plot(p.t, p.tau_gear[:, j], color=c, ls="--", lw=0.8)
        for s in (-1, 1):
            axes[0, 0].axhline(s * r.torque_limit[j], color=c, ls=":", lw=0.8)
        axes[1, 0].plot(p.t, p.qd[:, j], **style)
        for s in (-1, 1):
            axes[1, 0].axhline(s * r.velocity_limit[j], color=c, ls=":", lw=0.8)
        axes[2, 0].plot(p.t, p.power[:, j], **style)
    axes[0, 0].set_ylabel("torque [Nm]\n(solid joint, dashed gear)")
    axes[1, 0].set_ylabel("speed [rad/s]")
    axes[2, 0].set_ylabel("power [W]")
    axes[2, 0].set_xlabel("time [s]")
    axes[0, 0].set_title(f"{title}; dotted: limits")
    axes[0, 0].legend(ncol=6, fontsize=7, loc="upper right")
    for ax in axes[:, 0]:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


# --- itech-arm analyze payload ----------------------------------------------------------------------------------
def _reading_desc(desc: ArmDescription, masses: str) -> ArmDescription:
    if masses == "given":
        return desc
    if masses == "paper_total":
        return with_link_mass_total(desc, PAPER_TOTAL_MASS)
    raise ValueError(f"unknown mass reading {masses!r}; choose one of {', '.join(MASS_READINGS)}")


def _limit_dict(res: PayloadLimit, names: Sequence[str]) -> dict[str, Any]:
    return {
        "payload_kg": res.payload_kg,
        "failing_kg": res.failing_kg,
        "limiting_joint": None if res.limiting_joint is None else names[res.limiting_joint],
        "capped": res.capped,
        "unloaded_over": res.unloaded_over,
    }


def _worst(results: list[dict[str, Any]]) -> dict[str, Any]:
    """The case with the smallest payload, with the index of its start pose."""
    k = min(range(len(results)), key=lambda i: results[i]["payload_kg"])
    return {**results[k], "start": k}


def _check_payload_inputs(
    profiles: Sequence[str], points: Sequence[str], masses: Sequence[str], limit: str, payload_kg: float, stroke: float
) -> None:
    """The payload analysis's choices and numbers, checked before any work (one-line ``ValueError``)."""
    if limit not in LIMIT_KINDS:
        raise ValueError(f"unknown limit {limit!r}; choose one of {', '.join(LIMIT_KINDS)}")
    for p in profiles:
        if p not in PROFILES:
            raise ValueError(f"unknown profile {p!r}; choose one of {', '.join(PROFILES)}")
    for pt in points:
        if pt not in PAYLOAD_POINTS:
            raise ValueError(f"unknown payload point {pt!r}; choose one of {', '.join(PAYLOAD_POINTS)}")
    for mk in masses:
        if mk not in MASS_READINGS:
            raise ValueError(f"unknown mass reading {mk!r}; choose one of {', '.join(MASS_READINGS)}")
    if not profiles or not points or not masses:
        raise ValueError("give at least one profile, one payload point and one mass reading")
    if not (math.isfinite(payload_kg) and payload_kg >= 0):
        raise ValueError(f"payload must be a finite number of kg >= 0, got {payload_kg!r}")
    if not (math.isfinite(stroke) and 0 < stroke <= 2 * math.pi):
        raise ValueError(f"stroke must be an angle in (0, 360] deg, got {math.degrees(stroke)!r} deg")


@dataclass(frozen=True)
class _PayloadMoves:
    """The moves of the payload analysis, sampled once for every reading: from each start pose, each joint
    alone ``stroke`` and back, and all joints together (rest to rest, minimum time within vmax and amax)."""

    starts: list[FloatArray]
    one_to: list[list[FloatArray]]  # [start][joint]: the target of the joint's own move
    all_to: list[FloatArray]  # [start]: the target of the move of every joint
    trajs: dict[tuple[str, int, int | None], Trajectory]  # (profile, start, joint or None for all)

    @staticmethod
    def plan(
        arm: Arm, starts: list[FloatArray], stroke: float, profiles: Sequence[Profile], rate: float
    ) -> _PayloadMoves:
        d = arm.description
        lo, hi, vmax, amax = d.lower, d.upper, d.velocity_limits, d.acceleration_limits
        one_to = [[move_target(q0, stroke, lo, hi, [j]) for j in range(6)] for q0 in starts]
        all_to = [move_target(q0, stroke, lo, hi, range(6)) for q0 in starts]
        trajs: dict[tuple[str, int, int | None], Trajectory] = {}
        for prof in profiles:
            for s, q0 in enumerate(starts):
                for j in range(6):
                    trajs[prof, s, j] = sample_segments(
                        plan([q0, one_to[s][j], q0], profile=prof, vmax=vmax, amax=amax), rate
                    )
                trajs[prof, s, None] = sample_segments(
                    plan([q0, all_to[s], q0], profile=prof, vmax=vmax, amax=amax), rate
                )
        return _PayloadMoves(starts, one_to, all_to, trajs)


@dataclass(frozen=True)
class _PayloadStudy:
    """The three payload figures of one reading (a :class:`LoadModel`), each the worst over the start poses."""

    names: Sequence[str]
    moves: _PayloadMoves
    ratings: Ratings
    limit: LimitKind
    payload_kg: float
    ceiling_kg: float
    tol_kg: float

    def search(self, check: Any) -> PayloadLimit:
        return largest_payload(check, ceiling_kg=self.ceiling_kg, tol_kg=self.tol_kg)

    def sizing(self, load: LoadModel, amax: FloatArray) -> list[dict[str, Any]]:
        """Per joint, the sizing envelope ``|g_j| + D_jj amax_j`` at each start: the torque at the payload and
        the largest payload within the limit."""
        lim = self.ratings.limit(self.limit)
        out = []
        for j in range(6):
            cases = []
            for q0 in self.moves.starts:
                res = self.search(accelerating_utilisation(load, q0, j, float(amax[j]), float(lim[j])))
                load.set_payload(self.payload_kg)
                cases.append(
                    {
                        "torque_at_payload": accelerating_torque(load, q0, j, float(amax[j])),
                        **_limit_dict(res, self.names),
                    }
                )
            out.append({"joint": self.names[j], **_worst(cases)})
        return out

    def one_joint(self, load: LoadModel, prof: str, bar: Any) -> list[dict[str, Any]]:
        """Each joint moving alone: the largest payload with only it checked and with every joint checked."""
        rows = []
        for j in range(6):
            moves = []
            for s in range(len(self.moves.starts)):
                traj = self.moves.trajs[prof, s, j]
                pt_tau = load.payload_torques(traj)
                own = self.search(trajectory_utilisation(pt_tau, self.ratings, self.limit, [j]))
                every = self.search(trajectory_utilisation(pt_tau, self.ratings, self.limit))
                moves.append(
                    {
                        "to": self.moves.one_to[s][j].tolist(),
                        "duration": float(traj.t[-1]),
                        "moving_joint_only": _limit_dict(own, self.names),
                        "every_joint": _limit_dict(every, self.names),
                        "peak_torque_at_payload": TorqueMetrics.of(pt_tau.at(self.payload_kg)).peak_torque.tolist(),
                    }
                )
                bar.update()
            rows.append(
                {
                    "joint": self.names[j],
                    "moves": moves,
                    "moving_joint_only": _worst([m["moving_joint_only"] for m in moves]),
                    "every_joint": _worst([m["every_joint"] for m in moves]),
                }
            )
        return rows

    def all_joints(self, load: LoadModel, prof: str, bar: Any) -> dict[str, Any]:
        """Every joint moving together: the largest payload, and the peak torques at the payload, at the paper's
        3.5 kg and at the largest payload."""
        moves = []
        for s in range(len(self.moves.starts)):
            traj = self.moves.trajs[prof, s, None]
            pt_tau = load.payload_torques(traj)
            every = self.search(trajectory_utilisation(pt_tau, self.ratings, self.limit))
            peaks = {
                key: TorqueMetrics.of(pt_tau.at(m)).peak_torque.tolist()
                for key, m in (
                    ("payload", self.payload_kg),
                    ("paper_payload", PAPER_ALL_JOINTS_PAYLOAD),
                    ("largest", every.payload_kg),
                )
            }
            moves.append(
                {
                    "to": self.moves.all_to[s].tolist(),
                    "duration": float(traj.t[-1]),
                    "every_joint": _limit_dict(every, self.names),
                    "peak_torque": peaks,
                }
            )
            bar.update()
        return {
            "moves": moves,
            "every_joint": _worst([m["every_joint"] for m in moves]),
            "peak_torque": {
                key: np.max([m["peak_torque"][key] for m in moves], axis=0).tolist()
                for key in ("payload", "paper_payload")
            },
        }


def payload_run(
    arm: Arm,
    *,
    payload_kg: float = PAPER_HOLDING_PAYLOAD,
    profiles: Sequence[Profile] = PROFILES,
    points: Sequence[PayloadPoint] = PAYLOAD_POINTS,
    masses: Sequence[str] = MASS_READINGS,
    starts: Sequence[ArrayLike] | None = None,
    stroke: float = math.pi / 2,
    limit: LimitKind = "torque_limit",
    friction: bool = False,
    armature: bool = True,
    rate: float = 250.0,
    tol_kg: float = 1e-3,
    ceiling_kg: float = 50.0,
    out: str | Path | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """The paper's payload analyses under each reading (payload point x mass reading) and motion profile.

    * holding torque: g(q) with ``payload_kg`` at the stretched pose q = 0 (singular, outside the limits) and at
      the start poses (default :func:`~itech_arm.dynamics.analysis.extended_starts`: the most extended pose
      within the limits, (0, 5, 0, 5, 0, 0) deg and the same turned by theta1 = 175 deg);
    * one joint moving at a time: joint j alone moves ``stroke`` from a start pose and back (rest to rest,
      minimum time within vmax and amax); the largest payload (bisection) with (i) only the moving joint
      checked, as the paper's "one joint driven up to 71 Nm" reads, and (ii) every joint within its limit (the
      held joints must hold too); and the sizing envelope ``|g_j| + D_jj amax_j`` at the start;
    * all joints moving: every joint moves ``stroke`` together (synchronised) from a start pose and back; the
      largest payload with every joint within its limit, and each joint's peak torque at ``payload_kg``, at the
      paper's 3.5 kg and at the largest payload.

    Each figure is the worst over the start poses (the smallest payload, the largest torque), with the start
    that gives it. ``limit`` names the rating checked (:data:`~itech_arm.dynamics.analysis.LIMIT_KINDS`). With
    ``out``: ``metrics.json``, ``payload.csv`` (one row per case) and ``payload.png``.
    """
    d0 = arm.description
    _check_payload_inputs(profiles, points, masses, limit, payload_kg, stroke)
    q_starts = extended_starts(d0) if starts is None else [np.asarray(q, dtype=np.float64) for q in starts]
    if not q_starts:
        raise ValueError("give at least one start pose")
    check_in_limits(arm, q_starts, "start pose")
    q_stretched = most_extended_pose(d0, within_limits=False)
    moves = _PayloadMoves.plan(arm, q_starts, stroke, profiles, rate)
    ratings = Ratings.of(d0)
    lim = ratings.limit(limit)
    study = _PayloadStudy(arm.joint_names, moves, ratings, limit, payload_kg, ceiling_kg, tol_kg)
    readings: list[dict[str, Any]] = []
    total = len(masses) * len(points) * len(profiles) * len(q_starts) * 7
    with _bar(total, "payload", progress) as bar:
        for mk in masses:
            desc = _reading_desc(d0, mk)
            for pt in points:
                load = LoadModel(desc, point=pt, armature=armature, friction=friction, payload_kg=payload_kg)
                rd: dict[str, Any] = {
                    "point": pt,
                    "masses": mk,
                    "label": f"{pt}, {'7.2 kg' if mk == 'paper_total' else 'as given'}",
                    "link_mass_total": sum(link.mass for link in desc.links),
                    "holding": {
                        "stretched": load.gravity_torque(q_stretched).tolist(),
                        "starts": [load.gravity_torque(q0).tolist() for q0 in q_starts],
                    },
                    "sizing": study.sizing(load, d0.acceleration_limits),
                    "one_joint": {prof: study.one_joint(load, prof, bar) for prof in profiles},
                    "all_joints": {prof: study.all_joints(load, prof, bar) for prof in profiles},
                }
                readings.append(rd)

    result: dict[str, Any] = {
        "payload_kg": float(payload_kg),
        "limit": limit,
        "limits_nm": lim.tolist(),
        "friction": friction,
        "armature": armature,
        "torque": "Eq. 27"
        + (" + rotor inertia" if armature else " (links only)")
        + (" + friction" if friction else " (no friction)"),
        "profiles": list(profiles),
        "stroke": stroke,
        "rate": rate,
        "ceiling_kg": ceiling_kg,
        "starts": [q.tolist() for q in q_starts],
        "stretched": q_stretched.tolist(),
        "joint_names": list(arm.joint_names),
        "readings": readings,
    }
    result["paper"] = paper_comparison(result)
    if out is not None:
        o = prepare_out(out)
        _write_payload_csv(o / "payload.csv", result)
        _payload_plot(o / "payload.png", result)
        write_json(
            o / "metrics.json",
            {
                **result,
                "run": run_info(
                    "analyze payload", payload_kg=payload_kg, profiles=list(profiles), points=list(points),
                    masses=list(masses), starts=[q.tolist() for q in q_starts], stroke=stroke, limit=limit,
                    friction=friction, armature=armature, rate=rate, tol_kg=tol_kg, ceiling_kg=ceiling_kg,
                ),
            },
        )  # fmt: skip
        result["files"] = [str(o / f) for f in ("metrics.json", "payload.csv", "payload.png")]
    return result


def paper_comparison(result: dict[str, Any]) -> list[dict[str, Any]]:
    """The paper's four figures beside ours, one row per figure and case, one value per reading (the worst over
    the start poses)."""
    rds = result["readings"]
    labels = [r["label"] for r in rds]
    rows: list[dict[str, Any]] = []

    def row(figure: str, unit: str, paper: float | None, values: list[Any], limiting: list[Any] | None = None) -> None:
        rows.append(
            {
                "figure": figure,
                "unit": unit,
                "paper": paper,
                "ours": dict(zip(labels, values, strict=True)),
                **({"limiting_joint": dict(zip(labels, limiting, strict=True))} if limiting else {}),
            }
        )

    m = result["payload_kg"]
    row(f"shoulder 2 holding torque, {m:g} kg, stretched q = 0", "Nm", PAPER_HOLDING_TORQUE,
        [abs(r["holding"]["stretched"][1]) for r in rds])  # fmt: skip
    row("  same at the start pose, 5 deg within the limits", "Nm", None,
        [max(abs(g[1]) for g in r["holding"]["starts"]) for r in rds])  # fmt: skip
    row("shoulder 2 alone: largest payload, its own limit only", "kg", PAPER_ONE_JOINT_PAYLOAD, [None] * len(rds))
    for prof in result["profiles"]:
        row(f"  {prof}", "kg", None, [r["one_joint"][prof][1]["moving_joint_only"]["payload_kg"] for r in rds])
    row("  sizing: |g2| + D22 amax2 at the start", "kg", None, [r["sizing"][1]["payload_kg"] for r in rds])
    for prof in result["profiles"]:
        row(f"  {prof}, every joint within its limit", "kg", None,
            [r["one_joint"][prof][1]["every_joint"]["payload_kg"] for r in rds],
            [r["one_joint"][prof][1]["every_joint"]["limiting_joint"] for r in rds])  # fmt: skip
    row(f"all joints moving: shoulder 1 peak torque at {PAPER_ALL_JOINTS_PAYLOAD:g} kg", "Nm", PAPER_ALL_JOINTS_TORQUE,
        [None] * len(rds))  # fmt: skip
    for prof in result["profiles"]:
        row(f"  {prof}", "Nm", None, [r["all_joints"][prof]["peak_torque"]["paper_payload"][0] for r in rds])
    row("all joints moving: largest payload", "kg", PAPER_ALL_JOINTS_PAYLOAD, [None] * len(rds))
    for prof in result["profiles"]:
        row(f"  {prof}", "kg", None, [r["all_joints"][prof]["every_joint"]["payload_kg"] for r in rds],
            [r["all_joints"][prof]["every_joint"]["limiting_joint"] for r in rds])  # fmt: skip
    return rows


def _write_payload_csv(path: Path, result: dict[str, Any]) -> None:
    """One row per reading, profile, start and case: the largest payloads (kg) and the joint that limits them."""
    lines = ["point,masses,profile,start,moving,own_limit_kg,every_joint_kg,limiting_joint"]
    for r in result["readings"]:
        for prof in result["profiles"]:
            for row in r["one_joint"][prof]:
                for s, mv in enumerate(row["moves"]):
                    own, every = mv["moving_joint_only"], mv["every_joint"]
                    lines.append(
                        f"{r['point']},{r['masses']},{prof},{s},{row['joint']},{own['payload_kg']:.4f},"
                        f"{every['payload_kg']:.4f},{every['limiting_joint'] or ''}"
                    )
            for s, mv in enumerate(r["all_joints"][prof]["moves"]):
                aj = mv["every_joint"]
                lines.append(
                    f"{r['point']},{r['masses']},{prof},{s},all,,{aj['payload_kg']:.4f},{aj['limiting_joint'] or ''}"
                )
    write_text(path, "\n".join(lines) + "\n")


def _payload_plot(path: Path, result: dict[str, Any]) -> None:
    rds = result["readings"]
    labels = [r["label"] for r in rds]
    profs = result["profiles"]
    from itech_arm.run import plots  # matplotlib only when a plot is written

    fig, axes = plots.figure(1, 3, (15.0, 4.8))
    x = np.arange(len(rds))
    ax = axes[0, 0]
    ax.bar(x - 0.2, [abs(r["holding"]["stretched"][1]) for r in rds], 0.4, label="q = 0")
    ax.bar(x + 0.2, [max(abs(g[1]) for g in r["holding"]["starts"]) for r in rds], 0.4, label="start pose")
    ax.axhline(PAPER_HOLDING_TORQUE, color="k", ls="--", label=f"paper {PAPER_HOLDING_TORQUE:g} Nm")
    ax.set_title(f"shoulder 2 holding torque, {result['payload_kg']:g} kg")
    ax.set_ylabel("Nm")
    w = 0.8 / (2 * len(profs) + 1)
    for ax, key, paper, title in (
        (axes[0, 1], "one", PAPER_ONE_JOINT_PAYLOAD, "shoulder 2 alone: largest payload"),
        (axes[0, 2], "all", PAPER_ALL_JOINTS_PAYLOAD, "all joints moving: largest payload"),
    ):
        k = 0
        for prof in profs:
            if key == "one":
                own = [r["one_joint"][prof][1]["moving_joint_only"]["payload_kg"] for r in rds]
                every = [r["one_joint"][prof][1]["every_joint"]["payload_kg"] for r in rds]
                ax.bar(x - 0.4 + (k + 0.5) * w, own, w, label=f"{prof}, own limit")
                ax.bar(x - 0.4 + (k + 1.5) * w, every, w, label=f"{prof}, every joint", hatch="//")
                k += 2
            else:
                vals = [r["all_joints"][prof]["every_joint"]["payload_kg"] for r in rds]
                ax.bar(x - 0.4 + (k + 0.5) * w, vals, w, label=prof)
                k += 1
        if key == "one":
            ax.bar(x - 0.4 + (k + 0.5) * w, [r["sizing"][1]["payload_kg"] for r in rds], w, label="sizing", color="0.6")
        ax.axhline(paper, color="k", ls="--", label=f"paper {paper:g} kg")
        ax.set_title(title)
        ax.set_ylabel("kg")
    for ax in axes[0]:
        ax.set_xticks(x, labels, fontsize=8)
        ax.legend(fontsize=7)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(f"payload analyses ({result['torque']}; limit: {result['limit']})", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)


# --- itech-arm analyze workspace --------------------------------------------------------------------------------
def workspace_run(
    arm: Arm,
    *,
    samples: int = 500_000,
    voxel: float = 0.02,
    seed: int = 0,
    near_singular: float = 0.1,
    out: str | Path | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """The tool point's reachable workspace within the joint limits (:func:`reachable_workspace`: volume,
    bounding box) and the manipulability ``|det J|`` (Eq. 25) over the uniform sample; with ``out``,
    ``metrics.json`` and ``workspace.png``.

    ``near_singular`` is the threshold on |sin theta2|, |sin theta4| and |cos theta5| for the share of sampled
    configurations near each singular surface.
    """
    d = arm.description
    lo, hi = arm.joint_limits
    if not (isinstance(samples, int) and samples > 0):
        raise ValueError(f"the workspace's uniform samples must be a positive whole number, got {samples!r}")
    with _bar(0, "workspace rounds", progress) as bar:
        ws = reachable_workspace(
            d.dh, d.tool_transform(), lo, hi, voxel=voxel, samples=samples, seed=seed,
            progress=lambda k, new: (bar.update(), bar.set_postfix(new_voxels=new)),
        )  # fmt: skip
    Q = ws.q
    wmax = d.LA**2 * d.LF
    wn = manipulability(Q, d.LA, d.LF) / wmax
    inner, outer = ws.volumes
    s2, s4, c5 = np.abs(np.sin(Q[:, 1])), np.abs(np.sin(Q[:, 3])), np.abs(np.cos(Q[:, 4]))
    worst = np.array([0.0, lo[1], 0.0, lo[3], hi[4] if abs(math.cos(hi[4])) < abs(math.cos(lo[4])) else lo[4], 0.0])
    result: dict[str, Any] = {
        "samples": samples,
        "evaluations": ws.evaluations,
        "rounds": ws.rounds,
        "seed": seed,
        "voxel": voxel,
        "volume_m3": ws.volume,
        "volume_inner_m3": inner,
        "volume_outer_m3": outer,
        "ball_m3": 4.0 / 3.0 * math.pi * (d.LA + d.LF + d.LE) ** 3,
        "bbox_min": ws.bbox_min.tolist(),
        "bbox_max": ws.bbox_max.tolist(),
        "reach_max": ws.reach_max,
        "reach_nominal": d.LA + d.LF + d.LE,
        "manipulability_max": wmax,
        "manipulability_quantiles": {f"{p}%": float(np.percentile(wn, p)) for p in (5, 50, 95)},  # / (LA^2 LF)
        "manipulability_min_within_limits": float(manipulability(worst, d.LA, d.LF) / wmax),
        "share_below_5_percent": float(np.mean(wn < 0.05)),
        "near_singular_threshold": near_singular,
        "near_singular_share": {
            "shoulder (theta2 = 0)": float(np.mean(s2 < near_singular)),
            "elbow (theta4 = 0)": float(np.mean(s4 < near_singular)),
            "wrist (theta5 = +-90 deg)": float(np.mean(c5 < near_singular)),
        },
        "cos_theta5_at_limits": float(min(abs(math.cos(lo[4])), abs(math.cos(hi[4])))),
        "encoder_resolution": encoder_resolution(arm, Q, seed=seed),
    }
    if out is not None:
        o = prepare_out(out)
        _workspace_plot(o / "workspace.png", arm, ws, wn)
        write_json(
            o / "metrics.json",
            {**result, "run": run_info("analyze workspace", samples=samples, voxel=voxel, seed=seed)},
        )
        result["files"] = [str(o / f) for f in ("metrics.json", "workspace.png")]
    return result


def encoder_resolution(arm: Arm, Q: FloatArray, *, samples: int = 20_000, seed: int = 0) -> dict[str, Any]:
    """The tool point's resolution from the motor encoders across the workspace (the paper's Section 8.2): at
    each of up to ``samples`` configurations of ``Q``, the tool displacement of one count on each joint
    (:func:`~itech_arm.kinematics.encoders.tool_resolution`) and their sum (every joint off by one count, the
    worst case); quantiles over the configurations (um), at the home pose, and each joint's count at the joint
    (urad)."""
    from itech_arm.kinematics.encoders import counts_per_radian, tool_resolution

    d = arm.description
    cpr = counts_per_radian(d)
    rng = np.random.default_rng(seed + 8)
    pick = Q if len(Q) <= samples else Q[rng.choice(len(Q), samples, replace=False)]
    per = tool_resolution(d.dh, d.tool_transform(), pick, cpr)
    worst = per.sum(axis=1)
    home = tool_resolution(d.dh, d.tool_transform(), [d.home], cpr)[0]
    return {
        "configurations": len(pick),
        "joint_count_urad": (1e6 / cpr).tolist(),
        "worst_case_um": {f"{p}%": float(np.percentile(worst, p)) * 1e6 for p in (5, 50, 95)}
        | {"max": float(worst.max()) * 1e6},
        "per_joint_median_um": (np.median(per, axis=0) * 1e6).tolist(),
        "home_um": (home * 1e6).tolist(),
        "home_worst_case_um": float(home.sum()) * 1e6,
    }


def _workspace_plot(path: Path, arm: Arm, ws: Workspace, wn: FloatArray) -> None:
    from matplotlib.patches import Rectangle

    d = arm.description
    lo, hi = arm.joint_limits
    P, voxel = ws.points, ws.voxel
    from itech_arm.run import plots  # matplotlib only when a plot is written

    fig, axes = plots.figure(2, 2, (12.0, 10.0))
    order = np.argsort(-wn)  # draw the low-manipulability points last, on top
    for ax, (i, j), slab, title in (
        (axes[0, 0], (2, 0), 1, "side: slice y0 = 0, x0 pointing down"),
        (axes[0, 1], (2, 1), 0, "top: slice x0 = 0, y0 forward"),
    ):
        k = int(np.floor((0.0 - ws.origin[slab]) / voxel))
        sl = np.take(ws.occupied, k, axis=slab)  # 2-D, remaining axes in increasing order
        img = sl if j < i else sl.T  # rows: axis j, columns: axis i
        ext = (ws.origin[i], ws.origin[i] + voxel * img.shape[1], ws.origin[j], ws.origin[j] + voxel * img.shape[0])
        ax.imshow(img, origin="lower", extent=ext, cmap="Blues", vmin=0, vmax=3, interpolation="nearest")
        sel = order[np.abs(P[order, slab]) < voxel / 2]
        sc = ax.scatter(P[sel, i], P[sel, j], s=2, c=wn[sel], cmap="viridis", vmin=0, vmax=1, rasterized=True)
        ax.set_title(title + "; blue: reachable voxels", fontsize=9)
        ax.set_xlabel(f"{'xyz'[i]}0 [m]")
        ax.set_ylabel(f"{'xyz'[j]}0 [m]")
        r = d.LA + d.LF
        th = np.linspace(0, 2 * np.pi, 200)
        ax.plot(r * np.cos(th), r * np.sin(th), "r--", lw=0.8, label="wrist point at theta4 = 0 (|W| = LA + LF)")
        ax.plot([0, 1.1 * r], [0, 0], "m--", lw=1.2, label="theta2 = 0: upper arm on axis 1 (z0)")
        ax.set_xlim(ext[0], ext[1])
        ax.set_ylim((ext[3], ext[2]) if j == 0 else (ext[2], ext[3]))  # x0 points down: draw it downwards
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    fig.colorbar(sc, ax=axes[0, :].tolist(), label="|det J| / (LA² LF) of the sampled configuration", shrink=0.8)
    ax = axes[1, 0]
    t2 = np.linspace(-0.2, np.pi + 0.2, 241)
    t4 = np.linspace(-0.2, np.pi + 0.2, 241)
    T2, T4 = np.meshgrid(t2, t4, indexing="xy")
    Z = np.abs(np.sin(T2)) * np.sin(T4) ** 2
    im = ax.pcolormesh(np.degrees(t2), np.degrees(t4), Z, cmap="viridis", shading="auto", vmin=0, vmax=1)
    for v in (0.0, 180.0):
        ax.axvline(v, color="r", lw=1.2)
        ax.axhline(v, color="r", lw=1.2)
    ax.add_patch(
        Rectangle(
            (math.degrees(lo[1]), math.degrees(lo[3])),
            math.degrees(hi[1] - lo[1]),
            math.degrees(hi[3] - lo[3]),
            fill=False,
            ec="w",
            ls="--",
            lw=1.2,
        )
    )
    ax.set_xlabel("theta2 [deg]")
    ax.set_ylabel("theta4 [deg]")
    ax.set_title("|det J| / (LA² LF) at theta5 = 0; red: singular theta2, theta4 = 0, 180; white: limits", fontsize=9)
    fig.colorbar(im, ax=ax)
    ax = axes[1, 1]
    t5 = np.linspace(-100, 100, 401)
    ax.plot(t5, np.abs(np.cos(np.radians(t5))), "k")
    for v in (-90, 90):
        ax.axvline(v, color="r", lw=1.2)
    ax.axvspan(math.degrees(lo[4]), math.degrees(hi[4]), color="g", alpha=0.15, label="theta5 limits")
    ax.set_xlabel("theta5 [deg]")
    ax.set_ylabel("|cos theta5| (factor of |det J|)")
    c5 = min(abs(math.cos(lo[4])), abs(math.cos(hi[4])))
    ax.set_title(f"wrist: singular at theta5 = ±90 deg (red); within the limits |cos| ≥ {c5:.3f}", fontsize=9)
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.suptitle(
        f"reachable workspace of the tool point within the joint limits: {ws.volume:.3f} m³ "
        f"({voxel * 100:g} cm voxels, {ws.evaluations:,} configurations)"
    )
    save_figure(fig, path)
