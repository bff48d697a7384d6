"""The MuJoCo plant: generated from the description file, consistent with Pinocchio, a spring contact of the
configured stiffness, an F/T sensor that measures what a real one would, and the Keler driver modes."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from itech_arm import Arm
from itech_arm.robot import Command
from itech_arm.sim import PlateConfig, Ramp, SceneConfig, SensorConfig, SimRobot, Sine, build_mjcf
from itech_arm.tasks.track import TrackSetup, track

ARM = Arm.default()
NOISELESS = SensorConfig(force_noise=0.0, torque_noise=0.0)


def test_names_other_tools_rely_on() -> None:
    root = ET.fromstring(build_mjcf(ARM.description))
    names = {(el.tag, el.get("name")) for el in root.iter() if el.get("name")}
    for j in range(1, 7):
        assert ("joint", f"joint{j}") in names
    for site in ("frame0", "tool", "ft_sensor"):
        assert ("site", site) in names
    assert ("body", "plate") in names and ("force", "ft_force") in names and ("torque", "ft_torque") in names


@settings(max_examples=30)
@given(arrays(np.float64, 6, elements=st.floats(0.0, 1.0)))
def test_tool_site_equals_fk(u: np.ndarray) -> None:
    lo, hi = ARM.joint_limits
    q = lo + (hi - lo) * u
    sim = SimRobot(ARM, SceneConfig(plate=None), q0=q)
    np.testing.assert_allclose(sim.tool_pose(), ARM.fk(q), atol=1e-9)
    m, d = sim.model, sim.data
    f0 = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "frame0")
    R0 = d.site_xmat[f0].reshape(3, 3)
    np.testing.assert_allclose(R0, ARM.description.mounting.rotation, atol=1e-12)


@settings(max_examples=30)
@given(
    arrays(np.float64, 6, elements=st.floats(-3, 3)),
    arrays(np.float64, 6, elements=st.floats(-2, 2)),
    arrays(np.float64, 6, elements=st.floats(-5, 5)),
    st.sampled_from([0.0, 1.5]),
)
def test_mujoco_inverse_dynamics_equals_pinocchio(
    q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, payload: float
) -> None:
    m = mujoco.MjModel.from_xml_string(
        build_mjcf(ARM.description, SceneConfig(plate=None, friction=False, payload_kg=payload))
    )
    d = mujoco.MjData(m)
    m.jnt_range[:] = [-10, 10]  # no limit constraints in the comparison
    d.qpos[:6], d.qvel[:6], d.qacc[:6] = q, qd, qdd
    mujoco.mj_inverse(m, d)
    tau = ARM.inverse_dynamics(q, qd, qdd, payload_kg=payload)
    np.testing.assert_allclose(d.qfrc_inverse[:6], tau, rtol=1e-9, atol=1e-9 * np.abs(tau).max())


def press(stiffness: float, force: float) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Push the pen into a still plate with a constant force along the normal; return the settled contact
    force, penetration, wrench reading and the tool rotation."""
    T = ARM.fk(ARM.home)
    T[1, 3] = 0.399
    q0 = ARM.ik(T)
    plate = PlateConfig(center=(0.24, 0.40, 0.0), stiffness=stiffness, damping=100.0)
    sim = SimRobot(ARM, SceneConfig(plate=plate, friction=False), sensor=NOISELESS, q0=q0)
    n = plate.normal()
    for _ in range(1500):
        s = sim.read()
        J = ARM.jacobian(s.q)
        sim.write(Command.torque(ARM.gravity_torque(s.q) + J[:3].T @ (force * n) - 20.0 * s.qd))
        sim.step()
    tr = sim.truth()
    return tr.contact_force, tr.penetration, sim.read().wrench, ARM.frame_pose(sim.read().q, "ft_sensor")[:3, :3]


@pytest.mark.parametrize("stiffness", [10_000.0, 2_000.0])
@pytest.mark.parametrize("force", [2.0, 8.0])
def test_static_press_is_a_spring(stiffness: float, force: float) -> None:
    fc, pen, w, Rs = press(stiffness, force)
    assert fc == pytest.approx(stiffness * pen, rel=0.05)
    assert 0.5 * force < fc < 2.0 * force  # the push reaches the plate (the arm is free to slide along it)
    # the sensor sees the plate's reaction (towards the robot) plus the pen's weight, in its own frame
    g0 = ARM.gravity * ARM.description.pen.mass
    expected = Rs.T @ (-fc * np.array([0.0, 1.0, 0.0]) + g0)
    np.testing.assert_allclose(w[:3], expected, atol=0.02 * fc + 0.01)


def test_sensor_reads_weight_still_and_hand_force_pushed() -> None:
    sim = SimRobot(ARM, SceneConfig(plate=None), sensor=NOISELESS)
    q = ARM.home
    for _ in range(300):
        sim.write(Command.position(q))
        sim.step()
    s = sim.read()
    Rs = ARM.frame_pose(s.q, "ft_sensor")[:3, :3]
    weight = Rs.T @ (ARM.gravity * ARM.description.pen.mass)
    np.testing.assert_allclose(s.wrench[:3], weight, atol=2e-3)
    still = s.wrench.copy()
    f = np.array([3.0, -2.0, 4.0])
    for _ in range(300):
        sim.write(Command.position(q))
        sim.apply_hand_wrench(f, point=sim.tool_pose()[:3, 3])
        sim.step()
    s = sim.read()
    np.testing.assert_allclose(s.wrench[:3], Rs.T @ f + weight, atol=2e-2)
    # the moment about the sensor origin of a force at the pen tip
    lever = sim.tool_pose()[:3, 3] - ARM.frame_pose(s.q, "ft_sensor")[:3, 3]
    np.testing.assert_allclose(s.wrench[3:] - still[3:], Rs.T @ np.cross(lever, f), atol=5e-3)


def test_sensor_noise_bias_and_range() -> None:
    sim = SimRobot(
        ARM,
        SceneConfig(plate=None),
        sensor=SensorConfig(bias=(1.0, 0, 0, 0, 0, 0.1), force_noise=0.05, torque_range=(0.05, 0.05, 0.05)),
        seed=3,
    )
    clean = SimRobot(ARM, SceneConfig(plate=None), sensor=NOISELESS)
    W = []
    for _ in range(2000):
        W.append(sim.read().wrench - clean.read().wrench)
    W = np.array(W)
    assert W[:, 0].mean() == pytest.approx(1.0, abs=0.01)
    assert W[:, 1].std() == pytest.approx(0.05, rel=0.1)
    r = sim.read().wrench
    assert np.all(np.abs(r[3:]) <= 0.05)  # torque range clips the biased reading


def test_backdriving_needs_the_papers_10_to_15_newtons() -> None:
    def moved(force: float, axis: int) -> float:
        sim = SimRobot(ARM, SceneConfig(plate=None))
        p0 = sim.tool_pose()[:3, 3].copy()
        f = np.zeros(3)
        f[axis] = force
        for _ in range(1000):
            s = sim.read()
            sim.write(Command.torque(ARM.gravity_torque(s.q)))
            sim.apply_hand_wrench(f, point=sim.tool_pose()[:3, 3])
            sim.step()
        return float(np.linalg.norm(sim.tool_pose()[:3, 3] - p0))

    for axis in range(3):
        assert moved(6.0, axis) < 2e-3, "6 N at the tool must not back-drive the arm"
    assert moved(15.0, 0) > 0.05 and moved(15.0, 2) > 0.05


def test_plate_follows_its_motion_and_spring_deflects() -> None:
    sim = SimRobot(ARM, plate_motion=Sine(amplitude=0.03, omega=2.0))
    for _ in range(800):
        sim.step()
    tr = sim.truth()
    assert tr.plate_y == pytest.approx(0.03 * np.sin(2.0 * 0.8), abs=1e-4)
    assert tr.surface_y == pytest.approx(tr.plate_y, abs=1e-4)  # nothing touches it: no deflection
    r = SimRobot(ARM, plate_motion=Ramp(rate=0.01, start=0.1, duration=0.2))
    for _ in range(500):
        r.step()
    assert r.truth().plate_y == pytest.approx(0.002, abs=1e-6)


def test_driver_modes() -> None:
    sim = SimRobot(ARM, SceneConfig(plate=None))
    target = ARM.home + np.array([0.1, -0.1, 0.1, -0.1, 0.1, 0.1])
    for _ in range(1500):
        sim.write(Command.position(target))
        sim.step()
    assert np.abs(sim.read().q - target).max() < 2e-3  # the position loop holds against gravity and friction
    v = np.array([0.2, 0.0, -0.2, 0.0, 0.3, 0.0])
    for _ in range(500):
        sim.write(Command.velocity(v))
        sim.step()
    assert np.abs(sim.read().qd - v).max() < 0.05
    for _ in range(500):
        sim.write(Command.velocity(v, closed_loop=False))
        sim.step()
    qd = sim.read().qd
    assert 0.0 < qd[4] < 0.3  # open loop: back-EMF damping, slower than asked under friction
    with pytest.raises(ValueError, match="NaN"):
        sim.write(Command.torque(np.full(6, np.nan)))
    sim.write(Command.torque(np.full(6, 500.0)))
    assert (sim.saturation.torque == 1).all()


def test_cubic_move_under_computed_torque_tracks_below_1_mrad() -> None:
    m = track(ARM, TrackSetup(profile="cubic"))
    assert m["rms_error_mrad"] < 1.0
    assert sum(m["torque_saturated_ticks"]) == 0  # (its speed is measured in bench/bench_sim.py, not asserted)


def test_payload_model_error_shows(tmp_path) -> None:  # type: ignore[no-untyped-def]
    ok = track(ARM, TrackSetup(payload_kg=2.0, model_payload_kg=2.0))
    wrong = track(ARM, TrackSetup(payload_kg=2.0, model_payload_kg=0.0))
    assert wrong["rms_error_mrad"] > 1.5 * ok["rms_error_mrad"]


def test_reset_refuses_a_start_mujoco_would_silently_reset() -> None:
    """A non-finite start rate would make MuJoCo reset its data on the first step (the arm teleported to zero
    angles with nothing said): refused at once."""
    sim = SimRobot(ARM, SceneConfig(plate=None))
    with pytest.raises(ValueError, match="qd0 must be 6 finite joint rates"):
        sim.reset(qd0=[0.0, 0.0, 0.0, 0.0, 0.0, float("nan")])
    with pytest.raises(ValueError, match="qd0 must be 6 finite"):
        sim.reset(qd0=[0.0] * 5)
    sim.reset(qd0=[0.0, 0.0, 0.0, 0.0, 0.0, 0.1])
    sim.step()
    assert np.abs(sim.read().q - ARM.home).max() < 0.01
