"""Identification runs: excite the simulated arm, then identify its dynamics from what the arm measured.

``excite`` (``itech-arm sim excite``): an optimised Fourier excitation and a second, different validation
trajectory, each tracked by computed torque (Eq. 28 with Coriolis and friction feed-forward, on the *nominal*
model) on the simulated arm, whose "true" parameters may differ from the nominal file (``truth``). The run
directory holds what a real arm would have logged (``excitation.npz``, ``validation.npz``: time, encoders,
commanded torque and the torque seen through the drivers' current sensing) and the description files involved:
``nominal.toml`` (what the controller assumed) and, in simulation, ``truth.toml`` (what the simulator ran; for
evaluation only).

``identify_run`` (``itech-arm identify RUN_DIR``): the base parameters and friction by weighted least squares
from ``excitation.npz`` alone, mapped back to a physically valid description written as ``identified.toml``
next to ``nominal.toml``; the torque prediction error on ``validation.npz`` (a trajectory the fit never saw),
and, when ``truth.toml`` is there, each base parameter's distance from the simulator's truth.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.computed_torque import ComputedTorque, gains_for_bandwidth
from itech_arm.dynamics.identification import (
    BaseParameters,
    Regressor,
    base_parameters,
    excitation_limits,
    identify,
    optimise_excitation,
    parameter_names,
    parameter_vector,
    physical_parameters,
    predict,
    prepare,
    torque_error,
)
from itech_arm.files import atomic_open
from itech_arm.model.description import ArmDescription, load_description
from itech_arm.model.writer import write_description
from itech_arm.run import plots
from itech_arm.run.backend import Backend, open_robot
from itech_arm.run.loop import Log, run
from itech_arm.run.rundir import prepare_out, run_info, save_figure, write_csv, write_json
from itech_arm.run.timeseries import timeseries, write_timeseries
from itech_arm.sim import SceneConfig
from itech_arm.sim.current import CurrentSensing, CurrentSensor
from itech_arm.trajectory.excitation import FourierTrajectory, fit_to_limits

FloatArray = NDArray[np.float64]
RUN_FORMAT = "itech-arm-excitation"
RUN_VERSION = 1


def _save_npz(path: Path, meta: dict[str, Any], **arrays: NDArray[Any]) -> None:
    import io

    buf = io.BytesIO()
    payload: dict[str, Any] = {"meta": np.array(json.dumps(meta)), **arrays}
    np.savez_compressed(buf, **payload)
    with atomic_open(path, "wb") as f:
        f.write(buf.getvalue())


def load_segment(path: str | Path) -> tuple[dict[str, Any], dict[str, FloatArray]]:
    """Read an ``excitation.npz`` / ``validation.npz`` file: ``(meta, arrays)``; one-line ``ValueError`` when it
    is missing, of another format or incomplete."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such file (an excitation run writes it)")
    try:
        with np.load(p, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: np.asarray(z[k], dtype=np.float64) for k in z.files if k != "meta"}
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise ValueError(f"{p}: unreadable ({type(exc).__name__}: {exc})") from None
    if meta.get("format") != RUN_FORMAT or meta.get("version") != RUN_VERSION:
        raise ValueError(f"{p}: not an {RUN_FORMAT} file of version {RUN_VERSION}")
    for k in ("t", "q", "qd", "tau_measured"):
        if k not in arrays:
            raise ValueError(f"{p}: missing array {k!r}")
        if not np.isfinite(arrays[k]).all():
            raise ValueError(f"{p}: {k} contains NaN or infinite values")
    return meta, arrays


def _track(
    arm: Arm,
    truth: Arm,
    tr: FourierTrajectory,
    duration: float,
    bandwidth: float,
    sensor: CurrentSensor,
    seed: int,
    progress: bool,
    label: str,
    backend: Backend | None = None,
) -> tuple[Log, dict[str, Any]]:
    rate = 1000.0
    b = (backend or Backend()).with_truth(truth)  # no wrist sensor read: no tare
    sim = open_robot(b, arm, SceneConfig(plate=None), rate=rate, q0=tr.start(), seed=seed, sense_wrench=False).robot

    def ref(t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        q, qd, qdd = tr.evaluate(np.array([t]))
        return q[0], qd[0], qdd[0]

    kp, kd = gains_for_bandwidth(bandwidth)
    ctrl = ComputedTorque(arm, ref, kp, kd, coriolis=True, friction=True)
    n = int(round(duration * rate))
    log = Log.allocate(n)
    log.extra["tau_measured"] = np.zeros((n, 6))
    meas = log.extra["tau_measured"]

    def after(k: int, _s: Any, cmd: Any) -> None:
        meas[k] = sensor.measure(cmd.value)

    stats = run(sim, ctrl, n, log=log, after=after, progress=progress, label=label)
    q_ref = tr.evaluate(log.t[: log.n])[0]
    err = q_ref - log.q[: log.n]
    return log, {
        "duration": duration,
        "tracking_rms_mrad": float(np.sqrt(np.mean(err**2)) * 1e3),
        "tracking_max_mrad": float(np.abs(err).max() * 1e3),
        "torque_saturated_ticks": ctrl.saturation.torque.tolist(),
        "peak_torque": np.abs(log.command[: log.n]).max(axis=0).tolist(),
        "realtime_factor": stats.realtime_factor,
    }


def excite(
    arm: Arm,
    *,
    truth: ArmDescription | None = None,
    out: str | Path,
    periods: int = 4,
    period: float = 10.0,
    harmonics: int = 5,
    candidates: int = 40,
    iterations: int = 40,
    sensing: CurrentSensing | None = None,
    bandwidth: float = 20.0,
    seed: int = 0,
    progress: bool = False,
    backend: Backend | None = None,
) -> dict[str, Any]:
    """Run the excitation and the validation trajectory on the simulated arm and write the run directory.

    ``arm`` is the nominal model (the controller's); ``truth`` the simulator's arm (default: the nominal one);
    ``backend`` the simulator's sensing (realistic encoders and current noise unless ideal).
    Returns the metrics (also written to ``metrics.json``).
    """
    if periods < 1 or not (2.0 <= period <= 120.0):
        raise ValueError(f"excitation: at least 1 period of 2-120 s, got {periods} of {period:g} s")
    o = prepare_out(out)
    sens = (backend or Backend()).current_sensing(sensing or CurrentSensing())
    desc = arm.description
    true_desc = truth or desc
    true_arm = Arm(true_desc)
    omega = 2 * math.pi / period
    bp = base_parameters(desc)
    tr, opt = optimise_excitation(
        desc, omega=omega, harmonics=harmonics, base=bp, candidates=candidates, iterations=iterations, seed=seed
    )
    # validation: a different trajectory (other coefficients, other base frequency), never used for fitting
    rng = np.random.default_rng(seed + 1000)
    lim = excitation_limits(desc)
    val = fit_to_limits(
        FourierTrajectory.from_free(
            2 * math.pi / (0.7 * period),
            (lim.lower + lim.upper) / 2,
            rng.standard_normal((6, harmonics - 1)),
            rng.standard_normal((6, harmonics - 1)),
        ),
        lim,
    )
    sensor = CurrentSensor(true_desc, sens, seed=seed + 7)
    log_fit, m_fit = _track(arm, true_arm, tr, periods * period, bandwidth, sensor, seed, progress, "excite", backend)
    log_val, m_val = _track(
        arm, true_arm, val, 2 * val.period, bandwidth, sensor, seed + 1, progress, "validate", backend
    )
    meta_common = {
        "format": RUN_FORMAT,
        "version": RUN_VERSION,
        "rate": 1000.0,
        "current_sensing": {"noise_A": sens.noise, "lsb_A": sens.lsb},
        "controller": {"law": "computed torque + Coriolis + friction (nominal model)", "bandwidth": bandwidth},
    }
    for name, log, trj in (("excitation", log_fit, tr), ("validation", log_val, val)):
        k = log.n
        _save_npz(
            o / f"{name}.npz",
            {**meta_common, "segment": name, "trajectory": trj.to_dict()},
            t=log.t[:k],
            q=log.q[:k],
            qd=log.qd[:k],
            tau_command=log.command[:k],
            tau_measured=log.extra["tau_measured"][:k],
        )
    write_description(o / "nominal.toml", desc, f"nominal description used by `itech-arm sim excite` ({desc.source})")
    if truth is not None:
        write_description(
            o / "truth.toml", true_desc, "the simulator's arm (simulation only: for evaluation, never for control)"
        )
    k = log_fit.n
    cols, data = timeseries(
        arm,
        log_fit,
        q_ref=tr.evaluate(log_fit.t[:k])[0],
        extra={f"tau_meas{i + 1}": log_fit.extra["tau_measured"][:k, i] for i in range(6)},
    )
    write_timeseries(o / "timeseries.csv", cols, data)
    plots.joint_plot(
        o / "excitation.png",
        log_fit.t[:k],
        [("q", "rad", log_fit.q[:k]), ("qd", "rad/s", log_fit.qd[:k]), ("tau measured", "Nm", data[:, -6:])],
        f"excitation: {periods} periods of {period:g} s, {harmonics} harmonics, condition {opt['condition']:.1f}",
        [(lim.lower, lim.upper), (-lim.velocity, lim.velocity), None],
    )
    metrics: dict[str, Any] = {
        "excitation": {**m_fit, **opt, "trajectory": tr.to_dict()},
        "validation": {**m_val, "trajectory": val.to_dict()},
        "current_sensing": meta_common["current_sensing"],
        "truth": "truth.toml" if truth is not None else "nominal.toml",
    }
    write_json(
        o / "metrics.json", {**metrics, "run": run_info("sim excite", periods=periods, period=period, seed=seed)}
    )
    metrics["files"] = [
        str(o / f)
        for f in (
            "excitation.npz",
            "validation.npz",
            "nominal.toml",
            "timeseries.csv",
            "metrics.json",
            "excitation.png",
        )
    ]
    if truth is not None:
        metrics["files"].append(str(o / "truth.toml"))
    return metrics


def identify_run(
    run_dir: str | Path,
    *,
    cutoff: float = 15.0,
    decimate: int = 10,
    out: str | Path | None = None,
    nominal: ArmDescription | None = None,
) -> dict[str, Any]:
    """Identify from ``RUN_DIR/excitation.npz``, write ``RUN_DIR/identified.toml``, validate on
    ``RUN_DIR/validation.npz``; results in ``out`` (default ``RUN_DIR/identify``). ``nominal`` is the
    description the fit starts from and is compared with (default ``RUN_DIR/nominal.toml``)."""
    rd = Path(run_dir)
    if not rd.is_dir():
        raise ValueError(f"{rd}: not a run directory (an excitation run makes one)")
    if nominal is None and not (rd / "nominal.toml").is_file():
        raise ValueError(f"{rd}: no nominal.toml (not an excitation run directory)")
    nominal = nominal if nominal is not None else load_description(rd / "nominal.toml")
    _, fit = load_segment(rd / "excitation.npz")
    _, val = load_segment(rd / "validation.npz")
    if not (0.5 <= cutoff <= 200.0) or decimate < 1:
        raise ValueError(
            f"identification: the low-pass must be 0.5-200 Hz and the decimation at least 1, got {cutoff:g} Hz "
            f"and {decimate}"
        )
    bp = base_parameters(nominal)
    data = prepare(fit["t"], fit["q"], fit["qd"], fit["tau_measured"], cutoff=cutoff, decimate=decimate)
    ident = identify(nominal, data, base=bp)
    desc_id, mapping = physical_parameters(nominal, ident)
    write_description(
        rd / "identified.toml",
        desc_id,
        "identified by `itech-arm identify` from excitation.npz: base parameters by weighted least squares,\n"
        "mapped to the physically valid links nearest the nominal file (see docs/observer.md); the links'\n"
        "individual values are one of many with the same dynamics, the friction is measured directly",
    )
    vd = prepare(val["t"], val["q"], val["qd"], val["tau_measured"], cutoff=cutoff, decimate=1)
    vtau = vd.tau
    pred_id = predict(desc_id, vd)
    pred_nom = predict(nominal, vd)
    err_id = torque_error(vtau, pred_id)
    err_nom = torque_error(vtau, pred_nom)
    truth_path = rd / "truth.toml"
    truth = load_description(truth_path) if truth_path.is_file() else None
    Wv = bp.columns(Regressor(nominal).stack(vd.q, vd.qd, vd.qdd, vd.coulomb))
    scale = np.sqrt(np.mean(Wv**2, axis=0)) / float(np.sqrt(np.mean(vtau**2)))
    params = _parameter_report(bp, ident.beta, ident.std, nominal, truth, scale)
    pred_truth = predict(truth, vd) if truth is not None else None
    metrics: dict[str, Any] = {
        "base_parameters": bp.count,
        "samples": ident.samples,
        "condition_number": ident.condition,
        "fit_residual_rms_Nm": ident.residual_rms.tolist(),
        "validation_error_identified": err_id,
        "validation_error_nominal": err_nom,
        "validation_error_truth": torque_error(vtau, pred_truth) if pred_truth is not None else None,
        "target_relative": 0.05,
        "meets_target": bool(err_id["overall_relative"] < 0.05),
        "mapping": mapping,
        "parameters": params,
        "cutoff_hz": cutoff,
        "decimate": decimate,
        "identified_file": str(rd / "identified.toml"),
    }
    o = prepare_out(out if out is not None else rd / "identify")
    t = vd.t
    cols = ["t"] + [f"tau_meas{i}" for i in range(1, 7)] + [f"tau_id{i}" for i in range(1, 7)]
    cols += [f"tau_nom{i}" for i in range(1, 7)]
    write_csv(o / "timeseries.csv", cols, np.hstack([t[:, None], vtau, pred_id, pred_nom]))
    _plot_validation(t, vtau, pred_id, pred_nom, err_id, err_nom, o / "validation.png")
    _plot_parameters(params, o / "parameters.png")
    write_json(o / "metrics.json", {**metrics, "run": run_info("identify", run_dir=str(rd), cutoff=cutoff)})
    metrics["files"] = [
        str(rd / "identified.toml"),
        *(str(o / f) for f in ("metrics.json", "timeseries.csv", "validation.png", "parameters.png")),
    ]
    return metrics


def _parameter_report(
    bp: BaseParameters,
    beta: FloatArray,
    std: FloatArray,
    nominal: ArmDescription,
    truth: ArmDescription | None,
    scale: FloatArray,
) -> dict[str, Any]:
    """Each base parameter: identified value, standard deviation, nominal value and, with the truth, the errors.
    ``scale`` (per parameter) turns an error into the torque it causes on the validation trajectory, as a
    fraction of the measured torque's RMS (the parameter's regressor column RMS over the torque RMS): the
    comparable measure across parameters of different units, some of which are nearly zero."""
    names = bp.names()
    b_nom = bp.of(parameter_vector(nominal))
    rows = []
    b_true = bp.of(parameter_vector(truth)) if truth is not None else None
    for i, n in enumerate(names):
        row: dict[str, Any] = {
            "name": n,
            "identified": float(beta[i]),
            "std": float(std[i]),
            "nominal": float(b_nom[i]),
        }
        if b_true is not None:
            e = float(beta[i] - b_true[i])
            row.update(
                truth=float(b_true[i]),
                error=e,
                error_std=e / float(std[i]) if std[i] > 0 else math.inf,
                nominal_error=float(b_nom[i] - b_true[i]),
                torque_share=abs(e) * float(scale[i]),
                nominal_torque_share=abs(float(b_nom[i] - b_true[i])) * float(scale[i]),
            )
        rows.append(row)
    summary: dict[str, Any] = {"rows": rows, "standard_names": parameter_names()}
    if b_true is not None:
        z = np.array([r["error_std"] for r in rows])
        # relative errors only for parameters that matter: above 1% of the largest of their kind
        mag = np.abs(b_true)
        rel = np.abs(beta - b_true) / np.maximum(mag, 1e-12)
        big = mag > 1e-3 * mag.max()
        share = np.array([r["torque_share"] for r in rows])
        nshare = np.array([r["nominal_torque_share"] for r in rows])
        summary.update(
            median_abs_error_std=float(np.median(np.abs(z))),
            max_abs_error_std=float(np.max(np.abs(z))),
            median_relative_error=float(np.median(rel[big])),
            friction_relative_error=[float(r) for r in rel[-12:]],
            max_torque_share=float(share.max()),
            median_torque_share=float(np.median(share)),
            nominal_max_torque_share=float(nshare.max()),
            nominal_median_torque_share=float(np.median(nshare)),
        )
    return summary


def _plot_validation(
    t: FloatArray,
    meas: FloatArray,
    pid: FloatArray,
    pnom: FloatArray,
    e_id: dict[str, Any],
    e_nom: dict[str, Any],
    path: Path,
) -> None:
    fig, ax = plots.figure(6, 1, (10.0, 12.0))
    for j in range(6):
        a = ax[j, 0]
        a.plot(t, meas[:, j], "k", lw=1.2, label="measured (current, filtered)")
        a.plot(t, pid[:, j], "r--", lw=1.0, label=f"identified: {100 * e_id['relative'][j]:.1f}% RMS")
        a.plot(t, pnom[:, j], "b:", lw=1.0, label=f"nominal: {100 * e_nom['relative'][j]:.1f}% RMS")
        a.set_ylabel(f"tau{j + 1} [Nm]")
        a.legend(fontsize=7, loc="upper right")
        a.grid(True, alpha=0.3)
    ax[0, 0].set_title(
        f"validation trajectory (not used for fitting): identified {100 * e_id['overall_relative']:.2f}%, "
        f"nominal {100 * e_nom['overall_relative']:.2f}% of the measured torque"
    )
    ax[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    save_figure(fig, path)


def _plot_parameters(params: dict[str, Any], path: Path) -> None:
    rows = params["rows"]
    fig, ax = plots.figure(1, 1, (12.0, 4.5))
    a = ax[0, 0]
    x = np.arange(len(rows))
    if "truth" in rows[0]:
        a.bar(x - 0.2, [100 * r["nominal_torque_share"] for r in rows], 0.4, label="nominal file", color="0.7")
        a.bar(x + 0.2, [100 * r["torque_share"] for r in rows], 0.4, label="identified", color="tab:red")
        a.set_ylabel("error's torque [% of measured RMS]")
        a.set_title(
            "base parameters: distance from the simulator's truth, as the torque the error causes on the "
            "validation trajectory"
        )
    else:
        a.bar(x, [r["std"] / max(abs(r["identified"]), 1e-12) for r in rows], 0.6, color="tab:red")
        a.set_ylabel("std / |value|")
        a.set_title("base parameters: relative standard deviation")
    a.set_yscale("log")
    a.set_xticks(x)
    a.set_xticklabels([r["name"].split(" ")[0] for r in rows], rotation=90, fontsize=6)
    a.grid(True, alpha=0.3, axis="y")
    a.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
