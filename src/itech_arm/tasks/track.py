"""``itech-arm sim track``: a planned joint trajectory under the computed-torque PD law (Eq. 28)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.checks import Range, joint_vector
from itech_arm.control.computed_torque import ComputedTorque, gains_for_bandwidth, reference_from
from itech_arm.robot import Robot
from itech_arm.run.backend import Backend, open_robot
from itech_arm.run.loop import Log, RunStats, run
from itech_arm.run.rundir import prepare_out, run_info, write_json
from itech_arm.run.timeseries import kept_on_stop, timeseries, write_timeseries
from itech_arm.tasks.ranges import RATE, check_in_limits
from itech_arm.trajectory.profiles import PROFILES, Profile, plan

FloatArray = NDArray[np.float64]
RobotFactory = Callable[[Arm, FloatArray, float], Robot]

DEFAULT_MOVE = np.array([0.35, -0.30, 0.25, -0.45, 0.30, 0.35])


def default_target(arm: Arm) -> FloatArray:
    """A move from home that exercises every joint, inside the limits."""
    lo, hi = arm.joint_limits
    return np.asarray(np.clip(arm.home + DEFAULT_MOVE, lo + 0.05, hi - 0.05), dtype=np.float64)


def backend_factory(backend: Backend | None = None, plate: str = "none", payload_kg: float = 0.0) -> RobotFactory:
    """Make the arm of ``backend`` (:func:`~itech_arm.run.backend.open_robot`; the wrist sensor is not read, no
    tare): in the simulator at ``q0`` with the given plate motion and payload; on hardware where it stands (the
    move is planned from there, see :func:`track`'s ``plan_from_robot``), the plate and payload being real."""
    b = backend or Backend()
    if b.kind == "hardware" and (plate != "none" or payload_kg):
        raise ValueError("the plate and the payload are the simulator's; on hardware they are what is mounted")

    def make(arm: Arm, q0: FloatArray, control_rate: float) -> Robot:
        from itech_arm.sim import SceneConfig
        from itech_arm.sim.plate import motion_from_name

        if b.kind == "hardware":
            return open_robot(
                b.without_sensor(), arm, SceneConfig(plate=None), rate=control_rate, q0=q0, sense_wrench=False,
                move=False,
            ).robot  # fmt: skip
        scene = SceneConfig(plate=None if plate == "none" else SceneConfig().plate, payload_kg=payload_kg)
        motion = None if plate == "none" else motion_from_name(plate)
        return open_robot(b, arm, scene, rate=control_rate, q0=q0, plate_motion=motion, sense_wrench=False).robot

    return make


PAYLOAD = Range(0.0, 20.0, "kg")
BANDWIDTH = Range(0.0, 500.0, "rad/s", lo_open=True)
MOVE_TIME = Range(0.0, 600.0, "s", lo_open=True)
HOLD = Range(0.0, 60.0, "s")


@dataclass(frozen=True, eq=False)
class TrackSetup:
    """A tracked move: start and target joint angles (rad; default home and :func:`default_target`), the
    profile, the true payload and the one the controller's model assumes (kg; default the true one), the move's
    duration (s; default the minimum within the limits), how long to hold the target after it (s), the
    closed-loop bandwidth (rad/s: ``Kp = w^2``, ``Kd = 2 w``), whether to add ``C qd``, and the control rate
    (Hz). Checked when made; the joint limits are checked against the arm when the move is planned."""

    q_from: FloatArray | None = None
    q_to: FloatArray | None = None
    profile: Profile = "cubic"
    payload_kg: float = 0.0
    model_payload_kg: float | None = None
    duration: float | None = None
    hold: float = 0.5
    bandwidth: float = 50.0
    coriolis: bool = False
    control_rate: float = 1000.0

    def __post_init__(self) -> None:
        for name in ("q_from", "q_to"):
            q = getattr(self, name)
            if q is not None:
                object.__setattr__(self, name, joint_vector(q, "start" if name == "q_from" else "target"))
        if self.profile not in PROFILES:
            raise ValueError(f"unknown profile {self.profile!r}; choose one of {', '.join(PROFILES)}")
        PAYLOAD.check(self.payload_kg, "payload")
        if self.model_payload_kg is not None:
            PAYLOAD.check(self.model_payload_kg, "the model's payload")
        if self.duration is not None:
            MOVE_TIME.check(self.duration, "move duration")
        HOLD.check(self.hold, "hold time after the move")
        BANDWIDTH.check(self.bandwidth, "closed-loop bandwidth")
        RATE.check(self.control_rate, "control rate")

    @property
    def model_payload(self) -> float:
        """The payload the controller's model carries (kg)."""
        return self.payload_kg if self.model_payload_kg is None else self.model_payload_kg


def track(
    arm: Arm,
    setup: TrackSetup | None = None,
    *,
    robot_factory: RobotFactory | None = None,
    out: str | Path | None = None,
    progress: bool = False,
    realtime: bool = False,
    render: bool = False,
    plan_from_robot: bool = False,
) -> dict[str, Any]:
    """Track a planned move with Eq. 28 and report the tracking error and torques.

    ``robot_factory`` makes the backend (default: the simulator with the setup's payload); with
    ``plan_from_robot`` the move starts where the robot's encoders say (a real arm is never teleported). The
    controller's model carries ``setup.model_payload``, so a model error can be studied. Returns the metrics;
    with ``out`` writes timeseries.csv, metrics.json and tracking.png (and with ``render`` run.mp4).
    """
    setup = setup or TrackSetup()
    d = arm.description
    q0 = arm.home if setup.q_from is None else setup.q_from
    q1 = default_target(arm) if setup.q_to is None else setup.q_to
    check_in_limits(arm, [q0, q1], "start and target")
    o = prepare_out(out) if out is not None else None
    lo, hi = arm.joint_limits
    rate = setup.control_rate
    factory = robot_factory or backend_factory(payload_kg=setup.payload_kg)
    arm.dynamics.model_with_payload(setup.model_payload)  # built before the robot opens
    robot = factory(arm, q0, rate)  # a real arm's watchdog runs from here: keep the set-up short
    try:
        if plan_from_robot:  # a real arm is where its encoders say: plan from there
            q0 = np.clip(robot.read().q, lo, hi)
        vmax, amax = d.velocity_limits, d.acceleration_limits
        path = plan([q0, q1], profile=setup.profile, vmax=vmax, amax=amax, duration=setup.duration)
    except BaseException:
        robot.close()
        raise
    ticks = int(round((path.duration + setup.hold) * rate))
    kp, kd = gains_for_bandwidth(setup.bandwidth)
    traj = path.sample(rate)
    ctrl = ComputedTorque(arm, reference_from(traj), kp, kd, payload_kg=setup.model_payload, coriolis=setup.coriolis)
    log = Log.allocate(ticks)
    with kept_on_stop(o, arm, log, "sim track"):  # (the robot closed, the arm held, before a stop's files)
        try:
            stats = run(robot, ctrl, ticks, log=log, progress=progress, realtime=realtime, label="sim track")
        finally:
            robot.close()
    metrics, q_ref = measure_track(arm, setup, path, log, ctrl, stats)
    if o is not None:
        metrics["files"] = write_track(o, arm, setup, log, q_ref, metrics)
        if render:
            from itech_arm.run.video import render_video

            scene = getattr(robot, "scene", None)
            if scene is None:
                raise ValueError("rendering a video needs the simulator backend")
            metrics["files"].append(render_video(arm, scene, log, o)["video"])
    return metrics


def measure_track(
    arm: Arm, setup: TrackSetup, path: Any, log: Log, ctrl: ComputedTorque, stats: RunStats
) -> tuple[dict[str, Any], FloatArray]:
    """The joint tracking error against the planned path, the torques against their limits."""
    n = log.n
    q_ref, _, _ = path.evaluate(log.t[:n])
    err = q_ref - log.q[:n]
    tau = log.command[:n]
    metrics: dict[str, Any] = {
        "profile": setup.profile,
        "duration": path.duration,
        "payload_kg": setup.payload_kg,
        "model_payload_kg": setup.model_payload,
        "bandwidth": setup.bandwidth,
        "coriolis": setup.coriolis,
        "control_rate": setup.control_rate,
        "rms_error_rad": np.sqrt((err**2).mean(axis=0)).tolist(),
        "rms_error_mrad": float(np.sqrt((err**2).mean()) * 1e3),
        "max_error_mrad": float(np.abs(err).max() * 1e3),
        "final_error_mrad": float(np.abs(err[-1]).max() * 1e3),
        "peak_torque": np.abs(tau).max(axis=0).tolist(),
        "torque_limit": arm.description.torque_limits.tolist(),
        "torque_saturated_ticks": ctrl.saturation.torque.tolist(),
        "realtime_factor": stats.realtime_factor,
        "sim_time": stats.sim_time,
        "wall_time": stats.wall_time,
    }
    return metrics, q_ref


def write_track(
    o: Path, arm: Arm, setup: TrackSetup, log: Log, q_ref: FloatArray, metrics: dict[str, Any]
) -> list[str]:
    """``timeseries.csv``, ``metrics.json`` and ``tracking.png`` in ``o``."""
    n = log.n
    x_ref = arm.fk_batch(q_ref)[:, :3, 3]
    cols, data = timeseries(arm, log, q_ref=q_ref, x_ref=x_ref)
    write_timeseries(o / "timeseries.csv", cols, data)
    lo, hi = arm.joint_limits
    tmax = arm.description.torque_limits
    err = q_ref - log.q[:n]
    from itech_arm.run import plots

    plots.joint_plot(
        o / "tracking.png",
        log.t[:n],
        [("q_ref - q", "mrad", err * 1e3), ("tau", "Nm", log.command[:n]), ("q", "rad", log.q[:n])],
        f"Eq. 28 computed-torque PD, {setup.profile}, payload {setup.payload_kg:g} kg: "
        f"RMS {metrics['rms_error_mrad']:.3f} mrad",
        [None, (-tmax, tmax), (lo, hi)],
    )
    params = {"profile": setup.profile, "payload_kg": setup.payload_kg}
    write_json(o / "metrics.json", {**metrics, "run": run_info("sim track", **params)})
    return [str(o / f) for f in ("timeseries.csv", "metrics.json", "tracking.png")]
