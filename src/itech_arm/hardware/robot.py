"""``HardwareRobot``: the :class:`~itech_arm.robot.Robot` interface on the real arm (or its emulator), over mdport.

Life cycle, as ros2_control's hardware components: the constructor does no bus I/O; :meth:`HardwareRobot.
configure` reads every drive's identity and configuration and refuses wrong scalings or unsafe limits (the
drives' watchdog off or too long, following-error detection off, position or speed limits wider than the
joint's); :meth:`HardwareRobot.activate` enables the drives holding still; :meth:`HardwareRobot.deactivate`
quick-stops them and switches the motors off (the holding brakes of the gravity-loaded joints engage);
:meth:`HardwareRobot.close` deactivates and releases the client. :func:`open_robot` configures and activates.

Two cycles (``cycle``), both in mdport's priority lane:

* ``"read-write"`` (default): ``step()`` waits for the next tick and reads every drive's state block
  (statusword, position, velocity, current; one FC3 request), and ``write()`` sends the command computed from
  that state at once (the command blocks: controlword, position, velocity and current references; one FC16
  request). The command reaches the drives a read's tail, the controller's computation and half a write after
  the state was taken: 2.6-6.2 ms on the hil stack's emulated line at 1 Mbaud, against about a period with fc23
  (9.0 ms at 100 Hz, 14-18 ms at 50 Hz; ``tests/test_hil_timing.py``).
  A ``step()`` with no ``write()`` since the last one re-sends the last command with its read (FC23), so the
  drives are fed every tick whatever the caller does.
* ``"fc23"``: every tick is one request of one FC23 transaction per drive that writes the command queued by
  ``write()`` and reads the state back; ``step()`` = wait for the next tick, then exchange. The state a
  controller reads at tick k was measured when the command of tick k-1 was applied: one period of command
  delay, as in a cyclic-synchronous drive bus; it needs one request a period instead of two, so the line
  carries higher rates (:func:`~itech_arm.run.backend.open_robot` falls back to it when the read-write cycle
  does not fit the control period).

The robot measures its loop's delays as it runs (:meth:`HardwareRobot.loop_timing`): how old the encoders'
state and the wrist sensor's reading are when the controller reads them, and how long after that read the
command reaches the drives (from its own clock: the middle of the exchanges, ``drive_period`` for the drives'
sampling and loop, ``sensor_lag`` for the sensor's filter), which the tasks hand to their controllers.

Commands map onto the Keler modes: ``POSITION`` streams cyclic position references (mode 8, with the velocity
feedforward), ``VELOCITY`` and ``VELOCITY_OPEN_LOOP`` cyclic speed (modes 9 and -1), ``TORQUE`` the current mode
(10) through each joint's torque constant and gear ratio. Before anything reaches the bus:

* position references are clipped into the joint limits (less ``position_margin``) and rate-limited to the joint
  velocity limits; speed references are clipped to the velocity limits and zeroed where they would drive a joint
  out of its limits; torques are clipped to the smaller of the joint's torque limit and what the drive's current
  limit allows. Every clip is counted in :attr:`HardwareRobot.saturation`.
* a non-finite command, a measured joint outside its limits (by ``limit_tolerance``) or faster than 1.5 times
  its velocity limit, a drive fault, a drive leaving "operation enabled", ``max_missed`` failed cycles in a row,
  mdport unreachable, or a safety register that changed under the robot trigger the software **emergency
  stop**: a quick stop to every drive at once, then quick stop in every later cycle until :meth:`reset_estop`;
  the controller's command is ignored meanwhile, and the error is raised from ``step()``.
* a running control loop that carries fewer than ``min_rate`` cycles per second over the last ``rate_window``
  seconds (the machine or the bus starving it) triggers the emergency stop too (:class:`LoopStarvedError`): its
  controller's gains assume the control period, and a loop run at a fraction of its rate can diverge before the
  speed check sees it.
* the safety registers (limits, watchdog, scalings, home offset) of every drive are read back at least once a
  second, one drive per cycle, and compared with what :meth:`configure` read.
* each drive's own watchdog stops it (and its brake holds it) if the cycles stop coming; each cycle's request
  carries a deadline short enough that the robot itself notices a silent or hung mdport within one watchdog
  period, and a dropped connection (mdport killed) at once.
* between control loops the robot holds the arm itself, as libfranka's robot does between ``control`` calls:
  from :meth:`HardwareRobot.activate`, and from :meth:`HardwareRobot.idle` (the control loop calls it when it
  ends), until the next :meth:`HardwareRobot.write` or :meth:`HardwareRobot.step`, a thread of the robot sends
  a hold cycle every period (position hold where the last position reference was, or where the arm is after a
  speed or torque command; quick stop while emergency-stopped), with the same supervision as a step; what it
  detects is raised by the next ``write()`` or ``step()``, or by ``close()``. So a task's set-up between loops
  (planning, building a controller, a first tick that loads compiled kernels) never starves the drives. Inside
  a running loop nobody covers for a late controller: a step that comes later than the drives' watchdog finds
  them faulted, and the process's end ends the holding (the watchdog then stops the drives).

The wrench comes from ``wrench_source`` (anything with ``read() -> (6,)``, e.g. :class:`~itech_arm.hardware.NetFT`);
without one it is zero.
"""

from __future__ import annotations

import collections
import contextlib
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.hardware import registers as regmap
from itech_arm.hardware.client import GRACE, MdportClient, check, read, read_write, write
from itech_arm.hardware.errors import MdportError, MdportTimeoutError, MdportUnavailableError, error_for
from itech_arm.hardware.netft import WrenchSource
from itech_arm.hardware.procs import CONTROL_NICE, raise_priority
from itech_arm.hardware.protocol import Result, Status, Transaction
from itech_arm.hardware.registers import (
    COMMAND_BLOCK,
    CONFIG_BLOCK,
    IDENTITY_BLOCK,
    REGISTERS,
    STATE_BLOCK,
    Controlword,
    FaultBits,
    JointScaling,
    OpMode,
    State,
    Statusword,
    span,
)
from itech_arm.robot import Command, Mode, Robot, Saturation
from itech_arm.robot import State as RobotState

FloatArray = NDArray[np.float64]
DEFAULT_IDS = (1, 2, 3, 4, 5, 6)
CMD_ADDR, CMD_COUNT = span(COMMAND_BLOCK)
STATE_ADDR, STATE_COUNT = span(STATE_BLOCK)
ID_ADDR, ID_COUNT = span(IDENTITY_BLOCK)
CFG_ADDR, CFG_COUNT = span(CONFIG_BLOCK)
DIAG_ADDR, DIAG_COUNT = span(regmap.DIAGNOSTIC_BLOCK)
MODE_ADDR = REGISTERS["modes_of_operation"].address
CONTROLWORD_ADDR = REGISTERS["controlword"].address
MAX_WATCHDOG = 0.5  # s: the longest drive watchdog accepted by default
SAFETY_CHECK_PERIOD = 1.0  # s: every drive's safety registers are read back at least this often

_MODES = {
    Mode.POSITION: OpMode.CYCLIC_POSITION,
    Mode.VELOCITY: OpMode.CYCLIC_VELOCITY,
    Mode.VELOCITY_OPEN_LOOP: OpMode.OPEN_LOOP_VELOCITY,
    Mode.TORQUE: OpMode.CYCLIC_CURRENT,
}


class HardwareError(OSError):
    """The arm cannot be driven (bus failures, a drive in the wrong state, wrong configuration)."""


class DriveFaultError(HardwareError):
    """A drive reported a fault; the arm is emergency-stopped."""


class EmergencyStopError(HardwareError):
    """The software emergency stop tripped (the message says why)."""


class LoopStarvedError(EmergencyStopError):
    """The emergency stop for a control loop that ran too few cycles per second (``HardwareRobot.min_rate``)."""


class SafetyRegisterError(EmergencyStopError):
    """A drive's safety register changed while the robot ran (or could not be read back); emergency-stopped."""


@dataclass
class CycleStats:
    """Counters of the control cycles."""

    cycles: int = 0
    missed: int = 0  # cycles with at least one failed drive transaction
    overruns: int = 0  # ticks that started later than one period after they were due
    ignored_commands: int = 0  # commands dropped while emergency-stopped
    idle_cycles: int = 0  # hold cycles the robot sent itself between control loops (counted in ``cycles`` too)
    safety_checks: int = 0  # safety-register read-backs that matched
    exchange_s: list[float] = field(default_factory=list)  # the last 10,000 cycles' exchange durations (s)
    # the loop's delays, the last 10,000 of each (s): the encoders' state and the wrist sensor's reading, how old
    # when the controller read them; the command computed after that read, how long until it reached the drives
    encoder_age_s: list[float] = field(default_factory=list)
    sensor_age_s: list[float] = field(default_factory=list)
    command_delay_s: list[float] = field(default_factory=list)


def _keep(values: list[float], x: float, most: int = 10_000) -> None:
    values.append(x)
    if len(values) > most:
        del values[: most // 2]


CYCLES = ("read-write", "fc23")


@dataclass(frozen=True)
class LoopTiming:
    """The control loop's timing as the robot measured it (s; medians over the last ``samples`` cycles): the
    rate (Hz), how old the encoders' state (``encoder_delay``) and the wrist sensor's reading (``sensor_delay``,
    its filter's lag included) are when the controller reads them, how long after that read the command
    reaches the drives (``command_delay``), and the spread of state-to-command delay (``jitter``: 90th less 10th
    percentile of encoder + command delay); ``cycle`` is the robot's cycle."""

    rate: float
    encoder_delay: float
    sensor_delay: float
    command_delay: float
    jitter: float
    cycle: str
    samples: int

    def as_dict(self) -> dict[str, Any]:
        """For run records (ms and Hz)."""
        return {
            "rate_hz": self.rate,
            "cycle": self.cycle,
            "encoder_delay_ms": self.encoder_delay * 1e3,
            "sensor_delay_ms": self.sensor_delay * 1e3,
            "command_delay_ms": self.command_delay * 1e3,
            "jitter_ms": self.jitter * 1e3,
            "samples": self.samples,
        }


def _describe_raw(name: str, raw: int) -> str:
    r = REGISTERS[name]
    return f"{regmap.from_raw(r, raw):g} {r.unit}".rstrip()


class HardwareRobot(Robot):
    """The arm through mdport. See the module docstring.

    Args:
        mdport: an endpoint (string, or None for the default) or an open :class:`MdportClient`.
        arm: the arm (description: limits, actuators, driver).
        dt: control period (s). One RS485 line at 1 Mbaud carries about 40 full cycles per second with the
            spec's 1.75 ms silent gaps (300 with 3.5-character gaps).
        devices: the drives' Modbus ids, joint 1 first.
        wrench_source: the wrist sensor, or None.
        watchdog: the longest drive watchdog accepted (s); the drives' own ``watchdog_timeout`` is a guarded
            register, set at commissioning. Off (0) is always refused.
        bus_timeout: one transaction's timeout on the bus (s; mdport may keep a shorter one).
        max_missed: failed cycles in a row before the emergency stop.
        position_margin: how far inside the joint limits position references are kept (rad).
        limit_tolerance: how far outside its limits a measured joint may be before the emergency stop (rad).
        velocity_scale: fraction of the description's velocity limits used as the clamp.
        reply_timeout: the deadline of the set-up and shut-down requests (s).
        hold_on_close: leave the drives holding under power (quick stop active) on :meth:`deactivate` instead of
            switched off on their brakes.
        safety_check_period: how often every drive's safety registers are read back (s).
        priority: the nice value the process's threads run at from :meth:`activate` until :meth:`close`, where the
            user may raise it (:func:`~itech_arm.hardware.procs.raise_priority`; default -5: a control loop above
            the PC's other work, as libfranka asks for a real-time scheduler, and below an emulated rig's -10,
            which stands in for drives that are never descheduled); None leaves it.
        cycle: ``"read-write"`` (the command sent as soon as it is computed from the state just read) or
            ``"fc23"`` (one FC23 exchange a tick: the command a period late); see the module docstring.
        drive_period: the drives' loop period (s): their state is sampled, and a command applied, once a period
            (the Keler drives' 2 ms [ASSUMED]; the hil stack's drive loops run at 500 Hz).
        sensor_lag: the wrist sensor's own delay (s) before its records leave it (its low-pass filter's lag:
            about 1 / (2 pi f) for a first-order filter at f Hz), added to the age of each reading.
        min_rate: the fewest control cycles per second a running loop may carry over the last ``rate_window`` s
            before the emergency stop (0: no check; :func:`~itech_arm.run.backend.open_robot` asks half the
            control rate, as it does of the bus before the arm moves).
        rate_window: the span over which ``min_rate`` is counted (s), from a loop's first step on.
    """

    def __init__(
        self,
        mdport: MdportClient | str | None,
        arm: Arm,
        *,
        dt: float = 0.005,
        devices: Sequence[int] = DEFAULT_IDS,
        wrench_source: WrenchSource | None = None,
        watchdog: float | None = None,
        bus_timeout: float = 0.02,
        max_missed: int = 3,
        position_margin: float = 0.01,
        limit_tolerance: float = 0.05,
        velocity_scale: float = 1.0,
        reply_timeout: float = 2.0,
        hold_on_close: bool = False,
        safety_check_period: float = SAFETY_CHECK_PERIOD,
        priority: int | None = CONTROL_NICE,
        cycle: str = "read-write",
        drive_period: float = 0.002,
        sensor_lag: float = 0.0,
        min_rate: float = 0.0,
        rate_window: float = 0.5,
    ) -> None:
        if cycle not in CYCLES:
            raise ValueError(f"the cycle must be one of {', '.join(CYCLES)}, got {cycle!r}")
        if not (0.0 <= drive_period <= 0.1 and 0.0 <= sensor_lag <= 0.1):
            raise ValueError("the drives' period and the sensor's lag must be 0..100 ms")
        self.cycle = cycle
        self.drive_period = drive_period
        self.sensor_lag = sensor_lag
        self._priority = priority
        self._restore_priority: Callable[[], None] | None = None
        if not 0.0005 <= dt <= 1.0:
            raise ValueError(f"control period must be within 0.5 ms .. 1 s, got {dt}")
        if not (0.0 <= min_rate <= 1.0 / dt and 0.0 < rate_window <= 10.0):
            raise ValueError(
                f"the least carried rate must be 0..{1.0 / dt:g} cycles/s (the control rate) and its window "
                f"0..10 s, got {min_rate:g} and {rate_window:g}"
            )
        self.min_rate = min_rate
        self.rate_window = rate_window
        self._loop_steps: collections.deque[float] = collections.deque()  # this loop's recent steps (monotonic s)
        self._loop_since: float | None = None  # when this loop's first step came (monotonic s)
        if len(devices) != 6 or len(set(devices)) != 6 or any(not 1 <= d <= 247 for d in devices):
            raise ValueError(f"devices must be 6 distinct ids in 1..247, got {list(devices)}")
        if not 0 < velocity_scale <= 1.0:
            raise ValueError(f"velocity scale must be in (0, 1], got {velocity_scale}")
        if max_missed < 1:
            raise ValueError(f"max_missed must be at least 1, got {max_missed}")
        if not 0 < safety_check_period <= 10:
            raise ValueError(f"the safety check period must be in (0, 10] s, got {safety_check_period}")
        self.arm = arm
        self.desc = arm.description
        self.dt = dt
        self.devices = tuple(devices)
        self.wrench_source = wrench_source
        self.max_watchdog = MAX_WATCHDOG if watchdog is None else watchdog
        self.max_missed = max_missed
        self.position_margin = position_margin
        self.limit_tolerance = limit_tolerance
        self.reply_timeout = reply_timeout
        self.bus_timeout = bus_timeout
        self.hold_on_close = hold_on_close
        self.safety_check_period = safety_check_period
        self._own_client = not isinstance(mdport, MdportClient)
        self.client = (
            MdportClient(mdport, timeout=bus_timeout, retries=0, reply_timeout=reply_timeout)
            if not isinstance(mdport, MdportClient)
            else mdport
        )
        self.lower = self.desc.lower
        self.upper = self.desc.upper
        self.vmax = self.desc.velocity_limits * velocity_scale
        self.saturation = Saturation()
        self.stats = CycleStats()
        self.estop_reason: str | None = None
        self.configured = False
        self._missed_in_row = 0
        self._enabled = False
        self._closed = False
        self._q = np.zeros(6)
        self._qd = np.zeros(6)
        self._current = np.zeros(6)
        self._status = [0] * 6
        self._last_position: float | None = None  # when the last position command was written (monotonic s)
        # the bus is used by the caller's thread and, between loops, by the holder: one at a time
        self._lock = threading.RLock()
        self._holding = False  # the holder sends the cycles (between loops)
        self._held_at: float | None = None  # when the holder's last cycle started (monotonic s)
        self._holder: threading.Thread | None = None
        self._holder_wake = threading.Condition(self._lock)
        self._holder_error: BaseException | None = None
        # the read-write cycle and the loop's timing
        self._written = False  # a command was sent since the last step (read-write)
        self._write_s = 0.0  # the writes' exchange time since the last read (s), counted in the cycle's
        self._write_failed = False  # the last write failed: a read that follows does not end the failures
        self._fresh = False  # a command computed after the last read() is waiting to be sent
        self._state_mid = 0.0  # monotonic s: the middle of the exchange that read the present state
        self._read_at: float | None = None  # when the controller last read the state (monotonic s)
        self._read_state_mid = 0.0  # ``_state_mid`` then

    # --- configure: read and check, no motion -----------------------------------------------------------------
    def _run(
        self, txns: Sequence[Transaction], what: str, attempts: int = 3, wait: float | None = None
    ) -> list[list[int]]:
        """Run a set-up or shut-down batch (reads and idempotent writes) within ``wait`` s (default: the reply
        timeout). A frame lost on the line (no answer in time) is asked again, up to ``attempts`` times in all,
        as a master does while commissioning; any other failure, or the last timeout, is a
        :class:`HardwareError` naming the step."""
        for attempt in range(attempts):
            try:
                with self._lock:
                    got = self.client.transact(txns, reply_timeout=self.reply_timeout if wait is None else wait)
                    return check(got, txns)
            except MdportTimeoutError as exc:
                if attempt == attempts - 1:
                    raise HardwareError(f"{what}: {exc} (asked {attempts} times)") from None
            except MdportError as exc:
                raise HardwareError(f"{what}: {exc}") from None
        raise AssertionError("unreachable")

    def configure(self) -> HardwareRobot:
        """Read every drive's identity and configuration; refuse wrong scalings and unsafe limits; keep the
        safety registers as the baseline the running robot compares against. No motion."""
        ids = self.devices
        txns = [read(d, ID_ADDR, ID_COUNT) for d in ids] + [read(d, CFG_ADDR, CFG_COUNT) for d in ids]
        words = self._run(txns, "reading the drives' identity and configuration")
        problems: list[str] = []
        self.scaling: list[JointScaling] = []
        self.current_limit = np.zeros(6)
        self.firmware: list[str] = []
        self.baseline: list[list[int]] = []
        watchdogs = []
        for k, d in enumerate(ids):
            ident = regmap.unpack(words[k], IDENTITY_BLOCK)
            cfg = regmap.unpack(words[6 + k], CONFIG_BLOCK)
            if ident["device_type"] != regmap.DEVICE_TYPE:
                problems.append(f"device {d} is not a Keler drive (device_type {ident['device_type']:#06x})")
                continue
            self.firmware.append(f"{ident['firmware_version'] >> 8}.{ident['firmware_version'] & 0xFF}")
            problems += [f"device {d}: {p}" for p in regmap.check_drive_config(self.desc, k, cfg)]
            problems += [f"device {d}: {p}" for p in self._unsafe(k, cfg)]
            self.scaling.append(JointScaling.from_registers(cfg))
            self.current_limit[k] = regmap.from_raw(REGISTERS["current_limit"], cfg["current_limit"])
            self.baseline.append(list(words[6 + k]))
            watchdogs.append(cfg["watchdog_timeout"] / 1000.0)
        if problems:
            raise HardwareError("refusing to drive the arm: " + "; ".join(problems))
        self.nm_per_amp = np.array([s.nm_per_amp for s in self.scaling])
        self.tau_max = np.minimum(self.desc.torque_limits, self.current_limit * self.nm_per_amp)
        self.watchdog = min(watchdogs)
        # the robot must notice a silent or hung mdport before the drives' watchdog fires: every cycle's
        # deadline ends no later than one watchdog period (less a period and the reply's trip) after the last
        # complete cycle, and the robot stops as soon as that budget is spent
        self.budget = max(0.004, self.watchdog - 2 * self.dt - GRACE)
        self.cycle_deadline = min(self.reply_timeout, self.budget)
        self.cycle_timeout = min(self.bus_timeout, 0.5 * self.budget)
        self._check_next = 0
        self._check_due = time.monotonic()
        self._check_ok = [time.monotonic()] * 6
        self.configured = True
        return self

    def _unsafe(self, k: int, cfg: dict[str, int]) -> list[str]:
        """What makes drive ``k``'s safety configuration unacceptable (empty if nothing)."""
        j = self.desc.joints[k]
        out = []
        wd = cfg["watchdog_timeout"] / 1000.0
        if wd <= 0:
            out.append(f"joint {k + 1} ({j.name}): the drive's watchdog is off: it would not stop if the commands stop")
        elif wd > self.max_watchdog:
            out.append(
                f"joint {k + 1} ({j.name}): watchdog {wd * 1e3:g} ms is longer than the accepted "
                f"{self.max_watchdog * 1e3:g} ms"
            )
        if cfg["following_error_window"] <= 0:
            out.append(f"joint {k + 1} ({j.name}): following-error detection is off")
        want = regmap.factory_raw(j, self.desc.driver)
        if (
            cfg["position_limit_min"] < want["position_limit_min"]
            or cfg["position_limit_max"] > want["position_limit_max"]
        ):
            out.append(f"joint {k + 1} ({j.name}): the drive's position limits reach beyond the joint's")
        if cfg["velocity_limit"] > want["velocity_limit"]:
            out.append(
                f"joint {k + 1} ({j.name}): velocity_limit {cfg['velocity_limit']} rpm is above the joint's "
                f"{want['velocity_limit']} rpm"
            )
        return out

    # --- activate: enable, holding still ----------------------------------------------------------------------
    def activate(self) -> HardwareRobot:
        """Fault reset where needed, then shutdown -> enable operation in cyclic position, holding still."""
        if not self.configured:
            self.configure()
        if self._priority is not None and self._restore_priority is None:  # the holder thread inherits it
            self._restore_priority = raise_priority(self._priority)
        with self._lock:
            self._holding = False  # re-activating (after an emergency stop): the holder waits until enabled
        ids = self.devices
        t_end = time.monotonic() + 1.0
        while True:  # wait out a fault reaction in progress, then reset every faulted drive
            now_st = [Statusword.state_of(s["statusword"]) for s in self._read_states()]
            reacting = [d for d, x in zip(ids, now_st, strict=True) if x == State.FAULT_REACTION_ACTIVE]
            faulted = [d for d, x in zip(ids, now_st, strict=True) if x == State.FAULT]
            if faulted:
                self._run([write(d, CONTROLWORD_ADDR, [0]) for d in faulted], "fault reset")
                self._run([write(d, CONTROLWORD_ADDR, [Controlword.FAULT_RESET_CMD]) for d in faulted], "fault reset")
            if not reacting or time.monotonic() > t_end:
                break
            time.sleep(0.02)
        self._run([write(d, MODE_ADDR, [int(OpMode.CYCLIC_POSITION)]) for d in ids], "selecting cyclic position")
        self._mode = self._next_mode = Mode.POSITION
        self._run([write(d, CONTROLWORD_ADDR, [Controlword.SHUTDOWN]) for d in ids], "shutdown (ready to switch on)")
        states = self._read_states()
        pos = [s["position_actual"] for s in states]
        zeros = [0] * 6
        deadline = time.monotonic() + 1.0
        while True:
            res = self._exchange_raw(self._words(Controlword.ENABLE_OPERATION_CMD, pos, zeros, zeros), ())
            bad = [
                (d, r)
                for d, r in zip(ids, res, strict=True)
                if r.status != Status.OK
                or Statusword.state_of(regmap.unpack(list(r.values), STATE_BLOCK)["statusword"])
                != State.OPERATION_ENABLED
            ]
            if not bad:
                break
            refault = [
                d
                for d, r in bad
                if r.status == Status.OK
                and Statusword.state_of(regmap.unpack(list(r.values), STATE_BLOCK)["statusword"]) == State.FAULT
            ]
            if refault and time.monotonic() <= deadline:  # a fault on the way (a watchdog on a stalled machine)
                self._run([write(d, CONTROLWORD_ADDR, [0]) for d in refault], "fault reset")
                self._run([write(d, CONTROLWORD_ADDR, [Controlword.FAULT_RESET_CMD]) for d in refault], "fault reset")
                self._run([write(d, CONTROLWORD_ADDR, [Controlword.SHUTDOWN]) for d in refault], "shutdown")
                continue
            if time.monotonic() > deadline:
                d, r = bad[0]
                if r.status != Status.OK:
                    raise HardwareError(
                        f"enabling drive {d}: {error_for(r.status, None, exception_code=r.exception_code)}"
                    )
                sw = regmap.unpack(list(r.values), STATE_BLOCK)["statusword"]
                st = Statusword.state_of(sw)
                why = f" ({self._fault_detail(ids.index(d))})" if st == State.FAULT else ""
                raise HardwareError(f"drive {d} did not enable: it is in '{st.value}'{why}")
            time.sleep(0.01)
        self._enabled = True
        self._fail_since: float | None = None  # start of the first of the failed cycles in a row
        self._apply_states(res)
        self._q_ref = self._q.copy()
        self._pending = self._hold_words()
        self._written = self._fresh = self._write_failed = False
        self._write_s = 0.0
        self._read_at = None
        self._state_mid = time.monotonic()
        self._t_start = self._t0 = time.monotonic()
        self._tick = 0
        self._t = 0.0
        self._holder_error = None
        self.idle()  # held from here until the first step
        return self

    # --- between loops: the robot holds the arm itself ---------------------------------------------------------
    def idle(self) -> None:
        """Hold the arm until the next :meth:`write` or :meth:`step`: a thread of the robot sends a hold cycle
        every period (see the module docstring). Called by :meth:`activate` and by the control loop when it ends."""
        with self._lock:
            if not self._enabled or self._closed or self._holding:
                return
            self._holding = True
            self._held_at = None
            if self._holder is None or not self._holder.is_alive():
                self._holder = threading.Thread(target=self._hold_loop, name="itech-arm hold", daemon=True)
                self._holder.start()
            self._holder_wake.notify_all()

    @property
    def clock_start(self) -> float:
        """``time.monotonic()`` (s) at this robot's ``t = 0``: its activation (for aligning other clocks)."""
        return float(self._t_start)

    @property
    def holding(self) -> bool:
        """Whether the robot holds the arm itself (between control loops)."""
        return self._holding

    def _end_holding(self, next_tick: int) -> None:
        """Take the bus back from the holder (its cycle in progress, if any, finishes first) before tick
        ``next_tick``'s command is queued or sent; raise what the holder found."""
        with self._lock:
            if self._holding:
                self._holding = False
                self._loop_steps.clear()  # a new loop: its rate is counted from its own first step
                self._loop_since = None
                self._written = False  # the loop's first step sends a command, whether or not it wrote one
                self._last_position = None  # the loop's first position step: one period's worth
                if self._held_at is not None:  # the next tick is due one period after the holder's last cycle
                    self._t0 = self._held_at + self.dt - next_tick * self.dt
            err, self._holder_error = self._holder_error, None
        if err is not None:
            raise err

    def _hold_loop(self) -> None:
        nxt = time.monotonic() + self.dt
        while True:
            with self._lock:
                while not self._holding and not self._closed:
                    self._holder_wake.wait()
                    nxt = time.monotonic() + self.dt
                if self._closed:
                    return
            now = time.monotonic()
            if now < nxt:
                time.sleep(nxt - now)
            nxt = max(nxt + self.dt, time.monotonic())
            with self._lock:
                if not self._holding or self._closed or not self._enabled:
                    continue
                self._held_at = time.monotonic()
                read_first = self.cycle == "read-write" and self.estop_reason is None
                try:
                    if read_first:  # the robot's own cycle: the state, then the hold command from it
                        self._cycle("read")
                    if self.estop_reason is None and self._mode != Mode.POSITION:
                        self._q_ref = self._q.copy()  # a speed or torque command ended: hold where the arm is
                        self._next_mode = Mode.POSITION
                    if self.estop_reason is None:
                        self._pending = self._hold_words()
                    self._cycle("write" if read_first else "fc23")
                    self.stats.idle_cycles += 1
                except BaseException as exc:  # raised by the next write()/step() or close(); quick stop follows
                    if self._holder_error is None:
                        self._holder_error = exc

    # --- state ----------------------------------------------------------------------------------------------
    def _exchange_raw(
        self,
        words: list[list[int]],
        extra: Sequence[Transaction],
        *,
        deadline: float | None = None,
        kind: str = "fc23",
    ) -> list[Result]:
        """One priority request: ``extra`` transactions, then one transaction per drive: ``kind`` "fc23" (write
        ``words``, read the state), "read" (FC3 of the state) or "write" (FC16 of ``words``). Returns every
        result; a request that failed as a whole gives each transaction that failure."""
        if kind == "read":
            own = [read(d, STATE_ADDR, STATE_COUNT) for d in self.devices]
        elif kind == "write":
            own = [write(d, CMD_ADDR, w) for d, w in zip(self.devices, words, strict=True)]
        else:
            own = [
                read_write(d, STATE_ADDR, STATE_COUNT, CMD_ADDR, w) for d, w in zip(self.devices, words, strict=True)
            ]
        txns = list(extra) + own
        wait = self.reply_timeout if deadline is None else deadline
        timeout = None if deadline is None else min(self.cycle_timeout, deadline)
        try:
            with self._lock:
                return self.client.transact(txns, priority=True, reply_timeout=wait, timeout=timeout)
        except MdportUnavailableError:
            raise
        except MdportError as exc:
            return [Result(exc.status if isinstance(exc.status, Status) else Status.INTERNAL)] * len(txns)

    def _read_states(self) -> list[dict[str, int]]:
        words = self._run([read(d, STATE_ADDR, STATE_COUNT) for d in self.devices], "reading the drives' state")
        return [regmap.unpack(w, STATE_BLOCK) for w in words]

    def _words(self, cw: int, pos: Sequence[int], vel: Sequence[int], cur: Sequence[int]) -> list[list[int]]:
        out = []
        for k in range(6):
            out.append(
                regmap.pack(
                    {"controlword": cw, "target_position": pos[k], "target_velocity": vel[k], "target_current": cur[k]},
                    COMMAND_BLOCK,
                )
            )
        return out

    def _apply_states(self, results: Sequence[Result]) -> list[int]:
        """Decode the state blocks; returns the indices of the drives whose transaction failed."""
        failed = []
        for k, r in enumerate(results):
            if r.status != Status.OK:
                failed.append(k)
                continue
            s = regmap.unpack(list(r.values), STATE_BLOCK)
            sc = self.scaling[k]
            self._q[k] = sc.position_from_raw(s["position_actual"])
            self._qd[k] = sc.velocity_from_raw(s["velocity_actual"])
            self._current[k] = regmap.from_raw(REGISTERS["current_actual"], s["current_actual"])
            self._status[k] = s["statusword"]
        return failed

    def read(self) -> RobotState:
        """Time (s since enable), joint angles (rad) and rates (rad/s) of the last cycle, the wrist wrench. Notes
        when the controller read them, and how old they were (:meth:`loop_timing`)."""
        src = self.wrench_source
        if src is None:
            w = np.zeros(6)
        elif (reading := getattr(src, "reading", None)) is not None:  # a Net F/T: its record's arrival time too
            r = reading()
            w = np.asarray(r.wrench, dtype=np.float64).copy()
            _keep(self.stats.sensor_age_s, max(time.monotonic() - float(r.t), 0.0) + self.sensor_lag)
        else:
            w = np.asarray(src.read(), dtype=np.float64)
        with self._lock:  # not torn by a hold cycle between loops
            self._read_at, self._read_state_mid = time.monotonic(), self._state_mid
            return RobotState(self._t, self._q.copy(), self._qd.copy(), w)

    def loop_timing(self, last: int = 2000) -> LoopTiming | None:
        """The loop's delays measured over the last ``last`` cycles that carried a command computed after a read
        (None before any): see :class:`LoopTiming`. The encoders' age counts half a drive period (the state was
        sampled at the drive's last loop tick), the command's delay the other half (it acts from the next)."""
        st = self.stats
        n = min(last, len(st.command_delay_s), len(st.encoder_age_s))
        if n == 0:
            return None
        enc = np.asarray(st.encoder_age_s[-n:])
        cmd = np.asarray(st.command_delay_s[-n:])
        ages = np.asarray(st.sensor_age_s[-last:]) if st.sensor_age_s else np.zeros(1)
        total = enc + cmd
        return LoopTiming(
            rate=1.0 / self.dt,
            encoder_delay=float(np.median(enc)),
            sensor_delay=float(np.median(ages)),
            command_delay=float(np.median(cmd)),
            jitter=float(np.percentile(total, 90) - np.percentile(total, 10)),
            cycle=self.cycle,
            samples=n,
        )

    @property
    def current(self) -> FloatArray:
        """Measured motor currents (A) of the last cycle."""
        return self._current.copy()

    @property
    def mode(self) -> Mode:
        return self._mode

    # --- commands -------------------------------------------------------------------------------------------
    def _hold_words(self, cw: int = Controlword.ENABLE_OPERATION_CMD) -> list[list[int]]:
        pos = [s.position_to_raw(q) for s, q in zip(self.scaling, self._q_ref, strict=True)]
        return self._words(cw, pos, [0] * 6, [0] * 6)

    def write(self, command: Command) -> None:
        """Check and clip the command (see the module docstring), then send it at once (read-write cycle) or queue
        it for the next tick's exchange (fc23). Ends the holding between loops: from the first command of a loop
        on, the caller's steps drive the arm."""
        if not self._enabled:
            raise HardwareError("the robot is not active (activate() it first)")
        self._end_holding(self._tick + 1)
        v = np.asarray(command.value, dtype=np.float64)
        if v.shape != (6,):
            raise ValueError(f"command needs 6 joint values, got shape {v.shape}")
        ff = None if command.qd_ref is None else np.asarray(command.qd_ref, dtype=np.float64)
        if not np.all(np.isfinite(v)) or (ff is not None and (ff.shape != (6,) or not np.all(np.isfinite(ff)))):
            self.estop("non-finite command from the controller")
            raise ValueError("command contains NaN or infinite values (emergency stop engaged)")
        if self.estop_reason is not None:
            self.stats.ignored_commands += 1
            return
        if command.mode not in _MODES:
            raise ValueError(f"unsupported command mode {command.mode}")
        sat = self.saturation
        zeros = [0] * 6
        pos_raw = [s.position_to_raw(q) for s, q in zip(self.scaling, self._q, strict=True)]
        if command.mode == Mode.POSITION:
            lo, hi = self.lower + self.position_margin, self.upper - self.position_margin
            q = np.clip(v, lo, hi)
            sat.position += q != v
            # the reference moves at most at the velocity limit over the time since the last position command
            # (a bus slower than the control period must not slow the arm down further), at least one period
            # and at most four (no jump after a pause: the drives' following error would trip)
            now = time.monotonic()
            span = self.dt if self._last_position is None else min(max(now - self._last_position, self.dt), 4 * self.dt)
            self._last_position = now
            step_max = self.vmax * span
            dq = q - self._q_ref
            step = np.clip(dq, -step_max, step_max)
            sat.velocity += step != dq
            q_cmd = self._q_ref + step
            qd = (q_cmd - self._q_ref) / span if ff is None else np.clip(ff, -self.vmax, self.vmax)
            if ff is not None:
                sat.velocity += qd != ff
            self._q_ref = q_cmd
            pos = [s.position_to_raw(x) for s, x in zip(self.scaling, q_cmd, strict=True)]
            vel = [s.velocity_to_raw(x) for s, x in zip(self.scaling, qd, strict=True)]
            self._pending = self._words(Controlword.ENABLE_OPERATION_CMD, pos, vel, zeros)
        elif command.mode in (Mode.VELOCITY, Mode.VELOCITY_OPEN_LOOP):
            qd = np.clip(v, -self.vmax, self.vmax)
            sat.velocity += qd != v
            room_hi = (self.upper - self.position_margin - self._q) / self.dt
            room_lo = (self.lower + self.position_margin - self._q) / self.dt
            qd2 = np.clip(qd, np.minimum(room_lo, 0.0), np.maximum(room_hi, 0.0))
            sat.position += qd2 != qd
            self._q_ref = self._q.copy()
            vel = [s.velocity_to_raw(x) for s, x in zip(self.scaling, qd2, strict=True)]
            self._pending = self._words(Controlword.ENABLE_OPERATION_CMD, pos_raw, vel, zeros)
        else:
            tau = np.clip(v, -self.tau_max, self.tau_max)
            sat.torque += tau != v
            amps = tau / self.nm_per_amp
            cur = [regmap.to_raw(REGISTERS["target_current"], float(a)) for a in amps]
            self._q_ref = self._q.copy()
            self._pending = self._words(Controlword.ENABLE_OPERATION_CMD, pos_raw, zeros, cur)
        self._next_mode = command.mode
        self._fresh = True
        if self.cycle == "read-write":
            with self._lock:
                self._cycle("write")

    # --- the cycle ------------------------------------------------------------------------------------------
    def _safety_read(self) -> tuple[int, Transaction] | None:
        """The read-back of one drive's safety registers to add to this cycle, when one is due."""
        now = time.monotonic()
        if now < self._check_due:
            return None
        k = self._check_next
        return k, read(self.devices[k], CFG_ADDR, CFG_COUNT)

    def _check_safety(self, k: int, r: Result) -> None:
        now = time.monotonic()
        if r.status == Status.OK:
            got = list(r.values)
            if got != self.baseline[k]:
                was = regmap.unpack(self.baseline[k], CONFIG_BLOCK)
                now_v = regmap.unpack(got, CONFIG_BLOCK)
                changed = [
                    f"{n} changed from {_describe_raw(n, was[n])} to {_describe_raw(n, now_v[n])}"
                    for n in CONFIG_BLOCK
                    if was[n] != now_v[n]
                ]
                d = self.devices[k]
                self.estop(f"drive {d} ({self.desc.joints[k].name}): {', '.join(changed)} while the robot ran")
                raise SafetyRegisterError(f"emergency stop: {self.estop_reason}")
            self.stats.safety_checks += 1
            self._check_ok[k] = now
            self._check_next = (k + 1) % 6
            self._check_due = now + self.safety_check_period / 6
        elif now - self._check_ok[k] > 2 * self.safety_check_period:
            d = self.devices[k]
            why = error_for(r.status, None, exception_code=r.exception_code)
            self.estop(
                f"drive {d}'s safety registers could not be read back for {2 * self.safety_check_period:g} s ({why})"
            )
            raise SafetyRegisterError(f"emergency stop: {self.estop_reason}")

    def step(self) -> None:
        """Wait for the next tick, then exchange commands and states with every drive in one request."""
        if self._closed:
            raise HardwareError("the robot is closed")
        if not self._enabled:
            raise HardwareError("the robot is not active (activate() it first)")
        self._tick += 1
        self._end_holding(self._tick)
        due = self._t0 + self._tick * self.dt
        now = time.monotonic()
        if now < due:
            time.sleep(due - now)
        elif now > due + self.dt:
            self.stats.overruns += 1
            self._t0 = now - self._tick * self.dt  # re-anchor: do not try to catch up
        with self._lock:
            # read-write: the state only, the command went with write(); without a write since the last step (or
            # emergency-stopped: the quick stop) the drives get the pending command again with the read
            fresh_sent = self.cycle == "read-write" and self._written and self.estop_reason is None
            self._written = False
            self._cycle("read" if fresh_sent else "fc23")
        if self.min_rate > 0.0 and self.estop_reason is None:
            self._check_rate(time.monotonic())

    def _check_rate(self, now: float) -> None:
        """The loop's carried rate: the steps of the last ``rate_window`` s against ``min_rate``, once the loop
        has run that long."""
        steps = self._loop_steps
        steps.append(now)
        if self._loop_since is None:
            self._loop_since = now
        while steps[0] < now - self.rate_window:
            steps.popleft()
        if now - self._loop_since >= self.rate_window and len(steps) < self.min_rate * self.rate_window:
            carried = len(steps) / self.rate_window
            self.estop(
                f"the control loop carried {carried:.0f} cycles/s over the last {self.rate_window:g} s, under the "
                f"{self.min_rate:.0f} its {1.0 / self.dt:g} Hz controller needs (the machine or the bus starved it)"
            )
            raise LoopStarvedError(f"emergency stop: {self.estop_reason}")

    def _cycle(self, kind: str = "fc23") -> None:
        """One exchange with every drive (the caller holds the bus lock), ``kind`` "fc23" (the pending command,
        or the quick stop while emergency-stopped, with the mode it needs, and the states), "read" (the states)
        or "write" (the pending command and its mode; nothing while emergency-stopped: the next step sends the
        quick stop); a safety read-back when one is due (with the states); then the supervision."""
        extra: list[Transaction] = []
        if self.estop_reason is not None:
            if kind == "write":
                return
            kind = "fc23"
            words = self._hold_words(Controlword.QUICK_STOP_CMD)
        else:
            words = self._pending
            nm = self._next_mode
            if nm != self._mode and kind != "read":
                extra = [write(d, MODE_ADDR, [int(_MODES[nm])]) for d in self.devices]
                self._mode = nm
        check_k = None
        if kind != "write" and self.estop_reason is None and (sr := self._safety_read()) is not None:
            check_k = sr[0]
            extra.append(sr[1])
        t0 = time.perf_counter()
        t_cycle = time.monotonic()
        if self._fail_since is None:
            deadline = self.cycle_deadline
        else:  # cycles have been failing: what is left of the budget since the first of them
            deadline = max(0.002, min(self.cycle_deadline, self._fail_since + self.budget - t_cycle))
        # a command computed after the last read goes out now
        carries = kind != "read" and self._fresh and self.estop_reason is None
        try:
            results = self._exchange_raw(words, extra, deadline=deadline, kind=kind)
        except MdportUnavailableError as exc:
            results = [Result(Status.UNREACHABLE)] * (len(extra) + 6)
            lost = "connection was lost" in str(exc) or "refused" in str(exc)
            if self._fail_since is None:
                self._fail_since = t_cycle
            spent = time.monotonic() >= self._fail_since + self.budget
            count = not (kind == "read" and self._write_failed)
            self._write_failed = self._write_failed or kind == "write"
            self._note_missed(results[len(extra) :], f"{exc}", at_once=lost or spent, reachable=False, count=count)
            return
        took = time.perf_counter() - t0
        mid = t_cycle + 0.5 * (time.monotonic() - t_cycle)  # (on average over the drives) when they were served
        drive_results = results[len(extra) :]
        if carries:
            self._fresh = False
            if self._read_at is not None:  # the loop's delays: the state's age when read, the command's since
                half = 0.5 * self.drive_period
                _keep(self.stats.encoder_age_s, max(self._read_at - self._read_state_mid, 0.0) + half)
                _keep(self.stats.command_delay_s, max(mid - self._read_at, 0.0) + half)
                self._read_at = None  # one command per read (a loop that writes without reading is not timed)
        if kind == "write":
            self._write_s += took
            failed = [k for k, r in enumerate(drive_results) if r.status != Status.OK]
            self._written = not failed  # (a failed write: the next step sends the command again, with its read)
            self._write_failed = bool(failed)
            if failed:
                self._failed_cycle(drive_results, failed, t_cycle)
            return
        _keep(self.stats.exchange_s, took + self._write_s)
        self._write_s = 0.0
        self.stats.cycles += 1
        self._t = time.monotonic() - self._t_start
        self._state_mid = mid
        failed = self._apply_states(drive_results)
        if kind == "fc23":
            self._write_failed = False
        if failed:
            # (a read that fails after a failed write: one failed cycle, counted once)
            self._failed_cycle(drive_results, failed, t_cycle, count=not (kind == "read" and self._write_failed))
        elif not self._write_failed:  # a complete cycle: the command reached every drive and every state came
            self._missed_in_row = 0
            self._fail_since = None
        if self.estop_reason is None:
            self._supervise(failed)
            if check_k is not None:
                self._check_safety(check_k, results[len(extra) - 1])

    def _failed_cycle(
        self, drive_results: Sequence[Result], failed: Sequence[int], t_cycle: float, count: bool = True
    ) -> None:
        """A cycle's exchange (started at ``t_cycle``, monotonic s) failed on the drives ``failed``: count it, and
        stop when too many failed in a row or the watchdog's budget is spent."""
        # name the drive that failed first of its own accord (not one dropped for the deadline after it)
        own = [k for k in failed if drive_results[k].status not in (Status.EXPIRED, Status.SKIPPED)]
        k = (own or list(failed))[0]
        r = drive_results[k]
        why = f"drive {self.devices[k]}: {error_for(r.status, None, exception_code=r.exception_code)}"
        if self._fail_since is None:
            self._fail_since = t_cycle
        spent = time.monotonic() >= self._fail_since + self.budget
        if spent:
            why = f"no complete cycle for {self.budget * 1e3:.0f} ms, the drives' watchdog is near ({why})"
        self._note_missed(drive_results, why, at_once=spent, count=count)

    def _note_missed(
        self, results: Sequence[Result], why: str, at_once: bool = False, reachable: bool = True, count: bool = True
    ) -> None:
        if count:
            self.stats.missed += 1
            self._missed_in_row += 1
        if self.estop_reason is None and (at_once or self._missed_in_row >= self.max_missed):
            n = self._missed_in_row
            # without mdport there is nobody to send the quick stop to: the drives' watchdogs stop them
            self.estop(why if at_once else f"{n} cycles in a row failed ({why})", send=reachable)
            raise EmergencyStopError(f"emergency stop: {self.estop_reason}")

    def exchange_time(self) -> float:
        """Seconds the last :meth:`step` spent on its exchange with the drives (the control loop's timing hook)."""
        ex = self.stats.exchange_s
        return ex[-1] if ex else 0.0

    def _supervise(self, failed: Sequence[int]) -> None:
        for k in range(6):
            if k in failed:
                continue
            st = Statusword.state_of(self._status[k])
            if st in (State.FAULT, State.FAULT_REACTION_ACTIVE):
                what = f"drive {self.devices[k]} ({self.desc.joints[k].name}) faulted"
                self.estop(what)  # the quick stop to the others first; then one quick look at the fault
                self.estop_reason = f"{what}: {self._fault_detail(k, wait=self.cycle_deadline, attempts=1)}"
                raise DriveFaultError(f"emergency stop: {self.estop_reason}")
            if st != State.OPERATION_ENABLED:
                self.estop(f"drive {self.devices[k]} ({self.desc.joints[k].name}) left operation: '{st.value}'")
                raise EmergencyStopError(f"emergency stop: {self.estop_reason}")
        tol = self.limit_tolerance
        out = (self._q < self.lower - tol) | (self._q > self.upper + tol)
        if out.any():
            k = int(np.argmax(out))
            self.estop(
                f"joint {k + 1} ({self.desc.joints[k].name}) at {self._q[k]:.4f} rad is outside its limits "
                f"[{self.lower[k]:.4f}, {self.upper[k]:.4f}]"
            )
            raise EmergencyStopError(f"emergency stop: {self.estop_reason}")
        fast = np.abs(self._qd) > 1.5 * self.desc.velocity_limits
        if fast.any():
            k = int(np.argmax(fast))
            self.estop(
                f"joint {k + 1} ({self.desc.joints[k].name}) runs at {self._qd[k]:.3f} rad/s, over 1.5x its limit"
            )
            raise EmergencyStopError(f"emergency stop: {self.estop_reason}")

    def _fault_detail(self, k: int, wait: float | None = None, attempts: int = 3) -> str:
        try:
            w = self._run([read(self.devices[k], DIAG_ADDR, DIAG_COUNT)], "reading the fault", attempts, wait)[0]
        except HardwareError as exc:
            return f"(fault details unreadable: {exc})"
        d = regmap.unpack(w, regmap.DIAGNOSTIC_BLOCK)
        return f"{FaultBits(d['fault_bits']).describe()} (error code {d['error_code']:#06x})"

    # --- emergency stop -------------------------------------------------------------------------------------
    def estop(self, reason: str = "requested", *, send: bool = True) -> None:
        """Emergency stop: a quick stop to every drive now (one priority request), quick stop in every later
        cycle, commands ignored. If mdport is gone, the drives' watchdogs stop them and their brakes hold."""
        if self.estop_reason is None:
            self.estop_reason = reason
        if not self._enabled or not send:
            return
        txns = [write(d, CONTROLWORD_ADDR, [Controlword.QUICK_STOP_CMD]) for d in self.devices]
        with self._lock, contextlib.suppress(MdportError):
            self.client.transact(txns, priority=True, reply_timeout=self.cycle_deadline, timeout=self.cycle_timeout)

    def reset_estop(self) -> None:
        """Leave the emergency stop: re-enable every drive holding its present position."""
        with self._lock:  # no hold cycle between clearing the stop and re-enabling
            self._holding = False
            self.estop_reason = None
            self._missed_in_row = 0
            self._holder_error = None
        self.activate()

    @property
    def estopped(self) -> bool:
        return self.estop_reason is not None

    # --- deactivate and close -------------------------------------------------------------------------------
    def deactivate(self) -> None:
        """Quick stop (brake to rest under power), then switch every motor off so the holding brakes of the
        gravity-loaded joints engage (unless ``hold_on_close``: the drives stay in quick stop, holding under
        power). Quick and quiet when mdport is gone: the drives' watchdog does the same on its own."""
        with self._lock:
            self._holding = False
            if not self._enabled:
                return
            self._enabled = False
        wait = min(self.reply_timeout, 0.5)
        try:
            self._exchange_raw(self._hold_words(Controlword.QUICK_STOP_CMD), (), deadline=wait)
            time.sleep(0.05)
            if not self.hold_on_close:
                self._exchange_raw(self._hold_words(Controlword.DISABLE_VOLTAGE), (), deadline=wait)
        except MdportError:
            pass

    def _release(self) -> None:
        if self._own_client:
            self.client.close()

    def close(self) -> None:
        """:meth:`deactivate`, then release the client. What the robot found while it held the arm after the
        last loop (a drive fault, mdport lost: the arm was emergency-stopped) is raised here, after the shut-down:
        a task that ends normally must not report success then."""
        if self._closed:
            return
        try:
            self.deactivate()
        finally:
            with self._lock:
                self._closed = True
                self._holder_wake.notify_all()
                err, self._holder_error = self._holder_error, None
            if self._holder is not None and self._holder is not threading.current_thread():
                self._holder.join(timeout=2.0)
            self._release()
            if self._restore_priority is not None:
                self._restore_priority()
                self._restore_priority = None
        if err is not None:
            raise err


def carried_rate(robot: HardwareRobot, seconds: float, warmup: int = 5) -> tuple[float, list[float]]:
    """How fast the bus cycles: ``robot`` holds the arm where it stands as fast as it can cycle, ``warmup``
    cycles and then ``seconds``; returns the full cycles per second and those cycles' exchange times (s)."""
    for _ in range(warmup):
        robot.write(Command.position(robot.read().q))
        robot.step()
    n0, t0 = robot.stats.cycles, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        robot.write(Command.position(robot.read().q))
        robot.step()
    n = robot.stats.cycles - n0
    return n / (time.perf_counter() - t0), list(robot.stats.exchange_s[-n:]) if n else []


def open_robot(mdport: str | None, arm: Arm | None = None, **kwargs: Any) -> HardwareRobot:
    """A :class:`HardwareRobot` on ``mdport`` (endpoint), configured and active, holding still; the entry point
    for ``itech-arm sim track --backend hardware --mdport ENDPOINT``."""
    robot = HardwareRobot(mdport, arm if arm is not None else Arm.default(), **kwargs)
    try:
        return robot.configure().activate()
    except BaseException:
        robot.close()
        raise


def drive_status(client: MdportClient, devices: Sequence[int], wait: float = 3.0) -> list[dict[str, Any]]:
    """Identity, state, mode, faults and measurements of each drive, in joint units (``driver status``): one
    request for every drive, answered within ``wait`` s. A drive that fails has ``error`` (its message)."""
    mode_addr = REGISTERS["modes_of_operation_display"].address
    per = 4
    txns: list[Transaction] = []
    for d in devices:
        txns += [
            read(d, ID_ADDR, ID_COUNT),
            read(d, CFG_ADDR, CFG_COUNT),
            read(d, mode_addr, 1),
            read(d, STATE_ADDR, STATE_COUNT + DIAG_COUNT),
        ]
    out: list[dict[str, Any]] = []
    for k in range(0, len(txns), 60):  # a request holds at most 64 transactions
        chunk = txns[k : k + 60]
        results = client.transact(chunk, reply_timeout=wait)
        for j in range(0, len(chunk), per):
            d = chunk[j].device
            try:
                w = check(results[j : j + per], chunk[j : j + per])
            except MdportError as exc:
                out.append({"device": d, "error": str(exc)})
                continue
            ident = regmap.unpack(w[0], IDENTITY_BLOCK)
            cfg = regmap.unpack(w[1], CONFIG_BLOCK)
            st = regmap.unpack(w[3], STATE_BLOCK + regmap.DIAGNOSTIC_BLOCK)
            sc = JointScaling.from_registers(cfg)
            mode = regmap.decode(REGISTERS["modes_of_operation_display"], w[2])
            out.append(
                {
                    "device": d,
                    "device_type": ident["device_type"],
                    "firmware": f"{ident['firmware_version'] >> 8}.{ident['firmware_version'] & 0xFF}",
                    "state": Statusword.state_of(st["statusword"]).value,
                    "statusword": st["statusword"],
                    "mode": mode,
                    "q": sc.position_from_raw(st["position_actual"]),
                    "qd": sc.velocity_from_raw(st["velocity_actual"]),
                    "current": regmap.from_raw(REGISTERS["current_actual"], st["current_actual"]),
                    "faults": FaultBits(st["fault_bits"]).describe(),
                    "error_code": st["error_code"],
                    "bus_voltage": regmap.from_raw(REGISTERS["bus_voltage"], st["bus_voltage"]),
                    "watchdog_ms": cfg["watchdog_timeout"],
                }
            )
    return out
