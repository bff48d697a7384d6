"""Where is the plate? The contact and the writing surface, observed from what the arm measures.

While the pen touches the plate, the surface lies behind the pen tip by the contact's penetration, and the
penetration follows from the measured normal force through the contact's spring-damper model
(``f = k delta + c delta_dot``, inverted as a first-order filter; ``k``, ``c`` identified from the learning run by
:func:`identify_contact`). So every tick in contact gives a sample of the surface's position along its normal,
from the encoders (tool position) and the wrist sensor (force):

    s = n . p_tool - delta(f_s) - y0

(``y0`` the surface's rest position along the normal). The samples are fitted by least squares to a drift plus
a sinusoid of estimated frequency, ``s(t) = a + b (t - t_m) + c sin(w t) + d cos(w t)``, which covers a still
plate, a ramp and the paper's sinusoidal plate without being told which; when one sinusoid does not predict, a
second one is tried (its frequency chosen the same way). The model is trusted only while it
predicts: its frequency is chosen on held-out samples, and once trusted every new sample is compared with its
prediction; when that residual grows (a plate that is not one sinusoid, a plate that changed its motion) the
observer drops the model and falls back to a model-free tracker of the surface (position, rate, acceleration:
the least-squares quadratic of the last quarter second's samples, :class:`LocalQuadratic`), extrapolated for at
most ``horizon`` s after the pen leaves the surface. Before the model, that tracker is all that knows where a
plate is going: a pen touching a plate at its turning point, which then recedes at 0.24 m/s^2 (15 mm, 4 rad/s),
follows it with the tracker's acceleration, and finds it again where the tracker's curve said it would be.

**Delays.** The wrist sensor's reading may be older than the encoders' (``sensor_delay``: a UDP stream, a
filter). The observer aligns each force sample with the tool position of its own time, and gives the contact's
state now (:attr:`SurfaceObserver.penetration`, :attr:`SurfaceObserver.penetration_rate`) as the measured
penetration carried forward by what the encoders saw the pen do since, minus what the surface did (its
tracked rate and acceleration): a prediction across the delay from the identified contact and the surface model.

Only encoder, sensor and clock values enter: it runs unchanged on the real arm.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from itech_arm.addressed import Block, block_at, floats, ints, rows
from itech_arm.arm import Arm
from itech_arm.compiled import array, kernel
from itech_arm.compiled import entry as typed_entry

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
TWO_PI = 2.0 * math.pi
DRIFT_CYCLES = 0.6  # the least part of its period over which a sinusoid is told from a drift
# a sinusoid fitted on noisy samples is trusted while its held-out error is within this many times its own residual,
# where that is above max_residual: through the hil stack's loaded 100 Hz FC23 loop the samples' timing made them
# 70-100 um noisy (13-15 um before) and refits of the right sinusoid (2 rad/s, the plate's) predicted held-out
# samples to 110-210 um; dropped at 150 um each time, the plate model was gone for the last letter, the tracker held
# a surface 60 mm off and the pen struck the plate coming back at 75 mm/s (22 N). A wrong model predicts far worse
# than it fits; on clean samples (residual under max_residual / HELD_OUT_NOISE = 60 um: every simulator run
# measured) nothing changes
HELD_OUT_NOISE = 2.5


def _drift(T: FloatArray, tm: float, drift: bool) -> FloatArray:
    """The surface model's drift column (``T - tm``, s), or zeros for a model without drift."""
    return T - tm if drift else np.zeros_like(T)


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


def identify_contact(arm: Arm, t: FloatArray, q: FloatArray, f: FloatArray, normal: FloatArray) -> ContactModel:
    """The contact's stiffness, damping and rest position from a run on a still plate (the learning run: stage 2
    replays the motion stiffly and the sensor measures the force): least squares of the measured normal force
    ``f`` (N) on the tool's normal position (from the encoders ``q`` through forward kinematics) and its rate.

    >>> arm = Arm.default()
    >>> q = np.repeat(arm.home[None], 200, axis=0); t = np.arange(200) * 1e-3
    >>> y = arm.fk_batch(q)[:, 1, 3]; q[:, 0] += np.linspace(0.0, 4e-3, 200)   # the pen moves into the plate
    >>> d = arm.fk_batch(q)[:, 1, 3] - y[0]                                     # by up to a millimetre
    >>> cm = identify_contact(arm, t, q, 8000.0 * np.abs(d), np.array([0, np.sign(d[-1]), 0]))
    >>> round(cm.stiffness)
    8000
    """
    P = arm.fk_batch(q)[:, :3, 3]
    y = P @ normal
    yd = np.gradient(y, t)
    return ContactModel.identify(y, yd, f, normal)


@kernel
def pairwise_block(a: FloatArray, lo: int, n: int) -> float:
    """``a[lo:lo + n].sum()`` for ``n`` up to 128 as numpy adds it: eight running sums, then the rest in turn
    (fewer than eight: in turn from 0)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    m = n - n % 8
    while i < m:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res  # type: ignore[no-any-return]


@kernel
def pairwise_sum(a: FloatArray, n: int) -> float:
    """``a[:n].sum()`` as numpy adds a contiguous float64 array, to the last bit: its pairwise summation (blocks of
    up to 128 summed by :func:`pairwise_block`; above, the two halves, the first a multiple of 8 long, summed
    apart and added). Without recursion (numba's cache does not take recursive kernels): the halves' tree walked
    with a stack."""
    los = np.empty(64, dtype=np.int64)
    ns = np.empty(64, dtype=np.int64)
    stage = np.zeros(64, dtype=np.int64)
    left = np.empty(64)
    los[0], ns[0], stage[0] = 0, n, 0
    top = 0
    ret = 0.0
    while top >= 0:
        lo, m = los[top], ns[top]
        if m <= 128:
            ret = pairwise_block(a, lo, m)
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        if stage[top] == 0:  # the first half
            stage[top] = 1
            top += 1
            los[top], ns[top], stage[top] = lo, half, 0
        elif stage[top] == 1:  # its sum kept, the second half
            left[top] = ret
            stage[top] = 2
            top += 1
            los[top], ns[top], stage[top] = lo + half, m - half, 0
        else:
            ret = left[top] + ret
            top -= 1
    return ret


@kernel
def held_out_error(T: FloatArray, S: FloatArray, trend: FloatArray, n_train: int, w: float) -> float:
    """The held-out prediction error (m, RMS) of the surface model at frequency ``w`` (rad/s): ``s(t) = a + b
    trend + c sin(w t) + d cos(w t)`` fitted by least squares (LAPACK's gelsd, as numpy's lstsq) to the first
    ``n_train`` samples ``(T, S)``, evaluated on the rest (0 without any); :func:`held_out_error_plain` in numpy."""
    m = T.shape[0]
    A = np.empty((m, 4))
    for i in range(m):
        A[i, 0] = 1.0
        A[i, 1] = trend[i]
        A[i, 2] = np.sin(w * T[i])
        A[i, 3] = np.cos(w * T[i])
    x = np.linalg.lstsq(A[:n_train], S[:n_train], 2.220446049250313e-16 * max(n_train, 4))[0]  # numpy's rcond
    k = m - n_train
    if k <= 0:
        return 0.0
    r = np.dot(A[n_train:], x)  # (BLAS, as numpy's A @ x)
    for i in range(k):
        d = r[i] - S[n_train + i]
        r[i] = d * d
    return math.sqrt(pairwise_sum(r, k) / k)


_HELD_OUT: list[Any] = []


def held_out_entry() -> Any:
    """:func:`held_out_error`'s compiled code for contiguous float64 samples (:func:`~itech_arm.compiled.entry`:
    called without numba's dispatch), compiled or loaded from numba's cache at the first call in a process: when
    the first observer is made (:class:`SurfaceObserver`), not at its first refit, where loading it cost about
    20 ms of the control loop."""
    if not _HELD_OUT:
        from numba import types

        C1 = array(1, "C")
        _HELD_OUT.append(typed_entry(held_out_error, C1, C1, C1, types.int64, types.float64))
    return _HELD_OUT[0]


def held_out_error_plain(T: FloatArray, S: FloatArray, trend: FloatArray, n_train: int, w: float) -> float:
    """:func:`held_out_error` in numpy."""
    A = np.column_stack([np.ones_like(T), trend, np.sin(w * T), np.cos(w * T)])
    x, *_ = np.linalg.lstsq(A[:n_train], S[:n_train], rcond=None)
    return float(np.sqrt(np.mean((A[n_train:] @ x - S[n_train:]) ** 2))) if n_train < len(T) else 0.0


class LocalQuadraticPlain:
    """The surface's recent motion, model-free: the least-squares quadratic through the samples of the last
    ``window`` s, evaluated at the newest one (position, rate, acceleration). Samples from an earlier contact stay
    in the window, so a contact that resumes after a short gap continues the same curve. Below ``quadratic_span``
    s of samples the acceleration is not told from the noise and the fit is a straight line. O(1) per sample:
    running sums of the powers of time (about an origin moved up to each newest sample every ``window`` s).

    (:class:`LocalQuadratic` is the same in compiled kernels; this is the Python it is tested against.)

    >>> fit = LocalQuadraticPlain(window=0.25)
    >>> for i in range(200):  # a surface at 1 mm, receding at 10 mm/s and accelerating at 0.2 m/s^2
    ...     t = 0.001 * i
    ...     fit.add(t, 0.001 + 0.01 * t + 0.1 * t * t)
    >>> s, v, a = fit.evaluate()
    >>> round(s * 1e3, 4), round(v * 1e3, 3), round(a, 4)
    (6.9501, 49.8, 0.2)
    """

    def __init__(self, window: float = 0.25, quadratic_span: float = 0.03, min_samples: int = 4) -> None:
        self.window = window
        self.quadratic_span = quadratic_span
        self.min_samples = min_samples
        self._samples: deque[tuple[float, float]] = deque()
        self._origin = 0.0
        self._sums = [0.0] * 8  # sum of x^0..x^4, y, x y, x^2 y (x = t - origin)

    def clear(self) -> None:
        """Forget every sample."""
        self._samples.clear()
        self._sums = [0.0] * 8

    @property
    def t_last(self) -> float:
        """The newest sample's time (s; -inf without samples)."""
        return self._samples[-1][0] if self._samples else -math.inf

    @property
    def span(self) -> float:
        """The time from the oldest sample in the window to the newest (s; 0 with fewer than two)."""
        return self._samples[-1][0] - self._samples[0][0] if len(self._samples) > 1 else 0.0

    def add(self, t: float, y: float) -> None:
        """One sample ``y`` (m) at ``t`` (s, increasing); samples older than the window are dropped."""
        q = self._samples
        q.append((t, y))
        if t - self._origin > self.window:  # keep the powers of time small: re-origin at the newest sample
            self._origin = t
            while q and q[0][0] < t - self.window:
                q.popleft()
            self._sums = [0.0] * 8
            for tk, yk in q:
                self._accumulate(tk, yk, 1.0)
            return
        self._accumulate(t, y, 1.0)
        while q[0][0] < t - self.window:
            tk, yk = q.popleft()
            self._accumulate(tk, yk, -1.0)

    def _accumulate(self, t: float, y: float, sign: float) -> None:
        x = t - self._origin
        x2 = x * x
        m = self._sums
        m[0] += sign
        m[1] += sign * x
        m[2] += sign * x2
        m[3] += sign * x2 * x
        m[4] += sign * x2 * x2
        m[5] += sign * y
        m[6] += sign * x * y
        m[7] += sign * x2 * y

    def evaluate(self) -> tuple[float, float, float] | None:
        """Position (m), rate (m/s) and acceleration (m/s^2) of the fit at the newest sample; None with fewer
        than ``min_samples`` samples."""
        q = self._samples
        if len(q) < self.min_samples:
            return None
        S0, S1, S2, S3, S4, B0, B1, B2 = self._sums
        c = q[-1][0] - self._origin  # centre the sums on the newest sample (u = x - c)
        c2 = c * c
        U1 = S1 - c * S0
        U2 = S2 - 2.0 * c * S1 + c2 * S0
        V0 = B0
        V1 = B1 - c * B0
        if q[-1][0] - q[0][0] < self.quadratic_span:  # a straight line: [U0 U1; U1 U2] p = [V0 V1]
            det = S0 * U2 - U1 * U1
            if det <= 0.0:
                return None
            return (V0 * U2 - V1 * U1) / det, (S0 * V1 - U1 * V0) / det, 0.0
        U3 = S3 - 3.0 * c * S2 + 3.0 * c2 * S1 - c2 * c * S0
        U4 = S4 - 4.0 * c * S3 + 6.0 * c2 * S2 - 4.0 * c2 * c * S1 + c2 * c2 * S0
        V2 = B2 - 2.0 * c * B1 + c2 * B0
        # [S0 U1 U2; U1 U2 U3; U2 U3 U4] p = [V0 V1 V2], Cramer's rule; y(u) = p0 + p1 u + p2 u^2
        m11, m12, m13, m22, m23, m33 = S0, U1, U2, U2, U3, U4
        c11 = m22 * m33 - m23 * m23
        c12 = m13 * m23 - m12 * m33
        c13 = m12 * m23 - m13 * m22
        det = m11 * c11 + m12 * c12 + m13 * c13
        if det <= 0.0:
            return None
        c22 = m11 * m33 - m13 * m13
        c23 = m12 * m13 - m11 * m23
        c33 = m11 * m22 - m12 * m12
        p0 = (c11 * V0 + c12 * V1 + c13 * V2) / det
        p1 = (c12 * V0 + c22 * V1 + c23 * V2) / det
        p2 = (c13 * V0 + c23 * V1 + c33 * V2) / det
        return p0, p1, 2.0 * p2


# LocalQuadratic's state: the time origin (s), the oldest and the newest sample's times (s), the running sums
# (sum of x^0..x^4, y, x y, x^2 y with x = t - origin); its ring of samples holds (t, y) rows from ``start``, ``count``
LQ_ORIGIN, LQ_FIRST, LQ_LAST, LQ_SUMS, LQ_STATE = 0, 1, 2, 3, 11
LQ_START, LQ_COUNT = 0, 1


@kernel
def quadratic_accumulate(st: FloatArray, t: float, y: float, sign: float) -> None:
    """:meth:`LocalQuadraticPlain._accumulate`: one sample ``(t, y)`` into the running sums (``sign`` -1: out)."""
    x = t - st[LQ_ORIGIN]
    x2 = x * x
    m = LQ_SUMS
    st[m] += sign
    st[m + 1] += sign * x
    st[m + 2] += sign * x2
    st[m + 3] += sign * x2 * x
    st[m + 4] += sign * x2 * x2
    st[m + 5] += sign * y
    st[m + 6] += sign * x * y
    st[m + 7] += sign * x2 * y


@kernel
def quadratic_add(t: float, y: float, window: float, st: FloatArray, ring: FloatArray, ix: IntArray) -> None:
    """:meth:`LocalQuadraticPlain.add` on the ring (room for one more sample: the caller grows it): the sample
    appended, those older than ``window`` s dropped from the sums; every ``window`` s the origin moved up to the
    newest sample and the sums made afresh."""
    cap = ring.shape[0]
    j = (ix[LQ_START] + ix[LQ_COUNT]) % cap
    ring[j, 0], ring[j, 1] = t, y
    ix[LQ_COUNT] += 1
    st[LQ_LAST] = t
    if t - st[LQ_ORIGIN] > window:  # keep the powers of time small: re-origin at the newest sample
        st[LQ_ORIGIN] = t
        while ix[LQ_COUNT] > 0 and ring[ix[LQ_START], 0] < t - window:
            ix[LQ_START] = (ix[LQ_START] + 1) % cap
            ix[LQ_COUNT] -= 1
        for i in range(8):
            st[LQ_SUMS + i] = 0.0
        for i in range(ix[LQ_COUNT]):
            r = (ix[LQ_START] + i) % cap
            quadratic_accumulate(st, ring[r, 0], ring[r, 1], 1.0)
    else:
        quadratic_accumulate(st, t, y, 1.0)
        while ring[ix[LQ_START], 0] < t - window:
            r = ix[LQ_START]
            ix[LQ_START] = (r + 1) % cap
            ix[LQ_COUNT] -= 1
            quadratic_accumulate(st, ring[r, 0], ring[r, 1], -1.0)
    st[LQ_FIRST] = ring[ix[LQ_START], 0]


@kernel
def quadratic_evaluate(st: FloatArray, ix: IntArray, quadratic_span: float, min_samples: int, out: FloatArray) -> bool:
    """:meth:`LocalQuadraticPlain.evaluate` from the running sums: position, rate and acceleration of the fit at
    the newest sample into ``out``; False where there is none (too few samples, a singular fit)."""
    if ix[LQ_COUNT] < min_samples:
        return False
    m = LQ_SUMS
    S0, S1, S2, S3, S4, B0, B1, B2 = st[m], st[m + 1], st[m + 2], st[m + 3], st[m + 4], st[m + 5], st[m + 6], st[m + 7]
    c = st[LQ_LAST] - st[LQ_ORIGIN]  # centre the sums on the newest sample (u = x - c)
    c2 = c * c
    U1 = S1 - c * S0
    U2 = S2 - 2.0 * c * S1 + c2 * S0
    V0 = B0
    V1 = B1 - c * B0
    if st[LQ_LAST] - st[LQ_FIRST] < quadratic_span:  # a straight line: [U0 U1; U1 U2] p = [V0 V1]
        det = S0 * U2 - U1 * U1
        if det <= 0.0:
            return False
        out[0], out[1], out[2] = (V0 * U2 - V1 * U1) / det, (S0 * V1 - U1 * V0) / det, 0.0
        return True
    U3 = S3 - 3.0 * c * S2 + 3.0 * c2 * S1 - c2 * c * S0
    U4 = S4 - 4.0 * c * S3 + 6.0 * c2 * S2 - 4.0 * c2 * c * S1 + c2 * c2 * S0
    V2 = B2 - 2.0 * c * B1 + c2 * B0
    # [S0 U1 U2; U1 U2 U3; U2 U3 U4] p = [V0 V1 V2], Cramer's rule; y(u) = p0 + p1 u + p2 u^2
    m11, m12, m13, m22, m23, m33 = S0, U1, U2, U2, U3, U4
    c11 = m22 * m33 - m23 * m23
    c12 = m13 * m23 - m12 * m33
    c13 = m12 * m23 - m13 * m22
    det = m11 * c11 + m12 * c12 + m13 * c13
    if det <= 0.0:
        return False
    c22 = m11 * m33 - m13 * m13
    c23 = m12 * m13 - m11 * m23
    c33 = m11 * m22 - m12 * m12
    out[0] = (c11 * V0 + c12 * V1 + c13 * V2) / det
    out[1] = (c12 * V0 + c22 * V1 + c23 * V2) / det
    out[2] = 2.0 * ((c13 * V0 + c23 * V1 + c33 * V2) / det)
    return True


class LocalQuadratic:
    """The surface's recent motion, model-free: the least-squares quadratic through the samples of the last
    ``window`` s, evaluated at the newest one (position, rate, acceleration). Samples from an earlier contact stay
    in the window, so a contact that resumes after a short gap continues the same curve. Below ``quadratic_span``
    s of samples the acceleration is not told from the noise and the fit is a straight line. O(1) per sample:
    running sums of the powers of time (about an origin moved up to each newest sample every ``window`` s).
    Compiled (:func:`quadratic_add`, :func:`quadratic_evaluate`, on a ring of samples); :class:`LocalQuadraticPlain`
    is the Python it is tested against.

    >>> fit = LocalQuadratic(window=0.25)
    >>> for i in range(200):  # a surface at 1 mm, receding at 10 mm/s and accelerating at 0.2 m/s^2
    ...     t = 0.001 * i
    ...     fit.add(t, 0.001 + 0.01 * t + 0.1 * t * t)
    >>> s, v, a = fit.evaluate()
    >>> round(s * 1e3, 4), round(v * 1e3, 3), round(a, 4)
    (6.9501, 49.8, 0.2)
    """

    def __init__(self, window: float = 0.25, quadratic_span: float = 0.03, min_samples: int = 4) -> None:
        self.window = window
        self.quadratic_span = quadratic_span
        self.min_samples = min_samples
        self._st = np.zeros(LQ_STATE)
        self._ring = np.zeros((512, 2))
        self._ix = np.zeros(2, dtype=np.int64)
        self._out = np.zeros(3)
        self._typed: tuple[Any, Any] | None = None  # the kernels' typed entries (the first sample's)

    def clear(self) -> None:
        """Forget every sample."""
        self._ix[:] = 0
        self._st[LQ_SUMS:] = 0.0

    def __len__(self) -> int:
        return int(self._ix[LQ_COUNT])

    @property
    def t_last(self) -> float:
        """The newest sample's time (s; -inf without samples)."""
        return float(self._st[LQ_LAST]) if self._ix[LQ_COUNT] else -math.inf

    @property
    def span(self) -> float:
        """The time from the oldest sample in the window to the newest (s; 0 with fewer than two)."""
        return float(self._st[LQ_LAST] - self._st[LQ_FIRST]) if self._ix[LQ_COUNT] > 1 else 0.0

    def add(self, t: float, y: float) -> None:
        """One sample ``y`` (m) at ``t`` (s, increasing); samples older than the window are dropped."""
        ix = self._ix
        if ix[LQ_COUNT] == len(self._ring):
            self.grow()
        add = self._typed[0] if self._typed is not None else self._entries()[0]
        add(t, y, self.window, self._st, self._ring, ix)  # quadratic_add

    def grow(self) -> None:
        """Twice the ring's room, the samples in order from its start (a new array: the ring is full)."""
        ix = self._ix
        ring = self._ring
        order = (ix[LQ_START] + np.arange(len(ring))) % len(ring)
        self._ring = np.zeros((2 * len(ring), 2))
        self._ring[: len(ring)] = ring[order]
        ix[LQ_START] = 0

    def evaluate(self) -> tuple[float, float, float] | None:
        """Position (m), rate (m/s) and acceleration (m/s^2) of the fit at the newest sample; None with fewer
        than ``min_samples`` samples."""
        out = self._out
        evaluate = self._typed[1] if self._typed is not None else self._entries()[1]
        if not evaluate(self._st, self._ix, self.quadratic_span, self.min_samples, out):  # quadratic_evaluate
            return None
        return float(out[0]), float(out[1]), float(out[2])

    def _entries(self) -> tuple[Any, Any]:
        """:func:`quadratic_add` and :func:`quadratic_evaluate` compiled for this object's own arrays
        (:func:`~itech_arm.compiled.entry`: called without numba's per-call dispatch)."""
        from numba import types

        f64, i64 = types.float64, types.int64
        C1, C2, I1 = array(1, "C"), array(2, "C"), array(1, "C", "int64")
        self._typed = (
            typed_entry(quadratic_add, f64, f64, f64, C1, C2, I1),
            typed_entry(quadratic_evaluate, C1, I1, f64, i64, C1),
        )
        return self._typed


# --- the observer's tick, compiled -------------------------------------------------------------------------------
# SurfaceObserver's per-tick state and parameters, one float64 array (``SurfaceObserver._ob``; the attributes of the
# same names read and write it, :class:`_Slot`): what :func:`observer_observe` and :func:`observer_predict` take
(
    OB_DT,
    OB_SENSOR_DELAY,
    OB_F_MIN,
    OB_F_KEEP,
    OB_SURPRISE,
    OB_TRACK_SKIP,
    OB_MAX_FORCE_RATE,
    OB_SETTLE,
    OB_F_SAMPLE,
    OB_REFIT_EVERY,
    OB_HORIZON,
    OB_REACH,
    OB_MAX_HORIZON,
    OB_MARGIN,
    OB_K,
    OB_C,
    OB_Y0,
    OB_L1,
    OB_L2,
    OB_L3,
    OB_WINDOW,
    OB_QSPAN,
    OB_QMIN,
    OB_T_PREV,
    OB_T_NOW,
    OB_F_PREV,
    OB_TOUCHING,
    OB_CONFIDENT,
    OB_CONTACT_SINCE_S,
    OB_CONTACT_SINCE,
    OB_MEAS_PEN,
    OB_MEAS_RATE,
    OB_NOW,
    OB_HELD,
    OB_HELD_SET,
    OB_SEEN_LO,
    OB_SEEN_HI,
    OB_TRACKING,
    OB_TRK_S,
    OB_TRK_V,
    OB_TRK_A,
    OB_TRK_T,
    OB_RESUMED,
    OB_TRK_SPAN,
    OB_EVER_TOUCHED,
    OB_FIRST_TOUCH,
    OB_PEN,
    OB_PEN_RATE,
    OB_NEXT_SAMPLE,
    OB_LAST_FIT,
    OB_FALLBACKS,
    OB_ONLINE_RESIDUAL,
    OB_MODEL_SET,
    OB_MODEL,
) = range(54)  # (the model: 6 floats from OB_MODEL, then its swing)
OB_SWING = OB_MODEL + 6
OB_SECOND_SET, OB_SECOND, OB_SWING2 = OB_MODEL + 7, OB_MODEL + 8, OB_MODEL + 11
OB_SAMPLE_EVERY, OB_MAX_RESIDUAL, OB_SAMPLE_TS, OB_SAMPLE_P = OB_MODEL + 12, OB_MODEL + 13, OB_MODEL + 14, OB_MODEL + 15
OB_STATE = OB_SAMPLE_P + 3
# after the state (the compiled observer's own, not observe_plain's): the samples kept by the kernel and not yet in
# Python's lists (their count, then PENDING rows of the sample's time and point: OB_SAMPLE_TS, OB_SAMPLE_P), and how
# many samples there are, the lists' and those together (a refit is only asked for with 5 or more)
PENDING = 64
OB_PENDING, OB_SAMPLES, OB_PENDING_ROWS = OB_STATE, OB_STATE + 1, OB_STATE + 2
OB_SIZE = OB_PENDING_ROWS + 4 * PENDING
# what observer_observe leaves to Python (bits of its result): a trusted model dropped (its samples to forget), a
# surface sample to keep (OB_SAMPLE_TS, its point OB_SAMPLE_P; the model's online residual taken), a refit due (if
# there are samples enough), the tracker's ring full (nothing done: grow it and call again)
OBS_DROP, OBS_SAMPLE, OBS_FIT, OBS_ROOM = 1, 2, 4, 8
# (OBS_SAMPLE: the kernel's rows of samples are full, for Python's lists; a refit due only with samples enough)
HISTORY = 4096  # the encoders' history (t, y, yd) kept for the sensor's delay


@kernel
def observer_tracker_horizon(ob: FloatArray) -> float:
    """:meth:`SurfaceObserver.tracker_horizon` on the observer's state."""
    r = ob[OB_REACH]
    if r <= 0.0 or ob[OB_TRK_SPAN] < 0.5 * ob[OB_WINDOW]:
        return ob[OB_HORIZON]  # type: ignore[no-any-return]
    v, a = abs(ob[OB_TRK_V]), abs(ob[OB_TRK_A])
    if a > 1e-12:
        t = (math.sqrt(v * v + 2.0 * a * r) - v) / a  # |v| t + |a| t^2 / 2 = reach
    else:
        t = r / v if v > 1e-12 else math.inf
    return max(ob[OB_HORIZON], min(t, ob[OB_MAX_HORIZON]))  # type: ignore[no-any-return]


@kernel
def observer_predict_raw(ob: FloatArray, t: float) -> tuple[float, float, float]:
    """:meth:`SurfaceObserver._predict` (without a fitted slope): the trusted model's surface (m), rate (m/s) and
    acceleration (m/s^2) at ``t``, else the tracker's, extrapolated up to its horizon and held beyond."""
    if ob[OB_CONFIDENT] != 0.0 and ob[OB_MODEL_SET] != 0.0:
        m = OB_MODEL
        a, b, tm, c, d, w = ob[m], ob[m + 1], ob[m + 2], ob[m + 3], ob[m + 4], ob[m + 5]
        sw, cw = math.sin(w * t), math.cos(w * t)
        s, v, acc = a + b * (t - tm) + c * sw + d * cw, b + w * (c * cw - d * sw), -w * w * (c * sw + d * cw)
        if ob[OB_SECOND_SET] != 0.0:  # a second sinusoid
            c2, d2, w2 = ob[OB_SECOND], ob[OB_SECOND + 1], ob[OB_SECOND + 2]
            sw, cw = math.sin(w2 * t), math.cos(w2 * t)
            s, v, acc = s + c2 * sw + d2 * cw, v + w2 * (c2 * cw - d2 * sw), acc - w2 * w2 * (c2 * sw + d2 * cw)
        return s + 0.0, v, acc  # (+ the slope at the pen: none)
    if ob[OB_EVER_TOUCHED] == 0.0:
        return 0.0, 0.0, 0.0
    s, v, acc = ob[OB_TRK_S], ob[OB_TRK_V], ob[OB_TRK_A]
    dt = t - ob[OB_TRK_T]
    hz = observer_tracker_horizon(ob)
    if dt <= hz:  # the tracker, extrapolated (while touching: across the sensor's delay)
        return s + v * dt + 0.5 * acc * dt * dt, v + acc * dt, acc
    return s + v * hz + 0.5 * acc * hz * hz, 0.0, 0.0  # beyond its horizon: held where it ended


@kernel
def observer_predict(ob: FloatArray, t: float) -> tuple[float, float, float]:
    """:meth:`SurfaceObserver.predict` (without a fitted slope): the surface's displacement (m), rate (m/s) and
    acceleration (m/s^2) at ``t``, within ``margin`` of where it has been seen (and of a trusted model's swing)."""
    if ob[OB_EVER_TOUCHED] == 0.0 and ob[OB_CONFIDENT] == 0.0:  # nothing seen yet: the plate at rest
        return 0.0, 0.0, 0.0
    s, v, acc = observer_predict_raw(ob, t)
    lo, hi = ob[OB_SEEN_LO], ob[OB_SEEN_HI]
    if ob[OB_CONFIDENT] != 0.0 and ob[OB_MODEL_SET] != 0.0:  # a trusted model: within its own swing too
        swing = ob[OB_SWING]
        if ob[OB_SECOND_SET] != 0.0:
            swing += ob[OB_SWING2]
        centre = ob[OB_MODEL] + ob[OB_MODEL + 1] * (t - ob[OB_MODEL + 2]) + 0.0
        lo, hi = min(lo, centre - swing), max(hi, centre + swing)
    margin = ob[OB_MARGIN]
    if s < lo - margin or s > hi + margin:
        return min(max(s, lo - margin), hi + margin), 0.0, 0.0
    return s, v, acc


@kernel
def observer_stale(ob: FloatArray, t: float) -> bool:
    """:meth:`SurfaceObserver.stale` on the observer's state."""
    return (  # type: ignore[no-any-return]
        ob[OB_EVER_TOUCHED] != 0.0
        and ob[OB_CONFIDENT] == 0.0
        and ob[OB_TOUCHING] == 0.0
        and t - ob[OB_TRK_T] > observer_tracker_horizon(ob)
    )


@kernel
def observer_encoders_at(hist: FloatArray, hix: IntArray, t: float) -> tuple[float, float]:
    """:meth:`SurfaceObserver._encoders_at` on the history's ring (rows ``(t, y, yd)`` from ``hix[0]``,
    ``hix[1]`` of them): the tool's normal position and rate at ``t``, interpolated."""
    cap = hist.shape[0]
    start, count = hix[0], hix[1]
    later = (start + count - 1) % cap
    for i in range(count - 1, -1, -1):
        r = (start + i) % cap
        tk = hist[r, 0]
        if tk <= t + 1e-9:
            span = hist[later, 0] - tk
            if span <= 1e-9:
                return hist[r, 1], hist[r, 2]
            w = (t - tk) / span
            return hist[r, 1] + w * (hist[later, 1] - hist[r, 1]), hist[r, 2] + w * (hist[later, 2] - hist[r, 2])
        later = r
    return hist[start, 1], hist[start, 2]


@kernel
def observer_filter(
    ob: FloatArray, s: float, v: float, a: float, h: float, correct: bool, surface: float
) -> tuple[float, float, float]:
    """:meth:`SurfaceObserver._filter`: the triple-pole filter's state carried ``h`` s forward, then (``correct``)
    corrected towards ``surface``."""
    s, v = s + h * v + 0.5 * h * h * a, v + h * a
    if not correct:
        return s, v, a
    r = surface - s
    l1, l2, l3 = ob[OB_L1], ob[OB_L2], ob[OB_L3]
    return s + h * l1 * r, v + h * l2 * r, a + h * l3 * r


@kernel
def observer_drop(ob: FloatArray) -> None:
    """:meth:`SurfaceObserver._drop`'s numbers (its samples are Python's to forget: ``OBS_DROP``)."""
    ob[OB_CONFIDENT] = 0.0
    ob[OB_FALLBACKS] += 1.0
    ob[OB_ONLINE_RESIDUAL] = 0.0
    ob[OB_LAST_FIT] = -math.inf
    ob[OB_SECOND_SET] = 0.0
    ob[OB_PENDING] = ob[OB_SAMPLES] = 0.0  # (the samples not yet in Python's lists are forgotten with them)


@kernel
def observer_keep(ob: FloatArray) -> bool:
    """The sample :func:`observer_sample` just took (``OB_SAMPLE_TS``, ``OB_SAMPLE_P``) kept in the observer's own
    rows (``OB_PENDING_ROWS``) until Python moves them into its lists (:meth:`SurfaceObserver._flush`, in that
    order: the same samples as appending each at its tick). True when the rows are full (``OBS_SAMPLE``)."""
    k = int(ob[OB_PENDING])
    row = OB_PENDING_ROWS + 4 * k
    ob[row] = ob[OB_SAMPLE_TS]
    for i in range(3):
        ob[row + 1 + i] = ob[OB_SAMPLE_P + i]
    ob[OB_PENDING] = k + 1
    ob[OB_SAMPLES] += 1.0
    return k + 1 >= PENDING


@kernel
def observer_sample(
    ob: FloatArray, ts: float, surface: float, y: float, p: FloatArray, use_p: bool, n: FloatArray
) -> None:
    """:meth:`SurfaceObserver._add_sample`'s numbers: the next sample's time, the surface at ``ts`` as a point
    under the pen (``OB_SAMPLE_TS``, ``OB_SAMPLE_P``: the tool at ``p`` if ``use_p``, else ``n y``, less ``n`` times
    the penetration), and while a model is trusted, its online residual on it (dropped beyond twice
    ``max_residual``). The sample's lists are Python's (``OBS_SAMPLE``)."""
    ob[OB_NEXT_SAMPLE] = ts + ob[OB_SAMPLE_EVERY]
    depth = y - ob[OB_Y0] - surface
    ob[OB_SAMPLE_TS] = ts
    for i in range(3):
        ob[OB_SAMPLE_P + i] = (p[i] if use_p else n[i] * y) - n[i] * depth
    if ob[OB_CONFIDENT] != 0.0 and ob[OB_MODEL_SET] != 0.0:  # does the model still predict the new samples?
        e = surface - observer_predict(ob, ts)[0]
        g = min(1.0, ob[OB_SAMPLE_EVERY] / 0.5)
        r = ob[OB_ONLINE_RESIDUAL]
        ob[OB_ONLINE_RESIDUAL] = math.sqrt((1.0 - g) * r**2 + g * e * e)
        if ob[OB_ONLINE_RESIDUAL] > 2.0 * ob[OB_MAX_RESIDUAL]:
            ob[OB_CONFIDENT] = 0.0
            ob[OB_FALLBACKS] += 1.0
            ob[OB_ONLINE_RESIDUAL] = 0.0
            ob[OB_LAST_FIT] = -math.inf


@kernel
def observer_observe(
    ob: FloatArray, hist: FloatArray, hix: IntArray, qst: FloatArray, qring: FloatArray, qix: IntArray,
    qout: FloatArray, n: FloatArray, t: float, y: float, yd: float, f: float, p: FloatArray, use_p: bool,
) -> int:  # fmt: skip
    """:meth:`SurfaceObserver.observe` (without a fitted slope) on the observer's state ``ob``, the encoders'
    history ``hist`` (``hix``: its start and count), the tracker's :class:`LocalQuadratic` (``qst``, ``qring``,
    ``qix``, ``qout``: :func:`quadratic_add`, :func:`quadratic_evaluate`) and its normal ``n`` (the tool at ``p``
    if ``use_p``): the contact's penetration from the force
    through the identified spring-damper (``f = k delta + c delta_dot``), the surface sample ``s = y - delta - y0``
    at the sensor's time, the tracker, and the contact now (the measured penetration carried across the sensor's
    delay). Returns what is left to Python (``OBS_*`` bits): the samples to forget when a trusted model is dropped,
    a surface sample to keep, a refit due; with ``OBS_ROOM`` alone nothing was done (the tracker's ring is full)."""
    if qix[LQ_COUNT] == qring.shape[0]:
        return OBS_ROOM
    dt_prev = t - ob[OB_T_PREV] if ob[OB_T_PREV] > -math.inf else ob[OB_DT]
    h = min(max(dt_prev, 1e-6), 0.05)
    ob[OB_T_PREV] = t
    ob[OB_T_NOW] = t
    cap = hist.shape[0]
    if hix[1] == cap:  # (a deque of HISTORY rows: the oldest goes)
        hix[0] = (hix[0] + 1) % cap
        hix[1] -= 1
    j = (hix[0] + hix[1]) % cap
    hist[j, 0], hist[j, 1], hist[j, 2] = t, y, yd
    hix[1] += 1
    ts = t - ob[OB_SENSOR_DELAY]  # the force's own time
    if ob[OB_SENSOR_DELAY] <= 0.0:
        y_s, yd_s = y, yd
    else:
        y_s, yd_s = observer_encoders_at(hist, hix, ts)
    f_rate = (f - ob[OB_F_PREV]) / h
    ob[OB_F_PREV] = f
    trk_s, trk_v, trk_a = ob[OB_TRK_S], ob[OB_TRK_V], ob[OB_TRK_A]
    touching, confident = ob[OB_TOUCHING] != 0.0, ob[OB_CONFIDENT] != 0.0
    flags = 0
    k, c, y0 = ob[OB_K], ob[OB_C], ob[OB_Y0]
    surprise = ob[OB_SURPRISE]
    if f > (ob[OB_F_KEEP] if touching and not confident else ob[OB_F_MIN]):
        # penetration from the force through k delta + c delta_dot = f (implicit Euler: stable at any k h / c)
        a = h / max(c, 1e-9)
        if not touching:
            ob[OB_CONTACT_SINCE_S] = ts
            ob[OB_CONTACT_SINCE] = t
            ob[OB_MEAS_PEN] = 0.0
        delta = (ob[OB_MEAS_PEN] + a * f) / (1.0 + a * k)
        rate = (f - k * delta) / max(c, 1e-9)
        ob[OB_MEAS_PEN], ob[OB_MEAS_RATE] = delta, rate
        surface = y_s - delta - y0  # the surface at the sensor's time
        surface_rate = yd_s - rate
        ob[OB_NOW] = surface
        ob[OB_HELD], ob[OB_HELD_SET] = surface, 1.0
        ob[OB_SEEN_LO], ob[OB_SEEN_HI] = min(ob[OB_SEEN_LO], surface), max(ob[OB_SEEN_HI], surface)
        if confident and abs(surface - observer_predict_raw(ob, ts)[0]) > surprise:
            observer_drop(ob)  # the surface is not where the trusted model has it: the motion has changed
            flags |= OBS_DROP
        if ob[OB_TRACKING] == 0.0:
            dtk = ts - ob[OB_TRK_T]
            resumed = trk_s + trk_v * dtk + 0.5 * trk_a * dtk * dtk
            t_last = qst[LQ_LAST] if qix[LQ_COUNT] else -math.inf
            if ts - t_last < ob[OB_WINDOW] and abs(surface - resumed) <= surprise:
                trk_s, trk_v = resumed, trk_v + trk_a * dtk  # a contact resumed: where the recent fit had it
                ob[OB_RESUMED] = 1.0
            else:
                if surprise < math.inf:  # (the recent samples are another motion's)
                    qix[LQ_START] = 0
                    qix[LQ_COUNT] = 0
                    qst[LQ_SUMS:] = 0.0
                trk_s, trk_v, trk_a = surface, surface_rate, 0.0
                ob[OB_RESUMED] = 0.0
                ob[OB_TRK_SPAN] = 0.0
            ob[OB_TRACKING] = 1.0
        elif ts - ob[OB_CONTACT_SINCE_S] <= ob[OB_TRACK_SKIP]:  # the impact: its samples are not the surface's
            trk_s, trk_v, trk_a = observer_filter(ob, trk_s, trk_v, trk_a, h, ob[OB_RESUMED] == 0.0, surface)
        else:  # the recent samples' quadratic (the filter until it has enough of them)
            quadratic_add(ts, surface, ob[OB_WINDOW], qst, qring, qix)
            if not quadratic_evaluate(qst, qix, ob[OB_QSPAN], int(ob[OB_QMIN]), qout):
                trk_s, trk_v, trk_a = observer_filter(ob, trk_s, trk_v, trk_a, h, True, surface)
                ob[OB_TRK_SPAN] = 0.0
            else:
                trk_s, trk_v, trk_a = qout[0], qout[1], qout[2]
                ob[OB_TRK_SPAN] = qst[LQ_LAST] - qst[LQ_FIRST] if qix[LQ_COUNT] > 1 else 0.0
        ob[OB_TRK_T] = ts
        ob[OB_TOUCHING] = 1.0
        if ob[OB_EVER_TOUCHED] == 0.0:
            ob[OB_EVER_TOUCHED] = 1.0
            ob[OB_FIRST_TOUCH] = ts
        # the contact now: the measured penetration carried across the sensor's delay by the encoders and the
        # surface's tracked motion
        tau = t - ts
        ob[OB_PEN] = delta + (y - y_s) - trk_v * tau - 0.5 * trk_a * tau * tau
        ob[OB_PEN_RATE] = rate + (yd - yd_s) - trk_a * tau
        quiet = abs(f_rate) < ob[OB_MAX_FORCE_RATE]  # quasi-static: the spring-damper inversion holds
        settled = ts - ob[OB_CONTACT_SINCE_S] > ob[OB_SETTLE]
        if settled and f > ob[OB_F_SAMPLE] and quiet and ts >= ob[OB_NEXT_SAMPLE]:
            observer_sample(ob, ts, surface, y, p, use_p, n)
            if observer_keep(ob):  # (the lists' appends: Python's, when its rows are full or it runs)
                flags |= OBS_SAMPLE
    else:
        if confident and y_s - y0 - observer_predict_raw(ob, ts)[0] > surprise:
            observer_drop(ob)  # no force where the trusted model has the pen pressing: the plate is not there
            flags |= OBS_DROP
        if ob[OB_HELD_SET] != 0.0 and y_s - y0 - ob[OB_HELD] > HELD_MARGIN:
            ob[OB_HELD_SET] = 0.0  # the pen is beyond where the plate was and feels nothing: it has moved on
        ob[OB_TOUCHING] = 0.0
        ob[OB_TRACKING] = 0.0
        ob[OB_MEAS_PEN] = ob[OB_MEAS_RATE] = 0.0
        ob[OB_PEN] = ob[OB_PEN_RATE] = 0.0
    ob[OB_TRK_S], ob[OB_TRK_V], ob[OB_TRK_A] = trk_s, trk_v, trk_a
    every = ob[OB_REFIT_EVERY] * (2.5 if ob[OB_CONFIDENT] != 0.0 else 1.0)
    if ob[OB_TOUCHING] != 0.0 and t - ob[OB_LAST_FIT] >= every and ob[OB_SAMPLES] >= 5.0:
        flags |= OBS_FIT  # (refit only while touching, with samples enough: Python's)
    return flags


@kernel
def observer_observe_at(address: int, t: float, y: float, yd: float, f: float, p: FloatArray, use_p: bool) -> int:
    """:func:`observer_observe` on the observer's arrays found by address (:class:`~itech_arm.addressed.Block`:
    the state, the history and its indices, the tracker's state, ring, indices and output, the normal)."""
    b = block_at(address, 8)
    return observer_observe(
        floats(b, 0), rows(b, 1, 3), ints(b, 2), floats(b, 3), rows(b, 4, 2), ints(b, 5), floats(b, 6), floats(b, 7),
        t, y, yd, f, p, use_p,
    )  # fmt: skip


HELD_MARGIN = 1e-4  # m: a pen this far beyond the held surface would press it with 1 N (10 kN/m)

T = TypeVar("T", float, bool, int)


class _Slot(Generic[T]):
    """An attribute of a :class:`SurfaceObserver` kept in its state array (``_ob``, at ``index``) as a float64,
    read back as a ``kind`` (float, bool, int): what the compiled tick reads and writes, Python's attribute."""

    def __init__(self, index: int, kind: type[T]) -> None:
        self.index = index
        self.kind: type[T] = kind

    def __get__(self, obj: Any, owner: Any = None) -> T:
        return self.kind(obj._obm[self.index])

    def __set__(self, obj: Any, value: T) -> None:
        obj._obm[self.index] = float(value)


class SurfaceObserver:
    """Samples the surface while in contact and predicts it (``predict(t) -> (s, s_dot, s_ddot)``, metres from
    the rest position along the normal). ``confident`` tells whether the sinusoid model is in use, ``mode`` names
    the source of the prediction (``"model"``, ``"tracker"``, ``"none"`` before any contact).

    Args:
        contact: the identified contact.
        dt: the nominal control period (s); each :meth:`observe` uses the time actually elapsed.
        sensor_delay: how much older the force reading is than the encoders' (s).
        max_residual: the model is trusted while it predicts held-out samples to this RMS (m), or on noisy samples
            within ``HELD_OUT_NOISE`` times its own residual (which must stay under this).
        horizon: how long after contact the tracker's extrapolation is used (s); then the surface is held. Longer,
            up to ``max_horizon`` (s), while the extrapolation moves the surface by less than ``reach`` (m): on a
            plate at 0.5 rad/s the 2 s between two letters were 0.3 s of extrapolation and 1.7 s of a surface
            held 7 mm short of the plate (the word at 10 mm: 15.5% force RMS, 8.7% with the reach).
        track_window: the tracker's samples (s): the least-squares quadratic of the last ``track_window`` s of
            them (:class:`LocalQuadratic`; a straight line below ``quadratic_span`` s), each contact's first
            ``track_skip`` s (its impact) left out; the triple-pole filter (``tracker_bandwidth``, rad/s) only
            until there are samples enough.
        normal_tolerance: samples taken under a normal further than this (deg) from the current one are left
            out of the fit (a tilting plate). 0.5 deg dropped the probe's samples on the 20 deg plate when the
            estimated normal settled after it (the sensor offset's fit, ForceLine, came in with the stroke's
            varying force), and with them the model (the tilted moving plate: 17.7% force RMS, 9.7% with 2 deg).
        margin: how far beyond the range of surface positions seen a prediction may go (m).
        f_min: the normal force (N) above which a contact begins.
        f_keep: while no model is trusted, the force (N) above which a contact goes on once begun (default
            ``f_min``): a hysteresis, so that the sensor's noise on the light contact after a first touch does not
            end it for the observer while the controller (its own threshold, 0.15 N) still presses and the tracker
            is all that knows where the plate is. Once the model is trusted a contact ends at ``f_min`` again.
        min_cycles: the least part of its period the samples must span for the sinusoid to be trusted (and at
            least 1 s): a quarter of a slow plate's period (0.5 rad/s: 3.1 s) is often all the first stroke
            sees, and the held-out prediction, not the span, is what tells a wrong model.
        trust_horizon, trust_std, noise_floor: the other way to trust a sinusoid seen over less than
            ``min_cycles``: its prediction's standard deviation over the next ``trust_horizon`` s (the gaps
            between letters) at most ``trust_std`` (m), from the fit's own covariance with the frequency a
            parameter (:func:`prediction_std`) and the samples' noise taken as at least ``noise_floor`` (m; the
            residual is 1-3 um, the contact model's and the sensor's slow errors are not white). What a short arc
            tells depends on where on the swing it lies: near a turning point only the curvature ``A w^2`` is
            seen, and a fit over 0.2 of the period was 12% off in frequency (the word on a 30 mm / 0.5 rad/s
            plate, its first touch at the lowest point: 3.9 mm wrong 3 s on, this standard deviation 2.4 mm),
            while an arc between a crossing and a turning point shows the rate and the curvature and pins both
            (40 mm: 0.15 of the period, the frequency within 0.1%, this standard deviation 0.33 mm, the error 3 s
            on 0.01 mm). Measured on the word at 0.5 rad/s: without it 11 of 24 plates
            (10-40 mm, four phases) missed the force target, the first stroke too short for a quarter period
            and the plate lost between letters. Not with the normal estimated (``estimated_normal``): the
            samples are re-projected on a normal that turns, which the covariance does not know; on the tilting
            plate it raised the worst later contact from 1.63-1.68x to 1.75-2.03x (seeds 2-4).
        estimated_normal: the controller estimates the plate's normal (:meth:`set_normal`): the plane's slope
            is fitted (``fit_slope``, below) and the tracker keeps its ``horizon`` (no ``reach``: a still
            plate's samples along a turning normal seem to drift, and followed for seconds the surface came
            down 1 mm short, the IT task on the 20 deg still plate 8.9% -> 10.6%).

        surprise: a trusted model the contact contradicts is dropped, with its samples (m; default: never): the
            surface the contact shows further than this from its prediction, or the pen further than this past its
            surface with no force; a contact resuming further than this from the recent fit's surface starts the
            tracker afresh; and ``held``, the surface last touched, is kept until the pen passes it by
            ``HELD_MARGIN`` without a force. The slow loops' impedance circle (1 mm): the sinusoid trusted on a
            still plate went on predicting it at rest when the plate started, and the law, back on the plate 18 mm
            on, took the contact for 200 N and pushed the pen off at the torque limits.
        compiled: :meth:`observe` runs the compiled tick (:func:`observer_observe`; not with ``estimated_normal``);
            False, :meth:`observe_plain`, the Python it is tested against.

    With ``fit_slope`` set (the normal estimated), each fit also takes the plane's slope across
    the current normal (``slope``, two components along the plane's axes): an estimated normal 0.5 deg off puts
    the surface 0.4 mm higher 50 mm from the pivot, which the sinusoid alone cannot follow as the pen moves
    from letter to letter. The prediction is then the surface under the pen's latest position (within the
    samples' extent: the slope is not extrapolated beyond where the pen has written), for the model and for
    the tracker (its surface carried from where the pen last touched).
    """

    # the per-tick state and parameters, in the state array the compiled tick works on (OB_*)
    dt = _Slot(OB_DT, float)
    sensor_delay = _Slot(OB_SENSOR_DELAY, float)
    f_min = _Slot(OB_F_MIN, float)
    f_keep = _Slot(OB_F_KEEP, float)
    surprise = _Slot(OB_SURPRISE, float)
    track_skip = _Slot(OB_TRACK_SKIP, float)
    max_force_rate = _Slot(OB_MAX_FORCE_RATE, float)
    settle = _Slot(OB_SETTLE, float)
    f_sample = _Slot(OB_F_SAMPLE, float)
    refit_every = _Slot(OB_REFIT_EVERY, float)
    horizon = _Slot(OB_HORIZON, float)
    reach = _Slot(OB_REACH, float)
    max_horizon = _Slot(OB_MAX_HORIZON, float)
    margin = _Slot(OB_MARGIN, float)
    sample_every = _Slot(OB_SAMPLE_EVERY, float)
    max_residual = _Slot(OB_MAX_RESIDUAL, float)
    _t_prev = _Slot(OB_T_PREV, float)
    t_now = _Slot(OB_T_NOW, float)
    _f_prev = _Slot(OB_F_PREV, float)
    touching = _Slot(OB_TOUCHING, bool)
    confident = _Slot(OB_CONFIDENT, bool)
    _contact_since = _Slot(OB_CONTACT_SINCE_S, float)
    contact_since = _Slot(OB_CONTACT_SINCE, float)
    measured_penetration = _Slot(OB_MEAS_PEN, float)
    measured_rate = _Slot(OB_MEAS_RATE, float)
    now = _Slot(OB_NOW, float)
    _tracking = _Slot(OB_TRACKING, bool)
    _trk_t = _Slot(OB_TRK_T, float)
    _resumed = _Slot(OB_RESUMED, bool)
    _trk_span = _Slot(OB_TRK_SPAN, float)
    ever_touched = _Slot(OB_EVER_TOUCHED, bool)
    first_touch_time = _Slot(OB_FIRST_TOUCH, float)
    penetration = _Slot(OB_PEN, float)
    penetration_rate = _Slot(OB_PEN_RATE, float)
    _next_sample = _Slot(OB_NEXT_SAMPLE, float)
    _last_fit = _Slot(OB_LAST_FIT, float)
    fallbacks = _Slot(OB_FALLBACKS, int)
    online_residual = _Slot(OB_ONLINE_RESIDUAL, float)

    @property
    def c(self) -> ContactModel:
        """The identified contact."""
        return self._contact

    @c.setter
    def c(self, contact: ContactModel) -> None:
        self._contact = contact
        self._obm[OB_K], self._obm[OB_C], self._obm[OB_Y0] = contact.stiffness, contact.damping, contact.y0

    @property
    def held(self) -> float | None:
        """(``surprise``) The surface last touched (m), while the pen has not passed it."""
        return self._obm[OB_HELD] if self._obm[OB_HELD_SET] else None

    @held.setter
    def held(self, value: float | None) -> None:
        self._obm[OB_HELD_SET] = 0.0 if value is None else 1.0
        if value is not None:
            self._obm[OB_HELD] = value

    @property
    def _seen(self) -> tuple[float, float]:
        """The lowest and highest surface seen (m)."""
        return self._obm[OB_SEEN_LO], self._obm[OB_SEEN_HI]

    @_seen.setter
    def _seen(self, value: tuple[float, float]) -> None:
        self._obm[OB_SEEN_LO], self._obm[OB_SEEN_HI] = value

    @property
    def _trk(self) -> tuple[float, float, float]:
        """The tracker: the surface's position (m), rate (m/s), acceleration (m/s^2) at the sensor's time."""
        m = self._obm
        return m[OB_TRK_S], m[OB_TRK_V], m[OB_TRK_A]

    @_trk.setter
    def _trk(self, value: tuple[float, float, float]) -> None:
        self._obm[OB_TRK_S], self._obm[OB_TRK_V], self._obm[OB_TRK_A] = value

    @property
    def _tracker_gains(self) -> tuple[float, float, float]:
        m = self._obm
        return m[OB_L1], m[OB_L2], m[OB_L3]

    @_tracker_gains.setter
    def _tracker_gains(self, value: tuple[float, float, float]) -> None:
        self._obm[OB_L1], self._obm[OB_L2], self._obm[OB_L3] = value

    @property
    def model(self) -> tuple[float, ...] | None:
        """The sinusoid model (a, b, t_m, c, d, w), if any."""
        m = self._obm
        return tuple(m[OB_MODEL : OB_MODEL + 6].tolist()) if m[OB_MODEL_SET] else None

    @model.setter
    def model(self, value: tuple[float, ...] | None) -> None:
        m = self._obm
        m[OB_MODEL_SET] = 0.0 if value is None else 1.0
        if value is not None:
            for i in range(6):
                m[OB_MODEL + i] = value[i]
            m[OB_SWING] = math.hypot(value[3], value[4])  # (as predict takes it)

    @property
    def second(self) -> tuple[float, float, float] | None:
        """(c2, d2, w2): a second sinusoid, if one is needed."""
        m = self._obm
        return (m[OB_SECOND], m[OB_SECOND + 1], m[OB_SECOND + 2]) if m[OB_SECOND_SET] else None

    @second.setter
    def second(self, value: tuple[float, float, float] | None) -> None:
        m = self._obm
        m[OB_SECOND_SET] = 0.0 if value is None else 1.0
        if value is not None:
            m[OB_SECOND], m[OB_SECOND + 1], m[OB_SECOND + 2] = value
            m[OB_SWING2] = math.hypot(value[0], value[1])

    def __init__(
        self,
        contact: ContactModel,
        dt: float,
        *,
        sensor_delay: float = 0.0,
        f_min: float = 0.3,
        f_keep: float | None = None,
        sample_every: float = 0.01,
        window: float = 8.0,
        refit_every: float = 0.2,
        omegas: tuple[float, float] = (0.3, 8.0),
        max_residual: float = 150e-6,
        settle: float = 0.06,
        f_sample: float = 0.5,
        max_force_rate: float = 30.0,
        tracker_bandwidth: float = 30.0,
        track_window: float = 0.25,
        quadratic_span: float = 0.03,
        track_skip: float = 0.004,
        horizon: float = 0.3,
        reach: float = 0.005,
        max_horizon: float = 3.0,
        normal_tolerance: float = 2.0,
        margin: float = 0.01,
        min_cycles: float = 0.25,
        trust_horizon: float = 3.0,
        trust_std: float = 1e-3,
        noise_floor: float = 20e-6,
        estimated_normal: bool = False,
        surprise: float = math.inf,
        compiled: bool = True,
    ) -> None:
        self._ob = np.zeros(OB_SIZE)  # the per-tick state (OB_*: the attributes of the class's _Slot)
        self._obm: Any = self._ob.data  # (a memoryview: its items read as Python floats)
        self.c = contact
        self.surprise = surprise
        self.held = None  # (surprise) the surface last touched (m), while the pen has not passed it
        self.dt = dt
        self.sensor_delay = sensor_delay
        self.f_min = f_min
        self.f_keep = f_min if f_keep is None else min(f_keep, f_min)
        self.sample_every = sample_every
        self.window = window
        self.refit_every = refit_every
        self.omega_range = omegas
        self.max_residual = max_residual
        self.settle = settle
        self.f_sample = f_sample
        self.max_force_rate = max_force_rate
        self.horizon = horizon
        self.reach = 0.0 if estimated_normal else reach
        self.max_horizon = max_horizon
        self.normal_tolerance = normal_tolerance
        self.margin = margin
        self.min_cycles = min_cycles
        self.trust_horizon = trust_horizon
        self.trust_std = trust_std
        self.noise_floor = noise_floor
        self.horizon_std = math.inf  # m, the latest short-arc fit's prediction standard deviation (trust_horizon)
        self._seen = (math.inf, -math.inf)  # the lowest and highest surface seen (m)
        wt = tracker_bandwidth
        self._tracker_gains = (3.0 * wt, 3.0 * wt * wt, wt**3)  # a triple pole at -w_t
        # the contact, at the sensor's time
        self.measured_penetration = 0.0  # m, from the force through the spring-damper model
        self.measured_rate = 0.0  # m/s
        self._f_prev = 0.0
        self._t_prev = -math.inf
        self._contact_since = math.inf  # the sensor's time the current contact began (s)
        self.contact_since = math.inf  # the time (now) the current contact was first felt (s)
        self.t_now = -math.inf  # the time of the latest observation (s)
        # the contact now (delay compensated)
        self.penetration = 0.0
        self.penetration_rate = 0.0
        self.ever_touched = False
        self.touching = False
        self.first_touch_time = math.inf
        # the tracker (surface position, rate, acceleration at the sensor's time) and the encoders' history
        self._trk = (0.0, 0.0, 0.0)
        self._trk_t = -math.inf
        self._trk_span = 0.0  # s of samples the tracker's curve rests on (0: the impact's filter)
        self._tracking = False
        self.recent = LocalQuadratic(track_window, quadratic_span, min_samples=8)
        self.track_skip = track_skip
        self._resumed = False  # the current contact continues the recent fit (it began within its window)
        self._history: deque[tuple[float, float, float]] = deque(maxlen=HISTORY)  # (observe_plain's)
        self._ob[OB_WINDOW], self._ob[OB_QSPAN] = self.recent.window, self.recent.quadratic_span
        self._ob[OB_QMIN] = self.recent.min_samples
        # the samples (and those the compiled tick kept, moved in at any access: _flush) and the model
        self._samples_t: list[float] = []
        self._samples_p: list[FloatArray] = []
        self._samples_n: list[FloatArray] = []
        self._next_sample = -math.inf
        self._last_fit = -math.inf
        self.normal = np.asarray(contact.normal, dtype=np.float64).copy()
        # positions along a re-estimated normal are taken about this point (m, frame 0): a normal turned by a small
        # angle then moves the surface samples by that angle times their distance from it, not from the base
        self.pivot = np.zeros(3)
        self._pivot_height = -contact.y0  # n0 . pivot - y0 (n0 the contact's normal)
        # the plane's slope across the current normal (an estimated normal's error), fitted with the model when
        # ``fit_slope``: a sample at in-plane offset (u, v) from the pivot is at h(t) + g_u u + g_v v
        self.fit_slope = estimated_normal
        self.slope = np.zeros(2)
        self._slope_axes = np.zeros((2, 3))
        self._slope_range = (np.zeros(2), np.zeros(2))
        self._p_now: FloatArray | None = None
        self._p_trk: FloatArray | None = None  # the pen's position at the tracker's latest sample
        self.model: tuple[float, ...] | None = None  # (a, b, t_m, c, d, w)
        self.second: tuple[float, float, float] | None = None  # (c2, d2, w2): a second sinusoid, if one is needed
        self.omega: float | None = None
        self.residual = math.inf
        self.prediction_error = math.inf
        self.confident = False
        self.online_residual = 0.0  # m, RMS of new samples against the model's prediction (exponential, 0.5 s)
        self.fallbacks = 0  # times the model stopped predicting and was dropped
        self.now = 0.0
        # the compiled tick (observer_observe; not with a fitted slope): the encoders' history as a ring, the arrays
        # by address, its typed entry (at the first tick)
        self.compiled = compiled and not self.fit_slope
        self._hist = np.zeros((HISTORY, 3))
        self._hix = np.zeros(2, dtype=np.int64)
        self._block: Block | None = None
        self._address = 0
        self._observe: Any = None
        self._held_out = held_out_entry()  # (the refits' kernel, loaded now rather than at the first refit)

    # --- per tick ---------------------------------------------------------------------------------------
    def observe(self, t: float, y: float, yd: float, f: float, p: FloatArray | None = None) -> None:
        """One tick: the tool's normal position ``y`` (m, frame 0) and rate ``yd`` (m/s) from the encoders now,
        the measured normal force ``f`` (N, ``sensor_delay`` old) and the tool position ``p`` (3, frame 0; for the
        surface samples of a plate whose normal is being estimated). Compiled (:func:`observer_observe`; the
        samples, the drop of a model and the refits in Python), except with a fitted slope or ``compiled=False``:
        :meth:`observe_plain`, which it is tested against."""
        tick = self._observe
        if tick is None:
            if not self.compiled:
                self.observe_plain(t, y, yd, f, p)
                return
            tick = self._entry()
        q = self.normal if p is None else np.asarray(p, dtype=np.float64)
        flags = tick(self._address, t, y, yd, f, q, p is not None)  # observer_observe_at
        if flags:
            self.after_tick(flags, t, y, yd, f, p)

    def _entry(self) -> Any:
        """:func:`observer_observe_at` compiled (:func:`~itech_arm.compiled.entry`) and the arrays it works on
        packed by address (again whenever the tracker's ring grows)."""
        from numba import types

        f64 = types.float64
        self._observe = typed_entry(observer_observe_at, types.int64, f64, f64, f64, f64, array(1), types.boolean)
        self._pack()
        return self._observe

    def _pack(self) -> None:
        r = self.recent
        self._block = Block(self._ob, self._hist, self._hix, r._st, r._ring, r._ix, r._out, self.normal)
        self._address = self._block.address

    @property
    def _sample_t(self) -> list[float]:
        """The surface samples' times (s, the force's own), oldest first (those the compiled tick kept moved in)."""
        if self._obm[OB_PENDING]:
            self._flush()
        return self._samples_t

    @property
    def _sample_p(self) -> list[FloatArray]:
        """The surface samples' points (m, frame 0), as :attr:`_sample_t`."""
        if self._obm[OB_PENDING]:
            self._flush()
        return self._samples_p

    @property
    def _sample_n(self) -> list[FloatArray]:
        """The normal each surface sample was taken under (the observer's :attr:`normal` then), as
        :attr:`_sample_t`."""
        if self._obm[OB_PENDING]:
            self._flush()
        return self._samples_n

    def _flush(self) -> None:
        """The samples the compiled tick kept (:func:`observer_keep`) appended to the lists, in their order, as
        each tick's append did: the time as a float, a copy of the point, the normal in use (the same since: a new
        one flushes first, :meth:`set_normal`)."""
        ob = self._ob
        k = int(ob[OB_PENDING])
        rows = ob[OB_PENDING_ROWS : OB_PENDING_ROWS + 4 * k].reshape(k, 4)
        times = rows[:, 0].tolist()
        n = self.normal
        for i in range(k):
            self._samples_t.append(times[i])
            self._samples_p.append(rows[i, 1:4].copy())
            self._samples_n.append(n)
        ob[OB_PENDING] = 0.0

    def after_tick(self, flags: int, t: float, y: float, yd: float, f: float, p: FloatArray | None) -> None:
        """What the compiled tick left to Python (``flags``, ``OBS_*``): the ring grown (then the tick run), a
        dropped model's samples forgotten, the samples it kept moved into the lists, a refit (as
        :meth:`observe_plain` orders them)."""
        if flags & OBS_ROOM:
            self.recent.grow()
            self._pack()
            q = self.normal if p is None else np.asarray(p, dtype=np.float64)
            flags = self._observe(self._address, t, y, yd, f, q, p is not None)
        if flags & OBS_DROP:  # (the samples the kernel kept before the drop are forgotten already: observer_drop)
            self._samples_t.clear()
            self._samples_p.clear()
            self._samples_n.clear()
            self.horizon_std = math.inf
        if self._obm[OB_PENDING]:  # (observer_keep: the points, the model's online residual taken)
            self._flush()
        if flags & OBS_FIT and len(self._samples_t) >= 5:  # (touching, and due)
            self._fit(t - self.sensor_delay)
            self._last_fit = t
        self._ob[OB_SAMPLES] = len(self._samples_t)  # (a refit forgets the oldest)

    def observe_plain(self, t: float, y: float, yd: float, f: float, p: FloatArray | None = None) -> None:
        """:meth:`observe` in Python."""
        c = self.c
        h = t - self._t_prev if self._t_prev > -math.inf else self.dt
        h = min(max(h, 1e-6), 0.05)
        self._t_prev = t
        self.t_now = t
        self._history.append((t, y, yd))
        if p is not None and self.fit_slope:  # (a copy: the caller's array may change in place)
            self._p_now = np.array(p, dtype=np.float64)
        ts = t - self.sensor_delay  # the force's own time
        y_s, yd_s = (y, yd) if self.sensor_delay <= 0.0 else self._encoders_at(ts)  # (the newest: _encoders_at)
        f_rate = (f - self._f_prev) / h
        self._f_prev = f
        trk_s, trk_v, trk_a = self._trk
        if f > (self.f_keep if self.touching and not self.confident else self.f_min):
            # penetration from the force through k delta + c delta_dot = f (implicit Euler: stable at any k h / c)
            a = h / max(c.damping, 1e-9)
            if not self.touching:
                self._contact_since = ts
                self.contact_since = t
                self.measured_penetration = 0.0
            delta = (self.measured_penetration + a * f) / (1.0 + a * c.stiffness)
            rate = (f - c.stiffness * delta) / max(c.damping, 1e-9)
            self.measured_penetration, self.measured_rate = delta, rate
            surface = y_s - delta - c.y0  # the surface at the sensor's time
            surface_rate = yd_s - rate
            self.now = surface
            self.held = surface
            self._seen = (min(self._seen[0], surface), max(self._seen[1], surface))
            if self.confident and abs(surface - self._predict(ts)[0]) > self.surprise:
                self._drop(ts)  # the surface is not where the trusted model has it: the motion has changed
            if not self._tracking:
                dtk = ts - self._trk_t
                resumed = trk_s + trk_v * dtk + 0.5 * trk_a * dtk * dtk
                if ts - self.recent.t_last < self.recent.window and abs(surface - resumed) <= self.surprise:
                    # a contact resumed: the surface where the fit of the recent samples had it
                    trk_s, trk_v = resumed, trk_v + trk_a * dtk
                    self._resumed = True
                else:
                    if self.surprise < math.inf:  # (the recent samples are another motion's)
                        self.recent.clear()  # a fresh contact: the surface is here, moving at the rate the force tells
                    trk_s, trk_v, trk_a = surface, surface_rate, 0.0
                    self._resumed = False
                    self._trk_span = 0.0
                self._tracking = True
            elif ts - self._contact_since <= self.track_skip:  # the impact: its samples are not the surface's
                trk_s, trk_v, trk_a = self._filter(trk_s, trk_v, trk_a, h, None if self._resumed else surface)
            else:  # the recent samples' quadratic (the filter until it has enough of them)
                self.recent.add(ts, surface)
                fit = self.recent.evaluate()
                if fit is None:
                    trk_s, trk_v, trk_a = self._filter(trk_s, trk_v, trk_a, h, surface)
                    self._trk_span = 0.0
                else:
                    trk_s, trk_v, trk_a = fit
                    self._trk_span = self.recent.span
            self._trk_t = ts
            if self._p_now is not None:
                self._p_trk = self._p_now.copy()
            self.touching = True
            if not self.ever_touched:
                self.ever_touched = True
                self.first_touch_time = ts
            # the contact now: the measured penetration carried across the sensor's delay by the encoders and the
            # surface's tracked motion
            tau = t - ts
            self.penetration = delta + (y - y_s) - trk_v * tau - 0.5 * trk_a * tau * tau
            self.penetration_rate = rate + (yd - yd_s) - trk_a * tau
            quiet = abs(f_rate) < self.max_force_rate  # quasi-static: the spring-damper inversion holds
            settled = ts - self._contact_since > self.settle
            if settled and f > self.f_sample and quiet and ts >= self._next_sample:
                self._add_sample(ts, surface, y, p)
        else:
            if self.confident and y_s - c.y0 - self._predict(ts)[0] > self.surprise:
                self._drop(ts)  # no force where the trusted model has the pen pressing: the plate is not there
            if self.held is not None and y_s - c.y0 - self.held > HELD_MARGIN:
                self.held = None  # the pen is beyond where the plate was and feels nothing: it has moved on
            self.touching = False
            self._tracking = False
            self.measured_penetration = self.measured_rate = 0.0
            self.penetration = self.penetration_rate = 0.0
        self._trk = (trk_s, trk_v, trk_a)
        every = self.refit_every * (2.5 if self.confident else 1.0)  # a locked model needs refreshing less often
        # refit only while touching: nothing new arrives in between, and a refit there would move the prediction
        # under a pen that is about to come down on it
        if self.touching and t - self._last_fit >= every and len(self._sample_t) >= 5:
            self._fit(ts)
            self._last_fit = t

    def _drop(self, t: float) -> None:
        """Stop trusting the model at ``t`` (s) and forget the samples before it (``surprise``): they are the
        motion that has changed (a plate that started or stopped), and a fit across the change would not
        predict."""
        self.confident = False
        self.fallbacks += 1
        self.online_residual = 0.0
        self._last_fit = -math.inf
        self.second = None
        self._samples_t.clear()
        self._samples_p.clear()
        self._samples_n.clear()
        self._ob[OB_PENDING] = self._ob[OB_SAMPLES] = 0.0
        self.horizon_std = math.inf

    def _filter(self, s: float, v: float, a: float, h: float, surface: float | None) -> tuple[float, float, float]:
        """The triple-pole filter's step: the state carried ``h`` s forward, then corrected towards ``surface``
        (None: carried only)."""
        s, v = s + h * v + 0.5 * h * h * a, v + h * a
        if surface is None:
            return s, v, a
        r = surface - s
        l1, l2, l3 = self._tracker_gains
        return s + h * l1 * r, v + h * l2 * r, a + h * l3 * r

    def set_pivot(self, pivot: FloatArray) -> None:
        """Take positions along the normal about ``pivot`` (m, frame 0; best a point on the plate where the task
        is): a sample ``p`` is then at ``n . (p - pivot) + n0 . pivot - y0`` from the rest surface, which for the
        contact's own normal ``n0`` is ``n0 . p - y0`` as without a pivot."""
        self.pivot = np.asarray(pivot, dtype=np.float64).copy()
        self._pivot_height = float(np.asarray(self.c.normal) @ self.pivot) - self.c.y0

    def set_normal(self, n: FloatArray) -> None:
        """The normal the controller now uses (unit, frame 0): samples taken under a different one are dropped
        from the fit when it has turned by more than ``normal_tolerance``."""
        if self._obm[OB_PENDING]:  # (the samples kept so far were taken under the previous normal)
            self._flush()
        self.normal = np.asarray(n, dtype=np.float64).copy()
        if self._block is not None:  # (the compiled tick's block holds the normal)
            self._pack()

    def predict(self, t: float) -> tuple[float, float, float]:
        """Surface displacement (m), rate (m/s) and acceleration (m/s^2) along the normal at ``t``; zero before
        any contact. Never further than ``margin`` beyond where the surface has been seen, or, while the model is
        trusted, beyond its own swing (its centre plus or minus its amplitudes)."""
        if not self.ever_touched and not self.confident:  # nothing seen yet: the plate at rest
            return 0.0, 0.0, 0.0
        s, v, acc = self._predict(t)
        lo, hi = self._seen
        if self.confident and self.model is not None:  # a trusted model: within its own swing too
            swing = math.hypot(self.model[3], self.model[4])
            if self.second is not None:
                swing += math.hypot(self.second[0], self.second[1])
            centre = self.model[0] + self.model[1] * (t - self.model[2]) + self._slope_at_pen()
            lo, hi = min(lo, centre - swing), max(hi, centre + swing)
        if s < lo - self.margin or s > hi + self.margin:
            return min(max(s, lo - self.margin), hi + self.margin), 0.0, 0.0
        return s, v, acc

    def _predict(self, t: float) -> tuple[float, float, float]:
        if self.confident and self.model is not None:
            a, b, tm, c, d, w = self.model
            sw, cw = math.sin(w * t), math.cos(w * t)
            s, v, acc = a + b * (t - tm) + c * sw + d * cw, b + w * (c * cw - d * sw), -w * w * (c * sw + d * cw)
            if self.second is not None:  # a second sinusoid
                c2, d2, w2 = self.second
                sw, cw = math.sin(w2 * t), math.cos(w2 * t)
                s, v, acc = s + c2 * sw + d2 * cw, v + w2 * (c2 * cw - d2 * sw), acc - w2 * w2 * (c2 * sw + d2 * cw)
            return s + self._slope_at_pen(), v, acc
        if not self.ever_touched:
            return 0.0, 0.0, 0.0
        s, v, acc = self._trk
        if self._p_trk is not None:  # the tracker's surface was under the pen where it last touched
            s += self._slope_at_pen(self._p_trk)
        dt = t - self._trk_t
        hz = self.tracker_horizon()
        if dt <= hz:  # the tracker, extrapolated (while touching: across the sensor's delay)
            return s + v * dt + 0.5 * acc * dt * dt, v + acc * dt, acc
        # beyond its horizon the extrapolation is not trusted: hold where it ended
        return s + v * hz + 0.5 * acc * hz * hz, 0.0, 0.0

    def stale(self, t: float) -> bool:
        """True when nothing predicts the surface at ``t``: touched before, no trusted model, not touching now,
        and the tracker's extrapolation beyond its ``horizon`` (the surface is only held where it was last seen)."""
        return (
            self.ever_touched and not self.confident and not self.touching and t - self._trk_t > self.tracker_horizon()
        )

    def tracker_horizon(self) -> float:
        """How long after the last contact the tracker's curve is followed (s): ``horizon``, or longer, up to
        ``max_horizon``, while the curve moves the surface by less than ``reach`` (a slow plate), if the curve
        rests on half a ``track_window`` of samples or more. A touch too short for the fit leaves only the
        impact's force-derived rate, which says nothing of where the plate turns: the word on a 40 mm / 0.5 rad/s
        plate touched for 10 ms near the plate's lowest point, and that rate (4 mm/s) followed for 1.2 s put the
        surface 5.9 mm past the plate that had turned (12.7% force RMS in the next stroke's case, 8.3% without).

        >>> ob = SurfaceObserver(ContactModel(10_000.0, 100.0, 0.40), 0.001)
        >>> ob._trk, ob._trk_span = (0.0, 0.004, 0.0), 0.25   # receding at 4 mm/s: 5 mm in 1.25 s
        >>> round(ob.tracker_horizon(), 3)
        1.25
        >>> ob._trk_span = 0.006                 # the same rate from a 10 ms touch: the horizon
        >>> ob.tracker_horizon()
        0.3
        >>> ob._trk_span = 0.25
        >>> ob._trk = (0.0, 0.06, 0.24)          # 60 mm/s: the 0.3 s horizon
        >>> ob.tracker_horizon()
        0.3
        >>> ob._trk, ob.reach = (0.0, 0.0, 0.0), 0.0   # no reach (the normal estimated): the horizon, whatever the rate
        >>> ob.tracker_horizon()
        0.3
        """
        r = self.reach
        if r <= 0.0 or self._trk_span < 0.5 * self.recent.window:
            return self.horizon
        _, v, a = self._trk
        v, a = abs(v), abs(a)
        if a > 1e-12:
            t = (math.sqrt(v * v + 2.0 * a * r) - v) / a  # |v| t + |a| t^2 / 2 = reach
        else:
            t = r / v if v > 1e-12 else math.inf
        return max(self.horizon, min(t, self.max_horizon))

    @property
    def mode(self) -> str:
        """Where the prediction comes from: ``"model"``, ``"tracker"`` or ``"none"``."""
        if self.confident:
            return "model"
        return "tracker" if self.ever_touched else "none"

    # --- internals ----------------------------------------------------------------------------------
    def _encoders_at(self, t: float) -> tuple[float, float]:
        """The tool's normal position and rate at ``t``, interpolated in the history."""
        hist = self._history
        if self.sensor_delay <= 0.0:
            _, y, yd = hist[-1]
            return y, yd
        later = hist[-1]
        for entry in reversed(hist):
            tk = entry[0]
            if tk <= t + 1e-9:
                span = later[0] - tk
                if span <= 1e-9:
                    return entry[1], entry[2]
                w = (t - tk) / span
                return entry[1] + w * (later[1] - entry[1]), entry[2] + w * (later[2] - entry[2])
            later = entry
        _, y, yd = hist[0]
        return y, yd

    def _add_sample(self, ts: float, surface: float, y: float, p: FloatArray | None) -> None:
        """Keep the surface at ``ts`` as a point under the pen (tool now at ``y`` along the normal, ``p`` in 3-D),
        3-D so that a re-estimated normal can re-project it."""
        self._next_sample = ts + self.sample_every
        n = self.normal
        point = (np.asarray(p, dtype=np.float64) if p is not None else n * y) - n * (y - self.c.y0 - surface)
        self._sample_t.append(ts)
        self._sample_p.append(point)
        self._sample_n.append(n)
        if self.confident and self.model is not None:  # does the model still predict the new samples?
            e = surface - self.predict(ts)[0]
            g = min(1.0, self.sample_every / 0.5)
            self.online_residual = math.sqrt((1.0 - g) * self.online_residual**2 + g * e * e)
            if self.online_residual > 2.0 * self.max_residual:
                self.confident = False
                self.fallbacks += 1
                self.online_residual = 0.0
                self._last_fit = -math.inf

    def _fit(self, t: float) -> None:
        st, sp, sn = self._sample_t, self._sample_p, self._sample_n
        while st and st[0] < t - self.window:
            st.pop(0)
            sp.pop(0)
            sn.pop(0)
        n = self.normal
        cos_limit = math.cos(math.radians(self.normal_tolerance))
        under: dict[int, bool] = {}  # per normal the samples were taken under (one array for many samples)
        keep = []  # the samples taken under this normal
        for i, m in enumerate(sn):
            ok = under.get(id(m))
            if ok is None:
                ok = under[id(m)] = float(m @ n) >= cos_limit
            if ok:
                keep.append(i)
        if len(keep) < 5:
            self.confident = False
            return
        span = float(st[keep[-1]] - st[keep[0]])  # (T[-1] - T[0]: the same doubles, before the arrays are made)
        if span < 1.0 or len(keep) < 40:
            self.confident = False
            return
        if len(keep) == len(st):  # (every sample: the same arrays, made faster)
            T = np.array(st)
            X = np.concatenate(sp).reshape(-1, 3) - self.pivot
        else:
            T = np.array([st[i] for i in keep])
            X = np.array([sp[i] for i in keep]) - self.pivot
        S = X @ n + self._pivot_height
        tm = float(T.mean())
        if self.fit_slope and self.omega is not None:
            S = self._remove_slope(T, X, S, tm, n)
        if self.omega is None or not self.confident:
            cands = np.geomspace(self.omega_range[0], self.omega_range[1], 80)
        else:
            cands = self.omega * np.array([0.97, 0.985, 1.0, 1.015, 1.03])
        # Choose the frequency by how well a fit on the older samples predicts the newest ones (the controller
        # extrapolates: a frequency that merely interpolates the gaps would fool an in-sample residual).
        cut = T[0] + 0.7 * span
        train, test = T <= cut, T > cut

        if self.confident and self.second is not None and self.omega is not None:  # two sinusoids, locked
            self._fit_two(T, S, tm, span, train, test, self.omega, local=True)
            return
        # The drift is a term of the model only where the samples span DRIFT_CYCLES of the sinusoid's period: over
        # less, a drift and a sinusoid of a slightly different frequency fit the same samples and part by
        # millimetres two seconds later (a quarter period is enough for the sinusoid alone). The candidates are
        # compared within one basis (more terms would favour the frequencies allowed a drift): the one the
        # frequency found without a drift allows; a locked model keeps or drops its drift by which of the two
        # predicts the held-out samples better (so that a model locked without one is not dropped for the drift
        # the longer span now allows).
        ws = np.asarray(cands, dtype=np.float64)
        errs = self._held_out_many(ws, T, S, tm, train, test, False)
        drift = span * float(ws[int(np.argmin(errs))]) >= DRIFT_CYCLES * TWO_PI
        if drift:
            errs_drift = self._held_out_many(ws, T, S, tm, train, test, True)
            if self.confident and min(errs) <= min(errs_drift):
                drift = False
            else:
                errs = errs_drift

        # (the samples are in time order: the training samples are the first ones, the held-out ones the rest)
        n_train = int(np.count_nonzero(train))
        trend = np.ascontiguousarray(_drift(T, tm, drift))
        compiled = bool(np.isfinite(S).all())  # (numba's lstsq refuses what numpy's would turn into NaN)

        contiguous = all(x.flags.c_contiguous and x.dtype == np.float64 for x in (T, S, trend))
        held_out_compiled = self._held_out if contiguous else held_out_error  # (the typed entry: no dispatch)

        def held_out(w: float) -> float:
            return (held_out_compiled if compiled else held_out_error_plain)(T, S, trend, n_train, w)

        i = int(np.argmin(errs))
        locked = self.confident
        # refine between the grid's neighbours (golden-section search on the held-out error); a locked model too:
        # its candidates are 1.5% apart, and a frequency 0.07% off (found on the first seconds of samples) is
        # 0.3 mm of phase on a 30 mm swing 8 s later, which the held-out error then counts against the model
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
        self._accept(T, S, tm, span, w, pred_err, drift)
        if not locked and not self.confident and pred_err >= self.max_residual:  # not one sinusoid: try two
            self._fit_two(T, S, tm, span, train, test, w, local=False)

    def _remove_slope(self, T: FloatArray, X: FloatArray, S: FloatArray, tm: float, n: FloatArray) -> FloatArray:
        """Fit the plane's slope across the normal ``n`` with the last model's frequency (a drift and a
        sinusoid in time, a plane in the samples' in-plane offsets ``X`` from the pivot), keep it in ``slope`` and
        return the samples as the surface at the pivot (the slope taken off)."""
        e1 = np.cross(n, np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0]))
        e1 /= float(np.sqrt(e1 @ e1))
        e2 = np.cross(n, e1)
        UV = X @ np.stack([e1, e2]).T  # (n, 2) in-plane offsets (m)
        wide = np.ptp(UV, axis=0) >= 5e-3  # along an axis the samples span less of, no slope is told
        self.slope = np.zeros(2)
        if not wide.any():
            return S
        w = float(self.omega)  # type: ignore[arg-type]
        A = np.column_stack([np.ones_like(T), T - tm, np.sin(w * T), np.cos(w * T), UV[:, wide]])
        x, *_ = np.linalg.lstsq(A, S, rcond=None)
        self.slope[wide] = x[4:]
        self._slope_axes = np.stack([e1, e2])
        self._slope_range = (UV.min(axis=0), UV.max(axis=0))
        return S - UV @ self.slope  # type: ignore[no-any-return]

    def _slope_at_pen(self, since: FloatArray | None = None) -> float:
        """The fitted slope's height (m) at the pen's latest position, from the pivot or from the point
        ``since`` (0 without a slope); the pen's offsets are taken within the samples' extent."""
        if not self.fit_slope or self._p_now is None or not self.slope.any():
            return 0.0
        uv = np.clip(self._slope_axes @ (self._p_now - self.pivot), *self._slope_range)
        if since is not None:
            uv = uv - np.clip(self._slope_axes @ (since - self.pivot), *self._slope_range)
        return float(self.slope @ uv)

    def _fit_two(
        self,
        T: FloatArray,
        S: FloatArray,
        tm: float,
        span: float,
        train: NDArray[np.bool_],
        test: NDArray[np.bool_],
        w1: float,
        *,
        local: bool,
    ) -> None:
        """A drift plus two sinusoids: the first frequency ``w1`` (from the one-sinusoid fit, or the locked one),
        the second chosen on held-out samples (a scan, or around the locked one), both refined once."""

        def basis(ws: tuple[float, float], tt: FloatArray) -> FloatArray:
            return np.column_stack(
                [
                    np.ones_like(tt),
                    tt - tm,
                    np.sin(ws[0] * tt),
                    np.cos(ws[0] * tt),
                    np.sin(ws[1] * tt),
                    np.cos(ws[1] * tt),
                ]
            )

        def held_out(ws: tuple[float, float]) -> float:
            if abs(ws[0] - ws[1]) < 0.05 * ws[0]:
                return math.inf
            A = basis(ws, T)
            x, *_ = np.linalg.lstsq(A[train], S[train], rcond=None)
            return float(np.sqrt(np.mean((A[test] @ x - S[test]) ** 2))) if test.any() else 0.0

        if local and self.second is not None:
            w2s = self.second[2] * np.array([0.97, 0.985, 1.0, 1.015, 1.03])
        else:
            w2s = np.geomspace(self.omega_range[0], self.omega_range[1], 60)
        best = min(((w1, float(w2)) for w2 in w2s), key=held_out)
        if not local:  # golden-section refinement of each frequency in turn, between the scan's neighbours
            step = float(w2s[1] / w2s[0]) if len(w2s) > 1 else 1.03
            for which, ratio in ((1, step), (0, 1.02), (1, 1.01)):
                best = self._golden(held_out, best, which, ratio)
        err = held_out(best)
        A = basis(best, T)
        x, *_ = np.linalg.lstsq(A, S, rcond=None)
        res = A @ x - S
        residual = float(np.sqrt(np.mean(res**2)))
        slow = min(best)
        amplitudes = math.hypot(x[2], x[3]) + math.hypot(x[4], x[5])
        seen = float(S.max() - S.min())
        ok = (
            err < self.max_residual
            and residual < self.max_residual
            and span * slow > 0.6 * TWO_PI
            and amplitudes < seen + 2e-3  # no two large sinusoids cancelling each other within the window
        )
        if ok and not self.touching and not self.confident:  # adopt a new model only where it agrees with now
            x_now = basis(best, np.array([t_now := float(T[-1])]))[0] @ x
            ok = abs(float(x_now) - self._predict(t_now)[0]) < 2e-3
        if ok:
            was = self.confident
            self.omega = best[0]
            self.model = (float(x[0]), float(x[1]), tm, float(x[2]), float(x[3]), best[0])
            self.second = (float(x[4]), float(x[5]), best[1])
            self.residual = residual
            self.prediction_error = err
            self.confident = True
            if not was:
                self.online_residual = 0.0
        else:
            self.second = None
            self.confident = False

    @staticmethod
    def _golden(
        cost: Callable[[tuple[float, float]], float], ws: tuple[float, float], which: int, ratio: float
    ) -> tuple[float, float]:
        """Minimise ``cost`` over frequency ``which`` of ``ws`` within a factor ``ratio`` (golden section)."""

        def at(w: float) -> tuple[float, float]:
            return (w, ws[1]) if which == 0 else (ws[0], w)

        lo, hi = ws[which] / ratio, ws[which] * ratio
        g = (math.sqrt(5.0) - 1.0) / 2.0
        a, b = hi - g * (hi - lo), lo + g * (hi - lo)
        fa, fb = cost(at(a)), cost(at(b))
        for _ in range(14):
            if fa < fb:
                hi, b, fb = b, a, fa
                a = hi - g * (hi - lo)
                fa = cost(at(a))
            else:
                lo, a, fa = a, b, fb
                b = lo + g * (hi - lo)
                fb = cost(at(b))
        cand = at(a) if fa < fb else at(b)
        return cand if cost(cand) < cost(ws) else ws

    @staticmethod
    def _held_out_many(
        ws: FloatArray,
        T: FloatArray,
        S: FloatArray,
        tm: float,
        train: NDArray[np.bool_],
        test: NDArray[np.bool_],
        drift: bool = True,
    ) -> list[float]:
        """The held-out prediction error for many frequencies at once: the 4x4 normal equations of every
        candidate, batched."""
        if not test.any():
            return [0.0] * len(ws)
        Tr, Te = T[train], T[test]

        def basis(tt: FloatArray) -> FloatArray:  # (n_w, n_t, 4)
            wt = ws[:, None] * tt[None, :]
            one = np.broadcast_to(np.ones_like(tt), wt.shape)
            lin = np.broadcast_to(_drift(tt, tm, drift), wt.shape)
            return np.stack([one, lin, np.sin(wt), np.cos(wt)], axis=-1)

        A = basis(Tr)
        G = np.einsum("wti,wtj->wij", A, A) + 1e-15 * np.eye(4)
        b = np.einsum("wti,t->wi", A, S[train])
        try:
            x = np.linalg.solve(G, b[..., None])[..., 0]
        except np.linalg.LinAlgError:  # too few training samples for a candidate (a 50 Hz loop's short contacts)
            x = np.stack([np.linalg.lstsq(Gw, bw, rcond=None)[0] for Gw, bw in zip(G, b, strict=True)])
        pred = np.einsum("wti,wi->wt", basis(Te), x)
        return np.sqrt(np.mean((pred - S[test][None, :]) ** 2, axis=1)).tolist()  # type: ignore[no-any-return]

    def _accept(
        self, T: FloatArray, S: FloatArray, tm: float, span: float, w: float, pred_err: float, drift: bool = True
    ) -> None:
        """Fit every sample at frequency ``w`` (with a drift or without, one robust pass) and decide whether to
        trust the model."""
        A = np.column_stack([np.ones_like(T), _drift(T, tm, drift), np.sin(w * T), np.cos(w * T)])
        x, *_ = np.linalg.lstsq(A, S, rcond=None)
        res = A @ x - S
        mad = float(np.median(np.abs(res)))
        keep = np.abs(res) <= max(4.0 * mad, 20e-6)  # one robust pass: drop impacts the filter got wrong
        if keep.sum() >= 20 and not keep.all():
            x, *_ = np.linalg.lstsq(A[keep], S[keep], rcond=None)
            res = (A @ x - S)[keep]
        self.omega = w
        self.model = (float(x[0]), float(x[1]), tm, float(x[2]), float(x[3]), w)
        self.second = None
        self.residual = float(np.sqrt(np.mean(res**2)))
        self.prediction_error = pred_err
        amp = math.hypot(x[2], x[3])
        # trust the sinusoid when it predicted held-out samples to a fraction of a millimetre (or, on noisy samples,
        # within HELD_OUT_NOISE times its own residual), fits all of them as well, and the samples span enough of its
        # period (or the plate barely moves)
        was = self.confident
        fits = pred_err < max(self.max_residual, HELD_OUT_NOISE * self.residual) and self.residual < self.max_residual
        seen = amp < 0.5e-3 or span * w > self.min_cycles * TWO_PI
        if fits and not seen and not self.fit_slope:  # a short arc: trusted if it pins the gaps to come
            noise = max(self.residual, self.noise_floor)
            ahead = float(T[-1]) + np.linspace(0.0, self.trust_horizon, 16)
            self.horizon_std = noise * prediction_std(T, ahead, self.model, drift)
            seen = self.horizon_std <= self.trust_std
        self.confident = fits and seen
        if self.confident and not was:
            self.online_residual = 0.0


def prediction_std(T: FloatArray, ahead: FloatArray, model: tuple[float, ...], drift: bool) -> float:
    """The largest standard deviation (per unit noise on the samples) of the surface model's prediction at the
    times ``ahead`` (s), the model ``s(t) = a + b (t - t_m) + c sin(w t) + d cos(w t)`` (``model`` = (a, b, t_m,
    c, d, w); ``b`` a parameter only with ``drift``) fitted by least squares to samples at times ``T`` (s): the
    linearised covariance ``(J^T J)^-1`` with the frequency among the parameters, carried to each prediction,
    ``sqrt(g^T (J^T J)^-1 g)``. A fit over a whole period predicts the next seconds about as well as one sample is
    known; one over a short arc, far worse, and how much worse depends on the arc (beyond the paper).

    >>> T = np.linspace(0.0, 12.6, 400)                    # a whole period of a 0.5 rad/s plate
    >>> round(prediction_std(T, np.array([13.0, 15.0]), (0.0, 0.0, 6.3, 0.02, 0.0, 0.5), False), 2)
    0.15
    >>> short = np.linspace(0.0, 1.5, 150)                 # 0.12 of its period, through its turning point
    >>> prediction_std(short - 0.75 + np.pi, np.array([4.0, 6.0]), (0.0, 0.0, 0.0, 0.02, 0.0, 0.5), False) > 100
    True
    """
    _, _, tm, c, d, w = model

    def jacobian(t: FloatArray) -> FloatArray:
        sw, cw = np.sin(w * t), np.cos(w * t)
        cols = [np.ones_like(t), *([t - tm] if drift else []), sw, cw, t * (c * cw - d * sw)]
        return np.column_stack(cols)

    J = jacobian(np.asarray(T, dtype=np.float64))
    G = jacobian(np.asarray(ahead, dtype=np.float64))
    try:
        M = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return math.inf
    var = np.einsum("ij,jk,ik->i", G, M, G)
    return float(np.sqrt(max(float(var.max()), 0.0)))


class ForceLine:
    """The wrist sensor's offset across the plate normal, from the readings themselves (beyond the paper).

    With surface friction neglected, the contact force on the pen is ``-f n`` (``f`` the normal force, ``n`` the
    plate's normal), so while the tool's orientation is held the readings in frame 0 lie on the line
    ``F = -f n + b``, whatever the sensor's remaining offset ``b`` (its zero drift since the tare, the tool model's
    error). Its direction is the normal and its intercept the offset: an exponentially weighted least-squares fit
    of the readings on their normal force (time constant ``window`` s) gives both once the force has varied
    enough (``min_spread`` N, standard deviation). Only the offset's part across the normal is identifiable
    (along it, an offset and a press look alike): :meth:`offset` returns that part, to be subtracted from the
    readings before their direction is taken as the normal. A constant offset then no longer tilts the
    estimate by ``|b| / f`` (0.1 N at 2.5 N: 2.3 deg).

    >>> n = np.array([0.0, np.sin(0.3), np.cos(0.3)])
    >>> b = np.array([0.08, -0.05, 0.02])                 # the sensor's offset, N
    >>> line = ForceLine()
    >>> for k in range(4000):
    ...     f = 2.5 + np.sin(0.01 * k)                    # a varying press, N
    ...     line.add(-f * n + b, f, 1e-3)
    >>> off = line.offset(n)
    >>> bool(np.allclose(off, b - (b @ n) * n, atol=1e-6)), abs(float(off @ n)) < 1e-12
    (True, True)
    """

    def __init__(self, window: float = 3.0, min_spread: float = 0.2, min_time: float = 1.0) -> None:
        self.window = window
        self.min_spread = min_spread
        self.min_time = min_time
        self._s0 = 0.0  # the weights' sum (s)
        self._sf = 0.0
        self._sff = 0.0
        self._sF = np.zeros(3)
        self._sfF = np.zeros(3)
        self._b = np.zeros(3)  # the latest fit's offset (N)

    def add(self, F: FloatArray, f: float, h: float) -> None:
        """One reading ``F`` (N, frame 0, the force on the pen) while pressing with normal force ``f`` (N), ``h`` s
        after the previous one."""
        decay = math.exp(-h / self.window)
        self._s0 = decay * self._s0 + h
        self._sf = decay * self._sf + h * f
        self._sff = decay * self._sff + h * f * f
        self._sF *= decay
        self._sF += h * F
        self._sfF *= decay
        self._sfF += (h * f) * F

    def shift(self, delta: FloatArray) -> None:
        """The readings to come are ``delta`` (N, frame 0) less than they were (the sensor's zero re-measured:
        :class:`~itech_arm.control.compensation.SensorRebias`): the fit's past readings are taken as if they had
        been too, so that the offset it finds drops by ``delta`` at once rather than over its window."""
        d = np.asarray(delta, dtype=np.float64)
        self._sF -= self._s0 * d
        self._sfF -= self._sf * d
        self._b = self._b - d

    def offset(self, n: FloatArray) -> FloatArray:
        """The readings' offset across the normal ``n`` (N, frame 0): zero until the force has varied enough, then
        the latest fit's (held while the force stays steady)."""
        s0 = self._s0
        if s0 >= min(self.min_time, 0.9 * self.window):
            mf = self._sf / s0
            var = self._sff / s0 - mf * mf
            if var >= self.min_spread**2:
                mF = self._sF / s0
                slope = (self._sfF / s0 - mf * mF) / var
                self._b = mF - slope * mf
        b = self._b
        return b - float(b @ n) * n


def normal_authority(arm: Arm, q: FloatArray, normal: FloatArray) -> tuple[float, float]:
    """What the motors can do along the plate normal at rest at ``q``: the tool's effective mass there,
    ``m = 1 / (n^T J D^-1 J^T n)`` (kg), and the largest deceleration of a pen moving into the plate (m/s^2):
    every joint at its torque limit in the sign that helps, gravity held, ``sum_i |w_i| tau_max,i + w . g`` with
    ``w = D^-1 J^T n`` (the other coordinates are left to move as they will: an upper bound on any controller).

    >>> arm = Arm.default()
    >>> m, a = normal_authority(arm, arm.home, np.array([0.0, 1.0, 0.0]))
    >>> m > 50 and a > 1
    True
    """
    J = arm.jacobian(q)[:3]
    D = arm.mass_matrix(q)
    w = np.linalg.solve(D, J.T @ np.asarray(normal, dtype=np.float64))
    mass = 1.0 / float(J.T.dot(np.asarray(normal, dtype=np.float64)) @ w)
    g = arm.gravity_torque(q)
    brake = float(np.abs(w) @ arm.description.torque_limits + w @ g)
    return mass, max(brake, 1e-3)


def first_touch_bound(
    closing_speed: float, contact: ContactModel, mass: float, authority: float, reaction: float, h: float = 1e-5
) -> float:
    """The least peak force (N) any controller can reach when the pen meets the plate at ``closing_speed`` (m/s)
    through the spring-damper ``contact``, reacting after ``reaction`` s with all its ``authority`` (m/s^2) on a
    tool of effective ``mass`` (kg): the relative motion ``x'' = -f / m`` during the reaction and
    ``x'' = -f / m - authority`` after it, ``f = max(k x + c x', 0)``, until the relative speed is zero; braking
    at full authority minimises the penetration and its rate at every instant, hence the force. (The plate's own
    acceleration is taken as zero.)

    >>> cm = ContactModel(10_000.0, 100.0, 0.4)
    >>> round(first_touch_bound(0.06, cm, 120.0, 3.6, 0.001), 1)  # 60 mm/s, 1 ms of reaction
    7.3
    >>> round(first_touch_bound(0.06, cm, 120.0, 3.6, 0.0), 1) < 7.3   # each ms of reaction costs about k v dt
    True
    """
    k, c = contact.stiffness, contact.damping
    x, v, t, peak = 0.0, float(closing_speed), 0.0, 0.0
    if v <= 0.0:
        return 0.0
    while v > 0.0 and t < 1.0:
        f = max(k * x + c * v, 0.0)
        peak = max(peak, f)
        a = -f / mass - (authority if t >= reaction else 0.0)
        v += a * h
        x += v * h
        t += h
    return peak
