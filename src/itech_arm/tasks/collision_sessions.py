"""Collision studies: the sessions they run. Writing sessions (stage-2 replays of taught demonstrations and free
joint moves between them, with the per-tick reference rates the thresholds use), test pushes on the links, and
the obstacle scenario's move and sphere."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.collision import (
    Thresholds,
    slow_mask,
)
from itech_arm.control.computed_torque import ComputedTorque, gains_for_bandwidth
from itech_arm.control.reference import TaskReference
from itech_arm.control.segments import Segments, Shifted
from itech_arm.control.teaching import Stage2
from itech_arm.robot import Controller
from itech_arm.run.demo_file import Recording
from itech_arm.sim import PlateConfig
from itech_arm.tasks.demonstrations import Demonstration, star, word
from itech_arm.tasks.two_stage import TeachSetup, teach
from itech_arm.trajectory.profiles import quintic

FloatArray = NDArray[np.float64]

RATE = 1000.0
CALIBRATION_DEMOS = (("word", "ITECH"), ("star", 0.05))
SESSION_DEMOS = (
    ("word", "ARM"),
    ("word", "HUMOR"),
    ("star", 0.04),
    ("word", "LUNAR"),
    ("word", "CLAIM"),
    ("star", 0.07),
    ("word", "ZONE"),
    ("word", "WALK"),
)


def _demo(kind: str, arg: object) -> Demonstration:
    return word(str(arg)) if kind == "word" else star(float(arg))  # type: ignore[arg-type]


@dataclass
class Session:
    """A planned run: the controller, its length (ticks), the reference rates (N, 6) the thresholds use, the
    start configuration and a label per segment."""

    controller: Controller
    ticks: int
    qd_ref: FloatArray
    qdd_ref: FloatArray
    q0: FloatArray
    labels: list[tuple[float, str]] = field(default_factory=list)

    def reference(self, th: Thresholds) -> Callable[[float], tuple[FloatArray, NDArray[np.bool_]]]:
        """``t -> (qdd_ref, slow)`` for the detector."""
        slow = slow_mask(self.qd_ref, RATE, th.slow, th.window)
        qdd = self.qdd_ref
        last = self.ticks - 1

        def ref(t: float) -> tuple[FloatArray, NDArray[np.bool_]]:
            k = min(max(int(round(t * RATE)), 0), last)
            return qdd[k], slow[k]

        return ref


def free_pose(arm: Arm, q_from: FloatArray, plate: PlateConfig, rng: np.random.Generator, span: float) -> FloatArray:
    """A random pose near ``q_from`` whose straight joint path keeps the pen 3 cm or more off the plate."""
    lo, hi = arm.joint_limits
    n = plate.normal()
    for _ in range(200):
        q1 = np.clip(q_from + rng.uniform(-span, span, 6), lo + 0.1, hi - 0.1)
        path = q_from + np.linspace(0, 1, 15)[:, None] * (q1 - q_from)
        P = arm.fk_batch(path)[:, :3, 3]
        if ((P - np.asarray(plate.center)) @ n < -0.03).all():
            return q1
    return q_from.copy()


def move(arm: Arm, q0: FloatArray, q1: FloatArray, speed: float) -> tuple[Controller, FloatArray, FloatArray, int]:
    vmax = arm.description.velocity_limits * speed
    T = max(0.8, float(np.max(1.875 * np.abs(q1 - q0) / vmax)))
    n = int(round(T * RATE))
    t = np.arange(n) / RATE
    _, qd, qdd = quintic(q0, q1, T, t)

    def ref(tt: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        a, b, c = quintic(q0, q1, T, np.array([tt]))
        return a[0], b[0], c[0]

    kp, kd = gains_for_bandwidth(20.0)
    return ComputedTorque(arm, ref, kp, kd, coriolis=True, friction=True), qd, qdd, n


def demo_setups(demos: Sequence[tuple[str, object]], plate: PlateConfig, seed: int = 0) -> list[TeachSetup]:
    """The stage-1 setups of ``demos`` (seeds ``seed``, ``seed + 1``, ...)."""
    return [TeachSetup(_demo(kind, arg), plate=plate, seed=seed + i) for i, (kind, arg) in enumerate(demos)]


def record_demos(truth: Arm, demos: Sequence[tuple[str, object]], plate: PlateConfig, seed: int = 0) -> list[Recording]:
    """Stage-1 recordings of ``demos`` in the simulated world (the operator writes each once)."""
    return [teach(truth, s)[0] for s in demo_setups(demos, plate, seed)]


def writing_session(
    model: Arm,
    recordings: Sequence[Recording],
    *,
    minutes: float | None = None,
    plate: PlateConfig | None = None,
    move_speed: float = 0.5,
    span: float = 0.35,
    seed: int = 0,
) -> Session:
    """Replays of the recordings under stage 2 (stiffness K = 1), each followed by a free move to a random pose
    and back home; repeated until ``minutes`` (default: each recording once)."""
    plate = plate or PlateConfig()
    rng = np.random.default_rng(seed)
    segs: list[tuple[int, Controller]] = []
    qd_parts: list[FloatArray] = []
    qdd_parts: list[FloatArray] = []
    labels: list[tuple[float, str]] = []
    k = 0
    home = model.home
    target = None if minutes is None else int(minutes * 60 * RATE)
    i = 0
    while True:
        rec = recordings[i % len(recordings)]
        ref = TaskReference.from_joints(model, rec["t"], rec["q"], rec["qd"])
        segs.append((k, Shifted(Stage2(model, ref, 1.0), k / RATE)))
        labels.append((k / RATE, f"write {rec.parameters.get('demonstration', '?')}"))
        qd = np.asarray(rec["qd"], dtype=np.float64)
        qd_parts.append(qd)
        qdd_parts.append(np.asarray(np.gradient(qd, 1 / RATE, axis=0), dtype=np.float64))
        k += rec.n
        q_end = np.asarray(rec["q"][-1], dtype=np.float64)
        q_mid = free_pose(model, q_end, plate, rng, span)
        for a, b in ((q_end, q_mid), (q_mid, home)):
            c, qd_m, qdd_m, n = move(model, a, b, move_speed)
            segs.append((k, Shifted(c, k / RATE)))
            labels.append((k / RATE, "move"))
            qd_parts.append(qd_m)
            qdd_parts.append(qdd_m)
            k += n
        i += 1
        if (target is None and i >= len(recordings)) or (target is not None and k >= target):
            break
    qd_all = np.vstack(qd_parts)
    qdd_all = np.vstack(qdd_parts)
    ticks = len(qd_all) if target is None else min(len(qd_all), target)
    return Session(Segments(segs, 1 / RATE), ticks, qd_all, qdd_all, np.asarray(recordings[0]["q"][0]), labels)


@dataclass(frozen=True)
class Push:
    """A test push of ``magnitude`` N on ``link`` at a point given in that link's frame, from ``t0`` for
    ``duration`` seconds (ramped up over ``rise`` seconds). Its direction is perpendicular to the link's axis
    (z of its frame), at ``angle`` (rad) from the link's x axis, fixed in frame 0 when the push starts."""

    t0: float
    duration: float
    link: int
    local: tuple[float, float, float]
    magnitude: float
    angle: float = 0.0
    rise: float = 0.002


def random_pushes(
    duration: float, count: int, force: float = 20.0, seed: int = 0, hold: float = 0.15, start: float = 1.0
) -> list[Push]:
    """``count`` pushes of ``force`` N spread over ``duration`` s, each on the upper arm (link 3) or the forearm
    (link 5) at a random point along it, in a random direction perpendicular to the link."""
    if count < 1:
        return []
    rng = np.random.default_rng(seed)
    gap = (duration - start) / count
    out = []
    for i in range(count):
        t0 = start + i * gap + rng.uniform(0.2, max(0.25, gap - hold - 0.4))
        link = int(rng.choice([3, 5]))
        length = 0.24 if link == 3 else 0.199
        local = (0.0, 0.0, -float(rng.uniform(0.25, 0.75)) * length)
        out.append(Push(float(t0), hold, link, local, force, float(rng.uniform(0, 2 * math.pi))))
    return out


def obstacle_move(arm: Arm) -> tuple[FloatArray, FloatArray, float]:
    """The scenario's joint move: from home, the shoulder swings the bent arm sideways and down (rad, s)."""
    lo, hi = arm.joint_limits
    q1 = np.clip(arm.home + np.array([0.45, -0.25, 0.30, 0.25, 0.0, 0.0]), lo + 0.05, hi - 0.05)
    return arm.home, q1, 2.0


def place_obstacle(
    arm: Arm, q0: FloatArray, q1: FloatArray, T: float, *, at: float = 0.55, radius: float = 0.03
) -> tuple[float, float, float]:
    """A sphere centre (frame 0) that the forearm's middle meets at ``at`` of the move (its capsule of 3 cm
    radius touches the sphere then)."""
    t = at * T
    q, _, _ = quintic(q0, q1, T, np.array([t, t + 1e-3]))
    F0 = arm.fk_frames(q[0])[5]
    F1 = arm.fk_frames(q[1])[5]
    local = np.array([0.0, 0.0, -arm.LF / 2, 1.0])
    p0, p1 = (F0 @ local)[:3], (F1 @ local)[:3]
    v = (p1 - p0) / np.linalg.norm(p1 - p0)
    c = p0 + v * (radius + 0.030)
    return float(c[0]), float(c[1]), float(c[2])


def move_for(arm: Arm, q0: FloatArray, q1: FloatArray, T: float) -> Controller:
    def ref(tt: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        a, b, c = quintic(q0, q1, T, np.array([tt]))
        return a[0], b[0], c[0]

    kp, kd = gains_for_bandwidth(20.0)
    return ComputedTorque(arm, ref, kp, kd, coriolis=True, friction=True)
