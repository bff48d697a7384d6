"""Simulation speed: MuJoCo's raw stepping against our control loops, side by side, as real-time factors.

Run: ``.venv/bin/python bench/bench_sim.py``. One core; every loop at 1 kHz control with one physics step per
tick, the arm pressing on the plate moving sinusoidally (30 mm, 2 rad/s) unless stated. Targets (issue 4):
physics + computed torque >= 100x real time; the teaching and hybrid controllers >= 50x.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable

import mujoco
import numpy as np

from itech_arm import Arm
from itech_arm.control import ComputedTorque, gains_for_bandwidth, reference_from
from itech_arm.robot import Command, Controller, Mode, State
from itech_arm.run.loop import Log, run
from itech_arm.sim import PlateConfig, SceneConfig, SimRobot, Sine
from itech_arm.trajectory import plan

SECONDS = 5.0


def median_rtf(f: Callable[[], float], repeat: int = 3) -> float:
    """Median real-time factor over ``repeat`` runs."""
    return statistics.median(f() for _ in range(repeat))


def pressing_sim(arm: Arm) -> tuple[SimRobot, np.ndarray]:
    T = arm.fk(arm.home)
    T[1, 3] = 0.4005  # the pen half a millimetre into the plate's rest surface
    q = arm.ik(T)
    sim = SimRobot(arm, SceneConfig(plate=PlateConfig()), plate_motion=Sine(amplitude=0.001, omega=2.0), q0=q)
    return sim, q


class Hold(Controller):
    """A constant torque: the cost of the loop without a control law."""

    def __init__(self, tau: np.ndarray) -> None:
        self.cmd = Command(Mode.TORQUE, tau)

    def update(self, state: State) -> Command:
        return self.cmd


def main() -> int:
    arm = Arm.default()
    n = int(SECONDS * 1000)
    rows: list[tuple[str, str]] = []

    sim, q = pressing_sim(arm)
    m, d = sim.model, sim.data

    def raw() -> float:
        t0 = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(m, d)
        return SECONDS / (time.perf_counter() - t0)

    rows.append(("MuJoCo mj_step alone (the scene: arm, pen, plate, sensors)", f"{median_rtf(raw):.0f}x"))

    def loop(ctrl_factory: Callable[[SimRobot, np.ndarray], Controller], logged: bool = True) -> Callable[[], float]:
        def f() -> float:
            s, q0 = pressing_sim(arm)
            ctrl = ctrl_factory(s, q0)
            return run(s, ctrl, n, log=Log.allocate(n) if logged else None).realtime_factor

        return f

    rows.append(
        (
            "physics + read/write/log, constant torque (the ceiling)",
            f"{median_rtf(loop(lambda s, q0: Hold(arm.gravity_torque(q0)))):.0f}x",
        )
    )
    path = plan(
        [q, q], vmax=arm.description.velocity_limits, amax=arm.description.acceleration_limits, duration=SECONDS + 1
    )
    kp, kd = gains_for_bandwidth(50.0)
    rows.append(
        (
            "physics + Eq. 28 computed torque (target >= 100x)",
            f"{median_rtf(loop(lambda s, q0: ComputedTorque(arm, reference_from(path.sample(1000.0)), kp, kd))):.0f}x",
        )
    )

    from itech_arm.control.reference import TaskReference
    from itech_arm.control.teaching import Stage1, Stage2

    rows.append(
        (
            "physics + stage 1 (Eq. 29), no operator (target >= 50x)",
            f"{median_rtf(loop(lambda s, q0: Stage1(arm))):.0f}x",
        )
    )
    t = np.arange(n + 1) / 1000.0
    Q = np.repeat(q[None], n + 1, axis=0)
    ref = TaskReference.from_joints(arm, t, Q, np.zeros_like(Q))
    rows.append(
        (
            "physics + stage 2 (Eq. 30-33) (target >= 50x)",
            f"{median_rtf(loop(lambda s, q0: Stage2(arm, ref, 1.0))):.0f}x",
        )
    )

    from itech_arm.control.hybrid import Hybrid
    from itech_arm.control.surface import ContactModel

    cm = ContactModel(10_000.0, 100.0, 0.40)
    rows.append(
        (
            "physics + hybrid force/position (Eq. 34-38) (target >= 50x)",
            f"{median_rtf(loop(lambda s, q0: Hybrid(arm, ref, np.full(n + 1, 2.5), cm))):.0f}x",
        )
    )

    from itech_arm.control.impedance import Impedance, ImpedanceGains

    x0 = ref.x[0]
    gains = ImpedanceGains.compliant_along()
    rows.append(
        (
            "physics + impedance (Eq. 39-41)",
            f"{median_rtf(loop(lambda s, q0: Impedance(arm, lambda tt: (x0, np.zeros(6)), gains))):.0f}x",
        )
    )
    w = max(len(r[0]) for r in rows)
    print(f"{'loop (1 kHz control, one physics step per tick, pen on the moving plate)':{w}}  real-time factor")
    print(f"{'-' * w}  ----------------")
    for r in rows:
        print(f"{r[0]:{w}}  {r[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
