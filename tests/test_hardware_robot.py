"""HardwareRobot over mdport against the emulated arm (gravity, coupling, friction, holding brakes), all real
processes: the project's controllers run unchanged; limits, clamps and the emergency stop act before the bus; the
arm holds when anything fails. The module's mdport runs in maintenance mode (faults are injected through the
emulator's control device); test_hardware_safety.py drives the robot through a default one."""

from __future__ import annotations

import json
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from hw_fixtures import Line, line, needs_socat, set_fault, wait_for
from itech_arm import Arm
from itech_arm.control import ComputedTorque, gains_for_bandwidth, reference_from
from itech_arm.hardware import (
    DriveFaultError,
    EmergencyStopError,
    HardwareError,
    HardwareRobot,
    LoopStarvedError,
    NetFTEmulator,
    SafetyRegisterError,
    open_robot,
)
from itech_arm.hardware import registers as regmap
from itech_arm.hardware.emulator import CONTROL_ID, FaultKind
from itech_arm.hardware.netft import NetFT
from itech_arm.hardware.registers import FaultBits
from itech_arm.robot import Command, Controller, Mode, State
from itech_arm.run.loop import run_for
from itech_arm.trajectory.profiles import plan

pytestmark = needs_socat
ARM = Arm.default()
D = ARM.description
REST = np.array([0.0, 1.5708, 0.0, 0.2, 0.0, 0.0])
DT = 0.005


@pytest.fixture(scope="module")
def ln(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Line]:
    with line(tmp_path_factory.mktemp("arm"), sim_args=("--plant", "arm"), maintenance=True) as lnx:
        commission(lnx)
        yield lnx


WATCHDOG_MS = 500  # this rig's drives are commissioned with a 0.5 s watchdog: the CI machine is shared and slow


def commission(ln: Line) -> None:
    """Set the drives' watchdog (a guarded register: only this maintenance-mode mdport may)."""
    with ln.client() as c:
        for d in range(1, 7):
            c.write_register(d, regmap.REGISTERS["watchdog_timeout"].address, WATCHDOG_MS)


def robot(ln: Line, **kw: object) -> HardwareRobot:
    args: dict[str, object] = {"dt": DT, "hold_on_close": True, "bus_timeout": 0.05, **kw}
    return open_robot(ln.endpoint, ARM, **args)  # type: ignore[arg-type]


class Track(Controller):
    """Stream a planned path as position references with its velocity feedforward, the path's t = 0 at the
    loop's first tick (``t0``, the robot's time then). The robot's clock runs from its activation: a loop that
    starts later (after a set-up, or another loop) evaluated at that clock would begin far along the path, and
    the robot's clamp would turn the jump into a chase at the joint velocity limits from rest (joint 4's
    following error then reached 0.19 of the drives' 0.2 rad window)."""

    def __init__(self, path: object) -> None:
        self.ref = reference_from(path)
        self.t0: float | None = None

    def update(self, state: State) -> Command:
        if self.t0 is None:
            self.t0 = state.t
        q, qd, _ = self.ref(state.t - self.t0)
        return Command.position(q, qd)


@pytest.mark.parametrize("cycle", ["read-write", "fc23"])
def test_position_streaming_tracks_a_plan(ln: Line, cycle: str) -> None:
    with robot(ln, cycle=cycle) as r:
        q0 = r.read().q
        q1 = q0 + np.array([0.3, -0.3, 0.3, 0.4, 0.3, -0.3])
        path = plan([q0, q1], vmax=D.velocity_limits * 0.4, amax=D.acceleration_limits * 0.4)
        track = Track(path)
        log = run_for(r, track, path.duration + 0.3)
        assert track.t0 is not None
        ref = np.array([reference_from(path)(t - track.t0)[0] for t in log.t])
        err = np.abs(log.q - ref).max(axis=0)
        # the arm follows within a couple of cycles of latency (references reach the drives one period late);
        # bounds from the exchange times actually seen, so that a stalled cycle on a busy machine is allowed for
        v = 0.4 * D.velocity_limits
        worst = v * (3 * DT + 3 * float(np.max(log.exchange_s))) + 0.01
        typical = v * (2 * DT + 2 * float(np.median(log.exchange_s))) + 0.005
        assert np.all(err < worst), (err, worst)
        assert np.all(np.median(np.abs(log.q - ref), axis=0) < typical)
        assert np.abs(log.q[-1] - q1).max() < 2e-3
        assert r.saturation.position.sum() == 0 and r.estop_reason is None
        assert r.mode == Mode.POSITION
        # go back for the next test
        back = plan([r.read().q, REST], vmax=D.velocity_limits * 0.5, amax=D.acceleration_limits * 0.5)
        run_for(r, Track(back), back.duration + 0.2)


def test_computed_torque_runs_unchanged_through_current_mode(ln: Line) -> None:
    with robot(ln) as r:
        q0 = r.read().q
        q1 = q0 + np.array([0.25, -0.25, 0.25, 0.3, 0.25, 0.25])
        path = plan([q0, q1], vmax=D.velocity_limits * 0.3, amax=D.acceleration_limits * 0.3)
        ct = ComputedTorque(ARM, reference_from(path), *gains_for_bandwidth([12.0] * 6), friction=True)
        log = run_for(r, ct, path.duration + 1.0)
        assert r.mode == Mode.TORQUE
        ref = np.array([reference_from(path)(t)[0] for t in log.t])
        err = np.abs(log.q - ref)
        stall = float(np.diff(log.t).max())  # the longest gap between two ticks (s)
        if err.max() >= 0.05 and stall > 10.0 * r.dt:  # (0.0535 rad once at load 3-5; 0.003-0.005 rad here)
            pytest.skip(f"this machine stalled the loop for {stall * 1e3:.0f} ms: tracking error {err.max():.4f} rad")
        assert err.max() < 0.05, (err.max(axis=0), stall)  # gravity compensated by the model, through the currents
        assert np.abs(log.q[-1] - q1).max() < 0.01
        assert np.all(np.abs(r.current) <= r.current_limit + 1e-9)
        back = plan([r.read().q, REST], vmax=D.velocity_limits * 0.5, amax=D.acceleration_limits * 0.5)
        run_for(r, Track(back), back.duration + 0.2)
        assert r.mode == Mode.POSITION


def test_clamps_act_before_the_bus(ln: Line) -> None:
    with robot(ln) as r:
        q = r.read().q
        far = q.copy()
        far[0] = 10.0  # far beyond the limit, and a huge jump
        t0 = time.monotonic()
        for _ in range(5):
            r.write(Command.position(far))
            r.step()
        elapsed = time.monotonic() - t0 + DT  # the cycles take longer than a period on a busy machine
        assert r.saturation.position[0] == 5 and r.saturation.velocity[0] == 5
        moved = r.read().q[0] - q[0]
        assert 0 < moved <= D.velocity_limits[0] * elapsed + 1e-3  # rate-limited, not a jump
        big = np.full(6, 500.0)
        r.write(Command.torque(-big))  # clipped to what the current limits allow
        r.write(Command.position(r.read().q))  # (and replaced before it was sent)
        assert r.saturation.torque.sum() == 6
        assert np.all(r.tau_max <= D.torque_limits) and np.all(r.tau_max > 0)
        run_for(r, Track(plan([r.read().q, REST], vmax=D.velocity_limits * 0.5, amax=D.acceleration_limits)), 1.5)


def test_nan_command_trips_the_emergency_stop(ln: Line) -> None:
    with robot(ln) as r:
        bad = np.full(6, np.nan)
        with pytest.raises(ValueError, match="emergency stop"):
            r.write(Command.position(bad))
        assert r.estopped
        r.write(Command.position(r.read().q + 0.1))  # ignored
        assert r.stats.ignored_commands == 1
        for _ in range(5):
            r.step()
        states = [regmap.Statusword.state_of(s) for s in r._status]
        assert all(s == regmap.State.QUICK_STOP_ACTIVE for s in states), states
        r.reset_estop()
        assert not r.estopped
        r.write(Command.position(r.read().q))
        r.step()


class Late(Controller):
    """Holds the arm where it is, ``late`` s late every tick (a loop the machine starves: a controller that is
    slow, or a process descheduled)."""

    def __init__(self, late: float) -> None:
        self.late = late
        self.q: np.ndarray | None = None

    def update(self, state: State) -> Command:
        if self.q is None:
            self.q = state.q.copy()
        time.sleep(self.late)
        return Command.position(self.q)


def test_a_starved_loop_trips_the_emergency_stop_and_a_loop_at_its_rate_does_not(ln: Line) -> None:
    """A 100 Hz loop asked to carry at least 50 cycles/s: held at its rate for 1.5 s it runs on; starved to
    about 25 cycles/s (every tick 40 ms late) it is stopped within the half-second window, the drives quick-stopped,
    before its controller could drive the arm on gains that assume a period it no longer has."""
    with robot(ln, dt=0.01, min_rate=50.0) as r:
        log = run_for(r, Late(0.0), 1.5)
        assert not r.estopped and len(log.t) == 150
        t0 = time.monotonic()
        with pytest.raises(LoopStarvedError, match=r"carried \d+ cycles/s over the last 0.5 s, under the 50"):
            run_for(r, Late(0.04), 3.0)
        took = time.monotonic() - t0
        assert r.estopped and "starved" in (r.estop_reason or "")
        assert 0.5 <= took < 1.0, took  # one window (and a tick or two), not the loop's 3 s
        r.step()
        states = [regmap.Statusword.state_of(s) for s in r._status]
        assert all(s == regmap.State.QUICK_STOP_ACTIVE for s in states), states
        r.reset_estop()
        run_for(r, Late(0.0), 0.6)  # the next loop counts its rate from its own first step
        assert not r.estopped


def test_drive_fault_stops_everything(ln: Line) -> None:
    with ln.client() as c, robot(ln) as r:
        r.step()
        c.write_registers(CONTROL_ID, 16 * 3 + 2, [int(FaultBits.ENCODER)])
        with pytest.raises(DriveFaultError, match=r"drive 3 \(shoulder3\) faulted: encoder \(error code 0x7305\)"):
            for _ in range(50):
                r.write(Command.position(r.read().q))
                r.step()
        r.step()
        c.write_registers(CONTROL_ID, 16 * 3 + 2, [0])
        r.reset_estop()
        r.step()
        assert not r.estopped


def test_the_robot_holds_the_arm_between_loops(ln: Line) -> None:
    """From activate() to the first step, and after a loop until the next one, the robot sends hold cycles itself:
    a set-up longer than the drives' watchdog (planning, building a controller, a first tick that loads compiled
    kernels) leaves them enabled, and the arm where it was."""
    r = robot(ln, hold_on_close=False)
    try:
        assert r.holding
        time.sleep(2 * WATCHDOG_MS / 1000)  # the set-up before the first loop
        assert r.stats.idle_cycles > 5, r.stats  # (as many as the emulated line's pace allows)
        _go(r, LOADED)  # the first loop (its first step ends the holding; the loop hands the arm back at its end)
        assert r.holding
        n = r.stats.idle_cycles
        time.sleep(2 * WATCHDOG_MS / 1000)  # between two loops, in torque mode: held where the arm is, in position
        assert r.stats.idle_cycles > n
        q = _positions(ln)
        assert np.abs(q - LOADED).max() < 0.03, q - LOADED
        with ln.client() as c:
            states = [regmap.Statusword.state_of(c.read_registers(d, 0x50, 1)[0]) for d in range(1, 7)]
        assert all(st == regmap.State.OPERATION_ENABLED for st in states), states
        q0 = r.read().q
        nudge = plan([q0, q0 + 0.05], vmax=D.velocity_limits * 0.3, amax=D.acceleration_limits * 0.3)
        ct = ComputedTorque(ARM, reference_from(nudge), *gains_for_bandwidth([12.0] * 6), friction=True)
        run_for(r, ct, nudge.duration + 0.2)  # and the next loop takes over, in current mode, without a fault
        assert r.mode == Mode.TORQUE
        assert not r.estopped and r.holding
    finally:
        r.close()
    assert not r.holding


def test_a_fault_while_held_is_raised_by_the_next_step(ln: Line) -> None:
    with ln.client() as c, robot(ln) as r:
        assert r.holding
        c.write_registers(CONTROL_ID, 16 * 2 + 2, [int(FaultBits.ENCODER)])  # drive 2's encoder fails meanwhile
        try:
            assert wait_for(lambda: r.estopped, timeout=5.0)  # the holder's supervision saw it
            with pytest.raises(DriveFaultError, match=r"drive 2 \(\w+\) faulted: encoder"):
                r.step()
        finally:
            c.write_registers(CONTROL_ID, 16 * 2 + 2, [0])
        r.reset_estop()
        r.step()
        assert not r.estopped


def test_a_fault_while_held_after_the_last_loop_is_raised_by_close(ln: Line) -> None:
    r = robot(ln)
    with ln.client() as c:
        try:
            _go(r, r.read().q + 0.02)  # the task's last loop; the robot holds the arm after it
            c.write_registers(CONTROL_ID, 16 * 4 + 2, [int(FaultBits.ENCODER)])
            assert wait_for(lambda: r.estopped, timeout=5.0)
            with pytest.raises(DriveFaultError, match=r"drive 4 \(\w+\) faulted: encoder"):
                r.close()  # a task that ends now must not report success
        finally:
            c.write_registers(CONTROL_ID, 16 * 4 + 2, [0])
            r.close()
        with robot(ln) as r2:  # the next run resets the fault and starts
            r2.step()
            assert not r2.estopped


def test_a_step_without_a_write_feeds_the_drives_in_the_read_write_cycle(ln: Line) -> None:
    """The read-write cycle sends commands with write(); a caller that only steps (for longer than the drives'
    watchdog) still feeds them: a step with no write since the last one sends the last command with its read.
    And the robot times its loop: its state-to-command delay is a fraction of a period there, about a period in
    fc23."""
    with robot(ln) as r:
        assert r.cycle == "read-write"
        for _ in range(5):
            r.read()
            r.write(Command.position(r.read().q))
            r.step()
        t_end = time.monotonic() + WATCHDOG_MS / 1000 + 0.3
        while time.monotonic() < t_end:
            r.step()
        r.step()
        assert r.estop_reason is None
        timing = r.loop_timing()
        assert timing is not None and timing.cycle == "read-write" and timing.samples >= 4
    with robot(ln, cycle="fc23") as r:
        for _ in range(10):
            s = r.read()
            r.write(Command.position(s.q))
            r.step()
        slow = r.loop_timing()
        exchange = float(np.median(r.stats.exchange_s[-10:]))
        assert slow is not None and slow.cycle == "fc23"
    # the command waits for the next tick in fc23 (a period, less half an exchange), goes out at once in read-write
    # (when the machine lets the exchanges keep to their period: else both go out as soon as they can)
    if exchange < 0.5 * DT:
        assert slow.command_delay > timing.command_delay + 0.3 * DT, (slow, timing, exchange)


def test_watchdog_stops_a_forgotten_arm(ln: Line) -> None:
    with robot(ln) as r:
        r.step()
        assert r.watchdog == pytest.approx(WATCHDOG_MS / 1000)  # read back at configure
        time.sleep(WATCHDOG_MS / 1000 + 0.3)  # the control loop "hangs"
        with pytest.raises(DriveFaultError, match="watchdog"):
            r.step()
        r.reset_estop()


def test_bus_loss_trips_the_emergency_stop(ln: Line) -> None:
    with ln.client() as c, robot(ln, max_missed=3) as r:
        r.step()
        set_fault(c, 5, FaultKind.GONE)
        try:
            with pytest.raises(EmergencyStopError, match=r"3 cycles in a row failed.*drive 5"):
                for _ in range(10):
                    r.write(Command.position(r.read().q))
                    r.step()
        finally:
            set_fault(c, 5, FaultKind.NONE)
        assert wait_for(lambda: c.read_registers(5, 2, 1) == [5])
        r.reset_estop()


def test_refuses_wrong_scaling(ln: Line) -> None:
    with ln.client() as c:
        a = regmap.REGISTERS["gear_ratio"].address
        c.write_register(2, a, 10000)
        try:
            with pytest.raises(HardwareError, match=r"refusing to drive the arm.*gear_ratio = 100.*says 160"):
                robot(ln)
        finally:
            c.write_register(2, a, 16000)


def test_wrench_from_the_net_ft(ln: Line) -> None:
    w = (0.5, -1.0, 3.0, 0.01, 0.02, -0.03)
    with (
        NetFTEmulator(D.sensor, port=0, wrench=w).start() as em,
        NetFT("127.0.0.1", em.port) as ft,
        robot(ln, wrench_source=ft) as r,
    ):
        assert np.allclose(r.read().wrench, w, atol=1e-6)
    with robot(ln) as r:
        assert np.all(r.read().wrench == 0.0)


def _positions(ln: Line) -> np.ndarray:
    """Joint angles read straight off the drives (not through the robot)."""
    with ln.client() as c:
        out = []
        for k, d in enumerate(range(1, 7)):
            raw = regmap.decode(regmap.REGISTERS["position_actual"], c.read_registers(d, 0x51, 2))
            out.append(regmap.JointScaling.from_actuator(D.joints[k].actuator).position_from_raw(raw))
    return np.array(out)


LOADED = np.array([0.3, 1.2, 0.4, 1.12, 0.2, 0.1])  # the pose: joint 4 at 1.12 rad, gravity-loaded


def _go(r: HardwareRobot, q: np.ndarray) -> None:
    path = plan([r.read().q, q], vmax=D.velocity_limits * 0.5, amax=D.acceleration_limits * 0.5)
    run_for(r, Track(path), path.duration + 0.3)


def test_close_holds_the_arm_on_its_brakes(ln: Line) -> None:
    r = robot(ln, hold_on_close=False)
    try:
        _go(r, LOADED)
    finally:
        r.close()  # quick stop, then the motors off: the brakes of joints 1-4 engage
    q0 = _positions(ln)
    time.sleep(1.5)
    q1 = _positions(ln)
    assert np.abs(q1 - q0).max() < 2e-3, q1 - q0  # held; the issue saw joint 4 fall from 1.12 to 0.04 rad
    assert abs(q1[3] - 1.12) < 0.02
    with robot(ln) as r2:  # and the next run starts without a fault
        _go(r2, REST)


def test_watchdog_trip_holds_the_arm(ln: Line) -> None:
    r = robot(ln)
    try:
        _go(r, LOADED)
        r.write(Command.position(LOADED))
        r.step()  # a loop of its own begins: from here nobody holds the arm but the drives' watchdog
        time.sleep(WATCHDOG_MS / 1000 + 1.0)  # the loop "hangs": the drives' watchdog trips, brake, motor off
        q = _positions(ln)
        with ln.client() as c:
            states = [regmap.Statusword.state_of(c.read_registers(d, 0x50, 1)[0]) for d in range(1, 7)]
        assert all(s == regmap.State.FAULT for s in states), states
        assert np.abs(q - LOADED).max() < 0.03, (q - LOADED, r.read().q - LOADED)  # where it stopped, not fallen
        with pytest.raises(DriveFaultError, match="watchdog"):
            r.step()
        r.reset_estop()
        _go(r, REST)
    finally:
        r.close()


def test_a_safety_register_changed_under_the_robot_stops_it(ln: Line) -> None:
    a = regmap.REGISTERS["watchdog_timeout"].address
    with robot(ln) as r, ln.client() as c:
        r.step()
        c.write_register(3, a, 100)  # someone (through a maintenance-mode mdport) lowers drive 3's watchdog
        t0 = time.monotonic()
        try:
            with pytest.raises(
                SafetyRegisterError, match=r"drive 3 \(\w+\): watchdog_timeout changed from 500 ms to 100 ms"
            ):
                for _ in range(1000):
                    r.write(Command.position(r.read().q))
                    r.step()
            assert time.monotonic() - t0 <= r.safety_check_period + 0.5  # checked at least once a second
            assert r.stats.safety_checks > 0 and r.estopped
        finally:
            c.write_register(3, a, WATCHDOG_MS)
        r.reset_estop()


def test_unsafe_configuration_is_refused(ln: Line) -> None:
    a = regmap.REGISTERS["watchdog_timeout"].address
    with ln.client() as c:
        c.write_register(2, a, 0)
        try:
            with pytest.raises(HardwareError, match=r"device 2: joint 2 \(\w+\): the drive's watchdog is off"):
                robot(ln)
        finally:
            c.write_register(2, a, WATCHDOG_MS)
    with pytest.raises(HardwareError, match="watchdog 500 ms is longer than the accepted 250 ms"):
        robot(ln, watchdog=0.25)


def test_configure_and_activate_are_separate_steps(ln: Line, tmp_path: Path) -> None:
    r = HardwareRobot(f"ipc://{tmp_path}/nobody-here", ARM)  # no bus I/O in the constructor
    with pytest.raises(HardwareError, match="mdport unreachable"):
        r.configure()
    r.close()
    r = HardwareRobot(ln.endpoint, ARM, dt=DT, hold_on_close=True, bus_timeout=0.05)
    try:
        r.configure()
        assert r.configured and r.firmware == ["1.3"] * 6
        with ln.client() as c:  # configured, not active: nothing was enabled
            assert all(
                regmap.Statusword.state_of(c.read_registers(d, 0x50, 1)[0]) != regmap.State.OPERATION_ENABLED
                for d in range(1, 7)
            )
        with pytest.raises(HardwareError, match="not active"):
            r.step()
        r.activate()
        r.step()
        r.deactivate()
        r.activate()
        r.step()
    finally:
        r.close()


def _stopping_time(lx: Line, sig: int) -> tuple[float, str, HardwareRobot]:
    r = open_robot(lx.endpoint, ARM, dt=0.01, bus_timeout=0.05)
    for _ in range(10):
        r.write(Command.position(r.read().q))
        r.step()
    assert lx.md is not None
    t0 = time.monotonic()
    lx.md.signal(sig)
    try:
        for _ in range(1000):
            r.write(Command.position(r.read().q))
            r.step()
    except EmergencyStopError as exc:
        return time.monotonic() - t0, str(exc), r
    raise AssertionError("the robot did not stop")


def _commissioned(tmp_path: Path) -> tuple[str, ...]:
    """Emulator arguments for drives commissioned (in their flash) with this rig's watchdog."""
    flash = tmp_path / "flash.json"
    flash.write_text(json.dumps({str(i): {"watchdog_timeout": WATCHDOG_MS} for i in range(1, 7)}))
    return ("--plant", "arm", "--flash", str(flash))


def test_mdport_death_stops_the_task_within_one_watchdog_period(tmp_path: Path) -> None:
    with line(tmp_path, sim_args=_commissioned(tmp_path)) as lx:  # a default mdport, write policy on
        took, msg, r = _stopping_time(lx, signal.SIGKILL)
        t_close = time.monotonic()
        r.close()
        assert time.monotonic() - t_close < 1.0  # no long waits on a dead mdport
        assert took <= r.watchdog, took
        assert "mdport unreachable" in msg and "connection was lost" in msg
        print(f"\nstopped {took * 1e3:.1f} ms after mdport was killed (watchdog {r.watchdog * 1e3:g} ms)")


def test_a_hung_mdport_stops_the_task_within_one_watchdog_period(tmp_path: Path) -> None:
    with line(tmp_path, sim_args=_commissioned(tmp_path)) as lx:
        took, msg, r = _stopping_time(lx, signal.SIGSTOP)
        assert lx.md is not None
        lx.md.signal(signal.SIGCONT)
        r.close()
        assert took <= r.watchdog + r.dt, took
        assert "mdport unreachable" in msg and "no reply within" in msg
        print(f"\nstopped {took * 1e3:.1f} ms after mdport hung (watchdog {r.watchdog * 1e3:g} ms)")
