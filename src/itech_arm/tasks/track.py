"""``itech-arm sim track``: a planned joint trajectory under the computed-torque PD law (Eq. 28)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.computed_torque import ComputedTorque, gains_for_bandwidth, reference_from
from itech_arm.robot import Robot
from itech_arm.run import plots
from itech_arm.run.loop import Log, run
from itech_arm.run.rundir import prepare_out, run_info, write_json
from itech_arm.run.timeseries import timeseries, write_timeseries
from itech_arm.trajectory.profiles import Profile, plan

FloatArray = NDArray[np.float64]
RobotFactory = Callable[[Arm, FloatArray, float], Robot]

DEFAULT_MOVE = np.array([0.35, -0.30, 0.25, -0.45, 0.30, 0.35])


def default_target(arm: Arm) -> FloatArray:
    """A move from home that exercises every joint, inside the limits."""
    lo, hi = arm.joint_limits
    return np.asarray(np.clip(arm.home + DEFAULT_MOVE, lo + 0.05, hi - 0.05), dtype=np.float64)


def sim_robot_factory(plate: str = "none", payload_kg: float = 0.0) -> RobotFactory:
    """Make a :class:`~itech_arm.sim.SimRobot` at ``q0`` with the given plate motion and payload."""

    def make(arm: Arm, q0: FloatArray, control_rate: float) -> Robot:
        from itech_arm.sim import SceneConfig, SimRobot
        from itech_arm.sim.plate import motion_from_name

        scene = SceneConfig(plate=None if plate == "none" else SceneConfig().plate, payload_kg=payload_kg)
        motion = None if plate == "none" else motion_from_name(plate)
        return SimRobot(arm, scene, control_rate=control_rate, plate_motion=motion, q0=q0)

    return make


def hardware_robot_factory(endpoint: str | None) -> RobotFactory:
    """Make a :class:`~itech_arm.hardware.HardwareRobot` on the mdport gatekeeper at ``endpoint`` (None: the
    default per-user endpoint). The arm must already be at the start configuration: the hardware is never
    teleported, so the move is planned from where the encoders say it is."""

    def make(arm: Arm, q0: FloatArray, control_rate: float) -> Robot:
        from itech_arm.hardware import open_robot

        # a watchdog of 50 periods (at least 0.25 s): generous enough for a loaded PC, still a fraction of a second
        return open_robot(endpoint, arm, dt=1.0 / control_rate, watchdog=max(0.25, 50.0 / control_rate))

    return make


def track(
    arm: Arm,
    *,
    q_from: FloatArray | None = None,
    q_to: FloatArray | None = None,
    profile: Profile = "cubic",
    payload_kg: float = 0.0,
    model_payload_kg: float | None = None,
    duration: float | None = None,
    hold: float = 0.5,
    bandwidth: float = 50.0,
    coriolis: bool = False,
    control_rate: float = 1000.0,
    robot_factory: RobotFactory | None = None,
    out: str | Path | None = None,
    progress: bool = False,
    realtime: bool = False,
    render: bool = False,
    plan_from_robot: bool = False,
) -> dict[str, Any]:
    """Track a planned move with Eq. 28 and report the tracking error and torques.

    The controller's model carries ``model_payload_kg`` (default: the true ``payload_kg``), so a model error
    can be studied. Returns the metrics; with ``out`` writes timeseries.csv, metrics.json and tracking.png.
    """
    d = arm.description
    q0 = arm.home if q_from is None else np.asarray(q_from, dtype=np.float64)
    q1 = default_target(arm) if q_to is None else np.asarray(q_to, dtype=np.float64)
    lo, hi = arm.joint_limits
    for name, q in (("start", q0), ("target", q1)):
        bad = (q < lo - 1e-12) | (q > hi + 1e-12)
        if bad.any():
            j = int(np.argmax(bad))
            raise ValueError(f"{name}: {arm.joint_names[j]} = {q[j]:.4f} rad is outside [{lo[j]:.4f}, {hi[j]:.4f}]")
    factory = robot_factory or sim_robot_factory(payload_kg=payload_kg)
    arm.dynamics.model_with_payload(payload_kg if model_payload_kg is None else model_payload_kg)  # built before
    robot = factory(arm, q0, control_rate)  # a real arm's watchdog runs from here: keep the set-up short
    try:
        if plan_from_robot:  # a real arm is where its encoders say: plan from there
            q0 = np.clip(robot.read().q, lo, hi)
        path = plan([q0, q1], profile=profile, vmax=d.velocity_limits, amax=d.acceleration_limits, duration=duration)
    except BaseException:
        robot.close()
        raise
    t_end = path.duration + hold
    ticks = int(round(t_end * control_rate))
    traj = path.sample(control_rate)
    kp, kd = gains_for_bandwidth(bandwidth)
    mp = payload_kg if model_payload_kg is None else model_payload_kg
    ctrl = ComputedTorque(arm, reference_from(traj), kp, kd, payload_kg=mp, coriolis=coriolis)
    log = Log.allocate(ticks)
    try:
        stats = run(robot, ctrl, ticks, log=log, progress=progress, realtime=realtime, label="sim track")
    finally:
        robot.close()
    n = log.n
    q_ref, _, _ = path.evaluate(log.t[:n])
    err = q_ref - log.q[:n]
    tau = log.command[:n]
    tmax = d.torque_limits
    metrics: dict[str, Any] = {
        "profile": profile,
        "duration": path.duration,
        "payload_kg": payload_kg,
        "model_payload_kg": mp,
        "bandwidth": bandwidth,
        "coriolis": coriolis,
        "control_rate": control_rate,
        "rms_error_rad": np.sqrt((err**2).mean(axis=0)).tolist(),
        "rms_error_mrad": float(np.sqrt((err**2).mean()) * 1e3),
        "max_error_mrad": float(np.abs(err).max() * 1e3),
        "final_error_mrad": float(np.abs(err[-1]).max() * 1e3),
        "peak_torque": np.abs(tau).max(axis=0).tolist(),
        "torque_limit": tmax.tolist(),
        "torque_saturated_ticks": ctrl.saturation.torque.tolist(),
        "realtime_factor": stats.realtime_factor,
        "sim_time": stats.sim_time,
        "wall_time": stats.wall_time,
    }
    if out is not None:
        o = prepare_out(out)
        x_ref = arm.fk_batch(q_ref)[:, :3, 3]
        cols, data = timeseries(arm, log, q_ref=q_ref, x_ref=x_ref)
        write_timeseries(o / "timeseries.csv", cols, data)
        t = log.t[:n]
        plots.joint_plot(
            o / "tracking.png",
            t,
            [("q_ref - q", "mrad", err * 1e3), ("tau", "Nm", tau), ("q", "rad", log.q[:n])],
            f"Eq. 28 computed-torque PD, {profile}, payload {payload_kg:g} kg: "
            f"RMS {metrics['rms_error_mrad']:.3f} mrad",
            [None, (-tmax, tmax), (lo, hi)],
        )
        write_json(
            o / "metrics.json", {**metrics, "run": run_info("sim track", profile=profile, payload_kg=payload_kg)}
        )
        metrics["files"] = [str(o / f) for f in ("timeseries.csv", "metrics.json", "tracking.png")]
        if render:
            from itech_arm.run.video import render_video

            scene = getattr(robot, "scene", None)
            if scene is None:
                raise ValueError("--render needs the simulator backend")
            metrics["files"].append(render_video(arm, scene, log, o)["video"])
    return metrics
