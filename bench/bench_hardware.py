"""mdport against the physical limit of the RS485 line, and against a direct pymodbus call on the same line.

Run: ``.venv/bin/python bench/bench_hardware.py [--rounds N] [--quick]`` (``scripts/bench bench/bench_hardware.py``).

One control cycle = one FC23 transaction per drive (6 drives), each writing the command block (6 registers:
controlword, position, velocity, current references) and reading the state block (6 registers), exactly what
:class:`~itech_arm.hardware.HardwareRobot` sends. The table shows, side by side:

* the **bus limit** of that cycle at 1 Mbaud, by arithmetic: bytes x 11 bits / baud, plus a silent gap before
  every frame. Our gap: t3.5 = 3.5 character times (38.5 us at 1 Mbaud), the spec's own definition, and the
  stricter choice for the target. The spec's fixed 1.75 ms above 19200 baud is shown too.
* mdport's **software time per cycle**, measured on a socat pty pair (which carries bytes in no time): the cycle
  time seen by the client minus the time mdport spent waiting for the line (from the frame written to the
  port to the answer read from it, i.e. the emulator, socat and the kernel). What remains is ZeroMQ, mdport,
  pymodbus and the client. On a real line this adds to the bus time, so the achievable fraction of the bus
  limit is ``T_bus / (T_bus + T_sw)`` (target >= 70%: T_sw must fit in the remaining 30% of the cycle).
* the **latency mdport adds per transaction**: one FC23 through MdportClient -> mdport -> line, minus the same
  FC23 by pymodbus's asyncio client owning the same line directly (target <= 200 us). Direct and mdport rounds
  alternate on the same pty and emulator, so both see the same machine; the figure is the median over rounds
  of the difference of medians.

Two placements are measured: "any CPU" (the scheduler's choice) and "pinned" (client and mdport on CPU 0, socat
and the emulator on CPU 1), because on a virtual machine a wake-up across CPUs costs tens of microseconds and
each mdport transaction involves several (client <-> ZeroMQ I/O threads <-> mdport). Those rounds run the
emulator ``--instant`` (a pty's speed).

A last table runs :class:`~itech_arm.hardware.HardwareRobot` as fast as it can go through mdport against
``driver-sim --paced`` at 1,000,000 baud (every frame takes its 11-bit characters and ends with the silent gap),
with the spec's t3.5 of 1.75 ms and with a 3.5-character gap: the control rate a real line allows, measured
(``--paced-only`` runs just that table). Its rows: the joints plant with the drives' loops at 1 kHz, and the
hardware-in-the-loop stack (:class:`~itech_arm.run.hil_stack.HilStack`, what ``--backend hil`` runs: the MuJoCo
scene behind the drives, their loops at 500 Hz, the robot opened as ``HilStack.probe`` opens it). Beside the
rate, each process's CPU time per cycle (``/proc/PID/stat`` over the measured seconds, divided by the cycles):
on a shared machine it moves much less with the load than the rate does. The emulator's time includes what it
does whatever the rate (its drives' loops, 500 or 1000 a second), so its CPU per cycle falls as the rate rises.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from itech_arm.hardware import registers as regmap
from itech_arm.hardware.client import MdportClient, read_write
from itech_arm.hardware.emulator import CONTROL_ID
from itech_arm.hardware.procs import Daemon, SocatPair
from itech_arm.hardware.rtu import LineTiming, cycle_bus_time, request_bytes, response_bytes

CMD_ADDR, CMD_N = regmap.span(regmap.COMMAND_BLOCK)
ST_ADDR, ST_N = regmap.span(regmap.STATE_BLOCK)
WORDS = [0x0006, 0, 0, 0, 0, 0]  # controlword "shutdown": the drives stay disabled, the frames are real
DRIVES = range(1, 7)
TARGET_FRACTION = 0.70
TARGET_ADDED_US = 200.0


# --- direct pymodbus ----------------------------------------------------------------------------------------
async def _direct(port: str, n_single: int, n_cycles: int) -> dict[str, Any]:
    from pymodbus.client import AsyncModbusSerialClient

    stamps = {"tx": 0.0, "rx": 0.0}

    def trace(sending: bool, data: bytes) -> bytes:
        stamps["tx" if sending else "rx"] = time.perf_counter()
        return data

    c = AsyncModbusSerialClient(port, baudrate=1_000_000, timeout=0.5, retries=0, reconnect_delay=0, trace_packet=trace)
    if not await c.connect():
        raise OSError(f"direct client cannot open {port}")
    try:

        async def one(d: int) -> float:
            rsp = await c.readwrite_registers(
                read_address=ST_ADDR, read_count=ST_N, write_address=CMD_ADDR, values=WORDS, device_id=d
            )
            if rsp.isError() or len(rsp.registers) != ST_N:
                raise OSError(f"direct FC23 to {d} failed: {rsp}")
            return stamps["rx"] - stamps["tx"]

        for d in DRIVES:  # warm up
            await one(d)
        single = []
        for k in range(n_single):
            t0 = time.perf_counter()
            await one(1 + k % 6)
            single.append(time.perf_counter() - t0)
        cycles, waits = [], []
        for _ in range(n_cycles):
            t0 = time.perf_counter()
            w = 0.0
            for d in DRIVES:
                w += await one(d)
            cycles.append(time.perf_counter() - t0)
            waits.append(w)
        return {"single": single, "cycles": cycles, "line_wait": waits}
    finally:
        c.close()


def direct(port: str, n_single: int, n_cycles: int) -> dict[str, Any]:
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
    return asyncio.run(_direct(port, n_single, n_cycles))


# --- through mdport -----------------------------------------------------------------------------------------
def through_mdport(endpoint: str, n_single: int, n_cycles: int) -> dict[str, Any]:
    with MdportClient(endpoint, timeout=0.5, retries=0) as c:
        for d in DRIVES:
            c.read_write_registers(d, ST_ADDR, ST_N, CMD_ADDR, WORDS)
        single = []
        for k in range(n_single):
            t0 = time.perf_counter()
            c.read_write_registers(1 + k % 6, ST_ADDR, ST_N, CMD_ADDR, WORDS)
            single.append(time.perf_counter() - t0)
        own = c.stats()["request_us"]  # medians over these single requests
        batch = [read_write(d, ST_ADDR, ST_N, CMD_ADDR, WORDS) for d in DRIVES]
        wait0 = c.stats()["line_wait_s"]
        cycles = []
        for _ in range(n_cycles):
            t0 = time.perf_counter()
            res = c.transact(batch, priority=True)
            cycles.append(time.perf_counter() - t0)
            if any(r.status.name != "OK" for r in res):
                raise OSError(f"cycle failed: {res}")
        wait = c.stats()["line_wait_s"] - wait0
        ping = [c.ping() for _ in range(200)]
        return {"single": single, "cycles": cycles, "line_wait_total": wait, "ping": ping, "own": own}


def emulator_turnaround(endpoint: str) -> tuple[int, float]:
    with MdportClient(endpoint) as c:
        w = c.read_registers(CONTROL_ID, 2, 4)
    return (w[0] << 16) | w[1], float((w[2] << 16) | w[3])


# --- one placement ------------------------------------------------------------------------------------------
def measure(tmp: Path, rounds: int, n_single: int, n_cycles: int, pin: bool) -> dict[str, float]:
    cpu_rt = {0} if pin else None  # client + mdport
    cpu_line = {1} if pin and (os.cpu_count() or 1) > 1 else cpu_rt  # socat + emulator
    if pin:
        os.sched_setaffinity(0, cpu_rt or {0})
    else:
        os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    ep = f"ipc://{tmp}/bench-mdport.ipc"
    added, single_d, single_m, sw_cycle, cyc_m, cyc_d, sw_direct, pings, turn = [], [], [], [], [], [], [], [], []
    own, queued = [], []
    pty = SocatPair(tmp, "bench")
    pty.start()
    if cpu_line:
        os.sched_setaffinity(pty.proc.pid, cpu_line)  # type: ignore[union-attr]
    sim = Daemon.driver_sim(pty.a, "--instant", cpu=cpu_line).start()
    try:
        for _ in range(rounds):
            d = direct(pty.b, n_single, n_cycles)
            with Daemon.mdport(pty.b, ep, "--timeout", "0.5", "--retries", "0", cpu=cpu_rt):
                s0, u0 = emulator_turnaround(ep)
                m = through_mdport(ep, n_single, n_cycles)
                s1, u1 = emulator_turnaround(ep)
            md_single = statistics.median(m["single"])
            d_single = statistics.median(d["single"])
            single_d.append(d_single)
            single_m.append(md_single)
            added.append(md_single - d_single)
            mean_cycle = statistics.fmean(m["cycles"])
            cyc_m.append(statistics.median(m["cycles"]))
            cyc_d.append(statistics.median(d["cycles"]))
            sw_cycle.append(mean_cycle - m["line_wait_total"] / n_cycles)
            sw_direct.append(statistics.fmean(d["cycles"]) - statistics.fmean(d["line_wait"]))
            pings.append(statistics.median(m["ping"]))
            own.append(m["own"]["own"] * 1e-6)
            queued.append(m["own"]["queued"] * 1e-6)
            if s1 > s0:
                turn.append((u1 - u0) / (s1 - s0))
    finally:
        sim.stop()
        pty.stop()
    med = statistics.median
    return {
        "direct_single_us": med(single_d) * 1e6,
        "mdport_single_us": med(single_m) * 1e6,
        "added_us": med(added) * 1e6,
        "added_min_us": min(added) * 1e6,
        "added_max_us": max(added) * 1e6,
        "ping_us": med(pings) * 1e6,
        "own_us": med(own) * 1e6,
        "queued_us": med(queued) * 1e6,
        "cycle_mdport_us": med(cyc_m) * 1e6,
        "cycle_direct_us": med(cyc_d) * 1e6,
        "sw_cycle_us": med(sw_cycle) * 1e6,
        "sw_cycle_max_us": max(sw_cycle) * 1e6,
        "sw_direct_us": med(sw_direct) * 1e6,
        "emulator_turnaround_us": med(turn) if turn else float("nan"),
    }


def _cpu_s(pid: int) -> float:
    """CPU time (user + system, s) process ``pid`` has used so far, all its threads (``/proc/PID/stat``)."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _children(name: str) -> list[int]:
    """Pids of this process's children whose command is ``name``."""
    me, out = os.getpid(), []
    for d in Path("/proc").glob("[0-9]*"):
        try:
            head, rest = (d / "stat").read_text().rsplit(")", 1)
        except OSError:
            continue
        if int(rest.split()[1]) == me and head.split("(", 1)[1] == name:
            out.append(int(d.name))
    return out


def _cpu_per_cycle(robot: Any, procs: dict[str, int], seconds: float) -> dict[str, float]:
    """The robot holding as fast as it can cycle for ``seconds`` after a warm-up: cycles/s, exchange median and
    p99 (ms), and each process's CPU per cycle (ms; ``task``: this process) from its ``/proc`` CPU times."""
    from itech_arm.hardware.robot import carried_rate

    carried_rate(robot, 0.5, warmup=20)
    c0 = {k: _cpu_s(p) for k, p in procs.items()}
    me0, n0 = time.process_time(), robot.stats.cycles
    rate, exchanges = carried_rate(robot, seconds, warmup=0)
    n = max(robot.stats.cycles - n0, 1)
    out = {f"cpu_{k}_ms": (_cpu_s(p) - c0[k]) / n * 1e3 for k, p in procs.items()}
    out["cpu_task_ms"] = (time.process_time() - me0) / n * 1e3
    ex = sorted(exchanges)
    out.update(rate=rate, exchange_ms=ex[len(ex) // 2] * 1e3, exchange_p99_ms=ex[int(0.99 * len(ex))] * 1e3)
    return out


def paced_robot(tmp: Path, gap_ms: float | None, seconds: float) -> dict[str, float]:
    """HardwareRobot holding still as fast as it can cycle, on a paced 1 Mbaud line (the joints plant at 1 kHz):
    cycles per second, the exchange, CPU per cycle of each process."""
    import json

    from itech_arm import Arm
    from itech_arm.hardware import open_robot

    flash = tmp / "paced-flash.json"  # drives commissioned with a 0.5 s watchdog: this machine is shared
    flash.write_text(json.dumps({str(i): {"watchdog_timeout": 500} for i in DRIVES}))
    extra = ("--flash", str(flash)) + (() if gap_ms is None else ("--gap-ms", str(gap_ms)))
    ep = f"ipc://{tmp}/paced-mdport.ipc"
    with (
        SocatPair(tmp, "paced") as pty,
        Daemon.driver_sim(pty.a, "--paced", "--baud", "1000000", *extra) as sim,
        Daemon.mdport(pty.b, ep, "--timeout", "0.1") as md,  # generous: the emulator shares this machine
        open_robot(ep, Arm.default(), dt=0.0005, bus_timeout=0.1) as r,
    ):
        assert sim.proc is not None and md.proc is not None and pty.proc is not None
        procs = {"sim": sim.proc.pid, "mdport": md.proc.pid, "socat": pty.proc.pid}
        return _cpu_per_cycle(r, procs, seconds)


def hil_robot(gap_ms: float | None, seconds: float) -> dict[str, float]:
    """The same through :class:`~itech_arm.run.hil_stack.HilStack` (``--backend hil``: the MuJoCo scene behind
    the drives, their loops at 500 Hz), the robot opened as :meth:`~itech_arm.run.hil_stack.HilStack.probe`
    opens it."""
    from itech_arm import Arm
    from itech_arm.hardware import open_robot
    from itech_arm.run.hil_stack import HilLine, HilStack

    with HilStack(HilLine(gap_ms=gap_ms)) as stack:
        sim, md = stack._daemons["driver-sim"].proc, stack._daemons["mdport"].proc
        socat = _children("socat")  # the stack's pty pair, this process's only socat
        procs = {"sim": sim.pid, "mdport": md.pid, "socat": socat[0]}
        with open_robot(stack.endpoint, Arm.default(), dt=0.001, watchdog=stack.line.watchdog_ms / 1e3) as r:
            return _cpu_per_cycle(r, procs, seconds)


def paced_table(seconds: float) -> str:
    rows: list[tuple[str, ...]] = [
        (
            "1,000,000 baud, paced line",
            "bus limit [cycles/s]",
            "HardwareRobot [cycles/s]",
            "exchange median / p99 [ms]",
            "CPU per cycle: driver-sim / mdport / task / socat [ms]",
        )
    ]
    with tempfile.TemporaryDirectory(prefix="itech-bench-paced-") as tmp:
        for plant in ("joints 1 kHz", "scene (hil)"):
            for name, gap_ms in (("spec t3.5 = 1.75 ms", None), ("3.5 characters = 38.5 us", 0.0385)):
                timing = LineTiming(1_000_000, gap_s=1.75e-3 if gap_ms is None else gap_ms / 1000)
                limit = 1 / cycle_bus_time(timing, 6, CMD_N, ST_N)
                joints = plant.startswith("joints")
                m = paced_robot(Path(tmp), gap_ms, seconds) if joints else hil_robot(gap_ms, seconds)
                cpu = " / ".join(f"{m[f'cpu_{k}_ms']:.2f}" for k in ("sim", "mdport", "task", "socat"))
                rows.append(
                    (
                        f"{plant}, {name}",
                        f"{limit:.0f}",
                        f"{m['rate']:.1f}",
                        f"{m['exchange_ms']:.2f} / {m['exchange_p99_ms']:.2f}",
                        cpu,
                    )
                )
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    return table(rows) + f"\nload average (1, 5, 15 min) after: {load}"


def table(rows: list[tuple[str, ...]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    out = []
    for k, r in enumerate(rows):
        out.append(
            "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))
        )
        if k == 0:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=5, help="alternating direct/mdport rounds per placement")
    ap.add_argument("--quick", action="store_true", help="fewer samples (a smoke run)")
    ap.add_argument("--paced-only", action="store_true", help="only the paced-line HardwareRobot table")
    args = ap.parse_args(argv)
    if args.paced_only:
        print(paced_table(3.0 if args.quick else 10.0))
        return 0
    n_single, n_cycles = (200, 100) if args.quick else (600, 300)
    rounds = 2 if args.quick else args.rounds

    t35 = LineTiming(1_000_000)
    spec = LineTiming(1_000_000, gap_s=1.75e-3)
    req, rsp = request_bytes(23, ST_N, CMD_N), response_bytes(23, ST_N)
    t_bus = cycle_bus_time(t35, 6, CMD_N, ST_N)
    t_bus_spec = cycle_bus_time(spec, 6, CMD_N, ST_N)
    t_bus_min = cycle_bus_time(t35, 6, 2, ST_N)  # only the 32-bit position reference written

    load0 = " ".join(f"{x:.2f}" for x in os.getloadavg())
    results: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="itech-bench-") as tmp:
        for name, pin in (("any CPU", False), ("pinned", True)):
            results[name] = measure(Path(tmp), rounds, n_single, n_cycles, pin)

    def frac(sw: float, bus: float) -> str:
        return f"{bus / (bus + sw * 1e-6):.1%}"

    cols = list(results)
    rows: list[tuple[str, ...]] = [("quantity", *cols, "target")]
    rows.append((f"bus limit, 6 x FC23 ({req} + {rsp} bytes), t3.5 gaps [us]", *[f"{t_bus * 1e6:.0f}"] * 2, ""))
    rows.append(("  = cycles per second", *[f"{1 / t_bus:.0f}"] * 2, ""))
    rows.append(("bus limit with the spec's fixed 1.75 ms gaps [us]", *[f"{t_bus_spec * 1e6:.0f}"] * 2, ""))
    rows.append(("bus limit writing only the position (17 + 17 bytes) [us]", *[f"{t_bus_min * 1e6:.0f}"] * 2, ""))
    r = results
    rows.append(("cycle through mdport on the pty, median [us]", *[f"{r[c]['cycle_mdport_us']:.0f}" for c in cols], ""))
    rows.append(
        (
            "  emulator's own turnaround per transaction [us]",
            *[f"{r[c]['emulator_turnaround_us']:.0f}" for c in cols],
            "",
        )
    )
    rows.append(
        (
            "software time per cycle (cycle - line wait) [us]",
            *[f"{r[c]['sw_cycle_us']:.0f}" for c in cols],
            f"<= {0.3 / 0.7 * t_bus * 1e6:.0f}",
        )
    )
    rows.append(("  worst round [us]", *[f"{r[c]['sw_cycle_max_us']:.0f}" for c in cols], ""))
    rows.append(("  same, pymodbus alone (direct) [us]", *[f"{r[c]['sw_direct_us']:.0f}" for c in cols], ""))
    rows.append(
        ("achievable fraction of the bus limit (t3.5)", *[frac(r[c]["sw_cycle_us"], t_bus) for c in cols], ">= 70%")
    )
    rows.append(("  with the spec's 1.75 ms gaps", *[frac(r[c]["sw_cycle_us"], t_bus_spec) for c in cols], ""))
    rows.append(("  writing only the position", *[frac(r[c]["sw_cycle_us"], t_bus_min) for c in cols], ""))
    rows.append(
        (
            "projected cycles per second on a 1 Mbaud line",
            *[f"{1 / (t_bus + r[c]['sw_cycle_us'] * 1e-6):.0f}" for c in cols],
            "",
        )
    )
    rows.append(("one FC23, direct pymodbus, median [us]", *[f"{r[c]['direct_single_us']:.0f}" for c in cols], ""))
    rows.append(("one FC23 through mdport, median [us]", *[f"{r[c]['mdport_single_us']:.0f}" for c in cols], ""))
    rows.append(
        (
            "latency mdport adds per transaction [us]",
            *[f"{r[c]['added_us']:.0f}" for c in cols],
            f"<= {TARGET_ADDED_US:.0f}",
        )
    )
    rows.append(
        ("  range over rounds [us]", *[f"{r[c]['added_min_us']:.0f}..{r[c]['added_max_us']:.0f}" for c in cols], "")
    )
    rows.append(("  ZeroMQ round trip alone (ping) [us]", *[f"{r[c]['ping_us']:.0f}" for c in cols], ""))
    rows.append(("  mdport's own work per request, median [us]", *[f"{r[c]['own_us']:.0f}" for c in cols], ""))
    rows.append(("  queued in mdport, median [us]", *[f"{r[c]['queued_us']:.0f}" for c in cols], ""))
    print(
        f"itech-arm hardware bench: {rounds} rounds x ({n_single} single FC23 + {n_cycles} cycles) per placement, "
        f"{os.cpu_count()} CPUs, Python {sys.version.split()[0]}"
    )
    print(f"line: {t35.describe()}; socat pty pair, driver-sim (joints plant)")
    print(table(rows))
    for c in cols:
        sw_ok = r[c]["sw_cycle_us"] * 1e-6 <= 0.3 / 0.7 * t_bus
        lat_ok = r[c]["added_us"] <= TARGET_ADDED_US
        print(
            f"{c}: fraction of the bus limit {'met' if sw_ok else 'NOT met'}, "
            f"added latency {'met' if lat_ok else 'NOT met'}"
        )
    print(paced_table(3.0 if args.quick else 10.0))
    print(f"load average (1, 5, 15 min) before: {load0}, after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
