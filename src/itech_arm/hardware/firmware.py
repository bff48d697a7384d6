"""The Keler drive's firmware, emulated: register file, CiA 402 state machine and the cascaded control loops.

No I/O here: :class:`KelerFirmware` is one drive (registers in, joint torque out) and :class:`DriveLine` six of
them on one plant, advanced in fixed steps of the drives' loop period up to the time of each bus access.
:mod:`itech_arm.hardware.emulator` puts them behind a Modbus RTU server.

Loops (SI units at the motor inside, register units outside):

* position (modes 8 and 1): ``w_ref = Kp e + Ki int(e) + w_ff``, e the position error in motor radians;
* speed (modes 8, 9 and 1): ``i_ref = Kv (w_ref - w) + Ki_v int(w_ref - w) + i_ff``.

Both integrators are clamped (the position integral to what the speed limit allows, the speed integral to the
current limit) and stop integrating while their loop's output is saturated in the error's direction
(conditional integration): a drive held off its reference (the pen pushed by a plate) does not wind up and throw
the arm when the obstacle gives way. Both modes fault on following error: the position modes when |demand -
actual| exceeds ``following_error_window``, the speed mode when the position the speed reference implies
(its integral) and the actual position differ by as much.
* current (mode 10): ``i_ref = target_current``; open-loop speed (mode -1): motor voltage
  ``V = k_e w_ref`` (clipped to the supply), current ``(V - k_e w) / R``.

The encoder is counted in whole counts and the speed every loop uses is the drive's estimate from them: the
windowed difference of :class:`~itech_arm.kinematics.encoders.VelocityEstimator` (4 ms), the same estimator the
simulator reports, so a controller sees the same quantisation and lag on either backend.

The current loop itself is taken as ideal (the motor current equals its reference within a step); its gains are
stored and saved like the others but do not shape the emulated response. Every current is clipped to
``current_limit`` (statusword bit 11 reports it). Quick stop and fault reaction brake through the speed loop to
zero speed; quick stop then holds (CiA 402 quick-stop option 6), a fault then switches the motor off. Drives
fitted with a **holding brake** (``holding_torque`` > 0: the gravity-loaded joints, see
:func:`~itech_arm.hardware.plant.holding_torques`) engage it whenever the motor is not powered (switched off,
fault, after a fault reaction or a shutdown), so the arm holds where it stopped instead of falling.

>>> from itech_arm.model import load_description
>>> d = load_description()
>>> fw = KelerFirmware(1, d.joints[0], d.driver)
>>> fw.read_raw("device_type") == DEVICE_TYPE, fw.state.name
(True, 'SWITCH_ON_DISABLED')
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from itech_arm.hardware import drive_loops as dl
from itech_arm.hardware.plant import Plant, holding_torques
from itech_arm.hardware.registers import (
    BY_ADDRESS,
    DEVICE_TYPE,
    ERROR_CODES,
    FIRMWARE_VERSION,
    LOAD_SIGNATURE,
    REGISTERS,
    SAVE_SIGNATURE,
    Controlword,
    FaultBits,
    OpMode,
    Register,
    State,
    Statusword,
    decode,
    encode,
    factory_raw,
)
from itech_arm.kinematics.encoders import VelocityEstimator
from itech_arm.model.description import ArmDescription, Driver, Joint

# Modbus exception codes the firmware answers with
ILLEGAL_ADDRESS = 2
ILLEGAL_VALUE = 3

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm
FAULT_REACTION_TIME = 0.1  # s of braking before the motor is switched off
DEFAULT_RESISTANCE = 0.5  # ohm, winding resistance of the open-loop speed model [ASSUMED]
TARGET_WINDOW = 200  # counts: "target reached" in the position modes
PERSISTENT = tuple(r.name for r in BY_ADDRESS.values() if r.persistent)
_RPM_RAW = RPM * REGISTERS["velocity_actual"].scale  # rad/s per raw velocity unit
_AMP_RAW = REGISTERS["current_actual"].scale  # A per raw current unit (current_limit uses the same)
_COMMAND_ADDRESSES = range(REGISTERS["controlword"].address, REGISTERS["target_current"].address + 1)


_STATES = (
    State.NOT_READY_TO_SWITCH_ON,
    State.SWITCH_ON_DISABLED,
    State.READY_TO_SWITCH_ON,
    State.SWITCHED_ON,
    State.OPERATION_ENABLED,
    State.QUICK_STOP_ACTIVE,
    State.FAULT_REACTION_ACTIVE,
    State.FAULT,
)  # in the numbering of drive_loops (ST_*)
_STATE_NUMBER = {st: float(k) for k, st in enumerate(_STATES)}
if _STATE_NUMBER[State.OPERATION_ENABLED] != dl.ST_ENABLED or _STATE_NUMBER[State.FAULT] != dl.ST_FAULT:
    raise ImportError("itech_arm.hardware.firmware: the state numbering no longer matches drive_loops")
_STATUS_BITS = tuple(Statusword.BITS[st] for st in _STATES)
_ERROR_TABLE = np.array([ERROR_CODES.get(FaultBits(1 << b), 0xFF00) for b in range(9)], dtype=np.int64)


@functools.lru_cache(maxsize=512)
def _read_plan(address: int, count: int) -> tuple[Register, ...] | None:
    """The registers ``count`` words from ``address`` cover, whole (None: a gap in the map, or the end inside a
    32-bit register)."""
    out: list[Register] = []
    a, end = address, address + count
    while a < end:
        r = BY_ADDRESS.get(a)
        if r is None:
            return None
        out.append(r)
        a += r.words
    return tuple(out) if a == end else None


@functools.lru_cache(maxsize=512)
def _write_plan(address: int, count: int) -> tuple[Register, ...] | None:
    """The writable registers ``count`` words from ``address`` cover, whole (None: the write is refused with
    exception 02)."""
    out: list[Register] = []
    a, k = address, 0
    while k < count:
        r = BY_ADDRESS.get(a)
        if r is None or not r.writable or k + r.words > count:
            return None
        out.append(r)
        a += r.words
        k += r.words
    return tuple(out)


class _Float:
    """A float field of the drive's row (:mod:`~itech_arm.hardware.drive_loops`), read and written as an
    attribute."""

    def __init__(self, index: int) -> None:
        self.index = index

    def __get__(self, obj: KelerFirmware, owner: type | None = None) -> float:
        return float(obj._s[self.index])

    def __set__(self, obj: KelerFirmware, value: float) -> None:
        obj._s[self.index] = value


class KelerFirmware:
    """One drive. ``write_words``/``read_words`` are its Modbus face; :meth:`control` is one loop period.

    Args:
        node_id: its Modbus address.
        joint, driver: what it is fitted to (physical encoder, gear, torque constant; factory values).
        flash: saved persistent registers (raw) to boot with, e.g. from the previous run's flash file.
        on_save: called with the persistent registers (raw) when the master saves them to flash.
        resistance: winding resistance (ohm) of the open-loop speed model.
        holding_torque: the holding brake's torque at the joint (Nm); 0: no brake.
        period: the loop period (s): how often :meth:`sense` samples the encoder for the velocity estimate.
        row: where its per-period state lives (a float64 row of :data:`~itech_arm.hardware.drive_loops.NF` and
            a float64 ring of the velocity estimate's counts, as :class:`DriveLine` hands out to run its drives'
            loops compiled); default: arrays of its own.

    The per-period state (``state``, ``mode``, ``faults``, ``injected``, ``limit_active``, the loops' internals)
    is held in that row, read and written as attributes.
    """

    # the per-period state, in the row (drive_loops' layout)
    _t = _Float(dl.T)
    _t_ref = _Float(dl.T_REF)  # time of the last write to the command block (s)
    _t_fault = _Float(dl.T_FAULT)
    _pos_counts = _Float(dl.POS)  # position_actual as a float (raw count + home offset)
    _w = _Float(dl.W)  # motor speed (rad/s), as the drive estimates it from the counts
    _i = _Float(dl.I)  # motor current (A)
    _p_dem = _Float(dl.P_DEM)  # position demand (counts)
    _int_p = _Float(dl.INT_P)
    _int_v = _Float(dl.INT_V)

    def __init__(
        self,
        node_id: int,
        joint: Joint,
        driver: Driver,
        *,
        flash: dict[str, int] | None = None,
        on_save: Callable[[int, dict[str, int]], None] | None = None,
        resistance: float = DEFAULT_RESISTANCE,
        holding_torque: float = 0.0,
        period: float = 1e-3,
        row: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    ) -> None:
        self.node_id = node_id
        self.holding_torque = holding_torque
        self.joint = joint
        self.max_current = driver.max_current
        self.supply = driver.supply_voltage
        self.resistance = resistance
        self.on_save = on_save
        a = joint.actuator
        # the physical motor (what the emulator moves), independent of what the registers claim
        self._phys_counts_per_rad = a.encoder_counts / (2.0 * math.pi)
        self._phys_ratio = a.ratio
        self._phys_kt = a.torque_constant
        self.factory = factory_raw(joint, driver)
        self.raw: dict[str, int] = dict.fromkeys(REGISTERS, 0)
        self.raw.update(self.factory)
        if flash:
            for k, v in flash.items():
                if k in PERSISTENT:
                    self.raw[k] = int(v)
        self.raw["device_type"] = DEVICE_TYPE
        self.raw["firmware_version"] = FIRMWARE_VERSION[0] * 256 + FIRMWARE_VERSION[1]
        self.raw["node_id"] = node_id
        self.raw["bus_voltage"] = round(self.supply / REGISTERS["bus_voltage"].scale)
        self._speed = VelocityEstimator(1.0, period)  # counts per second from the encoder's counts
        if row is None:
            row = (np.zeros(dl.NF), np.zeros(self._speed.periods + 1))
        self._s, self._ring = row
        if self._s.shape != (dl.NF,) or self._ring.shape != (self._speed.periods + 1,):
            raise ValueError(f"a drive's row holds {dl.NF} floats and a ring of {self._speed.periods + 1}")
        self._s[:] = 0.0
        s = self._s
        s[dl.PHYS_K] = self._phys_ratio * self._phys_counts_per_rad
        s[dl.PHYS_KT], s[dl.PHYS_RATIO] = self._phys_kt, self._phys_ratio
        s[dl.SUPPLY], s[dl.RES], s[dl.HOLD] = self.supply, self.resistance, self.holding_torque
        s[dl.EST_SCALE] = 1.0 / (1.0 * self._speed.window)
        s[dl.EST_N], s[dl.EST_WINDOW] = self._speed.periods, self._speed.window
        self.state = State.SWITCH_ON_DISABLED
        self.mode = OpMode.NONE
        self.faults = FaultBits(0)
        self.injected = FaultBits(0)  # fault causes held active by the emulator's fault switches
        self.limit_active = False
        self._cw_prev = 0
        self._speed_started = False
        self._cubic = None  # t0, p0, p1, duration
        self._error_code = self.raw["error_code"]
        self._sync()

    # --- the row -----------------------------------------------------------------------------------------
    @property
    def state(self) -> State:
        """The CiA 402 state."""
        return _STATES[int(self._s[dl.STATE])]

    @state.setter
    def state(self, value: State) -> None:
        self._s[dl.STATE] = _STATE_NUMBER[value]

    @property
    def mode(self) -> OpMode:
        """The active mode of operation."""
        return OpMode(int(self._s[dl.MODE]))

    @mode.setter
    def mode(self, value: OpMode) -> None:
        self._s[dl.MODE] = int(value)

    @property
    def faults(self) -> FaultBits:
        """The latched faults."""
        return FaultBits(int(self._s[dl.FAULTS]))

    @faults.setter
    def faults(self, value: FaultBits) -> None:
        self._s[dl.FAULTS] = int(value)

    @property
    def injected(self) -> FaultBits:
        """Fault causes held active by the emulator's fault switches."""
        return FaultBits(int(self._s[dl.INJECTED]))

    @injected.setter
    def injected(self, value: FaultBits) -> None:
        self._s[dl.INJECTED] = int(value)

    @property
    def limit_active(self) -> bool:
        """A limit (current, speed, position) clipped a reference in the last loop period."""
        return bool(self._s[dl.LIMIT])

    @limit_active.setter
    def limit_active(self, value: bool) -> None:
        self._s[dl.LIMIT] = 1.0 if value else 0.0

    @property
    def _speed_started(self) -> bool:
        return bool(self._s[dl.STARTED])

    @_speed_started.setter
    def _speed_started(self, value: bool) -> None:
        self._s[dl.STARTED] = 1.0 if value else 0.0

    @property
    def _error_code(self) -> int:
        return int(self._s[dl.ERR])

    @_error_code.setter
    def _error_code(self, value: int) -> None:
        self._s[dl.ERR] = value

    @property
    def _cubic(self) -> tuple[float, float, float, float] | None:
        """The cubic move in progress: start time (s), start and end (counts), duration (s); None: none."""
        s = self._s
        if not s[dl.CUB_ON]:
            return None
        return float(s[dl.CUB_T0]), float(s[dl.CUB_P0]), float(s[dl.CUB_P1]), float(s[dl.CUB_DUR])

    @_cubic.setter
    def _cubic(self, value: tuple[float, float, float, float] | None) -> None:
        s = self._s
        if value is None:
            s[dl.CUB_ON] = 0.0
        else:
            s[dl.CUB_ON] = 1.0
            s[dl.CUB_T0 : dl.CUB_DUR + 1] = value

    def _sync(self) -> None:
        """Copy the registers the loops read into the row (after every write), in the units the loops use:
        the very products :meth:`control` forms."""
        raw, s = self.raw, self._s
        s[dl.WD_S] = raw["watchdog_timeout"] / 1000.0
        s[dl.FE_WIN] = raw["following_error_window"]
        s[dl.PL_MIN], s[dl.PL_MAX] = raw["position_limit_min"], raw["position_limit_max"]
        s[dl.I_LIM] = raw["current_limit"] * _AMP_RAW
        s[dl.I_LIM_V] = raw["current_limit"] * REGISTERS["current_limit"].scale
        s[dl.W_FF] = raw["target_velocity"] * REGISTERS["target_velocity"].scale * RPM
        s[dl.I_FF] = raw["target_current"] * REGISTERS["target_current"].scale
        s[dl.KE] = raw["torque_constant"] * REGISTERS["torque_constant"].scale
        s[dl.TPOS] = raw["target_position"]
        s[dl.W_MAX] = raw["velocity_limit"] * RPM
        s[dl.KP] = raw["position_kp"] * REGISTERS["position_kp"].scale
        s[dl.KI] = raw["position_ki"] * REGISTERS["position_ki"].scale
        s[dl.KV] = raw["velocity_kp"] * REGISTERS["velocity_kp"].scale
        s[dl.KIV] = raw["velocity_ki"] * REGISTERS["velocity_ki"].scale
        s[dl.CPMR] = self._counts_per_motor_rad()
        s[dl.HOME] = raw["home_offset"]

    # --- registers ---------------------------------------------------------------------------------------
    def read_raw(self, name: str) -> int:
        self._publish()
        return self.raw[name]

    def check_read(self, address: int, count: int) -> int:
        """0 if ``count`` registers from ``address`` can be read, else the Modbus exception code (2: a gap in
        the map, or the end inside a 32-bit register)."""
        return 0 if _read_plan(address, count) is not None else ILLEGAL_ADDRESS

    def read_words(self, address: int, count: int) -> list[int]:
        """Words of ``count`` registers from ``address`` (the measured ones as of the last :meth:`sense`).
        Raises ValueError for an address outside the map (the server answers exception 02)."""
        plan = _read_plan(address, count)
        if plan is None:
            raise ValueError(f"no register run of {count} at {address:#06x}")
        self._publish()
        raw = self.raw
        out: list[int] = []
        for r in plan:
            out.extend([0] * r.words if r.access == "W" else encode(r, raw[r.name]))
        return out

    def _parse_write(self, address: int, words: Sequence[int]) -> tuple[int, dict[str, int]]:
        plan = _write_plan(address, len(words))
        if plan is None:
            return ILLEGAL_ADDRESS, {}
        values: dict[str, int] = {}
        k = 0
        for r in plan:
            values[r.name] = decode(r, words[k : k + r.words])
            k += r.words
        for name, v in values.items():
            if not self._valid(name, v):
                return ILLEGAL_VALUE, {}
        return 0, values

    def check_write(self, address: int, words: Sequence[int]) -> int:
        """0 if the write would be accepted, else its Modbus exception code; changes nothing."""
        return self._parse_write(address, words)[0]

    def write_words(self, address: int, words: Sequence[int], t: float) -> int:
        """Apply a write; returns 0, or the Modbus exception code (nothing is written then)."""
        code, values = self._parse_write(address, words)
        if code:
            return code
        if address < _COMMAND_ADDRESSES.stop and address + len(words) > _COMMAND_ADDRESSES.start:
            self._t_ref = t
        cw = values.pop("controlword", None)
        if cw is not None:
            self.raw["controlword"] = cw
            self._on_controlword(cw, t)
        for name, v in values.items():
            self._on_write(name, v, t)
        self._sync()
        self._status()
        return 0

    def _valid(self, name: str, v: int) -> bool:
        if name == "current_limit":
            return 0 <= v <= round(self.max_current / REGISTERS["current_limit"].scale)
        if name == "modes_of_operation":
            return v in {m.value for m in OpMode}
        if name in ("encoder_counts", "gear_ratio", "torque_constant"):
            return v > 0
        if name == "store_parameters":
            return v == SAVE_SIGNATURE
        if name == "restore_defaults":
            return v == LOAD_SIGNATURE
        return True

    def _on_write(self, name: str, v: int, t: float) -> None:
        if name == "store_parameters":
            if self.on_save is not None:
                self.on_save(self.node_id, {k: self.raw[k] for k in PERSISTENT})
            return
        if name == "restore_defaults":
            for k in PERSISTENT:
                self._on_write(k, self.factory[k], t)
            return
        if name == "home_offset":
            shift = v - self.raw["home_offset"]
            self._pos_counts += shift
            self._p_dem += shift
        self.raw[name] = v
        if name == "modes_of_operation":
            self._set_mode(OpMode(v))
        elif name == "target_position" and self.mode == OpMode.CUBIC_MOVE:
            pass  # taken on the next new-set-point edge

    def _set_mode(self, mode: OpMode) -> None:
        if mode != self.mode:
            self.mode = mode
            self._p_dem = self._pos_counts
            self._int_p = 0.0
            self._int_v = 0.0
            self._cubic = None
        self.raw["modes_of_operation_display"] = int(mode)

    # --- CiA 402 state machine ---------------------------------------------------------------------------
    def _on_controlword(self, cw: int, t: float) -> None:
        prev, self._cw_prev = self._cw_prev, cw
        s = self.state
        if s == State.FAULT:
            if cw & Controlword.FAULT_RESET and not prev & Controlword.FAULT_RESET:
                active = self.injected
                if not active:
                    self.faults = FaultBits(0)
                    self._error_code = 0
                    self.state = State.SWITCH_ON_DISABLED
            return
        if s == State.FAULT_REACTION_ACTIVE:
            return
        new = _TRANSITIONS.get((s, _command(cw)))
        if new is not None:
            self._to(new)
        if (
            self.state == State.OPERATION_ENABLED
            and self.mode == OpMode.CUBIC_MOVE
            and cw & Controlword.NEW_SETPOINT
            and not prev & Controlword.NEW_SETPOINT
        ):
            self._start_cubic(t)

    def _to(self, state: State) -> None:
        if state == self.state:
            return
        if state == State.OPERATION_ENABLED:
            # enabling holds the present position until the master writes a reference
            self._p_dem = self._pos_counts
            self.raw["target_position"] = self._clamp_target(round(self._pos_counts))[0]
            self._int_p = 0.0
            self._int_v = 0.0
            self._cubic = None
        self.state = state

    def fault(self, bits: FaultBits, t: float) -> None:
        """Enter fault reaction for ``bits`` (latched until a fault reset finds the cause gone)."""
        if not bits:
            return
        first = not self.faults
        self.faults |= bits
        if first:
            b = int(bits)
            lowest = FaultBits(b & -b)
            self._error_code = ERROR_CODES.get(lowest, 0xFF00)
        if self.state not in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            self.state = State.FAULT_REACTION_ACTIVE
            self._t_fault = t
            self._int_v = 0.0

    def _start_cubic(self, t: float) -> None:
        p1 = float(self._clamp_target(self.raw["target_position"])[0])
        p0 = self._p_dem
        dur = self.raw["profile_time"] / 1000.0
        w_max = self.raw["velocity_limit"] * RPM
        dist = abs(p1 - p0) / self._counts_per_motor_rad()
        if w_max > 0:
            dur = max(dur, 1.5 * dist / w_max)  # the cubic's peak speed is 1.5 x the mean speed
        self._cubic = (t, p0, p1, max(dur, 1e-3))

    def _clamp_target(self, p: int) -> tuple[int, bool]:
        lo, hi = self.raw["position_limit_min"], self.raw["position_limit_max"]
        if lo < hi and not lo <= p <= hi:
            return (lo if p < lo else hi), True
        return p, False

    def _counts_per_motor_rad(self) -> float:
        return max(self.raw["encoder_counts"], 1) / (2.0 * math.pi)

    # --- one loop period ---------------------------------------------------------------------------------
    def restart_speed_estimate(self) -> None:
        """Start the velocity estimate afresh at the next :meth:`sense` (the encoder was re-homed)."""
        self._speed_started = False

    def sense(self, q: float, qd: float, t: float) -> None:
        """Count the encoder at time ``t`` (the physical joint at angle ``q`` rad; its rate ``qd`` rad/s only
        starts the velocity estimate on the first call) and estimate the speed from the counts."""
        self._t = t
        k = self._phys_ratio * self._phys_counts_per_rad
        counts = float(round(q * k))
        if not self._speed_started:
            self._speed.reset(counts, qd * k * self._speed.window / self._speed.periods)
            self._speed_started = True
            counts_per_s = float(self._speed.value)
        else:
            counts_per_s = float(self._speed.update(counts))
        self._pos_counts = counts + self.raw["home_offset"]
        self._w = counts_per_s / self._counts_per_motor_rad()

    def _publish(self) -> None:
        """Bring the measured registers up to date (done when they are read, not every loop period)."""
        raw = self.raw
        raw["position_actual"] = _clip32(round(self._pos_counts))
        raw["velocity_actual"] = _clip32(round(self._w / _RPM_RAW))
        raw["time_ms"] = int(self._t * 1000.0) & 0xFFFF
        raw["current_actual"] = max(-32768, min(32767, round(self._i / _AMP_RAW)))
        raw["following_error"] = _clip32(round(self._p_dem - self._pos_counts))
        raw["error_code"] = self._error_code
        self._status()

    def control(self, t: float, dt: float) -> float:
        """One loop period from the last :meth:`sense`: the joint torque (Nm) the motor applies."""
        self._supervise(t)
        self.limit_active = False
        i_ref = self._current_reference(dt)
        lim = self.raw["current_limit"] * _AMP_RAW
        if i_ref > lim:
            self.limit_active, i_ref = True, lim
        elif i_ref < -lim:
            self.limit_active, i_ref = True, -lim
        self._i = i_ref
        return i_ref * self._phys_kt * self._phys_ratio

    @property
    def powered(self) -> bool:
        """The motor is under current control (enabled, quick stop, fault reaction)."""
        return self.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE)

    @property
    def brake_torque(self) -> float:
        """The holding brake's torque now (Nm at the joint): engaged whenever the motor is not powered."""
        return 0.0 if self.powered else self.holding_torque

    def _supervise(self, t: float) -> None:
        if self.injected and not self.faults & self.injected:
            self.fault(self.injected, t)
        s = self.state
        if s == State.OPERATION_ENABLED:
            wd = self.raw["watchdog_timeout"] / 1000.0
            win = self.raw["following_error_window"]
            if wd > 0 and t - self._t_ref > wd:
                self.fault(FaultBits.WATCHDOG, t)
            elif (
                self.mode in (OpMode.CYCLIC_POSITION, OpMode.CUBIC_MOVE, OpMode.CYCLIC_VELOCITY)
                and win
                and abs(self._p_dem - self._pos_counts) > win
            ):
                self.fault(FaultBits.FOLLOWING_ERROR, t)
            if self.state == State.OPERATION_ENABLED and self.mode not in (
                OpMode.NONE,
                OpMode.CYCLIC_POSITION,
                OpMode.CUBIC_MOVE,
            ):
                lo, hi = self.raw["position_limit_min"], self.raw["position_limit_max"]
                if lo < hi and not lo <= self._pos_counts <= hi:
                    self.fault(FaultBits.POSITION_LIMIT, t)
        if self.state == State.FAULT_REACTION_ACTIVE and (
            t - self._t_fault >= FAULT_REACTION_TIME or abs(self._w) < 0.05
        ):
            self.state = State.FAULT

    def _current_reference(self, dt: float) -> float:
        s = self.state
        if s in (State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE):
            return self._speed_loop(0.0, 0.0, dt)
        if s != State.OPERATION_ENABLED:
            self._int_v = 0.0
            return 0.0
        m = self.mode
        w_ff = self.raw["target_velocity"] * REGISTERS["target_velocity"].scale * RPM
        i_ff = self.raw["target_current"] * REGISTERS["target_current"].scale
        if m == OpMode.CYCLIC_CURRENT:
            return i_ff
        if m == OpMode.OPEN_LOOP_VELOCITY:
            ke = self.raw["torque_constant"] * REGISTERS["torque_constant"].scale
            v = max(-self.supply, min(self.supply, ke * self._limit_speed(w_ff)))
            return (v - self._phys_kt * self._w) / self.resistance
        if m == OpMode.CYCLIC_VELOCITY:
            w_ref = self._limit_speed(w_ff)
            self._p_dem += w_ref * dt * self._counts_per_motor_rad()  # where the reference says it should be
            return self._speed_loop(w_ref, i_ff, dt)
        if m == OpMode.CYCLIC_POSITION:
            target, clipped = self._clamp_target(self.raw["target_position"])
            self.limit_active |= clipped
            self._p_dem = float(target)
            return self._position_loop(w_ff, i_ff, dt)
        if m == OpMode.CUBIC_MOVE:
            w_c = 0.0
            if self._cubic is not None:
                t0, p0, p1, dur = self._cubic
                tau = min(max((self._t - t0) / dur, 0.0), 1.0)
                self._p_dem = p0 + (p1 - p0) * (3 * tau * tau - 2 * tau**3)  # Eq. 26, rest to rest
                w_c = (p1 - p0) * 6 * tau * (1 - tau) / dur / self._counts_per_motor_rad()
                if tau >= 1.0:
                    self._cubic = None
            return self._position_loop(w_c, 0.0, dt)
        return 0.0

    def _position_loop(self, w_ff: float, i_ff: float, dt: float) -> float:
        e = (self._p_dem - self._pos_counts) / self._counts_per_motor_rad()
        kp = self.raw["position_kp"] * REGISTERS["position_kp"].scale
        ki = self.raw["position_ki"] * REGISTERS["position_ki"].scale
        w_max = self.raw["velocity_limit"] * RPM
        w_un = kp * e + ki * self._int_p + w_ff
        if ki > 0 and not (abs(w_un) >= w_max and w_un * e > 0):  # conditional integration
            self._int_p += e * dt
            lim = w_max / ki  # the integral alone never asks for more than the speed limit
            self._int_p = max(-lim, min(lim, self._int_p))
        return self._speed_loop(self._limit_speed(kp * e + ki * self._int_p + w_ff), i_ff, dt)

    def _limit_speed(self, w: float) -> float:
        w_max = self.raw["velocity_limit"] * RPM
        if abs(w) > w_max:
            self.limit_active = True
            return math.copysign(w_max, w)
        return w

    def _speed_loop(self, w_ref: float, i_ff: float, dt: float) -> float:
        kv = self.raw["velocity_kp"] * REGISTERS["velocity_kp"].scale
        ki = self.raw["velocity_ki"] * REGISTERS["velocity_ki"].scale
        lim = self.raw["current_limit"] * REGISTERS["current_limit"].scale
        e = w_ref - self._w
        i_un = kv * e + self._int_v + i_ff
        if not (abs(i_un) >= lim and i_un * e > 0):  # conditional integration: no wind-up at the current limit
            self._int_v += ki * e * dt
        self._int_v = max(-lim, min(lim, self._int_v))  # the integral alone never exceeds the limit
        return kv * e + self._int_v + i_ff

    def _status(self) -> None:
        # (from the row's numbers: this runs at every register read and write)
        s = self._s
        st = int(s[dl.STATE])
        sw = _STATUS_BITS[st] | Statusword.REMOTE
        if st not in (dl.ST_DISABLED, dl.ST_NOT_READY):
            sw |= Statusword.VOLTAGE_ENABLED
        if s[dl.LIMIT]:
            sw |= Statusword.INTERNAL_LIMIT
        if st == dl.ST_ENABLED:
            mode, cubic = int(s[dl.MODE]), bool(s[dl.CUB_ON])
            if mode in (dl.M_POSITION, dl.M_VELOCITY, dl.M_CURRENT):
                sw |= Statusword.SETPOINT_ACK  # "drive follows the command value"
            if mode == dl.M_CUBIC and cubic:
                sw |= Statusword.SETPOINT_ACK
            if mode in (dl.M_POSITION, dl.M_CUBIC):
                target = self._clamp_target(self.raw["target_position"])[0]
                if not cubic and abs(target - float(s[dl.POS])) <= TARGET_WINDOW:
                    sw |= Statusword.TARGET_REACHED
        faults = int(s[dl.FAULTS])
        if faults & FaultBits.FOLLOWING_ERROR:
            sw |= Statusword.FOLLOWING_ERROR
        self.raw["statusword"] = sw
        self.raw["fault_bits"] = faults


def _command(cw: int) -> str:
    """The CiA 402 command a controlword carries (fault reset is handled on its own)."""
    if not cw & Controlword.ENABLE_VOLTAGE:
        return "disable voltage"
    if not cw & Controlword.QUICK_STOP:
        return "quick stop"
    if cw & 0x87 == Controlword.SHUTDOWN:
        return "shutdown"
    if cw & 0x8F == Controlword.SWITCH_ON_CMD:
        return "switch on"
    if cw & 0x8F == Controlword.ENABLE_OPERATION_CMD:
        return "enable operation"
    return "none"


_S = State
# (state, command) -> next state: the CiA 402 transitions 2-12 and 16 (quick-stop option 6: stay in quick stop)
_TRANSITIONS: dict[tuple[State, str], State] = {
    (_S.SWITCH_ON_DISABLED, "shutdown"): _S.READY_TO_SWITCH_ON,  # 2
    (_S.READY_TO_SWITCH_ON, "switch on"): _S.SWITCHED_ON,  # 3
    (_S.READY_TO_SWITCH_ON, "enable operation"): _S.OPERATION_ENABLED,  # 3 + 4
    (_S.SWITCHED_ON, "enable operation"): _S.OPERATION_ENABLED,  # 4
    (_S.OPERATION_ENABLED, "switch on"): _S.SWITCHED_ON,  # 5 (disable operation)
    (_S.SWITCHED_ON, "shutdown"): _S.READY_TO_SWITCH_ON,  # 6
    (_S.READY_TO_SWITCH_ON, "disable voltage"): _S.SWITCH_ON_DISABLED,  # 7
    (_S.READY_TO_SWITCH_ON, "quick stop"): _S.SWITCH_ON_DISABLED,  # 7
    (_S.OPERATION_ENABLED, "shutdown"): _S.READY_TO_SWITCH_ON,  # 8
    (_S.OPERATION_ENABLED, "disable voltage"): _S.SWITCH_ON_DISABLED,  # 9
    (_S.SWITCHED_ON, "disable voltage"): _S.SWITCH_ON_DISABLED,  # 10
    (_S.SWITCHED_ON, "quick stop"): _S.SWITCH_ON_DISABLED,  # 10
    (_S.OPERATION_ENABLED, "quick stop"): _S.QUICK_STOP_ACTIVE,  # 11
    (_S.QUICK_STOP_ACTIVE, "disable voltage"): _S.SWITCH_ON_DISABLED,  # 12
    (_S.QUICK_STOP_ACTIVE, "enable operation"): _S.OPERATION_ENABLED,  # 16
}


def _clip32(v: int) -> int:
    return max(-(1 << 31), min((1 << 31) - 1, v))


class DriveLine:
    """Six drives (ids ``ids``) on one plant, advanced in steps of ``dt`` (s) up to the time asked for.
    ``holding_torque``: each drive's brake (Nm; default :func:`~itech_arm.hardware.plant.holding_torques`).
    ``compiled``: every loop period of the six drives in two compiled calls
    (:mod:`~itech_arm.hardware.drive_loops`: the loops, then the encoders after the plant's step); False: drive
    by drive, :meth:`KelerFirmware.control` and :meth:`KelerFirmware.sense` (the reference; the same numbers).

    Every bus access calls :meth:`advance_to` with the present time first, so the emulated world is as far along
    as the wall clock, whether or not the master keeps talking (the watchdog relies on it).
    """

    def __init__(
        self,
        desc: ArmDescription,
        plant: Plant,
        *,
        ids: Sequence[int] = (1, 2, 3, 4, 5, 6),
        dt: float = 1e-3,
        flash: dict[int, dict[str, int]] | None = None,
        on_save: Callable[[int, dict[str, int]], None] | None = None,
        holding_torque: Sequence[float] | None = None,
        max_catch_up: int | None = None,
        compiled: bool = True,
    ) -> None:
        if len(ids) != 6:
            raise ValueError("a Keler line has one drive per joint: 6 ids")
        self.desc = desc
        self.plant = plant
        self.dt = dt
        self.t = 0.0
        self.max_catch_up = max_catch_up
        self.compiled = compiled
        self.lag = 0.0  # s the emulated world has fallen behind the wall clock (max_catch_up)
        self._generation = getattr(plant, "generation", 0)
        flash = flash or {}
        brakes = holding_torques(desc) if holding_torque is None else np.asarray(holding_torque, dtype=np.float64)
        periods = VelocityEstimator(1.0, dt).periods
        self._rows = np.zeros((6, dl.NF))  # the drives' per-period state (drive_loops' layout)
        self._ring = np.zeros((6, periods + 1))  # their velocity estimates' last counts
        self.drives = [
            KelerFirmware(
                i,
                j,
                desc.driver,
                flash=flash.get(i),
                on_save=on_save,
                holding_torque=float(b),
                period=dt,
                row=(self._rows[k], self._ring[k]),
            )
            for k, (i, j, b) in enumerate(zip(ids, desc.joints, brakes, strict=True))
        ]
        self.by_id = {d.node_id: d for d in self.drives}
        self._tau = np.zeros(6)
        self._brake = np.zeros(6)
        if compiled:  # compile (a fresh clone) or load the loops now, not in the first loop period a master sees
            dl.control_all(self._rows.copy(), 0.0, dt, np.zeros(6), np.zeros(6), _ERROR_TABLE)
        self._sense()

    def _sense(self) -> None:
        g = getattr(self.plant, "generation", 0)
        if g != self._generation:  # the plant was set anew: the encoders re-home, the estimates restart
            self._generation = g
            for d in self.drives:
                d.restart_speed_estimate()
        if self.compiled:
            q, qd = self.plant.q, self.plant.qd
            if type(q) is not np.ndarray or q.dtype != np.float64 or type(qd) is not np.ndarray:
                q, qd = np.asarray(q, dtype=np.float64), np.asarray(qd, dtype=np.float64)
            dl.sense_all(self._rows, self._ring, q, qd, self.t)
            return
        for k, d in enumerate(self.drives):
            d.sense(float(self.plant.q[k]), float(self.plant.qd[k]), self.t)

    def advance_to(self, t: float) -> None:
        """Run whole loop periods until the emulated time reaches ``t`` (s); at most 10 s at once. With
        ``max_catch_up`` at most that many periods per call: a machine too slow for real time then slows the
        emulated world down (its clock, the drives' ``time_ms``, falls behind the wall clock by :attr:`lag`)
        instead of making every bus request wait for a backlog."""
        n = int((t - self.lag - self.t) / self.dt + 1e-6)
        if n <= 0:
            return
        cap = self.max_catch_up
        if cap is not None and n > cap:
            self.lag += (n - cap) * self.dt
            n = cap
        if n > 10_000:  # a stalled process: skip ahead rather than compute a backlog
            self.t = t - 10_000 * self.dt
            n = 10_000
        tau = self._tau
        brake = self._brake
        dt = self.dt
        if self.compiled:
            rows, step, control = self._rows, self.plant.step, dl.control_all
            for _ in range(n):
                self.t += dt
                control(rows, self.t, dt, tau, brake, _ERROR_TABLE)
                step(tau, dt, brake)
                self._sense()
            return
        for _ in range(n):
            self.t += dt
            for k, d in enumerate(self.drives):
                tau[k] = d.control(self.t, dt)
                brake[k] = d.brake_torque
            self.plant.step(tau, dt, brake)
            self._sense()
