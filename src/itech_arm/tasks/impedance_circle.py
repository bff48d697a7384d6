"""``itech-arm impedance``: the paper's impedance study (Section 5.2, Fig. 11-12): a circle drawn on a plate
that starts and stops moving sinusoidally along its normal, under first-order impedance control (Eq. 39-41).

The reference is a circle in the plate's plane (radius, period and centre configurable), the pen held normal
to the plate, its reference depth ``press_depth`` behind the plate's rest surface; the controller is stiff in the
plane and a soft first-order impedance along the normal, so the pen follows the plate while it draws. Reported:
the RMS position error between the circle and the pen over time (Fig. 12), in the plate's plane and in 3-D.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.impedance import Impedance, ImpedanceGains
from itech_arm.kinematics.euler import zyx_from_matrix
from itech_arm.run import plots
from itech_arm.run.loop import Log, run
from itech_arm.run.rundir import prepare_out, run_info, save_figure, write_json
from itech_arm.run.timeseries import timeseries, write_timeseries
from itech_arm.sim import PlateConfig, SceneConfig, SimRobot
from itech_arm.sim.plate import PlateMotion, Sine, Still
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


def impedance_run(
    arm: Arm,
    *,
    plate: str = "sine",
    radius: float = 0.04,
    period: float = 4.0,
    duration: float = 16.0,
    plate_start: float = 4.0,
    plate_stop: float = 12.0,
    amplitude: float = 0.030,
    omega: float = 2.0,
    stiffness: float = 80.0,
    damping: float = 40.0,
    press_depth: float = 0.040,
    rate: float = 1000.0,
    out: str | Path | None = None,
    progress: bool = False,
    realtime: bool = False,
) -> dict[str, Any]:
    """Draw the circle on the plate under impedance control; return the metrics (and write the run directory)."""
    if not (0.005 <= radius <= 0.15 and 0.5 <= period <= 60 and 1.0 < duration <= 600):
        raise ValueError("radius must be 5-150 mm, period 0.5-60 s and duration 1-600 s")
    pc = PlateConfig()
    motion: PlateMotion = (
        Still() if plate == "still" else Sine(amplitude=amplitude, omega=omega, start=plate_start, stop=plate_stop)
    )
    if plate not in ("still", "sine"):
        raise ValueError(f"--plate {plate!r}: choose still or sine")
    R_tool = arm.fk(arm.home)[:3, :3]
    ref, p0 = circle_reference(pc, R_tool, radius, period, 1.0, press_depth)
    T0 = np.eye(4)
    T0[:3, :3], T0[:3, 3] = R_tool, p0
    q0 = arm.ik(T0)
    sim = SimRobot(arm, SceneConfig(plate=pc), control_rate=rate, plate_motion=motion, q0=q0)
    gains = ImpedanceGains.compliant_along(1, stiffness, damping)
    ctrl = Impedance(arm, ref, gains)
    n = int(round(duration * rate))
    log = Log.allocate(n)
    stats = run(sim, ctrl, n, log=log, progress=progress, realtime=realtime, label=f"impedance ({plate} plate)")
    k = log.n
    t = log.t[:k]
    P = arm.fk_batch(log.q[:k])[:, :3, 3]
    X_ref = np.array([ref(float(tt))[0][:3] for tt in t])
    nrm = pc.normal()
    Pt = np.eye(3) - np.outer(nrm, nrm)
    e_plane = np.linalg.norm((P - X_ref) @ Pt, axis=1)
    after = t >= 1.0
    win = int(0.5 * rate)
    rms_t = np.sqrt(np.convolve(e_plane**2, np.ones(win) / win, mode="same"))
    fc = log.contact_force[:k]
    m: dict[str, Any] = {
        "plate": motion.describe(),
        "radius": radius,
        "period": period,
        "impedance": {"stiffness": stiffness, "damping": damping, "KF1": gains.KF1.tolist(), "KF2": gains.KF2.tolist()},
        "rms_error_mm": float(np.sqrt(np.mean(e_plane[after] ** 2)) * 1e3),
        "max_error_mm": float(e_plane[after].max() * 1e3),
        "contact_fraction": float((fc[after] > 0.05).mean()),
        "mean_force": float(fc[after].mean()),
        "max_force": float(fc[after].max()),
        "torque_saturated_ticks": ctrl.saturation.torque.tolist(),
        "realtime_factor": stats.realtime_factor,
        "target_rms_error_mm": 2.0,
    }
    if out is not None:
        o = prepare_out(out)
        cols, data = timeseries(arm, log, x_ref=X_ref, extra={"error_plane": e_plane, "error_rms_window": rms_t})
        write_timeseries(o / "timeseries.csv", cols, data)
        _plot_fig12(t, rms_t, log.plate_y[:k], fc, o / "fig12.png", m)
        _plot_fig11(P, X_ref, fc, o / "fig11.png")
        write_json(o / "metrics.json", {**m, "run": run_info("impedance", plate=plate, radius=radius, period=period)})
        m["files"] = [str(o / f) for f in ("timeseries.csv", "metrics.json", "fig11.png", "fig12.png")]
    return m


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
        "after the first second (Fig. 12)"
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
