"""Who may write what, who may connect, and a bus no client can jam: mdport over real ptys and sockets, clients
as separate processes or sockets, other users played by forked children that drop to uid ``nobody``."""

from __future__ import annotations

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zmq

from hw_fixtures import Line, free_port, line, needs_socat, set_fault, wait_for
from itech_arm import Arm
from itech_arm.cli.main import main
from itech_arm.hardware import (
    MdportClient,
    MdportError,
    MdportExpiredError,
    MdportPermissionError,
    MdportTimeoutError,
    MdportUnavailableError,
    open_robot,
)
from itech_arm.hardware import registers as regmap
from itech_arm.hardware.access import CurveKeys, check_daemon, make_keys, peer_credentials
from itech_arm.hardware.client import read, write
from itech_arm.hardware.emulator import CONTROL_ID, FaultKind
from itech_arm.hardware.procs import Daemon, SocatPair
from itech_arm.hardware.protocol import OP_PING, Status, Transaction, decode_reply, encode_request
from itech_arm.robot import Command

pytestmark = needs_socat
R = regmap.REGISTERS
NODE = R["node_id"].address
TV = R["target_velocity"].address
NOBODY = 65534


def as_nobody(fn: object, *args: object, timeout: float = 10.0) -> str:
    """Run ``fn(*args) -> str`` in a forked child that has dropped to uid/gid nobody; its result (or the error).
    A child that hangs (forking a multi-threaded test process can deadlock it, rarely) is killed and run again."""
    for _ in range(3):
        out = _as_nobody_once(fn, args, timeout)
        if out:
            return out
    return out


def _as_nobody_once(fn: object, args: tuple[object, ...], timeout: float) -> str:
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: only modules already imported are usable once it is nobody
        os.close(r)
        out = "?"
        try:
            os.setgroups([])
            os.setgid(NOBODY)
            os.setuid(NOBODY)
            out = str(fn(*args))  # type: ignore[operator]
        except BaseException as exc:  # reported to the parent, which asserts on it
            out = f"{type(exc).__name__}: {exc}"
        finally:
            os.write(w, out.encode()[:60000])
            os._exit(0)
    os.close(w)
    deadline = time.monotonic() + timeout
    chunks = []
    while time.monotonic() < deadline:
        done, _ = os.waitpid(pid, os.WNOHANG)
        if done:
            break
        time.sleep(0.02)
    else:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    while chunk := os.read(r, 65536):
        chunks.append(chunk)
    os.close(r)
    return b"".join(chunks).decode()


def _ping(endpoint: str) -> str:
    """A bare ZeroMQ ping, as any program could send one."""
    ctx = zmq.Context()
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(endpoint)
    s.send(encode_request(7, [], op=OP_PING))
    got = "answered" if s.poll(1500) else "no answer"
    s.close()
    ctx.term()
    return got


def _open(path: str) -> str:
    try:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as exc:
        return f"refused: {exc.strerror}"
    os.close(fd)
    return "opened"


@pytest.fixture
def shared_tmp() -> Iterator[Path]:
    """A fresh directory that other users may enter (pytest's own are 0700 all the way up)."""
    d = Path(tempfile.mkdtemp(prefix="itech-safety-", dir="/tmp"))
    os.chmod(d, 0o755)
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


@pytest.fixture(scope="module")
def ln(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Line]:
    """mdport as deployed: write policy on; the drives commissioned (their flash) with a 0.5 s watchdog, since
    the CI machine is shared and slow."""
    d = tmp_path_factory.mktemp("policy")
    flash = d / "flash.json"
    flash.write_text(json.dumps({str(i): {"watchdog_timeout": 500} for i in range(1, 7)}))
    with line(d, sim_args=("--flash", str(flash))) as lnx:
        yield lnx


# --- 1. who may write what --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("t", "why"),
    [
        (write(0, R["profile_time"].address, [5]), "broadcasts"),
        (write(2, R["watchdog_timeout"].address, [0]), "watchdog_timeout is a guarded register"),
        (write(3, R["current_limit"].address, [4000]), "current_limit"),
        (write(3, R["velocity_limit"].address, [1]), "velocity_limit"),
        (write(4, R["following_error_window"].address, [0, 0]), "following_error_window"),
        (
            write(4, R["position_limit_min"].address, [0x8000, 0, 0x7FFF, 0xFFFF]),
            "position_limit_min, position_limit_max",
        ),
        (write(1, R["store_parameters"].address, [0x6576, 0x6173]), "store_parameters"),
        (write(1, R["restore_defaults"].address, [0x6461, 0x6F6C]), "restore_defaults"),
        (write(5, R["encoder_counts"].address, [1, 1, 1]), "encoder_counts, gear_ratio, torque_constant"),
        (write(CONTROL_ID, 16 * 2, [int(FaultKind.GONE)]), "fault-injection device"),
        (Transaction(23, 2, 0x50, 6, R["watchdog_timeout"].address, (0,)), "watchdog_timeout"),
    ],
)
def test_policy_refuses_guarded_writes_broadcasts_and_the_control_device(ln: Line, t: Transaction, why: str) -> None:
    with ln.client() as c:
        before = c.read_registers(2, R["watchdog_timeout"].address, 1)
        with pytest.raises(MdportPermissionError, match=why) as e:
            check_raise(c, [t])
        assert isinstance(e.value, PermissionError) and "maintenance mode" in str(e.value)
        assert c.read_registers(2, R["watchdog_timeout"].address, 1) == before  # nothing reached a drive
        assert c.read_registers(2, 0, 1) == [regmap.DEVICE_TYPE]  # reads are always allowed
        assert c.read_registers(CONTROL_ID, 0, 1) == [0x454D]
        c.write_registers(2, TV, [0, 77])  # the command block is not guarded
        assert c.read_registers(2, TV, 2) == [0, 77]
        st = c.stats()
    assert st["maintenance"] is False and st["counts"]["forbidden"] >= 1


def check_raise(c: MdportClient, txns: list[Transaction]) -> None:
    from itech_arm.hardware.client import check

    check(c.transact(txns), txns)


def test_maintenance_mode_lifts_the_policy_and_says_so(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with line(tmp_path, maintenance=True) as lx, lx.client() as c:
        c.write_register(3, R["watchdog_timeout"].address, 150)
        assert c.read_registers(3, R["watchdog_timeout"].address, 1) == [150]
        c.write_registers(0, R["profile_time"].address, [321])  # broadcast
        assert wait_for(lambda: c.read_registers(6, R["profile_time"].address, 1) == [321], 2.0)
        assert c.stats()["maintenance"] is True
        assert main(["mdport", "stats", "--mdport", lx.endpoint]) == 0
        assert "write policy: off (maintenance mode)" in capsys.readouterr().out
        assert lx.md is not None and "MAINTENANCE MODE" in lx.md.output


def test_a_default_mdport_drives_the_robot(ln: Line) -> None:
    """HardwareRobot needs no guarded write: it reads the watchdog and limits, checks them and runs."""
    with ln.client() as c:
        c.write_register(1, R["controlword"].address, 0)
    with open_robot(ln.endpoint, Arm.default(), dt=0.01, bus_timeout=0.05) as r:
        for _ in range(20):
            r.write(Command.position(r.read().q))
            r.step()
        assert r.estop_reason is None and r.stats.missed == 0


# --- ipc: directory, socket, peers --------------------------------------------------------------------------


def test_ipc_socket_is_private_and_peers_are_checked(tmp_path: Path, shared_tmp: Path) -> None:
    d = shared_tmp / "run"  # does not exist: mdport makes it 0700
    ep = f"ipc://{d}/mdport"
    with SocatPair(tmp_path) as pty, Daemon.mdport(pty.b, ep):
        assert stat.S_IMODE(os.stat(d).st_mode) == 0o700 and os.stat(d).st_uid == os.geteuid()
        sock = d / "mdport"
        assert stat.S_ISSOCK(os.lstat(sock).st_mode) and stat.S_IMODE(os.lstat(sock).st_mode) == 0o600
        pid, uid, _ = peer_credentials(sock)
        assert uid == os.geteuid() and pid > 0
        assert "no answer" in as_nobody(_ping, ep)  # nobody cannot enter the 0700 directory
        with MdportClient(ep) as c:
            assert c.ping() < 5
            assert c.stats()["authentication"] == "uid (SO_PEERCRED)"


def test_peer_uids_are_checked_on_every_connection(tmp_path: Path, shared_tmp: Path) -> None:
    """With an allow-list the socket is reachable by others (0711 directory, 0666 socket); the kernel-reported
    uid decides: nobody is refused by one mdport and served by one that allows it."""
    with SocatPair(tmp_path) as pty:
        ep = f"ipc://{shared_tmp}/a/mdport"
        with Daemon.mdport(pty.b, ep, "--allow-uid", "12345"):
            assert stat.S_IMODE(os.stat(shared_tmp / "a").st_mode) == 0o711
            assert "no answer" in as_nobody(_ping, ep)  # refused in the handshake
            with MdportClient(ep) as c:
                refused = c.stats()["peers"]["refused"]
            assert any("uid 65534" in k for k in refused), refused
        ep2 = f"ipc://{shared_tmp}/b/mdport"
        with Daemon.mdport(pty.b, ep2, "--allow-uid", str(NOBODY)):
            assert as_nobody(_ping, ep2) == "answered"


def test_refuses_abstract_and_foreign_owned_paths(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["mdport", "--serial", "/dev/null", "--bind", "ipc://@itech-mdport"]) == 2
    assert "abstract socket" in capsys.readouterr().err
    with pytest.raises(MdportPermissionError, match="abstract"):
        MdportClient("ipc://@itech-mdport").ping()
    foreign = tmp_path / "foreign"
    foreign.mkdir(mode=0o700)
    os.chown(foreign, NOBODY, NOBODY)
    with SocatPair(tmp_path) as pty:
        assert main(["mdport", "--serial", pty.b, "--bind", f"ipc://{foreign}/mdport"]) == 2
        assert "belongs to uid 65534" in capsys.readouterr().err
        open_dir = tmp_path / "open"
        open_dir.mkdir()
        os.chmod(open_dir, 0o777)
        assert main(["mdport", "--serial", pty.b, "--bind", f"ipc://{open_dir}/mdport"]) == 2
        assert "may be written by others" in capsys.readouterr().err


def _fake_daemon(path: str, ready: str) -> str:
    """nobody's forged mdport: answers every request with 'operation enabled'-looking garbage."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    ctx = zmq.Context()
    s = ctx.socket(zmq.ROUTER)
    s.bind(f"ipc://{path}")
    os.chmod(path, 0o777)
    Path(ready).write_text("up")
    t_end = time.monotonic() + 6
    served = 0
    while time.monotonic() < t_end:
        if s.poll(100):
            s.recv_multipart()
            served += 1
    s.close()
    ctx.term()
    return f"served {served}"


def test_clients_do_not_trust_a_daemon_of_another_user(shared_tmp: Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = shared_tmp / "tmp"  # a world-writable temporary directory, as /tmp
    base.mkdir()
    os.chmod(base, 0o1777)
    sock = base / "itech-arm-mdport-0" / "mdport"
    ready = base / "ready"
    out: list[str] = []
    th = threading.Thread(target=lambda: out.append(as_nobody(_fake_daemon, str(sock), str(ready), timeout=12)))
    th.start()
    try:
        assert wait_for(ready.exists, 10.0)
        code = main(["driver", "status", "--mdport", f"ipc://{sock}"])
        err = capsys.readouterr().err
        assert code == 2 and "refusing to trust mdport" in err and "uid 65534 (nobody)" in err, err
        with pytest.raises(PermissionError, match="belongs to uid 65534"):
            check_daemon(f"ipc://{sock}")
        check_daemon(f"ipc://{sock}", uids=[NOBODY])  # trusted only when allowed explicitly
    finally:
        th.join()
    assert out == ["served 0"]  # not one request reached it


# --- tcp: CURVE or nothing ------------------------------------------------------------------------------------


def test_tcp_needs_curve_keys(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    keys = make_keys(tmp_path / "keys")
    other = make_keys(tmp_path / "other")
    port = free_port()
    ep = f"tcp://127.0.0.1:{port}"
    assert main(["mdport", "--serial", "/dev/null", "--bind", ep]) == 2  # no key, no bind
    with pytest.raises(MdportPermissionError, match="without CURVE keys"):
        MdportClient(ep)
    with (
        SocatPair(tmp_path) as pty,
        Daemon.driver_sim(pty.a, "--instant"),
        Daemon.mdport(pty.b, ep, "--curve-secret", str(keys["server_secret"]), "--curve-clients", str(keys["clients"])),
    ):
        good = CurveKeys.load(keys["client_secret"], keys["server_public"])
        with MdportClient(ep, curve=good) as c:
            assert c.read_registers(3, NODE, 1) == [3]
            assert c.stats()["authentication"] == "curve"
        monkeypatch.setenv("ITECH_ARM_MDPORT_CURVE", f"{keys['client_secret']}:{keys['server_public']}")
        with MdportClient(ep) as c:
            assert c.read_registers(4, NODE, 1) == [4]
        stranger = CurveKeys.load(other["client_secret"], keys["server_public"])  # a key nobody authorised
        with MdportClient(ep, curve=stranger, reply_timeout=1.0) as c, pytest.raises(MdportError):
            c.read_registers(3, NODE, 1)
        impostor = CurveKeys.load(keys["client_secret"], other["server_public"])  # expects another server
        with MdportClient(ep, curve=impostor, reply_timeout=1.0) as c, pytest.raises(MdportError):
            c.read_registers(3, NODE, 1)


# --- the serial port, held exclusively ---------------------------------------------------------------------------


def test_serial_port_is_exclusive_and_busy_is_not_unplugged(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with line(tmp_path) as lx:
        assert lx.md is not None
        # a second mdport on the same port: busy, naming the holder
        assert main(["mdport", "--serial", lx.pty.b, "--bind", f"ipc://{tmp_path}/second"]) == 1
        err = capsys.readouterr().err
        assert "is busy: held by pid" in err and "--wait-for-port" in err, err
        # an unprivileged program cannot even open it (TIOCEXCL)
        tty = os.path.realpath(lx.pty.b)
        os.chmod(tty, 0o666)
        assert as_nobody(_open, tty) == "refused: Device or resource busy"
        # mbpoll (root, so TIOCEXCL does not stop it) opening the live port is not a lost port
        if subprocess.run(["which", "mbpoll"], capture_output=True).returncode == 0:
            for _ in range(3):
                subprocess.run(
                    ["mbpoll", "-m", "rtu", "-b", "115200", "-P", "none", "-a", "1", "-0", "-1", "-o", "0.2", lx.pty.b],
                    capture_output=True,
                    timeout=20,
                )
        with lx.client() as c:
            st = c.stats()
            assert c.read_registers(2, NODE, 1) == [2]
        assert st["port_losses"] == 0 and st["port_state"] == "up"
        # one that waits for the port sees it busy, not lost
        md2 = Daemon.mdport(lx.pty.b, f"ipc://{tmp_path}/waiting", "--wait-for-port").start()
        try:
            assert wait_for(lambda: "serving" in md2.output, 10.0), md2.output
            with MdportClient(f"ipc://{tmp_path}/waiting") as c2:
                st2 = c2.stats()
            assert st2["port_state"] == "busy" and st2["port_losses"] == 0 and "held by pid" in st2["last_port_error"]
        finally:
            md2.stop()


# --- 3. a bus no client can jam ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def jam(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Line]:
    """mdport with a 100 ms timeout and fault injection (maintenance)."""
    with line(tmp_path_factory.mktemp("jam"), maintenance=True) as lnx:
        yield lnx


def test_the_daemon_sets_timeouts_and_retries(jam: Line) -> None:
    with jam.client(timeout=60.0, retries=254, reply_timeout=10.0) as c:  # asks for a minute and 254 retries
        t0 = time.monotonic()
        with pytest.raises(MdportTimeoutError, match="device 9"):
            c.read_registers(9, 0, 1)
        took = time.monotonic() - t0
        st = c.stats()
    assert took < 1.0  # mdport's 100 ms, no retries: not the minute it asked for
    assert st["timeout_ms"] == 100 and st["retries"] == 0


def test_a_request_past_its_deadline_is_never_sent(jam: Line) -> None:
    """A write queued behind a slow batch, whose client gives up, is dropped, not executed later."""
    with jam.client() as c:
        set_fault(c, 4, FaultKind.LATE, 60)
        c.write_registers(5, TV, [0, 0])
    slow_done = threading.Event()

    def slow() -> None:
        with jam.client(reply_timeout=5.0) as s:
            s.transact([read(4, NODE, 1)] * 12)  # about 0.8 s on the line
        slow_done.set()

    th = threading.Thread(target=slow)
    th.start()
    time.sleep(0.15)
    try:
        with jam.client(reply_timeout=0.2) as c, pytest.raises(MdportExpiredError, match="deadline"):
            c.write_registers(5, TV, [0, 1234])
    finally:
        th.join(10)
    with jam.client() as c:
        set_fault(c, 4, FaultKind.NONE)
        assert c.read_registers(5, TV, 2) == [0, 0]  # never executed
        assert c.stats()["counts"]["expired"] >= 1


def test_a_stopped_mdport_does_not_run_what_its_clients_gave_up_on(tmp_path: Path) -> None:
    """The issue's case: mdport stopped (SIGSTOP), a mode write times out on the client, mdport resumes."""
    with line(tmp_path) as lx, lx.client(reply_timeout=0.3) as c:
        mode = R["modes_of_operation"].address
        c.write_register(2, mode, 8)
        assert lx.md is not None
        lx.md.signal(signal.SIGSTOP)
        try:
            with pytest.raises(MdportUnavailableError, match="no reply within"):
                c.write_register(2, mode, 9)
        finally:
            lx.md.signal(signal.SIGCONT)
        time.sleep(0.3)
        assert c.read_registers(2, mode, 1) == [8]


def test_a_client_that_dies_mid_batch_delays_others_by_at_most_one_transaction(jam: Line, tmp_path: Path) -> None:
    script = tmp_path / "victim.py"
    script.write_text(
        "import sys\n"
        "from itech_arm.hardware.client import MdportClient, read\n"
        "c = MdportClient(sys.argv[1], reply_timeout=30)\n"
        "print('go', flush=True)\n"
        "c.transact([read(4, 2, 1)] * 60)\n"  # drive 4 answers after 60 ms: about 4 s of line time
    )
    with jam.client() as c:
        set_fault(c, 4, FaultKind.LATE, 60)
        st0 = c.stats()
        before = st0["dropped_for_gone"]
        n4 = st0["devices"].get("4", {}).get("transactions", 0)
        victim = subprocess.Popen([sys.executable, str(script), jam.endpoint], stdout=subprocess.PIPE)
        try:
            assert victim.stdout is not None and victim.stdout.readline().strip() == b"go"
            assert wait_for(lambda: c.stats()["devices"].get("4", {}).get("transactions", 0) >= n4 + 3, 10.0)
            victim.send_signal(signal.SIGKILL)
            victim.wait(5)
            t_kill = time.monotonic()
            assert c.read_registers(1, NODE, 1) == [1]  # a bystander, right after the death
            delay = time.monotonic() - t_kill
        finally:
            if victim.poll() is None:
                victim.kill()
                victim.wait()
        set_fault(c, 4, FaultKind.NONE)
        st = c.stats()
    # the transaction on the line when it died finishes (at most one timeout, 100 ms); the rest is dropped
    assert delay <= 0.1 + 0.15, delay
    assert st["dropped_for_gone"] - before > 40
    print(f"\nbystander delayed {delay * 1e3:.1f} ms after its neighbour died mid-batch (timeout 100 ms)")


def test_priority_work_waits_for_at_most_one_transaction_of_a_long_batch(jam: Line) -> None:
    with jam.client() as c:
        set_fault(c, 4, FaultKind.LATE, 60)
    waits: list[float] = []

    def batch() -> None:
        with jam.client(reply_timeout=5.0) as s:
            s.transact([read(4, NODE, 1)] * 20)

    th = threading.Thread(target=batch)
    th.start()
    try:
        time.sleep(0.2)
        with jam.client() as p:
            for _ in range(5):
                t0 = time.monotonic()
                p.transact([read(1, NODE, 1)], priority=True)
                waits.append(time.monotonic() - t0)
    finally:
        th.join(10)
        with jam.client() as c:
            set_fault(c, 4, FaultKind.NONE)
    assert max(waits) < 0.06 + 0.1, waits  # one 60 ms transaction, not the 1.2 s batch


def _rss_kb(pid: int) -> int:
    for row in Path(f"/proc/{pid}/status").read_text().splitlines():
        if row.startswith("VmRSS:"):
            return int(row.split()[1])
    return 0


def test_size_batch_and_client_table_are_bounded(jam: Line) -> None:
    ctx = zmq.Context.instance()
    assert jam.md is not None and jam.md.proc is not None
    pid = jam.md.proc.pid

    def bystander(seconds: float) -> float:
        worst = 0.0
        with jam.client() as c:
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                t0 = time.monotonic()
                c.transact([read(2, NODE, 1)], priority=True)
                worst = max(worst, time.monotonic() - t0)
        return worst

    baseline = bystander(0.4)  # the same reads with nobody misbehaving
    rss0 = _rss_kb(pid)
    worst: list[float] = []
    th = threading.Thread(target=lambda: worst.append(bystander(0.6)))
    th.start()
    try:
        time.sleep(0.05)
        # another program sends 32 MB (ZeroMQ drops its connection at the frame header)
        code = "import sys, time, zmq\ns = zmq.Context().socket(zmq.DEALER)\ns.connect(sys.argv[1])\n"
        code += "s.send(b'M\\x02' + bytes(32 << 20))\ntime.sleep(0.3)\n"
        subprocess.run([sys.executable, "-c", code, jam.endpoint], timeout=30, check=True)
    finally:
        th.join()
    assert _rss_kb(pid) - rss0 < 8 * 1024  # never taken into mdport's memory
    assert worst[0] < max(0.2, 3 * baseline), (worst, baseline)  # nobody stalled by it
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(jam.endpoint)
    t = Transaction(3, 1, 0, 1)
    head = bytearray(encode_request(9, [t]))
    head[11] = 65  # claims 65 transactions
    s.send(bytes(head) + bytes(64 * 12))
    assert s.poll(3000)
    rep = decode_reply(s.recv())
    assert rep.status == Status.BAD_REQUEST and "at most 64" in rep.message
    s.close()
    for _ in range(300):  # 300 throw-away clients: the table keeps at most 256
        q = ctx.socket(zmq.DEALER)
        q.setsockopt(zmq.LINGER, 0)
        q.connect(jam.endpoint)
        q.send(encode_request(1, [], op=OP_PING))
        q.poll(2000)
        q.close()
    with jam.client() as c:
        st = c.stats()
    assert len(st["clients"]) <= 256 and st["clients_expired"] >= 44
    assert len(json.dumps(st)) < 200_000


def test_a_req_socket_gets_its_replies(jam: Line) -> None:
    ctx = zmq.Context.instance()
    s = ctx.socket(zmq.REQ)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(jam.endpoint)
    for k in range(3):
        s.send(encode_request(100 + k, [Transaction(3, 3, NODE, 1)]))
        assert s.poll(3000)
        rep = decode_reply(s.recv())
        assert rep.req_id == 100 + k and rep.status == Status.OK and rep.results[0].values == (3,)
    s.send(b"junk")
    assert s.poll(3000)
    assert decode_reply(s.recv()).status == Status.BAD_REQUEST  # refused with a clear reply
    s.close()
