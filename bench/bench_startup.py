"""Start-up time of the commands that need no plotting, against the imports they cannot avoid.

Each command runs as a fresh process (the console script), ``--repeat`` times, the commands interleaved (one
round runs each once) so that a change in the machine's load reaches every row alike. The table prints the
median wall time, the median CPU time of the process (user + system: what the command costs, less sensitive to
other processes on a shared machine) and the target (0.35 s of wall time). The baselines beside them: Python
itself, ``import numpy`` (also with one BLAS thread, as the command line imports it), ``import pinocchio`` (the
kinematics commands need numpy; the dynamics ones Pinocchio), so that a slow, shared machine shows as a slow
baseline. The load average is printed before and after.

The commands run as after ``pip install``: with Python's bytecode cache (a first run of each writes it, then the
timed runs read it), even where ``PYTHONDONTWRITEBYTECODE`` is set in this shell; ``--no-bytecode`` times them
compiling every module from source instead (a read-only checkout without a cache).

``--before SRC`` times another checkout's package as well (its ``src`` directory on ``PYTHONPATH``, e.g. main's,
extracted with ``git archive main src | tar -x -C /tmp/main``), interleaved with this one, in two more columns.

    .venv/bin/python bench/bench_startup.py [--repeat 9] [--no-bytecode] [--before /tmp/main/src]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

EXE = Path(sys.executable).with_name("itech-arm")
TARGET = 0.35  # s, wall
POSE = ["0.24", "0.36531", "0", "3.14159265", "0", "0"]
COMMANDS: list[tuple[str, list[str]]] = [
    ("itech-arm --version", [str(EXE), "--version"]),
    ("itech-arm --help", [str(EXE), "--help"]),
    ("itech-arm fk --help", [str(EXE), "fk", "--help"]),
    ("itech-arm sim track --help", [str(EXE), "sim", "track", "--help"]),
    ("itech-arm study teaching --help", [str(EXE), "study", "teaching", "--help"]),
    ("itech-arm model", [str(EXE), "model"]),
    ("itech-arm fk Q", [str(EXE), "fk", "0", "1", "0", "1", "0", "0"]),
    ("itech-arm ik --pose P", [str(EXE), "ik", "--pose", *POSE]),
    ("itech-arm ik --all --pose P", [str(EXE), "ik", "--all", "--pose", *POSE]),
    ("itech-arm plan (no --out)", [str(EXE), "plan", "--from", *["0.1"] * 6, "--to", *["0.2"] * 6]),
    ("itech-arm export urdf", [str(EXE), "export", "urdf"]),
    ("itech-arm analyze torque", [str(EXE), "analyze", "torque"]),
]
# numpy as the command line imports it: main() sets OPENBLAS_NUM_THREADS=1 first (no BLAS thread pool to start)
ONE_THREAD = "import os; os.environ['OPENBLAS_NUM_THREADS'] = '1'; "
BASELINES: list[tuple[str, list[str]]] = [
    ("python -c pass", [sys.executable, "-c", "pass"]),
    ("python -c 'import numpy'", [sys.executable, "-c", "import numpy"]),
    ("python -c 'import numpy', 1 BLAS thread", [sys.executable, "-c", ONE_THREAD + "import numpy"]),
    ("python -c 'import pinocchio'", [sys.executable, "-c", "import pinocchio"]),
]


def run_once(argv: list[str], env: dict[str, str]) -> tuple[float, float, int]:
    """One run: wall time (s), the process's CPU time (user + system, s) and its exit code."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    return wall, usage.ru_utime + usage.ru_stime, proc.returncode


def child_env(bytecode: bool, cache: str) -> dict[str, str]:
    env = dict(os.environ)
    if bytecode:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    else:  # an empty cache that is never written: every module compiled from source, every time
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        env["PYTHONPYCACHEPREFIX"] = cache
    return env


def load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=9, help="runs per command (default 9)")
    ap.add_argument("--no-bytecode", action="store_true", help="compile every module from source in every run")
    ap.add_argument("--before", metavar="SRC", help="also time the package in SRC (put first on PYTHONPATH)")
    args = ap.parse_args()
    rows = [(name, argv, None) for name, argv in BASELINES] + [(name, argv, TARGET) for name, argv in COMMANDS]
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as cache:
        env = child_env(not args.no_bytecode, cache)
        envs = {"now": env}
        if args.before:
            envs["before"] = {
                **env,
                "PYTHONPATH": os.pathsep.join([args.before, *env.get("PYTHONPATH", "").split(os.pathsep)]),
            }
        print(f"load average (1, 5, 15 min) before: {load()}; {os.cpu_count()} cores; python {sys.version.split()[0]}")
        for which, e in envs.items():  # warm-up: the bytecode cache, the file cache
            for name, argv, _ in rows:
                _, _, code = run_once(argv, e)
                if code != 0:
                    raise SystemExit(f"{name} ({which}): exit code {code}")
        walls: dict[tuple[str, str], list[float]] = {(w, name): [] for w in envs for name, _, _ in rows}
        cpus: dict[tuple[str, str], list[float]] = {(w, name): [] for w in envs for name, _, _ in rows}
        for _ in range(args.repeat):
            for name, argv, _ in rows:
                for which, e in envs.items():
                    wall, cpu, _ = run_once(argv, e)
                    walls[which, name].append(wall)
                    cpus[which, name].append(cpu)
        after = load()
    width = max(len(name) for name, _, _ in rows)
    title = f"start-up, median of {args.repeat} ({'no bytecode cache' if args.no_bytecode else 'bytecode cached'})"
    before = "  before: wall [s]   CPU [s]" if args.before else ""
    print(f"{title:{width}}  wall [s]   CPU [s]  target  met{before}")
    for name, _, target in rows:
        t = statistics.median(walls["now", name])
        met = "-" if target is None else ("yes" if t <= target else "NO")
        tgt = "-" if target is None else f"{target:.2f}"
        line = f"{name:{width}}  {t:8.3f}  {statistics.median(cpus['now', name]):8.3f}  {tgt:>6}  {met:>3}"
        if args.before:
            line += (
                f"  {statistics.median(walls['before', name]):16.3f}  {statistics.median(cpus['before', name]):8.3f}"
            )
        print(line)
    print(f"load average after: {after}")


if __name__ == "__main__":
    main()
