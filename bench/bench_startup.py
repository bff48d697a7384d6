"""Start-up time of the commands that need no plotting, against the imports they cannot avoid.

Each command runs as a fresh process (the console script), ``--repeat`` times; the table prints the median
wall time and the target (0.35 s). The baselines beside them: Python itself, ``import numpy``, ``import
pinocchio`` (the kinematics commands need both), so that a slow, shared machine shows as a slow baseline.

    .venv/bin/python bench/bench_startup.py [--repeat 7]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

EXE = Path(sys.executable).with_name("itech-arm")
TARGET = 0.35  # s
POSE = ["0.24", "0.36531", "0", "3.14159265", "0", "0"]
COMMANDS: list[tuple[str, list[str]]] = [
    ("itech-arm --version", [str(EXE), "--version"]),
    ("itech-arm --help", [str(EXE), "--help"]),
    ("itech-arm model", [str(EXE), "model"]),
    ("itech-arm fk Q", [str(EXE), "fk", "0", "1", "0", "1", "0", "0"]),
    ("itech-arm ik --pose P", [str(EXE), "ik", "--pose", *POSE]),
    ("itech-arm ik --all --pose P", [str(EXE), "ik", "--all", "--pose", *POSE]),
    ("itech-arm plan (no --out)", [str(EXE), "plan", "--from", *["0.1"] * 6, "--to", *["0.2"] * 6]),
    ("itech-arm export urdf", [str(EXE), "export", "urdf"]),
    ("itech-arm analyze torque", [str(EXE), "analyze", "torque"]),
]
BASELINES: list[tuple[str, list[str]]] = [
    ("python -c pass", [sys.executable, "-c", "pass"]),
    ("python -c 'import numpy'", [sys.executable, "-c", "import numpy"]),
    ("python -c 'import pinocchio'", [sys.executable, "-c", "import pinocchio"]),
]


def median_time(argv: list[str], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=7, help="runs per command (default 7)")
    args = ap.parse_args()
    rows = [(name, median_time(argv, args.repeat), None) for name, argv in BASELINES]
    rows += [(name, median_time(argv, args.repeat), TARGET) for name, argv in COMMANDS]
    width = max(len(r[0]) for r in rows)
    print(f"{'start-up (median of ' + str(args.repeat) + ')':{width}}  {'time [s]':>9}  {'target':>7}  met")
    for name, t, target in rows:
        met = "-" if target is None else ("yes" if t <= target else "NO")
        tgt = "-" if target is None else f"{target:.2f}"
        print(f"{name:{width}}  {t:9.3f}  {tgt:>7}  {met}")


if __name__ == "__main__":
    main()
