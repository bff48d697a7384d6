"""One way to get a robot: the factory every task opens its arm through, above both backends.

A task says what world it needs (the plate, its motion, where the arm starts, the control rate, the bus) and
the :class:`Backend` decides what answers:

* ``sim`` (default): :class:`~itech_arm.sim.SimRobot`, the arm ``truth`` (default: the controller's own
  description) with realistic sensing (quantised encoders, the drive's velocity estimate, a wrist sensor with
  offset, drift and noise), or exact sensing with ``ideal``; behind the bus model (:class:`~itech_arm.sim.bus.Bus`)
  when the task's timing has a slower rate or delays.
* ``hardware``: :class:`~itech_arm.hardware.HardwareRobot` on the mdport gatekeeper at ``mdport`` (the real arm,
  or the emulated drives of ``driver-sim``), its wrist sensor the ATI Net F/T at ``ft`` (``udp://HOST[:PORT]``).
  The arm is never teleported: it is moved to the task's start pose first (:func:`move_to`, a rest-to-rest
  quintic at :data:`APPROACH_SPEED`), and it starts at rest whatever the task asked for. The plate, its motion
  and the bus are the real ones; there is no simulator, so no truth (:attr:`Opened.sim` is None): tasks then
  report what the sensors saw and list what is missing (:data:`MISSING_ON_HARDWARE`).
* ``hil``: the hardware path end to end on a simulated arm: :class:`~itech_arm.run.hil_stack.HilStack` (a
  socat pty, ``driver-sim --plant scene`` behind the six emulated drives on a paced line, mdport, the plant's
  Net F/T stream), started on first use. The task runs exactly as on ``hardware``; before it the plant is loaded
  with the task's world (plate, motion, start pose, seed, sensing, and while teaching the virtual operator's
  plan), and its scenario starts when the task's clock does. When the robot closes, the plant's truth log
  (contact force, plate, true pose) is read back and lined up with the task's clock (:class:`HilTruth`), so the
  task's evaluation has the simulator's truth, as with ``sim``.

Whatever answers, the wrist sensor is tared first (:func:`~itech_arm.run.tare.tare`, the pen free) unless the
task says it does not read the sensor, and the task gets an :class:`Opened`: the robot the loop runs on, the
simulator where there is one (for the task's evaluation and its virtual operator only), and the tare.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlparse

import numpy as np
from numpy.typing import ArrayLike, NDArray

from itech_arm.arm import Arm
from itech_arm.control.compensation import normal_forces
from itech_arm.robot import Command, Robot
from itech_arm.run.loop import Log
from itech_arm.run.tare import TARE_S, Tared, TareResult, tare
from itech_arm.sim import PlateMotion, SceneConfig, Sensing, SimRobot
from itech_arm.sim.bus import Bus, BusTiming
from itech_arm.sim.current import CurrentSensing, CurrentSensor
from itech_arm.sim.robot import FILTER_HZ

if TYPE_CHECKING:
    from itech_arm.hardware.robot import HardwareRobot, LoopTiming
    from itech_arm.run.hil_stack import HilStack

FloatArray = NDArray[np.float64]
KINDS = ("sim", "hardware", "hil")
APPROACH_SPEED = 0.25  # rad/s: the fastest joint's mean speed on the move to a task's start pose (hardware)
# the simulator's truth that a real arm does not have (what a task's figures fall back on: the sensors)
MISSING_ON_HARDWARE = {
    "contact_force": "the true pen-plate contact force (force figures are the wrist sensor's, the pen's weight "
    "removed, along the plate normal)",
    "plate": "the plate's true position and motion (the plate_y column is 0)",
    "tool_pose": "the true tool pose (positions are the encoders through the model's kinematics)",
    "operator": "the operator's intent (a person guides the arm; no plan to compare with)",
}


# the Net F/T's own low-pass (the realistic simulated sensor's 52 Hz, first order): its lag, which the robot adds
# to the age of every reading [ASSUMED for a real sensor: set its filter to match, or pass its own lag]
SENSOR_LAG = 1.0 / (2.0 * math.pi * FILTER_HZ)
WATCHDOG_PERIODS = 50.0  # the longest drive watchdog a task accepts: this many control periods (at least 0.25 s)


def accepted_watchdog(hz: float) -> float:
    """The longest drive watchdog (s) a task at ``hz`` accepts: :data:`WATCHDOG_PERIODS` control periods, at least
    0.25 s (generous enough for a loaded PC, still a fraction of a second).

    >>> accepted_watchdog(100.0), accepted_watchdog(125.0), accepted_watchdog(1000.0)
    (0.5, 0.4, 0.25)
    """
    return max(0.25, WATCHDOG_PERIODS / hz)


CARRIED_FRACTION = 0.5  # a task is refused when the bus carries less than this fraction of its control rate
# the read-write cycle is used where its two exchanges (the read, then the write) take at most this fraction of
# the control period (a late tick is made up by the next); else the fc23 cycle. Through the hil stack at 100 Hz
# (stop 28) the applies on read-write (7 ms from state to action) met every target in four of five (the fifth, at
# load 2-4: a 10.5 N first touch), those on fc23 (12 ms) in none of seven (first touches 10.3-12.9 N, below the
# least peak at that reaction); at 0.9 the held exchanges' 9-10 ms sent seven applies of twelve to fc23
READ_WRITE_SHARE = 1.0
CYCLE_CHOICES = ("auto", "read-write", "fc23")
DELAY_CHOICES = ("measured", "none")
HELD_CYCLES = 8  # hold cycles the bus check looks at before the move (at most HELD_S)
HELD_S = 0.5


class BusTooSlowError(OSError):
    """The bus carries fewer control cycles per second than the task's control rate can live with."""


@dataclass(frozen=True)
class Backend:
    """Where a task's robot comes from (see the module docstring): the kind, exact sensing (``ideal``, the
    simulator only) and the simulated arm (``truth``; None: the controller's own description).

    >>> Backend().describe(), Backend(ideal=True).describe()
    ('simulator, realistic sensing', 'simulator, ideal sensing')
    """

    kind: str = "sim"
    ideal: bool = False
    truth: Arm | None = None
    mdport: str | None = None
    ft: str | None = None
    hil: HilStack | None = None
    cycle: str = "auto"  # hardware and hil: the robot's cycle ("auto": read-write where the line carries it)
    delays: str = "measured"  # hardware and hil: what the controllers are told of the loop's delays ("none")

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown backend {self.kind!r}; choose one of {', '.join(KINDS)}")
        if self.cycle not in CYCLE_CHOICES or self.delays not in DELAY_CHOICES:
            raise ValueError(f"cycle: one of {', '.join(CYCLE_CHOICES)}; delays: one of {', '.join(DELAY_CHOICES)}")
        if self.kind == "sim" and (self.cycle != "auto" or self.delays != "measured"):
            raise ValueError(
                "the bus cycle and the measured delays are the hardware's (the simulator's: --command-delay)"
            )
        if self.kind == "hil":
            if self.hil is None:
                raise ValueError("the hil backend needs its stack (HilStack)")
            if self.truth is not None or self.mdport is not None or self.ft is not None:
                raise ValueError(
                    "the hil stack brings its own mdport and wrist sensor, and its simulated arm is the stack's "
                    "(HilLine.truth)"
                )
        elif self.hil is not None:
            raise ValueError("a hil stack is for the hil backend")
        if self.kind == "hardware":
            if self.ideal or self.truth is not None:
                raise ValueError("ideal sensing and a simulated arm's truth are the simulator's, not the hardware's")
            if self.ft is not None:
                parse_ft_url(self.ft)
        elif self.mdport is not None or self.ft is not None:
            raise ValueError("an mdport endpoint and a Net F/T address are for the hardware backend")

    @property
    def simulated(self) -> bool:
        """The backend has a simulator in this process (and its truth) behind it."""
        return self.kind == "sim"

    def with_truth(self, truth: Arm | None) -> Backend:
        """The simulator running ``truth`` as the simulated arm; the hardware as it is (its arm is the truth)."""
        return replace(self, truth=truth) if self.simulated else self

    def without_sensor(self) -> Backend:
        """The same backend for a task that never reads the wrist sensor (no Net F/T needed)."""
        return replace(self, ft=None)

    def sensing(self) -> Sensing:
        """The simulator's sensing: realistic, or exact with ``ideal``."""
        return Sensing.ideal() if self.ideal else Sensing()

    def current_sensing(self, sensing: CurrentSensing) -> CurrentSensing:
        """The drivers' current sensing a task asked for, or none at all with ``ideal``."""
        return CurrentSensing(noise=0.0, lsb=0.0) if self.ideal else sensing

    def simulated_arm(self, arm: Arm) -> Arm:
        """The arm the simulator runs: ``truth``, else the controller's ``arm``."""
        return self.truth if self.truth is not None else arm

    def describe(self) -> str:
        """One line for reports."""
        if self.kind == "hil":
            assert self.hil is not None
            return f"hardware in the loop: {self.hil.line.describe()}, {'ideal' if self.ideal else 'realistic'} sensing"
        if self.kind == "hardware":
            return f"hardware: mdport {self.mdport or '(default endpoint)'}, wrist sensor {self.ft or 'none'}"
        where = "simulator" + (f" of {self.truth.description.source}" if self.truth is not None else "")
        return f"{where}, {'ideal' if self.ideal else 'realistic'} sensing"

    def as_dict(self) -> dict[str, Any]:
        """For run records."""
        if self.kind == "hil":
            assert self.hil is not None
            return {
                "kind": self.kind,
                "sensing": "ideal" if self.ideal else "realistic",
                "line": self.hil.line.as_dict(),
                "cycle": self.cycle,
                "delays": self.delays,
            }
        if self.kind == "hardware":
            return {"kind": self.kind, "mdport": self.mdport, "ft": self.ft, "cycle": self.cycle, "delays": self.delays}
        return {
            "kind": self.kind,
            "sensing": "ideal" if self.ideal else "realistic",
            "truth": self.truth.description.source if self.truth is not None else None,
        }


@dataclass
class Opened:
    """What :func:`open_robot` gives a task: ``robot`` (the loop runs on it), the simulator behind it (None on
    a real arm; evaluation and the virtual operator only) and the tare taken (None without one)."""

    robot: Robot
    sim: SimRobot | None
    tare: TareResult | None
    sensor: Any = None  # the Net F/T client (hardware), closed with the robot
    hil: HilTruth | None = None  # the hardware-in-the-loop plant's truth, read back when the robot closes
    # hardware: the loop's timing the robot measured while it moved to the start pose and tared (None in the
    # simulator); ``timing`` is it as the bus timing the controllers are told (None: told nothing)
    loop: LoopTiming | None = None
    timing: BusTiming | None = None
    delay_mark: int = 0  # the robot's delay samples before the task's loop (its line figures count the rest)

    def close(self) -> None:
        """Release the robot (on hardware: hold, then brakes) and the sensor's stream; with a hardware-in-the-loop
        plant, then read back its truth log."""
        try:
            self.robot.close()
        except BaseException:
            self._close_rest(quiet=True)  # the robot's error (an emergency stop, Ctrl-C) is the one to report
            raise
        self._close_rest(quiet=False)

    def _close_rest(self, *, quiet: bool) -> None:
        try:
            if self.sensor is not None:
                self.sensor.close()
        finally:
            if self.hil is not None:
                if quiet:
                    with contextlib.suppress(Exception):
                        self.hil.collect()
                else:
                    self.hil.collect()

    def __enter__(self) -> Opened:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def has_truth(self) -> bool:
        """A simulator's truth is there for the task's evaluation (in this process, or the hil plant's)."""
        return self.sim is not None or self.hil is not None

    def missing(self, *what: str) -> dict[str, str]:
        """The truth a task's evaluation would use that this backend lacks (empty with a simulator): the
        entries of :data:`MISSING_ON_HARDWARE` named in ``what``."""
        return {} if self.has_truth else {w: MISSING_ON_HARDWARE[w] for w in what}

    def line_figures(self) -> dict[str, Any] | None:
        """On hardware (and hil), what the bus carried: the control rate asked (Hz), the cycles the robot ran
        (its own hold cycles apart), the exchange times' median and 99th percentile (ms) and the cycles with a
        failed transaction, the loop's delays measured over the task's cycles (``timing``) beside those its
        controllers were told (``told``, from the move and the tare; None: told nothing); None in the simulator."""
        inner = self.robot.inner if isinstance(self.robot, Tared) else self.robot
        stats = getattr(inner, "stats", None)
        if stats is None or not hasattr(stats, "exchange_s"):
            return None
        ex = np.sort(np.asarray(stats.exchange_s, dtype=np.float64)) * 1e3
        pick = (lambda q: float(ex[min(int(q * len(ex)), len(ex) - 1)])) if len(ex) else (lambda q: None)
        figures: dict[str, Any] = {
            "asked_hz": 1.0 / self.robot.dt,
            "cycles": int(stats.cycles - stats.idle_cycles),
            "hold_cycles": int(stats.idle_cycles),
            "missed_cycles": int(stats.missed),
            "overruns": int(stats.overruns),
            "exchange_ms_median": pick(0.5),
            "exchange_ms_p99": pick(0.99),
        }
        measured = getattr(inner, "loop_timing", None)
        since = len(getattr(stats, "command_delay_s", ())) - self.delay_mark  # the task's own cycles
        run_timing = measured(last=since) if measured is not None and since > 0 else None
        if run_timing is not None:  # the delays over the task's own cycles, and what the controllers were told
            figures["timing"] = run_timing.as_dict()
            figures["told"] = self.timing.as_dict() if self.timing is not None else None
        if self.hil is not None:  # how far the plant's clock fell behind the host's over the run
            figures["plant_clock_lag_ms"] = self.hil.drift_ms
        return figures

    def torque_sensor(self, arm: Arm, sensing: CurrentSensing, seed: int = 0) -> Callable[[FloatArray], FloatArray]:
        """The drivers' report of the joint torques (Nm) applied for the last command (``measure(tau)``, as
        :class:`~itech_arm.control.one_stage.ObserverGuidance` and the collision monitor take it): in the
        simulator :class:`~itech_arm.sim.current.CurrentSensor` of the simulated arm with ``sensing``; on hardware
        the drives' ``current_actual`` of the last cycle times ``k_t`` and the gear ratio of ``arm``."""
        if self.sim is not None:
            return CurrentSensor(self.sim.arm.description, sensing, seed=seed).measure
        robot = self.robot
        gain = np.array([j.actuator.torque_constant * j.actuator.ratio for j in arm.description.joints])

        def measure(_tau: FloatArray) -> FloatArray:
            return np.asarray(robot.current * gain, dtype=np.float64)  # type: ignore[attr-defined]

        return measure

    def sensed_truth(self, arm: Arm, log: Log, normal: ArrayLike) -> None:
        """Without a simulator, put the wrist sensor's normal force (the pen's weight removed, along ``normal``,
        :func:`~itech_arm.control.compensation.normal_forces`) where the log keeps the true contact force, so the
        task's figures are what the sensor saw (its :meth:`missing` says so); with a hardware-in-the-loop plant,
        its truth (:meth:`HilTruth.fill`); with a simulator in this process, nothing changes."""
        if self.hil is not None:
            self.hil.fill(log)
            return
        if self.sim is not None or log.n == 0:
            return
        k = log.n
        log.contact_force[:k] = normal_forces(arm, log.q[:k], log.wrench[:k], np.asarray(normal, dtype=np.float64))


def open_robot(
    backend: Backend | None,
    arm: Arm,
    scene: SceneConfig,
    *,
    rate: float,
    q0: ArrayLike,
    qd0: ArrayLike | None = None,
    plate_motion: PlateMotion | None = None,
    seed: int = 0,
    bus: BusTiming | None = None,
    physics_rate: float | None = None,
    sense_wrench: bool = True,
    payload_kg: float = 0.0,
    move: bool = True,
    operator: dict[str, Any] | None = None,
    label: str = "run",
) -> Opened:
    """The robot a task runs on: the world ``scene`` (its plate moving by ``plate_motion``) with the arm at
    ``q0`` (rad; moving at ``qd0``), controlled at ``rate`` Hz, or at the rate of ``bus`` with its delays; the
    simulator steps at ``physics_rate`` (default ``rate``). With ``sense_wrench`` the wrist sensor is tared
    before the task's clock starts, with the tool's weight of ``arm`` (the controller's model) and
    ``payload_kg``. On hardware the arm is first moved to ``q0`` (unless not ``move``: the task plans from where
    it stands) and starts at rest; ``qd0``, ``plate_motion``, ``seed`` and ``physics_rate`` are the simulator's.
    ``operator`` (hil only: the scenario's ``{"plan": FILE, "hand": {...}}``) puts the virtual operator in the
    plant; ``label`` names the run's truth log there."""
    backend = backend or Backend()
    if backend.kind == "hil":
        return _open_hil(
            backend, arm, scene, rate=rate, q0=q0, plate_motion=plate_motion, seed=seed, bus=bus,
            sense_wrench=sense_wrench, payload_kg=payload_kg, operator=operator, label=label,
        )  # fmt: skip
    if backend.kind == "hardware":
        return _open_hardware(
            backend, arm, rate=rate, q0=q0 if move else None, bus=bus, sense_wrench=sense_wrench, payload_kg=payload_kg
        )
    physics = physics_rate or rate
    sim = SimRobot(
        backend.simulated_arm(arm),
        scene,
        control_rate=physics,
        plate_motion=plate_motion,
        q0=q0,
        seed=seed,
        sensing=backend.sensing(),
        start=-TARE_S if sense_wrench else 0.0,
    )
    if qd0 is not None:
        sim.reset(q0, qd0, start=-TARE_S if sense_wrench else 0.0)
    direct = bus is None or (bus.ideal and abs(sim.dt * bus.rate - 1.0) < 1e-9)
    robot: Robot = sim if direct or bus is None else Bus(sim, bus)
    if not sense_wrench:
        return Opened(robot, sim, None)
    tared = tare(robot, arm, payload_kg=payload_kg)
    return Opened(tared, sim, tared.tare)


def parse_ft_url(url: str) -> tuple[str, int]:
    """``udp://HOST[:PORT]`` -> (host, port); the Net F/T's RDT port 49152 by default.

    >>> parse_ft_url("udp://192.168.1.1"), parse_ft_url("udp://127.0.0.1:5000")
    (('192.168.1.1', 49152), ('127.0.0.1', 5000))
    """
    u = urlparse(url)
    try:
        port = u.port
    except ValueError:
        port = -1
    if u.scheme != "udp" or not u.hostname or port == -1:
        raise ValueError(f"F/T sensor address {url!r}: expected udp://HOST[:PORT]")
    return u.hostname, port or 49152


def open_wrench_source(url: str, *, bias: bool = False) -> Any:
    """The Net F/T client streaming from ``url`` (``udp://HOST[:PORT]``); with ``bias`` its software bias is
    taken at once (the sensor unloaded). Tasks leave it unbiased and :func:`~itech_arm.run.tare.tare` it."""
    from itech_arm.hardware.netft import NetFT

    host, port = parse_ft_url(url)
    ft = NetFT(host, port)
    try:
        ft.start()
        ft.next(timeout=2.0)  # streaming: fail here, with the address, rather than in the first tick
        if bias:
            ft.bias()
    except BaseException:
        ft.close()
        raise
    return ft


def move_to(robot: Robot, q: ArrayLike, speed: float = APPROACH_SPEED) -> float:
    """Move ``robot`` from where its encoders say it is to ``q`` (rad) and come to rest there: a rest-to-rest
    quintic under joint position control, the slowest joint setting the time (the fastest joint's mean speed
    ``speed`` rad/s, at least 0.5 s), then a quarter second's hold. Returns the move's duration (s).

    >>> from itech_arm.sim import SimRobot, SceneConfig
    >>> sim = SimRobot(Arm.default(), SceneConfig(plate=None))
    >>> T = move_to(sim, sim.arm.home + 0.1)
    >>> round(T, 2), bool(np.abs(sim.read().q - (sim.arm.home + 0.1)).max() < 2e-3)
    (0.5, True)
    """
    from itech_arm.trajectory.profiles import quintic

    q1 = np.asarray(q, dtype=np.float64)
    q0 = robot.read().q.copy()
    T = max(0.5, float(np.abs(q1 - q0).max()) / speed)
    n = int(math.ceil(T / robot.dt))
    hold = int(math.ceil(0.25 / robot.dt))
    for k in range(1, n + hold + 1):
        qk, qdk, _ = quintic(q0, q1, T, min(k * robot.dt, T))
        robot.read()  # (as a control loop does: a real arm times its loop's delays on the move)
        robot.write(Command.position(qk, qdk))
        robot.step()
    robot.idle()
    return T


def held_rate(robot: HardwareRobot, cycles: int = HELD_CYCLES, seconds: float = HELD_S) -> float:
    """The control cycles per second the bus carries, from the hold cycles a just activated
    :class:`~itech_arm.hardware.HardwareRobot` sends itself (one every period, back to back when the bus is slower):
    waits for ``cycles`` of them, at most ``seconds``. The period of a cycle is the longer of the control period
    and the cycle's exchange, their median taken: one slow cycle (the machine busy for a moment) does not make a
    bus that carries the rate look slow. With fewer than 3 cycles in ``seconds``, what came in that time.

    A task is refused on this before the arm moves: a bus that cannot carry its rate is not used for seconds of
    back-to-back cycles first (a move and a tare), where a hiccup of the line (a late answer, a failed try's quiet
    wait) leaves no period's slack and the emergency stop would trip before the check could refuse."""
    stats = robot.stats
    n0, t0 = stats.idle_cycles, time.monotonic()
    end = t0 + seconds
    while stats.idle_cycles - n0 < cycles and time.monotonic() < end and robot.holding and not robot.estopped:
        time.sleep(0.005)
    n, wall = stats.idle_cycles - n0, time.monotonic() - t0
    exchanges = list(stats.exchange_s[-n:]) if n > 0 else []  # (the hold cycles: nothing else ran meanwhile)
    if n < 3 or len(exchanges) < 3:
        return n / wall if wall > 0.0 else math.inf
    return 1.0 / max(float(robot.dt), float(np.median(exchanges)))


def _too_slow(carried: float, when: str, hz: float) -> BusTooSlowError:
    return BusTooSlowError(
        f"the bus carried {carried:.0f} control cycles/s {when}; this task runs at {hz:g} Hz and its "
        f"controller's gains assume that period (it needs at least {CARRIED_FRACTION * hz:.0f}): run it at a rate "
        "the bus carries, or make the bus carry more (docs/hardware.md: fewer registers per cycle, a shorter "
        "silent gap, a second line)"
    )


def _open_hardware(
    backend: Backend,
    arm: Arm,
    *,
    rate: float,
    q0: ArrayLike | None,
    bus: BusTiming | None,
    sense_wrench: bool,
    payload_kg: float,
    bus_timeout: float | None = None,
    sensor_lag: float = SENSOR_LAG,
) -> Opened:
    """:func:`open_robot` on the real arm (or the emulated drives): see the module docstring; ``bus_timeout``
    (s): each drive transaction's own timeout (None: the robot's default); ``sensor_lag`` (s): the wrist sensor's
    own delay (its filter's)."""
    from itech_arm.hardware import open_robot as open_hardware
    from itech_arm.run.warmup import load_kernels

    if bus is not None and not (bus.ft_delay == 0.0 and bus.command_delay == 0.0 and bus.jitter == 0.0):
        raise ValueError("bus delays and jitter are the simulator's model of a bus; on hardware the real bus sets them")
    hz = bus.rate if bus is not None else rate
    if sense_wrench and backend.ft is None:
        raise ValueError("this task reads the wrist sensor: give the Net F/T's address (--ft udp://HOST[:PORT])")
    # before the drives are commissioned: on a fresh install a controller's first tick would compile its kernels
    # for seconds, past the drives' watchdog (run/warmup.py)
    load_kernels(arm)
    ft = open_wrench_source(backend.ft) if sense_wrench and backend.ft is not None else None
    try:
        extra: dict[str, Any] = {} if bus_timeout is None else {"bus_timeout": bus_timeout}
        robot = open_hardware(
            backend.mdport, arm, dt=1.0 / hz, wrench_source=ft, watchdog=accepted_watchdog(hz),
            cycle="fc23" if backend.cycle == "fc23" else "read-write", sensor_lag=sensor_lag,
            min_rate=CARRIED_FRACTION * hz, **extra,
        )  # fmt: skip
    except BaseException:
        if ft is not None:
            ft.close()
        raise
    opened = Opened(robot, None, None, ft)
    try:
        # the bus check, first on the robot's own hold cycles (the arm still): a bus this slow moves nothing
        held = held_rate(robot)
        if backend.cycle == "auto" and robot.cycle == "read-write" and not robot.estopped:
            # the read-write cycle where its two exchanges leave the controller its share of the period
            n = min(HELD_CYCLES, len(robot.stats.exchange_s))
            both = float(np.median(robot.stats.exchange_s[-n:])) if n else math.inf
            if both > READ_WRITE_SHARE * robot.dt:
                robot.cycle = "fc23"
                held = held_rate(robot)
        if held < CARRIED_FRACTION * hz and not robot.estopped:  # (a stop while held: the move's write raises it)
            raise _too_slow(held, "while the robot held the arm before moving it", hz)
        c0, w0 = robot.stats.cycles, time.perf_counter()
        if q0 is not None:
            move_to(robot, q0)
        result = tare(robot, arm, payload_kg=payload_kg).tare if sense_wrench else None
        ran, wall = robot.stats.cycles - c0, time.perf_counter() - w0
        robot.idle()  # held by the robot itself while the task sets up its loop
        carried = ran / wall if wall > 0.0 else math.inf
        if ran >= 10 and carried < CARRIED_FRACTION * hz:
            raise _too_slow(carried, "while the arm moved to its start pose and the sensor was tared", hz)
        # the loop's timing as measured on the move and the tare: what the controllers are told, as the bus
        # model's (a delay and up to ``jitter`` more, which the controllers count at half: so the median delays
        # less half the spread, and what they count is the median)
        loop = robot.loop_timing()
        told = None
        if loop is not None and backend.delays == "measured":
            j = min(loop.jitter, 0.5)
            told = BusTiming(
                rate=hz, ft_delay=min(max(loop.sensor_delay - j / 2, 0.0), 0.5),
                command_delay=min(max(loop.command_delay - j / 2, 0.0), 0.5), jitter=j,
                encoder_delay=min(loop.encoder_delay, 0.5),
            )  # fmt: skip
        # the task's clock starts now (the tare's last tick); the drives' own clock keeps running
        tared = Tared(robot, result, t0=robot.read().t)
        mark = len(robot.stats.command_delay_s)
        return Opened(tared, None, result, ft, loop=loop, timing=told, delay_mark=mark)
    except BaseException:
        opened.close()
        raise


class HilTruth:
    """The hil plant's truth for one run: ``path`` (its log, written when the scenario stops) and how the plant's
    scenario clock maps onto the task's: the host's time ``origin`` (s, ``time.monotonic``) at the task's t = 0,
    ``start`` at the scenario's start and the plant's time then (``plant_start``). The plant's clock is the
    emulated drives' time, which leaves out the emulator's own stalls and lags when the machine falls behind, so
    the truth is lined up on the machine's clock, which every row of the log carries (:meth:`at`);
    :attr:`drift_ms` says how far the plant's clock fell behind the machine's over the run."""

    def __init__(self, stack: HilStack, path: Path, origin: float, start: float, plant_start: float) -> None:
        self.stack = stack
        self.path = path
        self.origin = origin
        self.start = start
        self.plant_start = plant_start
        self.drift_ms = 0.0
        self.columns: dict[str, FloatArray] | None = None

    def collect(self) -> None:
        """Stop the scenario, read its truth log back and measure the clocks' scale (once)."""
        if self.columns is not None:
            return
        from itech_arm.run.hil_plant import load_truth

        h0 = time.monotonic()
        reply = self.stack.ask({"cmd": "stop"})
        host = 0.5 * (h0 + time.monotonic()) - self.start
        plant = float(reply["t"]) - self.plant_start
        if host > 0.0 and plant > 0.0:
            self.drift_ms = (host - plant) * 1e3
        if not reply.get("truth"):
            raise OSError("the hardware-in-the-loop plant wrote no truth log for the run")
        self.columns = load_truth(reply["truth"])

    def scenario_time(self, t: ArrayLike) -> FloatArray:
        """The plant's scenario time (s) at the task's times ``t`` (s)."""
        return self.at(t, "t_scenario")

    def at(self, t: ArrayLike, name: str) -> FloatArray:
        """Column ``name`` of the truth at the task's times ``t`` (s): the row the plant had computed when the
        machine's clock read the task's time (each row carries that clock), linearly interpolated."""
        if self.columns is None:
            self.collect()
        assert self.columns is not None
        host = self.origin + np.asarray(t, dtype=np.float64)
        return np.interp(host, self.columns["host_t"], self.columns[name])

    def hand(self, t: ArrayLike) -> FloatArray:
        """The virtual operator's wrench on the pen (frame 0; N, Nm) at the task's times ``t``, (n, 6)."""
        names = ("hand_fx", "hand_fy", "hand_fz", "hand_tx", "hand_ty", "hand_tz")
        return np.stack([self.at(t, c) for c in names], axis=1)

    def fill(self, log: Log) -> None:
        """Put the true contact force and plate displacement at the log's ticks."""
        k = log.n
        if k == 0:
            return
        t = log.t[:k]
        log.contact_force[:k] = self.at(t, "f_contact")
        log.plate_y[:k] = self.at(t, "plate_y")


def _open_hil(
    backend: Backend,
    arm: Arm,
    scene: SceneConfig,
    *,
    rate: float,
    q0: ArrayLike,
    plate_motion: PlateMotion | None,
    seed: int,
    bus: BusTiming | None,
    sense_wrench: bool,
    payload_kg: float,
    operator: dict[str, Any] | None,
    label: str,
) -> Opened:
    """:func:`open_robot` through the hil stack: load the plant with the task's world, open the robot as on
    hardware, start the scenario on the task's clock."""
    stack = backend.hil
    assert stack is not None
    default = SceneConfig()
    if scene.payload_kg or scene.obstacle is not None or scene.friction != default.friction:
        raise ValueError(
            "the hil plant's scene carries the plate and its motion only (no payload, obstacle or frictionless "
            "joints): use --backend sim for those"
        )
    stack.ensure()
    truth = stack.truth_file(label)
    q = [float(v) for v in np.asarray(q0, dtype=np.float64)]
    stack.ask(
        {
            "cmd": "load",
            "plate": asdict(scene.plate) if scene.plate is not None else None,
            "motion": plate_motion.describe() if plate_motion is not None else None,
            "q0": q,
            "seed": int(seed),
            "sensing": "ideal" if backend.ideal else "realistic",
            "operator": operator,
            "truth": str(truth),
        }
    )
    hw = Backend(
        "hardware", mdport=stack.endpoint, ft=stack.ft if sense_wrench else None, cycle=backend.cycle,
        delays=backend.delays,
    )  # fmt: skip
    lag = 0.0 if backend.ideal else SENSOR_LAG  # the plant's sensor: the simulator's realistic one, or exact
    opened = _open_hardware(
        hw, arm, rate=rate, q0=q, bus=bus, sense_wrench=sense_wrench, payload_kg=payload_kg, sensor_lag=lag
    )
    try:
        robot = opened.robot
        assert isinstance(robot, Tared)
        origin = robot.inner.clock_start + robot.t0  # type: ignore[attr-defined]  # host time of the task's t = 0
        h0 = time.monotonic()
        reply = stack.ask({"cmd": "start"})
        h1 = time.monotonic()
        # the scenario's t = 0 is when the plant took the command: within the round trip, its middle taken
        opened.hil = HilTruth(stack, truth, origin=origin, start=0.5 * (h0 + h1), plant_start=float(reply["t"]))
        return opened
    except BaseException:
        opened.close()
        raise


def tare_of(robot: Robot) -> TareResult | None:
    """The tare a robot from :func:`open_robot` was given (None if none)."""
    return robot.tare if isinstance(robot, Tared) else None
