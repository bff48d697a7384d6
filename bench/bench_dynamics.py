"""Dynamics speed: the terms a control step needs (D, C, g, J) and inverse dynamics, through our API, through
Pinocchio's raw calls, and through Robotics Toolbox for Python, on the same arm in one run.

Run: ``.venv/bin/python bench/bench_dynamics.py`` (``scripts/bench`` runs it with the bench extra installed).
First checks that the three agree numerically, then prints one table: the median over repeated runs on one
core, in microseconds per call at one state. Target: our API at most twice Pinocchio's raw calls.
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from itech_arm import Arm
from itech_arm.dynamics.crosscheck import rtb_robot

TARGET_RATIO = 2.0


def per_call_us(f: Callable[[], object], n: int, repeat: int = 9) -> float:
    """Median over ``repeat`` runs of the time per call (us)."""
    return side_by_side([f], n, repeat)[0]


def side_by_side(fs: list[Callable[[], object]], n: int, repeat: int = 15) -> list[float]:
    """Per-call medians (us) of several functions timed in alternation, so that a change in the machine's load
    during the run affects them alike."""
    for f in fs:
        f()
    times: list[list[float]] = [[] for _ in fs]
    for _ in range(repeat):
        for k, f in enumerate(fs):
            t0 = time.perf_counter()
            for _ in range(n):
                f()
            times[k].append((time.perf_counter() - t0) / n * 1e6)
    return [statistics.median(t) for t in times]


def main() -> int:
    arm = Arm.default()
    lo, hi = arm.joint_limits
    rng = np.random.default_rng(0)
    q = rng.uniform(lo, hi)
    qd = rng.uniform(-1.0, 1.0, 6)
    qdd = rng.uniform(-4.0, 4.0, 6)
    model = arm.dynamics.model
    data = model.createData()
    fid = arm.tool_frame
    LWA = pin.LOCAL_WORLD_ALIGNED

    ours = {
        "D (mass matrix)": lambda: arm.mass_matrix(q),
        "C (Coriolis matrix)": lambda: arm.coriolis_matrix(q, qd),
        "g (gravity)": lambda: arm.gravity_torque(q),
        "J (tool Jacobian)": lambda: arm.jacobian(q),
        "inverse dynamics": lambda: arm.inverse_dynamics(q, qd, qdd),
    }
    raw = {
        "D (mass matrix)": lambda: pin.crba(model, data, q),
        "C (Coriolis matrix)": lambda: pin.computeCoriolisMatrix(model, data, q, qd),
        "g (gravity)": lambda: pin.computeGeneralizedGravity(model, data, q),
        "J (tool Jacobian)": lambda: pin.computeFrameJacobian(model, data, q, fid, LWA),
        "inverse dynamics": lambda: pin.rnea(model, data, q, qd, qdd),
    }
    four = ("D (mass matrix)", "C (Coriolis matrix)", "g (gravity)", "J (tool Jacobian)")

    # they must agree before their speeds mean anything
    for k in ours:
        assert np.array_equal(ours[k](), raw[k]()), f"{k}: our API differs from Pinocchio's call"
    rtb: dict[str, Callable[[], object]] = {}
    try:
        robot = rtb_robot(arm.description)
    except ImportError:
        robot = None
    if robot is not None:
        rtb = {
            "D (mass matrix)": lambda: robot.inertia(q),
            "C (Coriolis matrix)": lambda: robot.coriolis(q, qd),
            "g (gravity)": lambda: robot.gravload(q),
            "J (tool Jacobian)": lambda: robot.jacob0(q),
            "inverse dynamics": lambda: robot.rne(q, qd, qdd),
        }
        worst = max(float(np.abs(np.asarray(rtb[k]()) - ours[k]()).max()) for k in ours)
        assert worst < 1e-8, f"Robotics Toolbox and Pinocchio differ by {worst:.1e}"

    def all_four(terms: dict[str, Callable[[], object]]) -> Callable[[], None]:
        fs = [terms[k] for k in four]

        def f() -> None:
            for g in fs:
                g()

        return f

    rows: list[tuple[str, str, str, str, str]] = []
    n = 5000
    t_raw4, t_our4 = side_by_side([all_four(raw), all_four(ours)], n, repeat=41)
    t_rtb4 = per_call_us(all_four(rtb), 20, repeat=5) if rtb else float("nan")
    ratio4 = t_our4 / t_raw4
    verdict = "ok" if ratio4 <= TARGET_RATIO else "MISSED"
    rows.append(
        (
            "D + C + g + J (one control step)",
            f"{t_our4:.2f}",
            f"{t_raw4:.2f}",
            f"{t_rtb4:,.0f}" if rtb else "not installed",
            f"{ratio4:.2f} (<= {TARGET_RATIO:g}: {verdict})",
        )
    )
    for k in (*four, "inverse dynamics"):
        t_r, t_o = side_by_side([raw[k], ours[k]], n)
        t_t = per_call_us(rtb[k], 20 if k == "C (Coriolis matrix)" else 300, repeat=5) if rtb else float("nan")
        ratio = f"{t_o / t_r:.2f}"
        if k == "inverse dynamics":
            ratio += f" (<= {TARGET_RATIO:g}: {'ok' if t_o / t_r <= TARGET_RATIO else 'MISSED'})"
        rows.append((k, f"{t_o:.2f}", f"{t_r:.2f}", f"{t_t:,.1f}" if rtb else "not installed", ratio))

    head = ("one state", "itech_arm API", "Pinocchio raw", "Robotics Toolbox", "ours / raw")
    w = [max(len(r[i]) for r in [*rows, head]) for i in range(5)]
    print("  ".join(h.ljust(x) for h, x in zip(head, w, strict=True)))
    print("  ".join("-" * x for x in w))
    for r in rows:
        print("  ".join(c.ljust(x) for c, x in zip(r, w, strict=True)))
    agree = "identical results" + (", Robotics Toolbox within 1e-8 of them" if rtb else "")
    print(f"(us per call, median; our API and Pinocchio's calls give {agree}; Robotics Toolbox: inertia, coriolis,")
    print(" gravload, jacob0, rne on a DHRobot of the same description)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
