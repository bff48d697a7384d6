"""The pen-plate contact is the paper's spring-damper: a pen driven onto the plate at a known speed meets the
analytic answer from the first millisecond on (no rigid impact of an intermediate mass); the first touch's
bound; the bus that delays readings and commands."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from itech_arm import Arm
from itech_arm.robot import Command, Mode, Robot, State
from itech_arm.sim import PlateConfig, SceneConfig, SensorConfig, SimRobot
from itech_arm.sim.bus import Bus, BusTiming

ARM = Arm.default()
NOISELESS = SensorConfig(force_noise=0.0, torque_noise=0.0)


def spring_damper_force(t: np.ndarray, v: float, mass: float, k: float, c: float) -> np.ndarray:
    """A mass ``mass`` meeting a spring-damper ``k``, ``c`` at speed ``v`` at t = 0: ``m x'' + c x' + k x = 0``,
    ``x(0) = 0``, ``x'(0) = v``; the force ``k x + c x'`` (N) while it pushes (underdamped closed form)."""
    wn = math.sqrt(k / mass)
    z = c / (2.0 * math.sqrt(k * mass))
    wd = wn * math.sqrt(1.0 - z * z)
    e = np.exp(-z * wn * t)
    x = v / wd * e * np.sin(wd * t)
    xd = v * e * (np.cos(wd * t) - z * wn / wd * np.sin(wd * t))
    return np.where(t > 0, np.maximum(k * x + c * xd, 0.0), 0.0)


def drive_onto_plate(v: float, plate: PlateConfig, timestep: float = 0.001) -> tuple[float, np.ndarray, np.ndarray]:
    """The arm coasting (gravity and Coriolis compensated, no joint friction) with its tool moving at ``v`` along
    the plate normal from 0.4 mm before the surface; returns the tool's effective mass along the normal, the
    time since touch-down and the true contact force of every tick."""
    T = ARM.fk(ARM.home)
    gap = 0.0004
    T[1, 3] = plate.center[1] - gap
    q0 = ARM.ik(T)
    J = ARM.jacobian(q0)
    qd0 = np.linalg.solve(J, np.array([0.0, v, 0.0, 0.0, 0.0, 0.0]))
    D = ARM.mass_matrix(q0)
    mass = 1.0 / float(J[1] @ np.linalg.solve(D, J[1]))
    sim = SimRobot(ARM, SceneConfig(plate=plate, friction=False, timestep=timestep), sensor=NOISELESS, q0=q0)
    sim.reset(q0, qd0)
    t, f = [], []
    for _ in range(int(0.25 / sim.dt)):
        s = sim.read()
        sim.write(Command.torque(ARM.inverse_dynamics(s.q, s.qd, np.zeros(6))))
        t.append(sim.t)  # the contact force of this step is computed from the state at its start
        sim.step()
        f.append(sim.contact_force())
    return mass, np.array(t) - gap / v, np.array(f)


@pytest.mark.parametrize("v", [0.01, 0.03, 0.06])
def test_a_pen_driven_onto_the_plate_meets_the_analytic_spring_damper(v: float) -> None:
    plate = PlateConfig(center=(0.24, 0.40, 0.0))
    mass, t, f = drive_onto_plate(v, plate)
    fa = spring_damper_force(t, v, mass, plate.stiffness, plate.damping)
    # the touch-down (50 ms; later the arm's configuration, hence its effective mass, has changed)
    on = (t > 1e-6) & (t < 0.05)  # (at t = 0 itself the pen touches with no force yet)
    np.testing.assert_allclose(f[on], fa[on], rtol=0.01, atol=0.01)
    first = int(np.argmax(t > 1e-6))  # the first millisecond: c v + k v t, not a rigid impact
    assert f[first] == pytest.approx(plate.damping * v + plate.stiffness * v * t[first], rel=0.02)
    assert f.max() == pytest.approx(fa.max(), rel=0.03)


def test_a_heavy_surface_body_is_a_rigid_impact() -> None:
    """The old scene (a 0.5 kg surface body on the spring) stopped that mass rigidly in the first millisecond:
    about 0.55 N per mm/s of closing speed, several times the spring-damper's c v."""
    v = 0.03
    plate = PlateConfig(center=(0.24, 0.40, 0.0), surface_mass=0.5)
    _, _, f = drive_onto_plate(v, plate)
    first = int(np.argmax(f > 0))
    assert f[first : first + 2].max() > 3.0 * plate.damping * v


def test_the_first_touch_bound_without_authority_is_the_passive_impact() -> None:
    """With no motor authority the bound is the spring-damper stopping the tool's mass on its own."""
    from itech_arm.control.surface import ContactModel, first_touch_bound

    cm = ContactModel(10_000.0, 100.0, 0.4)
    t = np.linspace(0.0, 0.3, 30001)
    passive = spring_damper_force(t, 0.03, 120.0, cm.stiffness, cm.damping).max()
    assert first_touch_bound(0.03, cm, 120.0, 0.0, 0.0) == pytest.approx(passive, rel=0.01)
    # braking helps, reacting late costs about k v per second of delay
    fast = first_touch_bound(0.03, cm, 120.0, 3.0, 0.001)
    slow = first_touch_bound(0.03, cm, 120.0, 3.0, 0.005)
    assert fast < passive and slow - fast == pytest.approx(cm.stiffness * 0.03 * 0.004, rel=0.25)


class Clockwork(Robot):
    """A robot whose every reading is its own time (so a reading's age shows), and which records when each
    command reached it: a real implementation of the interface, to look through the bus with."""

    def __init__(self, dt: float = 0.001) -> None:
        self.dt = dt
        self.t = 0.0
        self.applied: list[tuple[float, float]] = []  # (time, command value)

    def read(self) -> State:
        v = np.full(6, self.t)
        return State(self.t, v.copy(), v.copy(), v.copy())

    def write(self, command: Command) -> None:
        if not self.applied or self.applied[-1][1] != command.value[0]:
            self.applied.append((self.t, float(command.value[0])))

    def step(self) -> None:
        self.t = round(self.t + self.dt, 9)


@settings(max_examples=20, deadline=None)
@given(
    st.sampled_from([1000.0, 500.0, 250.0]),
    st.integers(0, 6),
    st.integers(0, 6),
    st.integers(0, 2),
)
def test_the_bus_delays_readings_and_commands_and_never_errs_fast(
    rate: float, ft_ms: int, cmd_ms: int, jit_ms: int
) -> None:
    timing = BusTiming(rate=rate, ft_delay=ft_ms * 1e-3, command_delay=cmd_ms * 1e-3, jitter=jit_ms * 1e-3, seed=3)
    inner = Clockwork()
    bus = Bus(inner, timing)
    assert bus.dt == pytest.approx(1.0 / rate)
    sent: list[tuple[float, float]] = []
    for k in range(200):
        s = bus.read()
        age = s.t - s.wrench[0]
        if s.t > 0.02:  # (at the start there is no older sample yet)
            assert ft_ms * 1e-3 - 1e-9 <= age <= (ft_ms + jit_ms + 1) * 1e-3 + 1e-9
        np.testing.assert_allclose(s.q, s.t)  # the encoders are not delayed
        bus.write(Command.torque(np.full(6, float(k))))
        sent.append((s.t, float(k)))
        bus.step()
    times = dict((v, t) for t, v in inner.applied)
    for t_sent, v in sent[:-10]:
        if v in times:  # (a command overtaken within one inner period by the next is never applied: fine)
            lag = times[v] - t_sent
            assert cmd_ms * 1e-3 - 1e-9 <= lag <= (cmd_ms + jit_ms + 1) * 1e-3 + 1e-9
    applied = [v for _, v in inner.applied]
    assert applied == sorted(applied)  # delivered in the order sent


def test_a_command_on_its_way_is_the_one_sent_when_the_controller_reuses_its_buffer() -> None:
    """Controllers (stage 1 and 2, impedance, computed torque) return their own buffer, overwritten at the next
    update: the bus keeps what was sent. (It had kept the buffer: every delayed command arrived as the newest
    one, and those controllers ran behind a delayed bus as if there were no delay.)"""
    inner = Clockwork()
    bus = Bus(inner, BusTiming(rate=250.0, command_delay=0.006))
    buf = np.zeros(6)
    own = Command(Mode.TORQUE, buf)
    for k in range(40):
        buf[:] = float(k)
        bus.write(own)
        bus.step()
    lags = [t - v * 0.004 for t, v in inner.applied]
    assert [v for _, v in inner.applied] == [float(k) for k in range(len(lags))]  # each value, in turn
    assert all(0.006 - 1e-9 <= lag <= 0.007 + 1e-9 for lag in lags), lags


def test_bad_bus_timing_is_one_clear_line() -> None:
    with pytest.raises(ValueError, match="control rate"):
        BusTiming(rate=0.0)
    with pytest.raises(ValueError, match="ft delay must be 0-500 ms"):
        BusTiming(ft_delay=-0.001)
    with pytest.raises(ValueError, match="whole number"):
        Bus(Clockwork(0.001), BusTiming(rate=300.0))
