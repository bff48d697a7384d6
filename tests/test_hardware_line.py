"""mdport and the driver emulator on real transports: a socat pty pair, separate processes, ZeroMQ over ipc.

Nothing here is mocked: the emulator is the pymodbus RTU server of ``itech-arm driver-sim``, mdport is
``itech-arm mdport``, the clients are :class:`MdportClient` s. Faults are switched through the emulator's
control device, so this module's mdport runs in maintenance mode (the write policy has tests of its own in
test_hardware_safety.py). The soak test's length is ``ITECH_ARM_SOAK_S`` seconds (default 60, the issue's
figure).
"""

from __future__ import annotations

import asyncio
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zmq

from hw_fixtures import Line, free_port, line, needs_socat, set_fault, wait_for
from itech_arm.cli.main import main
from itech_arm.hardware import (
    AsyncMdportClient,
    MdportBadRequestError,
    MdportClient,
    MdportError,
    MdportFrameError,
    MdportModbusError,
    MdportPortDownError,
    MdportTimeoutError,
    MdportUnavailableError,
)
from itech_arm.hardware import registers as regmap
from itech_arm.hardware.client import read, read_write, write
from itech_arm.hardware.emulator import FaultKind
from itech_arm.hardware.procs import Daemon, SocatPair
from itech_arm.hardware.protocol import Status, decode_reply

pytestmark = needs_socat
R = regmap.REGISTERS
NODE = R["node_id"].address
TV = R["target_velocity"].address  # a scratch pair of registers: drives are not enabled here
SOAK_S = float(os.environ.get("ITECH_ARM_SOAK_S", "60"))


@pytest.fixture(scope="module")
def ln(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Line]:
    with line(tmp_path_factory.mktemp("line"), maintenance=True) as lnx:
        yield lnx


def test_identity_exceptions_and_bad_requests(ln: Line) -> None:
    with ln.client() as c:
        for d in range(1, 7):
            assert c.read_registers(d, 0, 3) == [regmap.DEVICE_TYPE, 0x0103, d]
        # FC23: the write happens before the read, in one transaction
        assert c.read_write_registers(2, TV, 2, TV, [0x0001, 0x2345]) == [0x0001, 0x2345]
        with pytest.raises(MdportModbusError, match="device 2, FC6 write 1 at 0x0050: Modbus exception 2") as e:
            c.write_register(2, R["statusword"].address, 1)
        assert e.value.exception_code == 2
        with pytest.raises(MdportModbusError, match="exception 3"):
            c.write_register(1, R["current_limit"].address, 9000)  # above the board's 5 A
        with pytest.raises(MdportTimeoutError, match="device 9"):
            c.read_registers(9, 0, 1)  # nobody has id 9: silence, not exception 04
        with pytest.raises(MdportBadRequestError, match="read count 0"):
            c.read_registers(1, 0, 0)
        assert c.read_registers(4, NODE, 1) == [4]  # still serving
    # a raw socket sending garbage gets an error reply, and the daemon lives on
    ctx = zmq.Context.instance()
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(ln.endpoint)
    s.send(b"\x4d\x02\x01\x00\x00\x00\x00\x2a garbage")
    assert s.poll(3000)
    rep = decode_reply(s.recv())
    assert rep.status == Status.BAD_REQUEST and rep.req_id == 42 and "too short" in rep.message
    s.close()
    with ln.client() as c:
        assert c.read_registers(5, NODE, 1) == [5]


def test_async_client_overlapping_calls(ln: Line) -> None:
    async def go() -> list[list[int]]:
        async with AsyncMdportClient(ln.endpoint) as c:
            calls = [c.read_registers(1 + k % 6, NODE, 1) for k in range(24)]
            out = await asyncio.gather(*calls)
            with pytest.raises(MdportModbusError):
                await c.write_register(1, R["statusword"].address, 0)
            assert (await c.stats())["port_up"]
            return out

    out = asyncio.run(go())
    assert out == [[1 + k % 6] for k in range(24)]


def test_broadcast_reaches_every_drive(ln: Line) -> None:
    a = R["profile_time"].address
    with ln.client() as c:
        c.write_registers(0, a, [1234])  # device 0: every drive executes it, none answers
        assert [c.read_registers(d, a, 1)[0] for d in range(1, 7)] == [1234] * 6
        c.write_registers(0, a, [0])


def _soak_worker(ln: Line, k: int, t_end: float, errors: list[str], counts: list[int]) -> None:
    """Client k owns target_velocity of drive 1 + k % 6 (k < 6) or target_current (k >= 6): what it writes
    there, it must read back; node ids must always match the device asked."""
    rng = random.Random(k)
    dev = 1 + k % 6
    own = TV if k < 6 else R["target_current"].address
    words = 2 if k < 6 else 1
    n = 0
    with ln.client(timeout=0.5, retries=0, reply_timeout=10.0) as c:
        while time.monotonic() < t_end:
            try:
                if k in (0, 1):  # streaming: a priority batch, one FC23 per drive, as a control cycle does
                    mine = [rng.randrange(65536) for _ in range(2)]
                    txns = [read_write(dev, TV, 2, TV, mine), *[read(d, NODE, 1) for d in range(1, 7)]]
                    res = c.transact(txns, priority=True)
                    got = [list(r.values) for r in res]
                    if any(r.status != Status.OK for r in res):
                        errors.append(f"client {k}: {[r.status.name for r in res]}")
                    elif got[0] != mine or got[1:] != [[d] for d in range(1, 7)]:
                        errors.append(f"client {k}: mismatch {got}")
                    n += len(txns)
                    time.sleep(0.005)
                else:  # polling: write own registers, read them back, read someone's node id
                    v = [rng.randrange(65536) for _ in range(words)]
                    c.write_registers(dev, own, v)
                    other = rng.randrange(1, 7)
                    back = c.read_registers(dev, own, words)
                    node = c.read_registers(other, NODE, 1)
                    if back != v or node != [other]:
                        errors.append(f"client {k}: wrote {v} read {back}; node {other} read {node}")
                    n += 3
            except MdportError as exc:
                errors.append(f"client {k}: {exc}")
    counts[k] = n


def test_eight_clients_streaming_and_polling(ln: Line) -> None:
    errors: list[str] = []
    counts = [0] * 8
    t_end = time.monotonic() + SOAK_S
    threads = [threading.Thread(target=_soak_worker, args=(ln, k, t_end, errors, counts)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(SOAK_S + 60)
    assert not errors, errors[:5]
    assert all(n > 0 for n in counts), counts  # nobody starved
    with ln.client() as c:
        st = c.stats()
    assert st["counts"].get("ok", 0) >= sum(counts)
    assert st["counts"].get("priority_requests", 0) > 0


def test_faults_give_clear_errors_while_others_are_served(ln: Line) -> None:
    stop = threading.Event()
    bystander: list[str] = []
    served = [0]

    def others() -> None:
        with ln.client(timeout=0.5) as c:
            while not stop.is_set():
                for d in (1, 6):
                    try:
                        if c.read_registers(d, NODE, 1) != [d]:
                            bystander.append(f"drive {d} answered wrongly")
                        served[0] += 1
                    except MdportError as exc:
                        bystander.append(str(exc))

    th = threading.Thread(target=others)
    th.start()
    try:
        with ln.client() as c:
            set_fault(c, 3, FaultKind.GONE)
            set_fault(c, 4, FaultKind.LATE, 150)  # later than mdport's 100 ms timeout
            set_fault(c, 5, FaultKind.BAD_CRC)
            set_fault(c, 2, FaultKind.DROP, 500)
            for _ in range(3):
                with pytest.raises(MdportTimeoutError, match="device 3"):
                    c.read_registers(3, NODE, 1)
                with pytest.raises(MdportTimeoutError, match="device 4"):
                    c.read_registers(4, NODE, 1)
                with pytest.raises(MdportFrameError, match=r"device 5.*CRC"):
                    c.read_registers(5, NODE, 1)
            outcomes = set()
            for _ in range(30):
                try:
                    assert c.read_registers(2, NODE, 1) == [2]
                    outcomes.add("ok")
                except MdportTimeoutError:
                    outcomes.add("timeout")
            assert outcomes == {"ok", "timeout"}
            for d in (2, 3, 4, 5):
                set_fault(c, d, FaultKind.NONE)
            # the late answers were discarded, never taken for another reply
            assert [c.read_registers(d, NODE, 1)[0] for d in (4, 3, 4, 5, 4)] == [4, 3, 4, 5, 4]
    finally:
        stop.set()
        th.join()
    assert not bystander, bystander[:3]
    assert served[0] > 10
    assert ln.md is not None and ln.md.alive()


def test_client_killed_mid_request_is_dropped(ln: Line, tmp_path: Path) -> None:
    script = tmp_path / "victim.py"
    script.write_text(
        "import sys\n"
        "from itech_arm.hardware.client import MdportClient, read\n"
        "c = MdportClient(sys.argv[1], timeout=2.0)\n"
        "print('go', flush=True)\n"
        "c.transact([read(4, 2, 1)] * 60)\n"  # drive 4 answers late: this takes a few seconds
    )
    with ln.client() as c:
        set_fault(c, 4, FaultKind.LATE, 60)  # within mdport's 100 ms: slow answers, not timeouts
        victim = subprocess.Popen([sys.executable, str(script), ln.endpoint], stdout=subprocess.PIPE)
        try:
            assert victim.stdout is not None and victim.stdout.readline().strip() == b"go"
            assert wait_for(lambda: c.stats()["queued"] > 0 or c.stats()["counts"].get("ok", 0) > 0, 5.0)
            time.sleep(0.3)  # mdport is now in the middle of the victim's batch
            victim.send_signal(signal.SIGKILL)
            victim.wait(5)
        finally:
            if victim.poll() is None:
                victim.kill()
                victim.wait()
        set_fault(c, 4, FaultKind.NONE)
        # mdport drops the dead client's batch and keeps serving everyone else
        assert c.read_registers(1, NODE, 1) == [1]
        assert [c.read_registers(d, NODE, 1)[0] for d in range(1, 7)] == [1, 2, 3, 4, 5, 6]
        assert wait_for(lambda: c.stats()["dropped_for_gone"] > 0, 5.0)
    assert ln.md is not None and ln.md.alive()


def test_stats_command(ln: Line, capsys: pytest.CaptureFixture[str]) -> None:
    with ln.client() as c:
        c.read_registers(1, NODE, 1)
    assert main(["mdport", "stats", "--mdport", ln.endpoint, "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    assert st["port_up"] and st["devices"]["1"]["transactions"] > 0
    assert {"p50", "p99", "max"} <= set(st["transaction_ms"])
    assert main(["mdport", "stats", "--mdport", ln.endpoint]) == 0
    assert "transaction time" in capsys.readouterr().out


def test_driver_status_command(ln: Line, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["driver", "status", "--mdport", ln.endpoint, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["device"] for r in rows] == [1, 2, 3, 4, 5, 6]
    assert all(r["state"] == "switch on disabled" and r["faults"] == "none" for r in rows)
    assert rows[1]["q"] == pytest.approx(1.5708, abs=1e-4)  # the emulator boots homed


def test_unplug_and_replug(tmp_path: Path) -> None:
    with line(tmp_path, md_args=("--timeout", "0.1", "--retries", "0")) as lx, lx.client(timeout=0.1) as c:
        assert c.read_registers(1, NODE, 1) == [1]
        lx.pty.unplug()

        def down() -> bool:
            try:
                c.read_registers(1, NODE, 1)
            except (MdportPortDownError, MdportTimeoutError):
                return not c.stats()["port_up"]
            return False

        assert wait_for(down, 10.0)
        with pytest.raises(MdportPortDownError, match="serial port is not open"):
            c.read_registers(2, NODE, 1)
        lx.pty.replug()

        def up() -> bool:
            try:
                return c.read_registers(2, NODE, 1) == [2]
            except MdportError:
                return False

        assert wait_for(up, 15.0)
        st = c.stats()
        assert st["port_losses"] >= 1 and st["reconnects"] >= 1
        assert lx.md is not None and lx.md.alive() and lx.sim.alive()


def test_rtu_over_tcp(tmp_path: Path) -> None:
    port = free_port()
    ep = f"ipc://{tmp_path}/md.ipc"
    with (
        Daemon(["driver-sim", "--tcp", f"127.0.0.1:{port}"]),  # paced as a 1 Mbaud line
        Daemon.mdport(f"socket://127.0.0.1:{port}", ep, "--timeout", "0.25"),
        MdportClient(ep) as c,
    ):
        assert c.read_registers(6, 0, 3) == [regmap.DEVICE_TYPE, 0x0103, 6]


def test_daemon_lifecycle_and_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["mdport", "--serial", "/dev/null", "--bind", "tcp://0.0.0.0:5999"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "refusing to bind" in err and "without CURVE keys" in err and "--curve" in err
    assert main(["mdport", "--serial", str(tmp_path / "nope"), "--bind", "ipc:///tmp/x"]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["driver-sim", "--serial", str(tmp_path / "nope")]) == 2
    assert main(["driver-sim", "--tcp", "x:1", "--fault", "3:banana"]) == 2
    assert "bad fault" in capsys.readouterr().err
    with MdportClient(f"ipc://{tmp_path}/none.ipc", reply_timeout=0.3) as c, pytest.raises(MdportUnavailableError):
        c.read_registers(1, 0, 1)
    with SocatPair(tmp_path) as pty:
        ep = f"ipc://{tmp_path}/m.ipc"
        md = Daemon.mdport(pty.b, ep).start()
        try:
            with SocatPair(tmp_path, "other") as p2:  # a second daemon may not steal the socket
                assert main(["mdport", "--serial", p2.b, "--bind", ep]) == 1
                assert "already serving" in capsys.readouterr().err
            with MdportClient(ep, timeout=0.05) as c, pytest.raises(MdportTimeoutError):
                c.read_registers(1, 0, 1)  # no emulator on the line: a timeout, not a hang
        finally:
            assert md.stop() == 0  # SIGTERM: clean exit
        assert not (tmp_path / "m.ipc").exists()


def test_mdport_answers_pending_requests_on_shutdown(tmp_path: Path) -> None:
    md_args = ("--timeout", "0.25", "--retries", "0", "--max-request", "5")
    with line(tmp_path, sim_args=("--fault", "2:late:80"), md_args=md_args) as lx:
        results: list[object] = []

        def slow() -> None:
            with lx.client(reply_timeout=5.0) as c:
                try:
                    results.append(c.transact([read(2, NODE, 1)] * 40))
                except MdportError as exc:
                    results.append(exc)

        th = threading.Thread(target=slow)
        th.start()
        time.sleep(1.0)  # a few of the ten are done
        t0 = time.monotonic()
        assert lx.md is not None and lx.md.stop() == 0
        th.join(15)
        assert time.monotonic() - t0 < 3.0  # answered at once, not left to time out
        (r,) = results
        assert isinstance(r, list)
        statuses = [x.status for x in r]
        assert Status.OK in statuses and statuses[-1] == Status.SHUTTING_DOWN


def test_write_helpers_build_the_right_function_codes() -> None:
    assert write(1, 5, [7]).fc == 6 and write(1, 5, [7, 8]).fc == 16
    assert read(1, 0, 2, input_registers=True).fc == 4
