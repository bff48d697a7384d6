"""One control period of :class:`~itech_arm.sim.robot.SimRobot` in one compiled call.

A simulator tick is: the command into MuJoCo's ``ctrl``; before each physics step the plate's joints set as its
motion prescribes, then ``mj_step``; then the encoders and the wrist sensor sampled (ATI sign, noise, range)
into the robot's tick record (:data:`~itech_arm.robot.TICK`). Through the Python bindings that is a dozen calls
per tick, each dearer than its arithmetic. :func:`advance` does all of it in one kernel that calls MuJoCo's own
``mj_step`` through its C API (the very library the Python bindings wrap, loaded once; model and data passed by
address), and :func:`write_torque` checks and applies a torque command. :func:`advance_plain` and
:func:`write_torque_plain` are the same steps through the Python bindings: the reference the kernels are
tested against (``SimRobot(compiled=False)`` runs on them).

Layout of the tick record as float64s (:data:`~itech_arm.robot.TICK`, checked at import): t 0, q 1-6, qd 7-12,
wrench 13-18, command 19-24, contact force 25, plate displacement 26, bus time 27. The sensor is sampled at
every step (and again at every further read before the next step), like a sensor that streams.
"""

from __future__ import annotations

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

from itech_arm.compiled import kernel
from itech_arm.robot import TICK

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# The robot's one float64 buffer: its tick record (robot.TICK: the tick being read and commanded), the sensor's
# range, the torque limits, the control period, the rows of the blocks drawn ahead in use, the last tick's record
# as it was when stepped (LAST), then the blocks: the plate's joints at every physics step of the next PLATE_TICKS
# ticks (y, y_dot, tilt, tilt_rate), and NOISE_ROWS rows of sensor noise (bias included).
T, Q, QD, W, CMD, FC, PY, RANGE, TAU_MAX, DT, PLATE_ROW, NOISE_ROW = 0, 1, 7, 13, 19, 25, 26, 28, 34, 40, 41, 42
LAST, BLOCKS = 44, 72
PLATE_TICKS, NOISE_ROWS = 1024, 4096
_LAYOUT = {"t": T, "q": Q, "qd": QD, "wrench": W, "command": CMD, "contact_force": FC, "plate_y": PY}
_FIELDS: Any = TICK.fields
if any(_FIELDS[name][1] != 8 * i for name, i in _LAYOUT.items()) or TICK.itemsize != RANGE * 8:
    raise ImportError("itech_arm.sim.stepping: its offsets no longer match robot.TICK; update both together")
# What the kernels find where (int64s): MuJoCo's model and data, the addresses and sizes of qpos, qvel,
# sensordata and ctrl, the plate's drive and tilt joints (qpos, qvel addresses; -1 where the scene has none),
# physics steps per tick, and where in the buffer the two blocks start.
MODEL, DATA, QPOS, QVEL, SENSORDATA, CTRL, NQ, NV, NSENSOR, NU = range(10)
DRIVE_Q, DRIVE_V, TILT_Q, TILT_V, SUBSTEPS, PLATE, NOISE, WHERE = range(10, 18)
# what advance() asks for before the next step
REFILL_PLATE, REFILL_NOISE = 1, 2


def buffer_size(substeps: int) -> int:
    """Floats in a robot's buffer with ``substeps`` physics steps per tick."""
    return BLOCKS + PLATE_TICKS * substeps * 4 + NOISE_ROWS * 6


def where(
    m: mujoco.MjModel, d: mujoco.MjData, drive: tuple[int, int], tilt: tuple[int, int], substeps: int
) -> IntArray:
    """The addresses the kernels work on (the ``WHERE`` layout); valid while ``m`` and ``d`` live."""
    w = np.zeros(WHERE, dtype=np.int64)
    w[MODEL], w[DATA] = m._address, d._address
    w[QPOS], w[QVEL], w[SENSORDATA], w[CTRL] = (a.ctypes.data for a in (d.qpos, d.qvel, d.sensordata, d.ctrl))
    w[NQ], w[NV], w[NSENSOR], w[NU] = m.nq, m.nv, m.nsensordata, m.nu
    w[DRIVE_Q], w[DRIVE_V] = drive
    w[TILT_Q], w[TILT_V] = tilt
    w[SUBSTEPS], w[PLATE], w[NOISE] = substeps, BLOCKS, BLOCKS + PLATE_TICKS * substeps * 4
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
def advance(where: IntArray, buf: FloatArray) -> int:
    """One control period: ``where[SUBSTEPS]`` physics steps, each after setting the plate's drive and tilt
    joints from the plate block's next row; then the tick record one period later: time, encoders (the first six
    joints), the wrist wrench (:func:`sense`), the pen tip's contact force and the plate's displacement. The
    record as it was before (read and commanded) is kept at ``LAST``.
    Returns which blocks ran out (:data:`REFILL_PLATE`, :data:`REFILL_NOISE`): refill them before the next."""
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
    buf[T] = buf[T] + buf[DT]
    for i in range(6):
        buf[Q + i] = qpos[i]
        buf[QD + i] = qvel[i]
    refill = sense(where, buf)
    buf[FC] = carray(at(where[SENSORDATA]), where[NSENSOR])[6]
    buf[PY] = qpos[dq] if dq >= 0 else 0.0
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
def tick(tau: FloatArray, where: IntArray, buf: FloatArray, saturated: IntArray) -> int:
    """:func:`write_torque` then :func:`advance`: one control period of a torque command in one call. Returns -1,
    with nothing applied or stepped, if the command is not six finite values; else what :func:`advance` does."""
    if not write_torque(tau, where, buf, saturated):
        return -1
    return advance(where, buf)


def sense_plain(d: mujoco.MjData, where: IntArray, buf: FloatArray) -> int:
    """:func:`sense` in numpy."""
    k = min(int(buf[NOISE_ROW]), NOISE_ROWS - 1)
    r = buf[RANGE : RANGE + 6]
    noise = buf[where[NOISE] : where[NOISE] + 6 * NOISE_ROWS].reshape(NOISE_ROWS, 6)
    buf[W : W + 6] = np.clip(noise[k] - d.sensordata[:6], -r, r)
    buf[NOISE_ROW] = k + 1
    return REFILL_NOISE if k + 1 >= NOISE_ROWS else 0


def advance_plain(m: mujoco.MjModel, d: mujoco.MjData, where: IntArray, buf: FloatArray) -> int:
    """:func:`advance` through MuJoCo's Python bindings and numpy."""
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
    buf[T] = buf[T] + buf[DT]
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
