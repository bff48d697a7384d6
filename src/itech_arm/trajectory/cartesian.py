"""Cartesian paths for the tool, solved through the closed-form IK on one branch.

A path is a geometric curve (a straight line, or a circular arc) timed by a rest-to-rest scalar profile
``s(t)`` in [0, 1]. Every sample is solved by :meth:`Arm.ik_all_batch`; the branch of the start configuration
is kept throughout (no jumps between the 8 solutions) and angles are unwrapped for continuity. A sample that
has no solution on that branch, or leaves the joint limits, fails with :class:`UnreachableError` naming the
time and the point. Joint rates are exact (``qd = J^-1 v``); accelerations by differentiating them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from itech_arm.kinematics.inverse import UnreachableError, branch_of, check_pose
from itech_arm.trajectory.profiles import Profile, Trajectory, cubic, quintic, trapezoid

if TYPE_CHECKING:
    from itech_arm.arm import Arm

FloatArray = NDArray[np.float64]


def _timing(length: float, duration: float | None, speed: float, accel: float, profile: Profile) -> float:
    if duration is not None:
        if not duration > 0:
            raise ValueError(f"duration must be positive, got {duration}")
        return float(duration)
    if length <= 0:
        raise ValueError("the path has zero length; give a duration")
    peak_v, peak_a = {"cubic": (1.5, 6.0), "quintic": (1.875, 10 / math.sqrt(3)), "trapezoid": (1.0, 4.0)}[profile]
    return max(peak_v * length / speed, math.sqrt(peak_a * length / accel))


def _s_profile(profile: Profile, tf: float, t: FloatArray) -> tuple[FloatArray, FloatArray]:
    if profile == "cubic":
        s, sd, _ = cubic(0.0, 1.0, tf, t)
    elif profile == "quintic":
        s, sd, _ = quintic(0.0, 1.0, tf, t)
    else:
        s, sd, _ = trapezoid(0.0, 1.0, tf, t, amax=4.0 / tf**2)
    return s, sd


def solve_path(arm: Arm, poses: FloatArray, twists: FloatArray, t: FloatArray, q_start: FloatArray) -> Trajectory:
    """IK on one branch for sampled poses ``(N, 4, 4)`` with tool twists ``(N, 6)`` ([v; omega], frame 0)."""
    branch = branch_of(q_start)
    Q = arm.ik_all_batch(poses)[:, branch, :]
    lo, hi = arm.joint_limits
    q = np.empty_like(Q)
    prev = q_start
    for k in range(Q.shape[0]):
        row = Q[k]
        if np.isnan(row).any():
            p = poses[k, :3, 3]
            raise UnreachableError(
                "out_of_reach",
                f"path leaves the reachable space at t = {t[k]:.3f} s, point {np.round(p, 4).tolist()} m",
            )
        row = prev + (row - prev + math.pi) % (2 * math.pi) - math.pi  # unwrap next to the previous sample
        bad = (row < lo - 1e-9) | (row > hi + 1e-9)
        if bad.any():
            j = int(np.argmax(bad))
            raise UnreachableError(
                "joint_limits",
                f"path leaves the joint limits at t = {t[k]:.3f} s: {arm.joint_names[j]} at {row[j]:.4f} rad, "
                f"limits [{lo[j]:.4f}, {hi[j]:.4f}]",
            )
        q[k] = row
        prev = row
    qd = np.empty_like(q)
    for k in range(q.shape[0]):
        qd[k] = np.linalg.solve(arm.jacobian(q[k]), twists[k])
    qdd = np.gradient(qd, t, axis=0) if len(t) > 1 else np.zeros_like(qd)
    return Trajectory(t, q, qd, qdd)


def _start_config(arm: Arm, T0: FloatArray, q_start: ArrayLike | None) -> FloatArray:
    if q_start is None:
        return arm.ik(T0)
    qs = np.asarray(q_start, dtype=np.float64)
    if np.abs(arm.fk(qs) - T0).max() > 1e-6:
        raise ValueError("q_start does not put the tool at the start pose")
    return qs


def line(
    arm: Arm,
    T0: ArrayLike,
    T1: ArrayLike,
    *,
    rate: float = 1000.0,
    duration: float | None = None,
    speed: float = 0.1,
    accel: float = 0.5,
    profile: Profile = "quintic",
    q_start: ArrayLike | None = None,
) -> Trajectory:
    """A straight line of the tool point from ``T0`` to ``T1`` with the orientation interpolated on SO(3).

    Duration from ``speed`` (m/s) and ``accel`` (m/s^2) along the path unless given. ``q_start`` fixes the
    start configuration (and so the IK branch); by default the paper's choice from the home pose.

    >>> from itech_arm import Arm
    >>> arm = Arm.default()
    >>> T0 = arm.fk(arm.home); T1 = T0.copy(); T1[0, 3] += 0.05
    >>> traj = line(arm, T0, T1, rate=100.0)
    >>> bool(np.allclose(arm.fk(traj.q[-1])[:3, 3], T1[:3, 3], atol=1e-9))
    True
    """
    A0, A1 = check_pose(T0), check_pose(T1)
    p0, p1 = A0[:3, 3], A1[:3, 3]
    R0 = A0[:3, :3]
    w = pin.log3(R0.T @ A1[:3, :3])  # rotation vector in the start frame
    length = float(np.linalg.norm(p1 - p0))
    tf = _timing(max(length, 1e-12) if duration is None else length, duration, speed, accel, profile)
    n = max(2, int(math.floor(tf * rate + 1e-9)) + 1)
    t = np.linspace(0.0, tf, n)
    s, sd = _s_profile(profile, tf, t)
    poses = np.empty((n, 4, 4))
    poses[:] = np.eye(4)
    twists = np.empty((n, 6))
    for k in range(n):
        Rk = R0 @ pin.exp3(w * s[k])
        poses[k, :3, :3] = Rk
        poses[k, :3, 3] = p0 + (p1 - p0) * s[k]
        twists[k, :3] = (p1 - p0) * sd[k]
        twists[k, 3:] = Rk @ (w * sd[k])  # body rate w sd, expressed in frame 0
    return solve_path(arm, poses, twists, t, _start_config(arm, A0, q_start))


def arc(
    arm: Arm,
    T0: ArrayLike,
    center: ArrayLike,
    axis: ArrayLike,
    angle: float,
    *,
    rate: float = 1000.0,
    duration: float | None = None,
    speed: float = 0.1,
    accel: float = 0.5,
    profile: Profile = "quintic",
    q_start: ArrayLike | None = None,
) -> Trajectory:
    """A circular arc of the tool point from ``T0`` about ``axis`` through ``center`` (frame 0, m) by ``angle``
    (rad, right-handed about the axis), keeping the tool orientation. ``angle = 2 pi`` draws a full circle.

    >>> from itech_arm import Arm
    >>> arm = Arm.default()
    >>> T0 = arm.fk(arm.home)
    >>> c = T0[:3, 3] + [0.03, 0.0, 0.0]
    >>> traj = arc(arm, T0, c, [0.0, 1.0, 0.0], 2 * np.pi, rate=200.0)
    >>> r = np.linalg.norm(arm.fk_batch(traj.q)[:, :3, 3] - c, axis=1)
    >>> bool(np.allclose(r, 0.03, atol=1e-9))
    True
    """
    A0 = check_pose(T0)
    c = np.asarray(center, dtype=np.float64)
    u = np.asarray(axis, dtype=np.float64)
    nu = float(np.linalg.norm(u))
    if c.shape != (3,) or u.shape != (3,) or nu == 0 or not np.isfinite(np.r_[c, u]).all():
        raise ValueError("center and axis must be 3 finite numbers, the axis non-zero")
    u = u / nu
    r0 = A0[:3, 3] - c
    radius = float(np.linalg.norm(r0 - u * (u @ r0)))
    tf = _timing(radius * abs(angle), duration, speed, accel, profile)
    n = max(2, int(math.floor(tf * rate + 1e-9)) + 1)
    t = np.linspace(0.0, tf, n)
    s, sd = _s_profile(profile, tf, t)
    poses = np.repeat(A0[None], n, axis=0)
    twists = np.zeros((n, 6))
    for k in range(n):
        Rk = pin.exp3(u * angle * s[k])
        rk = Rk @ r0
        poses[k, :3, 3] = c + rk
        twists[k, :3] = np.cross(u * angle * sd[k], rk)
    return solve_path(arm, poses, twists, t, _start_config(arm, A0, q_start))
