"""One-stage kinesthetic teaching in simulation (``itech-arm teach --one-stage``) and its comparison with the
two-stage pipeline.

The virtual operator (:mod:`itech_arm.tasks.virtual_operator`, unchanged: same plan, same hand impedance)
holds a handle on the hand flange, on the arm side of the wrist sensor (``grip`` metres behind the pen tip).
The arm follows the operator under :class:`~itech_arm.control.one_stage.ObserverGuidance`, the stage-1 law
driven by the momentum observer on the model arm (the identified description), reading the motor currents
through :mod:`itech_arm.sim.current`. The wrist sensor, which the operator no longer loads, measures the contact
force during the same demonstration: the learned reference is the sensed normal force, zero-phase filtered as
stage 2's is. One session, no replay.

:func:`compare` runs both pipelines on the same demonstrations in the same simulated world and reports the
paper's learned-force error (mean relative error above 1 N, :func:`~itech_arm.tasks.two_stage.learned_force_error`),
what the demonstration achieved (contact in strokes, path lag, the operator's hand force), the time a person
spends, and :func:`sweep` how the one-stage result degrades with model error, current noise and joint friction.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.checks import Range
from itech_arm.control.compensation import ToolCompensation, normal_forces
from itech_arm.control.one_stage import ObserverGuidance
from itech_arm.control.teaching import Stage1Gains
from itech_arm.dynamics.observer import FirstOrder, MomentumObserver
from itech_arm.model.description import ArmDescription, Link
from itech_arm.model.writer import with_inertial
from itech_arm.run import plots
from itech_arm.run.backend import Backend
from itech_arm.run.demo_file import Recording, save
from itech_arm.run.loop import Log
from itech_arm.run.rundir import prepare_out, run_info, save_figure, write_json
from itech_arm.run.timeseries import timeseries, write_timeseries
from itech_arm.sim import PlateConfig, SimRobot
from itech_arm.sim.current import CurrentSensing
from itech_arm.sim.external import ExternalTorque, link_body
from itech_arm.tasks.demonstrations import Demonstration, HandPlan, Timing, schedule
from itech_arm.tasks.ranges import FILTER
from itech_arm.tasks.teaching_session import Hand, PersonHand, TeachingSession, teaching_world
from itech_arm.tasks.two_stage import LearnSetup, TeachSetup, _zero_phase, learn, learned_force_error, teach
from itech_arm.tasks.virtual_operator import HandGains, VirtualOperator

FloatArray = NDArray[np.float64]
HANDLE = 0.03  # m from the wrist point along the tool axis: a handle on the hand flange, before the sensor
OBSERVER_GAIN = 100.0  # rad/s
LEARNED_ERRORS = ("mean_relative_error", "sum_relative_error", "rms_error_N")  # against the true contact force
BAND = 0.1  # Nm: the residual's deadband
DEADBAND = Range(0.0, 10.0, "Nm")
OBSERVER = Range(0.0, 1000.0, "rad/s", lo_open=True, hi_open=True)


class FlangeHand:
    """Puts the virtual operator's wrench on the hand flange (link 6) instead of the pen."""

    def __init__(self, sim: SimRobot) -> None:
        self.sim = sim
        self.body = link_body(sim, 6)
        d = sim.arm.description
        self._R = d.mounting.rotation
        self._p0 = np.asarray(d.mounting.position, dtype=np.float64)

    def apply_hand_wrench(
        self, force: FloatArray, torque: FloatArray | None = None, point: FloatArray | None = None
    ) -> None:
        """Same contract as :meth:`SimRobot.apply_hand_wrench` (frame 0), on link 6."""
        d = self.sim.data
        f = self._R @ np.asarray(force, dtype=np.float64)
        tw = np.zeros(3) if torque is None else self._R @ np.asarray(torque, dtype=np.float64)
        if point is not None:
            rx, ry, rz = (self._p0 + self._R @ np.asarray(point, dtype=np.float64) - d.xipos[self.body]).tolist()
            fx, fy, fz = f.tolist()
            tw = tw + np.array([ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx])
        d.xfrc_applied[self.body, :3] = f
        d.xfrc_applied[self.body, 3:] = tw


def _grip(desc: ArmDescription) -> float:
    """The handle's distance behind the pen tip (m)."""
    return float(desc.LE - HANDLE)


@dataclass(frozen=True)
class OneStageSetup:
    """One-stage teaching: the demonstration, the plate, the guiding gains (stage 1's), the observer's deadband
    (Nm) and gain (rad/s), the operator's hand (default: holding the flange handle), timing, the drivers'
    current sensing, the learned force's low-pass (Hz; None keeps it raw), the control rate (Hz) and the
    simulator's seed. Checked when made."""

    demo: Demonstration
    plate: PlateConfig = field(default_factory=PlateConfig)
    gains: Stage1Gains = field(default_factory=Stage1Gains.default)
    band: float = BAND
    observer_gain: float = OBSERVER_GAIN
    hand: HandGains | None = None
    timing: Timing = field(default_factory=Timing)
    sensing: CurrentSensing = field(default_factory=CurrentSensing)
    filter_hz: float | None = 40.0
    rate: float = 1000.0
    seed: int = 0

    def __post_init__(self) -> None:
        TeachSetup(self.demo, self.plate, self.gains, rate=self.rate, seed=self.seed)  # the same checks as stage 1
        DEADBAND.check(self.band, "the observer's deadband")
        OBSERVER.check(self.observer_gain, "the observer's gain")
        if self.filter_hz is not None:
            FILTER.check(self.filter_hz, "low-pass of the learned force")

    def hand_gains(self, truth: Arm) -> HandGains:
        """The operator's hand: as given, or holding the handle on the flange of ``truth``."""
        return self.hand if self.hand is not None else HandGains(grip=_grip(truth.description))


def teach_one_stage(
    truth: Arm,
    model: Arm,
    setup: OneStageSetup,
    *,
    out: str | Path | None = None,
    progress: bool = False,
    realtime: bool = False,
    backend: Backend | None = None,
) -> tuple[Recording, dict[str, Any]]:
    """One demonstration records the motion and the contact force (see the module docstring).

    ``truth`` is the simulated arm, ``model`` the one the controller and the observer use; ``backend`` the
    simulator's sensing (its ``truth`` is replaced by ``truth``), or the hardware: a person guides the arm by its
    flange, the observer takes the drives' currents, and the figures that need the truth (the observer's and
    the learned force's errors, the plan) are None and listed in ``truth_missing``. Returns the
    ``one_stage`` recording and the metrics; with ``out`` writes ``demo.npz``, ``timeseries.csv``,
    ``metrics.json``, ``one_stage.png`` (forces) and ``observer.png`` (the estimate against the truth).
    """
    o = prepare_out(out) if out is not None else None
    session, plan = build_one_stage(truth, model, setup, backend)
    world = session.world
    assert world is not None
    TRUE = np.zeros((session.ticks, 2, 6))
    after = None
    if session.sim is not None:
        ext = ExternalTorque(session.sim)

        def after(k: int, _s: Any, _c: Any) -> None:
            TRUE[k] = ext()

    try:
        stats = session.run(progress=progress, realtime=realtime, label="teach (one stage)", after=after)
    finally:
        session.close_robot()
    world.sensed_truth(model, session.log, setup.plate.normal())  # hardware: the contact force is the sensor's
    rec, metrics, est = measure_one_stage(truth, model, setup, session, plan, TRUE)
    metrics["truth_missing"] = missing = world.missing("contact_force", "plate", "tool_pose", "operator")
    if missing:
        for name in (
            *LEARNED_ERRORS,
            "observer_error_rms_Nm",
            "hand_force_estimate_rms_error_N",
            "hand_path_lag_rms_mm",
        ):
            metrics[name] = None
    metrics["backend"] = (backend or Backend()).as_dict()
    metrics["torque_saturated_ticks"] = session.controller.saturation.torque.tolist()  # type: ignore[attr-defined]
    metrics["realtime_factor"] = stats.realtime_factor
    if o is not None:
        metrics["files"] = write_one_stage(o, truth, session.log, rec, plan, TRUE, est, metrics)
    return rec, metrics


def build_one_stage(
    truth: Arm, model: Arm, setup: OneStageSetup, backend: Backend | None = None
) -> tuple[TeachingSession, HandPlan]:
    """The session: the operator's plan, the world (``truth``), the operator's hand on the flange, the
    drivers' current sensing and the observer-driven guidance on ``model``."""
    rate = setup.rate
    T0 = truth.fk(truth.home)
    plan = schedule(setup.demo, setup.plate, T0[:3, 3], T0[:3, :3], rate, setup.timing)
    b = backend or Backend()
    if b.hil is not None:
        raise ValueError(
            "one-stage teaching on --backend hil: the hil plant's virtual operator holds the pen at the wrist "
            "sensor, not the handle on the flange; use --backend sim (or two-stage teach on hil)"
        )
    world = teaching_world(model, setup.plate, rate, seed=setup.seed, backend=b.with_truth(truth))
    sim = world.sim
    operator: Hand = PersonHand(len(plan.t))  # hardware: a person guides the arm by its flange
    if sim is not None:
        operator = VirtualOperator(truth, plan, FlangeHand(sim), setup.hand_gains(truth))
    measure = world.torque_sensor(model, b.current_sensing(setup.sensing), seed=setup.seed + 5)
    obs = MomentumObserver(model.description, setup.observer_gain, 1.0 / rate)
    ctrl = ObserverGuidance(model, obs, measure, setup.gains, setup.band, 1.0 / rate)
    return TeachingSession.open(world, ctrl, operator, len(plan.t)), plan


def measure_one_stage(
    truth: Arm,
    model: Arm,
    setup: OneStageSetup,
    session: TeachingSession,
    plan: HandPlan,
    TRUE: FloatArray,
) -> tuple[Recording, dict[str, Any], dict[str, FloatArray]]:
    """The ``one_stage`` recording, the paper's learned-force error, what the demonstration achieved and how
    well the observer estimated the operator (and the estimated wrenches at the tool and the handle)."""
    log = session.log
    k = log.n
    rate = setup.rate
    R = log.diagnostic("residual")
    TM = log.diagnostic("measured_torque")
    hand: VirtualOperator | PersonHand = session.hand  # type: ignore[assignment]
    f_raw = normal_forces(truth, log.q[:k], log.wrench[:k], setup.plate.normal())
    f_learned = _zero_phase(f_raw, rate, setup.filter_hz)
    f_true = log.contact_force[:k].copy()
    err = learned_force_error(f_true, f_learned)
    hand_gains = setup.hand_gains(truth)
    sens = setup.sensing
    params = {
        "stage": "one_stage",
        "arm": truth.description.source,
        "model": model.description.source,
        "demonstration": setup.demo.name,
        "plate": asdict(setup.plate),
        "plate_motion": {"kind": "still"},
        "stage1_gains": {"K": setup.gains.K.tolist(), "Kv": setup.gains.Kv.tolist(), "friction": setup.gains.friction},
        "observer": {"gain": setup.observer_gain, "band": setup.band},
        "current_sensing": {"noise_A": sens.noise, "lsb_A": sens.lsb},
        "hand": asdict(hand_gains),
        "timing": asdict(setup.timing),
        "rate": rate,
        "seed": setup.seed,
        "filter_hz": setup.filter_hz,
    }
    arrays: dict[str, NDArray[Any]] = {
        **session.arrays(),
        "f_contact": f_true,
        "f_learned": f_learned,
        "f_learned_raw": f_raw,
        "q_stage2": log.q[:k].copy(),  # the motion during which the force was learned: the same one here
        "residual": R.copy(),
        "tau_measured": TM.copy(),
        "hand": hand.wrench[:k].copy(),
        "plan_p": plan.p[:k].copy(),
        "plan_w": plan.w[:k].copy(),
        "plan_force": plan.force[:k].copy(),
        "stroke": plan.stroke[:k].copy(),
    }
    rec = Recording("one_stage", rate, arrays, params)
    est = _estimates(model, log.q[:k], log.wrench[:k], R, setup.observer_gain, 1.0 / rate)
    metrics: dict[str, Any] = {
        "mean_relative_error": err["mean_relative"],
        "sum_relative_error": err["sum_relative"],
        "rms_error_N": err["rms"],
        "samples_above_1N": err["samples"],
        **demonstration_metrics(truth, log, plan, hand.wrench[:k]),
        "observer_error_rms_Nm": np.sqrt(np.mean((R[1:k] - TRUE[: k - 1, 0]) ** 2, axis=0)).tolist(),
        "hand_force_estimate_rms_error_N": float(
            np.sqrt(np.mean(np.sum((est["hand"][1:, :3] - hand.wrench[: k - 1, :3]) ** 2, axis=1)))
        ),
        "operator_time_s": rec.duration,
        "session_time_s": rec.duration,
    }
    return rec, metrics, est


def write_one_stage(
    o: Path,
    truth: Arm,
    log: Log,
    rec: Recording,
    plan: HandPlan,
    TRUE: FloatArray,
    est: dict[str, FloatArray],
    metrics: dict[str, Any],
) -> list[str]:
    """``demo.npz``, ``timeseries.csv``, ``metrics.json``, ``one_stage.png`` and ``observer.png`` in ``o``."""
    k = rec.n
    R, TM = rec["residual"], rec["tau_measured"]
    f_learned = rec["f_learned"]
    save(o / "demo.npz", rec)
    extra = {"f_learned": f_learned, "f_learned_raw": rec["f_learned_raw"]}
    extra.update({f"r{i + 1}": R[:k, i] for i in range(6)})
    extra.update({f"tau_ext_true{i + 1}": TRUE[:k, 0, i] for i in range(6)})
    extra.update({f"tau_meas{i + 1}": TM[:k, i] for i in range(6)})
    for name, j in (("F_tool_est", est["tool"]), ("F_hand_est", est["hand"])):
        extra.update({f"{name}_{a}": j[:, i] for i, a in enumerate(("fx", "fy", "fz", "mx", "my", "mz"))})
    cols, data = timeseries(truth, log, x_ref=plan.p[:k], extra=extra)
    write_timeseries(o / "timeseries.csv", cols, data)
    _plot_forces(rec, f_learned, metrics["mean_relative_error"], o / "one_stage.png")
    _plot_observer(log.t[:k], R[:k], TRUE[:k, 0], est["hand"], rec["hand"], o / "observer.png")
    write_json(
        o / "metrics.json",
        {
            **metrics,
            "columns": {
                "f_contact": "true contact force (N)",
                "f_learned": "learned force: the wrist sensor's normal force, filtered (N)",
                "r1..r6": "momentum observer residual (Nm): estimated external joint torque",
                "tau_ext_true1..6": "simulator's true external joint torque (Nm), one tick later than r",
                "F_tool_est_*": "(J_tool^T)^+ r: the external wrench at the tool point, frame 0 (N, Nm)",
                "F_hand_est_*": "the operator's wrench at the handle from r minus the sensor's share (N, Nm)",
            },
            "run": run_info("teach --one-stage", **rec.parameters),
        },
    )
    return [str(o / f) for f in ("demo.npz", "timeseries.csv", "metrics.json", "one_stage.png", "observer.png")]


def _estimates(arm: Arm, Q: FloatArray, W: FloatArray, R: FloatArray, gain: float, dt: float) -> dict[str, FloatArray]:
    """Per tick: the external wrench at the tool point ``(J_t^T)^+ r`` and the operator's wrench at the handle
    ``(J_h^T)^+ (r - filtered J_s^T F_s)`` (frame 0, moments about the point)."""
    m = arm.dynamics.model
    d = m.createData()
    ft, fs = m.getFrameId("tool"), m.getFrameId("ft_sensor")
    comp = ToolCompensation(arm)
    filt = FirstOrder(gain, dt)
    handle = pin.SE3(np.eye(3), np.array([0.0, -HANDLE, 0.0]))
    n = len(Q)
    tool = np.zeros((n, 6))
    hand = np.zeros((n, 6))
    lwa = pin.LOCAL_WORLD_ALIGNED
    for k in range(n):
        q = Q[k]
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        Jt = pin.getFrameJacobian(m, d, ft, lwa)
        Js = pin.getFrameJacobian(m, d, fs, lwa)
        J6 = pin.getJointJacobian(m, d, 6, pin.WORLD)
        oM6 = d.oMi[6]
        p_h = oM6.act(handle).translation
        Jh = J6.copy()
        Jh[:3] = J6[:3] - pin.skew(p_h) @ J6[3:]  # the handle point's linear velocity, axes of frame 0
        s = filt.update(Js.T @ comp.external_frame0(W[k], d.oMf[fs].rotation))
        tool[k] = np.linalg.solve(Jt @ Jt.T + 1e-6 * np.eye(6), Jt @ R[k])
        hand[k] = np.linalg.solve(Jh @ Jh.T + 1e-6 * np.eye(6), Jh @ (R[k] - s))
    return {"tool": tool, "hand": hand}


def demonstration_metrics(arm: Arm, log: Log, plan: HandPlan, hand: FloatArray) -> dict[str, Any]:
    """What the demonstration achieved: the true contact force in strokes against the operator's press force,
    contact in strokes, touch-down peaks, the in-plane path lag behind the operator's plan and the operator's
    peak hand force (the same figures as stage 1's)."""
    k = log.n
    fc = log.contact_force[:k]
    pressing = plan.w[:k] > 0.99
    stroke = plan.stroke[:k] >= 0
    P = arm.fk_batch(log.q[:k])[:, :3, 3]
    lag = np.linalg.norm((P - plan.p[:k]) @ (np.eye(3) - np.outer(plan.normal, plan.normal)), axis=1)
    return {
        "duration": float(log.t[k - 1] - log.t[0]),
        "strokes": int(plan.stroke.max()) + 1,
        "mean_force_in_strokes": float(fc[pressing].mean()) if pressing.any() else 0.0,
        "planned_force": float(plan.force[:k][pressing].mean()) if pressing.any() else 0.0,
        "peak_force": float(fc.max()),
        "contact_fraction_in_strokes": float((fc[pressing] > 0.05).mean()) if pressing.any() else 0.0,
        "contact_outside_strokes": float((fc[~stroke] > 0.05).mean()) if (~stroke).any() else 0.0,
        "hand_path_lag_rms_mm": float(np.sqrt(np.mean(lag**2)) * 1e3),
        "hand_force_peak": float(np.linalg.norm(hand[:, :3], axis=1).max()),
        "hand_force_rms": float(np.sqrt(np.mean(np.sum(hand[:, :3] ** 2, axis=1)))),
    }


def _plot_forces(rec: Recording, f_learned: FloatArray, err: float, path: Path) -> None:
    t = rec["t"]
    fig, ax = plots.figure(2, 1, (10.0, 6.0))
    a = ax[0, 0]
    a.plot(t, rec["f_contact"], "b", lw=1.2, label="true contact force")
    a.plot(t, f_learned, "r--", lw=1.0, label="learned (wrist sensor, same session)")
    a.plot(t, rec["plan_force"] * (rec["plan_w"] > 0.5), "k:", lw=1.0, label="operator's press force (plan)")
    a.set_ylabel("force [N]")
    a.legend(fontsize=8, loc="upper right")
    a.set_title(f"one-stage teaching: learned-force mean relative error {100 * err:.2f}% (> 1 N)")
    b = ax[1, 0]
    b.plot(t, f_learned - rec["f_contact"], "k", lw=0.8)
    b.set_ylabel("learned - true [N]")
    b.set_xlabel("time [s]")
    for x in ax.ravel():
        x.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def _plot_observer(
    t: FloatArray, R: FloatArray, true: FloatArray, hand_est: FloatArray, hand: FloatArray, path: Path
) -> None:
    fig, ax = plots.figure(7, 1, (10.0, 14.0))
    for j in range(6):
        a = ax[j, 0]
        a.plot(t[1:], true[:-1, j], "k", lw=1.3, label="true external torque (simulator)")
        a.plot(t, R[:, j], "r", lw=0.7, label="observer r (identified model, currents)")
        a.set_ylabel(f"joint {j + 1} [Nm]")
        a.grid(True, alpha=0.3)
    ax[0, 0].legend(fontsize=7, loc="upper right")
    ax[0, 0].set_title("momentum observer: estimate against the simulator's true external torque")
    b = ax[6, 0]
    for i, c in enumerate("rgb"):
        b.plot(t, hand[:, i], c, lw=1.2, label=f"operator f{'xyz'[i]} (truth)")
        b.plot(t, hand_est[:, i], c + "--", lw=0.7, label=f"estimate f{'xyz'[i]}")
    b.set_ylabel("hand force [N]")
    b.set_xlabel("time [s]")
    b.legend(fontsize=6, ncol=3)
    b.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


# --- comparison and degradation --------------------------------------------------------------------------------
def two_stage(
    truth: Arm, demo: Demonstration, *, plate: PlateConfig | None = None, K: float = 1.0, seed: int = 0
) -> dict[str, Any]:
    """The paper's pipeline on the same world: stage 1 (:func:`~itech_arm.tasks.two_stage.teach`) and stage 2
    (:func:`~itech_arm.tasks.two_stage.learn`). Both run with the simulated arm's own description as their
    model, the best case for the two-stage pipeline (it has no identified model to lean on)."""
    rec, m1 = teach(truth, TeachSetup(demo, plate=plate or PlateConfig(), seed=seed))
    _, m2 = learn(truth, rec, LearnSetup(K=K, seed=seed + 1))
    return {
        "mean_relative_error": m2["mean_relative_error"],
        "sum_relative_error": m2["sum_relative_error"],
        "rms_error_N": m2["rms_error_N"],
        "contact_fraction_in_strokes": m1["contact_fraction_in_strokes"],
        "mean_force_in_strokes": m1["mean_force_in_strokes"],
        "peak_force": m1["peak_force"],
        "hand_path_lag_rms_mm": m1["hand_path_lag_rms_mm"],
        "hand_force_peak": m1["hand_force_peak"],
        "operator_time_s": rec.duration,
        "session_time_s": 2 * rec.duration,
    }


def with_friction(desc: ArmDescription, scale: float) -> ArmDescription:
    """``desc`` with every joint's Coulomb friction times ``scale`` (a lower-friction drive)."""
    return with_inertial(desc, coulomb=[j.coulomb * scale for j in desc.joints])


def model_error(desc: ArmDescription, inertia: float = 0.0, friction: float = 0.0) -> ArmDescription:
    """``desc`` with link masses, inertias and armatures times ``1 + inertia`` and friction times ``1 +
    friction``: a model that is off by a known amount."""
    s = 1.0 + inertia
    links = tuple(
        Link(lk.name, lk.mass * s, lk.com, tuple(x * s for x in lk.inertia))  # type: ignore[arg-type]
        for lk in desc.links
    )
    f = 1.0 + friction
    return with_inertial(
        desc,
        links,
        armature=desc.armature * s,
        coulomb=[j.coulomb * f for j in desc.joints],
        viscous=[j.viscous * f for j in desc.joints],
    )


_KEYS = (
    "mean_relative_error",
    "contact_fraction_in_strokes",
    "mean_force_in_strokes",
    "peak_force",
    "hand_path_lag_rms_mm",
    "hand_force_peak",
    "operator_time_s",
    "session_time_s",
)


def compare(
    truth: Arm,
    model: Arm,
    demos: list[Demonstration],
    *,
    out: str | Path,
    sensing: CurrentSensing | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Both pipelines on each demonstration; ``compare.json`` and ``compare.png`` in ``out`` (and a one-stage
    run directory per demonstration)."""
    o = prepare_out(out)
    rows = []
    for i, demo in enumerate(demos):
        two = two_stage(truth, demo, seed=10 * i)
        setup = OneStageSetup(demo, sensing=sensing or CurrentSensing(), seed=10 * i)
        _, one = teach_one_stage(truth, model, setup, out=o / f"one_stage_{i}", progress=progress)
        rows.append({"demonstration": demo.name, "two_stage": two, "one_stage": {k: one[k] for k in _KEYS}})
    summary = {"rows": rows, "truth": truth.description.source, "model": model.description.source}
    _plot_compare(rows, o / "compare.png")
    write_json(o / "compare.json", {**summary, "run": run_info("teach --one-stage --compare")})
    return summary


def sweep(
    truth: Arm,
    model: Arm,
    demo: Demonstration,
    *,
    out: str | Path,
    frictions: tuple[float, ...] = (1.0, 0.3, 0.1),
    inertia_errors: tuple[float, ...] = (-0.1, 0.1, 0.2),
    noises: tuple[float, ...] = (0.0, 0.03, 0.1),
    progress: bool = False,
) -> dict[str, Any]:
    """How one-stage teaching degrades: the joints' Coulomb friction (the simulated arm's, scaled: why), then at
    each friction the model's inertia error and the current noise (A). ``sweep.json``, ``sweep.png``."""
    o = prepare_out(out)
    rows = []
    base_sensing = CurrentSensing()
    for fs in frictions:
        world = Arm(with_friction(truth.description, fs))
        mdl = Arm(with_friction(model.description, fs))
        cases: list[tuple[str, float, Arm, CurrentSensing]] = [("identified", 0.0, mdl, base_sensing)]
        cases += [(f"inertia {e:+.0%}", e, Arm(model_error(mdl.description, e)), base_sensing) for e in inertia_errors]
        cases += [(f"noise {x * 1e3:g} mA", 0.0, mdl, replace(base_sensing, noise=x)) for x in noises]
        for label, e, m_arm, sens in cases:
            _, r = teach_one_stage(world, m_arm, OneStageSetup(demo, sensing=sens), progress=progress)
            rows.append(
                {
                    "friction_scale": fs,
                    "case": label,
                    "inertia_error": e,
                    "current_noise_A": sens.noise,
                    **{k: r[k] for k in _KEYS},
                    "observer_error_rms_Nm": r["observer_error_rms_Nm"],
                    "hand_force_estimate_rms_error_N": r["hand_force_estimate_rms_error_N"],
                }
            )
    summary = {"demonstration": demo.name, "rows": rows}
    _plot_sweep(rows, o / "sweep.png")
    write_json(o / "sweep.json", {**summary, "run": run_info("teach --one-stage --sweep")})
    return summary


def _plot_compare(rows: list[dict[str, Any]], path: Path) -> None:
    fig, ax = plots.figure(1, 3, (13.0, 4.0))
    names = [r["demonstration"] for r in rows]
    x = np.arange(len(rows))
    for a, key, scale, label in (
        (ax[0, 0], "mean_relative_error", 100.0, "learned-force error [%]"),
        (ax[0, 1], "contact_fraction_in_strokes", 100.0, "contact in strokes [%]"),
        (ax[0, 2], "hand_path_lag_rms_mm", 1.0, "path lag behind the hand [mm]"),
    ):
        a.bar(x - 0.2, [r["two_stage"][key] * scale for r in rows], 0.4, label="two-stage (paper)")
        a.bar(x + 0.2, [r["one_stage"][key] * scale for r in rows], 0.4, label="one-stage (observer)")
        a.set_xticks(x)
        a.set_xticklabels(names, fontsize=8)
        a.set_ylabel(label)
        a.grid(True, alpha=0.3, axis="y")
    ax[0, 0].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def _plot_sweep(rows: list[dict[str, Any]], path: Path) -> None:
    fig, ax = plots.figure(1, 2, (13.0, 4.5))
    frictions = sorted({r["friction_scale"] for r in rows}, reverse=True)
    cases = list(dict.fromkeys(r["case"] for r in rows))
    x = np.arange(len(cases))
    w = 0.8 / max(1, len(frictions))
    for i, fs in enumerate(frictions):
        rr = {r["case"]: r for r in rows if r["friction_scale"] == fs}
        ax[0, 0].bar(
            x + i * w, [100 * rr[c]["contact_fraction_in_strokes"] for c in cases], w, label=f"friction x{fs:g}"
        )
        ax[0, 1].bar(x + i * w, [rr[c]["hand_path_lag_rms_mm"] for c in cases], w, label=f"friction x{fs:g}")
    for a, lab in ((ax[0, 0], "contact in strokes [%]"), (ax[0, 1], "path lag [mm]")):
        a.set_xticks(x + 0.4 - w / 2)
        a.set_xticklabels(cases, rotation=30, fontsize=7, ha="right")
        a.set_ylabel(lab)
        a.grid(True, alpha=0.3, axis="y")
        a.legend(fontsize=7)
    ax[0, 0].set_title("one-stage teaching: what the demonstration achieved")
    fig.tight_layout()
    save_figure(fig, path)
