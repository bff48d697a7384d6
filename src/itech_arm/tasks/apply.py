"""The application stage: write the taught task on a still or moving plate with adaptive hybrid force/position
control (``itech-arm apply``), and the figures the paper shows (Fig. 9: the reference and the response in the
plate's plane; the normal force against the learned reference).

Every sample of the run counts. Metrics (task frame, SI; the true contact force; "stroke samples" are the taught
task's samples where the reference force exceeds 0.5 N; a "contact" begins where the true force rises above
0.05 N):

* whole run: ``peak_force_N`` (approach, hover, probe, strokes, lifts, retreat), ``inplane_rms_all_mm``,
  ``force_rms_error_all_pct`` (RMS of true force minus the run's reference over every sample, zero reference
  outside strokes, in % of the strokes' mean reference: the strokes' figure beside it, no target of its own),
  ``torque_saturation_s`` (per joint);
* the first touch (``first_touch``): its peak (the largest force in the 0.3 s after the first contact begins),
  the closing speed at it (the tool's normal speed minus the plate's, the tick before), the time the task's
  clock stood still looking for the plate (``approach_s``), and the least peak any controller could reach:
  the impact's at that speed with one control period of reaction (``impact_bound_N``,
  :func:`~itech_arm.control.surface.first_touch_bound`) or the force it is asked to press with in that window,
  whichever is larger (``bound_N``);
* every later contact (touch-downs, and strikes of a hovering pen): the force of each sample of its first
  ``PEAK_WINDOW`` over the reference of the stroke the sample lies in, or between strokes of the stroke it
  leads into (``later_contact_peak_ratio``, the worst);
* strokes: ``inplane_rms_mm``, ``force_rms_error_pct`` (RMS of true force minus reference, in % of the mean
  reference; a stroke that never finds the plate counts fully against it), ``recontact_peak_ratio`` (per stroke,
  the largest force in the 0.3 s after the pen first touches in it, over the stroke's mean reference; the run's
  first touch is not a re-contact: a stroke the task's clock resumes into at that touch counts its 0.3 s from
  the end of the first touch's 0.3 s (a stroke wholly within them has none of its own), the first touch itself
  being judged against its bound),
  ``out_of_contact_pct`` and ``out_of_contact_s``.

``targets`` lists every target with its value and whether it is met; ``targets_met`` is all of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.hybrid import Delays, ForceGains, Hybrid, Phase, condition_reference
from itech_arm.control.reference import TaskReference
from itech_arm.control.surface import ContactModel, first_touch_bound, identify_contact, normal_authority
from itech_arm.robot import Robot
from itech_arm.run import plots
from itech_arm.run.backend import Backend, Opened, open_robot
from itech_arm.run.demo_file import Recording, evenly_sampled, stroke_count
from itech_arm.run.loop import Log, RunStats, run
from itech_arm.run.rundir import prepare_out, run_info, save_figure, write_json
from itech_arm.run.timeseries import kept_on_stop, timeseries, write_timeseries
from itech_arm.sim import PlateConfig, SceneConfig, SimRobot
from itech_arm.sim.bus import BusTiming
from itech_arm.sim.plate import PlateMotion, Sine, motion_from_name, plate_from_parameters
from itech_arm.tasks.ranges import PROBE, PROBE_FORCE, REFERENCE_RATE, SEED, TILT, TILT_RATE

FloatArray = NDArray[np.float64]
STROKE_THRESHOLD = 0.5  # N: a stroke sample's reference force
CONTACT_THRESHOLD = 0.05  # N: the true force of a contact
PEAK_WINDOW = 0.3  # s after a contact begins


def plate_motion(name: str, amplitude: float = 0.030, omega: float = 2.0, phase: float = 0.0) -> PlateMotion:
    """The plate's motion by name (:func:`~itech_arm.sim.plate.motion_from_name`): ``still``, ``sine`` (the
    paper's 30 mm at 2 rad/s by default, starting at its rest position with the given phase of its velocity),
    ``sines`` or the path of a CSV file with columns ``t`` (s) and ``y`` (m) (a recorded motion, replayed); the
    sine's parameters go to the sinusoids only (the CLI always gives them)."""
    if name in ("sine", "sines"):
        return motion_from_name(name, amplitude=amplitude, omega=omega, phase=phase)
    return motion_from_name(name)


def with_probe(
    ref: TaskReference, f_ref: FloatArray, duration: float, force: float, max_rate: float
) -> tuple[TaskReference, FloatArray, NDArray[np.bool_]]:
    """Insert a probe before the first stroke: at the taught touch-down point, hold the pose for ``duration``
    s pressing with ``force`` (N), so that the surface observer has seen the plate before the task writes on it.
    Returns the extended reference, force reference and the mask of the taught samples."""
    dt = float(ref.t[1] - ref.t[0])
    k0 = int(np.argmax(f_ref > STROKE_THRESHOLD))  # the first taught contact
    m = int(round(duration / dt))
    ramp = np.minimum(np.minimum(np.arange(m), np.arange(m)[::-1]) * max_rate * dt, force)
    fx = np.concatenate([f_ref[:k0], ramp, f_ref[k0:]])
    hold = np.repeat(ref.x[k0][None], m, axis=0)
    zeros = np.zeros((m, 6))
    x = np.concatenate([ref.x[:k0], hold, ref.x[k0:]])
    xd = np.concatenate([ref.xd[:k0], zeros, ref.xd[k0:]])
    xdd = np.concatenate([ref.xdd[:k0], zeros, ref.xdd[k0:]])
    q = np.concatenate([ref.q[:k0], np.repeat(ref.q[k0][None], m, axis=0), ref.q[k0:]])
    t = np.arange(len(x)) * dt + ref.t[0]
    task = np.concatenate([np.ones(k0, dtype=bool), np.zeros(m, dtype=bool), np.ones(len(f_ref) - k0, dtype=bool)])
    return TaskReference(t, x, xd, xdd, q), fx, task


@dataclass(frozen=True)
class FirstTouch:
    """What a first touch needs for its bound: the contact (true), and at the touch the tool's effective mass
    (kg) and braking authority (m/s^2) along the normal, the reaction time allowed (s) and the force the touch
    is asked to settle at (N), and the loop's own delays beyond the control period (s: the F/T stream's and the
    commands', with their mean jitter), for the bound at the reaction the loop actually has."""

    contact: ContactModel
    mass: float
    authority: float
    reaction: float
    press: float = 0.0
    delay: float = 0.0


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """``[start, end)`` of every run of True."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def metrics_for(
    t: FloatArray,
    p: FloatArray,
    p_ref: FloatArray,
    f: FloatArray,
    f_ref: FloatArray,
    normal: FloatArray,
    *,
    task: NDArray[np.bool_] | None = None,
    closing_speed: FloatArray | None = None,
    first_touch: FirstTouch | None = None,
    approach_s: float = 0.0,
    saturation_ticks: NDArray[np.int64] | None = None,
    force_rms_target_pct: float = 10.0,
    n_strokes: int | None = None,
) -> dict[str, Any]:
    """The application metrics and targets over every sample (see the module docstring). Per sample: time
    ``t``, tool position ``p`` and its reference ``p_ref`` (m), true contact force ``f`` and reference ``f_ref``
    (N), the plate's true normal (3,) or (N, 3), the taught task's samples ``task`` (False: a probe), the relative
    normal speed of tool and plate ``closing_speed`` (m/s, into the plate positive); ``n_strokes``: the task's
    stroke count to report (:func:`~itech_arm.run.demo_file.stroke_count`; default the runs of stroke
    samples)."""
    n_s = len(t)
    dt = float(np.median(np.diff(t))) if n_s > 1 else 1e-3
    task = np.ones(n_s, dtype=bool) if task is None else task
    s = (f_ref > STROKE_THRESHOLD) & task
    nrm = np.broadcast_to(np.asarray(normal, dtype=np.float64), p.shape)
    diff = p - p_ref
    d = diff - nrm * np.sum(diff * nrm, axis=1, keepdims=True)  # the in-plane part, in the plate's own plane
    d2 = np.sum(d**2, axis=1)
    inplane = float(np.sqrt(np.mean(d2[s]))) if s.any() else 0.0
    mean_ref = float(f_ref[s].mean()) if s.any() else 0.0
    frms = float(np.sqrt(np.mean((f[s] - f_ref[s]) ** 2))) if s.any() else 0.0
    frms_all = float(np.sqrt(np.mean((f - f_ref) ** 2))) if n_s else 0.0
    window = max(1, int(round(PEAK_WINDOW / dt)))
    strokes = _runs(s)
    contacts = _runs(f > CONTACT_THRESHOLD)
    # the reference a later contact's samples are judged against: the mean of the stroke each lies in, between
    # strokes the one it leads into, after the last stroke the last one's
    ref_at = np.full(n_s, mean_ref)
    before = 0
    for a, b in strokes:
        ref_at[before:b] = f_ref[a:b].mean()
        before = b
    if strokes:
        ref_at[before:] = f_ref[strokes[-1][0] : strokes[-1][1]].mean()
    # the run's first touch is judged by its own target (its bound); a stroke that begins inside its window
    # (the task's clock resumes at the touch) has its first touch-down after that window
    first_end = contacts[0][0] + window if contacts else 0
    stroke_peaks = []
    for a, b in strokes:  # the stroke figure: the first touch within each stroke
        touch = np.flatnonzero(f[a:b] > CONTACT_THRESHOLD)
        if len(touch) == 0:
            stroke_peaks.append(float("inf"))
            continue
        i0 = max(a + int(touch[0]), first_end)
        if i0 >= b:  # the whole stroke within the first touch's 0.3 s: that touch, judged by its bound, is its own
            continue
        stroke_peaks.append(float(f[i0 : min(b, i0 + window)].max() / max(f_ref[a:b].mean(), 1e-9)))
    # every contact of the run
    first: dict[str, Any] = {"touched": bool(contacts)}
    later: list[dict[str, float]] = []
    for j, (a, _) in enumerate(contacts):
        peak = float(f[a : a + window].max())
        v = float(closing_speed[max(a - 1, 0)]) if closing_speed is not None else float("nan")
        if j == 0:
            first.update(time_s=float(t[a]), peak_N=peak, closing_speed_mm_s=1e3 * v, approach_s=approach_s)
            if first_touch is not None and math.isfinite(v):
                ft = first_touch
                impact = first_touch_bound(max(v, 0.0), ft.contact, ft.mass, ft.authority, ft.reaction)
                # the least peak: the impact's, or the force the touch is asked to press with, if more
                bound = max(impact, float(f_ref[a : a + window].max()), ft.press)
                first.update(
                    impact_bound_N=impact,
                    bound_N=bound,
                    bound_ratio=peak / bound if bound > 0 else float("inf"),
                    bound_reaction_ms=1e3 * ft.reaction,
                    authority_m_s2=ft.authority,
                    effective_mass_kg=ft.mass,
                )
                if ft.delay > 0.0:  # the least peak at the loop's whole reaction: what no controller can beat there
                    late = first_touch_bound(max(v, 0.0), ft.contact, ft.mass, ft.authority, ft.reaction + ft.delay)
                    first.update(
                        bound_at_delay_N=max(late, float(f_ref[a : a + window].max()), ft.press),
                        bound_at_delay_reaction_ms=1e3 * (ft.reaction + ft.delay),
                    )
            continue
        # each sample of its window over the reference of its own stroke (or, between strokes, of the stroke it
        # leads into): a contact that runs on from a light stroke into a heavier one is not judged by the light one
        ratios = f[a : a + window] / np.maximum(ref_at[a : a + window], 1e-9)
        i = int(np.argmax(ratios))
        later.append(
            {
                "time_s": float(t[a]), "peak_N": peak, "ratio": float(ratios[i]), "closing_mm_s": 1e3 * v,
                "worst_time_s": float(t[a + i]), "worst_N": float(f[a + i]), "reference_N": float(ref_at[a + i]),
            }
        )  # fmt: skip
    worst = max(later, key=lambda c: c["ratio"]) if later else None
    i_peak = int(np.argmax(f)) if n_s else 0
    sat = np.zeros(6, dtype=np.int64) if saturation_ticks is None else np.asarray(saturation_ticks)
    m: dict[str, Any] = {
        "inplane_rms_mm": inplane * 1e3,
        "inplane_rms_all_mm": float(np.sqrt(np.mean(d2))) * 1e3 if n_s else 0.0,
        "force_rms_error_N": frms,
        "mean_reference_N": mean_ref,
        "force_rms_error_pct": 100.0 * frms / mean_ref if mean_ref > 0 else 0.0,
        "force_rms_error_all_N": frms_all,
        "force_rms_error_all_pct": 100.0 * frms_all / mean_ref if mean_ref > 0 else 0.0,
        "recontact_peak_ratio": max(stroke_peaks) if stroke_peaks else 0.0,
        "recontact_peaks": stroke_peaks,
        "out_of_contact_pct": 100.0 * float((f[s] < CONTACT_THRESHOLD).mean()) if s.any() else 0.0,
        "out_of_contact_s": float((f[s] < CONTACT_THRESHOLD).sum()) * dt,
        "strokes": len(strokes) if n_strokes is None else n_strokes,
        "peak_force_N": float(f[i_peak]) if n_s else 0.0,
        "peak_force_time_s": float(t[i_peak]) if n_s else 0.0,
        "first_touch": first,
        "contacts": len(contacts),
        "later_contact_peak_ratio": worst["ratio"] if worst else 0.0,
        "later_contact_worst": worst,
        "torque_saturation_s": (sat * dt).tolist(),
        "duration_s": float(t[-1] - t[0]) + dt if n_s else 0.0,
    }
    m["targets"] = _targets(m, force_rms_target_pct, float(f_ref[s].max()) if s.any() else 0.0)
    m["targets_met"] = all(v["met"] for v in m["targets"].values())
    return m


def _targets(m: dict[str, Any], force_rms_pct: float, largest_ref: float) -> dict[str, dict[str, Any]]:
    """Every target of the application stage, its value and whether it is met."""
    ft = m["first_touch"]
    peak_first = ft.get("peak_N", float("inf")) if ft["touched"] else float("inf")
    rows: list[tuple[str, float, float]] = [
        ("inplane_rms_mm", m["inplane_rms_mm"], 1.0),
        ("force_rms_error_pct", m["force_rms_error_pct"], force_rms_pct),
        ("recontact_peak_ratio", m["recontact_peak_ratio"], 2.0),
        ("later_contact_peak_ratio", m["later_contact_peak_ratio"], 2.0),
        ("first_touch_peak_N", peak_first, 10.0),
        ("first_touch_bound_ratio", ft.get("bound_ratio", float("inf")) if ft["touched"] else float("inf"), 1.5),
        ("approach_s", ft.get("approach_s", float("inf")) if ft["touched"] else float("inf"), 10.0),
        # no contact anywhere above the first touch's limit or twice the largest stroke reference
        ("peak_force_N", m["peak_force_N"], max(10.0, 2.0 * largest_ref)),
    ]
    return {name: {"value": v, "limit": lim, "met": bool(v <= lim)} for name, v, lim in rows}


def missed_targets(m: dict[str, Any]) -> list[str]:
    """The names of the targets a run missed."""
    return [name for name, v in m["targets"].items() if not v["met"]]


REFERENCE_UPDATES = ("predict", "eq38")


@dataclass(frozen=True)
class ApplySetup:
    """The application stage's run: the plate's motion along its normal (the paper's 30 mm at 2 rad/s by
    default; :func:`plate_motion` names them), the probe before the first stroke (s; 0: none) and its press (N),
    how the reference between letters follows the plate (``predict``: the surface observer; ``eq38``: the
    paper's update), the normal axis's gains, the learned reference's largest rate of change (N/s), the plate's
    tilt about its vertical axis (rad) and its tilting rate during the task (rad/s, up to 20 deg), whether the
    controller estimates the normal from the force direction, the loop's timing (None: the recording's rate, no
    delays), the simulator's seed (sensor noise, jitter) and whether the controller re-measures the wrist
    sensor's zero whenever the pen hangs free (:class:`~itech_arm.control.compensation.SensorRebias`). Checked
    when made."""

    plate: PlateMotion = field(default_factory=Sine)
    probe: float = 0.0
    probe_force: float = 2.5
    reference_update: str = "predict"
    force: ForceGains = field(default_factory=ForceGains)
    reference_rate: float = 25.0
    tilt: float = 0.0
    tilt_rate: float = 0.0
    estimate_normal: bool = False
    bus: BusTiming | None = None
    seed: int = 2
    rebias: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.plate, PlateMotion):
            raise ValueError(f"the plate's motion must be a plate motion, got {type(self.plate).__name__}")
        PROBE.check(self.probe, "the probe")
        PROBE_FORCE.check(self.probe_force, "the probe's press force")
        if self.reference_update not in REFERENCE_UPDATES:
            raise ValueError(
                f"the reference update must be {' or '.join(REFERENCE_UPDATES)}, got {self.reference_update!r}"
            )
        REFERENCE_RATE.check(self.reference_rate, "the learned force's rate limit")
        TILT.check(math.degrees(self.tilt) if math.isfinite(self.tilt) else self.tilt, "the plate's tilt")
        TILT_RATE.check(
            math.degrees(self.tilt_rate) if math.isfinite(self.tilt_rate) else self.tilt_rate, "the plate's tilt rate"
        )
        SEED.check(self.seed, "the simulator's seed")


@dataclass
class _Application:
    """What :func:`build` makes of a setup: the robot from the backend (the simulator behind the bus model
    unless the loop is ideal, or the real arm), the simulator where there is one (evaluation only), the
    controller and what the measurement needs."""

    opened: Opened
    sim: SimRobot | None
    robot: Robot
    controller: Hybrid
    reference: TaskReference
    f_ref: FloatArray
    task: NDArray[np.bool_]
    contact: ContactModel
    plate: PlateConfig
    plate_run: PlateConfig
    timing: BusTiming
    ticks: int
    strokes: int


def build(arm: Arm, learned: Recording, setup: ApplySetup, backend: Backend | None = None) -> _Application:
    """The robot from ``backend`` (default: the simulated plate and arm behind the bus; the wrist sensor tared),
    and the hybrid controller on the learned task: the contact identified from the learning run, the reference
    conditioned and (with a probe) extended."""
    if learned.kind not in ("stage2", "one_stage") or "f_learned" not in learned:
        raise ValueError("apply needs a learned recording (the output of learn, or of one-stage teaching)")
    rate = learned.rate
    pc = plate_from_parameters(learned.parameters)
    ref = TaskReference.from_joints(arm, learned["t"], learned["q"], learned["qd"])
    q_id = learned["q_stage2"] if "q_stage2" in learned else learned["q"]
    f_id = learned["f_learned_raw"] if "f_learned_raw" in learned else learned["f_learned"]
    contact = identify_contact(arm, learned["t"], q_id, f_id, pc.normal())
    f_ref = condition_reference(learned["f_learned"], rate, setup.reference_rate)
    task = np.ones(learned.n, dtype=bool)  # the samples of the taught task (False: the probe)
    if setup.probe > 0:
        ref, f_ref, task = with_probe(ref, f_ref, setup.probe, setup.probe_force, setup.reference_rate)
    pc_run = replace(
        pc, tilt=(pc.tilt[0] + setup.tilt, pc.tilt[1]), tilt_rate=setup.tilt_rate, tilt_max=math.radians(20.0)
    )
    scene = SceneConfig(plate=pc_run)
    timing = setup.bus or BusTiming(rate=rate)
    opened = open_robot(
        backend, arm, scene, rate=rate, q0=learned["q"][0], plate_motion=setup.plate, seed=setup.seed, bus=timing,
        physics_rate=1.0 / scene.timestep, label="apply",
    )  # fmt: skip
    robot, sim = opened.robot, opened.sim
    gains = setup.force
    if opened.timing is not None:  # on hardware: the loop's delays as the robot measured them
        timing = opened.timing
    delays = loop_delays(timing, physics_step=scene.timestep if opened.has_truth else 0.0)
    ticks = int(math.ceil((float(ref.t[-1] - ref.t[0]) + gains.approach_timeout) / robot.dt)) + 2
    ctrl = Hybrid(
        arm,
        ref,
        f_ref,
        contact,
        force=gains,
        reference_update=setup.reference_update,
        estimate_normal=setup.estimate_normal,
        delays=delays,
        rebias=setup.rebias,
        dt=robot.dt,
    )
    return _Application(
        opened, sim, robot, ctrl, ref, f_ref, task, contact, pc, pc_run, timing, ticks, stroke_count(learned)
    )


def loop_delays(timing: BusTiming, physics_step: float = 0.0) -> Delays:
    """The delays the hybrid controller accounts for (s), from the loop's ``timing`` (each delay counted with half
    the jitter): the wrist sensor's reading older than the encoders' state by the sensor's delay less the
    encoders' (with the simulated sensor's own ``physics_step``), the command acting the encoders' and the
    command's delay after the state it was computed from.

    >>> loop_delays(BusTiming(rate=125.0, ft_delay=0.004, command_delay=0.003, encoder_delay=0.002, jitter=0.001))
    Delays(sensor=0.0025, command=0.0055)
    """
    return Delays(
        sensor=physics_step + max(timing.ft_delay + timing.jitter / 2 - timing.encoder_delay, 0.0),
        command=timing.encoder_delay + timing.command_delay + timing.jitter / 2,
    )


@dataclass
class _Truth:
    """Simulator truth per tick, for evaluation only: the plate's normal and its normal rate (m/s)."""

    normal: FloatArray
    plate_rate: FloatArray


def _run(
    a: _Application, setup: ApplySetup, progress: bool, realtime: bool, out: Path | None = None
) -> tuple[Log, _Truth, RunStats]:
    """The loop, until the task's clock reaches the end of the reference (or the approach times out); stopped
    before it (an emergency stop, Ctrl-C), what it recorded is kept in ``out``
    (:func:`~itech_arm.run.timeseries.kept_on_stop`)."""
    sim, ctrl, motion = a.sim, a.controller, setup.plate
    log = Log.allocate(a.ticks)
    truth = _Truth(np.zeros((a.ticks, 3)), np.zeros(a.ticks))
    # hardware: the plate is where it was taught, its motion unknown (the task's figures say so)
    fixed_normal = a.plate_run.normal() if sim is None else sim.plate_normal() if setup.tilt_rate == 0.0 else None

    def after(k: int, _s: Any, _c: Any) -> None:  # simulator truth, for evaluation only
        truth.normal[k] = fixed_normal if fixed_normal is not None or sim is None else sim.plate_normal()
        truth.plate_rate[k] = motion.state(sim.t)[1] if sim is not None else 0.0

    with kept_on_stop(out, ctrl.arm, log, "apply", plate=motion.describe()), a.opened:
        stats = run(
            a.robot,
            ctrl,
            a.ticks,
            log=log,
            after=after,
            stop=lambda _k, _s: ctrl.finished,
            progress=progress,
            realtime=realtime,
            label=f"apply ({motion.describe()['kind']} plate)",
        )
    a.opened.sensed_truth(ctrl.arm, log, a.plate_run.normal())  # hardware: the force figures are the sensor's
    k = log.n
    if a.opened.hil is not None and k > 1:  # the hil plant's plate: its normal rate from its true displacement
        truth.plate_rate[:k] = np.gradient(log.plate_y[:k], log.t[:k])
    return log.trimmed(), _Truth(truth.normal[:k], truth.plate_rate[:k]), stats


def measure(
    arm: Arm,
    a: _Application,
    setup: ApplySetup,
    log: Log,
    truth: _Truth,
    stats: RunStats,
    backend: Backend | None = None,
) -> dict[str, Any]:
    """The metrics of a run (the module docstring) and its record: the plate, the bus, the contact identified
    against the true one, the surface observer's state."""
    ctrl, pc = a.controller, a.plate
    idx = log.diagnostic("reference_index").astype(np.int64)
    normal = truth.normal
    P = arm.fk_batch(log.q)[:, :3, 3]
    V = np.asarray(np.gradient(P, log.t, axis=0), dtype=np.float64) if log.n > 1 else np.zeros_like(P)
    closing = np.sum(V * normal, axis=1) - truth.plate_rate
    first_touch = None
    touched = np.flatnonzero(log.contact_force > CONTACT_THRESHOLD)
    if len(touched):
        i0 = max(int(touched[0]) - 1, 0)
        mass, authority = normal_authority(arm, log.q[i0], normal[i0])
        tm = a.timing
        first_touch = FirstTouch(
            ContactModel(pc.stiffness, pc.damping, 0.0), mass, authority, a.robot.dt, ctrl.touch_force,
            delay=tm.ft_delay + tm.command_delay + tm.jitter,
        )  # fmt: skip
    approach = 0.0
    if math.isfinite(ctrl.approach_start):
        end = ctrl.first_touch_time if math.isfinite(ctrl.first_touch_time) else log.t[-1]
        approach = end - ctrl.approach_start
    kind = setup.plate.describe()["kind"]
    m = metrics_for(
        log.t,
        P,
        a.reference.x[idx, :3],
        log.contact_force,
        a.f_ref[idx],
        normal,
        task=a.task[idx],
        closing_speed=closing,
        first_touch=first_touch,
        approach_s=float(approach),
        saturation_ticks=ctrl.saturation.torque,
        force_rms_target_pct=10.0 if kind in ("still", "sine") else 15.0,
        n_strokes=a.strokes,
    )
    ob = ctrl.observer
    m.update(
        {
            "plate": setup.plate.describe(),
            "reference_update": setup.reference_update,
            "probe_s": setup.probe,
            "tilt_deg": math.degrees(setup.tilt),
            "tilt_rate_deg_s": math.degrees(setup.tilt_rate),
            "estimate_normal": setup.estimate_normal,
            "normal_error_deg_final": float(np.degrees(np.arccos(np.clip(ctrl.normal @ normal[-1], -1.0, 1.0)))),
            "bus": a.timing.as_dict(),
            "gains": {  # the laws' natural frequencies (rad/s) as asked and as the loop's reach kept them
                "force_omega": ctrl.gains.omega,
                "position_omega": ctrl.position_gains.omega_p,
                "orientation_omega": ctrl.position_gains.omega_o,
                "rate_limited": ctrl.gains != ctrl.gains_asked[0] or ctrl.position_gains != ctrl.gains_asked[1],
            },
            "contact_identified": {"stiffness": a.contact.stiffness, "damping": a.contact.damping, "y0": a.contact.y0},
            "contact_true": {
                "stiffness": pc.stiffness,
                "damping": pc.damping,
                "surface_mass": pc.surface_mass,
                "physics_step_ms": 1e3 * a.sim.scene.timestep if a.sim is not None else None,
            },
            "surface_observer": {
                "omega": ob.omega,
                "residual_um": ob.residual * 1e6,
                "confident": ob.confident,
                "mode": ob.mode,
                "fallbacks": ob.fallbacks,
            },
            "sensor_rebias": {
                "on": ctrl.rebias is not None,
                "free_moments": ctrl.rebias.moments if ctrl.rebias is not None else 0,
                "offset_N": float(np.linalg.norm(ctrl.rebias.offset[:3])) if ctrl.rebias is not None else 0.0,
            },
            "torque_saturated_ticks": ctrl.saturation.torque.tolist(),
            "realtime_factor": stats.realtime_factor,
            "tare": a.opened.tare.as_dict() if a.opened.tare is not None else None,
            "backend": (backend or Backend()).as_dict(),
            "truth_missing": a.opened.missing("contact_force", "plate", "tool_pose"),
            "line": a.opened.line_figures(),
        }
    )
    return m


COLUMNS = {
    "f_ref": "the learned reference in use that tick (N)",
    "f_measured": "the controller's normal force from the wrist sensor (N)",
    "f_command": "the force the force law aimed at (N; 0 under position control)",
    "phase": "0 hover, 1 approach (the task's clock stopped), 2 contact",
    "surface_model": "where the surface estimate comes from: 0 nothing yet, 1 the tracker, 2 the model",
    "task": "1 taught task, 0 probe",
    "closing_speed": "true normal speed of the tool into the plate, relative to it (m/s)",
}


def write(
    o: Path,
    arm: Arm,
    a: _Application,
    setup: ApplySetup,
    log: Log,
    truth: _Truth,
    m: dict[str, Any],
    learned: Recording,
) -> list[str]:
    """timeseries.csv, metrics.json, fig9.png and force.png into ``o``; returns their paths."""
    idx = log.diagnostic("reference_index").astype(np.int64)
    P = arm.fk_batch(log.q)[:, :3, 3]
    P_ref = a.reference.x[idx, :3]
    f_ref, task = a.f_ref[idx], a.task[idx]
    V = np.asarray(np.gradient(P, log.t, axis=0), dtype=np.float64) if log.n > 1 else np.zeros_like(P)
    cols, data = timeseries(
        arm,
        log,
        q_ref=a.reference.q[idx],
        x_ref=P_ref,
        extra={
            "f_ref": f_ref,
            "f_measured": log.diagnostic("f_measured"),
            "f_command": log.diagnostic("f_command"),
            "force_mode": log.diagnostic("force_mode"),
            "phase": log.diagnostic("phase"),
            "surface_estimate": log.diagnostic("surface"),
            "surface_model": log.diagnostic("surface_model"),
            "task": task.astype(np.float64),
            "closing_speed": np.sum(V * truth.normal, axis=1) - truth.plate_rate,
        },
    )
    write_timeseries(o / "timeseries.csv", cols, data)
    _plot_fig9(P, P_ref, log.contact_force, f_ref, task, o / "fig9.png", m)
    _plot_force(log, f_ref, o / "force.png", m)
    run_record = run_info(
        "apply",
        plate_motion=setup.plate.describe(),
        reference_update=setup.reference_update,
        bus=a.timing.as_dict(),
        learned=learned.parameters,
    )
    write_json(o / "metrics.json", {**m, "columns": COLUMNS, "run": run_record})
    return [str(o / f) for f in ("timeseries.csv", "metrics.json", "fig9.png", "force.png")]


def apply(
    arm: Arm,
    learned: Recording,
    setup: ApplySetup | None = None,
    *,
    out: str | Path | None = None,
    progress: bool = False,
    realtime: bool = False,
    backend: Backend | None = None,
) -> dict[str, Any]:
    """Write the taught task with hybrid control as ``setup`` says (:class:`ApplySetup`; its defaults: the
    paper's moving plate, no probe): build -> run -> measure -> write. Returns the metrics and, with ``out``,
    writes timeseries.csv (``x z x_ref z_ref f_ref f_contact`` among the standard columns), metrics.json,
    fig9.png (the plate plane) and force.png.

    With a tilt the controller is told the taught normal, and with ``estimate_normal`` it estimates the normal
    from the measured force direction; behind a bus it is told the nominal delays
    (:class:`~itech_arm.sim.bus.Bus`). ``backend`` says what robot answers (:mod:`itech_arm.run.backend`;
    default: the simulator with realistic sensing); without a simulator the force figures are the wrist
    sensor's and ``truth_missing`` says what is missing."""
    setup = setup or ApplySetup()
    o = prepare_out(out) if out is not None else None  # checked before the run
    learned = evenly_sampled(learned)  # (a hardware recording saved before it was put on its rate's ticks)
    a = build(arm, learned, setup, backend)
    log, truth, stats = _run(a, setup, progress, realtime, o)
    m = measure(arm, a, setup, log, truth, stats, backend)
    if o is not None:
        m["files"] = write(o, arm, a, setup, log, truth, m, learned)
    return m


def _plot_fig9(
    P: FloatArray,
    P_ref: FloatArray,
    f: FloatArray,
    f_ref: FloatArray,
    task: NDArray[np.bool_],
    path: Path,
    m: dict[str, Any],
) -> None:
    fig, ax = plots.figure(1, 1, (9.0, 5.0))
    a = ax[0, 0]
    ink_ref = (f_ref > STROKE_THRESHOLD) & task
    a.plot(
        np.where(ink_ref, P_ref[:, 2], np.nan) * 1e3,
        np.where(ink_ref, P_ref[:, 0], np.nan) * 1e3,
        color="0.65",
        lw=3.0,
        label="reference (taught strokes)",
    )
    ink = (f > CONTACT_THRESHOLD) & task
    a.plot(
        np.where(ink, P[:, 2], np.nan) * 1e3,
        np.where(ink, P[:, 0], np.nan) * 1e3,
        "b",
        lw=1.0,
        label="response (in contact, task)",
    )
    probe = (f > CONTACT_THRESHOLD) & ~task
    if probe.any():
        a.plot(
            P[probe, 2] * 1e3,
            P[probe, 0] * 1e3,
            "o",
            color="darkorange",
            ms=5,
            mfc="none",
            label="probe (in contact, before the task)",
        )
    ft = m["first_touch"]
    if ft.get("touched"):
        i = int(np.argmax(f > CONTACT_THRESHOLD))
        a.plot(P[i, 2] * 1e3, P[i, 0] * 1e3, "rx", ms=9, mew=2, label=f"first touch ({ft['peak_N']:.1f} N)")
    a.set_xlabel("Z position [mm]")
    a.set_ylabel("X position [mm]")
    a.invert_yaxis()
    plots.equal_axes(a, min_span=20.0)
    a.grid(True, alpha=0.3)
    a.legend(fontsize=8)
    a.set_title(
        f"hybrid control, plate {m['plate']['kind']}: strokes in-plane RMS {m['inplane_rms_mm']:.3f} mm, "
        f"force RMS {m['force_rms_error_pct']:.1f}%; whole run in-plane {m['inplane_rms_all_mm']:.2f} mm, "
        f"force RMS {m['force_rms_error_all_pct']:.1f}%",
        fontsize=9,
    )
    fig.tight_layout()
    save_figure(fig, path)


def _plot_force(log: Log, f_ref: FloatArray, path: Path, m: dict[str, Any]) -> None:
    t, f = log.t, log.contact_force
    fig, ax = plots.figure(2, 1, (10.0, 6.5))
    a = ax[0, 0]
    a.plot(t, f_ref, "k", lw=1.2, label="learned reference")
    a.plot(t, f, "r", lw=0.8, label="true contact force")
    mode = log.diagnostic("force_mode")
    a.fill_between(t, 0, np.where(mode > 0, 0.3, 0.0), color="0.85", label="force control (S'22 = 1)")
    waiting = log.diagnostic("phase") != int(Phase.CONTACT)
    a.fill_between(t, 0, np.where(waiting, -0.3, 0.0), color="lightblue", label="plate unknown (hover, approach)")
    a.plot(m["peak_force_time_s"], m["peak_force_N"], "kv", ms=7, label=f"whole-run peak {m['peak_force_N']:.1f} N")
    ft = m["first_touch"]
    if ft.get("touched"):
        a.plot(
            ft["time_s"],
            ft["peak_N"],
            "bo",
            mfc="none",
            ms=8,
            label=f"first touch {ft['peak_N']:.1f} N at {ft['closing_speed_mm_s']:.0f} mm/s "
            f"(bound {ft.get('bound_N', float('nan')):.1f} N)",
        )
    a.set_ylabel("normal force [N]")
    a.legend(fontsize=7, loc="upper right")
    a.set_title(
        f"whole run: peak {m['peak_force_N']:.1f} N, worst later contact {m['later_contact_peak_ratio']:.2f}x; "
        f"strokes: re-contact {m['recontact_peak_ratio']:.2f}x, out of contact {m['out_of_contact_pct']:.1f}%",
        fontsize=9,
    )
    b = ax[1, 0]
    b.plot(t, log.plate_y * 1e3, "k", lw=1.0, label="plate (true)")
    b.plot(t, log.diagnostic("surface") * 1e3, "g--", lw=1.0, label="surface estimate (controller)")
    b.set_ylabel("plate displacement [mm]")
    b.set_xlabel("time [s]")
    b.legend(fontsize=8)
    for x in ax.ravel():
        x.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)
