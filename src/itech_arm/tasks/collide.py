"""Collision detection studies on the simulated arm (``itech-arm sim collide``).

* :func:`writing_session`: "normal writing tasks", a sequence of stage-2 replays of taught demonstrations
  (words, stars: the pen in contact with the plate, which the wrist sensor explains) and free joint moves to
  random poses between them, on the identified model; the per-tick reference rates that the thresholds use.
* :func:`calibrate`: collision-free residuals of one session -> :class:`~itech_arm.control.collision.Thresholds`.
* :func:`monitor`: one run of a session (or any controller) under :class:`CollisionMonitor`, with optional test
  pushes on the links and an obstacle; logs the residual against the simulator's true external torque.
* :func:`false_alarms`: a long collision-free session (10 minutes for the issue's target), counting alarms.
* :func:`impacts`: 20 N pushes on the upper arm and forearm at random times, points and directions during a
  session; detection delay of each.
* :func:`collide`: the obstacle scenario, a joint move whose forearm hits a fixed sphere, with a reaction.

The simulator runs the "true" arm (``truth``); every controller, the observer and the thresholds use the model
arm (``model``: the identified description). Current sensing noise as :mod:`itech_arm.sim.current`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.collision import (
    CollisionDetector,
    CollisionMonitor,
    Detection,
    Thresholds,
    accel_band,
    slow_mask,
)
from itech_arm.control.computed_torque import ComputedTorque, gains_for_bandwidth
from itech_arm.control.reference import TaskReference
from itech_arm.control.teaching import Stage2
from itech_arm.dynamics.observer import MomentumObserver
from itech_arm.robot import Command, Controller, State
from itech_arm.run import plots
from itech_arm.run.demo_file import Recording
from itech_arm.run.loop import Log, run
from itech_arm.run.rundir import prepare_out, run_info, save_figure, write_csv, write_json
from itech_arm.sim import PlateConfig, SceneConfig, SimRobot
from itech_arm.sim.current import CurrentSensing, CurrentSensor
from itech_arm.sim.external import ExternalTorque, link_point, push_link
from itech_arm.tasks.demonstrations import Demonstration, star, word
from itech_arm.tasks.two_stage import TeachSetup, teach
from itech_arm.trajectory.profiles import quintic

FloatArray = NDArray[np.float64]
RATE = 1000.0
OBSERVER_GAIN = 150.0  # rad/s: 63% of a step in 6.7 ms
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


class _Shifted(Controller):
    """A controller whose clock starts at ``t0``."""

    def __init__(self, inner: Controller, t0: float) -> None:
        self.inner, self.t0 = inner, t0

    def update(self, state: State) -> Command:
        return self.inner.update(state._replace(t=state.t - self.t0))


class Segments(Controller):
    """Segments run one after another: ``(start tick, controller)`` pairs, sorted."""

    def __init__(self, segments: list[tuple[int, Controller]], dt: float) -> None:
        self.segments = segments
        self.dt = dt
        self._i = 0

    def update(self, state: State) -> Command:
        k = int(round(state.t / self.dt))
        while self._i + 1 < len(self.segments) and k >= self.segments[self._i + 1][0]:
            self._i += 1
        return self.segments[self._i][1].update(state)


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


def _free_pose(arm: Arm, q_from: FloatArray, plate: PlateConfig, rng: np.random.Generator, span: float) -> FloatArray:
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


def _move(arm: Arm, q0: FloatArray, q1: FloatArray, speed: float) -> tuple[Controller, FloatArray, FloatArray, int]:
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


def record_demos(truth: Arm, demos: Sequence[tuple[str, object]], plate: PlateConfig, seed: int = 0) -> list[Recording]:
    """Stage-1 recordings of ``demos`` in the simulated world (the operator writes each once)."""
    setups = [TeachSetup(_demo(kind, arg), plate=plate, seed=seed + i) for i, (kind, arg) in enumerate(demos)]
    return [teach(truth, s)[0] for s in setups]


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
        segs.append((k, _Shifted(Stage2(model, ref, 1.0), k / RATE)))
        labels.append((k / RATE, f"write {rec.parameters.get('demonstration', '?')}"))
        qd = np.asarray(rec["qd"], dtype=np.float64)
        qd_parts.append(qd)
        qdd_parts.append(np.asarray(np.gradient(qd, 1 / RATE, axis=0), dtype=np.float64))
        k += rec.n
        q_end = np.asarray(rec["q"][-1], dtype=np.float64)
        q_mid = _free_pose(model, q_end, plate, rng, span)
        for a, b in ((q_end, q_mid), (q_mid, home)):
            c, qd_m, qdd_m, n = _move(model, a, b, move_speed)
            segs.append((k, _Shifted(c, k / RATE)))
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


@dataclass
class MonitorLog:
    """What :func:`monitor` records per tick (N rows), beyond the standard log."""

    residual: FloatArray
    unexplained: FloatArray
    threshold: FloatArray
    true_external: FloatArray  # all external torques on the arm (simulator truth)
    true_elsewhere: FloatArray  # the part not acting on the pen (what the detector should see)
    obstacle_force: FloatArray
    push_force: FloatArray


def monitor(
    truth: Arm,
    model: Arm,
    session: Session,
    thresholds: Thresholds | None,
    *,
    reaction: str = "none",
    rearm: float | None = 0.3,
    pushes: Sequence[Push] = (),
    obstacle: tuple[float, float, float] | None = None,
    plate: PlateConfig | None = None,
    sensing: CurrentSensing | None = None,
    gain: float = OBSERVER_GAIN,
    obstacle_stiffness: float | None = 3000.0,
    seed: int = 0,
    progress: bool = False,
    label: str = "monitor",
) -> tuple[Log, MonitorLog, CollisionMonitor, float]:
    """Run ``session`` on the simulated ``truth`` arm under a :class:`CollisionMonitor` on ``model``.

    ``thresholds=None`` never triggers (for calibration). Returns the standard log, the monitor's log, the
    monitor (its ``detections``) and the real-time factor.
    """
    plate = plate if plate is not None else PlateConfig()
    scene = SceneConfig(plate=plate, obstacle=obstacle, obstacle_stiffness=obstacle_stiffness)
    sim = SimRobot(truth, scene, control_rate=RATE, q0=session.q0, seed=seed)
    ext = ExternalTorque(sim)
    th = thresholds or Thresholds(np.full(6, np.inf), np.zeros(6), np.zeros(6))
    obs = MomentumObserver(model.description, gain, 1 / RATE)
    det = CollisionDetector(th)
    sensor = CurrentSensor(truth.description, sensing, seed=seed + 11)
    mon = CollisionMonitor(
        model, session.controller, obs, det, sensor.measure, session.reference(th), reaction=reaction, rearm=rearm
    )
    n = session.ticks
    log = Log.allocate(n)
    ml = MonitorLog(
        residual=np.zeros((n, 6)),
        unexplained=np.zeros((n, 6)),
        threshold=np.zeros((n, 6)),
        true_external=np.zeros((n, 6)),
        true_elsewhere=np.zeros((n, 6)),
        obstacle_force=np.zeros(n),
        push_force=np.zeros(n),
    )
    active: list[Push] = sorted(pushes, key=lambda p: p.t0)
    cur: list[Any] = [0, None, np.zeros(3)]  # next push, the push on, its direction in frame 0

    def before(k: int, s: State) -> None:
        t = s.t
        on: Push | None = cur[1]
        if on is not None and t >= on.t0 + on.duration:
            push_link(sim, on.link, np.zeros(3))
            cur[1] = on = None
        if on is None and cur[0] < len(active) and t >= active[cur[0]].t0:
            on = active[cur[0]]
            cur[0], cur[1] = cur[0] + 1, on
            R = truth.fk_frames(s.q)[on.link][:3, :3]
            cur[2] = math.cos(on.angle) * R[:, 0] + math.sin(on.angle) * R[:, 1]
        if on is not None:
            a = min(1.0, (t - on.t0) / on.rise) if on.rise > 0 else 1.0
            push_link(sim, on.link, a * on.magnitude * cur[2], link_point(sim, on.link, on.local))
            ml.push_force[k] = a * on.magnitude

    def after(k: int, _s: State, _c: Command) -> None:
        split = ext()
        ml.true_external[k] = split[0]
        ml.true_elsewhere[k] = split[0] - split[1]
        if obstacle is not None:
            ml.obstacle_force[k] = ext.obstacle_force()

    stats = run(sim, mon, n, log=log, before=before, after=after, progress=progress, label=label)
    k = log.n
    ml.residual[:k] = log.diagnostic("residual")
    ml.unexplained[:k] = log.diagnostic("unexplained")
    ml.threshold[:k] = log.diagnostic("threshold")
    return log, ml, mon, stats.realtime_factor


@dataclass
class Trace:
    """A session's collision-free (or test) residuals, for evaluating other thresholds offline: the unexplained
    residual (N, 6) Nm and the reference rates the thresholds use. With the reaction ``none`` the residual does
    not depend on the thresholds, so an offline evaluation is exact."""

    unexplained: FloatArray
    qd_ref: FloatArray
    qdd_ref: FloatArray


def alarms(trace: Trace, th: Thresholds, rearm: float = 0.3) -> list[int]:
    """The ticks where :class:`CollisionMonitor` (reaction ``none``) would raise an alarm with ``th``: the first
    tick over a threshold, re-armed ``rearm`` s later once every joint is back under its threshold."""
    slow = slow_mask(trace.qd_ref, RATE, th.slow, th.window)
    band = th.base + th.accel * np.abs(trace.qdd_ref) + th.stick * slow
    over: NDArray[np.bool_] = np.asarray((np.abs(trace.unexplained) > band).any(axis=1), dtype=np.bool_)
    out: list[int] = []
    k, n, wait = 0, len(over), int(round(rearm * RATE))
    idx = np.nonzero(over)[0]
    j = 0
    while j < len(idx):
        k = int(idx[j])
        out.append(k)
        k2 = k + wait
        while k2 < n and over[k2]:
            k2 += 1
        j = int(np.searchsorted(idx, k2 + 1))
    return out


def tradeoff(
    model: Arm,
    calibration: Trace,
    quiet: Trace,
    pushed: Trace,
    pushes: Sequence[Push],
    *,
    margins: Sequence[float] = (1.25, 1.5, 2.0, 2.5, 3.0),
    slows: Sequence[tuple[float, float]] = ((0.002, 0.03), (0.005, 0.03), (0.01, 0.04), (0.02, 0.06)),
    inertia_uncertainty: float = 0.02,
) -> list[dict[str, Any]]:
    """Detection against false alarms for other calibrations of the same runs: per calibration margin and
    slow-band definition (speed rad/s, window s), thresholds from ``calibration``, false alarms over ``quiet``
    (collision-free) and the pushes of ``pushed`` detected within 20 ms (and at all)."""
    accel = accel_band(model, inertia_uncertainty)
    rows = []
    for speed, window in slows:
        slow = slow_mask(calibration.qd_ref, RATE, speed, window)
        for margin in margins:
            th = Thresholds.calibrate(
                calibration.unexplained,
                calibration.qdd_ref,
                slow,
                accel=accel,
                margin=margin,
                slow_speed=speed,
                window=window,
            )
            fa = len(alarms(quiet, th))
            hits = alarms(pushed, th)
            delays = []
            for p in pushes:
                k0 = int(math.ceil(p.t0 * RATE - 1e-9))  # the first tick of the push
                d = [k - k0 for k in hits if k0 <= k <= k0 + int(p.duration * RATE)]
                delays.append(d[0] if d else None)
            ok = [d for d in delays if d is not None]
            rows.append(
                {
                    "slow_speed": speed,
                    "window": window,
                    "margin": margin,
                    "false_alarms": fa,
                    "quiet_minutes": len(quiet.unexplained) / RATE / 60.0,
                    "detected": len(ok),
                    "within_20ms": sum(1 for d in ok if d <= 20),
                    "pushes": len(pushes),
                    "slow_fraction": float(slow_mask(quiet.qd_ref, RATE, speed, window).mean()),
                }
            )
    return rows


def calibrate(
    truth: Arm,
    model: Arm,
    recordings: Sequence[Recording],
    *,
    margin: float = 1.5,
    inertia_uncertainty: float = 0.02,
    sensing: CurrentSensing | None = None,
    seed: int = 100,
    progress: bool = False,
) -> tuple[Thresholds, dict[str, Any], Trace]:
    """Thresholds from one collision-free writing session of ``recordings`` (see :meth:`Thresholds.calibrate`);
    also the session's trace for :func:`tradeoff`."""
    session = writing_session(model, recordings, seed=seed)
    proto = Thresholds(np.zeros(6), np.zeros(6), np.zeros(6))
    log, ml, _, rtf = monitor(
        truth, model, session, None, sensing=sensing, seed=seed, progress=progress, label="calibrate"
    )
    n = log.n
    slow = slow_mask(session.qd_ref[:n], RATE, proto.slow, proto.window)
    skip = int(0.05 * RATE)  # the observer's start-up
    th = Thresholds.calibrate(
        ml.unexplained[skip:n],
        session.qdd_ref[skip:n],
        slow[skip:n],
        accel=accel_band(model, inertia_uncertainty),
        margin=margin,
    )
    err = ml.residual[skip:n] - ml.true_external[skip:n]
    trace = Trace(ml.unexplained[skip:n].copy(), session.qd_ref[skip:n].copy(), session.qdd_ref[skip:n].copy())
    return (
        th,
        {
            "duration_s": n / RATE,
            "margin": margin,
            "inertia_uncertainty": inertia_uncertainty,
            "observer_error_rms_Nm": np.sqrt(np.mean(err**2, axis=0)).tolist(),
            "unexplained_max_Nm": np.abs(ml.unexplained[skip:n]).max(axis=0).tolist(),
            "slow_fraction": slow[skip:n].mean(axis=0).tolist(),
            "realtime_factor": rtf,
        },
        trace,
    )


def false_alarms(
    truth: Arm,
    model: Arm,
    recordings: Sequence[Recording],
    thresholds: Thresholds,
    *,
    minutes: float = 10.0,
    sensing: CurrentSensing | None = None,
    seed: int = 200,
    progress: bool = False,
) -> tuple[dict[str, Any], Log, MonitorLog, Trace]:
    """A collision-free writing session of ``minutes``: every detection is a false alarm."""
    session = writing_session(model, recordings, minutes=minutes, seed=seed)
    log, ml, mon, rtf = monitor(
        truth, model, session, thresholds, sensing=sensing, seed=seed, progress=progress, label="false alarms"
    )
    n = log.n
    skip = int(0.05 * RATE)
    ratio = np.abs(ml.unexplained[skip:n]) / ml.threshold[skip:n]
    contact = log.contact_force[:n] > 0.05
    return (
        {
            "duration_s": n / RATE,
            "false_alarms": len(mon.detections),
            "alarm_times_s": [d.t for d in mon.detections],
            "alarm_joints": [list(d.joints) for d in mon.detections],
            "max_residual_over_threshold": ratio.max(axis=0).tolist(),
            "pen_contact_fraction": float(contact.mean()),
            "peak_pen_contact_N": float(log.contact_force[:n].max()),
            "realtime_factor": rtf,
        },
        log,
        ml,
        Trace(ml.unexplained[:n].copy(), session.qd_ref[:n].copy(), session.qdd_ref[:n].copy()),
    )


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


def impacts(
    truth: Arm,
    model: Arm,
    recordings: Sequence[Recording],
    thresholds: Thresholds,
    *,
    count: int = 20,
    force: float = 20.0,
    sensing: CurrentSensing | None = None,
    seed: int = 300,
    progress: bool = False,
) -> tuple[dict[str, Any], Log, MonitorLog, list[Push], list[Detection], Trace]:
    """``count`` pushes of ``force`` N during a writing session; the delay from each push's start to its
    detection (a miss if none within the push), and alarms outside every push."""
    session = writing_session(model, recordings, minutes=max(0.5, count * 2.5 / 60.0), seed=seed)
    pushes = random_pushes(session.ticks / RATE, count, force, seed)
    log, ml, mon, rtf = monitor(
        truth, model, session, thresholds, pushes=pushes, sensing=sensing, seed=seed, progress=progress, label="impacts"
    )
    rows = []
    used: set[int] = set()
    for p in pushes:
        hit = None
        for i, d in enumerate(mon.detections):
            if i not in used and p.t0 - 1e-9 <= d.t <= p.t0 + p.duration:
                hit = i
                break
        if hit is not None:
            used.add(hit)
            d = mon.detections[hit]
            rows.append({"t0": p.t0, "link": p.link, "delay_ms": (d.t - p.t0) * 1e3, "joints": list(d.joints)})
        else:
            rows.append({"t0": p.t0, "link": p.link, "delay_ms": None, "joints": []})
    delays = np.array([r["delay_ms"] for r in rows if r["delay_ms"] is not None])
    stray = [d.t for i, d in enumerate(mon.detections) if i not in used]
    return (
        {
            "pushes": len(pushes),
            "force_N": force,
            "detected": int(len(delays)),
            "within_20ms": int((delays <= 20.0).sum()) if len(delays) else 0,
            "delay_ms_median": float(np.median(delays)) if len(delays) else None,
            "delay_ms_max": float(delays.max()) if len(delays) else None,
            "false_alarms_outside_pushes": len(stray),
            "rows": rows,
            "realtime_factor": rtf,
        },
        log,
        ml,
        pushes,
        mon.detections,
        Trace(ml.unexplained[: log.n].copy(), session.qd_ref[: log.n].copy(), session.qdd_ref[: log.n].copy()),
    )


# --- the obstacle scenario -------------------------------------------------------------------------------------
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


def collide(
    truth: Arm,
    model: Arm,
    thresholds: Thresholds,
    *,
    reaction: str = "stop",
    stiffness: float | None = 3000.0,
    sensing: CurrentSensing | None = None,
    seed: int = 400,
    out: str | Path | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """The forearm hits a fixed sphere during a joint move (computed torque on the model); the monitor detects
    it and reacts. Metrics: contact onset (simulator truth), detection delay, force at detection, peak and
    final force."""
    q0, q1, T = obstacle_move(model)
    obstacle = place_obstacle(model, q0, q1, T)
    ctrl = _move_for(model, q0, q1, T)
    n = int(round((T + 1.0) * RATE))
    tt = np.arange(n) / RATE
    _, qd, qdd = quintic(q0, q1, T, tt)
    session = Session(ctrl, n, qd, qdd, q0, [(0.0, "move")])
    log, ml, mon, rtf = monitor(
        truth,
        model,
        session,
        thresholds,
        reaction=reaction,
        rearm=None,
        obstacle=obstacle,
        plate=None,
        obstacle_stiffness=stiffness,
        sensing=sensing,
        seed=seed,
        progress=progress,
        label="collide",
    )
    k = log.n
    f = ml.obstacle_force[:k]
    touch = np.nonzero(f > 1e-6)[0]
    # the force logged at tick k acted during the physics step that ended at t_k: contact began after t_k-1
    onset = float(log.t[touch[0]]) - 1 / RATE if len(touch) else None
    det = mon.detections[0] if mon.detections else None
    kdet = int(round(det.t * RATE)) if det is not None else None
    metrics: dict[str, Any] = {
        "reaction": reaction,
        "obstacle_center": list(obstacle),
        "contact_onset_s": onset,
        "detected_s": det.t if det else None,
        "detection_joints": list(det.joints) if det else [],
        "delay_ms": (det.t - onset) * 1e3 if (det and onset is not None) else None,
        "force_at_detection_N": float(f[kdet]) if kdet is not None and kdet < k else None,
        "time_to_20N_ms": (float(log.t[np.nonzero(f >= 20.0)[0][0]]) - onset) * 1e3
        if onset is not None and (f >= 20.0).any()
        else None,
        "peak_force_N": float(f.max()),
        "final_force_N": float(f[-1]),
        "alarm_before_contact": bool(det is not None and onset is not None and det.t < onset),
        "realtime_factor": rtf,
    }
    if out is not None:
        o = prepare_out(out)
        _write_monitor(o, model, log, ml, mon.detections, f"collision, reaction {reaction}", metrics)
        metrics["files"] = [str(o / x) for x in ("timeseries.csv", "metrics.json", "collision.png")]
    return metrics


def _move_for(arm: Arm, q0: FloatArray, q1: FloatArray, T: float) -> Controller:
    def ref(tt: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        a, b, c = quintic(q0, q1, T, np.array([tt]))
        return a[0], b[0], c[0]

    kp, kd = gains_for_bandwidth(20.0)
    return ComputedTorque(arm, ref, kp, kd, coriolis=True, friction=True)


def _write_monitor(
    o: Path,
    arm: Arm,
    log: Log,
    ml: MonitorLog,
    detections: Sequence[Detection],
    title: str,
    metrics: dict[str, Any],
    name: str = "collision",
) -> None:
    k = log.n
    cols = ["t"] + [f"q{i}" for i in range(1, 7)] + [f"tau{i}" for i in range(1, 7)]
    parts = [log.t[:k, None], log.q[:k], log.command[:k]]
    for label, arr in (
        ("r", ml.residual),
        ("r_unexplained", ml.unexplained),
        ("threshold", ml.threshold),
        ("tau_ext_true", ml.true_external),
        ("tau_ext_elsewhere_true", ml.true_elsewhere),
    ):
        cols += [f"{label}{i}" for i in range(1, 7)]
        parts.append(arr[:k])
    cols += ["obstacle_force", "push_force", "f_contact"]
    parts += [ml.obstacle_force[:k, None], ml.push_force[:k, None], log.contact_force[:k, None]]
    write_csv(o / "timeseries.csv", cols, np.hstack(parts))
    _plot_monitor(o / f"{name}.png", log, ml, detections, title)
    write_json(o / "metrics.json", {**metrics, "run": run_info("sim collide", title=title)})


def _plot_monitor(path: Path, log: Log, ml: MonitorLog, detections: Sequence[Detection], title: str) -> None:
    k = log.n
    t = log.t[:k]
    fig, ax = plots.figure(7, 1, (11.0, 14.0))
    for j in range(6):
        a = ax[j, 0]
        a.plot(t, ml.true_elsewhere[:k, j], "k", lw=1.4, label="true external (off the pen)")
        a.plot(t, ml.unexplained[:k, j], "r", lw=0.8, label="observer r - sensor share")
        a.plot(t, ml.residual[:k, j], "c", lw=0.5, alpha=0.7, label="observer r")
        a.fill_between(t, -ml.threshold[:k, j], ml.threshold[:k, j], color="0.85", label="threshold band")
        for d in detections:
            a.axvline(d.t, color="m", lw=0.8, ls="--")
        a.set_ylabel(f"joint {j + 1} [Nm]")
        a.grid(True, alpha=0.3)
    ax[0, 0].legend(fontsize=7, loc="upper right", ncol=2)
    ax[0, 0].set_title(title + (f": {len(detections)} detection(s)" if detections else ": no detection"))
    b = ax[6, 0]
    b.plot(t, ml.obstacle_force[:k], "k", label="obstacle force (truth)")
    b.plot(t, ml.push_force[:k], "b", label="test push (truth)")
    b.plot(t, log.contact_force[:k], "g", lw=0.6, label="pen on plate (truth)")
    for d in detections:
        b.axvline(d.t, color="m", lw=0.8, ls="--")
    b.set_ylabel("force [N]")
    b.set_xlabel("time [s]")
    b.legend(fontsize=7)
    b.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def study(
    truth: Arm,
    model: Arm,
    *,
    out: str | Path,
    reaction: str = "stop",
    stiffness: float | None = 3000.0,
    thresholds: Thresholds | None = None,
    margin: float = 1.5,
    impact_count: int = 20,
    impact_force: float = 20.0,
    false_alarm_minutes: float = 0.0,
    sensing: CurrentSensing | None = None,
    seed: int = 0,
    progress: bool = False,
) -> dict[str, Any]:
    """``itech-arm sim collide``: calibrate the thresholds (unless given) on a writing session, run the obstacle
    scenario with ``reaction``, ``impact_count`` test pushes of ``impact_force`` N, and a collision-free session
    of ``false_alarm_minutes``; one run directory with a subdirectory per part and a summary ``metrics.json``."""
    o = prepare_out(out)
    plate = PlateConfig()
    summary: dict[str, Any] = {"reaction": reaction, "obstacle_stiffness": stiffness, "files": []}
    cal_trace: Trace | None = None
    if thresholds is None:
        recs = record_demos(truth, CALIBRATION_DEMOS, plate, seed=seed)
        thresholds, cal, cal_trace = calibrate(
            truth, model, recs, margin=margin, sensing=sensing, seed=seed + 100, progress=progress
        )
        summary["calibration"] = cal
    write_json(o / "thresholds.json", thresholds.to_dict())
    summary["thresholds"] = thresholds.to_dict()
    summary["files"].append(str(o / "thresholds.json"))
    col = collide(
        truth,
        model,
        thresholds,
        reaction=reaction,
        stiffness=stiffness,
        sensing=sensing,
        seed=seed + 400,
        out=o / "collision",
        progress=progress,
    )
    summary["collision"] = {k: v for k, v in col.items() if k != "files"}
    summary["files"] += col.get("files", [])
    session_recs: list[Recording] | None = None
    if impact_count > 0 or false_alarm_minutes > 0:
        session_recs = record_demos(truth, SESSION_DEMOS, plate, seed=seed + 50)
    pushed: tuple[Trace, list[Push]] | None = None
    quiet: Trace | None = None
    if impact_count > 0 and session_recs is not None:
        im, log, ml, pushes, dets, trace = impacts(
            truth,
            model,
            session_recs,
            thresholds,
            count=impact_count,
            force=impact_force,
            sensing=sensing,
            seed=seed + 300,
            progress=progress,
        )
        io = prepare_out(o / "impacts")
        _write_impacts(io, im, log, ml, pushes, dets)
        pushed = (trace, pushes)
        summary["impacts"] = {k: v for k, v in im.items() if k != "rows"}
        summary["files"] += [str(io / f) for f in ("pushes.csv", "metrics.json", "impacts.png")]
    if false_alarm_minutes > 0 and session_recs is not None:
        fa, log, ml, quiet = false_alarms(
            truth,
            model,
            session_recs,
            thresholds,
            minutes=false_alarm_minutes,
            sensing=sensing,
            seed=seed + 200,
            progress=progress,
        )
        fo = prepare_out(o / "false_alarms")
        _write_false_alarms(fo, fa, log, ml)
        summary["false_alarms"] = fa
        summary["files"] += [str(fo / f) for f in ("timeseries.csv", "metrics.json", "false_alarms.png")]
    if cal_trace is not None and quiet is not None and pushed is not None:
        rows = tradeoff(model, cal_trace, quiet, pushed[0], pushed[1])
        write_json(o / "tradeoff.json", {"rows": rows, "run": run_info("sim collide (tradeoff)")})
        _plot_tradeoff(rows, o / "tradeoff.png")
        summary["tradeoff"] = rows
        summary["files"] += [str(o / "tradeoff.json"), str(o / "tradeoff.png")]
    summary["targets"] = {
        "detection_within_20ms_of_20N": (summary.get("impacts", {}).get("within_20ms"), impact_count),
        "no_false_alarm_in_10_minutes": None
        if false_alarm_minutes < 10
        else summary.get("false_alarms", {}).get("false_alarms") == 0,
    }
    write_json(o / "metrics.json", {**summary, "run": run_info("sim collide", reaction=reaction, seed=seed)})
    summary["files"].append(str(o / "metrics.json"))
    return summary


def _plot_tradeoff(rows: list[dict[str, Any]], path: Path) -> None:
    fig, ax = plots.figure(1, 1, (7.5, 5.0))
    a = ax[0, 0]
    for key in dict.fromkeys((r["slow_speed"], r["window"]) for r in rows):
        rr = [r for r in rows if (r["slow_speed"], r["window"]) == key]
        a.plot(
            [r["false_alarms"] / r["quiet_minutes"] * 10 for r in rr],
            [100 * r["within_20ms"] / r["pushes"] for r in rr],
            "o-",
            label=f"joint slow below {key[0] * 1e3:g} mrad/s within {key[1] * 1e3:g} ms",
        )
        for r in rr:
            a.annotate(
                f"x{r['margin']:g}",
                (r["false_alarms"] / r["quiet_minutes"] * 10, 100 * r["within_20ms"] / r["pushes"]),
                fontsize=6,
            )
    a.set_xlabel("false alarms per 10 min of writing")
    a.set_ylabel("20 N pushes detected within 20 ms [%]")
    a.set_title("collision thresholds: calibration margin (labels) and slow band")
    a.grid(True, alpha=0.3)
    a.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)


def _write_impacts(
    o: Path, m: dict[str, Any], log: Log, ml: MonitorLog, pushes: Sequence[Push], dets: Sequence[Detection]
) -> None:
    rows = np.array(
        [
            [p.t0, p.link, p.magnitude, p.angle, -p.local[2], np.nan if r["delay_ms"] is None else r["delay_ms"]]
            for p, r in zip(pushes, m["rows"], strict=True)
        ]
    )
    write_csv(o / "pushes.csv", ["t0", "link", "force_N", "angle_rad", "distance_m", "delay_ms"], rows)
    write_json(o / "metrics.json", {**m, "run": run_info("sim collide (impacts)")})
    fig, ax = plots.figure(2, 1, (10.0, 7.5))
    a = ax[0, 0]
    d = rows[:, 5]
    ok = np.isfinite(d)
    a.hist(d[ok], bins=np.arange(0, max(25.0, float(np.nanmax(d)) if ok.any() else 25.0) + 1, 1.0), color="tab:blue")
    a.axvline(20.0, color="r", ls="--", label="target 20 ms")
    a.set_xlabel("detection delay [ms]")
    a.set_ylabel("pushes")
    a.set_title(
        f"{m['force_N']:g} N pushes on the upper arm and forearm: {m['within_20ms']}/{m['pushes']} detected "
        f"within 20 ms, {m['pushes'] - m['detected']} missed"
    )
    a.legend(fontsize=8)
    b = ax[1, 0]
    k = log.n
    t = log.t[:k]
    ratio = np.max(np.abs(ml.unexplained[:k]) / ml.threshold[:k], axis=1)
    b.plot(t, ratio, "k", lw=0.5, label="max over joints |r - sensor share| / threshold")
    b.plot(t, ml.push_force[:k] / m["force_N"], "b", lw=0.8, label="push on (scaled)")
    for det in dets:
        b.axvline(det.t, color="m", lw=0.5, ls="--")
    b.axhline(1.0, color="r", lw=0.8)
    b.set_yscale("log")
    b.set_ylim(1e-2, 1e2)
    b.set_xlabel("time [s]")
    b.legend(fontsize=7)
    b.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, o / "impacts.png")


def _write_false_alarms(o: Path, m: dict[str, Any], log: Log, ml: MonitorLog, every: int = 10) -> None:
    k = log.n
    ratio = np.abs(ml.unexplained[:k]) / ml.threshold[:k]
    sl = slice(0, k, every)
    cols = ["t"] + [f"ratio{i}" for i in range(1, 7)] + ["f_contact"]
    write_csv(o / "timeseries.csv", cols, np.hstack([log.t[sl, None], ratio[sl], log.contact_force[sl, None]]))
    write_json(
        o / "metrics.json",
        {
            **m,
            "columns": {"ratio1..6": "|observer r - sensor share| / threshold per joint (alarm at 1), every 10 ms"},
            "run": run_info("sim collide (false alarms)"),
        },
    )
    fig, ax = plots.figure(2, 1, (11.0, 6.5))
    a = ax[0, 0]
    t = log.t[:k]
    # the envelope per 1 s, so ten minutes stay readable
    w = 1000
    nb = k // w
    env = ratio[: nb * w].reshape(nb, w, 6).max(axis=1)
    for j in range(6):
        a.plot(np.arange(nb) + 0.5, env[:, j], lw=0.8, label=f"joint {j + 1}")
    a.axhline(1.0, color="r", lw=1.0, label="alarm")
    a.set_ylabel("max |r - sensor| / threshold per s")
    a.set_title(
        f"{m['duration_s'] / 60:.1f} min of writing and moving without collisions: {m['false_alarms']} false alarm(s)"
    )
    a.legend(fontsize=7, ncol=7)
    a.grid(True, alpha=0.3)
    b = ax[1, 0]
    b.plot(t[::every], log.contact_force[:k:every], "g", lw=0.5)
    b.set_ylabel("pen on plate [N]")
    b.set_xlabel("time [s]")
    b.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, o / "false_alarms.png")
