"""The application stage: write the taught task on a still or moving plate with adaptive hybrid force/position
control (``itech-arm apply``), and the figures the paper shows (Fig. 9: the reference and the response in the
plate's plane; the normal force against the learned reference).

Metrics (task frame, SI; "stroke samples" are those where the reference force exceeds 0.5 N):

* ``inplane_rms_mm``: RMS distance in the plate's plane between the tool and its reference over stroke samples;
* ``force_rms_error_pct``: RMS of (true contact force - reference) over stroke samples, in % of the mean
  reference there (a stroke that never finds the plate counts fully against it);
* ``recontact_peak_ratio``: per stroke, the largest true force in the 0.3 s after the pen first touches, over the
  stroke's mean reference; the worst stroke is reported;
* ``out_of_contact_pct``: stroke samples with no contact (true force below 0.05 N).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.hybrid import ForceGains, Hybrid, condition_reference
from itech_arm.control.surface import ContactModel
from itech_arm.control.teaching import TaskReference
from itech_arm.run import plots
from itech_arm.run.demo_file import Recording
from itech_arm.run.loop import Log, run
from itech_arm.run.rundir import prepare_out, run_info, save_figure, write_json
from itech_arm.run.timeseries import timeseries, write_timeseries
from itech_arm.sim import SceneConfig, SimRobot
from itech_arm.sim.plate import PlateMotion, Sine, Still, plate_from_parameters

FloatArray = NDArray[np.float64]


def plate_motion(name: str, amplitude: float = 0.030, omega: float = 2.0) -> PlateMotion:
    """``still`` or ``sine`` (the paper's 30 mm at 2 rad/s by default)."""
    if name == "still":
        return Still()
    if name == "sine":
        if not (0 <= amplitude <= 0.1 and 0 < omega <= 20):
            raise ValueError("--amplitude must be 0-100 mm and --omega 0-20 rad/s")
        return Sine(amplitude=amplitude, omega=omega)
    raise ValueError(f"--plate {name!r}: choose still or sine")


def identify_contact(arm: Arm, learned: Recording, normal: FloatArray) -> ContactModel:
    """The contact's stiffness, damping and rest position from the learning run (the plate was still):
    least squares of the measured force on the tool's normal position and rate."""
    q2 = learned["q_stage2"]
    P = arm.fk_batch(q2)[:, :3, 3]
    y = P @ normal
    yd = np.gradient(y, learned["t"])
    f = learned["f_learned_raw"] if "f_learned_raw" in learned else learned["f_learned"]
    return ContactModel.identify(y, yd, f, normal)


def with_probe(
    ref: TaskReference, f_ref: FloatArray, duration: float, force: float, max_rate: float
) -> tuple[TaskReference, FloatArray, NDArray[np.bool_]]:
    """Insert a probe before the first stroke: at the taught touch-down point, hold the pose for ``duration``
    s pressing with ``force`` (N), so that the surface observer has seen the plate before the task writes on it.
    Returns the extended reference, force reference and the mask of the taught samples."""
    dt = float(ref.t[1] - ref.t[0])
    k0 = int(np.argmax(f_ref > 0.5))  # the first taught contact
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


def metrics_for(
    t: FloatArray,
    p: FloatArray,
    p_ref: FloatArray,
    f: FloatArray,
    f_ref: FloatArray,
    normal: FloatArray,
    stroke_threshold: float = 0.5,
) -> dict[str, Any]:
    """The application metrics (see the module docstring). ``normal`` is the plate's true normal, (3,) or one
    per sample (N, 3) for a plate that tilts."""
    s = f_ref > stroke_threshold
    nrm = np.broadcast_to(np.asarray(normal, dtype=np.float64), p.shape)
    diff = p - p_ref
    d = diff - nrm * np.sum(diff * nrm, axis=1, keepdims=True)  # the in-plane part, in the plate's own plane
    inplane = float(np.sqrt(np.mean(np.sum(d[s] ** 2, axis=1)))) if s.any() else 0.0
    mean_ref = float(f_ref[s].mean()) if s.any() else 0.0
    frms = float(np.sqrt(np.mean((f[s] - f_ref[s]) ** 2))) if s.any() else 0.0
    # strokes: runs of consecutive stroke samples
    edges = np.flatnonzero(np.diff(np.concatenate([[0], s.astype(np.int8), [0]])))
    peaks = []
    dt = float(t[1] - t[0]) if len(t) > 1 else 1e-3
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        touch = np.flatnonzero(f[a:b] > 0.05)
        if len(touch) == 0:
            peaks.append(float("inf"))
            continue
        i0 = a + int(touch[0])
        w = f[i0 : min(b, i0 + int(0.3 / dt))]
        peaks.append(float(w.max() / max(f_ref[a:b].mean(), 1e-9)))
    return {
        "inplane_rms_mm": inplane * 1e3,
        "inplane_rms_all_mm": float(np.sqrt(np.mean(np.sum(d**2, axis=1)))) * 1e3,
        "force_rms_error_N": frms,
        "mean_reference_N": mean_ref,
        "force_rms_error_pct": 100.0 * frms / mean_ref if mean_ref > 0 else 0.0,
        "recontact_peak_ratio": max(peaks) if peaks else 0.0,
        "recontact_peaks": peaks,
        "out_of_contact_pct": 100.0 * float((f[s] < 0.05).mean()) if s.any() else 0.0,
        "strokes": len(peaks),
    }


def apply(
    arm: Arm,
    learned: Recording,
    *,
    plate: str = "sine",
    amplitude: float = 0.030,
    omega: float = 2.0,
    reference_update: str = "predict",
    force: ForceGains | None = None,
    max_rate: float = 25.0,
    probe: float = 0.0,
    probe_force: float = 2.5,
    seed: int = 2,
    tilt: float = 0.0,
    tilt_rate: float = 0.0,
    estimate_normal: bool = False,
    out: str | Path | None = None,
    progress: bool = False,
    realtime: bool = False,
) -> dict[str, Any]:
    """Write the taught task with hybrid control on the ``plate`` (still or sine); returns the metrics and, with
    ``out``, writes timeseries.csv (``x z x_ref z_ref f_ref f_contact`` among the standard columns),
    metrics.json, fig9.png (the plate plane) and force.png.

    ``tilt`` (rad) turns the plate about its vertical axis, ``tilt_rate`` (rad/s) keeps turning it during the
    task (up to 20 deg); the controller is told the taught normal, and with ``estimate_normal`` it estimates the
    normal from the measured force direction."""
    if learned.kind not in ("stage2", "one_stage") or "f_learned" not in learned:
        raise ValueError("apply needs a learned recording (the output of `itech-arm learn` or `teach --one-stage`)")
    rate = learned.rate
    pc = plate_from_parameters(learned.parameters)
    normal = pc.normal()
    ref = TaskReference.from_joints(arm, learned["t"], learned["q"], learned["qd"])
    contact = identify_contact(arm, learned, normal)
    f_ref = condition_reference(learned["f_learned"], rate, max_rate)
    task = np.ones(learned.n, dtype=bool)  # the samples of the taught task (False: the probe)
    if probe > 0:
        ref, f_ref, task = with_probe(ref, f_ref, probe, probe_force, max_rate)
    motion = plate_motion(plate, amplitude, omega)
    pc_run = replace(pc, tilt=(pc.tilt[0] + tilt, pc.tilt[1]), tilt_rate=tilt_rate, tilt_max=math.radians(20.0))
    sim = SimRobot(
        arm, SceneConfig(plate=pc_run), control_rate=rate, plate_motion=motion, q0=learned["q"][0], seed=seed
    )
    ctrl = Hybrid(
        arm, ref, f_ref, contact, force=force, reference_update=reference_update, estimate_normal=estimate_normal
    )
    n = len(ref.t)
    log = Log.allocate(n)
    true_normal = np.zeros((n, 3))

    def after(k: int, _s: Any, _c: Any) -> None:
        true_normal[k] = sim.plate_normal()

    stats = run(
        sim, ctrl, n, log=log, after=after, progress=progress, realtime=realtime, label=f"apply ({plate} plate)"
    )
    k = log.n
    normal = true_normal[:k]
    P = arm.fk_batch(log.q[:k])[:, :3, 3]
    P_ref = ref.x[:k, :3]
    w = task[:k]
    m = metrics_for(log.t[:k][w], P[w], P_ref[w], log.contact_force[:k][w], f_ref[:k][w], normal[w])
    m.update(
        {
            "plate": motion.describe(),
            "reference_update": reference_update,
            "probe_s": probe,
            "tilt_deg": math.degrees(tilt),
            "tilt_rate_deg_s": math.degrees(tilt_rate),
            "estimate_normal": estimate_normal,
            "normal_error_deg_final": float(np.degrees(np.arccos(np.clip(ctrl.n @ normal[-1], -1.0, 1.0)))),
            "contact_identified": {"stiffness": contact.stiffness, "damping": contact.damping, "y0": contact.y0},
            "contact_true": {"stiffness": pc.stiffness, "damping": pc.damping},
            "surface_observer": {
                "omega": ctrl.observer.omega,
                "residual_um": ctrl.observer.residual * 1e6,
                "confident": ctrl.observer.confident,
            },
            "torque_saturated_ticks": ctrl.saturation.torque.tolist(),
            "realtime_factor": stats.realtime_factor,
            "targets": {"inplane_rms_mm": 1.0, "force_rms_error_pct": 10.0, "recontact_peak_ratio": 2.0},
        }
    )
    if out is not None:
        o = prepare_out(out)
        cols, data = timeseries(
            arm,
            log,
            q_ref=ref.q[:k],
            x_ref=P_ref,
            extra={
                "f_ref": f_ref[:k],
                "f_measured": ctrl.trace_f_s[:k],
                "force_mode": ctrl.trace_force_mode[:k].astype(np.float64),
                "surface_estimate": ctrl.trace_surface[:k],
                "task": task[:k].astype(np.float64),
            },
        )
        write_timeseries(o / "timeseries.csv", cols, data)
        _plot_fig9(P, P_ref, log.contact_force[:k], f_ref[:k], o / "fig9.png", m)
        _plot_force(
            log.t[:k],
            log.contact_force[:k],
            f_ref[:k],
            log.plate_y[:k],
            ctrl.trace_surface[:k],
            ctrl.trace_force_mode[:k],
            o / "force.png",
            m,
        )
        write_json(
            o / "metrics.json",
            {
                **m,
                "run": run_info(
                    "apply", plate_motion=plate, reference_update=reference_update, learned=learned.parameters
                ),
            },
        )
        m["files"] = [str(o / f) for f in ("timeseries.csv", "metrics.json", "fig9.png", "force.png")]
    return m


def _plot_fig9(
    P: FloatArray, P_ref: FloatArray, f: FloatArray, f_ref: FloatArray, path: Path, m: dict[str, Any]
) -> None:
    fig, ax = plots.figure(1, 1, (9.0, 5.0))
    a = ax[0, 0]
    ink_ref = f_ref > 0.5
    a.plot(
        np.where(ink_ref, P_ref[:, 2], np.nan) * 1e3,
        np.where(ink_ref, P_ref[:, 0], np.nan) * 1e3,
        color="0.65",
        lw=3.0,
        label="reference (taught)",
    )
    ink = f > 0.05
    a.plot(
        np.where(ink, P[:, 2], np.nan) * 1e3,
        np.where(ink, P[:, 0], np.nan) * 1e3,
        "b",
        lw=1.0,
        label="response (in contact)",
    )
    a.set_xlabel("Z position [mm]")
    a.set_ylabel("X position [mm]")
    a.invert_yaxis()
    plots.equal_axes(a, min_span=20.0)
    a.grid(True, alpha=0.3)
    a.legend(fontsize=8)
    a.set_title(
        f"hybrid control, plate {m['plate']['kind']}: in-plane RMS {m['inplane_rms_mm']:.3f} mm, "
        f"force RMS {m['force_rms_error_pct']:.1f}%"
    )
    fig.tight_layout()
    save_figure(fig, path)


def _plot_force(
    t: FloatArray,
    f: FloatArray,
    f_ref: FloatArray,
    plate_y: FloatArray,
    surface: FloatArray,
    mode: NDArray[np.int8],
    path: Path,
    m: dict[str, Any],
) -> None:
    fig, ax = plots.figure(2, 1, (10.0, 6.0))
    a = ax[0, 0]
    a.plot(t, f_ref, "k", lw=1.2, label="learned reference")
    a.plot(t, f, "r", lw=0.8, label="true contact force")
    a.fill_between(t, 0, np.where(mode > 0, 0.3, 0.0), color="0.85", label="force control (S'22 = 1)")
    a.set_ylabel("normal force [N]")
    a.legend(fontsize=8, loc="upper right")
    a.set_title(
        f"re-contact peak {m['recontact_peak_ratio']:.2f}x the reference; out of contact "
        f"{m['out_of_contact_pct']:.1f}% of stroke time"
    )
    b = ax[1, 0]
    b.plot(t, plate_y * 1e3, "k", lw=1.0, label="plate (true)")
    b.plot(t, surface * 1e3, "g--", lw=1.0, label="surface estimate (controller)")
    b.set_ylabel("plate displacement [mm]")
    b.set_xlabel("time [s]")
    b.legend(fontsize=8)
    for x in ax.ravel():
        x.grid(True, alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)
