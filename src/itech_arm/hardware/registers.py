"""The Keler driver's Modbus register map: the one and only definition.

The paper's Keler drivers (SPEC.md 1.8) speak Modbus over RS485 and expose every gain and reference, but the
paper prints no register map (SPEC.md 9.9-9.11). This module defines one, shaped after the CiA 402 drive profile
that maxon EPOS and most industrial servo drives follow: a controlword / statusword state machine, modes of
operation (cyclic synchronous position, velocity and torque, plus the paper's open-loop speed and the drive-side
cubic move), fault bits with CiA error codes, and a process-data block of references (written every control
cycle) next to a block of measurements (read back in the same FC23 transaction).

Everything else is built from this table: the emulator's register file (:mod:`itech_arm.hardware.emulator`),
the scalings :class:`HardwareRobot` uses (:class:`JointScaling`), ``itech-arm driver registers`` and the table
in ``docs/hardware.md``.

Conventions:

* Holding registers only (function codes 3, 6, 16, 23; 4 reads the same registers). Addresses are the 0-based
  PDU addresses (mbpoll's ``-0``; without it mbpoll counts from 1).
* 32-bit values take two registers, high word first (big-endian word order, mbpoll's ``-B``).
* ``value = raw * scale`` in ``unit``. Positions are motor-encoder counts (quadrature, after ``home_offset``),
  velocities motor rpm, currents amperes: the drive knows its motor, not the arm. :class:`JointScaling` turns
  them into joint radians, rad/s and Nm from the drive's ``encoder_counts``, ``gear_ratio`` and
  ``torque_constant``, whose defaults come from the arm's description file.
* ``guarded`` registers (limits, watchdog, scalings, flash commands: :data:`GUARDED`) are written only through an
  mdport in maintenance mode.
* ``persistent`` registers are saved to flash by writing ``SAVE_SIGNATURE`` to ``store_parameters`` and
  survive a power cycle; ``restore_defaults`` with ``LOAD_SIGNATURE`` brings back the factory values.

>>> REGISTERS["target_position"].address, REGISTERS["target_position"].words
(65, 2)
>>> encode(REGISTERS["target_position"], -2)
[65535, 65534]
>>> decode(REGISTERS["target_position"], [65535, 65534])
-2
>>> Statusword.state_of(0x0627).name
'OPERATION_ENABLED'
"""

from __future__ import annotations

import enum
import functools
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

from itech_arm.model.description import Actuator, ArmDescription, Driver, Joint

RegType = Literal["u16", "i16", "u32", "i32"]
Access = Literal["R", "RW", "W"]

DEVICE_TYPE = 0x4B4C  # "KL": what register 0 of every Keler drive reads
FIRMWARE_VERSION = (1, 3)  # the emulator's firmware version (major, minor)
SAVE_SIGNATURE = 0x65766173  # "save" read as a little-endian 32-bit word, as CiA 301 object 0x1010 uses it
LOAD_SIGNATURE = 0x64616F6C  # "load", CiA 301 object 0x1011
REGISTER_SPACE = 0x60  # addresses 0 .. REGISTER_SPACE-1 hold the map; gaps answer exception 02


@dataclass(frozen=True)
class Register:
    """One entry of the map: a 16- or 32-bit value at ``address`` (0-based). (Its derived properties are
    computed once: the emulated drives encode and decode registers on every frame.)"""

    name: str
    address: int
    type: RegType
    access: Access
    scale: float
    unit: str
    group: str
    description: str
    persistent: bool = False
    guarded: bool = False

    @functools.cached_property
    def words(self) -> int:
        """Registers taken: 1 for 16-bit types, 2 for 32-bit ones."""
        return 2 if self.type in ("u32", "i32") else 1

    @functools.cached_property
    def signed(self) -> bool:
        return self.type[0] == "i"

    @functools.cached_property
    def raw_range(self) -> tuple[int, int]:
        """The smallest and largest raw value the type holds."""
        bits = 16 * self.words
        return (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if self.signed else (0, (1 << bits) - 1)

    @functools.cached_property
    def readable(self) -> bool:
        return "R" in self.access

    @functools.cached_property
    def writable(self) -> bool:
        return "W" in self.access

    def as_dict(self) -> dict[str, Any]:
        """The row ``itech-arm driver registers --json`` prints."""
        return {
            "name": self.name,
            "address": self.address,
            "words": self.words,
            "access": self.access,
            "type": self.type,
            "scale": self.scale,
            "unit": self.unit,
            "group": self.group,
            "persistent": self.persistent,
            "guarded": self.guarded,
            "description": self.description,
        }


def _r(
    name: str,
    address: int,
    type: RegType,
    access: Access,
    scale: float,
    unit: str,
    group: str,
    description: str,
    persistent: bool = False,
) -> Register:
    return Register(name, address, type, access, scale, unit, group, description, persistent, name in GUARDED)


# Registers that bound what the drive will do or change what its numbers mean, and the flash commands. mdport
# refuses writes to them unless it runs in maintenance mode (commissioning): a client that could lower the
# watchdog, raise a limit or rescale the encoder could defeat every safety check above it.
# The configuration block, read back by HardwareRobot at start and every second.
CONFIG_BLOCK = (
    "encoder_counts",
    "gear_ratio",
    "torque_constant",
    "current_limit",
    "velocity_limit",
    "watchdog_timeout",
    "following_error_window",
    "position_limit_min",
    "position_limit_max",
    "home_offset",
    "profile_time",
)
GUARDED = frozenset(CONFIG_BLOCK) - {"profile_time"} | {"store_parameters", "restore_defaults"}


# fmt: off
_MAP: tuple[Register, ...] = (
    # --- identity -------------------------------------------------------------------------------------------
    _r("device_type", 0x00, "u16", "R", 1, "-", "identity", "0x4B4C ('KL') on every Keler drive"),
    _r("firmware_version", 0x01, "u16", "R", 1, "-", "identity", "major * 256 + minor"),
    _r("node_id", 0x02, "u16", "R", 1, "-", "identity", "the drive's own Modbus address (1..247)"),
    # --- configuration (saved to flash) ---------------------------------------------------------------------
    _r("encoder_counts", 0x10, "u16", "RW", 1, "count/rev", "config",
       "encoder counts per motor revolution (quadrature, 4 x lines)", True),
    _r("gear_ratio", 0x11, "u16", "RW", 0.01, "-", "config", "motor turns per joint turn", True),
    _r("torque_constant", 0x12, "u16", "RW", 0.0001, "Nm/A", "config",
       "motor torque constant (also the back-EMF constant in V s/rad); used by the open-loop speed mode", True),
    _r("current_limit", 0x13, "u16", "RW", 0.001, "A", "config",
       "motor current limit; at most the board's maximum (5 A), larger writes answer exception 03", True),
    _r("velocity_limit", 0x14, "u16", "RW", 1, "rpm", "config", "motor speed limit for references", True),
    _r("watchdog_timeout", 0x15, "u16", "RW", 1, "ms", "config",
       "fault (and stop) when operation is enabled and no reference arrives for this long; 0 = off", True),
    _r("following_error_window", 0x16, "u32", "RW", 1, "count", "config",
       "fault when |position demand - actual| exceeds this in the position modes; 0 = off", True),
    _r("position_limit_min", 0x18, "i32", "RW", 1, "count", "config",
       "lowest position target accepted (targets are clamped); leaving it faults in the other modes", True),
    _r("position_limit_max", 0x1A, "i32", "RW", 1, "count", "config", "highest position target accepted", True),
    _r("home_offset", 0x1C, "i32", "RW", 1, "count", "config",
       "added to the raw encoder count to give position_actual (set by homing)", True),
    _r("profile_time", 0x1E, "u16", "RW", 1, "ms", "config",
       "duration of a drive-side cubic move (mode 1, Eq. 26); 0 = as fast as velocity_limit allows", True),
    # --- gains (saved to flash) -----------------------------------------------------------------------------
    _r("position_kp", 0x20, "u16", "RW", 0.01, "1/s", "gains",
       "position loop: motor speed reference per position error (rad/s per rad)", True),
    _r("position_ki", 0x21, "u16", "RW", 0.01, "1/s^2", "gains", "position loop integral gain", True),
    _r("velocity_kp", 0x22, "u16", "RW", 0.0001, "A s/rad", "gains",
       "speed loop: current reference per motor speed error", True),
    _r("velocity_ki", 0x23, "u16", "RW", 0.01, "A/rad", "gains", "speed loop integral gain", True),
    _r("current_kp", 0x24, "u16", "RW", 0.001, "V/A", "gains", "current loop proportional gain", True),
    _r("current_ki", 0x25, "u16", "RW", 1, "V/(A s)", "gains", "current loop integral gain", True),
    # --- CiA 402 mode and flash -----------------------------------------------------------------------------
    _r("modes_of_operation", 0x30, "i16", "RW", 1, "-", "mode",
       "requested mode: 1 cubic move, 8 cyclic position, 9 cyclic speed, 10 cyclic current, -1 open-loop speed"),
    _r("modes_of_operation_display", 0x31, "i16", "R", 1, "-", "mode", "the mode in effect"),
    _r("store_parameters", 0x32, "u32", "W", 1, "-", "flash",
       "write 0x65766173 ('save') to save every persistent register to flash"),
    _r("restore_defaults", 0x34, "u32", "W", 1, "-", "flash",
       "write 0x64616F6C ('load') to restore the factory values (save afterwards to keep them)"),
    # --- process data written every cycle (RxPDO) -----------------------------------------------------------
    _r("controlword", 0x40, "u16", "RW", 1, "-", "command", "CiA 402 controlword (state machine commands)"),
    _r("target_position", 0x41, "i32", "RW", 1, "count", "command",
       "position reference (mode 8) or the cubic move's end point (mode 1)"),
    _r("target_velocity", 0x43, "i32", "RW", 0.01, "rpm", "command",
       "speed reference (modes 9, -1) or speed feedforward (mode 8)"),
    _r("target_current", 0x45, "i16", "RW", 0.001, "A", "command",
       "current reference (mode 10) or current feedforward (modes 8, 9)"),
    # --- process data read every cycle (TxPDO) --------------------------------------------------------------
    _r("statusword", 0x50, "u16", "R", 1, "-", "state", "CiA 402 statusword"),
    _r("position_actual", 0x51, "i32", "R", 1, "count", "state", "measured position, raw count + home_offset"),
    _r("velocity_actual", 0x53, "i32", "R", 0.01, "rpm", "state", "measured motor speed"),
    _r("current_actual", 0x55, "i16", "R", 0.001, "A", "state", "measured motor current (torque-producing)"),
    _r("fault_bits", 0x56, "u16", "R", 1, "-", "state", "latched fault causes (FaultBits); cleared by fault reset"),
    _r("error_code", 0x57, "u16", "R", 1, "-", "state", "CiA 402 error code of the first fault, 0 = none"),
    _r("bus_voltage", 0x58, "u16", "R", 0.01, "V", "state", "measured supply voltage"),
    _r("following_error", 0x59, "i32", "R", 1, "count", "state", "position demand minus position_actual"),
    _r("time_ms", 0x5B, "u16", "R", 1, "ms", "state", "drive clock, wraps at 65536 ms"),
)
# fmt: on

REGISTERS: dict[str, Register] = {r.name: r for r in _MAP}
BY_ADDRESS: dict[int, Register] = {r.address: r for r in _MAP}

# The two process-data blocks: one FC23 transaction writes COMMAND and reads STATE.
COMMAND_BLOCK = ("controlword", "target_position", "target_velocity", "target_current")
STATE_BLOCK = ("statusword", "position_actual", "velocity_actual", "current_actual")
DIAGNOSTIC_BLOCK = ("fault_bits", "error_code", "bus_voltage", "following_error", "time_ms")
IDENTITY_BLOCK = ("device_type", "firmware_version", "node_id")


def _check_map() -> None:
    """Import-time check: no overlaps, blocks contiguous, everything inside the register space."""
    used: dict[int, str] = {}
    for r in _MAP:
        for a in range(r.address, r.address + r.words):
            if a in used:
                raise AssertionError(f"register {r.name} overlaps {used[a]} at {a:#06x}")
            if not 0 <= a < REGISTER_SPACE:
                raise AssertionError(f"register {r.name} outside the register space")
            used[a] = r.name
    for block in (COMMAND_BLOCK, STATE_BLOCK, DIAGNOSTIC_BLOCK, IDENTITY_BLOCK):
        for first, second in itertools.pairwise(block):
            if REGISTERS[first].address + REGISTERS[first].words != REGISTERS[second].address:
                raise AssertionError(f"{first} and {second} are not contiguous")


_check_map()


def span(names: Sequence[str]) -> tuple[int, int]:
    """``(address, count)`` of a contiguous run of registers, for one Modbus request.

    >>> span(STATE_BLOCK)
    (80, 6)
    """
    first, last = REGISTERS[names[0]], REGISTERS[names[-1]]
    return first.address, last.address + last.words - first.address


def encode(reg: Register, raw: int) -> list[int]:
    """A raw integer as the register words (high word first). Raises ValueError outside the type's range."""
    lo, hi = reg.raw_range
    if not isinstance(raw, int) or isinstance(raw, bool):
        raise ValueError(f"{reg.name}: raw value must be an integer, got {raw!r}")
    if not lo <= raw <= hi:
        raise ValueError(f"{reg.name}: raw value {raw} outside {reg.type} range [{lo}, {hi}]")
    u = raw & ((1 << (16 * reg.words)) - 1)
    return [(u >> 16) & 0xFFFF, u & 0xFFFF] if reg.words == 2 else [u]


def decode(reg: Register, words: Sequence[int]) -> int:
    """The raw integer held in ``words`` (as many as the register takes, high word first)."""
    if len(words) != reg.words:
        raise ValueError(f"{reg.name}: expected {reg.words} words, got {len(words)}")
    u = 0
    for w in words:
        if not 0 <= w <= 0xFFFF:
            raise ValueError(f"{reg.name}: word {w} is not a 16-bit value")
        u = (u << 16) | w
    bits = 16 * reg.words
    if reg.signed and u >= 1 << (bits - 1):
        u -= 1 << bits
    return u


def to_raw(reg: Register, value: float) -> int:
    """A value in the register's unit as its raw integer (rounded to the nearest step). ValueError when out of
    range or not finite."""
    if not math.isfinite(value):
        raise ValueError(f"{reg.name}: value must be finite, got {value!r}")
    raw = round(value / reg.scale)
    lo, hi = reg.raw_range
    if not lo <= raw <= hi:
        raise ValueError(
            f"{reg.name}: {value:g} {reg.unit} outside the register's range [{lo * reg.scale:g}, {hi * reg.scale:g}]"
        )
    return int(raw)


def from_raw(reg: Register, raw: int) -> float:
    """A raw integer in the register's unit (divided by 1/scale when that is whole, so 705 at 0.0001 reads
    as exactly 0.0705)."""
    inv = 1.0 / reg.scale
    if reg.scale < 1 and abs(inv - round(inv)) < 1e-9:
        return raw / round(inv)
    return raw * reg.scale


def pack(values: dict[str, int], names: Sequence[str]) -> list[int]:
    """Raw values of a contiguous run of registers as one list of words (missing names are 0)."""
    out: list[int] = []
    for n in names:
        out.extend(encode(REGISTERS[n], values.get(n, 0)))
    return out


def unpack(words: Sequence[int], names: Sequence[str]) -> dict[str, int]:
    """The raw values of a contiguous run of registers read as one list of words."""
    out: dict[str, int] = {}
    k = 0
    for n in names:
        r = REGISTERS[n]
        out[n] = decode(r, words[k : k + r.words])
        k += r.words
    if k != len(words):
        raise ValueError(f"expected {k} words for {', '.join(names)}, got {len(words)}")
    return out


def table() -> list[dict[str, Any]]:
    """The whole map, one dict per register, in address order."""
    return [r.as_dict() for r in sorted(_MAP, key=lambda r: r.address)]


# --- CiA 402 ----------------------------------------------------------------------------------------------


class State(enum.Enum):
    """The CiA 402 power state machine's states."""

    NOT_READY_TO_SWITCH_ON = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"


class Statusword:
    """Statusword bits (CiA 402) and the state each bit pattern means."""

    READY_TO_SWITCH_ON = 1 << 0
    SWITCHED_ON = 1 << 1
    OPERATION_ENABLED = 1 << 2
    FAULT = 1 << 3
    VOLTAGE_ENABLED = 1 << 4
    QUICK_STOP = 1 << 5  # 0 while a quick stop is active
    SWITCH_ON_DISABLED = 1 << 6
    WARNING = 1 << 7
    REMOTE = 1 << 9
    TARGET_REACHED = 1 << 10
    INTERNAL_LIMIT = 1 << 11  # a reference or the current was clipped at a limit
    SETPOINT_ACK = 1 << 12  # mode 1: new set-point taken; modes 8-10: the drive follows the references
    FOLLOWING_ERROR = 1 << 13

    # (mask, value, state), checked in this order
    PATTERNS: ClassVar[tuple[tuple[int, int, State], ...]] = (
        (0x4F, 0x00, State.NOT_READY_TO_SWITCH_ON),
        (0x4F, 0x40, State.SWITCH_ON_DISABLED),
        (0x6F, 0x21, State.READY_TO_SWITCH_ON),
        (0x6F, 0x23, State.SWITCHED_ON),
        (0x6F, 0x27, State.OPERATION_ENABLED),
        (0x6F, 0x07, State.QUICK_STOP_ACTIVE),
        (0x4F, 0x0F, State.FAULT_REACTION_ACTIVE),
        (0x4F, 0x08, State.FAULT),
    )
    BITS: ClassVar[dict[State, int]] = {
        State.NOT_READY_TO_SWITCH_ON: 0x00,
        State.SWITCH_ON_DISABLED: 0x40,
        State.READY_TO_SWITCH_ON: 0x21,
        State.SWITCHED_ON: 0x23,
        State.OPERATION_ENABLED: 0x27,
        State.QUICK_STOP_ACTIVE: 0x07,
        State.FAULT_REACTION_ACTIVE: 0x0F,
        State.FAULT: 0x08,
    }

    @staticmethod
    def state_of(word: int) -> State:
        """The state a statusword reports.

        >>> Statusword.state_of(0x0250).name
        'SWITCH_ON_DISABLED'
        """
        for mask, value, state in Statusword.PATTERNS:
            if word & mask == value:
                return state
        return State.NOT_READY_TO_SWITCH_ON


class Controlword:
    """Controlword bits and the standard commands (CiA 402)."""

    SWITCH_ON = 1 << 0
    ENABLE_VOLTAGE = 1 << 1
    QUICK_STOP = 1 << 2  # active low: 0 commands a quick stop
    ENABLE_OPERATION = 1 << 3
    NEW_SETPOINT = 1 << 4  # mode 1: a rising edge starts a cubic move to target_position
    FAULT_RESET = 1 << 7  # rising edge
    HALT = 1 << 8

    SHUTDOWN = 0x06
    SWITCH_ON_CMD = 0x07
    ENABLE_OPERATION_CMD = 0x0F
    DISABLE_VOLTAGE = 0x00
    QUICK_STOP_CMD = 0x02
    DISABLE_OPERATION = 0x07
    FAULT_RESET_CMD = 0x80


class OpMode(enum.IntEnum):
    """Modes of operation (register ``modes_of_operation``); negative values are manufacturer-specific."""

    NONE = 0
    CUBIC_MOVE = 1  # CiA "profile position", with the paper's cubic profile (Eq. 26) inside the drive
    CYCLIC_POSITION = 8  # CSP: closed-loop position
    CYCLIC_VELOCITY = 9  # CSV: closed-loop speed
    CYCLIC_CURRENT = 10  # CST: current (torque) control, the research extension (SPEC.md 9.11)
    OPEN_LOOP_VELOCITY = -1  # the paper's open-loop speed: voltage proportional to the speed reference


class FaultBits(enum.IntFlag):
    """Bits of ``fault_bits``; :data:`ERROR_CODES` gives the CiA 402 error code each one reports."""

    OVERCURRENT = 1 << 0
    WATCHDOG = 1 << 1
    FOLLOWING_ERROR = 1 << 2
    POSITION_LIMIT = 1 << 3
    ENCODER = 1 << 4
    UNDERVOLTAGE = 1 << 5
    OVERVOLTAGE = 1 << 6
    OVERTEMPERATURE = 1 << 7
    INTERNAL = 1 << 8

    def describe(self) -> str:
        """The set bits as a comma-separated list of names (lower case), or "none".

        >>> (FaultBits.WATCHDOG | FaultBits.ENCODER).describe()
        'watchdog, encoder'
        """
        names = [f.name.lower() for f in FaultBits if f & self and f.name]
        return ", ".join(names) if names else "none"


ERROR_CODES: dict[FaultBits, int] = {
    FaultBits.OVERCURRENT: 0x2310,
    FaultBits.WATCHDOG: 0x8130,  # life guard / heartbeat error
    FaultBits.FOLLOWING_ERROR: 0x8611,
    FaultBits.POSITION_LIMIT: 0x8612,  # reference limit
    FaultBits.ENCODER: 0x7305,  # incremental sensor 1 fault
    FaultBits.UNDERVOLTAGE: 0x3220,
    FaultBits.OVERVOLTAGE: 0x3210,
    FaultBits.OVERTEMPERATURE: 0x4310,
    FaultBits.INTERNAL: 0x6100,
}


# --- scalings and factory values, from the arm's description ---------------------------------------------


@dataclass(frozen=True)
class JointScaling:
    """Conversions between one drive's raw registers and joint SI units, from its motor and gear.

    ``counts_per_rad``: position counts per joint radian; ``raw_velocity_per_rad_s``: raw ``velocity_*`` units
    (0.01 motor rpm) per joint rad/s; ``nm_per_amp``: joint torque per motor ampere (torque constant times
    ratio).

    >>> from itech_arm.model import load_description
    >>> s = JointScaling.from_actuator(load_description().joints[0].actuator)
    >>> round(s.counts_per_rad, 3), round(s.nm_per_amp, 3)
    (208607.567, 11.28)
    """

    encoder_counts: int
    gear_ratio: float
    torque_constant: float

    @staticmethod
    def from_actuator(a: Actuator) -> JointScaling:
        return JointScaling(a.encoder_counts, a.ratio, a.torque_constant)

    @staticmethod
    def from_registers(raw: dict[str, int]) -> JointScaling:
        """From the raw ``encoder_counts``, ``gear_ratio`` and ``torque_constant`` read off a drive."""
        return JointScaling(
            int(raw["encoder_counts"]),
            from_raw(REGISTERS["gear_ratio"], raw["gear_ratio"]),
            from_raw(REGISTERS["torque_constant"], raw["torque_constant"]),
        )

    @property
    def counts_per_rad(self) -> float:
        return self.encoder_counts * self.gear_ratio / (2.0 * math.pi)

    @property
    def raw_velocity_per_rad_s(self) -> float:
        return self.gear_ratio * 60.0 / (2.0 * math.pi) / REGISTERS["target_velocity"].scale

    @property
    def nm_per_amp(self) -> float:
        return self.torque_constant * self.gear_ratio

    def position_to_raw(self, q: float) -> int:
        """Joint angle (rad) to counts."""
        return round(q * self.counts_per_rad)

    def position_from_raw(self, counts: int) -> float:
        """Counts to joint angle (rad)."""
        return counts / self.counts_per_rad

    def velocity_to_raw(self, qd: float) -> int:
        """Joint rate (rad/s) to raw speed (0.01 motor rpm)."""
        return round(qd * self.raw_velocity_per_rad_s)

    def velocity_from_raw(self, raw: int) -> float:
        """Raw speed (0.01 motor rpm) to joint rate (rad/s)."""
        return raw / self.raw_velocity_per_rad_s

    def current_for_torque(self, tau: float) -> float:
        """Joint torque (Nm) to motor current (A)."""
        return tau / self.nm_per_amp

    def torque_for_current(self, amps: float) -> float:
        """Motor current (A) to joint torque (Nm)."""
        return amps * self.nm_per_amp


# Tuning rule of the factory gains: speed-loop bandwidth (rad/s at the motor) and the ratios to it.
SPEED_LOOP_BANDWIDTH = 150.0
SPEED_LOOP_INTEGRAL_RATIO = 0.2  # integral corner at 0.2 x the bandwidth
POSITION_LOOP_RATIO = 0.2  # position bandwidth 0.2 x the speed loop


def factory_values(joint: Joint, driver: Driver) -> dict[str, float]:
    """The values (in each register's unit) a drive leaves the factory with, for the joint it is fitted to.

    Every scaling comes from the description: encoder counts, gear ratio and torque constant of the actuator,
    the board's maximum current, the joint's limits (as position limits in counts) and speed limit. Gains follow
    a tuning rule on the rotor inertia: speed-loop bandwidth :data:`SPEED_LOOP_BANDWIDTH`, integral corner and
    position loop at fixed ratios to it.
    """
    a = joint.actuator
    s = JointScaling.from_actuator(a)
    kv = SPEED_LOOP_BANDWIDTH * a.rotor_inertia / a.torque_constant  # A per rad/s at the motor
    motor_rpm_limit = a.velocity_limit * a.ratio * 60.0 / (2.0 * math.pi)
    return {
        "encoder_counts": float(a.encoder_counts),
        "gear_ratio": a.ratio,
        "torque_constant": a.torque_constant,
        "current_limit": driver.max_current,
        "velocity_limit": math.floor(motor_rpm_limit),
        "watchdog_timeout": 200.0,
        "following_error_window": float(s.position_to_raw(0.2)),  # 0.2 rad at the joint
        "position_limit_min": float(s.position_to_raw(joint.lower)),
        "position_limit_max": float(s.position_to_raw(joint.upper)),
        "home_offset": 0.0,
        "profile_time": 0.0,
        "position_kp": POSITION_LOOP_RATIO * SPEED_LOOP_BANDWIDTH,
        "position_ki": 0.0,
        "velocity_kp": kv,
        "velocity_ki": kv * SPEED_LOOP_INTEGRAL_RATIO * SPEED_LOOP_BANDWIDTH,
        "current_kp": 0.5,
        "current_ki": 500.0,
    }


def factory_raw(joint: Joint, driver: Driver) -> dict[str, int]:
    """:func:`factory_values` as raw register values."""
    return {k: to_raw(REGISTERS[k], v) for k, v in factory_values(joint, driver).items()}


def check_drive_config(desc: ArmDescription, index: int, raw: dict[str, int]) -> list[str]:
    """Differences between a drive's configuration registers and what the description says its joint needs
    (encoder counts, gear ratio, torque constant, a current limit above the board's maximum). Empty when they
    agree; otherwise one line per problem, for the refusal to run with wrong scalings."""
    joint = desc.joints[index]
    want = factory_raw(joint, desc.driver)
    problems = []
    for k in ("encoder_counts", "gear_ratio", "torque_constant"):
        if raw[k] != want[k]:
            r = REGISTERS[k]
            problems.append(
                f"joint {index + 1} ({joint.name}): drive reports {k} = {raw[k] * r.scale:g} {r.unit}, "
                f"the description says {want[k] * r.scale:g}"
            )
    if raw["current_limit"] > want["current_limit"]:
        problems.append(
            f"joint {index + 1} ({joint.name}): current_limit {raw['current_limit'] / 1000:g} A exceeds the "
            f"driver's maximum {desc.driver.max_current:g} A"
        )
    return problems


@functools.lru_cache(maxsize=1024)
def guarded_in(address: int, count: int) -> tuple[str, ...]:
    """The names of the guarded registers a write of ``count`` registers at ``address`` touches (mdport asks for
    every write it is sent, the same few runs again and again)."""
    return tuple(r.name for r in names_in(address, count) if r.guarded)


def names_in(address: int, count: int) -> Iterable[Register]:
    """The registers that a request for ``count`` registers from ``address`` touches (partly or wholly)."""
    for r in _MAP:
        if r.address < address + count and address < r.address + r.words:
            yield r
