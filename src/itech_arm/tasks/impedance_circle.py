"""``itech-arm impedance``: the paper's impedance study (Section 5.2, Fig. 11-12): a circle drawn on a plate
that starts and stops moving sinusoidally along its normal, under first-order impedance control (Eq. 39-41).

The reference is a circle in the plate's plane (radius, period and centre configurable), the pen held normal
to the plate, its reference depth ``press_depth`` behind the plate's rest surface; the controller is stiff in the
plane and a soft first-order impedance along the normal, so the pen follows the plate while it draws. Reported:
the RMS position error between the circle and the pen over time (Fig. 12), in the plate's plane and in 3-D.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.checks import Range
from itech_arm.control.impedance import Impedance, ImpedanceGains, within_reach
from itech_arm.control.surface import ContactModel
from itech_arm.control.task_space import TaskSpace
from itech_arm.kinematics.euler import zyx_from_matrix
from itech_arm.run import plots
from itech_arm.run.backend import Backend, Opened, open_robot
from itech_arm.run.loop import Log, run
from itech_arm.run.rundir import prepare_out, run_info, save_figure, write_json
from itech_arm.run.timeseries import kept_on_stop, timeseries, write_timeseries
from itech_arm.sim import PlateConfig, SceneConfig, SimRobot
from itech_arm.sim.bus import BusTiming
from itech_arm.sim.plate import PlateMotion, motion_from_name
from itech_arm.tasks.ranges import (
    CIRCLE_PERIOD,
    CIRCLE_RADIUS,
    CONTACT_DAMPING,
    CONTACT_STIFFNESS,
    DESIRED_DAMPING,
    DESIRED_STIFFNESS,
    IMPEDANCE_DURATION,
    RATE,
)
from itech_arm.trajectory.profiles import quintic

FloatArray = NDArray[np.float64]


def circle_reference(
    plate: PlateConfig,
    R_tool: FloatArray,
    radius: float,
    period: float,
    start: float,
    press_depth: float,
    approach: float = 1.0,
) -> Any:
    """``t -> (x_ref, x_dot_ref)`` (frame 0, [p; ZYX]): approach the circle's start point (from ``approach`` m
    in front of it... in ``start`` s), press to ``press_depth`` behind the rest surface, then go round."""
    Rp = plate.rotation()
    right, up, n = Rp[:, 2], -Rp[:, 0], Rp[:, 1]
    c = np.asarray(plate.center)
    phi = zyx_from_matrix(R_tool)
    w = 2 * math.pi / period
    p_start = c + radius * right
    depth0 = -0.004  # start 4 mm in front of the plate

    def ref(t: float) -> tuple[FloatArray, FloatArray]:
        x = np.empty(6)
        xd = np.zeros(6)
        x[3:] = phi
        if t < start:
            s, sd, _ = quintic(0.0, 1.0, start, t)
            d = depth0 + (press_depth - depth0) * float(s)
            x[:3] = p_start + d * n
            xd[:3] = (press_depth - depth0) * float(sd) * n
            return x, xd
        a = w * (t - start)
        x[:3] = c + radius * (math.cos(a) * right + math.sin(a) * up) + press_depth * n
        xd[:3] = radius * w * (-math.sin(a) * right + math.cos(a) * up)
        return x, xd

    return ref, p_start + depth0 * n


RADIUS, PERIOD, DURATION = CIRCLE_RADIUS, CIRCLE_PERIOD, IMPEDANCE_DURATION  # (tasks/ranges.py: the CLI's too)
DEPTH = Range(0.0, 0.1, "m")
RMS_TARGET_MM = 2.0  # the circle's in-plane RMS error after the first second (mm): Fig. 12's "small"
OUT_OF_CONTACT_TARGET_PCT = 5.0  # the circle is drawn on the plate: out of contact after the first second (%)


def circle_missed(m: dict[str, Any]) -> list[str]:
    """The circle's targets a run's metrics ``m`` miss: the RMS error after the first second (``RMS_TARGET_MM``)
    and the time out of contact after it (``OUT_OF_CONTACT_TARGET_PCT``: an RMS error alone does not say whether
    the pen stayed on the plate; a slow loop's circle once met it 2 mm at 23.5% contact). A NaN misses.

    >>> circle_missed({"rms_error_mm": 0.86, "contact_fraction": 0.995})
    []
    >>> circle_missed({"rms_error_mm": 0.64, "contact_fraction": 0.239})
    ['out of contact after 1 s (target 5%)']
    """
    missed = []
    if not m["rms_error_mm"] <= RMS_TARGET_MM:
        missed.append(f"RMS error after 1 s (target {RMS_TARGET_MM:g} mm)")
    if not 100.0 * (1.0 - m["contact_fraction"]) <= OUT_OF_CONTACT_TARGET_PCT:
        missed.append(f"out of contact after 1 s (target {OUT_OF_CONTACT_TARGET_PCT:g}%)")
    return missed


@dataclass(frozen=True)
class CircleSetup:
    """The impedance study: the plate's motion (``still`` or ``sine``, with its amplitude (m) and frequency
    (rad/s) between ``plate_start`` and ``plate_stop`` s), the circle's radius (m) and period (s), the run's
    length (s), the desired normal stiffness (N/m) and damping (N s/m) of the first-order impedance, the pen's
    reference depth behind the plate's rest surface (m) and the control rate (Hz); ``bus``: the simulator's
    bus model (delays, at the control rate). Checked when made."""

    plate: str = "sine"
    radius: float = 0.04
    period: float = 4.0
    duration: float = 16.0
    plate_start: float = 4.0
    plate_stop: float = 12.0
    amplitude: float = 0.030
    omega: float = 2.0
    stiffness: float = 80.0
    damping: float = 40.0
    press_depth: float = 0.040
    rate: float = 1000.0
    bus: BusTiming | None = None  # the simulator's bus model (its rate is the control rate); None: none
    # the plate's stiffness (N/m) and damping (N s/m) the controller assumes behind a slow or delayed loop: nominal
    # figures the user gives (what the pen presses on), never read from the simulator; the scene's plate has its own
    plate_stiffness: float = 10_000.0
    plate_damping: float = 100.0

    def __post_init__(self) -> None:
        if self.plate not in ("still", "sine"):
            raise ValueError(f"the impedance study's plate is still or sine, got {self.plate!r}")
        if self.bus is not None and self.bus.rate != self.rate:
            raise ValueError(f"the bus runs at the control rate ({self.rate:g} Hz), got {self.bus.rate:g} Hz")
        RADIUS.check(self.radius, "circle radius")
        PERIOD.check(self.period, "circle period")
        DURATION.check(self.duration, "run length")
        DESIRED_STIFFNESS.check(self.stiffness, "desired normal stiffness")
        DESIRED_DAMPING.check(self.damping, "desired normal damping")
        CONTACT_STIFFNESS.check(self.plate_stiffness, "assumed plate stiffness")
        CONTACT_DAMPING.check(self.plate_damping, "assumed plate damping")
        DEPTH.check(self.press_depth, "pen depth behind the plate")
        RATE.check(self.rate, "control rate")
        self.motion()  # the plate motion's own checks

    def motion(self) -> PlateMotion:
        """The plate's motion along its normal."""
        if self.plate == "still":
            return motion_from_name("still")
        return motion_from_name(
            "sine", amplitude=self.amplitude, omega=self.omega, start=self.plate_start, stop=self.plate_stop
        )


def impedance_run(
    arm: Arm,
    setup: CircleSetup | None = None,
    *,
    out: str | Path | None = None,
    progress: bool = False,
    realtime: bool = False,
    backend: Backend | None = None,
) -> dict[str, Any]:
    """Draw the circle on the plate under impedance control on ``backend`` (the wrist sensor tared first, the
    pen free); return the metrics (and write the run directory: ``timeseries.csv``, ``metrics.json``,
    ``fig11.png``, ``fig12.png``)."""
    setup = setup or CircleSetup()
    o = prepare_out(out) if out is not None else None
    pc = PlateConfig()
    opened, ctrl, ref = build_circle(arm, setup, pc, backend)
    n = int(round(setup.duration * setup.rate))
    log = Log.allocate(n)
    with kept_on_stop(o, arm, log, "impedance", plate=setup.plate), opened:  # (the arm held before a stop's files)
        label = f"impedance ({setup.plate} plate)"
        stats = run(opened.robot, ctrl, n, log=log, progress=progress, realtime=realtime, label=label)
    opened.sensed_truth(arm, log, pc.normal())  # hardware: the force figures are the sensor's
    m, X_ref, extra = measure_circle(arm, setup, pc, log, ref)
    m["torque_saturated_ticks"] = ctrl.saturation.torque.tolist()
    m["realtime_factor"] = stats.realtime_factor
    m["tare"] = opened.tare.as_dict() if opened.tare is not None else None
    m["backend"] = (backend or Backend()).as_dict()
    m["truth_missing"] = opened.missing("contact_force", "plate", "tool_pose")
    m["line"] = opened.line_figures()
    if o is not None:
        m["files"] = write_circle(o, arm, setup, log, X_ref, extra, m)
    return m


def build_circle(
    arm: Arm, setup: CircleSetup, pc: PlateConfig, backend: Backend | None = None
) -> tuple[Opened, Impedance, Any]:
    """The world from ``backend`` (the pen in front of the circle's start on the plate, which moves; the sensor
    tared) and Eq. 41 with the modified references of Fig. 10, compliant along the plate normal."""
    R_tool = arm.fk(arm.home)[:3, :3]
    ref, p0 = circle_reference(pc, R_tool, setup.radius, setup.period, 1.0, setup.press_depth)
    T0 = np.eye(4)
    T0[:3, :3], T0[:3, 3] = R_tool, p0
    q0 = arm.ik(T0)
    scene = SceneConfig(plate=pc)
    bus = setup.bus or BusTiming(rate=setup.rate)
    opened = open_robot(
        backend, arm, scene, rate=setup.rate, q0=q0, plate_motion=setup.motion(), bus=bus,
        physics_rate=1.0 / scene.timestep, label="impedance",
    )  # fmt: skip
    gains = ImpedanceGains.compliant_along(1, setup.stiffness, setup.damping)
    timing = opened.timing or bus  # (hardware: the robot's measured delays; None if told nothing)
    if timing.ideal:  # the 1 kHz loop without delay: Eq. 41 as it was
        return opened, Impedance(arm, ref, gains), ref
    # a slower loop or a delay (docs/hardware.md, section 9): the gains kept within the loop's reach on the arm's
    # own task-space mass (its coupling counted), the contact loop's against the plate's stiffness (a user knows
    # roughly what the pen presses on), and the command delay predicted across: the joints over the torques in
    # flight, the contact force over the surface the observer sees in the encoders and the sensor; the arm's own
    # mass fed forward and the pen damped on the surface. (A joint predictor alone, without the contact's force
    # and with the 1 kHz gains, made the circle worse: 100 Hz, 10 ms: 6.5 -> 7.2 mm.)
    dt = opened.robot.dt
    mobility = np.linalg.inv(TaskSpace(arm).operational_inertia(q0))
    gains = within_reach(gains, mobility, dt, setup.plate_stiffness)
    sim = opened.sim
    filter_hz = sim.sensor_config.filter_hz if isinstance(sim, SimRobot) else None
    lag = 1.0 / (2.0 * math.pi * filter_hz) if filter_hz else 0.0  # the Net F/T's low-pass (hardware: measured)
    delay = timing.encoder_delay + timing.command_delay + timing.jitter / 2
    age = timing.ft_delay + timing.jitter / 2 + lag
    n = pc.normal()  # the plate's geometry as the reference knows it: its rest surface through its centre
    contact = ContactModel(
        setup.plate_stiffness,
        setup.plate_damping,
        float(n @ np.asarray(pc.center)),
        (float(n[0]), float(n[1]), float(n[2])),
    )
    ctrl = Impedance(arm, ref, gains, predict=(dt, delay, age, dt / 2), contact=(1, contact))
    return opened, ctrl, ref


def measure_circle(
    arm: Arm, setup: CircleSetup, pc: PlateConfig, log: Log, ref: Any
) -> tuple[dict[str, Any], FloatArray, dict[str, FloatArray]]:
    """The RMS error between the circle and the pen in the plate's plane after the first second (Fig. 12),
    contact and force, and the same over the whole run (``whole_run``: the first second's approach to the plate
    included); also the reference path and the per-tick error columns."""
    k = log.n
    t = log.t[:k]
    P = arm.fk_batch(log.q[:k])[:, :3, 3]
    X_ref = np.array([ref(float(tt))[0][:3] for tt in t])
    nrm = pc.normal()
    Pt = np.eye(3) - np.outer(nrm, nrm)
    e_plane = np.linalg.norm((P - X_ref) @ Pt, axis=1)
    after = t >= 1.0
    win = int(0.5 * setup.rate)
    rms_t = np.sqrt(np.convolve(e_plane**2, np.ones(win) / win, mode="same"))
    fc = log.contact_force[:k]
    gains = ImpedanceGains.compliant_along(1, setup.stiffness, setup.damping)
    m: dict[str, Any] = {
        "plate": setup.motion().describe(),
        "radius": setup.radius,
        "period": setup.period,
        "impedance": {
            "stiffness": setup.stiffness,
            "damping": setup.damping,
            "KF1": gains.KF1.tolist(),
            "KF2": gains.KF2.tolist(),
        },
        "rms_error_mm": float(np.sqrt(np.mean(e_plane[after] ** 2)) * 1e3),
        "max_error_mm": float(e_plane[after].max() * 1e3),
        "contact_fraction": float((fc[after] > 0.05).mean()),
        "mean_force": float(fc[after].mean()),
        "max_force": float(fc[after].max()),
        "target_rms_error_mm": RMS_TARGET_MM,
        "target_out_of_contact_pct": OUT_OF_CONTACT_TARGET_PCT,
        # the same over every sample, the approach to the plate in the first second included (not a target)
        "whole_run": {
            "rms_error_mm": float(np.sqrt(np.mean(e_plane**2)) * 1e3),
            "max_error_mm": float(e_plane.max() * 1e3),
            "contact_fraction": float((fc > 0.05).mean()),
            "max_force": float(fc.max()),
        },
    }
    return m, X_ref, {"error_plane": e_plane, "error_rms_window": rms_t}


def write_circle(
    o: Path, arm: Arm, setup: CircleSetup, log: Log, X_ref: FloatArray, extra: dict[str, FloatArray], m: dict[str, Any]
) -> list[str]:
    """``timeseries.csv``, ``metrics.json``, ``fig11.png`` and ``fig12.png`` in ``o``."""
    k = log.n
    cols, data = timeseries(arm, log, x_ref=X_ref, extra=extra)
    write_timeseries(o / "timeseries.csv", cols, data)
    P = arm.fk_batch(log.q[:k])[:, :3, 3]
    fc = log.contact_force[:k]
    _plot_fig12(log.t[:k], extra["error_rms_window"], log.plate_y[:k], fc, o / "fig12.png", m)
    _plot_fig11(P, X_ref, fc, o / "fig11.png")
    params = {"plate": setup.plate, "radius": setup.radius, "period": setup.period}
    write_json(o / "metrics.json", {**m, "run": run_info("impedance", **params)})
    return [str(o / f) for f in ("timeseries.csv", "metrics.json", "fig11.png", "fig12.png")]


def _plot_fig12(
    t: FloatArray, rms: FloatArray, plate_y: FloatArray, f: FloatArray, path: Path, m: dict[str, Any]
) -> None:
    fig, ax = plots.figure(3, 1, (10.0, 7.0))
    ax[0, 0].plot(t, rms * 1e3, "b", lw=1.0)
    ax[0, 0].axhline(2.0, color="0.5", ls=":", label="target 2 mm")
    ax[0, 0].set_ylabel("RMS error [mm]\n(0.5 s window)")
    ax[0, 0].legend(fontsize=8)
    ax[0, 0].set_title(
        f"impedance control, circle on a {m['plate']['kind']} plate: RMS {m['rms_error_mm']:.3f} mm "
        f"after the first second (Fig. 12), {m['whole_run']['rms_error_mm']:.3f} mm over the whole run"
    )
    ax[1, 0].plot(t, plate_y * 1e3, "k", lw=1.0)
    ax[1, 0].set_ylabel("plate [mm]")
    ax[2, 0].plot(t, f, "r", lw=0.8)
    ax[2, 0].set_ylabel("contact force [N]")
    ax[2, 0].set_xlabel("time [s]")
    for a in ax.ravel():
        a.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def _plot_fig11(P: FloatArray, X_ref: FloatArray, f: FloatArray, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(7.0, 6.0))
    a = fig.add_subplot(projection="3d")
    a.plot(X_ref[:, 2] * 1e3, X_ref[:, 1] * 1e3, -X_ref[:, 0] * 1e3, color="0.6", lw=2.0, label="reference")
    ink = f > 0.05
    a.plot(
        np.where(ink, P[:, 2], np.nan) * 1e3,
        np.where(ink, P[:, 1], np.nan) * 1e3,
        np.where(ink, -P[:, 0], np.nan) * 1e3,
        "b",
        lw=0.8,
        label="pen (in contact)",
    )
    a.set_xlabel("z0 [mm]")
    a.set_ylabel("y0 (normal) [mm]")
    a.set_zlabel("-x0 (up) [mm]")
    a.legend(fontsize=8)
    a.set_title("the circle drawn on the moving plate (Fig. 11)")
    fig.tight_layout()
    save_figure(fig, path)
