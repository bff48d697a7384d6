"""A study across the machine's cores: ``study teaching`` one case after another against ``--workers N``.

Run: ``.venv/bin/python bench/bench_study.py [--repeats 2] [--workers 2] [--k 0.5 1] [--stiffness 10000 2000]
[--no-rrd]``.

Each repeat runs the command line a user types, ``itech-arm study teaching --k 0.5 1 --stiffness 10000 2000``
(the word ITECH: two stage-1 runs, then four stage-2 runs; with workers each stage 2 starts as soon as its stage 1
is done), first with ``--workers 1`` and then with ``--workers N``, back to back, as fresh processes. Per run:

* wall time, and the speed-up: the serial run's wall time over the parallel one's of the same repeat;
* CPU time of the whole process tree (the command, the fork server, the workers), sampled from /proc every
  0.1 s: what the parallel run costs beyond the serial one (each worker imports and loads the compiled kernels
  on its own);
* the CPU-bound speed-up: the serial run's CPU time over the parallel run's longest chain (the command's own
  CPU time plus its busiest worker's). On an idle machine with a core per worker the wall time would follow the
  CPU time, so this is the speed-up the machine would give without neighbours (an estimate: a worker that
  waits for a case it needs is not counted);
* the load average (1 min) before and after: the machine is shared, and a parallel run cannot go faster than
  the cores the neighbours leave it. ``cores free`` is the number of cores minus the load before the run
  (excluding ours), a rough bound on the speed-up the machine allowed at that moment;
* whether the study's rows (every figure of study.json) are the same as the serial run's.

Target (issue 16): at least 1.7x on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

EXE = Path(sys.executable).with_name("itech-arm")
TARGET = 1.7
TICK = os.sysconf("SC_CLK_TCK")


@dataclass
class Run:
    workers: int
    wall: float
    cpu: float
    chain_cpu: float
    load_before: float
    load_after: float
    rows: list[dict[str, float]]
    code: int


def _stats() -> dict[int, tuple[int, float]]:
    """Every process's parent and CPU seconds so far (user + system)."""
    out: dict[int, tuple[int, float]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat", encoding="ascii") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        out[int(d)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / TICK)
    return out


class TreeCPU:
    """CPU seconds of a process and all its descendants, each process's last sample summed."""

    def __init__(self, root: int) -> None:
        self.root = root
        self.last: dict[int, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()

    def _poll(self) -> None:
        while not self._stop.is_set():
            stats = _stats()
            tree = {self.root}
            grew = True
            while grew:
                grew = False
                for pid, (ppid, _) in stats.items():
                    if ppid in tree and pid not in tree:
                        tree.add(pid)
                        grew = True
            for pid in tree:
                if pid in stats:
                    self.last[pid] = stats[pid][1]
            self._stop.wait(0.1)

    def stop(self) -> tuple[float, float]:
        """The tree's CPU seconds, and those of its longest chain: the command plus its busiest descendant."""
        self._stop.set()
        self._thread.join()
        others = [c for pid, c in self.last.items() if pid != self.root]
        return sum(self.last.values()), self.last.get(self.root, 0.0) + max(others, default=0.0)


def run_study(workers: int, args: argparse.Namespace, out: Path) -> Run:
    argv = [str(EXE), "study", "teaching", "--k", *map(str, args.k), "--stiffness", *map(str, args.stiffness)]
    argv += ["--text", args.text, "--workers", str(workers), "--json", "--out", str(out)]
    if args.no_rrd:
        argv.append("--no-rrd")
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    cpu = TreeCPU(proc.pid)
    stdout, _ = proc.communicate()
    wall = time.perf_counter() - t0
    total, chain = cpu.stop()
    rows = json.loads(stdout)["rows"] if proc.returncode == 0 else []
    return Run(workers, wall, total, chain, load0, os.getloadavg()[0], rows, proc.returncode)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=2, help="serial + parallel pairs (default 2)")
    ap.add_argument("--workers", type=int, default=2, help="the parallel run's workers (default 2)")
    ap.add_argument("--k", type=float, nargs="+", default=[0.5, 1.0], help="the study's gains K")
    ap.add_argument("--stiffness", type=float, nargs="+", default=[10000.0, 2000.0], help="its stiffnesses")
    ap.add_argument("--text", default="ITECH", help="the word written (default ITECH, the study's)")
    ap.add_argument("--json", action="store_true", help="the runs as JSON")
    ap.add_argument(
        "--no-rrd", action="store_true",
        help="the study without its recordings (a serial run writes them on the free core, a parallel one has none)",
    )  # fmt: skip
    args = ap.parse_args()
    cores = len(os.sched_getaffinity(0))
    runs: list[tuple[Run, Run]] = []
    ks, ss = " ".join(map(str, args.k)), " ".join(map(str, args.stiffness))
    if not args.json:  # (each pair printed as it finishes: a long bench interrupted keeps what it measured)
        print(f"itech-arm study teaching --text {args.text} --k {ks} --stiffness {ss}; {cores} cores, target >= "
              f"{TARGET}x with --workers {args.workers}{' (--no-rrd)' if args.no_rrd else ''}")  # fmt: skip
        head = f"{'repeat':>6}  {'workers':>7}  {'wall [s]':>8}  {'CPU [s]':>8}  {'load before/after':>17}"
        print(head + f"  {'cores free':>10}  {'speed-up':>8}  {'CPU-bound':>9}  {'same rows':>9}  exit", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench-study-") as tmp:
        for i in range(args.repeats):
            s = run_study(1, args, Path(tmp) / f"serial{i}")
            p = run_study(args.workers, args, Path(tmp) / f"parallel{i}")
            runs.append((s, p))
            if args.json:
                continue
            up, bound = s.wall / p.wall, s.cpu / p.chain_cpu
            for r in (s, p):
                free = max(0.0, cores - r.load_before)
                same = "-" if r is s else ("yes" if p.rows == s.rows and s.rows else "NO")
                sp, bd = ("-", "-") if r is s else (f"{up:.2f}x", f"{bound:.2f}x")
                print(
                    f"{i + 1:>6}  {r.workers:>7}  {r.wall:8.1f}  {r.cpu:8.1f}  {r.load_before:8.2f}/"
                    f"{r.load_after:<8.2f}  {free:10.2f}  {sp:>8}  {bd:>9}  {same:>9}  {r.code}",
                    flush=True,
                )
    if args.json:
        print(json.dumps([[r.__dict__ for r in pair] for pair in runs], indent=2))
        return
    speedups = [s.wall / p.wall for s, p in runs]
    bounds = [s.cpu / p.chain_cpu for s, p in runs]
    med, bmed = statistics.median(speedups), statistics.median(bounds)
    cpu_ratio = statistics.median(p.cpu / s.cpu for s, p in runs)
    print(
        f"wall speed-up median {med:.2f}x (range {min(speedups):.2f}-{max(speedups):.2f}x), target {TARGET}x: "
        f"{'met' if med >= TARGET else 'NOT met'}; CPU-bound speed-up median {bmed:.2f}x "
        f"(range {min(bounds):.2f}-{max(bounds):.2f}x); the parallel runs' CPU time is {cpu_ratio:.2f}x the serial "
        "one's"
    )


if __name__ == "__main__":
    main()
