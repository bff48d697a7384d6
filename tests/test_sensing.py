"""Sensing as on the real arm (issue 12, point 4): encoder counts, the drive's velocity estimate from them (the
same on the simulator and the drive emulation), a wrist sensor with offset, drift and noise that every task
tares before use, ``--ideal`` on every simulation command, and the encoders' tool-point resolution."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from itech_arm import Arm
from itech_arm.cli.main import build_parser
from itech_arm.control.compensation import ToolCompensation
from itech_arm.hardware.firmware import DriveLine
from itech_arm.hardware.plant import JointPlant
from itech_arm.kinematics.encoders import VelocityEstimator, counts_per_radian, quantise
from itech_arm.robot import TICK, Command
from itech_arm.run.backend import Backend, open_robot
from itech_arm.run.tare import tare
from itech_arm.sim import PlateConfig, SceneConfig, Sensing, SensorConfig, SimRobot, Sine, stepping

ARM = Arm.default()
CPR = counts_per_radian(ARM.description)


def _weight(q: np.ndarray) -> np.ndarray:
    return ToolCompensation(ARM).weight_wrench(ARM.frame_pose(q, "ft_sensor")[:3, :3])


def test_simulated_encoders_count_and_estimate_the_rate_as_the_drive_does() -> None:
    sim = SimRobot(ARM, SceneConfig(plate=None))
    exact = SimRobot(ARM, SceneConfig(plate=None), sensing=Sensing.ideal())
    counts = []
    for k in range(60):  # falling under gravity, unpowered
        for r in (sim, exact):
            r.write(Command.torque(np.zeros(6)))
            r.step()
        s, e = sim.read(), exact.read()
        c = s.q * CPR
        assert np.allclose(c, np.round(c), atol=1e-6)  # whole counts
        assert np.all(np.abs(s.q - e.q) <= 0.5 / CPR + 1e-12)  # rounded to the nearest count
        assert np.array_equal(e.q, exact.data.qpos[:6])  # --ideal: the true angles and rates
        assert np.array_equal(e.qd, exact.data.qvel[:6])
        counts.append(np.round(c))
        if k >= 4:  # the windowed difference over 4 ms, exactly
            assert np.allclose(s.qd, (counts[-1] - counts[-5]) / (CPR * 0.004), atol=1e-9)
    # the same motion (zero torque either way); the estimate, a mean over the last 4 ms, lags the falling arm
    e, s = exact.read(), sim.read()
    j = int(np.argmax(np.abs(e.qd)))
    assert abs(e.qd[j]) > abs(s.qd[j]) + 1e-3


@settings(max_examples=30, deadline=None)
@given(rate=st.floats(-3.0, 3.0), window=st.sampled_from([0.001, 0.002, 0.004, 0.008]))
def test_the_estimator_reads_a_steady_rate_to_one_count_per_window(rate: float, window: float) -> None:
    cpr = 208_608.0
    est = VelocityEstimator(cpr, 0.001, window)
    est.reset(0.0)
    v = 0.0
    for k in range(1, 40):
        v = float(est.update(float(np.round(rate * k * 1e-3 * cpr))))
    assert abs(v - rate) <= 1.0 / (cpr * est.window) + 1e-12


def test_the_drive_emulation_reports_the_same_estimate() -> None:
    """The drives' velocity_actual is the windowed difference of their counts (the simulator's estimator)."""
    desc = ARM.description
    plant = JointPlant(desc, np.array(desc.home))
    plant.qd[:] = 0.3
    line = DriveLine(desc, plant, dt=1e-3)
    est = VelocityEstimator(CPR[0], 1e-3)
    est.reset(float(np.round(plant.q[0] * CPR[0])), 0.3 * CPR[0] * 1e-3)
    fw = line.drives[0]
    for k in range(1, 30):
        line.advance_to(k * 1e-3)
        v = est.update(float(np.round(plant.q[0] * CPR[0])))
        motor_rad_s = fw.read_raw("velocity_actual") * 0.01 * 2 * np.pi / 60.0
        assert motor_rad_s / desc.joints[0].actuator.ratio == pytest.approx(v, abs=2e-4)  # register's 0.01 rpm
    assert quantise(plant.q, CPR)[0] == pytest.approx(fw.read_raw("position_actual") / CPR[0], abs=1e-12)


def test_the_wrist_sensor_has_an_offset_and_a_tare_removes_it() -> None:
    bias = (4.0, -3.0, 2.5, 0.08, -0.06, 0.04)
    sim = SimRobot(ARM, SceneConfig(plate=None), sensor=SensorConfig(bias=bias), start=-0.2)
    q = sim.read().q
    raw = np.mean([sim.read().wrench for _ in range(200)], axis=0)
    assert np.allclose(raw - _weight(q), bias, atol=0.05)  # an unbiased sensor does not read the pen's weight
    robot = tare(sim, ARM)
    assert sim.t == 0.0  # the tare took the pre-roll; the task's clock starts now
    assert np.allclose(robot.tare.offset, bias, atol=0.05)
    after = np.mean([robot.read().wrench for _ in range(200)], axis=0)
    assert np.allclose(after, _weight(robot.read().q), atol=0.03)  # the pen's weight, and nothing else


def test_the_default_sensor_is_a_mini45_as_delivered_and_ideal_is_exact() -> None:
    real = SimRobot(ARM, SceneConfig(plate=None), seed=3)
    sc = real.sensor_config
    assert sc == SensorConfig.mini45(3)
    assert np.linalg.norm(sc.bias[:3]) > 0.5 and sc.force_drift > 0  # never zero: a task must tare
    ws = []
    for _ in range(2000):  # held by gravity compensation: the readings' spread is the filtered noise
        real.write(Command.torque(ARM.gravity_torque(real.read().q)))
        real.step()
        ws.append(real.read().wrench)
    # the 7 kHz records' noise (1/8 N) through the Net F/T's 52 Hz low-pass
    a1 = np.exp(-2 * np.pi * 52.0 / 7000.0)
    expect = ARM.description.sensor.force_noise * np.sqrt((1 - a1) / (1 + a1))
    assert np.array(ws)[200:, 0].std() == pytest.approx(expect, rel=0.25)
    ideal = SimRobot(ARM, SceneConfig(plate=None), sensing=Sensing.ideal())
    w = ideal.read().wrench
    assert np.array_equal(w, ideal.read().wrench)  # no noise
    assert not ideal.sensor_offset().any()  # no offset, no drift


def test_the_drift_is_slow_and_within_its_size() -> None:
    sim = SimRobot(
        ARM,
        SceneConfig(plate=None),
        sensor=SensorConfig(force_noise=0.0, torque_noise=0.0, force_drift=0.05, torque_drift=0.002),
    )
    drift = []
    for t in np.arange(0.0, 300.0, 0.5):
        sim.t = float(t)
        sim._drift_next = -np.inf  # evaluate at this time
        drift.append(sim.read().wrench)
    d = np.array(drift)
    d -= d.mean(axis=0)
    assert 0.01 < d[:, 0].std() < 0.1
    assert np.abs(np.diff(d[:, 0])).max() < 0.01  # at most 10 mN in half a second: a drift, not noise


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.floats(0.2, 2.0), st.floats(0.2, 3.0), st.floats(1.0, 5.0)), min_size=1, max_size=4),
    st.floats(0.25, 1.0),
    st.floats(-0.2, 0.2),
    st.floats(-0.01, 0.01),
)
def test_a_linear_drift_is_removed_exactly_between_the_pens_free_moments(
    presses: list[tuple[float, float, float]], last_gap: float, c: float, slope: float
) -> None:
    """Presses (a free gap of the pen, then a press of some force) and a final gap, under a drift linear in
    time: the offsets the free moments measure, interpolated between them, remove the drift exactly."""
    from itech_arm.control.compensation import rebiased

    dt = 0.001
    pieces, force = [], []
    for gap, length, f in presses:
        pieces += [np.zeros(int(gap / dt)), np.full(int(length / dt), f)]
    pieces.append(np.zeros(int(last_gap / dt)))
    force = np.concatenate(pieces)
    t = np.arange(len(force)) * dt
    g, offset, n = rebiased(t, force + c + slope * t)
    assert n == len(presses) + 1
    pressing = force > 0
    np.testing.assert_allclose(g[pressing], force[pressing], atol=1e-9)
    np.testing.assert_allclose(offset[pressing], c + slope * t[pressing], atol=1e-9)


def test_a_record_that_never_frees_the_pen_is_left_as_it_is() -> None:
    from itech_arm.control.compensation import rebiased

    t = np.arange(0.0, 2.0, 0.001)
    f = 2.0 + 0.01 * t
    g, offset, n = rebiased(t, f)
    assert n == 0 and not offset.any()
    np.testing.assert_array_equal(g, f)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(st.floats(0.02, 0.6), st.floats(-0.2, 0.2)), min_size=1, max_size=5),
    st.floats(0.5, 4.0),
)
def test_the_controllers_rebias_takes_the_offset_of_each_free_stretch_long_enough(
    stretches: list[tuple[float, float]], press: float
) -> None:
    """Free stretches of the pen (each with the sensor's offset then), separated by presses: a stretch of at
    least ``min_free`` s sets the offset to its own, a shorter one leaves the last; a press that begins within
    the stretch's last ``trim`` s (the filter's rise before the pen is known to touch) is not taken for
    drift."""
    from itech_arm.control.compensation import SensorRebias

    dt = 0.001
    rb = SensorRebias(dt, min_free=0.1, trim=0.03)
    expected = np.zeros(6)
    for length, fx in stretches:
        offset = np.array([fx, -0.5 * fx, 0.0, 0.0, 0.002, 0.0])
        ticks = int(round(length / dt))
        for k in range(ticks):
            rising = max(0.0, (k - (ticks - 20)) * 0.05)  # the next press already rising in the last 20 ms
            reading = offset + np.array([0.0, rising, 0.0, 0.0, 0.0, 0.0])
            rb.observe(True, reading - rb.offset)
        for _ in range(50):
            rb.observe(False, np.array([0.0, press, 0.0, 0.0, 0.0, 0.0]) + offset - rb.offset)
        if ticks * dt >= 0.1 - 1e-9:
            expected = offset
        np.testing.assert_allclose(rb.offset, expected, atol=1e-12)


def test_tasks_tare_the_sensor_with_the_pen_free() -> None:
    opened = open_robot(None, ARM, SceneConfig(), rate=1000.0, q0=ARM.home, seed=5)
    assert opened.tare is not None and opened.sim is not None
    assert np.allclose(opened.tare.offset, opened.sim.sensor_offset(), atol=0.03)  # bias and drift
    assert opened.tare.motion < 3e-3  # held (the position loop sags ~1 mrad under gravity before its integral acts)
    assert opened.sim.t == 0.0
    ideal = open_robot(Backend(ideal=True), ARM, SceneConfig(), rate=1000.0, q0=ARM.home)
    assert ideal.tare is not None and np.allclose(ideal.tare.offset, 0.0, atol=0.02)


SIMULATION_COMMANDS = (
    ["teach"],
    ["learn"],
    ["apply"],
    ["impedance"],
    ["demo"],
    ["sim", "track"],
    ["sim", "excite"],
    ["sim", "collide"],
)


@pytest.mark.parametrize("cmd", SIMULATION_COMMANDS, ids=" ".join)
def test_every_simulation_command_takes_ideal(cmd: list[str]) -> None:
    parser = build_parser()
    sub = parser
    for word in cmd:
        sub = next(a for a in sub._actions if a.__class__.__name__ == "_SubParsersAction").choices[word]  # type: ignore[attr-defined]
    assert any("--ideal" in a.option_strings for a in sub._actions)


def test_analyze_workspace_reports_the_encoders_tool_resolution() -> None:
    from itech_arm.tasks.analyze import encoder_resolution

    rng = np.random.default_rng(0)
    lo, hi = ARM.joint_limits
    r = encoder_resolution(ARM, rng.uniform(lo, hi, (500, 6)))
    w = r["worst_case_um"]
    assert 0 < w["5%"] <= w["50%"] <= w["95%"] <= w["max"] < 20.0  # a few um: the encoders are not the limit
    assert r["joint_count_urad"][0] == pytest.approx(2e6 * np.pi / (8192 * 160))


def test_the_controller_and_the_log_see_the_tared_reading_on_the_fused_loop() -> None:
    """The tare reaches the loop's fused data path (SimRobot.tick) too: the sensor subtracts it as the Net F/T's
    software bias does, so the controller and the log both read the pen's weight, not the raw offset."""
    from itech_arm.robot import Controller, State
    from itech_arm.run.loop import run_for

    opened = open_robot(None, ARM, SceneConfig(plate=None), rate=1000.0, q0=ARM.home, seed=5)
    assert opened.tare is not None and np.linalg.norm(opened.tare.offset[:3]) > 0.5  # a real offset to remove
    seen: list[np.ndarray] = []

    class Hold(Controller):
        def update(self, state: State) -> Command:
            seen.append(state.wrench.copy())
            return Command.torque(ARM.gravity_torque(state.q))

    log = run_for(opened.robot, Hold(), 0.3)
    weight = _weight(ARM.home)
    assert np.allclose(np.mean(seen, axis=0), weight, atol=0.05)
    assert np.allclose(log.wrench.mean(axis=0), weight, atol=0.05)


# --- the compiled sensing stage against its numpy reference ------------------------------------------------------
STAGE_CASES = {
    "mini45: filter, offset, drift, encoders, 4 ms estimate": {},
    "no filter: the data path's noise, offset and drift": {
        "sensor": SensorConfig(bias=(1.0, -2.0, 0.5, 0.02, -0.01, 0.03), force_drift=0.3, torque_drift=0.01),
    },
    "encoders without an estimate, a filter without drift": {
        "sensing": Sensing(velocity_window=0.0),
        "sensor": SensorConfig(filter_hz=30.0),
    },
    "an 8 ms estimate, exact angles": {"sensing": Sensing(encoders=False, velocity_window=0.008)},
}


@pytest.mark.parametrize("case", STAGE_CASES, ids=list(STAGE_CASES))
def test_the_compiled_sensing_stage_measures_what_the_numpy_stage_does(case: str) -> None:
    """The compiled data path's sensing stage (stepping.measure, inside the same compiled call as the physics) gives
    the numpy stage's (SimRobot._measure on compiled=False) encoders, estimates and wrench stream, to 1e-12, over
    4500 ticks of a pressing pen on a moving plate: past the noise blocks' 4096 rows, through the fused tick, the
    step-by-step path with second reads, a pre-roll, a drift evaluated every 10 ms, and a tare's software bias."""
    T = ARM.fk(ARM.home)
    T[1, 3] = 0.4005  # the pen half a millimetre into the plate
    sims = [
        SimRobot(
            ARM,
            SceneConfig(plate=PlateConfig()),
            plate_motion=Sine(amplitude=0.003, omega=3.0),
            q0=ARM.ik(T),
            seed=4,
            start=-0.05,
            compiled=c,
            **STAGE_CASES[case],  # type: ignore[arg-type]
        )
        for c in (True, False)
    ]
    fast, plain = sims
    assert fast._where[stepping.SENSING] >= 0 and plain._where[stepping.SENSING] < 0
    g = ARM.gravity_torque(fast.read().q)
    plain.read()
    n = 4500
    rows = np.zeros((2, n), dtype=TICK)
    q_true = np.zeros((n, 6))
    for k in range(n):
        tau = g + 1.5 * np.sin(0.004 * k + np.arange(6))
        if k == 2500:  # a tare's software bias: the readings from now on less it
            for s in sims:
                s.set_software_bias(s.sensor_offset())
        for i, s in enumerate(sims):
            if k % 4:
                s.tick(Command.torque(tau))
            else:
                s.write(Command.torque(tau))
                s.step()
                if k % 8 == 0:
                    s.read()  # a read between steps (a second one samples again where the sensor streams)
                s.read()
            rows[i, k] = s.record
        q_true[k] = fast.data.qpos[:6]
    np.testing.assert_array_equal(fast.data.qpos, plain.data.qpos)  # the same physics underneath
    np.testing.assert_array_equal(rows[0]["t"], rows[1]["t"])
    for name in ("q", "qd", "wrench"):
        np.testing.assert_allclose(rows[0][name], rows[1][name], rtol=0, atol=1e-12, err_msg=name)
    # what was compared is measured, not the truth: noise in the wrench, and (with encoders) counts in the angles
    assert np.diff(rows[0]["wrench"][:, 0]).std() > 1e-4
    assert (np.abs(rows[0]["q"] - q_true).max() > 1e-9) == fast.sensing.encoders
    if fast._ft_filter:  # the compiled stage's noise block ran out once and was drawn again
        assert fast._sense[stepping.S_FT_ROW] == n - stepping.FT_ROWS  # one row a period


@pytest.mark.parametrize("compiled", [True, False])
def test_exact_encoders_beside_a_realistic_wrist_sensor_report_the_true_joints(compiled: bool) -> None:
    # exact encoders with the Net F/T's filtered stream: read() used to return the joints of before the reset
    # (the filtered path skipped the encoders), and a tare holding there tripped the drive (1.57 rad error)
    sensing = Sensing(encoders=False, velocity_window=0.0, sensor=SensorConfig.mini45(seed=2))
    lo, hi = ARM.joint_limits
    q0 = lo + (hi - lo) * np.array([0.3, 0.6, 0.4, 0.55, 0.7, 0.35])
    sim = SimRobot(ARM, SceneConfig(plate=None), sensing=sensing, q0=q0, compiled=compiled)
    assert np.allclose(sim.read().q, q0, atol=1e-12)
    tared = tare(sim, ARM, seconds=0.2)  # holds where the encoders say the arm is
    assert tared.tare.motion < 0.01  # the position loop settling under gravity (about 1 mrad), not a fault
    for _ in range(5):
        tared.write(Command.torque(np.zeros(6)))
        tared.step()
    s = tared.read()
    assert np.array_equal(s.q, sim.data.qpos[:6]) and np.array_equal(s.qd, sim.data.qvel[:6])
