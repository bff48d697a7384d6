"""What run.rrd and the live view cost: the time spent writing each run directory's Rerun recording against the
run's wall time (target: at most 10%), and the live view's effect on the loop's speed and on paced runs.

Run: ``.venv/bin/python bench/bench_recording.py`` (the whole demo: several minutes) or with ``--quick`` (one
impedance run of 16 s). ``--command "sim track" --repeat 7``: what a user pays, a command run as a fresh process
with and without ``--no-rrd``, the two interleaved, medians of wall and CPU time (the process and its children:
the session's recording process included). Otherwise the recording's time is measured around
:func:`itech_arm.run.recording.finished` (read timeseries.csv, pose, send, encode, write, rename), in this process
(no session), the first one including Rerun's import. The live rows stream
the impedance run to Rerun's own receiver (``rerun --save``, started here on a loopback port), free-running and
paced (``--realtime``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from itech_arm import Arm
from itech_arm.run import recording

ARM = Arm.default()


def timed_finished() -> list[tuple[str, float]]:
    """Wrap the run-directory hook so that each call's duration is kept: ``[(directory, seconds), ...]``."""
    spent: list[tuple[str, float]] = []
    inner = recording.finished

    def finished(run_dir: Any, record: Any = None) -> Any:
        t0 = time.perf_counter()
        try:
            return inner(run_dir, record)
        finally:
            spent.append((str(run_dir), time.perf_counter() - t0))

    recording.finished = finished  # type: ignore[assignment]
    return spent


@contextlib.contextmanager
def receiver(save: Path) -> Iterator[str]:
    """Rerun's own gRPC receiver on a free loopback port, saving to ``save``; stopped on leaving."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    proc = subprocess.Popen(
        [recording._rerun_cli(), "--port", str(port), "--save", str(save)],
        env={**os.environ, "RUST_LOG": "warn"},
        stdin=subprocess.DEVNULL,
    )
    try:
        for _ in range(300):
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.1)
        yield f"rerun+http://127.0.0.1:{port}/proxy"
    finally:
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def recording_cost(out: Path, quick: bool) -> list[list[str]]:
    spent = timed_finished()
    t0 = time.perf_counter()
    if quick:
        from itech_arm.tasks.impedance_circle import CircleSetup, impedance_run

        impedance_run(ARM, CircleSetup(), out=out / "impedance")
    else:
        from itech_arm.tasks.demo import DemoSetup, demo

        demo(ARM, DemoSetup(render=False), out=out)
    wall = time.perf_counter() - t0
    rows = []
    for d, s in spent:
        rrd = Path(d) / recording.RRD
        if rrd.is_file():
            size = rrd.stat().st_size / 1e6
            rows.append([Path(d).name or d, f"{s:.2f}", f"{size:.1f}"])
    total = sum(s for _, s in spent)
    rows.append(["all (with Rerun's import)", f"{total:.2f}", ""])
    rows.append(["run wall time, recordings included", f"{wall:.1f}", ""])
    rows.append(["recordings / run wall time", f"{100 * total / wall:.1f}%", "target <= 10%"])
    return rows


def live_cost(tmp: Path, repeat: int = 1) -> list[list[str]]:
    """The impedance run, free-running and paced, without and with the live view (streamed to Rerun's own
    receiver): its real-time factor and, paced, the wall time between consecutive ticks of the run (each tick's
    read of the simulator, stamped; 1 ms at 1 kHz: the p99 and the longest, a stall of the loop that an average
    hides, as a send made in the loop was; the reads of the sensor's tare before the run, and the set-up between
    them and the run's first tick, are left out). ``repeat``: runs of each row, interleaved (medians)."""
    import numpy as np

    from itech_arm.run.recording import session
    from itech_arm.sim.robot import SimRobot
    from itech_arm.tasks.impedance_circle import CircleSetup, impedance_run

    stamps: list[tuple[float, float]] = []
    read = SimRobot.read

    def stamped(self: SimRobot) -> Any:
        s = read(self)
        stamps.append((time.perf_counter(), s.t))
        return s

    cases = (
        ("free-running, no view", None, False),
        ("free-running, --view", "url", False),
        ("paced (--realtime), no view", None, True),
        ("paced (--realtime), --view", "url", True),
    )
    got: dict[str, list[tuple[float, float, float]]] = {label: [] for label, _, _ in cases}
    SimRobot.read = stamped  # type: ignore[method-assign]
    try:
        for k in range(repeat):
            for label, view, realtime in cases:
                stamps.clear()
                with contextlib.ExitStack() as stack:
                    url = stack.enter_context(receiver(tmp / f"live_{k}.rrd")) if view else None
                    stack.enter_context(session(rrd=False, view=url))
                    m = impedance_run(ARM, CircleSetup(), realtime=realtime)
                ticks = int(round(CircleSetup().duration * CircleSetup().rate))  # the run's reads: the last
                gaps = np.diff(np.asarray(stamps)[-ticks:, 0])  # (before them, the sensor's tare and the set-up)
                got[label].append((float(m["realtime_factor"]), float(np.percentile(gaps, 99)), float(gaps.max())))
    finally:
        SimRobot.read = read  # type: ignore[method-assign]
    rows = []
    for label, _, realtime in cases:
        rt, p99, worst = (statistics.median(v[i] for v in got[label]) for i in range(3))
        lag = [f"{1e3 * p99:.2f}", f"{1e3 * worst:.1f}"] if realtime else ["", ""]
        rows.append([label, f"{rt:.4f}x", *lag])
    return rows


def command_cost(tmp: Path, command: list[str], repeat: int, before: str | None = None) -> list[list[str]]:
    """``itech-arm COMMAND --out DIR`` as fresh processes, with its recording and with ``--no-rrd``, one of each
    per round (so that a change in the machine's load reaches both alike), after one warm-up round; the recording
    both ways, by the session's recording process and in the command's own (``$ITECH_ARM_RRD_PROCESS`` 1, 0).
    ``before``: another checkout's ``src`` timed the same way in the same rounds (first on ``PYTHONPATH``; its
    recording turned off with ``ITECH_ARM_RRD=0``, for a command that had no ``--no-rrd``)."""
    exe = Path(sys.executable).with_name("itech-arm")
    env = {k: v for k, v in os.environ.items() if k != "ITECH_ARM_RRD"}
    cases: list[tuple[str, list[str], dict[str, str]]] = [
        ("with run.rrd, recording process", [], {**env, "ITECH_ARM_RRD_PROCESS": "1"}),
        ("with run.rrd, in the command's process", [], {**env, "ITECH_ARM_RRD_PROCESS": "0"}),
        ("--no-rrd", ["--no-rrd"], env),
    ]
    if before is not None:
        old = {**env, "PYTHONPATH": before}
        cases += [("before: with run.rrd", [], old), ("before: ITECH_ARM_RRD=0", [], {**old, "ITECH_ARM_RRD": "0"})]
    walls: dict[str, list[float]] = {label: [] for label, _, _ in cases}
    cpus: dict[str, list[float]] = {label: [] for label, _, _ in cases}
    for k in range(repeat + 1):
        for n, (label, extra, e) in enumerate(cases):
            out = tmp / f"run{k}-{n}"
            t0 = time.perf_counter()
            proc = subprocess.Popen([str(exe), *command, "--out", str(out), *extra], stdout=subprocess.DEVNULL, env=e)
            _, status, usage = os.wait4(proc.pid, 0)
            wall = time.perf_counter() - t0
            proc.returncode = os.waitstatus_to_exitcode(status)
            recorded = not extra and e.get("ITECH_ARM_RRD") != "0"
            if proc.returncode not in (0, 1) or (out / recording.RRD).is_file() != recorded:
                raise SystemExit(f"itech-arm {' '.join(command)} ({label}): exit {proc.returncode}")
            if k > 0:  # the first round warms the caches (bytecode, numba's kernels, the file cache)
                walls[label].append(wall)
                cpus[label].append(usage.ru_utime + usage.ru_stime)
    med = {label: (statistics.median(walls[label]), statistics.median(cpus[label])) for label, _, _ in cases}
    rows = [[label, f"{med[label][0]:.2f}", f"{med[label][1]:.2f}"] for label, _, _ in cases]
    pairs = [(label, "--no-rrd") for label, _, _ in cases[:2]]
    if before is not None:
        pairs.append(("before: with run.rrd", "before: ITECH_ARM_RRD=0"))
    for on, off in pairs:
        (w1, c1), (w0, c0) = med[on], med[off]
        rows.append([f"cost: {on}", f"{w1 - w0:+.2f} ({100 * (w1 - w0) / w1:.0f}%)", f"{c1 - c0:+.2f}"])
    sizes = [f.stat().st_size for f in tmp.glob(f"run*/{recording.RRD}")]
    rows.append([f"run.rrd {statistics.median(sizes) / 1e6:.1f} MB; target <= 10% of the wall time", "", ""])
    return rows


def table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    return "\n".join("  ".join(str(c).rjust(w) for c, w in zip(r, widths, strict=True)) for r in [header, *rows])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--quick", action="store_true", help="one impedance run instead of the demo")
    p.add_argument("--no-live", action="store_true", help="skip the live-view rows")
    p.add_argument("--live-only", action="store_true", help="only the live-view rows")
    p.add_argument("--repeat-live", type=int, default=1, help="the live-view rows: runs of each (default 1)")
    p.add_argument("--command", help='a command with --out and --no-rrd, timed with and without (e.g. "sim track")')
    p.add_argument("--repeat", type=int, default=7, help="--command: runs of each (default 7)")
    p.add_argument("--before", metavar="SRC", help="--command: also time the package in SRC (e.g. main's src)")
    args = p.parse_args()
    if args.command:
        load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
        print(f"itech-arm {args.command} --out DIR [--no-rrd]: median of {args.repeat}; load before: {load}")
        print(f"a core free now (the default's choice of the recording process): {recording.core_free()}")
        with tempfile.TemporaryDirectory(prefix="bench-recording.") as tmp:
            rows = command_cost(Path(tmp), args.command.split(), args.repeat, args.before)
        print(table(["run", "wall s", "CPU s"], rows))
        print("load after: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
        return 0
    with tempfile.TemporaryDirectory(prefix="bench-recording.") as tmp:
        print(f"run.rrd: Rerun {__import__('rerun').__version__}, {'impedance 16 s' if args.quick else 'the demo'}")
        if not args.live_only:
            rows = recording_cost(Path(tmp) / "runs", args.quick)
            print(table(["run directory", "recording s", "run.rrd MB"], rows))
        if not args.no_live:
            load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
            print(f"\nlive view: the impedance run (16 s simulated), median of {args.repeat_live}; load before: {load}")
            rows = live_cost(Path(tmp), args.repeat_live)
            print(table(["loop", "real-time factor", "tick gap p99 (ms)", "longest (ms)"], rows))
            print("load after: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
