"""Where is the plate? An observer of the writing surface from what the arm measures.

While the pen touches the plate, the surface lies behind the pen tip by the contact's penetration, and the
penetration follows from the measured normal force through the contact's spring-damper model
(``f = k delta + c delta_dot``, inverted as a first-order filter). So every tick in contact gives a sample of the
surface's position along its normal, from the encoders (tool position) and the wrist sensor (force):

    s = n . p_tool - delta(f_s) - y0

(``y0`` the surface's rest position along the normal). The samples are fitted by least squares to a drift plus
a sinusoid of estimated frequency, ``s(t) = a + b (t - t_m) + c sin(w t) + d cos(w t)``, which covers a still
plate, a ramp and the paper's sinusoidal plate (30 mm at 2 rad/s) without being told which; until enough of a
period has been seen, a straight line through the latest samples is extrapolated for a short horizon. The
prediction lets the pen keep its clearance from a moving plate between letters and meet it at matched speed.

Only encoder, sensor and clock values enter: it runs unchanged on the real arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class ContactModel:
    """The pen-plate contact as the controller knows it: stiffness (N/m), damping (N s/m), the surface's rest
    position along the normal (m, frame 0) and the normal (unit, frame 0, away from the robot)."""

    stiffness: float
    damping: float
    y0: float
    normal: tuple[float, float, float] = (0.0, 1.0, 0.0)

    @staticmethod
    def identify(y: FloatArray, yd: FloatArray, f: FloatArray, normal: FloatArray, f_min: float = 0.5) -> ContactModel:
        """Least-squares ``f = k (y - y0) + c yd`` over samples with ``f > f_min`` (N), from a run on a still
        plate: ``y``, ``yd`` the tool's normal position and rate (m, m/s), ``f`` the measured normal force (N).

        >>> y = np.linspace(0.4, 0.4003, 50); f = 10000 * (y - 0.4)
        >>> cm = ContactModel.identify(y, np.zeros(50), f, np.array([0, 1.0, 0]), f_min=0.1)
        >>> round(cm.stiffness), round(cm.y0, 6)
        (10000, 0.4)
        """
        m = f > f_min
        if m.sum() < 10:
            raise ValueError("cannot identify the contact: fewer than 10 samples with force above f_min")
        A = np.column_stack([y[m], yd[m], np.ones(int(m.sum()))])
        (k, c, b), *_ = np.linalg.lstsq(A, f[m], rcond=None)
        if not k > 0:
            raise ValueError(f"identified contact stiffness {k:.1f} N/m is not positive")
        return ContactModel(
            float(k), float(max(c, 0.0)), float(-b / k), (float(normal[0]), float(normal[1]), float(normal[2]))
        )


class SurfaceObserver:
    """Samples the surface while in contact and predicts it (``predict(t) -> (s, s_dot, s_ddot)``, metres from
    the rest position along the normal). ``confident`` tells whether a sinusoid fit is in use."""

    def __init__(
        self,
        contact: ContactModel,
        dt: float,
        *,
        f_min: float = 0.3,
        sample_every: int = 10,
        window: float = 8.0,
        refit_every: float = 0.2,
        omegas: tuple[float, float] = (0.3, 8.0),
        max_residual: float = 150e-6,
        settle: int = 60,
        f_sample: float = 0.5,
        max_force_rate: float = 30.0,
        tracker_bandwidth: float = 30.0,
    ) -> None:
        self.max_residual = max_residual
        self.settle = settle
        self.f_sample = f_sample
        self.max_force_rate = max_force_rate
        self._f_lp = 0.0
        self._lp = 1.0 - math.exp(-2 * math.pi * 20.0 * dt)
        self.c = contact
        self.dt = dt
        self.f_min = f_min
        self.sample_every = sample_every
        self.window = window
        self.refit_every = refit_every
        self.omega_range = omegas
        self._delta = 0.0
        self._k = 0
        self._ts: list[float] = []
        self._ss: list[float] = []
        self._last_fit = -math.inf
        self.model: tuple[float, ...] | None = None  # (a, b, t_m, c, d, w)
        self.line: tuple[float, float, float] | None = None  # (s0, rate, t0)
        self.omega: float | None = None
        self.residual = math.inf
        self.prediction_error = math.inf
        self.confident = False
        self.now = 0.0
        self._t_now = -math.inf
        # a third-order tracker of the surface (position, rate, acceleration) with a triple pole at -w_t
        wt = tracker_bandwidth
        self._gains = (3.0 * wt, 3.0 * wt * wt, wt**3)
        self._trk = (0.0, 0.0, 0.0)
        self._tracking = False

    @property
    def touching(self) -> bool:
        """True if the last tick was in contact."""
        return self._k > 0

    def observe(self, t: float, y: float, f: float) -> None:
        """One tick: tool normal position ``y`` (m, frame 0) and measured normal force ``f`` (N)."""
        c = self.c
        f_prev = self._f_lp
        self._f_lp += self._lp * (f - self._f_lp)
        f_rate = (self._f_lp - f_prev) / self.dt
        dt = self.dt
        ts, tv, ta = self._trk
        if f > self.f_min:
            ts, tv = ts + dt * tv + 0.5 * dt * dt * ta, tv + dt * ta  # the tracker's prediction step
            # penetration from the force through k delta + c delta_dot = f (implicit Euler: stable at any k dt / c)
            a = dt / max(c.damping, 1e-9)
            self._delta = (self._delta + a * f) / (1.0 + a * c.stiffness)
            self._k += 1
            self.now = y - self._delta - c.y0  # the surface right now, while touching it
            self._t_now = t
            if not self._tracking:
                ts, tv, ta = self.now, 0.0, 0.0  # a fresh contact: the surface is here
                self._tracking = True
            r = self.now - ts
            l1, l2, l3 = self._gains
            ts, tv, ta = ts + dt * l1 * r, tv + dt * l2 * r, ta + dt * l3 * r
            # keep samples once the contact has settled (the force-to-penetration filter lags a fresh impact)
            quiet = abs(f_rate) < self.max_force_rate  # quasi-static: the spring-damper inversion holds
            if self._k > self.settle and f > self.f_sample and quiet and self._k % self.sample_every == 0:
                self._ts.append(t)
                self._ss.append(self.now)
        else:
            self._delta = 0.0
            self._k = 0
            self._tracking = False  # contact lost: the tracker holds its last estimate (no extrapolation)
        self._trk = (ts, tv, ta)
        if t - self._last_fit >= self.refit_every and len(self._ts) >= 5:
            self._fit(t)
            self._last_fit = t

    def _fit(self, t: float) -> None:
        while self._ts and self._ts[0] < t - self.window:
            self._ts.pop(0)
            self._ss.pop(0)
        T = np.array(self._ts)
        S = np.array(self._ss)
        if len(T) < 5:
            return
        # a straight line through the last 0.3 s of contact, for short extrapolation
        recent = T >= T[-1] - 0.3
        if recent.sum() >= 3:
            b, a = np.polyfit(T[recent] - T[-1], S[recent], 1)
            self.line = (float(a), float(b), float(T[-1]))
        else:
            self.line = (float(S[-1]), 0.0, float(T[-1]))
        span = float(T[-1] - T[0])
        if span < 1.0 or len(T) < 40:
            self.confident = False
            return
        tm = float(T.mean())
        if self.omega is None or not self.confident:
            cands = np.geomspace(self.omega_range[0], self.omega_range[1], 80)
        else:
            cands = self.omega * np.array([0.97, 0.985, 1.0, 1.015, 1.03])
        # Choose the frequency by how well a fit on the older samples predicts the newest ones (the controller
        # extrapolates: a frequency that merely interpolates the gaps would fool an in-sample residual).
        cut = T[0] + 0.7 * span
        train, test = T <= cut, T > cut

        def held_out(w: float) -> float:
            A = np.column_stack([np.ones_like(T), T - tm, np.sin(w * T), np.cos(w * T)])
            x, *_ = np.linalg.lstsq(A[train], S[train], rcond=None)
            return float(np.sqrt(np.mean((A[test] @ x - S[test]) ** 2))) if test.any() else 0.0

        errs = [held_out(float(w)) for w in cands]
        i = int(np.argmin(errs))
        # refine between the grid's neighbours (golden-section search on the held-out error)
        lo = float(cands[max(i - 1, 0)])
        hi = float(cands[min(i + 1, len(cands) - 1)])
        g = (math.sqrt(5.0) - 1.0) / 2.0
        a, b = hi - g * (hi - lo), lo + g * (hi - lo)
        fa, fb = held_out(a), held_out(b)
        for _ in range(18):
            if fa < fb:
                hi, b, fb = b, a, fa
                a = hi - g * (hi - lo)
                fa = held_out(a)
            else:
                lo, a, fa = a, b, fb
                b = lo + g * (hi - lo)
                fb = held_out(b)
        w, pred_err = (a, fa) if fa < fb else (b, fb)
        if errs[i] < pred_err:
            w, pred_err = float(cands[i]), errs[i]
        A = np.column_stack([np.ones_like(T), T - tm, np.sin(w * T), np.cos(w * T)])
        x, *_ = np.linalg.lstsq(A, S, rcond=None)
        res = A @ x - S
        mad = float(np.median(np.abs(res)))
        keep = np.abs(res) <= max(4.0 * mad, 20e-6)  # one robust pass: drop impacts the filter got wrong
        if keep.sum() >= 20 and not keep.all():
            x, *_ = np.linalg.lstsq(A[keep], S[keep], rcond=None)
            res = res[keep]
        self.omega = w
        self.model = (float(x[0]), float(x[1]), tm, float(x[2]), float(x[3]), w)
        self.residual = float(np.sqrt(np.mean(res**2)))
        self.prediction_error = pred_err
        amp = math.hypot(x[2], x[3])
        # trust the sinusoid when it predicted held-out samples to a fraction of a millimetre and the samples span
        # enough of its period (or the plate barely moves)
        self.confident = pred_err < self.max_residual and (amp < 0.5e-3 or span * w > 0.6 * TWO_PI)

    def predict(self, t: float) -> tuple[float, float, float]:
        """Surface displacement (m), rate (m/s) and acceleration (m/s^2) along the normal at ``t``; zero before
        any contact."""
        if self.confident and self.model is not None:
            a, b, tm, c, d, w = self.model
            sw, cw = math.sin(w * t), math.cos(w * t)
            return (a + b * (t - tm) + c * sw + d * cw, b + w * (c * cw - d * sw), -w * w * (c * sw + d * cw))
        if self._tracking:  # touching: the tracker
            return self._trk
        return self._trk[0], 0.0, 0.0  # not touching and no model: the last surface seen, held
