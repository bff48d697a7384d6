"""Simulation speed: MuJoCo's own step against our control loops, side by side, as ratios within one run.

Run: ``.venv/bin/python bench/bench_sim.py [--repeats 5] [--ticks 3000] [--json] [--only hybrid]``. One core;
every loop at 1 kHz control with one physics step per tick, the pen pressing on the plate moving sinusoidally (1 mm,
2 rad/s).

Each repeat times every row once, back to back, in CPU time of this process (``time.process_time``: on a machine
shared with other work, wall time measures the neighbours as much as us), and divides ``mj_step`` alone's time
per tick by each row's: a ratio of 1 would be a loop as fast as MuJoCo's bare step. The table prints the median
ratio over the repeats and its range, the wall-clock real-time factor beside it, and the load average.

Rows:

* ``mj_step alone``: the issue's baseline, MuJoCo's step called from Python on the scene as the loops start it
  (zero torque: the arm falls away from the plate, and the plate's drive is left to itself).
* ``physics of the loops``: the same ``mj_step`` from compiled code with what every loop below does to the
  physics and nothing else: gravity-holding torque, the plate driven along its prescribed motion, the pen kept
  pressing on it. The contact this keeps costs MuJoCo more than the falling arm: it is the floor of the loops.
* the loops: ``run/loop.run`` on ``SimRobot`` with a constant torque (the read/write/log path), Eq. 28 computed
  torque, stage 1 (Eq. 29), stage 2 (Eq. 30-33), hybrid (Eq. 34-38) and impedance (Eq. 39-41), all on the
  simulator's default realistic sensing (encoder counts, the drive's velocity estimate, the Net F/T's filter,
  noise, offset and drift: ``SimRobot``'s sensing stage, compiled into its data path);
* ``read/write/log, exact sensing``: the read/write/log path with ``Sensing.ideal()`` (no sensing stage), to
  show what the realistic stage costs.

Columns: CPU time per tick; the ratio to ``mj_step alone`` (median and range over the repeats); the ratio to the
physics of the loops; the share of the row's wall time spent inside ``mj_step`` (MuJoCo's own step timer: what
is left is the loop's Python, Pinocchio and kernels, however loaded the machine); the wall-clock real-time
factor.

Targets (issue 16), as ratios to ``mj_step alone``: read/write/log >= 0.85, Eq. 28 >= 0.75, stage 1 >= 0.6,
stage 2, hybrid and impedance >= 0.4.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable

import mujoco
import numpy as np

from itech_arm import Arm
from itech_arm.compiled import kernel
from itech_arm.control import ComputedTorque, gains_for_bandwidth, reference_from
from itech_arm.robot import Command, Controller, Mode, State
from itech_arm.run.loop import Log, run
from itech_arm.sim import PlateConfig, SceneConfig, Sensing, SimRobot, Sine, stepping
from itech_arm.trajectory import plan

TARGETS = {
    "read/write/log": 0.85,
    "Eq. 28 computed torque": 0.75,
    "stage 1 (Eq. 29)": 0.6,
    "stage 2 (Eq. 30-33)": 0.4,
    "hybrid (Eq. 34-38)": 0.4,
    "impedance (Eq. 39-41)": 0.4,
}


def pressing_sim(arm: Arm, sensing: Sensing | None = None) -> tuple[SimRobot, np.ndarray]:
    T = arm.fk(arm.home)
    T[1, 3] = 0.4005  # the pen half a millimetre into the plate's rest surface
    q = arm.ik(T)
    plate = Sine(amplitude=0.001, omega=2.0)
    sim = SimRobot(arm, SceneConfig(plate=PlateConfig()), plate_motion=plate, q0=q, sensing=sensing)
    return sim, q


class Hold(Controller):
    """A constant torque: the cost of the loop without a control law."""

    def __init__(self, tau: np.ndarray) -> None:
        self.cmd = Command(Mode.TORQUE, tau)

    def update(self, state: State) -> Command:
        return self.cmd


@kernel
def physics_only(where: np.ndarray, buf: np.ndarray, n: int) -> None:
    """``n`` physics steps with the plate's drive set before each as SimRobot sets it (its block's rows, cycled)."""
    qpos = stepping.carray(stepping.at(where[stepping.QPOS]), where[stepping.NQ])
    qvel = stepping.carray(stepping.at(where[stepping.QVEL]), where[stepping.NV])
    dq, dv = where[stepping.DRIVE_Q], where[stepping.DRIVE_V]
    for k in range(n):
        row = where[stepping.PLATE] + 4 * (k % stepping.PLATE_TICKS)
        qpos[dq] = buf[row]
        qvel[dv] = buf[row + 1]
        stepping.mj_step(where[stepping.MODEL], where[stepping.DATA])


Run = tuple[Callable[[], None], mujoco.MjData]


def timed(run_: Run, ticks: int) -> tuple[float, float, float]:
    """(CPU s per tick, wall real-time factor, share of the wall time inside ``mj_step``) of a run of ``ticks``
    control periods (MuJoCo's own step timer: how much of the loop is physics, whatever the load)."""
    f, data = run_
    step_timer = data.timer[mujoco.mjtTimer.mjTIMER_STEP]
    step_timer.duration, step_timer.number = 0.0, 0
    c0, w0 = time.process_time(), time.perf_counter()
    f()
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    return cpu / ticks, ticks * 1e-3 / wall, step_timer.duration / wall


def rows(arm: Arm, n: int) -> dict[str, Callable[[], Run]]:
    """Every row as a function that runs ``n`` ticks from a fresh simulator (built outside the timing)."""
    from itech_arm.control.hybrid import Hybrid
    from itech_arm.control.impedance import Impedance, ImpedanceGains
    from itech_arm.control.reference import TaskReference
    from itech_arm.control.surface import ContactModel
    from itech_arm.control.teaching import Stage1, Stage2

    _, q = pressing_sim(arm)
    path = plan(
        [q, q], vmax=arm.description.velocity_limits, amax=arm.description.acceleration_limits, duration=n / 1e3 + 1
    )
    kp, kd = gains_for_bandwidth(50.0)
    t = np.arange(n + 1) / 1000.0
    Q = np.repeat(q[None], n + 1, axis=0)
    ref = TaskReference.from_joints(arm, t, Q, np.zeros_like(Q))
    x0 = ref.x[0]
    imp = ImpedanceGains.compliant_along()
    hold = arm.gravity_torque(q)
    controllers: dict[str, Callable[[], Controller]] = {
        "read/write/log": lambda: Hold(hold),
        "Eq. 28 computed torque": lambda: ComputedTorque(arm, reference_from(path.sample(1000.0)), kp, kd),
        "stage 1 (Eq. 29)": lambda: Stage1(arm),
        "stage 2 (Eq. 30-33)": lambda: Stage2(arm, ref, 1.0),
        "hybrid (Eq. 34-38)": lambda: Hybrid(arm, ref, np.full(n + 1, 2.5), ContactModel(10_000.0, 100.0, 0.40)),
        "impedance (Eq. 39-41)": lambda: Impedance(arm, lambda tt: (x0, np.zeros(6)), imp),
    }

    def raw() -> Run:
        sim, _ = pressing_sim(arm)
        m, d = sim.model, sim.data

        def f() -> None:
            for _ in range(n):
                mujoco.mj_step(m, d)

        return f, d

    def floor() -> Run:
        sim, _ = pressing_sim(arm)
        sim.write(Command.torque(hold))
        sim.step()
        return (lambda: physics_only(sim._where, sim._buf, n)), sim.data

    def loop(make: Callable[[], Controller], sensing: Sensing | None = None) -> Callable[[], Run]:
        def build() -> Run:
            sim, _ = pressing_sim(arm, sensing)
            ctrl = make()
            log = Log.allocate(n)

            def f() -> None:
                run(sim, ctrl, n, log=log)

            return f, sim.data

        return build

    exact = {"read/write/log, exact sensing": loop(controllers["read/write/log"], Sensing.ideal())}
    return {
        "mj_step alone": raw,
        "physics of the loops": floor,
        **{k: loop(v) for k, v in controllers.items()},
        **exact,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ticks", type=int, default=3000)
    ap.add_argument("--json", action="store_true")
    ap.add_argument(
        "--only", metavar="TEXT", action="append", default=None,
        help="only the rows whose name contains TEXT (repeatable; mj_step alone is always run, the ratios' base)",
    )  # fmt: skip
    args = ap.parse_args()
    arm = Arm.default()
    n = args.ticks
    builders = rows(arm, n)
    if args.only:
        builders = {k: v for k, v in builders.items() if k == "mj_step alone" or any(o in k for o in args.only)}
        if "physics of the loops" not in builders:
            builders["physics of the loops"] = rows(arm, n)["physics of the loops"]
    for name, warm in rows(arm, 300).items():  # compile or load every kernel, warm the caches
        if name in builders:
            warm()[0]()
    load0 = os.getloadavg()
    cpu: dict[str, list[float]] = {k: [] for k in builders}
    rtf: dict[str, list[float]] = {k: [] for k in builders}
    share: dict[str, list[float]] = {k: [] for k in builders}
    for _ in range(args.repeats):
        for name, build in builders.items():
            c, r, sh = timed(build(), n)
            cpu[name].append(c)
            rtf[name].append(r)
            share[name].append(sh)
    load1 = os.getloadavg()
    base = cpu["mj_step alone"]
    floor = cpu["physics of the loops"]
    table = []
    for name in builders:
        ratio = [b / c for b, c in zip(base, cpu[name], strict=True)]
        ratio_floor = [b / c for b, c in zip(floor, cpu[name], strict=True)]
        table.append(
            {
                "row": name,
                "us_per_tick": statistics.median(cpu[name]) * 1e6,
                "ratio": statistics.median(ratio),
                "ratio_min": min(ratio),
                "ratio_max": max(ratio),
                "ratio_to_physics": statistics.median(ratio_floor),
                "share_in_mj_step": statistics.median(share[name]),
                "realtime_factor": statistics.median(rtf[name]),
                "target": TARGETS.get(name),
            }
        )
    if args.json:
        print(json.dumps({"rows": table, "load": [load0, load1], "repeats": args.repeats, "ticks": n}, indent=2))
    else:
        print(
            f"{args.repeats} repeats x {n} ticks; load average {load0[0]:.1f} at start, {load1[0]:.1f} at end (2 cores)"
        )
        head = (
            f"{'row':30} {'CPU us/tick':>11} {'ratio to mj_step (range)':>26} {'to physics':>10} {'in mj_step':>10} "
            f"{'wall RTF':>8} {'target':>7}"
        )
        print(head)
        print("-" * len(head))
        for r in table:
            rng = f"{r['ratio']:.2f} ({r['ratio_min']:.2f}-{r['ratio_max']:.2f})"
            tgt = f">= {r['target']}" if r["target"] else ""
            mark = "" if not r["target"] else ("  met" if r["ratio"] >= r["target"] else "  missed")
            print(
                f"{r['row']:30} {r['us_per_tick']:11.1f} {rng:>26} {r['ratio_to_physics']:10.2f} "
                f"{100 * r['share_in_mj_step']:9.0f}% {r['realtime_factor']:7.0f}x {tgt:>7}{mark}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
