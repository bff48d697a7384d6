"""The emulated Keler firmware without any transport: CiA 402 state machine, the control loops on the joint
plant, watchdog, limits, faults, flash."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from itech_arm.hardware import registers as regmap
from itech_arm.hardware.firmware import ILLEGAL_ADDRESS, ILLEGAL_VALUE, DriveLine, KelerFirmware
from itech_arm.hardware.plant import ArmPlant, JointPlant
from itech_arm.hardware.registers import Controlword, FaultBits, OpMode, State
from itech_arm.model import load_description

DESC = load_description()
R = regmap.REGISTERS


def put(fw: KelerFirmware, t: float, **values: float) -> int:
    """Write registers by name (values in raw units); the firmware's exception code, 0 if accepted."""
    for name, v in values.items():
        code = fw.write_words(R[name].address, regmap.encode(R[name], int(v)), t)
        if code:
            return code
    return 0


def get(fw: KelerFirmware, name: str) -> int:
    return regmap.decode(R[name], fw.read_words(R[name].address, R[name].words))


def line(plant: str = "joints", q0: np.ndarray | None = None) -> DriveLine:
    q = np.array(DESC.home if q0 is None else q0, dtype=float)
    p = JointPlant(DESC, q) if plant == "joints" else ArmPlant(DESC, q)
    return DriveLine(DESC, p)


def enable(ln: DriveLine, mode: OpMode) -> None:
    for fw in ln.drives:
        assert put(fw, ln.t, modes_of_operation=int(mode)) == 0
        assert put(fw, ln.t, controlword=Controlword.SHUTDOWN) == 0
        assert put(fw, ln.t, controlword=Controlword.ENABLE_OPERATION_CMD) == 0
        assert fw.state == State.OPERATION_ENABLED


def test_state_machine_follows_cia402() -> None:
    fw = KelerFirmware(1, DESC.joints[0], DESC.driver)
    seq = [
        (Controlword.ENABLE_OPERATION_CMD, State.SWITCH_ON_DISABLED),  # not allowed from switch-on disabled
        (Controlword.SHUTDOWN, State.READY_TO_SWITCH_ON),
        (Controlword.SWITCH_ON_CMD, State.SWITCHED_ON),
        (Controlword.ENABLE_OPERATION_CMD, State.OPERATION_ENABLED),
        (Controlword.DISABLE_OPERATION, State.SWITCHED_ON),
        (Controlword.ENABLE_OPERATION_CMD, State.OPERATION_ENABLED),
        (Controlword.QUICK_STOP_CMD, State.QUICK_STOP_ACTIVE),
        (Controlword.ENABLE_OPERATION_CMD, State.OPERATION_ENABLED),  # transition 16
        (Controlword.SHUTDOWN, State.READY_TO_SWITCH_ON),
        (Controlword.DISABLE_VOLTAGE, State.SWITCH_ON_DISABLED),
    ]
    for cw, want in seq:
        assert put(fw, 0.0, controlword=cw) == 0
        assert fw.state == want, (hex(cw), fw.state)
        assert regmap.Statusword.state_of(get(fw, "statusword")) == want


def test_write_validation_answers_modbus_exceptions() -> None:
    fw = KelerFirmware(1, DESC.joints[0], DESC.driver)
    assert put(fw, 0, statusword=0) == ILLEGAL_ADDRESS  # read-only
    assert put(fw, 0, current_limit=6000) == ILLEGAL_VALUE  # above the board's 5 A
    assert put(fw, 0, modes_of_operation=5) == ILLEGAL_VALUE
    assert put(fw, 0, store_parameters=1234) == ILLEGAL_VALUE  # wrong signature
    a = R["target_position"].address
    assert fw.write_words(a, [1], 0.0) == ILLEGAL_ADDRESS  # half of a 32-bit register
    assert fw.write_words(0x3F, [0, 0], 0.0) == ILLEGAL_ADDRESS  # a gap
    with pytest.raises(ValueError):
        fw.read_words(0x03, 1)
    assert get(fw, "current_limit") == 5000  # nothing was written by the refused requests


def test_cyclic_position_tracks_a_ramp() -> None:
    ln = line()
    enable(ln, OpMode.CYCLIC_POSITION)
    q0 = np.array(DESC.home)
    sc = [regmap.JointScaling.from_actuator(j.actuator) for j in DESC.joints]
    for k in range(1500):
        t = k * 1e-3
        for j, fw in enumerate(ln.drives):
            qr = q0[j] + 0.2 * min(t, 1.0)
            put(
                fw,
                ln.t,
                target_position=sc[j].position_to_raw(qr),
                target_velocity=sc[j].velocity_to_raw(0.2 if t < 1 else 0),
            )
        ln.advance_to(ln.t + 1e-3)
    assert np.abs(ln.plant.q - (q0 + 0.2)).max() < 1e-4
    for j, fw in enumerate(ln.drives):
        assert sc[j].position_from_raw(get(fw, "position_actual")) == pytest.approx(q0[j] + 0.2, abs=1e-4)
        assert get(fw, "statusword") & regmap.Statusword.TARGET_REACHED


def test_targets_are_clamped_to_the_position_limits() -> None:
    ln = line()
    enable(ln, OpMode.CYCLIC_POSITION)
    fw = ln.drives[4]
    sc = regmap.JointScaling.from_actuator(DESC.joints[4].actuator)
    put(fw, ln.t, following_error_window=0, watchdog_timeout=0)
    put(fw, ln.t, target_position=sc.position_to_raw(3.0))  # far beyond +85 deg
    ln.advance_to(ln.t + 3.0)
    assert ln.plant.q[4] == pytest.approx(DESC.joints[4].upper, abs=1e-3)
    assert get(fw, "statusword") & regmap.Statusword.TARGET_REACHED


def test_current_limit_caps_the_torque() -> None:
    ln = line()
    enable(ln, OpMode.CYCLIC_CURRENT)
    fw = ln.drives[0]
    put(fw, ln.t, current_limit=1500, target_current=4000)
    ln.advance_to(ln.t + 0.05)
    assert get(fw, "current_actual") == 1500
    assert get(fw, "statusword") & regmap.Statusword.INTERNAL_LIMIT


def test_watchdog_faults_and_stops_the_motor() -> None:
    ln = line()
    enable(ln, OpMode.CYCLIC_VELOCITY)
    fw = ln.drives[2]
    sc = regmap.JointScaling.from_actuator(DESC.joints[2].actuator)
    put(fw, ln.t, watchdog_timeout=50, target_velocity=sc.velocity_to_raw(0.5))
    ln.advance_to(ln.t + 0.04)
    assert fw.state == State.OPERATION_ENABLED and ln.plant.qd[2] > 0.3
    ln.advance_to(ln.t + 0.5)  # no reference for 0.5 s
    assert fw.state == State.FAULT
    assert get(fw, "fault_bits") == FaultBits.WATCHDOG and get(fw, "error_code") == 0x8130
    assert abs(ln.plant.qd[2]) < 1e-6  # braked, then friction holds the unpowered joint
    assert get(fw, "current_actual") == 0
    # fault reset needs a rising edge and brings it to switch-on disabled
    put(fw, ln.t, controlword=Controlword.FAULT_RESET_CMD)
    assert fw.state == State.SWITCH_ON_DISABLED and get(fw, "fault_bits") == 0


def test_injected_fault_blocks_the_reset_until_cleared() -> None:
    ln = line()
    enable(ln, OpMode.CYCLIC_POSITION)
    fw = ln.drives[1]
    fw.injected = FaultBits.ENCODER
    ln.advance_to(ln.t + 0.3)
    assert fw.state == State.FAULT and get(fw, "error_code") == 0x7305
    put(fw, ln.t, controlword=0)
    put(fw, ln.t, controlword=Controlword.FAULT_RESET_CMD)
    assert fw.state == State.FAULT  # the cause is still there
    fw.injected = FaultBits(0)
    put(fw, ln.t, controlword=0)
    put(fw, ln.t, controlword=Controlword.FAULT_RESET_CMD)
    assert fw.state == State.SWITCH_ON_DISABLED


def test_following_error_fault() -> None:
    ln = line()
    enable(ln, OpMode.CYCLIC_POSITION)
    fw = ln.drives[0]
    sc = regmap.JointScaling.from_actuator(DESC.joints[0].actuator)
    put(fw, ln.t, following_error_window=sc.position_to_raw(0.01))
    put(fw, ln.t, target_position=sc.position_to_raw(DESC.home[0] + 0.5))  # a step the loop cannot follow
    ln.advance_to(ln.t + 0.01)
    assert fw.state in (State.FAULT_REACTION_ACTIVE, State.FAULT)
    assert get(fw, "fault_bits") & FaultBits.FOLLOWING_ERROR


def test_cubic_move_inside_the_drive() -> None:
    """Mode 1: the drive runs the paper's cubic (Eq. 26) to target_position in profile_time."""
    ln = line()
    enable(ln, OpMode.CUBIC_MOVE)
    fw = ln.drives[3]
    sc = regmap.JointScaling.from_actuator(DESC.joints[3].actuator)
    q0, q1 = DESC.home[3], DESC.home[3] + 0.4
    put(fw, ln.t, profile_time=1000, watchdog_timeout=0, target_position=sc.position_to_raw(q1))
    put(fw, ln.t, controlword=Controlword.ENABLE_OPERATION_CMD | Controlword.NEW_SETPOINT)
    t0 = ln.t
    mids = []
    for k in range(1, 13):
        ln.advance_to(t0 + k * 0.1)
        mids.append(ln.plant.q[3])
    tau = 0.5
    assert mids[4] == pytest.approx(q0 + 0.4 * (3 * tau**2 - 2 * tau**3), abs=0.01)  # halfway at t = 0.5 s
    assert mids[-1] == pytest.approx(q1, abs=1e-3)
    assert get(fw, "statusword") & regmap.Statusword.TARGET_REACHED


def test_open_loop_speed_runs_near_the_reference() -> None:
    ln = line()
    enable(ln, OpMode.OPEN_LOOP_VELOCITY)
    fw = ln.drives[5]
    sc = regmap.JointScaling.from_actuator(DESC.joints[5].actuator)
    put(fw, ln.t, watchdog_timeout=0, target_velocity=sc.velocity_to_raw(0.5))
    ln.advance_to(ln.t + 0.5)
    # no feedback: the back-EMF balances the voltage less the friction drop (I R), so slightly below 0.5
    assert 0.3 < ln.plant.qd[5] < 0.5


def test_save_and_restore_flash() -> None:
    saved: dict[int, dict[str, int]] = {}
    fw = KelerFirmware(3, DESC.joints[2], DESC.driver, on_save=lambda n, regs: saved.__setitem__(n, regs))
    put(fw, 0, position_kp=1234, watchdog_timeout=77)
    put(fw, 0, store_parameters=regmap.SAVE_SIGNATURE)
    assert saved[3]["position_kp"] == 1234 and saved[3]["watchdog_timeout"] == 77
    fw2 = KelerFirmware(3, DESC.joints[2], DESC.driver, flash=saved[3])  # power cycle
    assert get(fw2, "position_kp") == 1234
    put(fw2, 0, restore_defaults=regmap.LOAD_SIGNATURE)
    assert get(fw2, "position_kp") == fw2.factory["position_kp"]


def test_arm_plant_rests_unpowered_and_the_brakes_hold_it_elsewhere() -> None:
    from itech_arm.hardware.plant import REST_POSE

    ln = line("arm", np.array(REST_POSE))
    ln.advance_to(1.0)
    assert np.abs(ln.plant.q - np.array(REST_POSE)).max() < 1e-9  # friction holds it with motors off
    held = line("arm")  # the home pose is not a rest pose, but the holding brakes of joints 1-4 are engaged
    held.advance_to(1.0)
    assert np.abs(held.plant.q - np.array(DESC.home)).max() < 1e-9
    assert [fw.brake_torque > 0 for fw in held.drives] == [True] * 4 + [False] * 2
    q = np.array(DESC.home)
    free = DriveLine(DESC, ArmPlant(DESC, q), holding_torque=[0.0] * 6)  # the same arm without brakes falls
    free.advance_to(1.0)
    assert abs(free.plant.q[3] - DESC.home[3]) > 0.05
    assert math.isfinite(float(free.plant.q.sum()))


def _fault_on_the_move(brakes: bool) -> tuple[DriveLine, np.ndarray]:
    """The arm enabled at home in cyclic current mode holding itself against gravity, then its watchdog trips."""
    from itech_arm.dynamics.model import Dynamics

    q = np.array(DESC.home)
    ln = DriveLine(DESC, ArmPlant(DESC, q), holding_torque=None if brakes else [0.0] * 6)
    enable(ln, OpMode.CYCLIC_CURRENT)
    g = Dynamics(DESC).gravity_torque(q)
    for fw, gk, j in zip(ln.drives, g, DESC.joints, strict=True):
        amps = gk / (j.actuator.torque_constant * j.actuator.ratio)
        assert put(fw, ln.t, watchdog_timeout=100, target_current=round(amps * 1000)) == 0
    ln.advance_to(ln.t + 0.05)
    assert np.abs(ln.plant.q - q).max() < 0.01  # holding itself
    ln.advance_to(ln.t + 1.5)  # no more references: the watchdog trips after 0.1 s
    assert all(fw.state == State.FAULT for fw in ln.drives)
    return ln, q


def test_fault_reaction_quick_stops_then_the_brakes_hold() -> None:
    ln, q = _fault_on_the_move(brakes=True)
    assert np.abs(ln.plant.q - q).max() < 0.02  # stopped where it was, not fallen
    assert all(get(fw, "fault_bits") & FaultBits.WATCHDOG for fw in ln.drives)
    free, _ = _fault_on_the_move(brakes=False)  # without the brakes the same fault drops the forearm
    assert np.abs(free.plant.q - q).max() > 0.1


def test_position_integral_is_clamped_while_the_arm_is_held_off() -> None:
    """A position loop with integral action pushed off its reference (a plate in the way) must not wind up:
    when the obstacle gives way the arm goes to the reference, it is not thrown past it."""
    ln = line()
    enable(ln, OpMode.CYCLIC_POSITION)
    fw = ln.drives[2]
    sc = regmap.JointScaling.from_actuator(DESC.joints[2].actuator)
    q0 = DESC.home[2]
    put(fw, ln.t, watchdog_timeout=0, following_error_window=0, position_ki=2000)  # Ki 20 /s^2
    target = sc.position_to_raw(q0 + 0.05)
    for _ in range(3000):  # 3 s held at q0 by an obstacle while the reference is 0.05 rad away
        put(fw, ln.t, target_position=target)
        ln.plant.q[2], ln.plant.qd[2] = q0, 0.0
        ln.advance_to(ln.t + 1e-3)
    w_max = get(fw, "velocity_limit") * 2 * math.pi / 60
    assert abs(fw._int_p) * 20.0 <= w_max + 1e-9  # the integral alone asks for at most the speed limit
    assert abs(fw._int_v) <= get(fw, "current_limit") / 1000 + 1e-9
    peak = q0
    for _ in range(2000):  # released
        put(fw, ln.t, target_position=target)
        ln.advance_to(ln.t + 1e-3)
        peak = max(peak, float(ln.plant.q[2]))
    assert peak - (q0 + 0.05) < 0.05  # the overshoot stays below the step itself


def test_speed_mode_faults_on_following_error() -> None:
    ln = line()
    enable(ln, OpMode.CYCLIC_VELOCITY)
    fw = ln.drives[1]
    sc = regmap.JointScaling.from_actuator(DESC.joints[1].actuator)
    put(fw, ln.t, watchdog_timeout=0, following_error_window=sc.position_to_raw(0.02))
    for _ in range(200):  # asked to turn at 0.5 rad/s, but held still
        put(fw, ln.t, target_velocity=sc.velocity_to_raw(0.5))
        ln.plant.q[1], ln.plant.qd[1] = DESC.home[1], 0.0
        ln.advance_to(ln.t + 1e-3)
        if fw.state != State.OPERATION_ENABLED:
            break
    assert fw.state in (State.FAULT_REACTION_ACTIVE, State.FAULT)
    assert get(fw, "fault_bits") & FaultBits.FOLLOWING_ERROR and get(fw, "error_code") == 0x8611
    assert 0.02 / 0.5 <= ln.t < 0.02 / 0.5 + 0.02  # when the implied position was 0.02 rad away
    other = ln.drives[3]  # a free joint following its speed reference does not fault
    assert other.state == State.OPERATION_ENABLED


def test_simulator_drive_modes_clamp_and_fault_like_the_drives() -> None:
    from itech_arm import Arm
    from itech_arm.robot import Command
    from itech_arm.sim import SimRobot
    from itech_arm.sim.robot import DriveFaultError

    arm = Arm.default()
    sim = SimRobot(arm, control_rate=500.0)
    q = sim.read().q
    # the position mode's integral is clamped: held 0.15 rad off its reference (inside the 0.2 rad window) for 2 s
    ref = q.copy()
    ref[2] += 0.15
    tau_lim = arm.description.torque_limits
    for _ in range(1000):
        sim.write(Command.position(ref))
        sim.data.qpos[2] = q[2]
        sim.data.qvel[2] = 0.0
        sim.step()
    assert np.all(np.abs(sim.gains.position_ki * sim._integral) <= tau_lim + 1e-9)
    far = q.copy()
    far[1] += 0.5  # a 0.5 rad step: the following error exceeds the 0.2 rad window
    with pytest.raises(DriveFaultError, match=r"joint 2 drive faulted: following error"):
        for _ in range(50):
            sim.write(Command.position(far))
            sim.step()
    with pytest.raises(DriveFaultError):
        sim.write(Command.position(q))  # stays faulted, holding, until reset
    held = sim.read().q
    for _ in range(200):
        sim.step()
    assert np.abs(sim.read().q - held).max() < 0.02
    sim.reset_fault()
    sim.write(Command.position(sim.read().q))
    v = np.zeros(6)
    v[4] = 1.0  # speed mode: a joint held still while asked to turn faults once 0.2 rad behind
    with pytest.raises(DriveFaultError, match=r"joint 5 .*velocity mode"):
        for _ in range(500):
            sim.write(Command.velocity(v))
            sim.data.qpos[4] = held[4]
            sim.data.qvel[4] = 0.0
            sim.step()


def test_flash_file_survives_an_emulator_restart(tmp_path: Path) -> None:
    from itech_arm.hardware.emulator import DriverEmulator

    path = tmp_path / "flash.json"
    em = DriverEmulator(DESC, flash_file=path)
    fw = em.line.by_id[2]
    put(fw, 0, velocity_kp=4321, home_offset=1000)
    put(fw, 0, store_parameters=regmap.SAVE_SIGNATURE)
    assert json.loads(path.read_text())["2"]["velocity_kp"] == 4321
    again = DriverEmulator(DESC, flash_file=path).line.by_id[2]  # power cycle
    assert get(again, "velocity_kp") == 4321 and get(again, "home_offset") == 1000
    other = DriverEmulator(DESC, flash_file=path).line.by_id[3]
    assert get(other, "velocity_kp") == other.factory["velocity_kp"]  # the others keep their factory values
    path.write_text("not json")
    with pytest.raises(ValueError, match="not a flash file"):
        DriverEmulator(DESC, flash_file=path)


def test_the_emulators_own_stall_does_not_age_the_drives() -> None:
    """The drives' time is the wall clock less the stalls of the emulator's process: after 0.3 s in which the
    process was not scheduled, a command that waited in the line's buffer finds the drive enabled (a real
    drive is never descheduled); 0.3 s in which the emulator runs and nobody commands trips the watchdog."""
    import time

    from itech_arm.hardware.emulator import STALL_S, TICK_S, DriverEmulator

    em = DriverEmulator(DESC, dt=1e-3)
    em.line.advance_to(em.now())
    enable(em.line, OpMode.CYCLIC_VELOCITY)
    fw = em.line.by_id[3]
    put(fw, em.line.t, watchdog_timeout=200)
    t0 = em.now()
    time.sleep(0.3)  # the process stalls (nothing of the emulator runs)
    t1 = em.now()
    assert t1 - t0 == pytest.approx(TICK_S, abs=1e-3) and em.stalls == 1 and em.stalled_s > 0.25
    em.line.advance_to(t1)
    assert fw.state == State.OPERATION_ENABLED
    put(fw, em.line.t, target_velocity=0)  # the command that waited in the buffer
    t_end = time.monotonic() + 0.3
    while time.monotonic() < t_end:  # the emulator runs (ticks every few ms), nobody commands
        em.line.advance_to(em.now())
        time.sleep(TICK_S / 2)
    assert STALL_S > TICK_S and em.stalls == 1
    assert fw.state == State.FAULT and get(fw, "fault_bits") == FaultBits.WATCHDOG


_CONTROLWORDS = (
    Controlword.SHUTDOWN,
    Controlword.SWITCH_ON_CMD,
    Controlword.ENABLE_OPERATION_CMD,
    Controlword.ENABLE_OPERATION_CMD | Controlword.NEW_SETPOINT,
    Controlword.QUICK_STOP_CMD,
    Controlword.DISABLE_VOLTAGE,
    Controlword.FAULT_RESET_CMD,
)
_CONFIG = {  # register: (lowest, highest) raw value a random step writes
    "watchdog_timeout": (0, 120),
    "following_error_window": (0, 400_000),
    "velocity_limit": (50, 6000),
    "current_limit": (0, 5000),
    "position_kp": (0, 20_000),
    "position_ki": (0, 5000),
    "velocity_kp": (0, 3000),
    "velocity_ki": (0, 3000),
    "profile_time": (0, 300),
}


@st.composite
def _steps(draw: st.DrawFn) -> list[tuple[Any, ...]]:
    """A random sequence of what a master and the world do to a line: waits (ms), controlwords, modes, command
    blocks (a position offset from where the drive is, in counts; speed and current references, raw), gains
    and limits, injected faults, and whole enable sequences (so that most runs have drives moving)."""
    drive = st.integers(0, 5)
    step = st.one_of(
        st.tuples(st.just("wait"), st.integers(1, 40)),
        st.tuples(st.just("cw"), drive, st.sampled_from(_CONTROLWORDS)),
        st.tuples(st.just("enable"), drive, st.sampled_from([int(m) for m in OpMode if m != OpMode.NONE])),
        st.tuples(st.just("mode"), drive, st.sampled_from([int(m) for m in OpMode])),
        st.tuples(
            st.just("target"), drive, st.integers(-60_000, 60_000), st.integers(-400_000, 400_000),
            st.integers(-4000, 4000),
        ),
        st.tuples(st.just("config"), drive, st.sampled_from(sorted(_CONFIG)), st.floats(0.0, 1.0)),
        st.tuples(st.just("inject"), drive, st.sampled_from([0, int(FaultBits.ENCODER), int(FaultBits.OVERCURRENT)])),
    )  # fmt: skip
    return draw(st.lists(step, min_size=5, max_size=40))


def _observed(ln: DriveLine) -> list[Any]:
    """Everything a master or the world can see of a line: each drive's state and diagnostic registers, its
    state, mode, faults and loop internals, the torques and brakes, the plant."""
    out: list[Any] = [ln.t, ln.plant.q.tolist(), ln.plant.qd.tolist(), ln._tau.tolist(), ln._brake.tolist()]
    for fw in ln.drives:
        out.append(fw.read_words(R["statusword"].address, 12))
        out.append((fw.state, fw.mode, fw.faults, fw.limit_active, fw._cubic))
        out.append((fw._p_dem, fw._pos_counts, fw._w, fw._i, fw._int_p, fw._int_v, fw._t_ref, fw._t_fault))
    return out


@given(_steps(), st.sampled_from(["joints", "arm"]))
@settings(max_examples=60, deadline=None)
def test_compiled_loops_agree_with_the_drive_by_drive_firmware(steps: list[tuple[Any, ...]], plant: str) -> None:
    """The six drives' loops run as arrays in compiled kernels (drive_loops, the emulator's default) and drive by
    drive in Python (KelerFirmware.control and sense) give the same numbers, exactly, on random command
    sequences: every register, state, fault, integrator and the plant's motion."""
    q = np.array(DESC.home if plant == "joints" else (0.0, 1.2, 0.0, 0.6, 0.0, 0.0), dtype=float)
    lines = [
        DriveLine(DESC, JointPlant(DESC, q) if plant == "joints" else ArmPlant(DESC, q), compiled=c)
        for c in (True, False)
    ]
    for ln in lines:  # integral action in both loops (the factory's speed loop has none), as commissioned
        for fw in ln.drives:
            assert put(fw, 0.0, velocity_ki=800, position_ki=300) == 0
    for s in steps:
        for ln in lines:
            if s[0] == "wait":
                ln.advance_to(ln.t + s[1] * 1e-3)
                continue
            fw = ln.drives[s[1]]
            if s[0] == "cw":
                put(fw, ln.t, controlword=s[2])
            elif s[0] == "enable":  # the drive as a master enables it: the mode, shutdown, enable operation
                put(fw, ln.t, modes_of_operation=s[2], controlword=Controlword.SHUTDOWN)
                put(fw, ln.t, controlword=Controlword.ENABLE_OPERATION_CMD)
            elif s[0] == "mode":
                put(fw, ln.t, modes_of_operation=s[2])
            elif s[0] == "target":
                words = [
                    *regmap.encode(R["target_position"], get(fw, "position_actual") + s[2]),
                    *regmap.encode(R["target_velocity"], s[3]),
                    *regmap.encode(R["target_current"], s[4]),
                ]
                assert fw.write_words(R["target_position"].address, words, ln.t) == 0
            elif s[0] == "config":
                lo, hi = _CONFIG[s[2]]
                put(fw, ln.t, **{s[2]: lo + round(s[3] * (hi - lo))})
            else:
                fw.injected = FaultBits(s[2])
                if fw.injected:
                    fw.fault(fw.injected, ln.t)
        assert _observed(lines[0]) == _observed(lines[1]), s
    lines[0].advance_to(lines[0].t + 0.2)
    lines[1].advance_to(lines[1].t + 0.2)
    assert _observed(lines[0]) == _observed(lines[1])


def test_the_compiled_loops_drive_the_arm() -> None:
    """The comparison above is not between two idle lines: the compiled line moves its joints in every mode."""
    for mode in (OpMode.CYCLIC_POSITION, OpMode.CYCLIC_VELOCITY, OpMode.CYCLIC_CURRENT, OpMode.OPEN_LOOP_VELOCITY):
        ln = line()
        assert ln.compiled
        enable(ln, mode)
        fw = ln.drives[2]
        target = {
            OpMode.CYCLIC_POSITION: {"target_position": get(fw, "position_actual") + 20_000},
            OpMode.CYCLIC_CURRENT: {"target_current": 500},
        }.get(mode, {"target_velocity": 100_000})
        assert put(fw, ln.t, **target) == 0
        for _ in range(10):
            ln.advance_to(ln.t + 0.01)
            put(fw, ln.t, controlword=Controlword.ENABLE_OPERATION_CMD)  # feed the watchdog
        assert ln.plant.q[2] - DESC.home[2] > 2e-4 and get(fw, "current_actual") != 0, mode
        assert ln.plant.q[0] == DESC.home[0]
