"""Adaptive hybrid force/position control (Section 5.1.2, Fig. 7; Eq. 34-38).

Surface friction is neglected, so the contact force is normal to the plate: force control is needed only along
the plate normal (the task frame's y axis); x, z and the orientation track the taught positions and velocities.
Which law runs along y switches with the learned reference force f_r and the measured force f_s (Eq. 36-37):

    S'22 = u(f_r) OR u(f_s)      (force control)
    S22  = NOR(u(f_r), u(f_s))   (position control)

so letters are written under force control, moves between letters happen under position control, a receding
plate is approached under force control and a plate that hits the pen between letters is pushed off under
force control with f_r = 0 (the paper's case analysis). ``u`` is a unit step with a small threshold (the sensor's
noise would otherwise flip it).

Along the normal, the force law commands the pen's penetration into the surface: the surface position predicted
by :class:`~itech_arm.control.surface.SurfaceObserver` plus ``(f_r + PID(f_r - f_s)) / k`` (k the contact
stiffness); in position mode the taught height above the plate is kept relative to the predicted surface, which
is the reference update of Eq. 38 with the plate's motion predicted instead of integrated (Eq. 38 itself is
available, ``reference_update="eq38"``). The task-space computed torque of :class:`TaskSpace` turns the
resulting accelerations into joint torques, and the measured contact force is compensated through J^T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from itech_arm.arm import Arm
from itech_arm.control.actuation import FrictionCompensation, TorqueLimits
from itech_arm.control.surface import ContactModel, SurfaceObserver
from itech_arm.control.task_space import TaskSpace
from itech_arm.control.teaching import Stage2Gains, TaskReference, ToolCompensation
from itech_arm.robot import Command, Controller, Mode, State

FloatArray = NDArray[np.float64]


def unit_step(f: float, threshold: float = 0.0) -> int:
    """u(f) of Eq. 36-37: 1 if ``f > threshold`` else 0 (u(0) = 0, so zero force selects position control).

    >>> unit_step(0.0), unit_step(2.0), unit_step(0.1, threshold=0.15)
    (0, 1, 0)
    """
    return 1 if f > threshold else 0


def selection_matrices(f_r: float, f_s: float, threshold: float = 0.0) -> tuple[FloatArray, FloatArray]:
    """Eq. 34-37: ``S = diag(1, S22, 1, 1, 1, 1)`` (position control) and ``S' = diag(0, S'22, 0, 0, 0, 0)``
    (force control), ``S'22 = u(f_r) OR u(f_s)``, ``S22 = NOR(u(f_r), u(f_s))``; ``S + S' = I``.

    >>> S, Sf = selection_matrices(2.5, 0.0)   # contact expected, the plate has receded: force control
    >>> np.diag(S).tolist(), np.diag(Sf).tolist()
    ([1.0, 0.0, 1.0, 1.0, 1.0, 1.0], [0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    >>> np.diag(selection_matrices(0.0, 0.0)[0]).tolist()  # free motion between letters: position control
    [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    """
    force = unit_step(f_r, threshold) | unit_step(f_s, threshold)  # Eq. 37
    S = np.eye(6)
    S[1, 1] = float(1 - force)  # Eq. 36: NOR
    return S, np.eye(6) - S  # Eq. 35: S' = I - S


class ReferenceUpdate:
    """Eq. 38: ``x_r <- x_r - int e_y u(f_s) u(|e_y| - eps) dt`` with ``e = x_r - x``: while in contact and the
    normal position error exceeds the dead band ``eps`` (m), the reference follows the plate, so that moves
    between letters keep their clearance. Returns the accumulated offset (m) along the normal.

    >>> r = ReferenceUpdate(eps=0.001, dt=0.001)
    >>> for _ in range(100):
    ...     off = r.update(e_y=0.005, f_s=2.0)
    >>> round(off, 6)  # 0.1 s at 5 mm error: the reference moved back by 0.5 mm
    -0.0005
    """

    def __init__(self, eps: float, dt: float, f_threshold: float = 0.0) -> None:
        self.eps = eps
        self.dt = dt
        self.f_threshold = f_threshold
        self.offset = 0.0

    def update(self, e_y: float, f_s: float) -> float:
        """One tick with the normal position error ``e_y`` (m) and the measured force ``f_s`` (N)."""
        self.offset -= e_y * unit_step(f_s, self.f_threshold) * unit_step(abs(e_y), self.eps) * self.dt
        return self.offset


@dataclass(frozen=True)
class ForceGains:
    """The force law along the normal, as a commanded penetration: proportional and derivative (s) and integral
    (1/s) gains on the force error (dimensionless after division by the contact stiffness), the switching
    threshold (N), and the most the integral may add (N)."""

    kp: float = 0.3
    kd: float = 0.01
    ki: float = 15.0
    threshold: float = 0.15
    integral_limit: float = 5.0
    approach_speed: float = 0.040  # m/s, towards a plate that is expected but not felt (and not predicted)
    omega: float = 60.0  # rad/s, the force loop's bandwidth while touching
    zeta: float = 1.0


class Hybrid(Controller):
    """The application stage: the taught motion and the learned force on a (possibly moving) plate.

    Args:
        arm: the arm.
        reference: the taught motion in task space (from the stage-1 encoders).
        f_ref: the learned force reference, one value per control tick (N).
        contact: the contact model the controller assumes (identified from the learning run).
        gains: position gains (the stage-2 nominal gains by default) and ``K``, their stiffness scale.
        force: the force law's gains.
        reference_update: ``"predict"`` (the surface observer, default) or ``"eq38"`` (the paper's update).
        eps: Eq. 38's dead band (m).
    """

    def __init__(
        self,
        arm: Arm,
        reference: TaskReference,
        f_ref: ArrayLike,
        contact: ContactModel,
        *,
        gains: Stage2Gains | None = None,
        K: float = 1.0,
        force: ForceGains | None = None,
        reference_update: str = "predict",
        eps: float = 0.002,
        payload_kg: float = 0.0,
        estimate_normal: bool = False,
        normal_time_constant: float = 0.3,
    ) -> None:
        if reference_update not in ("predict", "eq38"):
            raise ValueError(f"reference_update must be 'predict' or 'eq38', got {reference_update!r}")
        self.arm = arm
        self.ref = reference
        self.f_ref = np.asarray(f_ref, dtype=np.float64)
        if self.f_ref.shape != reference.t.shape:
            raise ValueError("f_ref must have one value per reference sample")
        self.contact = contact
        self.n = np.asarray(contact.normal, dtype=np.float64)
        self._n0 = self.n.copy()
        self.Pt = np.eye(3) - np.outer(self.n, self.n)
        self.kp, self.kd, self.ki = (gains or Stage2Gains()).matrices(K)
        self.fg = force or ForceGains()
        self.mode = reference_update
        self.estimate_normal = estimate_normal
        self._mag_prev = 0.0
        self._normal_gain = 1.0 / max(normal_time_constant, 1e-6)
        self.ts = TaskSpace(arm, payload_kg)
        self.comp = ToolCompensation(arm, payload_kg)
        dt = float(reference.t[1] - reference.t[0])
        self.dt = dt
        self.observer = SurfaceObserver(contact, dt)
        self.eq38 = ReferenceUpdate(eps, dt, self.fg.threshold)
        self.limits = TorqueLimits(arm)
        self.saturation = self.limits.saturation
        self.friction = FrictionCompensation(arm)
        self._integral = np.zeros(6)
        self._fi = 0.0  # the force law's integral (N)
        self._e_prev = 0.0
        self._approach = 0.0  # m, how far the pen has advanced looking for a plate it has not felt yet
        self._f_lp = 0.0
        self._F_max = np.array([30.0, 30.0, 30.0, 3.0, 3.0, 3.0])
        self._lp = 1.0 - np.exp(-2 * np.pi * 25.0 * dt)
        taught_y = reference.x[:, :3] @ self.n
        self._h_taught = taught_y - contact.y0  # the taught height relative to the (still) plate's surface
        self._fr_dot = np.gradient(self.f_ref, reference.t)
        # what the controller did, for plots and metrics (one value per tick, filled as it runs)
        n = len(reference.t)
        self.trace_force_mode = np.zeros(n, dtype=np.int8)
        self.trace_f_s = np.zeros(n)
        self.trace_surface = np.zeros(n)
        self.trace_y_cmd = np.zeros(n)
        self.trace_normal = np.zeros((n, 3))

    def reset(self) -> None:
        self._integral[:] = 0.0
        self._fi = 0.0

    def update(self, state: State) -> Command:
        ts, n, fg = self.ts, self.n, self.fg
        t0, rate, last = self.ref._index
        k = int((state.t - t0) * rate + 0.5)
        k = 0 if k < 0 else (last if k > last else k)
        x_ref, xd_ref, xdd_ref = self.ref.x[k], self.ref.xd[k], self.ref.xdd[k]
        ts.update(state.q, state.qd, x_ref[3:])
        Fs = self.comp.external_frame0(state.wrench, ts.sensor_rotation())
        np.clip(Fs, -self._F_max, self._F_max, out=Fs)  # an impact must not become a torque kick
        if self.estimate_normal:
            n = self._update_normal(Fs)
        f_s = -float(n @ Fs[:3])  # the plate pushes the pen towards the robot: compression positive
        f_r = float(self.f_ref[k])
        p = ts.x[:3]
        y = float(n @ p)
        self.observer.observe(state.t, y, f_s)
        s, s_dot, s_ddot = self.observer.predict(state.t)
        force_mode = unit_step(f_r, fg.threshold) | unit_step(f_s, fg.threshold)  # Eq. 37: S'22
        c = self.contact
        y_taught = c.y0 + float(self._h_taught[k])
        eq38 = self.eq38.update(y_taught + self.eq38.offset - y, f_s)  # Eq. 38 runs while in contact
        f_prev = self._f_lp
        self._f_lp += self._lp * (f_s - self._f_lp)  # the force for the D term, low-passed (sensor noise)
        f_rate = (self._f_lp - f_prev) / self.dt
        if force_mode:
            e_f = f_r - self._f_lp
            if f_s > fg.threshold or self.observer.confident:
                self._approach = 0.0
            else:  # force expected, nothing felt yet and no model of the plate: advance to find it
                self._approach += fg.approach_speed * self.dt
            self._fi = min(max(self._fi + fg.ki * (f_r - f_s) * self.dt, -fg.integral_limit), fg.integral_limit)
            de = (e_f - self._e_prev) / self.dt
            self._e_prev = e_f
            f_cmd = max(f_r + fg.kp * (f_r - f_s) + fg.kd * de + self._fi, -fg.integral_limit)
            y_cmd = c.y0 + s + self._approach + f_cmd / c.stiffness
            yd_cmd = s_dot + float(self._fr_dot[k]) / c.stiffness
            ydd_cmd = s_ddot
        else:
            self._fi *= 0.99  # the integral fades between letters
            self._e_prev = 0.0
            self._approach = 0.0
            offset = s if self.mode == "predict" else eq38
            y_cmd = y_taught + offset
            yd_cmd = float(n @ xd_ref[:3]) + (s_dot if self.mode == "predict" else 0.0)
            ydd_cmd = float(n @ xdd_ref[:3]) + (s_ddot if self.mode == "predict" else 0.0)
        # the normal component replaced, the in-plane components and the orientation as taught (S and S')
        xr = x_ref.copy()
        xdr = xd_ref.copy()
        xddr = xdd_ref.copy()
        xr[:3] = self.Pt @ x_ref[:3] + n * y_cmd
        xdr[:3] = self.Pt @ xd_ref[:3] + n * yd_cmd
        xddr[:3] = self.Pt @ xdd_ref[:3] + n * ydd_cmd
        e = xr - ts.x
        self._integral += e * self.dt
        self._integral[:3] -= n * float(n @ self._integral[:3]) * (1.0 if force_mode else 0.0)
        a = xddr + self.kp * e + self.kd * (xdr - ts.x_dot) + self.ki * self._integral
        if force_mode and f_s > fg.threshold:
            # touching: the force law sets the normal acceleration directly, the penetration being measured by the
            # force itself (delta = f / k): a_n = s_ddot + w^2 (f_cmd - f) / k - 2 zeta w f_dot / k
            wf = fg.omega
            # (the plate's acceleration as feedforward only from a fitted model: the tracker's is measured through
            # the pen itself, and feeding it back makes the contact chatter)
            ff = s_ddot if self.observer.confident else 0.0
            a_n = ff + (wf * wf * (f_cmd - self._f_lp) - 2.0 * fg.zeta * wf * f_rate) / c.stiffness
            a[:3] += n * (a_n - float(n @ a[:3]))
        tau = ts.torque(a)
        tau -= ts.sensor_jacobian().T @ Fs  # compensate the contact force acting on the motion
        tau = self.limits(tau + self.friction(state.qd))
        self.trace_force_mode[k] = force_mode
        self.trace_f_s[k] = f_s
        self.trace_surface[k] = s
        self.trace_y_cmd[k] = y_cmd
        self.trace_normal[k] = n
        return Command(Mode.TORQUE, tau)

    def _update_normal(self, Fs: FloatArray) -> FloatArray:
        """Beyond the paper (its Section 5.1.4 names it future work): with surface friction neglected the contact
        force is normal to the plate, so its measured direction is the plate's normal. While the pen presses
        with more than 1 N, the estimate follows that direction through a first-order filter, and the selection
        frame (force control along it, position control across it) turns with it."""
        f = Fs[:3]
        mag = float(np.sqrt(f @ f))
        quiet = abs(mag - self._mag_prev) < 30.0 * self.dt  # impacts carry the pen's inertia: skip them
        self._mag_prev = mag
        if mag > 1.5 and quiet:
            n = self.n + (self._normal_gain * self.dt) * (-f / mag - self.n)
            n = n / float(np.sqrt(n @ n))
            if float(n @ self._n0) > math.cos(math.radians(35.0)):  # never further than 35 deg from the taught one
                self.n = n
                self.Pt = np.eye(3) - np.outer(self.n, self.n)
        return self.n


def condition_reference(f: ArrayLike, rate: float, max_rate: float = 25.0) -> FloatArray:
    """The learned force made usable as a reference: negative values to zero, and its rate of change clipped to
    ``max_rate`` (N/s) forwards and backwards in time (so spikes at touch-down and release are cut symmetrically).

    >>> np.round(condition_reference([0, 0, 5, 5, 0, 0], rate=10.0, max_rate=25.0), 2).tolist()
    [0.0, 0.0, 2.5, 2.5, 0.0, 0.0]
    """
    x = np.maximum(np.asarray(f, dtype=np.float64), 0.0)
    step = max_rate / rate
    out = x.copy()
    for k in range(1, len(out)):  # rising edges: at most `step` above the previous sample
        out[k] = min(out[k], out[k - 1] + step)
    for k in range(len(out) - 2, -1, -1):  # falling edges, in reverse
        out[k] = min(out[k], out[k + 1] + step)
    return out
