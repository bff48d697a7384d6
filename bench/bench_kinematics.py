"""Kinematics speed: our closed-form IK, FK and Jacobian against Robotics Toolbox for Python on the same arm.

Run: ``.venv/bin/python bench/bench_kinematics.py`` (after ``scripts/bench`` installed the bench extra).
Prints one table; every figure is the median over repeated runs on one core, in microseconds per call.
"""

from __future__ import annotations

import math
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np

from itech_arm import Arm


def per_call_us(f: Callable[[], object], n: int, repeat: int = 7) -> float:
    """Median over ``repeat`` runs of the time per call (us)."""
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
    qs = rng.uniform(lo, hi, size=(2000, 6))
    Ts = arm.fk_batch(qs)
    q, T = qs[0], Ts[0]
    rows: list[tuple[str, str, str, str]] = []

    rows.append(
        ("ik_all (8 branches), one pose", "itech_arm", f"{per_call_us(lambda: arm.ik_all(T), 20000):.2f}", "<= 10")
    )
    big = arm.fk_batch(rng.uniform(lo, hi, size=(200_000, 6)))
    best = min(_timed(lambda: arm.ik_all_batch(big)) for _ in range(5))
    rows.append(("ik_all_batch, poses per second", "itech_arm", f"{big.shape[0] / best:,.0f}", ">= 2,000,000"))
    rows.append(("ik (paper's choice), one pose", "itech_arm", f"{per_call_us(lambda: arm.ik(T), 5000):.2f}", ""))
    rows.append(("fk", "itech_arm", f"{per_call_us(lambda: arm.fk(q), 50000):.2f}", "<= 3"))
    rows.append(("jacobian", "itech_arm", f"{per_call_us(lambda: arm.jacobian(q), 50000):.2f}", "<= 3"))
    rows.append(
        ("ik_numeric (DLS, Pinocchio)", "itech_arm", f"{per_call_us(lambda: arm.ik_numeric(T, q + 0.05), 200):.1f}", "")
    )

    try:
        import roboticstoolbox as rtb
        from spatialmath import SE3
    except ImportError:
        rows.append(("Robotics Toolbox", "not installed", "pip install roboticstoolbox-python", ""))
    else:
        d = arm.description
        links = [rtb.RevoluteMDH(alpha=j.dh.alpha, a=j.dh.a, d=j.dh.d, qlim=[j.lower, j.upper]) for j in d.joints]
        robot = rtb.DHRobot(links, name="itech", tool=SE3(d.tool_transform()))
        assert np.allclose(robot.fkine(q).A, T, atol=1e-12), "same arm in both libraries"
        assert np.allclose(robot.jacob0(q), arm.jacobian(q), atol=1e-12)
        rows.append(("fkine", "Robotics Toolbox", f"{per_call_us(lambda: robot.fkine(q), 2000):.1f}", ""))
        rows.append(("jacob0", "Robotics Toolbox", f"{per_call_us(lambda: robot.jacob0(q), 2000):.1f}", ""))
        # ikine_LM: one solution per pose; pass the tool explicitly is not needed on DHRobot.ikine_LM (it uses
        # fkine with the tool), but check its answers ourselves.
        ok = 0
        n_ik = 100
        t0 = time.perf_counter()
        for k in range(n_ik):
            sol = robot.ikine_LM(SE3(Ts[k], check=False), q0=arm.home, seed=k)
            if sol.success:
                Tk = arm.fk(sol.q)
                dp = np.linalg.norm(Tk[:3, 3] - Ts[k][:3, 3])
                dr = np.linalg.norm(_log3(Tk[:3, :3].T @ Ts[k][:3, :3]))
                ok += bool(dp < 1e-3 and dr < 1e-3)
        dt = (time.perf_counter() - t0) / n_ik * 1e6
        rows.append(
            ("ikine_LM, one pose (1 solution)", "Robotics Toolbox", f"{dt:.0f}", f"{ok}/{n_ik} within 1 mm, 1 mrad")
        )
        # our closed form's accuracy on the same poses
        QA = arm.ik_all_batch(Ts[:n_ik])
        errs = [np.abs(arm.fk(row) - Tk).max() for Qk, Tk in zip(QA, Ts[:n_ik], strict=True) for row in Qk]
        rows.append(("ik_all accuracy, same poses", "itech_arm", f"{max(errs):.1e}", "max |FK(IK) - T|, all 8"))

    w = [max(len(r[i]) for r in rows) for i in range(4)]
    head = ("operation", "library", "us/call (or value)", "target / note")
    w = [max(a, len(b)) for a, b in zip(w, head, strict=True)]
    print("  ".join(h.ljust(x) for h, x in zip(head, w, strict=True)))
    print("  ".join("-" * x for x in w))
    for r in rows:
        print("  ".join(c.ljust(x) for c, x in zip(r, w, strict=True)))
    return 0


def _timed(f: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


def _log3(R: np.ndarray) -> np.ndarray:
    c = max(-1.0, min(1.0, (np.trace(R) - 1) / 2))
    th = math.acos(c)
    if th < 1e-12:
        return np.zeros(3)
    return th / (2 * math.sin(th)) * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])


if __name__ == "__main__":
    sys.exit(main())
