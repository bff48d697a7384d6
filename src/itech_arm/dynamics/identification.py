"""Dynamic parameter identification: base inertial parameters and joint friction by least squares.

The model is linear in its parameters. With Pinocchio's joint-torque regressor ``Y(q, qd, qdd)`` (6 x 60: ten
inertial parameters per body, ``[m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` with the inertia
about the joint frame's origin, in that frame) plus one column per joint for the armature (``qdd_i``), the
viscous friction (``qd_i``) and the Coulomb friction (``tanh(qd_i / v_eps)``, the smoothed sign of
:func:`itech_arm.dynamics.friction_torque`)::

    tau = W(q, qd, qdd) theta,   W = [Y | diag(qdd) | diag(qd) | diag(tanh(qd / v_eps))]   (6 x 78)

Not every one of the 78 parameters changes the torques: some never appear (the mass of link 1 sits on axis 1)
and others only in fixed combinations. The **base parameters** ``beta = theta_b + K theta_d`` are the largest
set of independent combinations: ``W theta = W_b beta`` for every motion (:class:`BaseParameters`, found
numerically by a pivoted QR of ``W`` over random motions). Only ``beta`` can be identified; it determines D, C, g
and the friction completely.

Identification (:func:`identify`): measured ``q``, ``qd`` (encoders), ``qdd`` (differentiated offline) and
``tau`` (motor current x torque constant x ratio) on an excitation trajectory, filtered in parallel with a
zero-phase low-pass; weighted least squares (each joint's rows weighted by the inverse of its residual's
standard deviation from a first ordinary fit), with each parameter's standard deviation from the covariance.

Back to a description file (:func:`physical_parameters`): a physically consistent set of link masses, centres of
mass, inertias and armatures whose base parameters equal the identified ones, the nearest to the nominal file.
Each body is parametrised by the Cholesky factor of its 4x4 pseudo-inertia matrix (positive definite exactly
when the body is physical, triangle rule included), so every candidate is a valid link. The identified file
reproduces the identified dynamics; its individual link values are one member of the family with the same
base parameters, not a measurement of each link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from itech_arm.kinematics.chain import build_model, tool_inertias
from itech_arm.model.description import ArmDescription, Link
from itech_arm.model.writer import with_inertial
from itech_arm.trajectory.excitation import FourierTrajectory, Limits, fit_to_limits

FloatArray = NDArray[np.float64]

N_BODY = 10
N_INERTIAL = 6 * N_BODY
N_PARAMS = N_INERTIAL + 18
V_EPS = 1e-3  # rad/s: the Coulomb sign's smoothing, as in itech_arm.dynamics.friction_torque
_BODY_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


def parameter_names() -> list[str]:
    """Names of the 78 standard parameters: ``m1 .. Izz6``, ``Ia1..6`` (armature), ``fv1..6``, ``fc1..6``.

    >>> n = parameter_names()
    >>> len(n), n[0], n[9], n[60], n[66], n[77]
    (78, 'm1', 'Izz1', 'Ia1', 'fv1', 'fc6')
    """
    names = [f"{p}{i}" for i in range(1, 7) for p in _BODY_NAMES]
    names += [f"Ia{i}" for i in range(1, 7)] + [f"fv{i}" for i in range(1, 7)] + [f"fc{i}" for i in range(1, 7)]
    return names


def parameter_vector(desc: ArmDescription) -> FloatArray:
    """The 78 standard parameters of a description (link 6 carrying the sensor and the pen).

    >>> from itech_arm.model import load_description
    >>> th = parameter_vector(load_description())
    >>> round(float(th[10]), 2), round(float(th[61]), 4), float(th[66]), float(th[72])  # m2, Ia2, fv1, fc1
    (1.78, 7.8336, 2.0, 5.0)
    """
    model = build_model(desc)
    th = np.concatenate([model.inertias[i].toDynamicParameters() for i in range(1, 7)])
    fv = [j.viscous for j in desc.joints]
    fc = [j.coulomb for j in desc.joints]
    return np.concatenate([th, desc.armature, fv, fc])


class Regressor:
    """``W(q, qd, qdd)`` (6 x 78) of a description's kinematics (the inertial values do not matter).

    >>> from itech_arm.model import load_description
    >>> d = load_description()
    >>> reg = Regressor(d)
    >>> q, qd, qdd = np.full(6, 0.6), np.full(6, 0.3), np.full(6, -1.0)
    >>> tau = reg(q, qd, qdd) @ parameter_vector(d)
    >>> from itech_arm.dynamics import Dynamics, friction_torque
    >>> ref = Dynamics(d).inverse_dynamics(q, qd, qdd) + friction_torque(d, qd)
    >>> bool(np.allclose(tau, ref, atol=1e-10))
    True
    """

    def __init__(self, desc: ArmDescription, v_eps: float = V_EPS) -> None:
        self.model = build_model(desc)
        self.data = self.model.createData()
        self.v_eps = v_eps
        self._eye = np.eye(6)

    def __call__(self, q: FloatArray, qd: FloatArray, qdd: FloatArray) -> FloatArray:
        W = np.zeros((6, N_PARAMS))
        W[:, :N_INERTIAL] = pin.computeJointTorqueRegressor(self.model, self.data, q, qd, qdd)
        W[:, N_INERTIAL : N_INERTIAL + 6] = np.diag(qdd)
        W[:, N_INERTIAL + 6 : N_INERTIAL + 12] = np.diag(qd)
        W[:, N_INERTIAL + 12 :] = np.diag(np.tanh(qd / self.v_eps))
        return W

    def stack(self, Q: FloatArray, QD: FloatArray, QDD: FloatArray, coulomb: FloatArray | None = None) -> FloatArray:
        """The regressors of N samples stacked sample by sample: (6N, 78), rows ``6k .. 6k+5`` for sample k.

        ``coulomb`` (N, 6) replaces the Coulomb columns ``tanh(qd / v_eps)`` (see :func:`prepare`: the sign of
        the raw rate, low-passed like the torque, because a filtered torque steps smoothly where the sign of the
        filtered rate still steps)."""
        n = len(Q)
        out = np.zeros((n, 6, N_PARAMS))
        m, d, reg = self.model, self.data, pin.computeJointTorqueRegressor
        for k in range(n):
            out[k, :, :N_INERTIAL] = reg(m, d, Q[k], QD[k], QDD[k])
        j = np.arange(6)
        out[:, j, N_INERTIAL + j] = QDD
        out[:, j, N_INERTIAL + 6 + j] = QD
        out[:, j, N_INERTIAL + 12 + j] = np.tanh(QD / self.v_eps) if coulomb is None else coulomb
        return out.reshape(6 * n, N_PARAMS)


@dataclass(frozen=True)
class BaseParameters:
    """The base parameters: ``beta = theta[independent] + K @ theta[dependent]``, ``W theta = W[:, independent]
    beta`` for every motion. ``names`` writes each combination out (coefficients below 1e-9 dropped)."""

    independent: NDArray[np.int64]
    dependent: NDArray[np.int64]
    K: FloatArray

    @property
    def count(self) -> int:
        """Number of base parameters."""
        return int(len(self.independent))

    def of(self, theta: ArrayLike) -> FloatArray:
        """The base parameters of a full parameter vector (78,)."""
        th = np.asarray(theta, dtype=np.float64)
        return np.asarray(th[self.independent] + self.K @ th[self.dependent], dtype=np.float64)

    def columns(self, W: FloatArray) -> FloatArray:
        """The base regressor: the independent columns of ``W``."""
        return np.asarray(W[:, self.independent], dtype=np.float64)

    def names(self) -> list[str]:
        """Each base parameter as its combination of standard ones, e.g. ``Izz1 + Ia1 + 1*Iyy2 ...``."""
        full = parameter_names()
        out = []
        for r, i in enumerate(self.independent):
            terms = [full[i]]
            for c, j in enumerate(self.dependent):
                k = self.K[r, c]
                if abs(k) > 1e-9:
                    terms.append(f"{k:+.4g}*{full[j]}")
            out.append(" ".join(terms))
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain values, for run records."""
        return {"independent": self.independent.tolist(), "dependent": self.dependent.tolist(), "K": self.K.tolist()}

    @staticmethod
    def from_dict(d: dict[str, Any]) -> BaseParameters:
        """The inverse of :meth:`to_dict`."""
        return BaseParameters(
            np.asarray(d["independent"], dtype=np.int64),
            np.asarray(d["dependent"], dtype=np.int64),
            np.asarray(d["K"], dtype=np.float64).reshape(len(d["independent"]), len(d["dependent"])),
        )


def base_parameters(desc: ArmDescription, samples: int = 400, seed: int = 0, tol: float = 1e-8) -> BaseParameters:
    """Find the base parameters numerically: the pivoted QR of ``W`` (columns scaled to unit norm) over random
    configurations, rates and accelerations within the joint limits; columns whose pivot falls below ``tol``
    times the largest are combinations of the others.

    >>> from itech_arm.model import load_description
    >>> b = base_parameters(load_description(), samples=120)
    >>> b.count, sum(1 for n in b.names() if "Izz1" in n)  # 36 inertial + 18 friction; Izz1 only with others
    (54, 2)
    """
    from scipy.linalg import qr

    rng = np.random.default_rng(seed)
    reg = Regressor(desc)
    lo, hi = desc.lower, desc.upper
    Q = rng.uniform(lo, hi, (samples, 6))
    QD = rng.uniform(-1, 1, (samples, 6)) * desc.velocity_limits
    QDD = rng.uniform(-1, 1, (samples, 6)) * desc.acceleration_limits
    W = reg.stack(Q, QD, QDD)
    norms = np.linalg.norm(W, axis=0)
    live = norms > 1e-10 * norms.max()
    Wn = np.where(live, W / np.where(live, norms, 1.0), 0.0)
    _, R, P = qr(Wn, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    rank = int((d > tol * d[0]).sum())
    ind = np.sort(P[:rank])
    dep = np.setdiff1d(np.arange(N_PARAMS), ind)
    K = np.linalg.lstsq(W[:, ind], W[:, dep], rcond=None)[0]
    K[np.abs(K) < 1e-10] = 0.0
    return BaseParameters(ind.astype(np.int64), dep.astype(np.int64), np.asarray(K, dtype=np.float64))


def condition_number(Wb: FloatArray) -> float:
    """The condition number of a base regressor with its columns scaled to unit norm (so that parameters of
    different units weigh alike)."""
    n = np.linalg.norm(Wb, axis=0)
    s = np.linalg.svd(Wb / np.where(n > 0, n, 1.0), compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else math.inf


def excitation_limits(desc: ArmDescription, span: float = 1.2, margin: float = 0.15, speed: float = 0.8) -> Limits:
    """The box an excitation may use: the joint limits shrunk by ``margin`` (rad), intersected with the home pose
    plus or minus ``span`` (rad), and ``speed`` times the velocity and acceleration limits."""
    home = np.asarray(desc.home)
    lim = Limits.of(desc.lower, desc.upper, desc.velocity_limits, desc.acceleration_limits, margin=margin, speed=speed)
    lo = np.maximum(lim.lower, home - span)
    hi = np.minimum(lim.upper, home + span)
    return Limits(lo, hi, lim.velocity, lim.acceleration)


def optimise_excitation(
    desc: ArmDescription,
    *,
    omega: float = 2 * math.pi / 10.0,
    harmonics: int = 5,
    limits: Limits | None = None,
    base: BaseParameters | None = None,
    samples: int = 80,
    candidates: int = 40,
    iterations: int = 60,
    seed: int = 0,
) -> tuple[FourierTrajectory, dict[str, Any]]:
    """A Fourier excitation (``harmonics`` harmonics of ``omega`` rad/s) whose base regressor is well
    conditioned: the best of ``candidates`` random coefficient sets, refined by ``iterations`` of L-BFGS-B on
    the condition number of :func:`condition_number` over ``samples`` points of one period. Every candidate is
    scaled into the limits first (:func:`fit_to_limits`), so the result always respects them.

    Returns the trajectory and a record (condition numbers of the best random and of the refined trajectory).
    """
    from scipy.optimize import minimize

    if harmonics < 2:
        raise ValueError(f"an excitation needs at least 2 harmonics, got {harmonics}")
    lim = limits or excitation_limits(desc)
    bp = base or base_parameters(desc)
    reg = Regressor(desc)
    c = (lim.lower + lim.upper) / 2
    nfree = 6 * (harmonics - 1)
    t = np.linspace(0.0, 2 * math.pi / omega, samples, endpoint=False)

    def build(x: FloatArray, grid: int = 2000) -> FourierTrajectory:
        tr = FourierTrajectory.from_free(omega, c, x[:nfree].reshape(6, -1), x[nfree:].reshape(6, -1))
        return fit_to_limits(tr, lim, samples=grid)

    def cost(x: FloatArray) -> float:
        tr = build(x, 400)
        q, qd, qdd = tr.evaluate(t)
        Wb = bp.columns(reg.stack(q, qd, qdd))
        return math.log(condition_number(Wb))

    rng = np.random.default_rng(seed)
    best_x, best = np.zeros(2 * nfree), math.inf
    for _ in range(max(1, candidates)):
        x = rng.standard_normal(2 * nfree)
        f = cost(x)
        if f < best:
            best_x, best = x, f
    random_best = best
    if iterations > 0:
        res = minimize(cost, best_x, method="L-BFGS-B", options={"maxiter": iterations, "maxfun": iterations * 120})
        if res.fun < best:
            best_x, best = np.asarray(res.x, dtype=np.float64), float(res.fun)
    tr = build(best_x)
    return tr, {
        "condition_random_best": math.exp(random_best),
        "condition": math.exp(best),
        "candidates": candidates,
        "iterations": iterations,
        "harmonics": harmonics,
        "omega": omega,
        "base_parameters": bp.count,
    }


# --- the fit --------------------------------------------------------------------------------------------------
def zero_phase(x: FloatArray, rate: float, cutoff: float) -> FloatArray:
    """A 4th-order Butterworth low-pass at ``cutoff`` (Hz), run forwards and backwards (no delay)."""
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, cutoff / (rate / 2), output="sos")
    return np.asarray(sosfiltfilt(sos, x, axis=0), dtype=np.float64)


@dataclass(frozen=True)
class FitData:
    """Samples ready for fitting or prediction (N rows each): ``q`` (rad), ``qd`` (rad/s), ``qdd`` (rad/s^2),
    ``tau`` (Nm) and the low-passed Coulomb sign ``coulomb`` (dimensionless), all filtered alike; ``t`` (s)."""

    t: FloatArray
    q: FloatArray
    qd: FloatArray
    qdd: FloatArray
    tau: FloatArray
    coulomb: FloatArray

    def __len__(self) -> int:
        return len(self.t)


def prepare(
    t: FloatArray,
    q: FloatArray,
    qd: FloatArray,
    tau: FloatArray,
    *,
    cutoff: float = 15.0,
    decimate: int = 10,
    v_eps: float = V_EPS,
) -> FitData:
    """Measured samples to fitting data.

    ``q``, ``qd`` and ``tau`` are low-passed in parallel (zero phase, ``cutoff`` Hz). The torque logged at tick
    k is the one applied from ``t_k`` to ``t_k+1`` (the command written after reading the encoders at ``t_k``), so
    each sample is taken at the middle of that period: ``qdd = (qd_k+1 - qd_k) / dt`` of the filtered rate, with
    ``q`` and ``qd`` the averages of the two ends. The Coulomb sign is ``tanh(qd / v_eps)`` of the *raw* rate,
    averaged over the period and filtered like the torque (the filter smooths the torque's friction step; a
    sign taken after filtering would still step). The ends, where the filter rings, are dropped and every
    ``decimate``-th sample kept.
    """
    n = len(t)
    if not (len(q) == len(qd) == len(tau) == n):
        raise ValueError(f"t, q, qd and tau must have the same length, got {n}, {len(q)}, {len(qd)}, {len(tau)}")
    if n < 3 or not (np.diff(t) > 0).all():
        raise ValueError("time stamps must be at least 3 and strictly increasing")
    rate = 1.0 / float(np.median(np.diff(t)))
    if not (0 < cutoff < rate / 2):
        raise ValueError(f"cutoff must be between 0 and half the sample rate ({rate / 2:g} Hz), got {cutoff}")
    edge = int(rate / cutoff) * 2
    if n <= 2 * edge + 10:
        raise ValueError(f"{n} samples are too few to filter at {cutoff} Hz")
    sgn = np.tanh(qd / v_eps)
    q_f = zero_phase(q, rate, cutoff)
    qd_f = zero_phase(qd, rate, cutoff)
    sign_f = zero_phase(0.5 * (sgn[:-1] + sgn[1:]), rate, cutoff)
    tau_f = zero_phase(tau[:-1], rate, cutoff)
    dt = np.diff(t)[:, None]
    qdd = np.diff(qd_f, axis=0) / dt
    q_m = 0.5 * (q_f[:-1] + q_f[1:])
    qd_m = 0.5 * (qd_f[:-1] + qd_f[1:])
    t_m = 0.5 * (t[:-1] + t[1:])
    sl = slice(edge, n - 1 - edge, decimate)
    return FitData(t_m[sl], q_m[sl], qd_m[sl], qdd[sl], tau_f[sl], sign_f[sl])


@dataclass(frozen=True)
class Identified:
    """The result of :func:`identify`: base parameters ``beta`` with standard deviations, the base definition,
    per-joint residual RMS (Nm) on the fitting data and the regressor's condition number."""

    beta: FloatArray
    std: FloatArray
    base: BaseParameters
    residual_rms: FloatArray
    condition: float
    samples: int

    def friction(self) -> tuple[FloatArray, FloatArray]:
        """Identified (viscous, Coulomb) per joint: friction columns are always base parameters."""
        idx = list(self.base.independent)
        fv = np.array([self.beta[idx.index(N_INERTIAL + 6 + i)] for i in range(6)])
        fc = np.array([self.beta[idx.index(N_INERTIAL + 12 + i)] for i in range(6)])
        return fv, fc


def identify(
    desc: ArmDescription, data: FitData, base: BaseParameters | None = None, *, min_speed: float = 0.02
) -> Identified:
    """Weighted least squares of the base parameters from prepared samples (see :func:`prepare`).

    ``desc`` supplies the kinematics only. A joint's equation is left out of the fit wherever that joint moves
    slower than ``min_speed`` (rad/s): around a reversal the joint sticks and its friction is whatever holds it,
    which no function of the rate describes. Two passes: ordinary least squares, then each joint's rows weighted
    by the inverse of its residual standard deviation. Raises ``ValueError`` when the data cannot determine
    every base parameter (the regressor is rank deficient: the excitation does not move enough).
    """
    n = len(data)
    if n < 10:
        raise ValueError(f"identification needs at least 10 samples, got {n}")
    bp = base or base_parameters(desc)
    reg = Regressor(desc)
    keep = (np.abs(data.qd) >= min_speed).reshape(-1)
    Wb = bp.columns(reg.stack(data.q, data.qd, data.qdd, data.coulomb))[keep]
    y = np.asarray(data.tau, dtype=np.float64).reshape(-1)[keep]
    joint = np.tile(np.arange(6), n)[keep]
    cond = condition_number(Wb)
    if not math.isfinite(cond) or cond > 1e8:
        raise ValueError(
            f"the excitation does not determine the {bp.count} base parameters (condition number {cond:.3g})"
        )
    beta = np.linalg.lstsq(Wb, y, rcond=None)[0]
    res = y - Wb @ beta
    sig = np.array([np.sqrt(np.mean(res[joint == j] ** 2)) if (joint == j).any() else 1.0 for j in range(6)])
    sig = np.maximum(sig, 1e-6 * max(float(sig.max()), 1e-12))
    w = 1.0 / sig[joint]
    Ww = Wb * w[:, None]
    beta = np.linalg.lstsq(Ww, y * w, rcond=None)[0]
    res = y - Wb @ beta
    dof = max(1, Ww.shape[0] - bp.count)
    s2 = float(np.sum((res * w) ** 2) / dof)
    cov = s2 * np.linalg.pinv(Ww.T @ Ww)
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    rms = np.array([np.sqrt(np.mean(res[joint == j] ** 2)) if (joint == j).any() else 0.0 for j in range(6)])
    return Identified(beta, std, bp, rms, cond, n)


# --- back to a physical description ------------------------------------------------------------------------------
def _pseudo(th: FloatArray) -> FloatArray:
    """The 4x4 pseudo-inertia ``[[Sigma, h], [h^T, m]]`` of ten body parameters (inertia about the origin)."""
    m, hx, hy, hz, ixx, ixy, iyy, ixz, iyz, izz = th
    I = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    J = np.zeros((4, 4))
    J[:3, :3] = 0.5 * np.trace(I) * np.eye(3) - I
    J[:3, 3] = J[3, :3] = (hx, hy, hz)
    J[3, 3] = m
    return J


def _from_pseudo(J: FloatArray) -> FloatArray:
    S = J[:3, :3]
    I = np.trace(S) * np.eye(3) - S
    return np.array([J[3, 3], J[0, 3], J[1, 3], J[2, 3], I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]])


_TRIL = np.tril_indices(4)


def _tool_parameters(desc: ArmDescription) -> FloatArray:
    th = np.zeros(N_BODY)
    for m, c, I in tool_inertias(desc):
        th += pin.Inertia(m, c, I).toDynamicParameters()
    return th


def _body_scales(th: FloatArray) -> FloatArray:
    """Natural scales of ten body parameters: the mass, mass x 5 cm, mass x (5 cm)^2 plus the inertia's size."""
    m = max(float(th[0]), 1e-3)
    inertia = m * 0.05**2 + float(np.abs(th[4:]).max())
    return np.array([m, m * 0.05, m * 0.05, m * 0.05] + [inertia] * 6)


def _physical(th_link: FloatArray, margin: float = 1e-9) -> bool:
    return bool(np.linalg.eigvalsh(_pseudo(th_link))[0] > margin * max(float(th_link[0]), 1e-12))


def physical_parameters(
    desc: ArmDescription, ident: Identified, *, prior: float = 1e-3
) -> tuple[ArmDescription, dict[str, Any]]:
    """A valid description whose base parameters match ``ident`` and whose links stay near ``desc``'s.

    First the smallest correction of the nominal parameters (each weighted by its natural scale) that gives
    exactly the identified base parameters: ``min |S^-1 dtheta|`` subject to ``beta(theta + dtheta) = beta_hat``,
    a linear problem with a closed-form answer. If every link is then physical (positive definite pseudo-inertia,
    link 6 without the known sensor and pen) that is the answer. Otherwise a nonlinear least-squares search over
    the Cholesky factors of the pseudo-inertias (always physical) trades the base-parameter match, in identified
    standard deviations, against ``prior`` times the distance from the nominal. Friction is taken as identified
    (clipped at zero). Returns the description and a record of the base-parameter mismatch that remains.
    """
    bp = ident.base
    th_nom = parameter_vector(desc)
    tool = _tool_parameters(desc)
    fv, fc = ident.friction()
    scales = np.concatenate(
        [_body_scales(th_nom[N_BODY * i : N_BODY * (i + 1)]) for i in range(6)]
        + [np.maximum(th_nom[N_INERTIAL : N_INERTIAL + 6], 1e-3), np.ones(12)]
    )
    # the base map as a matrix: beta = A theta
    A = np.zeros((bp.count, N_PARAMS))
    A[np.arange(bp.count), bp.independent] = 1.0
    A[:, bp.dependent] = bp.K
    S2 = scales**2
    d = ident.beta - A @ th_nom
    th = th_nom + S2 * (A.T @ np.linalg.solve((A * S2) @ A.T, d))
    links_th = [th[N_BODY * i : N_BODY * (i + 1)] - (tool if i == 5 else 0.0) for i in range(6)]
    method = "linear"
    status = 0
    if not (all(_physical(x) for x in links_th) and (th[N_INERTIAL : N_INERTIAL + 6] > 0).all()):
        th, status = _physical_search(bp, ident, th_nom, tool, prior)
        links_th = [th[N_BODY * i : N_BODY * (i + 1)] - (tool if i == 5 else 0.0) for i in range(6)]
        method = "pseudo-inertia search"
    links = []
    for link, th_i in zip(desc.links, links_th, strict=True):
        inertia = pin.Inertia.FromDynamicParameters(th_i)
        I = inertia.inertia
        c = inertia.lever
        links.append(
            Link(
                link.name,
                float(inertia.mass),
                (float(c[0]), float(c[1]), float(c[2])),
                (float(I[0, 0]), float(I[1, 1]), float(I[2, 2]), float(I[0, 1]), float(I[0, 2]), float(I[1, 2])),
            )
        )
    out = with_inertial(
        desc,
        tuple(links),
        armature=th[N_INERTIAL : N_INERTIAL + 6],
        coulomb=np.maximum(fc, 0.0),
        viscous=np.maximum(fv, 0.0),
        name=f"{desc.name} (identified)",
    )
    mism = bp.of(parameter_vector(out)) - ident.beta
    return out, {
        "method": method,
        "max_mismatch_std": float(np.max(np.abs(mism) / np.maximum(ident.std, 1e-300))),
        "max_mismatch_relative": float(np.max(np.abs(mism) / np.maximum(np.abs(ident.beta), 1e-12))),
        "optimizer_status": status,
    }


def _physical_search(
    bp: BaseParameters, ident: Identified, th_nom: FloatArray, tool: FloatArray, prior: float
) -> tuple[FloatArray, int]:
    from scipy.optimize import least_squares

    fv, fc = ident.friction()
    x0: list[float] = []
    for i in range(6):
        th_i = th_nom[N_BODY * i : N_BODY * (i + 1)] - (tool if i == 5 else 0.0)
        x0 += np.linalg.cholesky(_pseudo(th_i))[_TRIL].tolist()
    x0 += np.sqrt(th_nom[N_INERTIAL : N_INERTIAL + 6]).tolist()
    x_nom = np.asarray(x0)
    scale = np.maximum(np.abs(x_nom), 1e-3 * float(np.abs(x_nom).max()))

    def theta(x: FloatArray) -> FloatArray:
        th = np.empty(N_PARAMS)
        for i in range(6):
            L = np.zeros((4, 4))
            L[_TRIL] = x[10 * i : 10 * (i + 1)]
            th[N_BODY * i : N_BODY * (i + 1)] = _from_pseudo(L @ L.T) + (tool if i == 5 else 0.0)
        th[N_INERTIAL : N_INERTIAL + 6] = x[60:66] ** 2
        th[N_INERTIAL + 6 : N_INERTIAL + 12] = fv
        th[N_INERTIAL + 12 :] = fc
        return th

    s = np.maximum(ident.std, 1e-9 + 1e-6 * np.abs(ident.beta))

    def resid(x: FloatArray) -> FloatArray:
        return np.concatenate([(bp.of(theta(x)) - ident.beta) / s, math.sqrt(prior) * (x - x_nom) / scale])

    # a few hundred evaluations: the match is then within a few standard deviations, well inside the
    # estimate's real error (the identified set itself can lie just outside the physically consistent one)
    sol = least_squares(resid, x_nom, method="trf", x_scale=scale, max_nfev=300, tr_solver="lsmr")
    return theta(sol.x), int(sol.status)


def predict(desc: ArmDescription, data: FitData) -> FloatArray:
    """Joint torques (N, 6) the description's model predicts for prepared samples (rigid body, armature and
    friction, with the same filtered Coulomb sign as the fit)."""
    W = Regressor(desc).stack(data.q, data.qd, data.qdd, data.coulomb)
    return np.asarray((W @ parameter_vector(desc)).reshape(len(data), 6), dtype=np.float64)


def torque_error(tau_meas: FloatArray, tau_pred: FloatArray) -> dict[str, Any]:
    """Prediction error: per joint RMS (Nm), per joint RMS relative to the measured torque's RMS, and the
    overall ``|e| / |tau|`` over all joints (the issue's "percent RMS of the measured torque").

    >>> e = torque_error(np.array([[1.0] * 6, [-1.0] * 6]), np.array([[0.9] * 6, [-1.1] * 6]))
    >>> round(e["overall_relative"], 3), [round(x, 3) for x in e["relative"][:2]]
    (0.1, [0.1, 0.1])
    """
    e = tau_pred - tau_meas
    rms_e = np.sqrt(np.mean(e**2, axis=0))
    rms_t = np.sqrt(np.mean(tau_meas**2, axis=0))
    return {
        "rms_Nm": rms_e.tolist(),
        "measured_rms_Nm": rms_t.tolist(),
        "relative": (rms_e / np.maximum(rms_t, 1e-12)).tolist(),
        "overall_relative": float(np.sqrt(np.sum(e**2)) / max(float(np.sqrt(np.sum(tau_meas**2))), 1e-12)),
    }
