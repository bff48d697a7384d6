"""The six drives' loop period in compiled kernels: :func:`control_all` and :func:`sense_all`.

:class:`~itech_arm.hardware.firmware.KelerFirmware` keeps its per-period state (CiA 402 state, mode, faults,
the loops' integrators, the measured position and speed, the cubic profile) and the registers its loops read in
one float64 row (``NF`` fields, laid out below), and :class:`~itech_arm.hardware.firmware.DriveLine` keeps the
six drives' rows in one ``(6, NF)`` array. Everything the master does (register reads and writes, the
controlword's transitions) stays in the firmware's Python, once per Modbus frame; what runs every loop period
for every drive (supervision, the current reference of the active mode, the current limit, the brake, the
encoder count and the velocity estimate) runs here, for all six drives in one call. The arithmetic is
:meth:`~itech_arm.hardware.firmware.KelerFirmware.control` and
:meth:`~itech_arm.hardware.firmware.KelerFirmware.sense` written over the row, operation for operation in the
same order (numba without fastmath: IEEE arithmetic in source order), so that a line run by the kernels and one
run drive by drive in Python agree exactly (``tests/test_hardware_firmware.py`` checks it on random command
sequences). The constants live in this file (numba's cache does not see changes to another file's constants).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from itech_arm.compiled import kernel

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# --- the row ----------------------------------------------------------------------------------------------
# per-period state
STATE, MODE, FAULTS, INJECTED, LIMIT, T, T_REF, T_FAULT = 0, 1, 2, 3, 4, 5, 6, 7
POS, W, I, P_DEM, INT_P, INT_V = 8, 9, 10, 11, 12, 13  # counts, motor rad/s, A, counts, motor rad s, A
CUB_ON, CUB_T0, CUB_P0, CUB_P1, CUB_DUR = 14, 15, 16, 17, 18  # the cubic profile (s, counts, counts, s)
ERR, STARTED, RING_I = 19, 20, 21  # error code; velocity estimate started; its ring's index
# the registers the loops read, in SI where the Python multiplies by a scale (the same products)
WD_S, FE_WIN, PL_MIN, PL_MAX, I_LIM, W_FF, I_FF, KE = 22, 23, 24, 25, 26, 27, 28, 29
TPOS, W_MAX, KP, KI, KV, KIV, CPMR, HOME, I_LIM_V = 30, 31, 32, 33, 34, 35, 36, 37, 38
# the physical drive and its estimator
PHYS_K, PHYS_KT, PHYS_RATIO, SUPPLY, RES, HOLD, EST_SCALE, EST_N, EST_WINDOW = 39, 40, 41, 42, 43, 44, 45, 46, 47
NF = 48

# CiA 402 states by number (KelerFirmware maps its State enum onto these)
ST_NOT_READY, ST_DISABLED, ST_READY, ST_SWITCHED_ON, ST_ENABLED, ST_QUICK_STOP, ST_REACTION, ST_FAULT = range(8)
# modes of operation (registers.OpMode)
M_NONE, M_CUBIC, M_POSITION, M_VELOCITY, M_CURRENT, M_OPEN_LOOP = 0, 1, 8, 9, 10, -1
# fault bits (registers.FaultBits) the loops raise
F_WATCHDOG, F_FOLLOWING, F_POSITION_LIMIT = 1 << 1, 1 << 2, 1 << 3
FAULT_REACTION_TIME = 0.1  # s of braking before the motor is switched off (as firmware.FAULT_REACTION_TIME)
RPM = 2.0 * math.pi / 60.0


@kernel
def _fault(s: FloatArray, bits: int, t: float, codes: IntArray) -> None:
    """KelerFirmware.fault on a row: latch ``bits``; the first fault's lowest bit names the error code."""
    if bits == 0:
        return
    faults = int(s[FAULTS])
    first = faults == 0
    s[FAULTS] = faults | bits
    if first:
        lowest = bits & -bits
        code = 0xFF00
        for b in range(codes.shape[0]):
            if lowest == 1 << b:
                code = codes[b]
        s[ERR] = code
    st = s[STATE]
    if st != ST_FAULT and st != ST_REACTION:
        s[STATE] = ST_REACTION
        s[T_FAULT] = t
        s[INT_V] = 0.0


@kernel
def _limit_speed(s: FloatArray, w: float) -> float:
    w_max = s[W_MAX]
    if abs(w) > w_max:
        s[LIMIT] = 1.0
        return math.copysign(w_max, w)
    return w


@kernel
def _speed_loop(s: FloatArray, w_ref: float, i_ff: float, dt: float) -> float:
    kv = s[KV]
    ki = s[KIV]
    lim = s[I_LIM_V]
    e = w_ref - s[W]
    i_un = kv * e + s[INT_V] + i_ff
    if not (abs(i_un) >= lim and i_un * e > 0):
        s[INT_V] += ki * e * dt
    v = s[INT_V]
    v = v if v < lim else lim  # min(lim, v)
    s[INT_V] = v if v > -lim else -lim  # max(-lim, .)
    return float(kv * e + s[INT_V] + i_ff)


@kernel
def _position_loop(s: FloatArray, w_ff: float, i_ff: float, dt: float) -> float:
    cpmr = s[CPMR]
    e = (s[P_DEM] - s[POS]) / cpmr
    kp = s[KP]
    ki = s[KI]
    w_max = s[W_MAX]
    w_un = kp * e + ki * s[INT_P] + w_ff
    if ki > 0 and not (abs(w_un) >= w_max and w_un * e > 0):
        s[INT_P] += e * dt
        lim = w_max / ki
        v = s[INT_P]
        v = v if v < lim else lim
        s[INT_P] = v if v > -lim else -lim
    return _speed_loop(s, _limit_speed(s, kp * e + ki * s[INT_P] + w_ff), i_ff, dt)


@kernel
def _clamp_target(s: FloatArray, p: float) -> tuple[float, bool]:
    lo = s[PL_MIN]
    hi = s[PL_MAX]
    if lo < hi and not (lo <= p <= hi):
        return (lo if p < lo else hi), True
    return p, False


@kernel
def _current_reference(s: FloatArray, dt: float) -> float:
    st = s[STATE]
    if st == ST_QUICK_STOP or st == ST_REACTION:  # noqa: SIM109 (plain comparisons in the kernel)
        return _speed_loop(s, 0.0, 0.0, dt)
    if st != ST_ENABLED:
        s[INT_V] = 0.0
        return 0.0
    m = s[MODE]
    w_ff = s[W_FF]
    i_ff = s[I_FF]
    if m == M_CURRENT:
        return float(i_ff)
    if m == M_OPEN_LOOP:
        supply = s[SUPPLY]
        v = s[KE] * _limit_speed(s, w_ff)
        v = v if v < supply else supply
        v = v if v > -supply else -supply
        return float((v - s[PHYS_KT] * s[W]) / s[RES])
    if m == M_VELOCITY:
        w_ref = _limit_speed(s, w_ff)
        s[P_DEM] += w_ref * dt * s[CPMR]
        return _speed_loop(s, w_ref, i_ff, dt)
    if m == M_POSITION:
        target, clipped = _clamp_target(s, s[TPOS])
        if clipped:
            s[LIMIT] = 1.0
        s[P_DEM] = target
        return _position_loop(s, w_ff, i_ff, dt)
    if m == M_CUBIC:
        w_c = 0.0
        if s[CUB_ON] != 0.0:
            t0 = s[CUB_T0]
            p0 = s[CUB_P0]
            p1 = s[CUB_P1]
            dur = s[CUB_DUR]
            tau = (s[T] - t0) / dur
            tau = 0.0 if 0.0 > tau else tau  # max(., 0.0), as Python's max picks
            tau = 1.0 if 1.0 < tau else tau  # min(., 1.0)
            s[P_DEM] = p0 + (p1 - p0) * (3 * tau * tau - 2 * math.pow(tau, 3.0))  # Eq. 26, rest to rest
            w_c = (p1 - p0) * 6 * tau * (1 - tau) / dur / s[CPMR]
            if tau >= 1.0:
                s[CUB_ON] = 0.0
        return _position_loop(s, w_c, 0.0, dt)
    return 0.0


@kernel
def _supervise(s: FloatArray, t: float, codes: IntArray) -> None:
    injected = int(s[INJECTED])
    if injected and not (int(s[FAULTS]) & injected):
        _fault(s, injected, t, codes)
    if s[STATE] == ST_ENABLED:
        m = s[MODE]
        wd = s[WD_S]
        win = s[FE_WIN]
        moving = not (m != M_POSITION and m != M_CUBIC and m != M_VELOCITY)  # (plain comparisons: compiled)
        if wd > 0 and t - s[T_REF] > wd:
            _fault(s, F_WATCHDOG, t, codes)
        elif moving and win != 0 and abs(s[P_DEM] - s[POS]) > win:
            _fault(s, F_FOLLOWING, t, codes)
        if s[STATE] == ST_ENABLED and not (m == M_NONE or m == M_POSITION or m == M_CUBIC):  # noqa: SIM109
            lo = s[PL_MIN]
            hi = s[PL_MAX]
            if lo < hi and not (lo <= s[POS] <= hi):
                _fault(s, F_POSITION_LIMIT, t, codes)
    if s[STATE] == ST_REACTION and (t - s[T_FAULT] >= FAULT_REACTION_TIME or abs(s[W]) < 0.05):
        s[STATE] = ST_FAULT


@kernel
def control_all(S: FloatArray, t: float, dt: float, tau: FloatArray, brake: FloatArray, codes: IntArray) -> None:
    """One loop period of every drive (rows of ``S``) at time ``t`` (s), period ``dt`` (s): each drive's joint
    torque into ``tau`` (Nm) and its holding brake's torque into ``brake`` (Nm; engaged unless the motor is
    powered). ``codes``: the CiA 402 error code of each fault bit (int64). As KelerFirmware.control."""
    for k in range(S.shape[0]):
        s = S[k]
        _supervise(s, t, codes)
        s[LIMIT] = 0.0
        i_ref = _current_reference(s, dt)
        lim = s[I_LIM]
        if i_ref > lim:
            s[LIMIT] = 1.0
            i_ref = lim
        elif i_ref < -lim:
            s[LIMIT] = 1.0
            i_ref = -lim
        s[I] = i_ref
        tau[k] = i_ref * s[PHYS_KT] * s[PHYS_RATIO]
        st = s[STATE]
        powered = not (st != ST_ENABLED and st != ST_QUICK_STOP and st != ST_REACTION)
        brake[k] = 0.0 if powered else s[HOLD]


@kernel
def sense_all(S: FloatArray, ring: FloatArray, q: FloatArray, qd: FloatArray, t: float) -> None:
    """Every drive counts its encoder at time ``t`` (s), the joints at ``q`` (rad; ``qd`` rad/s only starts an
    estimate) and updates its velocity estimate (``ring``: each drive's last counts). As KelerFirmware.sense."""
    for j in range(S.shape[0]):
        s = S[j]
        s[T] = t
        k = s[PHYS_K]
        counts = np.rint(q[j] * k)
        n = int(s[EST_N])
        n1 = n + 1
        if s[STARTED] == 0.0:
            rate = qd[j] * k * s[EST_WINDOW] / n
            for i in range(n):
                ring[j, i] = counts - rate * (n - i)
            ring[j, n] = counts
            s[RING_I] = n
            counts_per_s = rate * n * s[EST_SCALE]
            s[STARTED] = 1.0
        else:
            i = (int(s[RING_I]) + 1) % n1
            ring[j, i] = counts
            s[RING_I] = i
            counts_per_s = (counts - ring[j, (i + 1) % n1]) * s[EST_SCALE]
        s[POS] = counts + s[HOME]
        s[W] = counts_per_s / s[CPMR]
