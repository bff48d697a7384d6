"""Momentum observer speed: one update per control tick, against the 1 ms budget of a 1 kHz loop.

Run: ``.venv/bin/python bench/bench_observer.py`` (or ``scripts/bench bench/bench_observer.py``). Prints the
median time (us) of one observer update (D(q) by CRBA, C(q, qd) and g(q) at the previous tick, friction), of
the tool-wrench estimate (J^T)^+ r, and of the collision monitor's extra work per tick (the observer plus the
wrist sensor's share and the thresholds), on one core. Target: the observer below 5% of the 1 ms period.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable

import numpy as np

from itech_arm import Arm
from itech_arm.control.collision import CollisionDetector, Thresholds
from itech_arm.dynamics.observer import FirstOrder, MomentumObserver

TARGET_US = 50.0


def per_call_us(f: Callable[[], object], n: int = 2000, repeat: int = 9) -> float:
    """Median over ``repeat`` runs of the time per call (us)."""
    f()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            f()
        times.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(times)


def main() -> int:
    arm = Arm.default()
    rng = np.random.default_rng(0)
    lo, hi = arm.joint_limits
    q = rng.uniform(lo, hi)
    qd = rng.uniform(-1.0, 1.0, 6)
    tau = rng.uniform(-5.0, 5.0, 6)
    obs = MomentumObserver(arm.description, 100.0)
    obs.update(q, qd, tau)
    filt = FirstOrder(100.0, 1e-3)
    det = CollisionDetector(Thresholds(np.ones(6), np.zeros(6), np.ones(6)))
    slow = np.zeros(6, dtype=bool)
    zeros = np.zeros(6)

    def monitor_tick() -> None:
        r = obs.update(q, qd, tau)
        s = filt.update(tau)
        det.check(0.0, r - s, zeros, slow)

    rows = [
        ("observer update (D, C, g, friction)", per_call_us(lambda: obs.update(q, qd, tau))),
        ("tool wrench (J^T)^+ r", per_call_us(lambda: obs.tool_wrench(q))),
        ("collision monitor tick (observer + filter + check)", per_call_us(monitor_tick)),
    ]
    print(f"{'per control tick':<52} {'us':>8}")
    for name, us in rows:
        print(f"{name:<52} {us:8.1f}")
    ok = rows[0][1] < TARGET_US
    print(
        f"observer: {rows[0][1]:.1f} us = {rows[0][1] / 10:.1f}% of a 1 ms period (target < {TARGET_US / 10:.0f}%): "
        f"{'met' if ok else 'MISSED'}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
