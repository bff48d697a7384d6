"""The controllers' compiled code loaded before a real-time loop starts.

The per-tick algebra of the controllers and the simulator's data path runs in numba kernels
(:mod:`itech_arm.compiled`), compiled for the types of their arguments at their first call and cached on disk
(``__pycache__``). On a fresh install the cache is empty, and the first call compiles: measured on a cold cache,
``apply`` spent 14.9 s in its first control tick, 0.85 s at the first contact and 3.9 s at the surface
observer's first refit. In the simulator that only costs time; on the arm it stalls the loop past the drives'
500 ms watchdog, and the drives fault (the arm holds, the run fails; seen through the hil stack: "drive 1
faulted: watchdog" on every first run from a new checkout).

:func:`load_kernels` calls every per-tick kernel once, as the controllers call them, on synthetic states: the
computed torque of Eq. 28 (with Pinocchio's C++ RNEA, :mod:`itech_arm.dynamics.native`, built here on a first run
if set-up did not), stage 1 and stage 2 (Eq. 29-33), the hybrid controller (Eq. 34-38) through a pressed
contact on a moving surface long enough for the observer's tracker, its model fit and its refits (on a backend's
own arrays, as the loop's compiled tick takes them: its whole tick on Pinocchio's C++ then, and that tick as the C
function the simulator's block of ticks calls; and briefly with the normal estimated), the impedance
controller (Eq. 41, with and without its prediction across a slow loop's delay) and the simulator's data path.
The backend factory calls it before it opens the real arm (:func:`itech_arm.run.backend.open_robot`); from a warm
cache it takes about a second.
"""

from __future__ import annotations

import math

import numpy as np

from itech_arm.arm import Arm
from itech_arm.robot import Command, State


def load_kernels(arm: Arm) -> None:
    """Compile (an empty cache) or load (a warm one) every per-tick kernel of the controllers and the simulator
    (see the module docstring). Nothing it builds outlives the call."""
    from itech_arm.control import ComputedTorque, gains_for_bandwidth, reference_from
    from itech_arm.control.compensation import ToolCompensation
    from itech_arm.control.hybrid import Delays, Hybrid
    from itech_arm.control.impedance import Impedance, ImpedanceGains
    from itech_arm.control.reference import TaskReference
    from itech_arm.control.surface import ContactModel
    from itech_arm.control.teaching import Stage1, Stage2
    from itech_arm.sim import SceneConfig, Sensing, SimRobot
    from itech_arm.trajectory.profiles import plan

    q = arm.home.copy()
    zero = np.zeros(6)
    d = arm.description
    path = plan([q, q + 0.01], vmax=d.velocity_limits, amax=d.acceleration_limits)
    ComputedTorque(arm, reference_from(path), *gains_for_bandwidth([12.0] * 6), friction=True).update(
        State(0.0, q.copy(), zero.copy(), zero.copy())
    )  # (its native tick too: Pinocchio's C++ RNEA, built on a first run, and eq28_tick_at)
    from itech_arm.control.computed_torque import eq28_tick_address
    from itech_arm.sim import stepping

    eq28_tick_address()  # (that tick as the C function the simulator's block of ticks calls)
    stepping.typed_ticks_from()
    n = 1500  # 1.5 s at 1 kHz: the hybrid's contact long enough for the observer's model and its refits
    t = np.arange(n, dtype=np.float64) * 1e-3
    Q = np.repeat(q[None], n, axis=0)
    ref = TaskReference.from_joints(arm, t, Q, np.zeros_like(Q))
    short = TaskReference.from_joints(arm, t[:3], Q[:3], np.zeros((3, 6)))
    # (stage 2 behind a bus too: its friction at the recording's rate, interpolated by sample_between)
    for ctrl in (Stage1(arm), Stage2(arm, short, 1.0), Stage2(arm, short, 1.0, command_delay=1e-3, hold=5e-4)):
        ctrl.update(State(0.0, q.copy(), zero.copy(), zero.copy()))
    # the hybrid, pressing on a surface that moves (the force 2 N + 1 N sin(2 t), the encoders still): the
    # reading is the pen's weight as the sensor sees it plus the contact force along the normal (frame 0)
    normal = np.array([0.0, 1.0, 0.0])
    R_s = arm.frame_pose(q, "ft_sensor")[:3, :3]
    weight = ToolCompensation(arm).weight_wrench(R_s)
    y0 = float(normal @ arm.fk(q)[:3, 3])
    # (on one set of arrays refilled every tick, as a backend's own buffers: the whole tick on them, by address;
    # then, briefly, with the normal estimated: the observer's and the normal axis's Python on their kernels)
    contact = ContactModel(10_000.0, 100.0, y0)
    own = (q.copy(), zero.copy(), weight.copy())
    for hybrid, ticks, fresh in (
        (Hybrid(arm, ref, np.full(n, 2.0), contact, delays=Delays(0.003, 0.002)), n, False),
        (Hybrid(arm, ref, np.full(n, 2.0), contact, delays=Delays(0.003, 0.002), estimate_normal=True), 100, True),
    ):
        for k in range(ticks):
            f = 2.0 + math.sin(2.0 * t[k])
            q_k, qd_k, wrench = (q.copy(), zero.copy(), weight.copy()) if fresh else own
            wrench[:] = weight
            wrench[:3] += R_s.T @ (-f * normal)
            hybrid.update(State(float(t[k]), q_k, qd_k, wrench))
    from itech_arm.control.hybrid import hybrid_native_tick_address

    hybrid_native_tick_address()  # (the hybrid's native tick, run above, as the C function of the block of ticks)
    x0 = ref.x[0].copy()

    def hold(_: float) -> tuple[np.ndarray, np.ndarray]:
        return x0, np.zeros(6)

    gains = ImpedanceGains.compliant_along(1, 80.0, 40.0)
    for impedance in (
        Impedance(arm, hold, gains),
        Impedance(arm, hold, gains, predict=(0.01, 0.01, 0.003, 0.005), contact=(1, ContactModel(10_000.0, 100.0, y0))),
    ):
        for k in range(3):
            impedance.update(State(k * 0.01, q.copy(), zero.copy(), weight.copy()))
    # every entry of the simulator's data path (sim/stepping.py): the fused tick, write + step (advance, with the
    # realistic sensing stage inside), and a second read between steps (sense) on exact sensing
    torque = Command.torque(arm.gravity_torque(q))
    for sensing in (None, Sensing.ideal()):
        sim = SimRobot(arm, SceneConfig(plate=None), sensing=sensing)
        sim.tick(torque)
        sim.write(torque)
        sim.step()
        sim.read()
        sim.read()
