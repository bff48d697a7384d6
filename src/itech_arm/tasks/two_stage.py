"""Two-stage kinesthetic teaching in simulation: ``teach`` (stage 1), ``learn`` (stage 2) and the learning
study of Section 5.1.4 (Fig. 8).

Stage 1: the virtual operator guides the pen along a demonstration and presses it on the plate; the arm
follows under Eq. 29; the encoders are recorded (and, for evaluation, the true contact force). Stage 2: the arm
replays the recorded motion stiffly under the same conditions (Eq. 30-33) and the wrist sensor, now free of the
operator, records the contact force: the learned force reference.

Each stage is a setup (:class:`TeachSetup`, :class:`LearnSetup`: everything it runs with, checked when made)
and one function shaped build -> run -> measure -> write. The learned-force error is reported as the paper
does: the mean relative error between the learned force and the true stage-1 force over the samples where the
true force exceeds 1 N.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.compensation import normal_forces, rebiased
from itech_arm.control.reference import TaskReference
from itech_arm.control.task_space import Stage2Gains
from itech_arm.control.teaching import Stage1, Stage1Gains, Stage2, held_gains
from itech_arm.model.description import ArmDescription
from itech_arm.run import plots
from itech_arm.run.backend import Backend, Opened, open_robot
from itech_arm.run.cases import Case, StudyInterrupted, arm_of, run_study
from itech_arm.run.demo_file import Recording, evenly_sampled, save, stroke_count
from itech_arm.run.loop import Log, run
from itech_arm.run.rundir import prepare_out, run_info, save_figure, write_json
from itech_arm.run.timeseries import kept_on_stop, timeseries, write_timeseries
from itech_arm.sim import PlateConfig, SceneConfig
from itech_arm.sim.bus import BusTiming
from itech_arm.sim.plate import plate_from_parameters
from itech_arm.tasks.demonstrations import Demonstration, HandPlan, Timing, schedule
from itech_arm.tasks.hil import operator_plan
from itech_arm.tasks.ranges import CONTACT_DAMPING, CONTACT_STIFFNESS, FILTER, RATE, SEED, STIFFNESS_SCALE
from itech_arm.tasks.teaching_session import Hand, PersonHand, TeachingSession, teaching_world
from itech_arm.tasks.virtual_operator import HandGains, VirtualOperator

FloatArray = NDArray[np.float64]

LAWS = ("ct", "pid")
CONTACT_FORCE = 1.0  # N: the paper's error counts samples above it, and a demonstration must reach it


def _check_plate(plate: PlateConfig) -> None:
    CONTACT_STIFFNESS.check(plate.stiffness, "contact stiffness")
    CONTACT_DAMPING.check(plate.damping, "contact damping")


def _check_run(rate: float, seed: int) -> None:
    RATE.check(rate, "control rate")
    SEED.check(seed, "seed")


@dataclass(frozen=True)
class TeachSetup:
    """Stage 1: the demonstration the virtual operator writes, the plate, the stage-1 gains (Eq. 29), the
    hand's impedance and timing, the control rate (Hz) and the simulator's seed. Checked when made."""

    demo: Demonstration
    plate: PlateConfig = field(default_factory=PlateConfig)
    gains: Stage1Gains = field(default_factory=Stage1Gains.default)
    hand: HandGains = field(default_factory=HandGains)
    timing: Timing = field(default_factory=Timing)
    rate: float = 1000.0
    seed: int = 0

    def __post_init__(self) -> None:
        _check_plate(self.plate)
        _check_run(self.rate, self.seed)
        if not self.demo.strokes:
            raise ValueError(f"demonstration {self.demo.name!r} has no strokes")

    def parameters(self, arm: Arm) -> dict[str, Any]:
        """The run's record of its setup (``metrics.json`` and the demonstration file)."""
        g = self.gains
        return {
            "stage": 1,
            "arm": arm.description.source,
            "demonstration": self.demo.name,
            "plate": asdict(self.plate),
            "plate_motion": {"kind": "still"},
            "stage1_gains": {"K": g.K.tolist(), "Kv": g.Kv.tolist(), "friction": g.friction},
            "hand": asdict(self.hand),
            "timing": asdict(self.timing),
            "rate": self.rate,
            "seed": self.seed,
            "sensor": {"noise": [arm.description.sensor.force_noise, arm.description.sensor.torque_noise]},
        }


@dataclass(frozen=True)
class LearnSetup:
    """Stage 2: the stiffness scale ``K`` of the replay, its law (``ct``: task-space computed torque; ``pid``:
    the paper's PID), the nominal gains, the zero-phase low-pass of the learned force (Hz; None keeps it raw),
    the simulator's seed, whether the measured contact force is fed back through J^T (Eq. 30-33 do; off
    only to show what it is worth), and the bus between the controller and the arm (control rate, sensor and
    command delays, jitter; None: the demonstration's rate, no delay), and whether the sensor's drift since its
    tare is removed at the lifts (:func:`~itech_arm.control.compensation.rebiased`). Checked when made."""

    K: float = 1.0
    law: str = "ct"
    gains: Stage2Gains = field(default_factory=Stage2Gains)
    filter_hz: float | None = 40.0
    seed: int = 1
    compensate_contact: bool = True
    bus: BusTiming | None = None
    rebias: bool = True

    def __post_init__(self) -> None:
        STIFFNESS_SCALE.check(self.K, "stage-2 stiffness scale K")
        if self.law not in LAWS:
            raise ValueError(f"stage-2 law must be one of {', '.join(LAWS)}, got {self.law!r}")
        if self.filter_hz is not None:
            FILTER.check(self.filter_hz, "low-pass of the learned force")
        SEED.check(self.seed, "seed")


def learned_force_error(f_true: FloatArray, f_learned: FloatArray, threshold: float = 1.0) -> dict[str, float]:
    """The paper's metric: mean relative error ``mean(|f_learned - f_true| / f_true)`` over samples where
    ``f_true > threshold`` (N); also the ratio of sums and the RMS error (N).

    >>> e = learned_force_error(np.array([0.5, 2.0, 4.0]), np.array([0.0, 2.2, 3.6]))
    >>> round(e["mean_relative"], 3), round(e["sum_relative"], 3)
    (0.1, 0.1)
    """
    m = f_true > threshold
    if not m.any():
        return {"mean_relative": float("nan"), "sum_relative": float("nan"), "rms": float("nan"), "samples": 0}
    d = np.abs(f_learned[m] - f_true[m])
    return {
        "mean_relative": float(np.mean(d / f_true[m])),
        "sum_relative": float(d.sum() / f_true[m].sum()),
        "rms": float(np.sqrt(np.mean(d**2))),
        "samples": int(m.sum()),
    }


def check_learnable(demo: Recording) -> None:
    """Refuse what stage 2 cannot learn from: a recording that is not a stage-1 demonstration, or one whose
    true contact force never reaches 1 N (the pen never pressed on the plate: there is no force to learn).
    A recording without the true force (NaN, from the real arm) is accepted."""
    if demo.kind != "stage1":
        raise ValueError(f"learn needs a stage-1 demonstration, got a {demo.kind} recording")
    fc = np.asarray(demo["f_contact"], dtype=np.float64)
    known = fc[np.isfinite(fc)]
    if len(known) and not (known > CONTACT_FORCE).any():
        raise ValueError(
            f"the demonstration never presses on the plate (true contact force at most {known.max():.2f} N, "
            f"below {CONTACT_FORCE:g} N): there is no contact force to learn"
        )


# --- stage 1 --------------------------------------------------------------------------------------------------
def teach(
    arm: Arm,
    setup: TeachSetup,
    *,
    out: str | Path | None = None,
    progress: bool = False,
    realtime: bool = False,
    backend: Backend | None = None,
) -> tuple[Recording, dict[str, Any]]:
    """Stage 1: the virtual operator writes ``setup.demo``; the arm follows under Eq. 29 (on ``backend``,
    :func:`~itech_arm.run.backend.open_robot`; the wrist sensor tared first). On hardware a person guides the arm
    for the plan's duration; the recording and the figures are then what the sensors saw (``truth_missing``).

    Returns the recording and the metrics; with ``out`` writes ``demo.npz`` (crash-safe, journalled),
    ``timeseries.csv``, ``metrics.json`` and ``stage1.png``.
    """
    o = prepare_out(out) if out is not None else None
    params = {**setup.parameters(arm), "backend": (backend or Backend()).as_dict()}
    session, plan = build_stage1(arm, setup, journal=o / "demo.npz" if o else None, parameters=params, backend=backend)
    try:
        stats = session.run(progress=progress, realtime=realtime, label="teach (stage 1)")
    finally:
        session.close_robot()
    world = session.world
    assert world is not None
    hardware = not world.has_truth
    world.sensed_truth(arm, session.log, setup.plate.normal())  # hardware: the force figures are the sensor's
    if world.hil is not None:  # the virtual operator's hand acted in the hil plant: its wrench is in the truth
        k = session.log.n
        session.hand.wrench[:k] = world.hil.hand(session.log.t[:k])  # type: ignore[attr-defined]
        # and it followed its plan in the plant's time, which the loop's ticks keep only as fast as the bus does:
        # the plan compared with each tick is the plan at that tick's time
        t_plan = np.nan_to_num(world.hil.scenario_time(session.log.t[:k]), nan=0.0, posinf=0.0, neginf=0.0)
        tick = np.floor(np.maximum(t_plan, 0.0) * setup.rate + 1e-9).astype(np.int64)
        plan = plan_at(plan, np.clip(tick, 0, len(plan.t) - 1))
    rec = stage1_recording(session, plan, params)
    metrics = stage1_metrics(arm, rec, plan, stats.realtime_factor, session.controller)
    if hardware:  # a person's intent is not known: no plan to compare with, no hand force apart from the sensor's
        metrics.update({"hand_path_lag_rms_mm": None, "planned_force": None, "hand_force_peak": None})
    metrics["tare"] = session.tare.as_dict() if session.tare is not None else None
    metrics["backend"] = params["backend"]
    metrics["truth_missing"] = world.missing("contact_force", "plate", "tool_pose", "operator")
    metrics["line"] = world.line_figures()
    if o is not None:
        metrics["files"] = write_stage1(o, arm, session.log, rec, plan, metrics)
    return evenly_sampled(rec), metrics


def build_stage1(
    arm: Arm,
    setup: TeachSetup,
    *,
    journal: Path | None = None,
    parameters: dict[str, Any] | None = None,
    backend: Backend | None = None,
) -> tuple[TeachingSession, HandPlan]:
    """The stage-1 session: the operator's plan, the world (from ``backend``), the virtual operator and Eq. 29."""
    T0 = arm.fk(arm.home)
    plan = schedule(setup.demo, setup.plate, T0[:3, 3], T0[:3, :3], setup.rate, setup.timing)
    entry = None
    if backend is not None and backend.hil is not None:  # the virtual operator acts in the hil plant
        entry = {"plan": str(operator_plan(backend.hil, plan)), "hand": asdict(setup.hand)}
    world = teaching_world(arm, setup.plate, setup.rate, seed=setup.seed, backend=backend, operator=entry)
    operator: Hand = (
        VirtualOperator(arm, plan, world.sim, setup.hand) if world.sim is not None else PersonHand(len(plan.t))
    )
    session = TeachingSession.open(
        world, Stage1(arm, setup.gains), operator, len(plan.t), journal=journal, parameters=parameters
    )
    return session, plan


def plan_at(plan: HandPlan, ticks: NDArray[np.int64]) -> HandPlan:
    """The operator's plan at its samples ``ticks`` (one per control tick of a run that did not keep the plan's
    rate: the hil backend)."""
    return replace(
        plan, t=plan.t[ticks], p=plan.p[ticks], v=plan.v[ticks], w=plan.w[ticks], force=plan.force[ticks],
        stroke=plan.stroke[ticks],
    )  # fmt: skip


def stage1_recording(session: TeachingSession, plan: HandPlan, params: dict[str, Any]) -> Recording:
    """The demonstration file's contents after stage 1: the session's arrays, the operator's wrench and plan."""
    k = session.log.n
    hand: VirtualOperator | PersonHand = session.hand  # type: ignore[assignment]
    arrays: dict[str, NDArray[Any]] = {
        **session.arrays(),
        "hand": hand.wrench[:k].copy(),
        "plan_p": plan.p[:k].copy(),
        "plan_w": plan.w[:k].copy(),
        "plan_force": plan.force[:k].copy(),
        "stroke": plan.stroke[:k].copy(),
    }
    return Recording("stage1", session.rate, arrays, params)


def stage1_metrics(arm: Arm, rec: Recording, plan: HandPlan, rtf: float, ctrl: Any) -> dict[str, Any]:
    """What the demonstration achieved: contact force in strokes against the operator's, contact outside them,
    the in-plane path lag behind the operator's plan, the operator's peak hand force."""
    fc = rec["f_contact"]
    stroke = rec["stroke"] >= 0
    pressing = rec["plan_w"] > 0.99
    P = arm.fk_batch(rec["q"])[:, :3, 3]
    lag = np.linalg.norm((P - plan.p[: rec.n]) @ (np.eye(3) - np.outer(plan.normal, plan.normal)), axis=1)
    return {
        "duration": rec.duration,
        "strokes": stroke_count(rec),
        "mean_force_in_strokes": float(fc[pressing].mean()) if pressing.any() else 0.0,
        "planned_force": float(rec["plan_force"][pressing].mean()) if pressing.any() else 0.0,
        "peak_force": float(fc.max()),
        "contact_fraction_in_strokes": float((fc[pressing] > 0.05).mean()) if pressing.any() else 0.0,
        "contact_outside_strokes": float((fc[~stroke] > 0.05).mean()),
        "hand_path_lag_rms_mm": float(np.sqrt(np.mean(lag**2)) * 1e3),
        "hand_force_peak": float(np.linalg.norm(rec["hand"][:, :3], axis=1).max()),
        "torque_saturated_ticks": ctrl.saturation.torque.tolist(),
        "realtime_factor": rtf,
    }


def write_stage1(o: Path, arm: Arm, log: Log, rec: Recording, plan: HandPlan, metrics: dict[str, Any]) -> list[str]:
    """``demo.npz``, ``timeseries.csv``, ``metrics.json``, ``stage1.png`` in ``o``; returns their paths."""
    k = rec.n
    save(o / "demo.npz", evenly_sampled(rec))  # what stage 2 and the application replay (hardware: its ticks)
    cols, data = timeseries(arm, log, x_ref=plan.p[:k], extra={"f_plan": plan.force[:k] * (plan.w[:k] > 0.5)})
    write_timeseries(o / "timeseries.csv", cols, data)
    _plot_stage1(arm, rec, plan, o / "stage1.png")
    write_json(o / "metrics.json", {**metrics, "run": run_info("teach", **rec.parameters)})
    return [str(o / f) for f in ("demo.npz", "timeseries.csv", "metrics.json", "stage1.png")]


def _plot_stage1(arm: Arm, rec: Recording, plan: HandPlan, path: Path) -> None:
    P = arm.fk_batch(rec["q"])[:, :3, 3]
    fig, ax = plots.figure(1, 2, (12.0, 4.8))
    a = ax[0, 0]
    a.plot(plan.p[:, 2] * 1e3, -plan.p[:, 0] * 1e3, color="0.7", lw=3, label="operator's plan")
    ink = rec["f_contact"] > 0.05
    a.plot(
        np.where(ink, P[:, 2], np.nan) * 1e3,
        np.where(ink, -P[:, 0], np.nan) * 1e3,
        "b",
        lw=1.2,
        label="ink (in contact)",
    )
    a.set_xlabel("z0 [mm]")
    a.set_ylabel("-x0 (up) [mm]")
    plots.equal_axes(a, min_span=20.0)
    a.legend(fontsize=8)
    a.set_title("stage 1: the path the arm followed")
    b = ax[0, 1]
    b.plot(rec["t"], rec["f_contact"], "b", lw=1, label="true contact force")
    b.plot(rec["t"], rec["plan_force"] * (rec["plan_w"] > 0.5), "k:", lw=1, label="operator's press force")
    b.set_xlabel("time [s]")
    b.set_ylabel("force [N]")
    b.legend(fontsize=8)
    b.set_title("stage 1: contact force")
    for x in ax.ravel():
        x.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


# --- stage 2 --------------------------------------------------------------------------------------------------
def learn(
    arm: Arm,
    demo: Recording,
    setup: LearnSetup | None = None,
    *,
    out: str | Path | None = None,
    progress: bool = False,
    realtime: bool = False,
    backend: Backend | None = None,
) -> tuple[Recording, dict[str, Any]]:
    """Stage 2 (on ``backend``, the wrist sensor tared first, the pen free): replay ``demo`` stiffly (stiffness
    scale ``setup.K``) under the same conditions and record the contact force the wrist sensor measures: the
    learned reference (zero-phase low-pass filtered at ``setup.filter_hz``, offline; None keeps it raw).

    ``setup.bus``: the control rate and the delays of the sensor stream and the commands
    (:class:`~itech_arm.sim.bus.Bus`); the recorded force is put back on the time it was measured at (its
    nominal delay, jitter halved) and resampled onto the demonstration's samples.

    Returns the learned recording (its ``q``, ``qd`` are the taught motion; ``f_learned`` the learned force;
    ``f_contact`` the true stage-1 force) and the metrics, with the paper's error.
    """
    setup = setup or LearnSetup()
    check_learnable(demo)
    demo = evenly_sampled(demo)  # (a hardware recording saved before it was put on its rate's ticks)
    o = prepare_out(out) if out is not None else None
    plate = plate_from_parameters(demo.parameters)
    opened, ctrl = build_stage2(arm, demo, setup, plate, backend)
    robot = opened.robot
    timing = opened.timing or setup.bus or BusTiming(rate=demo.rate)  # (hardware: the robot's measured delays)
    n = demo.n if timing.ideal else int(round(demo.duration / robot.dt))
    log = Log.allocate(n)
    with kept_on_stop(o, arm, log, "learn", K=setup.K), opened:  # (the arm held before a stop's files)
        label = f"learn (stage 2, K={setup.K:g})"
        stats = run(robot, ctrl, n, log=log, progress=progress, realtime=realtime, label=label)
    opened.sensed_truth(arm, log, plate.normal())  # hardware: the stage-2 force is the sensor's
    if not timing.ideal:  # back onto the demonstration's samples, the force on the time it was measured at
        log = _resampled(log, demo["t"], timing.ft_delay + timing.jitter / 2)
    rec, metrics = measure_stage2(arm, demo, setup, plate, log, timing)
    missing = opened.missing("contact_force", "plate")
    if missing:  # no truth on hardware: the learned force is what the sensor saw, its error is not known
        for name in ("mean_relative_error", "sum_relative_error", "rms_error_N", "mean_relative_error_unfiltered"):
            metrics[name] = None
        f = rec["f_learned"]
        above = f > CONTACT_FORCE
        metrics["learned_force_N"] = {
            "mean_above_1N": float(f[above].mean()) if above.any() else 0.0,
            "max": float(f.max()),
            "samples_above_1N": int(above.sum()),
        }
    metrics.update(
        {
            "torque_saturated_ticks": ctrl.saturation.torque.tolist(),
            "realtime_factor": stats.realtime_factor,
            "tare": opened.tare.as_dict() if opened.tare is not None else None,
            "backend": (backend or Backend()).as_dict(),
            "truth_missing": missing,
            "line": opened.line_figures(),
        }
    )
    if o is not None:
        metrics["files"] = write_stage2(o, arm, demo, rec, log, metrics)
    return rec, metrics


def build_stage2(
    arm: Arm, demo: Recording, setup: LearnSetup, plate: PlateConfig, backend: Backend | None = None
) -> tuple[Opened, Stage2]:
    """The stage-2 world from ``backend`` (the demonstration's plate, the arm where the demonstration started;
    behind the bus model when ``setup.bus`` has delays or another rate; the sensor tared) and Eq. 30-33."""
    ref = TaskReference.from_joints(arm, demo["t"], demo["q"], demo["qd"])
    scene = SceneConfig(plate=plate)
    # behind a bus model the physics keeps its own step (as apply's and the impedance circle's): a bus around a
    # simulator stepping at the control rate rounds every delay up to a whole control period (a 3 ms sensor delay
    # at 100 Hz became 10 ms, which the learned force's re-timing by 3 ms then left 7 ms late: 1.93 -> 3.79%)
    opened = open_robot(
        backend,
        arm,
        scene,
        rate=demo.rate,
        q0=demo["q"][0],
        qd0=demo["qd"][0],
        seed=setup.seed,
        bus=setup.bus,
        physics_rate=None if setup.bus is None else 1.0 / scene.timestep,
        label=f"learn-K{setup.K:g}",
    )
    timing = opened.timing or setup.bus or BusTiming(rate=demo.rate)  # (hardware: the robot's measured delays)
    # the delay the Smith predictor assumes: the command acts the encoders' and the bus's delay after the state it
    # was computed from (jitter halved), and, held over its period, half a period later on average (the zero-order
    # hold; ITECH, K = 1, realistic sensing: 1 kHz 1.73 -> 1.53%, 250 Hz 2.10 -> 1.58%, bus-like 1.90 -> 1.60%).
    # Behind a bus (any loop but the ideal 1 kHz one, whose figures stay as they were) the two are told apart:
    # the commands in flight rolled over the delay alone, then the hold, against the reference interpolated
    # (Stage2's hold; the word I, 100 Hz, 10 ms command and 3 ms sensor delay: 3.05 -> 1.75%)
    dt = opened.robot.dt
    delay = timing.encoder_delay + timing.command_delay + timing.jitter / 2
    gains = setup.gains if timing.ideal else held_gains(setup.gains, dt)  # (below 100 Hz: lowered)
    ctrl = Stage2(
        arm, ref, setup.K, gains, law=setup.law, compensate_contact=setup.compensate_contact, dt=dt,
        command_delay=delay + dt / 2 if timing.ideal else delay, hold=None if timing.ideal else dt / 2,
    )  # fmt: skip
    return opened, ctrl


def measure_stage2(
    arm: Arm, demo: Recording, setup: LearnSetup, plate: PlateConfig, log: Log, timing: BusTiming | None = None
) -> tuple[Recording, dict[str, Any]]:
    """The learned recording and the paper's error of the learned force against the true stage-1 force (``log``
    on the demonstration's samples: see :func:`_resampled`); ``timing``: the loop's (default ``setup.bus``)."""
    rate = demo.rate
    timing = timing or setup.bus or BusTiming(rate=rate)
    normal = plate.normal()
    k = log.n
    f_raw = normal_forces(arm, log.q[:k], log.wrench[:k], normal)
    free_moments = 0
    drift = np.zeros(k)
    if setup.rebias:  # the sensor's drift since its tare, measured where the pen hangs free
        f_raw, drift, free_moments = rebiased(demo["t"][:k], f_raw)
    f_learned = _zero_phase(f_raw, rate, setup.filter_hz)
    f_true = demo["f_contact"][:k]
    err = learned_force_error(f_true, f_learned, CONTACT_FORCE)
    err_raw = learned_force_error(f_true, f_raw, CONTACT_FORCE)
    P2 = arm.fk_batch(log.q[:k])[:, :3, 3]
    P1 = arm.fk_batch(demo["q"][:k])[:, :3, 3]
    dn = (P2 - P1) @ normal
    pressing = f_true > CONTACT_FORCE
    params = {
        **demo.parameters,
        "stage": 2,
        "K": setup.K,
        "law": setup.law,
        "stage2_gains": asdict(setup.gains),
        "filter_hz": setup.filter_hz,
        "seed2": setup.seed,
        "compensate_contact": setup.compensate_contact,
        "rebias": setup.rebias,
        "bus": timing.as_dict(),
    }
    arrays: dict[str, NDArray[Any]] = {
        "t": demo["t"][:k].copy(),
        "q": demo["q"][:k].copy(),
        "qd": demo["qd"][:k].copy(),
        "wrench": log.wrench[:k].copy(),
        "f_contact": f_true.copy(),
        "plate_y": log.plate_y[:k].copy(),
        "f_learned": f_learned,
        "f_learned_raw": f_raw,
        "q_stage2": log.q[:k].copy(),
        "qd_stage2": log.qd[:k].copy(),
        "f_contact_stage2": log.contact_force[:k].copy(),
    }
    for name in ("stroke", "plan_p", "plan_w", "plan_force"):
        if name in demo:
            arrays[name] = demo[name][:k].copy()
    rec = Recording("stage2", rate, arrays, params)
    metrics: dict[str, Any] = {
        "K": setup.K,
        "law": setup.law,
        "contact_stiffness": plate.stiffness,
        "contact_damping": plate.damping,
        "mean_relative_error": err["mean_relative"],
        "sum_relative_error": err["sum_relative"],
        "rms_error_N": err["rms"],
        "samples_above_1N": err["samples"],
        "mean_relative_error_unfiltered": err_raw["mean_relative"],
        "sensor_rebias": {
            "on": setup.rebias,
            "free_moments": free_moments,
            "drift_removed_N": {
                "max_abs": float(np.abs(drift).max()) if k else 0.0,
                "last": float(drift[-1]) if k else 0.0,
            },
        },
        "normal_tracking_rms_um": float(np.sqrt(np.mean(dn[pressing] ** 2)) * 1e6) if pressing.any() else 0.0,
        "position_tracking_rms_mm": float(np.sqrt(np.mean(np.sum((P2 - P1) ** 2, axis=1))) * 1e3),
        "bus": timing.as_dict(),
    }
    return rec, metrics


def write_stage2(o: Path, arm: Arm, demo: Recording, rec: Recording, log: Log, metrics: dict[str, Any]) -> list[str]:
    """``learned.npz``, ``timeseries.csv``, ``metrics.json``, ``learning.png`` (Fig. 8) in ``o``."""
    k = rec.n
    save(o / "learned.npz", rec)
    P1 = arm.fk_batch(demo["q"][:k])[:, :3, 3]
    f_true, f_learned = rec["f_contact"], rec["f_learned"]
    cols, data = timeseries(
        arm, log, q_ref=demo["q"][:k], x_ref=P1, extra={"f_learned": f_learned, "f_learned_raw": rec["f_learned_raw"]}
    )
    cols[cols.index("f_contact")] = "f_contact_stage2"
    cols.append("f_contact")
    data = np.hstack([data, f_true[:, None]])
    write_timeseries(o / "timeseries.csv", cols, data)
    K, stiffness = metrics["K"], metrics["contact_stiffness"]
    plot_fig8(demo["t"][:k], f_true, f_learned, o / "learning.png", K, metrics["mean_relative_error"], stiffness)
    write_json(
        o / "metrics.json",
        {
            **metrics,
            "columns": {
                "f_contact": "true stage-1 contact force (N)",
                "f_learned": "stage-2 learned force, filtered (N)",
                "f_contact_stage2": "true stage-2 contact force (N)",
            },
            "run": run_info("learn", **rec.parameters),
        },
    )
    return [str(o / f) for f in ("learned.npz", "timeseries.csv", "metrics.json", "learning.png")]


def _resampled(log: Log, t: FloatArray, sensor_delay: float) -> Log:
    """A log taken at another control rate, linearly interpolated onto the times ``t``; the wrench read at time
    ``t_k`` put back on ``t_k - sensor_delay``, when it was measured."""
    k = log.n
    lt = log.t[:k]

    def onto(x: FloatArray, shift: float = 0.0) -> FloatArray:
        if x.ndim == 1:
            return np.interp(t, lt - shift, x[:k])
        return np.stack([np.interp(t, lt - shift, x[:k, j]) for j in range(x.shape[1])], axis=1)

    return Log.of(
        t=t.copy(),
        q=onto(log.q),
        qd=onto(log.qd),
        command=onto(log.command),
        wrench=onto(log.wrench, sensor_delay),
        contact_force=onto(log.contact_force),
        plate_y=onto(log.plate_y),
    )


def _zero_phase(x: FloatArray, rate: float, cutoff: float | None) -> FloatArray:
    if cutoff is None or cutoff <= 0 or cutoff >= rate / 2:
        return np.asarray(x, dtype=np.float64).copy()
    from scipy.signal import butter, filtfilt

    b, a = butter(2, cutoff / (rate / 2))
    return np.asarray(filtfilt(b, a, x), dtype=np.float64)


def plot_fig8(
    t: FloatArray, f_true: FloatArray, f_learned: FloatArray, path: Path, K: float, err: float, stiffness: float
) -> None:
    """Fig. 8 of the paper: the real (stage-1) contact force, the learned (stage-2) force and their difference."""
    fig, ax = plots.figure(2, 1, (10.0, 6.0))
    a = ax[0, 0]
    a.plot(t, f_true, "b", lw=1.2, label="real force (stage 1)")
    a.plot(t, f_learned, "r--", lw=1.0, label="learned force (stage 2)")
    a.set_ylabel("contact force [N]")
    a.legend(fontsize=8, loc="upper right")
    a.set_title(
        f"force learning, K = {K:g}, contact {stiffness:,.0f} N/m: mean relative error {100 * err:.2f}% (> 1 N)"
    )
    b = ax[1, 0]
    b.plot(t, f_learned - f_true, "k", lw=0.8)
    b.set_ylabel("learned - real [N]")
    b.set_xlabel("time [s]")
    for x in ax.ravel():
        x.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def teach_case(description: ArmDescription, setup: TeachSetup, *, out: Path) -> tuple[Recording, dict[str, Any]]:
    """Stage 1 as one case of a study (:class:`~itech_arm.run.cases.Case`: the arm by its description)."""
    return teach(arm_of(description), setup, out=out)


def learn_case(
    description: ArmDescription, setup: LearnSetup, taught: tuple[Recording, dict[str, Any]], *, out: Path
) -> dict[str, Any]:
    """Stage 2 as one case of a study, on the recording of the stage-1 case it needs."""
    return learn(arm_of(description), taught[0], setup, out=out)[1]


def study(
    arm: Arm,
    demo: Demonstration,
    *,
    Ks: tuple[float, ...] = (0.1, 0.2, 0.5, 1.0),
    stiffnesses: tuple[float, ...] = (10_000.0, 2_000.0),
    law: str = "ct",
    out: str | Path,
    progress: bool = False,
    workers: int | None = 1,
    cluster: str | None = None,
) -> dict[str, Any]:
    """Section 5.1.4: teach once per contact stiffness, learn at every K; one run directory per pair, and a
    summary (``study.json``, ``study.png``). The runs are cases (:func:`~itech_arm.run.cases.run_cases`): in
    ``workers`` processes (None: every core) or on a Dask ``cluster``, each stage 2 as soon as its stage 1 is
    done, with the same results as one after another. Ctrl-C writes the summary of the finished pairs."""
    teach_setups = [TeachSetup(demo, plate=replace(PlateConfig(), stiffness=s)) for s in stiffnesses]
    learn_setups = [LearnSetup(K=K, law=law) for K in Ks]  # every setup checked before the first run
    o = prepare_out(out)
    desc = arm.description
    cases = []
    for ts in teach_setups:
        s = ts.plate.stiffness
        cases.append(Case(f"stage1_{s:.0f}", teach_case, (desc, ts), out=o / f"stage1_{s:.0f}"))
        for ls in learn_setups:
            name = f"stage2_{s:.0f}_K{ls.K:g}"
            cases.append(Case(name, learn_case, (desc, ls), needs=(f"stage1_{s:.0f}",), out=o / name))
    return run_study(
        cases,
        lambda done, stop: _teaching_summary(o, demo, law, Ks, stiffnesses, done, stop),
        workers=workers,
        cluster=cluster,
        progress=progress,
        label="study teaching",
        preload=("scipy.signal",),  # (stage 2's zero-phase filter)
    )


def _teaching_summary(
    o: Path,
    demo: Demonstration,
    law: str,
    Ks: tuple[float, ...],
    stiffnesses: tuple[float, ...],
    done: dict[str, Any],
    interrupted: StudyInterrupted | None = None,
) -> dict[str, Any]:
    """``study.json`` and ``study.png`` from the pairs that ran (all of them unless ``interrupted``)."""
    rows: list[dict[str, Any]] = []
    for s in stiffnesses:
        taught = done.get(f"stage1_{s:.0f}")
        for K in Ks:
            m2 = done.get(f"stage2_{s:.0f}_K{K:g}")
            if taught is None or m2 is None:
                continue
            rows.append(
                {
                    "stiffness": s,
                    "K": K,
                    "mean_relative_error": m2["mean_relative_error"],
                    "mean_relative_error_unfiltered": m2["mean_relative_error_unfiltered"],
                    "normal_tracking_rms_um": m2["normal_tracking_rms_um"],
                    "stage1_peak_force": taught[1]["peak_force"],
                }
            )
    fig, ax = plots.figure(1, 1, (7.0, 4.5))
    a = ax[0, 0]
    for s in stiffnesses:
        r = [x for x in rows if x["stiffness"] == s]
        a.plot([x["K"] for x in r], [100 * x["mean_relative_error"] for x in r], "o-", label=f"{s:,.0f} N/m")
    a.axhline(4.0, color="0.5", ls=":", label="paper, K = 0.1: 4%")
    a.set_xscale("log")
    a.set_xlabel("stage-2 stiffness scale K")
    a.set_ylabel("mean relative error [%] (force > 1 N)")
    a.grid(True, alpha=0.3, which="both")
    a.legend(fontsize=8)
    a.set_title(f"learned-force error against stiffness ({demo.name})")
    fig.tight_layout()
    save_figure(fig, o / "study.png")
    summary: dict[str, Any] = {"demonstration": demo.name, "law": law, "rows": rows}
    if interrupted is not None:
        summary["interrupted"] = {"cases_done": len(interrupted.done), "cases": interrupted.total}
        interrupted.summary = o / "study.json"
    write_json(
        o / "study.json", {**summary, "run": run_info("study teaching", Ks=list(Ks), stiffnesses=list(stiffnesses))}
    )
    return summary
