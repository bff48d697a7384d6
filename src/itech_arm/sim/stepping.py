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
wrench 13-18, command 19-24, contact force 25, plate displacement 26, bus time 27.
"""

from __future__ import annotations

import glob
import os
from typing import Any

import llvmlite.binding as llvm
import mujoco
import numpy as np
from numba import carray, types
from numba.extending import intrinsic
from numpy.typing import NDArray

from itech_arm.compiled import kernel
from itech_arm.robot import TICK

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

# the robot's float64 buffer: its tick record (robot.TICK) followed by the sensor's range and the torque limits
T, Q, QD, W, CMD, FC, PY, RANGE, TAU_MAX, BUFFER = 0, 1, 7, 13, 19, 25, 26, 28, 34, 40
_LAYOUT = {"t": T, "q": Q, "qd": QD, "wrench": W, "command": CMD, "contact_force": FC, "plate_y": PY}
if any(TICK.fields[name][1] != 8 * i for name, i in _LAYOUT.items()) or TICK.itemsize != RANGE * 8:
    raise ImportError("itech_arm.sim.stepping: its offsets no longer match robot.TICK; update both together")
# what the kernels find where (int64s): MuJoCo's model and data, the addresses and sizes of qpos, qvel,
# sensordata and ctrl, the plate's drive and tilt joints (qpos, qvel addresses; -1 where the scene has none)
MODEL, DATA, QPOS, QVEL, SENSORDATA, CTRL, NQ, NV, NSENSOR, NU, DRIVE_Q, DRIVE_V, TILT_Q, TILT_V, WHERE = range(15)


def where(m: mujoco.MjModel, d: mujoco.MjData, drive: tuple[int, int], tilt: tuple[int, int]) -> IntArray:
    """The addresses the kernels work on (see the ``WHERE`` layout); valid while ``m`` and ``d`` live."""
    w = np.zeros(WHERE, dtype=np.int64)
    w[MODEL], w[DATA] = m._address, d._address
    w[QPOS], w[QVEL], w[SENSORDATA], w[CTRL] = (a.ctypes.data for a in (d.qpos, d.qvel, d.sensordata, d.ctrl))
    w[NQ], w[NV], w[NSENSOR], w[NU] = m.nq, m.nv, m.nsensordata, m.nu
    w[DRIVE_Q], w[DRIVE_V] = drive
    w[TILT_Q], w[TILT_V] = tilt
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


@intrinsic  # type: ignore[untyped-decorator]
def at(typingctx: Any, address: Any) -> Any:
    """A float64 pointer from an address (an int), for ``numba.carray``: MuJoCo's arrays found by address."""
    sig = types.CPointer(types.float64)(types.intp)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], context.get_value_type(types.CPointer(types.float64)))

    return sig, codegen


@kernel
def sense(where: IntArray, noise: FloatArray, k: int, buf: FloatArray) -> None:
    """The wrist sensor's reading into the record: ATI's sign (the tool side's force on the sensor, minus
    MuJoCo's parent-on-child force), plus noise row ``k`` (bias included), clipped at the sensor's range."""
    sensordata = carray(at(where[SENSORDATA]), where[NSENSOR])
    for i in range(6):
        w = noise[k, i] - sensordata[i]
        r = buf[RANGE + i]
        buf[W + i] = -r if w < -r else (r if w > r else w)


@kernel
def advance(where: IntArray, plate: FloatArray, j: int, noise: FloatArray, k: int, buf: FloatArray, t: float) -> None:
    """One control period: ``plate.shape[1]`` physics steps, each after setting the plate's drive and tilt joints
    to ``plate[j, i] = (y, y_dot, tilt, tilt_rate)``; then the tick record at the new time ``t``: encoders (the
    first six joints), the wrist wrench (:func:`sense` with noise row ``k``), the pen tip's contact force and
    the plate's displacement."""
    qpos = carray(at(where[QPOS]), where[NQ])
    qvel = carray(at(where[QVEL]), where[NV])
    dq, dv, tq, tv = where[DRIVE_Q], where[DRIVE_V], where[TILT_Q], where[TILT_V]
    for i in range(plate.shape[1]):
        if dq >= 0:
            qpos[dq] = plate[j, i, 0]
            qvel[dv] = plate[j, i, 1]
        if tq >= 0:
            qpos[tq] = plate[j, i, 2]
            qvel[tv] = plate[j, i, 3]
        mj_step(where[MODEL], where[DATA])
    buf[T] = t
    for i in range(6):
        buf[Q + i] = qpos[i]
        buf[QD + i] = qvel[i]
    sense(where, noise, k, buf)
    buf[FC] = carray(at(where[SENSORDATA]), where[NSENSOR])[6]
    buf[PY] = qpos[dq] if dq >= 0 else 0.0


@kernel
def write_torque(tau: FloatArray, where: IntArray, buf: FloatArray, saturated: IntArray) -> bool:
    """Joint torques (Nm) into MuJoCo's ``ctrl`` (its actuators clamp them at the limits) and the record; every
    joint over its limit counted in ``saturated``. False, and nothing applied, if any value is NaN or infinite."""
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


def sense_plain(d: mujoco.MjData, noise: FloatArray, k: int, buf: FloatArray) -> None:
    """:func:`sense` in numpy."""
    r = buf[RANGE : RANGE + 6]
    buf[W : W + 6] = np.clip(noise[k] - d.sensordata[:6], -r, r)


def advance_plain(
    m: mujoco.MjModel, d: mujoco.MjData, where: IntArray, plate: FloatArray, j: int, noise: FloatArray, k: int,
    buf: FloatArray, t: float,
) -> None:  # fmt: skip
    """:func:`advance` through MuJoCo's Python bindings and numpy."""
    dq, dv, tq, tv = (int(x) for x in where[DRIVE_Q : TILT_V + 1])
    for i in range(plate.shape[1]):
        if dq >= 0:
            d.qpos[dq], d.qvel[dv] = plate[j, i, 0], plate[j, i, 1]
        if tq >= 0:
            d.qpos[tq], d.qvel[tv] = plate[j, i, 2], plate[j, i, 3]
        mujoco.mj_step(m, d)
    buf[T] = t
    buf[Q : Q + 6] = d.qpos[:6]
    buf[QD : QD + 6] = d.qvel[:6]
    sense_plain(d, noise, k, buf)
    buf[FC] = d.sensordata[6]
    buf[PY] = d.qpos[dq] if dq >= 0 else 0.0


def write_torque_plain(tau: FloatArray, d: mujoco.MjData, buf: FloatArray, saturated: IntArray) -> bool:
    """:func:`write_torque` in numpy."""
    if not np.isfinite(tau).all():
        return False
    saturated += np.abs(tau) > buf[TAU_MAX : TAU_MAX + 6]
    d.ctrl[:6] = tau
    buf[CMD : CMD + 6] = tau
    return True
