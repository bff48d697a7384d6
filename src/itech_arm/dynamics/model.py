"""The :class:`Dynamics` wrapper: D(q), C(q, qd), g(q), inverse and forward dynamics on Pinocchio (Eq. 27)."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from itech_arm.checks import F64, SHAPE6, checked, joint_vector
from itech_arm.kinematics.chain import build_model
from itech_arm.model.description import ArmDescription

FloatArray = NDArray[np.float64]


_vec6 = joint_vector


def _vec6x2(x: ArrayLike, y: ArrayLike, nx: str, ny: str) -> tuple[FloatArray, FloatArray]:
    """:func:`_vec6` on two vectors at once (one finiteness test for both on the fast path)."""
    if (
        type(x) is np.ndarray
        and type(y) is np.ndarray
        and x.dtype is F64
        and y.dtype is F64
        and x.shape == SHAPE6
        and y.shape == SHAPE6
    ):
        s = sum(x.tolist()) + sum(y.tolist())
        if s - s == 0.0:
            return x, y
    return checked(x, nx), checked(y, ny)


def _nonfinite(v: FloatArray) -> bool:
    """True if a result vector (6,) holds NaN or an infinity (its sum is then not finite)."""
    a, b, c, d, e, f = v.tolist()
    s: float = a + b + c + d + e + f
    return s - s != 0.0


def _explain(result: str, **inputs: ArrayLike) -> ValueError:
    """The one-line error for a non-finite result: the first input that is not 6 finite numbers, or overflow."""
    for name, x in inputs.items():
        checked(x, name)
    return ValueError(f"{result} is not finite: the inputs are too large")


def friction_torque(desc: ArmDescription, qd: ArrayLike, v_eps: float = 1e-3) -> FloatArray:
    """Joint friction (Nm) opposing the motion: viscous ``b qd`` plus Coulomb ``fc tanh(qd / v_eps)``.

    The tanh smooths the Coulomb sign over ``v_eps`` (rad/s) so that a controller compensating it does not
    chatter at rest.

    >>> from itech_arm.model import load_description
    >>> d = load_description()
    >>> np.round(friction_torque(d, [1.0, 0, 0, 0, 0, 0])[:2], 3)  # 5 Nm Coulomb + 2 Nm s/rad viscous
    array([7., 0.])
    """
    v = np.asarray(qd, dtype=np.float64)
    fc = np.array([j.coulomb for j in desc.joints])
    b = np.array([j.viscous for j in desc.joints])
    return np.asarray(b * v + fc * np.tanh(v / v_eps), dtype=np.float64)


class Dynamics:
    """Pinocchio models of the arm (one per payload used) and the terms of Eq. 27.

    >>> from itech_arm.model import load_description
    >>> dyn = Dynamics(load_description())
    >>> q = np.array([0.0, 1.5708, 1.5708, 1.5708, 0.0, 0.0])
    >>> D = dyn.mass_matrix(q)
    >>> bool(np.allclose(D, D.T)) and bool(np.all(np.linalg.eigvalsh(D) > 0))
    True
    """

    def __init__(self, description: ArmDescription) -> None:
        self.description = description
        self.model = build_model(description)
        self.data = self.model.createData()
        self._md0 = (self.model, self.data)
        self._payload: dict[float, tuple[pin.Model, pin.Data]] = {0.0: self._md0}

    def _md(self, payload_kg: float) -> tuple[pin.Model, pin.Data]:
        md = self._payload.get(payload_kg)
        if md is None:
            if not (math.isfinite(payload_kg) and payload_kg >= 0):
                raise ValueError(f"payload_kg must be a finite number >= 0, got {payload_kg!r}")
            m = build_model(self.description, payload_kg)
            md = (m, m.createData())
            self._payload[payload_kg] = md
        return md

    def model_with_payload(self, payload_kg: float = 0.0) -> pin.Model:
        """The Pinocchio model carrying ``payload_kg`` at the tool point."""
        return self._md(float(payload_kg))[0]

    # Pinocchio's Python bindings return a fresh array on every call (tests/test_dynamics.py checks it), so the
    # results are handed out without another copy. The matrix-valued terms check their inputs (cheaper than 36
    # results).
    def mass_matrix(self, q: ArrayLike, payload_kg: float = 0.0) -> FloatArray:
        """D(q) (kg m^2), 6x6 symmetric positive definite, armature included (CRBA)."""
        m, d = self._md0 if payload_kg == 0.0 else self._md(payload_kg)
        D: FloatArray = pin.crba(m, d, _vec6(q, "q"))
        return D

    def coriolis_matrix(self, q: ArrayLike, qd: ArrayLike, payload_kg: float = 0.0) -> FloatArray:
        """C(q, qd) (Nm s/rad) with ``dD/dt - 2 C`` skew-symmetric (Pinocchio's Christoffel-consistent C)."""
        m, d = self._md0 if payload_kg == 0.0 else self._md(payload_kg)
        C: FloatArray = pin.computeCoriolisMatrix(m, d, *_vec6x2(q, qd, "q", "qd"))
        return C

    # The vector-valued terms call Pinocchio first and test the 6 numbers of the result, which are finite unless
    # an input is not (Pinocchio itself rejects wrong types and sizes, and the general path then names the input).
    def gravity_torque(self, q: ArrayLike, payload_kg: float = 0.0) -> FloatArray:
        """g(q) (Nm): the joint torques that hold the arm still against gravity.

        >>> from itech_arm.model import load_description
        >>> dyn = Dynamics(load_description())
        >>> g0, g2 = dyn.gravity_torque(np.zeros(6)), dyn.gravity_torque(np.zeros(6), payload_kg=2.0)
        >>> round(float(g0[1]), 2), round(float(g0[1] - g2[1]), 2)  # stretched: the arm, and 2 kg g (LA + LF + LE)
        (-17.3, 11.88)
        """
        m, d = self._md0 if payload_kg == 0.0 else self._md(payload_kg)
        try:
            g: FloatArray = pin.computeGeneralizedGravity(m, d, q)
        except (TypeError, ValueError):
            g = pin.computeGeneralizedGravity(m, d, checked(q, "q"))
        if _nonfinite(g):
            raise _explain("g(q)", q=q)
        return g

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike, payload_kg: float = 0.0) -> FloatArray:
        """Eq. 27: ``tau = D(q) qdd + C(q, qd) qd + g(q)`` (Nm), by RNEA.

        >>> from itech_arm.model import load_description
        >>> dyn = Dynamics(load_description())
        >>> q, qd, qdd = np.full(6, 0.5), np.full(6, 0.2), np.full(6, 1.0)
        >>> tau = dyn.inverse_dynamics(q, qd, qdd)
        >>> rhs = dyn.mass_matrix(q) @ qdd + dyn.coriolis_matrix(q, qd) @ qd + dyn.gravity_torque(q)
        >>> bool(np.allclose(tau, rhs, atol=1e-12))
        True
        """
        m, d = self._md0 if payload_kg == 0.0 else self._md(payload_kg)
        try:
            tau: FloatArray = pin.rnea(m, d, q, qd, qdd)
        except (TypeError, ValueError):
            tau = pin.rnea(m, d, checked(q, "q"), checked(qd, "qd"), checked(qdd, "qdd"))
        if _nonfinite(tau):
            raise _explain("the inverse dynamics", q=q, qd=qd, qdd=qdd)
        return tau

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike, payload_kg: float = 0.0) -> FloatArray:
        """``qdd = D^-1 (tau - C qd - g)`` (rad/s^2), by ABA."""
        m, d = self._md0 if payload_kg == 0.0 else self._md(payload_kg)
        try:
            qdd: FloatArray = pin.aba(m, d, q, qd, tau)
        except (TypeError, ValueError):
            qdd = pin.aba(m, d, checked(q, "q"), checked(qd, "qd"), checked(tau, "tau"))
        if _nonfinite(qdd):
            raise _explain("the forward dynamics", q=q, qd=qd, tau=tau)
        return qdd

    def bias_torque(self, q: ArrayLike, qd: ArrayLike, payload_kg: float = 0.0) -> FloatArray:
        """``C(q, qd) qd + g(q)`` (Nm)."""
        m, d = self._md0 if payload_kg == 0.0 else self._md(payload_kg)
        try:
            h: FloatArray = pin.nonLinearEffects(m, d, q, qd)
        except (TypeError, ValueError):
            h = pin.nonLinearEffects(m, d, checked(q, "q"), checked(qd, "qd"))
        if _nonfinite(h):
            raise _explain("the bias torque", q=q, qd=qd)
        return h

    def potential_energy(self, q: ArrayLike, payload_kg: float = 0.0) -> float:
        """Gravitational potential energy (J), zero at the shoulder centre's height."""
        m, d = self._md(payload_kg)
        return float(pin.computePotentialEnergy(m, d, _vec6(q, "q")))

    def kinetic_energy(self, q: ArrayLike, qd: ArrayLike, payload_kg: float = 0.0) -> float:
        """Kinetic energy ``qd^T D qd / 2`` (J), armature included."""
        D = self.mass_matrix(q, payload_kg)
        v = _vec6(qd, "qd")
        return float(0.5 * v @ D @ v)

    def friction_torque(self, qd: ArrayLike) -> FloatArray:
        """Joint friction of the description file, see :func:`friction_torque`."""
        return friction_torque(self.description, _vec6(qd, "qd"))
