"""One control period of :class:`~itech_arm.sim.robot.SimRobot` in one compiled call.

A simulator tick is: the command into MuJoCo's ``ctrl``; before each physics step the plate's joints set as its
motion prescribes, then ``mj_step``; then the encoders and the wrist sensor sampled (ATI sign, noise, range)
into the robot's tick record (:data:`~itech_arm.robot.TICK`), and with realistic sensing the sensors' models
(:func:`measure`: encoder counts, the drive's velocity estimate, the Net F/T's filter, offset and drift)
applied to that record. Through the Python bindings that is a dozen calls
per tick, each dearer than its arithmetic. :func:`advance` does all of it in one kernel that calls MuJoCo's own
``mj_step`` through its C API (the very library the Python bindings wrap, loaded once; model and data passed by
address), and :func:`write_torque` checks and applies a torque command. :func:`advance_plain` and
:func:`write_torque_plain` are the same steps through the Python bindings: the reference the kernels are
tested against (``SimRobot(compiled=False)`` runs on them, and then its numpy sensing stage,
``SimRobot._measure``, the reference of :func:`measure`).

Layout of the tick record as float64s (:data:`~itech_arm.robot.TICK`, checked at import): t 0, q 1-6, qd 7-12,
wrench 13-18, command 19-24, contact force 25, plate displacement 26, bus time 27. The sensor is sampled at
every step (and again at every further read before the next step), like a sensor that streams. The record's
time after a period is the robot's clock (``CLOCK``, set before the call, or :func:`tick`'s argument: the robot
keeps time, a pre-roll ending exactly at 0).
"""

from __future__ import annotations

import functools
import glob
import os
from typing import Any

import llvmlite.binding as llvm
import mujoco
import numpy as np
from numba import types
from numba.extending import intrinsic
from numba.np.numpy_support import carray
from numpy.typing import NDArray

from itech_arm.compiled import entry, kernel
from itech_arm.robot import TICK

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# The robot's one float64 buffer: its tick record (robot.TICK: the tick being read and commanded), the sensor's
# range, the torque limits, the control period, the rows of the blocks drawn ahead in use, the time after the
# coming period (CLOCK), the last tick's record as it was when stepped (LAST), then the blocks: the plate's joints
# at every physics step of the next PLATE_TICKS ticks (y, y_dot, tilt, tilt_rate), NOISE_ROWS rows of sensor noise
# (bias included), and the sensing stage's block (its layout below).
T, Q, QD, W, CMD, FC, PY, RANGE, TAU_MAX, DT, PLATE_ROW, NOISE_ROW = 0, 1, 7, 13, 19, 25, 26, 28, 34, 40, 41, 42
CLOCK = 43
LAST, BLOCKS = 44, 72
PLATE_TICKS, NOISE_ROWS = 1024, 4096
_LAYOUT = {"t": T, "q": Q, "qd": QD, "wrench": W, "command": CMD, "contact_force": FC, "plate_y": PY}
_FIELDS: Any = TICK.fields
if any(_FIELDS[name][1] != 8 * i for name, i in _LAYOUT.items()) or TICK.itemsize != RANGE * 8:
    raise ImportError("itech_arm.sim.stepping: its offsets no longer match robot.TICK; update both together")
# What the kernels find where (int64s): MuJoCo's model and data, the addresses and sizes of qpos, qvel,
# sensordata and ctrl, the plate's drive and tilt joints (qpos, qvel addresses; -1 where the scene has none),
# physics steps per tick, where in the buffer the two blocks start, and where the sensing block starts (-1: the
# sensing stage is off, the record keeps the true state and the sensor's sample); for :func:`tick_from`, the
# robot's own buffer (address, size) and saturation counts (address; 0 until the robot's first tick sets them);
# while a run logs its ticks here (SimRobot.logging_ticks; LOG 0: not logging), the log's rows (address, rows, the
# next row) and the controller's diagnostics record and its rows (addresses; floats per record, 0: none).
MODEL, DATA, QPOS, QVEL, SENSORDATA, CTRL, NQ, NV, NSENSOR, NU = range(10)
DRIVE_Q, DRIVE_V, TILT_Q, TILT_V, SUBSTEPS, PLATE, NOISE, SENSING, BUF, NBUF, SATURATED = range(10, 21)
LOG, LOG_N, LOG_K, DIAG, DIAG_ROWS, DIAG_N = range(21, 27)
# for tick_from: the command's torques (address, stride in floats) and what the last call could not say in its
# return value (the tick's refill flags, or -1: the command was refused; ticks_from's CONTROL: the controller's
# compiled tick left the rest of its tick to Python).
TAU, TAU_STRIDE, STATUS, WHERE = range(27, 31)
CONTROL = -2
# what advance() asks for before the next step
REFILL_PLATE, REFILL_NOISE, REFILL_SENSING = 1, 2, 4


def buffer_size(substeps: int, sensing_block: int = 0) -> int:
    """Floats in a robot's buffer with ``substeps`` physics steps per tick and a sensing block of
    ``sensing_block`` floats (:func:`sensing_block_size`)."""
    return BLOCKS + PLATE_TICKS * substeps * 4 + NOISE_ROWS * 6 + sensing_block


def where(
    m: mujoco.MjModel,
    d: mujoco.MjData,
    drive: tuple[int, int],
    tilt: tuple[int, int],
    substeps: int,
    sensing_on: bool = False,
) -> IntArray:
    """The addresses the kernels work on (the ``WHERE`` layout); valid while ``m`` and ``d`` live. The sensing
    block (at the buffer's end, after the noise block) is applied by :func:`advance` if ``sensing_on``."""
    w = np.zeros(WHERE, dtype=np.int64)
    w[MODEL], w[DATA] = m._address, d._address
    w[QPOS], w[QVEL], w[SENSORDATA], w[CTRL] = (a.ctypes.data for a in (d.qpos, d.qvel, d.sensordata, d.ctrl))
    w[NQ], w[NV], w[NSENSOR], w[NU] = m.nq, m.nv, m.nsensordata, m.nu
    w[DRIVE_Q], w[DRIVE_V] = drive
    w[TILT_Q], w[TILT_V] = tilt
    w[SUBSTEPS], w[PLATE], w[NOISE] = substeps, BLOCKS, BLOCKS + PLATE_TICKS * substeps * 4
    w[SENSING] = w[NOISE] + NOISE_ROWS * 6 if sensing_on else -1
    return w


def _mujoco_step() -> Any:
    """MuJoCo's ``mj_step(const mjModel*, mjData*)`` as a function compiled code calls by name, from the shared
    library next to the Python bindings (the same one they use: one MuJoCo in the process). The two pointers are
    declared as ``intp`` (the addresses ``MjModel._address`` and ``MjData._address``), which the C calling
    convention of every 64-bit platform passes exactly as pointers."""
    here = os.path.dirname(mujoco.__file__)
    libs = sorted(
        glob.glob(os.path.join(here, "libmujoco.so*"))
        + glob.glob(os.path.join(here, "libmujoco*.dylib"))
        + glob.glob(os.path.join(here, "mujoco.dll"))
    )
    if not libs:
        raise ImportError(f"MuJoCo's shared library was not found next to its Python bindings in {here}")
    llvm.load_library_permanently(libs[0])
    return types.ExternalFunction("mj_step", types.void(types.intp, types.intp))


mj_step = _mujoco_step()


def _at(typingctx: Any, address: Any) -> Any:
    """``at(address)``: a float64 pointer from an address (an int), for ``numba.carray``: MuJoCo's arrays found
    by address."""
    pointer = types.CPointer(types.float64)  # type: ignore[no-untyped-call]

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], context.get_value_type(pointer))

    return pointer(types.intp), codegen


at: Any = intrinsic(_at)


def _at_int(typingctx: Any, address: Any) -> Any:
    """``at_int(address)``: :func:`at` for int64s (the ``where`` block and the saturation counts found by
    address)."""
    pointer = types.CPointer(types.int64)  # type: ignore[no-untyped-call]

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], context.get_value_type(pointer))

    return pointer(types.intp), codegen


at_int: Any = intrinsic(_at_int)


# --- the realistic sensing stage -----------------------------------------------------------------------------
# What SimRobot reports by default is not MuJoCo's state but what the arm's sensors give (sim/robot.py has the
# models and their sources): encoder angles rounded to whole counts, the drive's velocity estimate (the windowed
# count difference of kinematics.encoders.VelocityEstimator), and the Net F/T's reading (its first-order low-pass
# over the true wrench and the 7 kHz records' noise, the zero offset, the slow drift, clipped at the range).
# measure() does all of it for one period inside advance(), in the same compiled call as the physics: from
# Python, the same dozen numpy calls on 6-vectors cost about three times the physics step. Its reference is the
# numpy stage it replaces, SimRobot._measure (with the Python VelocityEstimator), which SimRobot(compiled=False)
# runs; tests/test_sensing.py checks that the two measure the same values over thousands of ticks, to 1e-12. Same
# arithmetic in the same order (no fastmath), and the same random streams: the filtered records' noise is drawn
# ahead in blocks of FT_ROWS rows from the very generator the numpy stage draws six numbers a period from.
# (It lives in this file, not a module of its own: numba's cache is per file, and a cached kernel is not compiled
# again when a kernel or a constant of another file that it uses changes.)
#
# The stage's state and constants are one float64 block s at the end of the robot's buffer; offsets into s:
# flags and scalars: S_QUANTISE (1: round to whole counts), S_PERIODS (the estimator's window in periods; 0:
# MuJoCo's exact rate), S_FILTER (1: the Net F/T's low-pass), S_DRIFT_ON, S_FT_ROW (the noise block's next row),
# S_EST_I (the estimator ring's newest slot), S_DRIFT_NEXT (s: when the drift is evaluated again), S_FT_A, S_FT_B,
# S_FT_ALPHA (the filter's coefficients per period); 6-vectors: S_CPR (counts per joint radian), S_SCALE (the
# estimator's 1 / (counts per rad x window)), S_FT_SIG and S_FT_NOISE (the filter's two states), S_FT_STD (the
# filtered records' noise), S_ZERO (what a reading adds: the offset less a software bias), S_RANGE, S_DRIFT (the
# drift now), S_VALUE (the estimate); the drift's sinusoids: S_DRIFT_W (3 angular rates), S_DRIFT_PHASE and
# S_DRIFT_AMP (3 x 6, row-major); S_FT: FT_ROWS rows of 6 standard normals; S_RING: the estimator's
# S_PERIODS + 1 past counts.
S_QUANTISE, S_PERIODS, S_FILTER, S_DRIFT_ON, S_FT_ROW, S_EST_I, S_DRIFT_NEXT, S_FT_A, S_FT_B, S_FT_ALPHA = range(10)
S_CPR, S_SCALE, S_FT_SIG, S_FT_NOISE, S_FT_STD, S_ZERO, S_RANGE, S_DRIFT, S_VALUE = range(10, 64, 6)
S_DRIFT_W, S_DRIFT_PHASE, S_DRIFT_AMP = 64, 67, 85
S_FT = 103
FT_ROWS = 4096
S_RING = S_FT + 6 * FT_ROWS
DRIFT_EVERY = 0.01  # s: the drift is slow; it is evaluated again after this long


def sensing_block_size(periods: int) -> int:
    """Floats in the sensing block of an estimator over ``periods`` control periods (0: none).

    >>> sensing_block_size(4) - sensing_block_size(0)  # the estimator's ring: 4 + 1 past counts of 6 joints
    24
    """
    return S_RING + 6 * (periods + 1)


@kernel
def drift(t: float, s: FloatArray) -> None:
    """The sensor's zero drift at time ``t`` (s) into ``s[S_DRIFT:S_DRIFT+6]``: the sum over the sinusoids
    ``amp sin(w t + phase)``, evaluated again only once ``t`` reaches ``s[S_DRIFT_NEXT]`` (every
    :data:`DRIFT_EVERY` s), as ``SimRobot._drift_now`` does.

    >>> s = np.zeros(sensing_block_size(0))
    >>> s[S_DRIFT_W : S_DRIFT_W + 3] = np.pi / 2.0  # a 4 s period
    >>> s[S_DRIFT_AMP : S_DRIFT_AMP + 6] = 1.0  # the first sinusoid, amplitude 1 on every axis
    >>> drift(1.0, s); float(s[S_DRIFT]), float(s[S_DRIFT_NEXT])
    (1.0, 1.01)
    >>> s[S_DRIFT_W : S_DRIFT_W + 3] = 0.0; drift(1.005, s); float(s[S_DRIFT])  # held until 1.01 s
    1.0
    """
    if t >= s[S_DRIFT_NEXT]:
        for i in range(6):
            acc = s[S_DRIFT_AMP + i] * np.sin(s[S_DRIFT_W] * t + s[S_DRIFT_PHASE + i])
            for p in range(1, 3):
                acc += s[S_DRIFT_AMP + 6 * p + i] * np.sin(s[S_DRIFT_W + p] * t + s[S_DRIFT_PHASE + 6 * p + i])
            s[S_DRIFT + i] = acc
        s[S_DRIFT_NEXT] = t + DRIFT_EVERY


@kernel
def measure(
    qpos: FloatArray,
    qvel: FloatArray,
    sensordata: FloatArray,
    t: float,
    q: FloatArray,
    qd: FloatArray,
    w: FloatArray,
    s: FloatArray,
) -> int:
    """One period's sample of the sensors into the record's ``q``, ``qd`` and ``w`` (written in place), from
    MuJoCo's true joint state (``qpos``, ``qvel``: the arm's first six) and wrist sensor (``sensordata[:6]``,
    MuJoCo's sign), at time ``t`` (s).

    * encoders: ``q = c / cpr`` with ``c = qpos cpr`` rounded to whole counts (ties to even, as ``np.round``);
    * the drive's estimate: the counts into the ring, ``qd = (c - c_{periods ago}) scale``; without one, MuJoCo's
      rate;
    * the Net F/T: ``sig += alpha (-sensordata - sig)`` (the true wrench, ATI's sign, through the low-pass),
      ``noise = a noise + b std z`` (the records' noise through it, ``z`` the noise block's next row), and
      ``w = sig + noise + zero``; without the filter, ``w`` is the data path's sample as it stands;
    * ``w += drift(t)``, clipped at ``+-range``.

    Returns 1 when that was the noise block's last row (refill it before the next period), else 0.

    >>> s = np.zeros(sensing_block_size(1))
    >>> s[S_QUANTISE], s[S_PERIODS], s[S_CPR : S_CPR + 6], s[S_SCALE : S_SCALE + 6] = 1.0, 1.0, 1024.0, 1.0
    >>> s[S_RANGE : S_RANGE + 6] = 100.0
    >>> q, qd, w = np.zeros(6), np.zeros(6), np.zeros(6)
    >>> qpos = np.array([10.4, 10.5, 11.5, 0.0, 0.0, 0.0]) / 1024.0  # 1024 counts per rad
    >>> measure(qpos, np.zeros(6), np.zeros(6), 0.0, q, qd, w, s)
    0
    >>> (q[:3] * 1024).tolist(), qd[:3].tolist()  # whole counts (ties to even); the rate from counts 0 before
    ([10.0, 10.0, 12.0], [10.0, 10.0, 12.0])
    """
    if s[S_QUANTISE] != 0.0 or s[S_PERIODS] != 0.0:
        periods = int(s[S_PERIODS])
        n1 = periods + 1
        k = (int(s[S_EST_I]) + 1) % n1
        old = S_RING + 6 * ((k + 1) % n1)
        new = S_RING + 6 * k
        for i in range(6):
            c = qpos[i] * s[S_CPR + i]
            if s[S_QUANTISE] != 0.0:
                c = np.rint(c)
            q[i] = c / s[S_CPR + i]
            if periods > 0:
                s[new + i] = c
                s[S_VALUE + i] = (c - s[old + i]) * s[S_SCALE + i]
                qd[i] = s[S_VALUE + i]
            else:
                qd[i] = qvel[i]
        if periods > 0:
            s[S_EST_I] = k
    refill = 0
    if s[S_FILTER] != 0.0:
        r = min(int(s[S_FT_ROW]), FT_ROWS - 1)
        z = S_FT + 6 * r
        alpha, a, b = s[S_FT_ALPHA], s[S_FT_A], s[S_FT_B]
        for i in range(6):
            s[S_FT_SIG + i] += alpha * (-sensordata[i] - s[S_FT_SIG + i])
            s[S_FT_NOISE + i] *= a
            s[S_FT_NOISE + i] += b * s[S_FT_STD + i] * s[z + i]
            w[i] = s[S_FT_SIG + i] + s[S_FT_NOISE + i] + s[S_ZERO + i]
        s[S_FT_ROW] = r + 1
        refill = 1 if r + 1 >= FT_ROWS else 0
    if s[S_DRIFT_ON] != 0.0:
        drift(t, s)
        for i in range(6):
            w[i] += s[S_DRIFT + i]
    for i in range(6):
        x, lim = w[i], s[S_RANGE + i]
        if x > lim:
            x = lim
        if x < -lim:
            x = -lim
        w[i] = x
    return refill


@kernel
def sense(where: IntArray, buf: FloatArray) -> int:
    """One sample of the wrist sensor into the record: ATI's sign (the tool side's force on the sensor, minus
    MuJoCo's parent-on-child force), plus the next row of noise (bias included), clipped at the sensor's range.
    Returns :data:`REFILL_NOISE` when that was the block's last row."""
    sensordata = carray(at(where[SENSORDATA]), where[NSENSOR])
    k = min(int(buf[NOISE_ROW]), NOISE_ROWS - 1)
    row = where[NOISE] + 6 * k
    for i in range(6):
        w = buf[row + i] - sensordata[i]
        r = buf[RANGE + i]
        buf[W + i] = -r if w < -r else (r if w > r else w)
    buf[NOISE_ROW] = k + 1
    return REFILL_NOISE if k + 1 >= NOISE_ROWS else 0


@kernel
def log_tick(where: IntArray, buf: FloatArray) -> None:
    """The tick as it was read and commanded (the record at ``LAST``) into the run's log, row ``where[LOG_K]``
    of the ``where[LOG_N]`` at ``where[LOG]``, with the controller's diagnostics record as it stands (``where[DIAG]``,
    ``where[DIAG_N]`` floats) into its row of ``where[DIAG_ROWS]``; then the next row. What ``run()``'s loop did
    with two numpy copies a tick (``rows[k] = last_tick``, ``diagnostics[k] = record``), the same floats. A full
    log takes nothing more (the loop never runs more ticks than it has rows)."""
    k = where[LOG_K]
    if k >= where[LOG_N]:
        return
    row = carray(at(where[LOG] + 8 * RANGE * k), RANGE)
    for i in range(RANGE):
        row[i] = buf[LAST + i]
    nd = where[DIAG_N]
    if nd > 0:
        record = carray(at(where[DIAG]), nd)
        out = carray(at(where[DIAG_ROWS] + 8 * nd * k), nd)
        for i in range(nd):
            out[i] = record[i]
    where[LOG_K] = k + 1


def log_tick_plain(
    where: IntArray, buf: FloatArray, rows: NDArray[Any], diagnostics: NDArray[Any] | None, record: NDArray[Any] | None
) -> None:
    """:func:`log_tick` in numpy, on the arrays themselves."""
    k = int(where[LOG_K])
    if k >= where[LOG_N]:
        return
    rows[k] = buf[LAST : LAST + RANGE].view(TICK).reshape(())
    if diagnostics is not None:
        diagnostics[k] = record
    where[LOG_K] = k + 1


@kernel
def advance(where: IntArray, buf: FloatArray) -> int:
    """One control period: ``where[SUBSTEPS]`` physics steps, each after setting the plate's drive and tilt
    joints from the plate block's next row; then the tick record one period later: time (``buf[CLOCK]``), encoders
    (the first six joints), the wrist wrench (:func:`sense`), the pen tip's contact force and the plate's
    displacement, and where ``where[SENSING]`` has a block, the sensing stage on that record
    (:func:`measure`). The record as it was before (read and commanded) is kept at ``LAST``, and logged while a
    run logs here (:func:`log_tick`). Returns which blocks ran out (:data:`REFILL_PLATE`, :data:`REFILL_NOISE`,
    :data:`REFILL_SENSING`): refill them before the next."""
    for i in range(RANGE):
        buf[LAST + i] = buf[i]  # the tick as it was read and commanded
    qpos = carray(at(where[QPOS]), where[NQ])
    qvel = carray(at(where[QVEL]), where[NV])
    dq, dv, tq, tv, n = where[DRIVE_Q], where[DRIVE_V], where[TILT_Q], where[TILT_V], where[SUBSTEPS]
    j = min(int(buf[PLATE_ROW]), PLATE_TICKS - 1)  # (a block not refilled holds its last row)
    for i in range(n):
        row = where[PLATE] + 4 * (j * n + i)
        if dq >= 0:
            qpos[dq] = buf[row]
            qvel[dv] = buf[row + 1]
        if tq >= 0:
            qpos[tq] = buf[row + 2]
            qvel[tv] = buf[row + 3]
        mj_step(where[MODEL], where[DATA])
    buf[PLATE_ROW] = j + 1
    buf[T] = buf[CLOCK]
    for i in range(6):
        buf[Q + i] = qpos[i]
        buf[QD + i] = qvel[i]
    refill = sense(where, buf)
    sensordata = carray(at(where[SENSORDATA]), where[NSENSOR])
    buf[FC] = sensordata[6]
    buf[PY] = qpos[dq] if dq >= 0 else 0.0
    b = where[SENSING]
    if b >= 0:
        s = buf[b:]
        if measure(qpos, qvel, sensordata, buf[T], buf[Q : Q + 6], buf[QD : QD + 6], buf[W : W + 6], s):
            refill |= REFILL_SENSING
    if where[LOG] != 0:
        log_tick(where, buf)
    return refill | (REFILL_PLATE if j + 1 >= PLATE_TICKS else 0)


@kernel
def write_torque(tau: FloatArray, where: IntArray, buf: FloatArray, saturated: IntArray) -> bool:
    """Joint torques (Nm) into MuJoCo's ``ctrl`` (its actuators clamp them at the limits) and the record; every
    joint over its limit counted in ``saturated``. False, and nothing applied, unless there are six finite values."""
    if len(tau) != 6:
        return False
    for i in range(6):
        if not np.isfinite(tau[i]):
            return False
    ctrl = carray(at(where[CTRL]), where[NU])
    for i in range(6):
        x = tau[i]
        if abs(x) > buf[TAU_MAX + i]:
            saturated[i] += 1
        ctrl[i] = x
        buf[CMD + i] = x
    return True


@kernel
def tick(tau: FloatArray, t: float, where: IntArray, buf: FloatArray, saturated: IntArray) -> int:
    """:func:`write_torque` then :func:`advance` to the time ``t`` (s, the robot's clock after the period, into
    ``buf[CLOCK]``): one control period of a torque command in one call. Returns -1, with nothing applied or
    stepped, if the command is not six finite values; else what :func:`advance` does."""
    if not write_torque(tau, where, buf, saturated):
        return -1
    buf[CLOCK] = t
    return advance(where, buf)


@kernel
def tick_from(t_now: float, where_address: int) -> float:
    """:func:`tick` on the robot's own arrays found by address: its ``where`` block at ``where_address``, its
    buffer, saturation counts and command at ``where[BUF]``, ``where[SATURATED]`` and ``where[TAU]`` (six floats
    ``where[TAU_STRIDE]`` apart), to the clock one period on from the robot's time ``t_now`` (s), as
    ``SimRobot._clock_after`` takes it: ``t_now + dt``, exactly 0 within 1e-9 of it (a pre-roll ends at t = 0).
    Returns that time; NaN when there is more to say, in ``where[STATUS]``: the blocks to refill (the tick was
    done), or -1 (the command was refused, nothing applied or stepped). The loop's path: from Python, every
    array argument costs its unboxing (numba wraps each in a new record of its own), so the arrays go by
    address, like MuJoCo's, and only two numbers cross."""
    where = carray(at_int(where_address), WHERE)
    buf = carray(at(where[BUF]), where[NBUF])
    saturated = carray(at_int(where[SATURATED]), 6)
    stride = where[TAU_STRIDE]
    tau = carray(at(where[TAU]), 5 * stride + 1)[::stride]
    t: float = t_now + buf[DT]
    if -1e-9 < t < 1e-9:
        t = 0.0
    status = tick(tau, t, where, buf, saturated)
    if status == 0:
        return t
    where[STATUS] = status
    return np.nan


@functools.cache
def typed_tick_from() -> Any:
    """:func:`tick_from`'s compiled code, called without numba's per-call typing: ``SimRobot.tick``'s path."""
    return entry(tick_from, types.float64, types.int64)


def _call_control(typingctx: Any, function: Any, t: Any, own: Any) -> Any:
    """``call_control(function, t, own)``: the C function ``int64 f(double t, int64 own)`` at address ``function``
    (a controller's compiled tick, :func:`ticks_from`'s callee), called from compiled code; its result (0: the
    tick is done). The address is an argument, not a constant of the code: the caller stays cacheable."""
    if not all(isinstance(x, (types.Integer, types.Float)) for x in (function, t, own)):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        from llvmlite import ir

        fnty = ir.FunctionType(ir.IntType(64), [ir.DoubleType(), ir.IntType(64)])
        f, tt, o = (context.cast(builder, x, a, b) for x, a, b in zip(args, signature.args, _CONTROL_ARGS, strict=True))
        return builder.call(builder.inttoptr(f, fnty.as_pointer()), [tt, o])

    return types.int64(function, t, own), codegen


_CONTROL_ARGS = (types.intp, types.float64, types.int64)
call_control: Any = intrinsic(_call_control)


@kernel
def ticks_from(t_now: float, where_address: int, control: int, own: int, n: int) -> int:
    """``n`` control periods of a controller whose tick is compiled too, in one call: before each, the
    controller's tick at the state's time (:func:`call_control` on ``control``, the address of a C function
    ``int64 (double t, int64 own)``: it reads the robot's state arrays and writes the command the robot's
    ``where`` block points at, ``where[TAU]``; it returns 0 when its tick is done), then :func:`tick_from`. The
    run's loop (``SimRobot.run_ticks``) with no Python between two physics steps. Returns the ticks done;
    ``where[STATUS]`` 0, or, when it stopped early, what :func:`tick_from` said: the blocks to refill (the last tick
    was done and is counted) or -1 (the last command was refused: not applied, not counted; the controller's tick
    for it ran), or :data:`CONTROL` when the controller's tick returned non-zero (it left the rest of that tick to
    Python: the controller's own to finish, then the robot's tick; not counted). The time after the ticks done is
    the record's (``buf[T]``)."""
    where = carray(at_int(where_address), WHERE)
    where[STATUS] = 0
    t = t_now
    for k in range(n):
        if call_control(control, t, own) != 0:
            where[STATUS] = CONTROL
            return k
        t1 = tick_from(t, where_address)
        if t1 != t1:
            return k + 1 if where[STATUS] > 0 else k
        t = t1
    return n


@functools.cache
def typed_ticks_from() -> Any:
    """:func:`ticks_from`'s compiled code, called without numba's per-call typing: ``SimRobot.run_ticks``'s path
    for a controller with a compiled tick."""
    return entry(ticks_from, types.float64, types.int64, types.int64, types.int64, types.int64)


def sense_plain(d: mujoco.MjData, where: IntArray, buf: FloatArray) -> int:
    """:func:`sense` in numpy."""
    k = min(int(buf[NOISE_ROW]), NOISE_ROWS - 1)
    r = buf[RANGE : RANGE + 6]
    noise = buf[where[NOISE] : where[NOISE] + 6 * NOISE_ROWS].reshape(NOISE_ROWS, 6)
    buf[W : W + 6] = np.clip(noise[k] - d.sensordata[:6], -r, r)
    buf[NOISE_ROW] = k + 1
    return REFILL_NOISE if k + 1 >= NOISE_ROWS else 0


def advance_plain(m: mujoco.MjModel, d: mujoco.MjData, where: IntArray, buf: FloatArray) -> int:
    """:func:`advance` through MuJoCo's Python bindings and numpy, without the sensing stage (the robot applies
    its numpy reference, ``SimRobot._measure``, after it)."""
    buf[LAST : LAST + RANGE] = buf[:RANGE]
    dq, dv, tq, tv, n = (int(x) for x in where[DRIVE_Q : SUBSTEPS + 1])
    j = min(int(buf[PLATE_ROW]), PLATE_TICKS - 1)
    plate = buf[where[PLATE] : where[NOISE]].reshape(PLATE_TICKS, n, 4)
    for i in range(n):
        if dq >= 0:
            d.qpos[dq], d.qvel[dv] = plate[j, i, 0], plate[j, i, 1]
        if tq >= 0:
            d.qpos[tq], d.qvel[tv] = plate[j, i, 2], plate[j, i, 3]
        mujoco.mj_step(m, d)
    buf[PLATE_ROW] = j + 1
    buf[T] = buf[CLOCK]
    buf[Q : Q + 6] = d.qpos[:6]
    buf[QD : QD + 6] = d.qvel[:6]
    refill = sense_plain(d, where, buf)
    buf[FC] = d.sensordata[6]
    buf[PY] = d.qpos[dq] if dq >= 0 else 0.0
    return refill | (REFILL_PLATE if j + 1 >= PLATE_TICKS else 0)


def write_torque_plain(tau: FloatArray, d: mujoco.MjData, buf: FloatArray, saturated: IntArray) -> bool:
    """:func:`write_torque` in numpy."""
    if not np.isfinite(tau).all():
        return False
    saturated += np.abs(tau) > buf[TAU_MAX : TAU_MAX + 6]
    d.ctrl[:6] = tau
    buf[CMD : CMD + 6] = tau
    return True
