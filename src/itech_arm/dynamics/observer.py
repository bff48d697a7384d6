"""The generalised-momentum observer (De Luca): the external joint torque from encoders and motor currents.

With ``p = D(q) qd`` the generalised momentum, Eq. 27 plus friction and an external torque ``tau_ext`` give
``p_dot = tau - tau_f(qd) + C(q, qd)^T qd - g(q) + tau_ext`` (because ``D_dot = C + C^T``). The residual

    r(t) = K_O ( p(t) - p(0) - integral_0^t (tau - tau_f + C^T qd - g + r) ds )

obeys ``r_dot = K_O (tau_ext - r)``: it follows the external torque through a first-order filter of bandwidth
``K_O`` (rad/s, per joint), with no acceleration and no inverse of D. ``tau`` is the motor torque the drivers
measure (current x torque constant x ratio) and ``tau_f`` the identified friction, so friction is compensated.

It is an estimator on the model, so it lives here in :mod:`itech_arm.dynamics`, next to the model it needs; it
reads only what the real arm measures (encoders, motor currents, the clock). Give it the identified
description (``Arm.from_file("identified.toml").description``): its accuracy is the model's.

Discrete form, once per control tick: the torque logged at tick k is the one applied from ``t_k`` to
``t_k+1``; at tick k+1 the integral is advanced with the terms evaluated at tick k, then ``r_k+1`` computed from
the momentum at k+1. For a constant external torque the residual reaches 63% in ``1 / K_O`` seconds.

>>> from itech_arm.model import load_description
>>> desc = load_description()
>>> obs = MomentumObserver(desc, gain=100.0, dt=1e-3)
>>> q, qd = np.array(desc.home), np.zeros(6)
>>> g = obs.dynamics.gravity_torque(q)
>>> r = obs.update(q, qd, g)          # the arm held still by exactly g: no external torque
>>> r = obs.update(q, qd, g)
>>> bool(np.allclose(r, 0.0, atol=1e-9))
True
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from itech_arm.dynamics.model import Dynamics
from itech_arm.model.description import ArmDescription

FloatArray = NDArray[np.float64]


class MomentumObserver:
    """The momentum observer of one arm model; call :meth:`update` every control tick.

    Args:
        desc: the (identified) description: its D, C, g and friction are the model.
        gain: ``K_O`` (rad/s), a scalar or per joint; ``K_O dt`` must stay below 1.
        dt: the control period (s).
        v_eps: the Coulomb sign's smoothing (rad/s), as in :func:`itech_arm.dynamics.friction_torque`.
        friction: compensate the model's friction (False leaves it in the residual).
    """

    def __init__(
        self,
        desc: ArmDescription,
        gain: ArrayLike = 100.0,
        dt: float = 1e-3,
        *,
        v_eps: float = 1e-3,
        friction: bool = True,
    ) -> None:
        k = np.broadcast_to(np.asarray(gain, dtype=np.float64), (6,)).copy()
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"observer period must be a positive number of seconds, got {dt}")
        if not (np.isfinite(k).all() and (k > 0).all() and (k * dt < 1.0).all()):
            raise ValueError(f"observer gains must be positive and below 1/dt = {1 / dt:g} rad/s, got {k.tolist()}")
        self.description = desc
        self.dynamics = Dynamics(desc)
        self.model = self.dynamics.model
        self.data = self.model.createData()
        self.gain = k
        self.dt = float(dt)
        self.v_eps = v_eps
        self._fc = np.array([j.coulomb for j in desc.joints]) if friction else np.zeros(6)
        self._fv = np.array([j.viscous for j in desc.joints]) if friction else np.zeros(6)
        self._tool = self.model.getFrameId("tool")
        self.reset()

    def reset(self) -> None:
        """Forget the past: the next :meth:`update` starts the integral afresh (``r = 0`` there)."""
        self.r = np.zeros(6)
        self._p0: FloatArray | None = None
        self._integral = np.zeros(6)
        self._q_prev = np.zeros(6)
        self._qd_prev = np.zeros(6)
        self.momentum = np.zeros(6)

    def friction(self, qd: FloatArray) -> FloatArray:
        """The modelled friction (Nm) at rates ``qd``."""
        return np.asarray(self._fv * qd + self._fc * np.tanh(qd / self.v_eps), dtype=np.float64)

    def update(self, q: FloatArray, qd: FloatArray, tau: FloatArray) -> FloatArray:
        """Advance one tick: encoders ``q``, ``qd`` at this tick and ``tau``, the motor torque (Nm) measured over
        the period that just ended (on the first call: the torque about to be applied, only stored). Returns
        the residual ``r`` (Nm), the estimate of the external joint torque."""
        m, d = self.model, self.data
        p = pin.crba(m, d, q) @ qd  # crba returns the full symmetric D (tests/test_dynamics.py)
        self.momentum = p
        if self._p0 is None:
            self._p0 = p.copy()
        else:
            qp, qdp = self._q_prev, self._qd_prev
            C = pin.computeCoriolisMatrix(m, d, qp, qdp)
            g = pin.computeGeneralizedGravity(m, d, qp)
            beta = tau - self.friction(qdp) + C.T @ qdp - g
            self._integral += self.dt * (beta + self.r)
            self.r = self.gain * (p - self._p0 - self._integral)
        self._q_prev = q.copy()
        self._qd_prev = qd.copy()
        return self.r

    def tool_wrench(self, q: FloatArray, r: FloatArray | None = None, damping: float = 1e-3) -> FloatArray:
        """The external wrench at the tool point that explains ``r`` (default: the last residual):
        ``F = (J^T)^+ r`` with J the tool point's geometric Jacobian in frame 0 (rows [v; omega]), damped by
        ``damping`` near singularities. ``[f (N); m (Nm)]`` in frame 0, moment about the tool point."""
        rr = self.r if r is None else r
        J = pin.computeFrameJacobian(self.model, self.data, q, self._tool, pin.LOCAL_WORLD_ALIGNED)
        return np.asarray(np.linalg.solve(J @ J.T + damping**2 * np.eye(6), J @ rr), dtype=np.float64)


class FirstOrder:
    """The observer's own filter, ``y_dot = K_O (u - y)`` discretised as the residual is (one tick of delay),
    for torques known from another source (the wrist sensor) that must be compared with ``r``.

    >>> f = FirstOrder(100.0, 1e-3)
    >>> ys = [float(f.update(np.ones(6))[0]) for _ in range(11)]
    >>> round(ys[0], 3), round(ys[10], 3)  # the first tick only stores; 10 ticks: 1 - 0.9^10
    (0.0, 0.651)
    """

    def __init__(self, gain: ArrayLike, dt: float) -> None:
        self.a = np.broadcast_to(np.asarray(gain, dtype=np.float64) * dt, (6,)).copy()
        self.y = np.zeros(6)
        self._u: FloatArray | None = None

    def reset(self) -> None:
        """Back to zero."""
        self.y = np.zeros(6)
        self._u = None

    def update(self, u: FloatArray) -> FloatArray:
        """Advance one tick with input ``u`` at this tick (it enters at the next)."""
        if self._u is not None:
            self.y = self.y + self.a * (self._u - self.y)
        self._u = np.asarray(u, dtype=np.float64).copy()
        return self.y
