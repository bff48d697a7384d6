"""``itech-arm mdport``: the gatekeeper that owns the RS485 line and serves many programs over ZeroMQ.

The paper's mdport (SPEC.md section 2) was C++ on libmodbus; this one is Python on pymodbus's asyncio serial
client, with the same job: take Modbus requests from any number of programs, put them on the one serial line one
at a time, and send each reply back to the program that asked. On top of that:

* **Fair queueing.** Each client (ZeroMQ identity) has its own queue; queues are served round robin, so a chatty
  program cannot starve a quiet one. Requests flagged *priority* (real-time streams such as
  :class:`~itech_arm.hardware.robot.HardwareRobot`'s control cycle) go in a lane served first, but never more than
  ``priority_burst`` in a row while ordinary work waits. A request is a batch of transactions run back to back;
  a priority request may carry ``max_wait`` and is dropped unsent when it queued longer (a stale reference is
  worse than none).
* **Timeouts that do not mix replies up.** pymodbus runs with ``retries=0`` and the request's own timeout;
  mdport retries itself. RTU frames carry no transaction id, so after a timeout mdport waits until the line has
  been quiet for ``quiet`` seconds and discards whatever arrived before sending anything else.
* **Clear errors, never a dead daemon.** Timeout, bad frame (bytes came back but no valid frame: CRC), Modbus
  exception, malformed request, queue full, port down: each is an error reply to the asking client only.
* **The adapter may come and go.** When the port disappears every request fails fast with "port down"; mdport
  retries opening it every ``reconnect_interval`` and carries on when it is back.
* **Statistics** per device and per client, bus-time percentiles (``itech-arm mdport stats``).
* Binds ipc:// or loopback only, unless ``allow_remote`` (:func:`~itech_arm.hardware.endpoint.check_bind`).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import logging
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zmq

from itech_arm.hardware.endpoint import check_bind, ipc_path
from itech_arm.hardware.protocol import (
    DEFAULT_RETRIES,
    FLAG_STOP_ON_ERROR,
    OP_PING,
    OP_STATS,
    OP_TRANSACT,
    ProtocolError,
    Request,
    Result,
    Status,
    Transaction,
    decode_request,
    encode_reply,
    peek_req_id,
)

log = logging.getLogger("itech_arm.mdport")


@dataclass
class MdportConfig:
    """mdport's settings. Times in seconds.

    ``timeout``: one try on the bus; ``retries``: further tries (requests may ask for others); ``quiet``: the
    silence required after a timeout before the line is used again (default: ``timeout``); ``queue_limit``:
    requests queued per client; ``priority_burst``: priority requests served in a row while others wait;
    ``broadcast_delay``: the pause after a broadcast (the drives execute it without answering).
    """

    serial: str
    bind: str
    baud: int = 1_000_000
    parity: str = "N"
    stopbits: int = 1
    allow_remote: bool = False
    timeout: float = 0.05
    retries: int = 1
    quiet: float | None = None
    queue_limit: int = 256
    priority_burst: int = 8
    reconnect_interval: float = 0.5
    broadcast_delay: float = 0.002
    wait_for_port: bool = False

    def validate(self) -> None:
        check_bind(self.bind, self.allow_remote)
        if self.baud <= 0:
            raise ValueError(f"baud rate must be positive, got {self.baud}")
        if self.parity not in ("N", "E", "O"):
            raise ValueError(f"parity must be N, E or O, got {self.parity!r}")
        if not 0 < self.timeout <= 65:
            raise ValueError(f"timeout must be in (0, 65] s, got {self.timeout}")
        if not 0 <= self.retries < DEFAULT_RETRIES:
            raise ValueError(f"retries must be 0..254, got {self.retries}")
        if self.quiet is not None and not 0 <= self.quiet <= 10:
            raise ValueError(f"quiet must be in [0, 10] s, got {self.quiet}")
        if self.queue_limit < 1 or self.priority_burst < 1:
            raise ValueError("queue_limit and priority_burst must be at least 1")


@dataclass
class _Job:
    ident: bytes
    req: Request
    t_in: float  # time.monotonic() when it arrived
    t_perf: float = 0.0  # time.perf_counter() when it arrived


@dataclass
class _DeviceStats:
    transactions: int = 0
    by_status: collections.Counter[str] = field(default_factory=collections.Counter)
    bus_s: float = 0.0


@dataclass
class _ClientStats:
    requests: int = 0
    transactions: int = 0
    errors: int = 0
    last_seen: float = 0.0


class Mdport:
    """The daemon. ``await Mdport(config).run(stop)`` serves until ``stop`` is set."""

    def __init__(self, config: MdportConfig) -> None:
        config.validate()
        self.cfg = config
        self.quiet = config.timeout if config.quiet is None else config.quiet
        self._lanes: tuple[collections.OrderedDict[bytes, collections.deque[_Job]], ...] = (
            collections.OrderedDict(),  # normal
            collections.OrderedDict(),  # priority
        )
        self._wake = asyncio.Event()
        self._streak = 0
        self._queued = 0
        self._stopping = False
        self._client: Any = None
        self._port_up = False
        self._rx_bytes = 0
        self._last_rx = 0.0
        self._t_tx = 0.0
        self._line_wait = 0.0  # time spent waiting for the line (sent -> answered), for the benchmark
        self.t_start = time.monotonic()
        self.devices: dict[int, _DeviceStats] = collections.defaultdict(_DeviceStats)
        self.clients: dict[bytes, _ClientStats] = collections.defaultdict(_ClientStats)
        self.counts: collections.Counter[str] = collections.Counter()
        self.bus_times: collections.deque[float] = collections.deque(maxlen=4096)
        self.timing: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=2048)
        self.queue_max = 0
        self.port_losses = 0
        self.reconnects = 0
        self.last_port_error = ""
        self._sock: zmq.Socket[bytes] | None = None

    # --- the serial side -----------------------------------------------------------------------------------
    def _trace(self, sending: bool, data: bytes) -> bytes:
        if sending:
            self._t_tx = time.perf_counter()
        else:
            self._rx_bytes = len(data)
            self._last_rx = time.perf_counter()
        return data

    @staticmethod
    async def _fast_io(client: Any) -> None:
        """Shorten pymodbus's serial transport on both sides: frames are written to the port at once (pymodbus
        defers every write to the loop's next turn through add_writer) and answers are read with one
        ``os.read`` (pyserial's read adds a select call). Falls back to the deferred write when the OS buffer
        is full; a read error or end of file closes the transport, which is how a vanished adapter shows."""
        for _ in range(3):  # let the transport's setup (scheduled with call_soon) register its reader first
            await asyncio.sleep(0)
        tr = client.ctx.transport
        ser = getattr(tr, "sync_serial", None)
        if ser is None or getattr(tr, "force_poll", True):
            return
        deferred = tr.write

        def write(data: bytes) -> None:
            if not tr.intern_write_buffer and tr.sync_serial is not None:
                try:
                    n = tr.sync_serial.write(data) or 0
                except (BlockingIOError, InterruptedError):
                    n = 0
                except OSError as exc:  # serial.SerialException: the adapter went away
                    tr.close(exc=exc)
                    return
                if n >= len(data):
                    return
                data = data[n:]
            deferred(data)

        tr.write = write
        try:
            fd = ser.fileno()
        except Exception:  # pyserial URL handlers without a file descriptor keep pymodbus's reader
            return
        loop = tr.async_loop
        proto = tr.intern_protocol

        def read_ready() -> None:
            try:
                data = os.read(fd, 1024)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                tr.close(exc=exc)
                return
            if not data:
                tr.close(exc=ConnectionError("the serial port was closed"))
                return
            proto.data_received(data)

        loop.remove_reader(fd)
        loop.add_reader(fd, read_ready)

    def _make_client(self) -> Any:
        from pymodbus.client import AsyncModbusSerialClient

        return AsyncModbusSerialClient(
            self.cfg.serial,
            baudrate=self.cfg.baud,
            parity=self.cfg.parity,
            stopbits=self.cfg.stopbits,
            timeout=max(self.cfg.timeout, 1.0),
            retries=0,
            reconnect_delay=0,
            trace_packet=self._trace,
        )

    async def _open(self) -> bool:
        if self._client is not None:
            with contextlib.suppress(Exception):
                self._client.close()
        self._client = self._make_client()
        self._client.ctx.comm_params.timeout_connect = 1.0
        self._client.set_max_no_responses(1 << 30)  # never close the line because one device is silent
        ok = bool(await self._client.connect())
        if ok:
            await self._fast_io(self._client)
            if not self._port_up and self.port_losses:
                self.reconnects += 1
                log.warning("serial port %s is back", self.cfg.serial)
            self._port_up = True
        return ok

    async def _watch_port(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            await asyncio.sleep(self.cfg.reconnect_interval)
            if self._client is not None and self._client.connected:
                continue
            if self._port_up:
                self._port_up = False
                self.port_losses += 1
                self.last_port_error = f"lost at {time.strftime('%H:%M:%S')}"
                log.warning("serial port %s lost; retrying every %g s", self.cfg.serial, self.cfg.reconnect_interval)
            with contextlib.suppress(Exception):
                await self._open()

    async def _flush(self) -> None:
        """After a timeout: wait for ``quiet`` seconds of silence on the line (at most 10x that), then drop
        everything received, so a late answer is never taken for the next one."""
        t_end = time.perf_counter() + 10 * self.quiet + 0.001
        since = time.perf_counter()
        while True:
            now = time.perf_counter()
            left = max(self._last_rx, since) + self.quiet - now
            if left <= 0 or now >= t_end:
                break
            await asyncio.sleep(left)
        if self._client is not None:
            self._client.ctx.recv_buffer = b""

    @staticmethod
    def _pdu(t: Transaction) -> Any:
        """The pymodbus request PDU of a transaction."""
        from pymodbus.pdu import register_message as rm

        if t.fc == 3:
            return rm.ReadHoldingRegistersRequest(address=t.address, count=t.count, dev_id=t.device)
        if t.fc == 4:
            return rm.ReadInputRegistersRequest(address=t.address, count=t.count, dev_id=t.device)
        if t.fc == 6:
            return rm.WriteSingleRegisterRequest(address=t.write_address, registers=list(t.values), dev_id=t.device)
        if t.fc == 16:
            return rm.WriteMultipleRegistersRequest(address=t.write_address, registers=list(t.values), dev_id=t.device)
        return rm.ReadWriteMultipleRegistersRequest(
            read_address=t.address,
            read_count=t.count,
            write_address=t.write_address,
            write_registers=list(t.values),
            dev_id=t.device,
        )

    async def _one(self, t: Transaction, timeout: float) -> Any:
        """One request and its answer through pymodbus's transaction manager (framer, PDU codecs, transport),
        without its ``execute`` wrapper: mdport serialises the line itself, retries itself and needs neither
        the lock nor ``asyncio.wait_for`` per request. Returns the response PDU, or None for a broadcast;
        raises TimeoutError."""
        ctx = self._client.ctx
        if not ctx.transport:
            raise ConnectionError("not connected")
        pdu = self._pdu(t)
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[Any] = loop.create_future()
        ctx.response_future = fut
        ctx.recv_buffer = b""
        ctx.pdu_send(pdu)
        if t.device == 0:
            fut.cancel()
            return None
        handle = loop.call_later(timeout, _expire, fut)
        try:
            return await fut
        finally:
            handle.cancel()

    async def transact(self, t: Transaction, timeout: float, retries: int) -> Result:
        """One transaction on the bus, with ``retries`` further tries after a timeout or a bad frame."""
        status = Status.TIMEOUT
        for _ in range(retries + 1):
            c = self._client
            if c is None or not c.connected:
                return Result(Status.PORT_DOWN)
            self._rx_bytes = 0
            self._t_tx = self._last_rx = 0.0
            try:
                rsp = await self._one(t, timeout)
            except TimeoutError:
                status = Status.BAD_FRAME if self._rx_bytes else Status.TIMEOUT
                await self._flush()
                continue
            except OSError:  # ConnectionError and serial errors: the port went away
                return Result(Status.PORT_DOWN)
            if self._last_rx > self._t_tx > 0:
                self._line_wait += self._last_rx - self._t_tx  # from the frame written to the answer read
            if t.device == 0:
                await asyncio.sleep(self.cfg.broadcast_delay)
                return Result(Status.OK)
            if rsp.isError():
                code = int(getattr(rsp, "exception_code", 0))
                return Result(Status.MODBUS_EXCEPTION, code)
            if t.fc in (3, 4, 23):
                regs = tuple(int(v) for v in rsp.registers)
                if len(regs) != t.count:
                    status = Status.BAD_FRAME
                    await self._flush()
                    continue
                return Result(Status.OK, 0, regs)
            return Result(Status.OK)
        return Result(status)

    # --- the ZeroMQ side ------------------------------------------------------------------------------------
    def _reply(self, ident: bytes, data: bytes) -> None:
        assert self._sock is not None
        with contextlib.suppress(zmq.ZMQError):  # a vanished client (ROUTER drops it) or a full pipe
            self._sock.send_multipart([ident, data], zmq.NOBLOCK)

    def _readable(self) -> None:
        """Drain the ROUTER socket (its FD is edge-triggered) and handle every request at once."""
        sock = self._sock
        assert sock is not None
        while int(sock.getsockopt(zmq.EVENTS)) & zmq.POLLIN:
            try:
                frames = sock.recv_multipart(zmq.NOBLOCK)
            except zmq.Again:
                break
            if len(frames) >= 2:
                self._handle(frames[0], frames[-1])

    def _handle(self, ident: bytes, data: bytes) -> None:
        cs = self.clients[ident]
        cs.requests += 1
        cs.last_seen = time.monotonic()
        try:
            req = decode_request(data)
        except ProtocolError as exc:
            self.counts["bad_request"] += 1
            cs.errors += 1
            self._reply(ident, encode_reply(0, Status.BAD_REQUEST, peek_req_id(data), [], str(exc)))
            return
        if req.op == OP_PING:
            self._reply(ident, encode_reply(OP_PING, Status.OK, req.req_id, []))
            return
        if req.op == OP_STATS:
            self._reply(ident, encode_reply(OP_STATS, Status.OK, req.req_id, [], json.dumps(self.stats())))
            return
        problems = [(k, p) for k, t in enumerate(req.transactions) if (p := t.validate())]
        if problems:
            k, p = problems[0]
            self.counts["bad_request"] += 1
            cs.errors += 1
            msg = f"transaction {k + 1} of {len(req.transactions)}: {p}"
            self._reply(ident, encode_reply(OP_TRANSACT, Status.BAD_REQUEST, req.req_id, [], msg))
            return
        if self._stopping:
            self._reply(ident, encode_reply(OP_TRANSACT, Status.SHUTTING_DOWN, req.req_id, [], "mdport is stopping"))
            return
        lane = self._lanes[1 if req.priority else 0]
        q = lane.get(ident)
        if q is None:
            q = lane[ident] = collections.deque()
        if len(q) >= self.cfg.queue_limit:
            self.counts["busy"] += 1
            cs.errors += 1
            msg = f"{len(q)} requests already queued (limit {self.cfg.queue_limit})"
            self._reply(ident, encode_reply(OP_TRANSACT, Status.BUSY, req.req_id, [], msg))
            return
        q.append(_Job(ident, req, time.monotonic(), time.perf_counter()))
        self._queued += 1
        self.queue_max = max(self.queue_max, self._queued)
        self._wake.set()

    def _pick(self) -> _Job | None:
        normal, prio = self._lanes
        if prio and (not normal or self._streak < self.cfg.priority_burst):
            lane = prio
            self._streak += 1
        elif normal:
            lane = normal
            self._streak = 0
        else:
            return None
        ident, q = next(iter(lane.items()))
        job = q.popleft()
        self._queued -= 1
        del lane[ident]
        if q:
            lane[ident] = q  # to the back of the round
        return job

    async def _work(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            job = self._pick()
            if job is None:
                self._wake.clear()
                await self._wake.wait()
                continue
            await self._serve(job)
            self._readable()  # sending may have consumed the FD's edge: look for requests now

    async def _serve(self, job: _Job) -> None:
        req = job.req
        cs = self.clients[job.ident]
        n = len(req.transactions)
        if req.max_wait_ms and (time.monotonic() - job.t_in) * 1000.0 > req.max_wait_ms:
            self.counts["expired"] += 1
            cs.errors += 1
            waited = (time.monotonic() - job.t_in) * 1000.0
            expired = [Result(Status.EXPIRED)] * n
            msg = f"waited {waited:.1f} ms in the queue, limit {req.max_wait_ms} ms"
            self._reply(job.ident, encode_reply(OP_TRANSACT, Status.EXPIRED, req.req_id, expired, msg))
            return
        timeout = req.timeout_ms / 1000.0 if req.timeout_ms else self.cfg.timeout
        retries = self.cfg.retries if req.retries == DEFAULT_RETRIES else req.retries
        results: list[Result] = []
        failed = False
        t_start = time.perf_counter()
        line0 = self._line_wait
        try:
            for t in req.transactions:
                if failed and req.flags & FLAG_STOP_ON_ERROR:
                    results.append(Result(Status.SKIPPED))
                    continue
                t0 = time.perf_counter()
                r = await self.transact(t, timeout, retries)
                dt = time.perf_counter() - t0
                results.append(r)
                ds = self.devices[t.device]
                ds.transactions += 1
                ds.by_status[r.status.name.lower()] += 1
                ds.bus_s += dt
                self.bus_times.append(dt)
                self.counts[r.status.name.lower()] += 1
                cs.transactions += 1
                if r.status != Status.OK:
                    failed = True
                    cs.errors += 1
        except asyncio.CancelledError:  # stopping in the middle of a batch: say so for the rest of it
            results += [Result(Status.SHUTTING_DOWN)] * (n - len(results))
            self._reply(
                job.ident, encode_reply(OP_TRANSACT, Status.SHUTTING_DOWN, req.req_id, results, "mdport stopped")
            )
            raise
        self.counts["priority_requests" if req.priority else "requests"] += 1
        overall = Status.OK if not failed else next(r.status for r in results if r.status != Status.OK)
        self._reply(job.ident, encode_reply(OP_TRANSACT, overall, req.req_id, results))
        t_end = time.perf_counter()
        # where a request's time went: queued, on the line, and mdport's own work (everything else)
        self.timing.append((t_start - job.t_perf, self._line_wait - line0, t_end - job.t_perf))

    # --- statistics -----------------------------------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        """Everything ``itech-arm mdport stats`` shows."""
        times = sorted(self.bus_times)

        def pct(p: float) -> float | None:
            return round(times[min(len(times) - 1, int(p * len(times)))] * 1e3, 3) if times else None

        now = time.monotonic()
        return {
            "uptime_s": round(now - self.t_start, 3),
            "serial": self.cfg.serial,
            "baud": self.cfg.baud,
            "bind": self.cfg.bind,
            "port_up": bool(self._client is not None and self._client.connected),
            "port_losses": self.port_losses,
            "reconnects": self.reconnects,
            "timeout_ms": self.cfg.timeout * 1e3,
            "retries": self.cfg.retries,
            "quiet_ms": self.quiet * 1e3,
            "queued": self._queued,
            "queue_max": self.queue_max,
            "counts": dict(self.counts),
            "line_wait_s": round(self._line_wait, 6),
            "cpu_s": round(time.process_time(), 6),
            "cpu_user_s": round(os.times().user, 3),
            "cpu_system_s": round(os.times().system, 3),
            "transaction_ms": {"p50": pct(0.5), "p99": pct(0.99), "max": pct(1.0), "samples": len(times)},
            "request_us": self._timing(),
            "devices": {
                str(d): {
                    "transactions": s.transactions,
                    "by_status": dict(s.by_status),
                    "mean_ms": round(s.bus_s / s.transactions * 1e3, 3) if s.transactions else None,
                }
                for d, s in sorted(self.devices.items())
            },
            "clients": {
                ident.hex(): {
                    "requests": c.requests,
                    "transactions": c.transactions,
                    "errors": c.errors,
                    "idle_s": round(now - c.last_seen, 3),
                }
                for ident, c in self.clients.items()
            },
        }

    def _timing(self) -> dict[str, float | None]:
        """Medians (us) over the last requests: queued, on the line, mdport's own (arrival to reply sent,
        less queue and line), and the whole stay."""
        if not self.timing:
            return {"queued": None, "line": None, "own": None, "total": None}
        q = sorted(x[0] for x in self.timing)
        ln = sorted(x[1] for x in self.timing)
        own = sorted(x[2] - x[0] - x[1] for x in self.timing)
        tot = sorted(x[2] for x in self.timing)
        m = len(q) // 2
        return {
            "queued": round(q[m] * 1e6, 1),
            "line": round(ln[m] * 1e6, 1),
            "own": round(own[m] * 1e6, 1),
            "total": round(tot[m] * 1e6, 1),
        }

    # --- life cycle ----------------------------------------------------------------------------------------
    async def run(self, stop: asyncio.Event, ready: Callable[[], None] | None = None) -> None:
        """Open the port, bind, serve until ``stop``; then answer what is queued with "shutting down"."""
        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
        if not await self._open():
            if not self.cfg.wait_for_port:
                raise OSError(f"cannot open serial port {self.cfg.serial} (pass --wait-for-port to wait for it)")
            log.warning(
                "serial port %s not there yet; retrying every %g s", self.cfg.serial, self.cfg.reconnect_interval
            )
            self._port_up = True  # so that the watcher counts it as lost and keeps retrying
        ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context.instance()
        self._sock = ctx.socket(zmq.ROUTER)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.RCVHWM, 10000)
        self._sock.setsockopt(zmq.SNDHWM, 10000)
        path = ipc_path(self.cfg.bind)
        if path is not None:
            _claim_ipc(path)
        try:
            self._sock.bind(self.cfg.bind)
        except zmq.ZMQError as exc:
            self._sock.close()
            if self._client is not None:
                self._client.close()
            raise OSError(f"cannot bind {self.cfg.bind}: {exc}") from None
        loop = asyncio.get_running_loop()
        fd = int(self._sock.getsockopt(zmq.FD))
        loop.add_reader(fd, self._readable)
        loop.call_soon(self._readable)
        tasks = [
            asyncio.ensure_future(self._work(stop)),
            asyncio.ensure_future(self._watch_port(stop)),
        ]
        if ready is not None:
            ready()
        try:
            waiter = asyncio.ensure_future(stop.wait())
            done, _ = await asyncio.wait([waiter, *tasks], return_when=asyncio.FIRST_COMPLETED)
            for d in done:
                if d is not waiter and d.exception() is not None:
                    raise d.exception()  # type: ignore[misc]
        finally:
            self._stopping = True
            loop.remove_reader(fd)
            for t in tasks:
                t.cancel()
            for t in tasks:
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await t
            for lane in self._lanes:
                for q in lane.values():
                    for job in q:
                        results = [Result(Status.SHUTTING_DOWN)] * len(job.req.transactions)
                        self._reply(
                            job.ident,
                            encode_reply(OP_TRANSACT, Status.SHUTTING_DOWN, job.req.req_id, results, "mdport stopped"),
                        )
                lane.clear()
            self._sock.close()
            if self._client is not None:
                self._client.close()
            if path is not None:
                with contextlib.suppress(OSError):
                    path.unlink()


def _expire(fut: asyncio.Future[Any]) -> None:
    if not fut.done():
        fut.set_exception(TimeoutError())


def _claim_ipc(path: Any) -> None:
    """Refuse to steal a live daemon's socket; remove a stale one left by a crash."""
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        return
    ctx: zmq.Context[zmq.Socket[bytes]] = zmq.Context.instance()
    probe = ctx.socket(zmq.DEALER)
    probe.setsockopt(zmq.LINGER, 0)
    try:
        probe.connect(f"ipc://{path}")
        from itech_arm.hardware.protocol import encode_request

        probe.send(encode_request(1, [], op=OP_PING))
        alive = bool(probe.poll(300))
    finally:
        probe.close()
    if alive:
        raise OSError(f"another mdport is already serving ipc://{path}")
    path.unlink()


def run_mdport(config: MdportConfig, announce: Callable[[str], None] | None = None) -> None:
    """Run mdport in the foreground until SIGINT or SIGTERM (the ``itech-arm mdport`` command)."""
    config.validate()

    async def main() -> None:
        md = Mdport(config)
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)

        def ready() -> None:
            if announce is not None:
                announce(
                    f"mdport: {config.serial} at {config.baud} baud, serving {config.bind} "
                    f"(timeout {config.timeout * 1e3:g} ms, retries {config.retries})"
                )

        await md.run(stop, ready)

    asyncio.run(main())
