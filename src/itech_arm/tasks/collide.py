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

The sessions these runs use are planned in :mod:`.collision_sessions`, their residuals replayed offline for
other thresholds in :mod:`.collision_replay`, and written and plotted by :mod:`.collision_report`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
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
from itech_arm.dynamics.observer import MomentumObserver
from itech_arm.model.description import ArmDescription
from itech_arm.robot import Command, State
from itech_arm.run.backend import Backend, open_robot
from itech_arm.run.cases import Case, StudyInterrupted, arm_of, run_study
from itech_arm.run.demo_file import Recording
from itech_arm.run.loop import Log, run
from itech_arm.run.rundir import prepare_out, run_info, write_json
from itech_arm.sim import PlateConfig, SceneConfig
from itech_arm.sim.current import CurrentSensing
from itech_arm.sim.external import ExternalTorque, link_point, push_link
from itech_arm.tasks.collision_replay import Trace, tradeoff
from itech_arm.tasks.collision_report import plot_tradeoff, write_false_alarms, write_impacts, write_monitor
from itech_arm.tasks.collision_sessions import (
    CALIBRATION_DEMOS,
    RATE,
    SESSION_DEMOS,
    Push,
    Session,
    demo_setups,
    move_for,
    obstacle_move,
    place_obstacle,
    random_pushes,
    writing_session,
)
from itech_arm.tasks.two_stage import TeachSetup, teach
from itech_arm.trajectory.profiles import quintic

OBSERVER_GAIN = 150.0  # rad/s: 63% of a step in 6.7 ms

FloatArray = NDArray[np.float64]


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
    backend: Backend | None = None,
    gain: float = OBSERVER_GAIN,
    obstacle_stiffness: float | None = 3000.0,
    seed: int = 0,
    progress: bool = False,
    label: str = "monitor",
) -> tuple[Log, MonitorLog, CollisionMonitor, float]:
    """Run ``session`` on the simulated ``truth`` arm (or on ``backend``'s hardware: the obstacle and any push
    are then the real ones, ``pushes`` must be empty and the true external torques stay zero) under a
    :class:`CollisionMonitor` on ``model``.

    ``thresholds=None`` never triggers (for calibration). Returns the standard log, the monitor's log, the
    monitor (its ``detections``) and the real-time factor.
    """
    plate = plate if plate is not None else PlateConfig()
    scene = SceneConfig(plate=plate, obstacle=obstacle, obstacle_stiffness=obstacle_stiffness)
    b = backend or Backend()
    if not b.simulated and pushes:
        raise ValueError("pushes on the arm are simulated; on hardware a person pushes (impacts need the simulator)")
    opened = open_robot(
        replace(b, truth=truth) if b.simulated else b, model, scene, rate=RATE, q0=session.q0, seed=seed
    )
    robot, sim = opened.robot, opened.sim
    th = thresholds or Thresholds(np.full(6, np.inf), np.zeros(6), np.zeros(6))
    obs = MomentumObserver(model.description, gain, 1 / RATE)
    det = CollisionDetector(th)
    measure = opened.torque_sensor(model, b.current_sensing(sensing or CurrentSensing()), seed=seed + 11)
    mon = CollisionMonitor(
        model, session.controller, obs, det, measure, session.reference(th), reaction=reaction, rearm=rearm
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
        assert sim is not None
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

    after = None
    if sim is not None:  # simulator truth, for evaluation only
        ext = ExternalTorque(sim)

        def after(k: int, _s: State, _c: Command) -> None:
            split = ext()
            ml.true_external[k] = split[0]
            ml.true_elsewhere[k] = split[0] - split[1]
            if obstacle is not None:
                ml.obstacle_force[k] = ext.obstacle_force()

    with opened:
        hooks = {"before": before, "after": after} if sim is not None else {}
        stats = run(robot, mon, n, log=log, progress=progress, label=label, **hooks)  # type: ignore[arg-type]
    opened.sensed_truth(model, log, plate.normal())  # hardware: the pen's contact force is the sensor's
    k = log.n
    ml.residual[:k] = log.diagnostic("residual")
    ml.unexplained[:k] = log.diagnostic("unexplained")
    ml.threshold[:k] = log.diagnostic("threshold")
    return log, ml, mon, stats.realtime_factor


def calibrate(
    truth: Arm,
    model: Arm,
    recordings: Sequence[Recording],
    *,
    margin: float = 1.5,
    inertia_uncertainty: float = 0.02,
    sensing: CurrentSensing | None = None,
    backend: Backend | None = None,
    seed: int = 100,
    progress: bool = False,
) -> tuple[Thresholds, dict[str, Any], Trace]:
    """Thresholds from one collision-free writing session of ``recordings`` (see :meth:`Thresholds.calibrate`);
    also the session's trace for :func:`tradeoff`."""
    session = writing_session(model, recordings, seed=seed)
    proto = Thresholds(np.zeros(6), np.zeros(6), np.zeros(6))
    log, ml, _, rtf = monitor(
        truth, model, session, None, sensing=sensing, backend=backend, seed=seed, progress=progress, label="calibrate"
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
    backend: Backend | None = None,
    seed: int = 200,
    progress: bool = False,
) -> tuple[dict[str, Any], Log, MonitorLog, Trace]:
    """A collision-free writing session of ``minutes``: every detection is a false alarm."""
    session = writing_session(model, recordings, minutes=minutes, seed=seed)
    log, ml, mon, rtf = monitor(
        truth,
        model,
        session,
        thresholds,
        sensing=sensing,
        backend=backend,
        seed=seed,
        progress=progress,
        label="false alarms",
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


def impacts(
    truth: Arm,
    model: Arm,
    recordings: Sequence[Recording],
    thresholds: Thresholds,
    *,
    count: int = 20,
    force: float = 20.0,
    sensing: CurrentSensing | None = None,
    backend: Backend | None = None,
    seed: int = 300,
    progress: bool = False,
) -> tuple[dict[str, Any], Log, MonitorLog, list[Push], list[Detection], Trace]:
    """``count`` pushes of ``force`` N during a writing session; the delay from each push's start to its
    detection (a miss if none within the push), and alarms outside every push."""
    session = writing_session(model, recordings, minutes=max(0.5, count * 2.5 / 60.0), seed=seed)
    pushes = random_pushes(session.ticks / RATE, count, force, seed)
    log, ml, mon, rtf = monitor(
        truth,
        model,
        session,
        thresholds,
        pushes=pushes,
        sensing=sensing,
        backend=backend,
        seed=seed,
        progress=progress,
        label="impacts",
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


def collide(
    truth: Arm,
    model: Arm,
    thresholds: Thresholds,
    *,
    reaction: str = "stop",
    stiffness: float | None = 3000.0,
    sensing: CurrentSensing | None = None,
    backend: Backend | None = None,
    seed: int = 400,
    out: str | Path | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """The forearm hits a fixed sphere during a joint move (computed torque on the model); the monitor detects
    it and reacts. Metrics: contact onset (simulator truth), detection delay, force at detection, peak and
    final force."""
    q0, q1, T = obstacle_move(model)
    obstacle = place_obstacle(model, q0, q1, T)
    ctrl = move_for(model, q0, q1, T)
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
        backend=backend,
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
        "backend": (backend or Backend()).as_dict(),
    }
    if backend is not None and not backend.simulated:  # no obstacle force without the simulator
        for name in ("force_at_detection_N", "peak_force_N", "final_force_N", "alarm_before_contact"):
            metrics[name] = None
        metrics["truth_missing"] = {"obstacle": "the true obstacle force and contact onset (no delay, no force)"}
    if out is not None:
        o = prepare_out(out)
        write_monitor(o, model, log, ml, mon.detections, f"collision, reaction {reaction}", metrics)
        metrics["files"] = [str(o / x) for x in ("timeseries.csv", "metrics.json", "collision.png")]
    return metrics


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
    backend: Backend | None = None,
    seed: int = 0,
    progress: bool = False,
    workers: int | None = 1,
    cluster: str | None = None,
) -> dict[str, Any]:
    """``itech-arm sim collide``: calibrate the thresholds (unless given) on a writing session, run the obstacle
    scenario with ``reaction``, ``impact_count`` test pushes of ``impact_force`` N, and a collision-free session
    of ``false_alarm_minutes``; one run directory with a subdirectory per part and a summary ``metrics.json``.

    The parts are cases (:func:`~itech_arm.run.cases.run_cases`, ``workers`` processes or a Dask ``cluster``):
    each demonstration taught, the calibration, then the obstacle, the pushes and the quiet session side by side.
    On hardware (``backend``) the parts run one after another in this process, the test pushes are a person's
    (``impact_count`` must be 0) and the obstacle is whatever stands in the forearm's way; the figures that need
    the truth are None (``truth_missing``)."""
    if backend is not None and not backend.simulated:
        if impact_count:
            raise ValueError("the test pushes are simulated: on hardware give 0 impacts (a person may push the arm)")
        workers, cluster = 1, None  # one arm: its sessions one after another
    o = prepare_out(out)
    plate = PlateConfig()
    t_desc, m_desc = truth.description, model.description
    cases: list[Case] = []
    if thresholds is None:
        cal_setups = demo_setups(CALIBRATION_DEMOS, plate, seed=seed)
        cases += [Case(f"calibration_demo_{i}", demo_case, (t_desc, s)) for i, s in enumerate(cal_setups)]
        needs = tuple(c.key for c in cases)
        cases.append(
            Case("thresholds", calibrate_case, (t_desc, m_desc, margin, sensing, backend, seed + 100), needs=needs)
        )
    else:
        cases.append(Case("thresholds", given_thresholds, (thresholds,)))
    cases.append(
        Case(
            "collision",
            collision_case,
            (t_desc, m_desc, reaction, stiffness, sensing, backend, seed + 400),
            needs=("thresholds",),
            out=o / "collision",
        )
    )
    session: tuple[str, ...] = ()
    if impact_count > 0 or false_alarm_minutes > 0:
        setups = demo_setups(SESSION_DEMOS, plate, seed=seed + 50)
        cases += [Case(f"session_demo_{i}", demo_case, (t_desc, s)) for i, s in enumerate(setups)]
        session = tuple(f"session_demo_{i}" for i in range(len(setups)))
    if impact_count > 0:
        pushes_args = (t_desc, m_desc, impact_count, impact_force, sensing, backend, seed + 300)
        cases.append(Case("impacts", impacts_case, pushes_args, needs=("thresholds", *session), out=o / "impacts"))
    if false_alarm_minutes > 0:
        quiet_args = (t_desc, m_desc, false_alarm_minutes, sensing, backend, seed + 200)
        cases.append(
            Case("false_alarms", false_alarms_case, quiet_args, needs=("thresholds", *session), out=o / "false_alarms")
        )

    def summarize(done: dict[str, Any], stop: StudyInterrupted | None) -> dict[str, Any]:
        return _collide_summary(o, model, reaction, stiffness, impact_count, false_alarm_minutes, seed, done, stop)

    where = {"workers": workers, "cluster": cluster, "progress": progress, "preload": ("scipy.ndimage",)}
    return run_study(cases, summarize, label="sim collide", **where)


def demo_case(truth: ArmDescription, setup: TeachSetup) -> Recording:
    """A demonstration taught in the simulated world (one case of the study)."""
    return teach(arm_of(truth), setup)[0]


def given_thresholds(thresholds: Thresholds) -> tuple[Thresholds, None, None]:
    """Thresholds given by the user, as the calibration case would give them (no calibration figures)."""
    return thresholds, None, None


def calibrate_case(
    truth: ArmDescription,
    model: ArmDescription,
    margin: float,
    sensing: CurrentSensing | None,
    backend: Backend | None,
    seed: int,
    *recordings: Recording,
) -> tuple[Thresholds, dict[str, Any], Trace]:
    """:func:`calibrate` as a case, on the demonstrations it needs."""
    return calibrate(
        arm_of(truth), arm_of(model), recordings, margin=margin, sensing=sensing, backend=backend, seed=seed
    )


def collision_case(
    truth: ArmDescription,
    model: ArmDescription,
    reaction: str,
    stiffness: float | None,
    sensing: CurrentSensing | None,
    backend: Backend | None,
    seed: int,
    calibrated: tuple[Thresholds, Any, Any],
    *,
    out: Path,
) -> dict[str, Any]:
    """The obstacle scenario (:func:`collide`) as a case."""
    return collide(
        arm_of(truth), arm_of(model), calibrated[0], reaction=reaction, stiffness=stiffness, sensing=sensing,
        backend=backend, seed=seed, out=out,
    )  # fmt: skip


def impacts_case(
    truth: ArmDescription,
    model: ArmDescription,
    count: int,
    force: float,
    sensing: CurrentSensing | None,
    backend: Backend | None,
    seed: int,
    calibrated: tuple[Thresholds, Any, Any],
    *recordings: Recording,
    out: Path,
) -> tuple[dict[str, Any], Trace, list[Push]]:
    """The test pushes (:func:`impacts`) as a case: their files written into ``out``; the figures, the trace and
    the pushes returned (for the trade-off)."""
    im, log, ml, pushes, dets, trace = impacts(
        arm_of(truth), arm_of(model), recordings, calibrated[0], count=count, force=force, sensing=sensing,
        backend=backend, seed=seed,
    )  # fmt: skip
    write_impacts(prepare_out(out), im, log, ml, pushes, dets)
    return im, trace, pushes


def false_alarms_case(
    truth: ArmDescription,
    model: ArmDescription,
    minutes: float,
    sensing: CurrentSensing | None,
    backend: Backend | None,
    seed: int,
    calibrated: tuple[Thresholds, Any, Any],
    *recordings: Recording,
    out: Path,
) -> tuple[dict[str, Any], Trace]:
    """The collision-free session (:func:`false_alarms`) as a case: files into ``out``; figures and trace back."""
    fa, log, ml, quiet = false_alarms(
        arm_of(truth), arm_of(model), recordings, calibrated[0], minutes=minutes, sensing=sensing,
        backend=backend, seed=seed,
    )  # fmt: skip
    write_false_alarms(prepare_out(out), fa, log, ml)
    return fa, quiet


def _collide_summary(
    o: Path,
    model: Arm,
    reaction: str,
    stiffness: float | None,
    impact_count: int,
    false_alarm_minutes: float,
    seed: int,
    done: dict[str, Any],
    stop: StudyInterrupted | None,
) -> dict[str, Any]:
    """``thresholds.json``, the trade-off (with calibration, pushes and quiet session all run) and
    ``metrics.json`` from the parts that ran."""
    summary: dict[str, Any] = {"reaction": reaction, "obstacle_stiffness": stiffness, "files": []}
    cal_trace: Trace | None = None
    if "thresholds" in done:
        thresholds, cal, cal_trace = done["thresholds"]
        if cal is not None:
            summary["calibration"] = cal
        write_json(o / "thresholds.json", thresholds.to_dict())
        summary["thresholds"] = thresholds.to_dict()
        summary["files"].append(str(o / "thresholds.json"))
    if "collision" in done:
        col = done["collision"]
        summary["collision"] = {k: v for k, v in col.items() if k != "files"}
        summary["files"] += col.get("files", [])
    pushed: tuple[Trace, list[Push]] | None = None
    if "impacts" in done:
        im, trace, pushes = done["impacts"]
        pushed = (trace, pushes)
        io = o / "impacts"
        summary["impacts"] = {k: v for k, v in im.items() if k != "rows"}
        summary["files"] += [str(io / f) for f in ("pushes.csv", "metrics.json", "impacts.png")]
    quiet: Trace | None = None
    if "false_alarms" in done:
        fa, quiet = done["false_alarms"]
        fo = o / "false_alarms"
        summary["false_alarms"] = fa
        summary["files"] += [str(fo / f) for f in ("timeseries.csv", "metrics.json", "false_alarms.png")]
    if cal_trace is not None and quiet is not None and pushed is not None:
        rows = tradeoff(model, cal_trace, quiet, pushed[0], pushed[1])
        write_json(o / "tradeoff.json", {"rows": rows, "run": run_info("sim collide (tradeoff)")})
        plot_tradeoff(rows, o / "tradeoff.png")
        summary["tradeoff"] = rows
        summary["files"] += [str(o / "tradeoff.json"), str(o / "tradeoff.png")]
    summary["targets"] = {
        "detection_within_20ms_of_20N": (summary.get("impacts", {}).get("within_20ms"), impact_count),
        "no_false_alarm_in_10_minutes": None
        if false_alarm_minutes < 10
        else summary.get("false_alarms", {}).get("false_alarms") == 0,
    }
    if stop is not None:
        summary["interrupted"] = {"cases_done": len(done), "cases": stop.total}
        stop.summary = o / "metrics.json"
    write_json(o / "metrics.json", {**summary, "run": run_info("sim collide", reaction=reaction, seed=seed)})
    summary["files"].append(str(o / "metrics.json"))
    return summary
