"""``itech-arm mdport``: the gatekeeper that owns the RS485 line and serves many programs over ZeroMQ.

The paper's mdport (SPEC.md section 2) was C++ on libmodbus; this one is Python on pymodbus's RTU framer and
PDU codecs, with the same job: take Modbus requests from any number of programs, put them on the one serial
line one at a time, and send each reply back to the program that asked. Its parts:

* the transport (:mod:`itech_arm.hardware.serial_line`): the port held exclusively, one transaction at a time;
* the scheduler (:mod:`itech_arm.hardware.scheduler`): fair queues, the priority lane, preemption between
  transactions;
* the statistics (:mod:`itech_arm.hardware.statistics`);
* who may connect (:mod:`itech_arm.hardware.access`) and what they may write (:mod:`itech_arm.hardware.policy`).

This module ties them to a ZeroMQ ROUTER socket and sets the rules no client can change:

* **The daemon sets timeouts and retries**, per device (capped at :data:`TIMEOUT_CAP`, :data:`RETRIES_CAP`);
  a request may only ask for less. One transaction therefore holds the line for at most
  :attr:`MdportConfig.worst_transaction` seconds, and that is all another client can delay a control cycle by.
* **Deadlines.** Every request has one (its own, or :attr:`MdportConfig.max_request` at most); a transaction
  that could not be finished before it is not started (when the time left does not cover every retry, one try
  shortened to end by the deadline goes, if at least its frames and :data:`MIN_TRY` fit): the rest of the
  request is answered "expired", never sent late. A client that gave up never sees its write executed
  afterwards.
* **Work for vanished clients is dropped**: before each transaction mdport checks (at most every
  ``probe_interval`` per client; a priority request, which runs whole, before its first transaction) that the
  asking client is still connected; if not, everything it queued is discarded.
* **Bounded input**: messages over :data:`~itech_arm.hardware.protocol.MAX_MESSAGE` bytes are cut off by
  ZeroMQ (ZMQ_MAXMSGSIZE), at most :data:`~itech_arm.hardware.protocol.MAX_BATCH` transactions per request,
  ``queue_limit`` queued requests per client, a client table that expires.
* **Errors are replies, never a dead daemon**: timeout, bad frame, Modbus exception, malformed or forbidden
  request, queue full, expired, port down or busy: each an error reply to the asking client only. DEALER and
  REQ clients both get their replies (the routing envelope is kept).
* **The adapter may come and go**: requests fail fast with "port down"; mdport retries opening the port every
  ``reconnect_interval`` and carries on when it is back. A port held by another program is "busy", not lost.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import json
import logging
import os
import signal
import stat
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zmq

from itech_arm.hardware import policy
from itech_arm.hardware.access import ZAP_DOMAIN, ZAP_ENDPOINT, CurveKeys, PeerPolicy, load_public_keys
from itech_arm.hardware.endpoint import check_bind, ipc_path, is_tcp, private_directory
from itech_arm.hardware.errors import describe
from itech_arm.hardware.protocol import (
    DEFAULT_RETRIES,
    FLAG_STOP_ON_ERROR,
    MAX_MESSAGE,
    OP_PING,
    OP_STATS,
    OP_TRANSACT,
    ProtocolError,
    Result,
    Status,
    Transaction,
    decode_request,
    encode_reply,
    encode_request,
    peek_req_id,
)
from itech_arm.hardware.rtu import LineTiming, request_bytes, response_bytes, spec_gap
from itech_arm.hardware.scheduler import Job, Scheduler
from itech_arm.hardware.serial_line import PortBusyError, RtuMaster, SerialLine
from itech_arm.hardware.statistics import ClientStats, Stats

log = logging.getLogger("itech_arm.mdport")

TIMEOUT_CAP = 0.25  # s: the longest a device may be given to answer one try
RETRIES_CAP = 3
QUIET_CAP = 0.25  # s
MAX_REQUEST_CAP = 30.0  # s: the longest deadline a request may have
MIN_TRY = 0.002  # s beyond the frames' time: the shortest try worth starting before a deadline


@dataclass
class MdportConfig:
    """mdport's settings. Times in seconds.

    ``timeout``: one try on the bus beyond the frames' own time on the line; ``device_timeouts``: per device id,
    instead; ``retries``: further tries; ``quiet``: the silence required after a failed try before the line is
    used again (default: the timeout); ``max_request``: the deadline of a request that names none, and the
    longest one may name; ``maintenance``: lift the write policy (commissioning); ``allow_uids``: uids besides
    mdport's own that may connect over ipc; ``curve_secret`` / ``curve_clients``: the server's CURVE
    certificate (``*.key_secret``) and a directory of the authorised clients' public ones, required for tcp;
    ``queue_limit``: requests queued per client; ``priority_burst``: priority requests served in a row while
    others wait; ``broadcast_delay``: the pause after a broadcast (the drives execute it without answering);
    ``client_expiry``, ``max_clients``: the client table's bounds; ``probe_interval``: how often a served
    client's presence is checked.
    """

    serial: str
    bind: str
    baud: int = 1_000_000
    parity: str = "N"
    stopbits: int = 1
    allow_remote: bool = False
    timeout: float = 0.02
    retries: int = 1
    quiet: float | None = None
    device_timeouts: dict[int, float] = field(default_factory=dict)
    max_request: float = 5.0
    maintenance: bool = False
    allow_uids: tuple[int, ...] = ()
    curve_secret: str | None = None
    curve_clients: str | None = None
    queue_limit: int = 256
    priority_burst: int = 2
    reconnect_interval: float = 0.5
    broadcast_delay: float = 0.002
    wait_for_port: bool = False
    client_expiry: float = 60.0
    max_clients: int = 256
    probe_interval: float = 0.005
    control_id: int = policy.EMULATOR_CONTROL_ID

    @property
    def quiet_s(self) -> float:
        return self.timeout if self.quiet is None else self.quiet

    def device_timeout(self, device: int) -> float:
        return self.device_timeouts.get(device, self.timeout)

    @property
    def worst_transaction(self) -> float:
        """The longest one transaction can hold up the next (s): every try timing out, each followed by the
        quiet wait, for the largest frames at this baud."""
        frames = LineTiming(self.baud, gap_s=spec_gap(self.baud)).transaction_s(request_bytes(16, 0, 123), 255)
        slowest = max([self.timeout, *self.device_timeouts.values()])
        return (self.retries + 1) * (slowest + frames + self.quiet_s)

    def validate(self) -> None:
        check_bind(self.bind, self.allow_remote, curve=self.curve_secret is not None)
        if is_tcp(self.bind) and not self.curve_clients:
            raise ValueError("a tcp endpoint needs the authorised clients' CURVE public keys as well")
        if self.baud <= 0:
            raise ValueError(f"baud rate must be positive, got {self.baud}")
        if self.parity not in ("N", "E", "O"):
            raise ValueError(f"parity must be N, E or O, got {self.parity!r}")
        for what, t in [
            ("timeout", self.timeout),
            *((f"device {d} timeout", v) for d, v in self.device_timeouts.items()),
        ]:
            if not 0 < t <= TIMEOUT_CAP:
                raise ValueError(f"{what} must be in (0, {TIMEOUT_CAP:g}] s, got {t:g}")
        if any(not 1 <= d <= 247 for d in self.device_timeouts):
            raise ValueError("per-device timeouts need device ids 1..247")
        if not 0 <= self.retries <= RETRIES_CAP:
            raise ValueError(f"retries must be 0..{RETRIES_CAP}, got {self.retries}")
        if self.quiet is not None and not 0 <= self.quiet <= QUIET_CAP:
            raise ValueError(f"quiet time must be in [0, {QUIET_CAP:g}] s, got {self.quiet:g}")
        if not 0 < self.max_request <= MAX_REQUEST_CAP:
            raise ValueError(f"the longest request deadline must be in (0, {MAX_REQUEST_CAP:g}] s")
        if self.queue_limit < 1 or self.priority_burst < 1 or self.max_clients < 1:
            raise ValueError("queue limit, priority burst and client table size must be at least 1")


class Mdport:
    """The daemon. ``await Mdport(config).run(stop)`` serves until ``stop`` is set."""

    def __init__(self, config: MdportConfig) -> None:
        config.validate()
        self.cfg = config
        self.line = SerialLine(config.serial, baud=config.baud, parity=config.parity, stopbits=config.stopbits)
        self.master: RtuMaster | None = None
        self.sched = Scheduler(queue_limit=config.queue_limit, priority_burst=config.priority_burst)
        self.stats = Stats(client_expiry=config.client_expiry, max_clients=config.max_clients)
        curve_clients = load_public_keys(config.curve_clients) if config.curve_clients else frozenset()
        self.peers = PeerPolicy.for_this_user(config.allow_uids, curve_clients)
        self.curve = CurveKeys.load(config.curve_secret) if config.curve_secret else None
        self._wake = asyncio.Event()
        self._stopping = False
        self.port_state = "absent"
        self.port_losses = 0
        self.port_busy = 0
        self.reconnects = 0
        self.last_port_error = ""
        self.dropped_for_gone = 0  # transactions never sent because their client had vanished
        self._inflight: Job | None = None
        self._probed: dict[bytes, float] = {}  # perf_counter of each client's last presence probe
        self._local = not is_tcp(config.bind)  # ipc/inproc peers share this host's monotonic clock
        self._ctx: zmq.Context[zmq.Socket[bytes]] | None = None
        self._sock: zmq.Socket[bytes] | None = None
        self._zap: zmq.Socket[bytes] | None = None

    # --- the serial side -----------------------------------------------------------------------------------
    def _open_port(self, loop: asyncio.AbstractEventLoop) -> bool:
        was = self.port_state
        try:
            self.line.open(loop)
        except PortBusyError as exc:
            if was != "busy":
                log.warning("%s", exc)
                self.port_busy += 1
            self.port_state, self.last_port_error = "busy", str(exc)
            return False
        except OSError as exc:
            if was == "up":
                self.port_losses += 1
            self.port_state = "lost" if was in ("up", "lost") else "absent"
            self.last_port_error = str(exc)
            return False
        if was in ("lost", "busy") or (was == "absent" and self.port_losses):
            self.reconnects += 1
            log.warning("serial port %s is back", self.cfg.serial)
        self.port_state = "up"
        return True

    async def _watch_port(self, stop: asyncio.Event) -> None:
        loop = asyncio.get_running_loop()
        while not stop.is_set():
            await asyncio.sleep(self.cfg.reconnect_interval)
            if self.line.up:
                continue
            if self.port_state == "up":
                self.port_losses += 1
                self.port_state = "lost"
                self.last_port_error = f"lost at {time.strftime('%H:%M:%S')}: {self.line.lost or 'closed'}"
                log.warning(
                    "serial port %s lost (%s); retrying every %g s",
                    self.cfg.serial,
                    self.line.lost,
                    self.cfg.reconnect_interval,
                )
            self._open_port(loop)

    # --- the ZeroMQ side ------------------------------------------------------------------------------------
    def _send(self, envelope: list[bytes], data: bytes) -> bool:
        """Send to a client; False if it is gone (ROUTER_MANDATORY: unroutable)."""
        assert self._sock is not None
        try:
            self._sock.send_multipart([*envelope, data], zmq.NOBLOCK)
        except zmq.Again:  # its pipe is full: it does not read; the reply is dropped, the client is not
            return True
        except zmq.ZMQError as exc:
            if exc.errno == zmq.EHOSTUNREACH:
                return False
            raise
        return True

    def _reply(self, job_or_env: Job | list[bytes], data: bytes) -> None:
        env = job_or_env.envelope if isinstance(job_or_env, Job) else job_or_env
        if not self._send(env, data):
            self._gone(env[0])

    def _gone(self, ident: bytes) -> None:
        self._probed.pop(ident, None)
        jobs = self.sched.drop_client(ident)
        for j in jobs:
            self.dropped_for_gone += len(j.req.transactions) - len(j.results)
        if jobs:
            self.stats.counts["dropped_requests"] += len(jobs)

    def _present(self, job: Job) -> bool:
        """Is the client of ``job`` still connected? (An empty message, which clients ignore; ROUTER_MANDATORY
        makes it fail at once for an identity whose connection is gone.) A REQ socket is not probed: it would
        take the probe for a malformed reply and drop the connection; it has one request at a time anyway."""
        if len(job.envelope) > 1:
            return True
        now = time.perf_counter()
        if now - max(job.t_probe, self._probed.get(job.ident, 0.0)) < self.cfg.probe_interval:
            return True
        job.t_probe = now
        self._probed[job.ident] = now  # (per client: its next request within the interval is not probed again)
        if len(self._probed) > 4 * self.cfg.max_clients:
            self._probed.clear()
        return self._send([job.ident], b"")

    def _readable(self) -> None:
        """Drain the ROUTER and ZAP sockets (their FDs are edge-triggered) and handle every message at once."""
        zap = self._zap
        while zap is not None and int(zap.getsockopt(zmq.EVENTS)) & zmq.POLLIN:
            try:
                zap.send_multipart(self.peers.handle(zap.recv_multipart(zmq.NOBLOCK)))
            except zmq.Again:
                break
        sock = self._sock
        assert sock is not None
        while int(sock.getsockopt(zmq.EVENTS)) & zmq.POLLIN:
            try:
                frames = sock.recv_multipart(zmq.NOBLOCK, copy=False)
            except zmq.Again:
                break
            if len(frames) >= 2:
                self._handle(frames)

    def _handle(self, frames: list[zmq.Frame]) -> None:
        ident = frames[0].bytes
        middle = [f.bytes for f in frames[1:-1]]
        data = frames[-1].bytes
        now = time.monotonic()
        new = ident not in self.stats.clients
        cs = self.stats.client(ident, now)
        cs.requests += 1
        if new:
            with contextlib.suppress(Exception):
                cs.peer = str(frames[-1].get("Peer-Address"))
        envelope = [ident, *middle]
        if any(middle):  # only a REQ socket's empty delimiter may sit between identity and message
            self._bad(envelope, cs, data, "one message frame per request (or a REQ socket's envelope)")
            return
        try:
            req = decode_request(data)
        except ProtocolError as exc:
            self._bad(envelope, cs, data, str(exc))
            return
        if req.op == OP_PING:
            self._reply(envelope, encode_reply(OP_PING, Status.OK, req.req_id, []))
            return
        if req.op == OP_STATS:
            self._reply(envelope, encode_reply(OP_STATS, Status.OK, req.req_id, [], json.dumps(self.stats_dict())))
            return
        n = len(req.transactions)
        problems = [(k, p) for k, t in enumerate(req.transactions) if (p := t.validate())]
        if problems:
            k, p = problems[0]
            self._bad(envelope, cs, data, f"transaction {k + 1} of {n}: {p}", req.req_id)
            return
        for k, t in enumerate(req.transactions):
            why = policy.refusal(t, maintenance=self.cfg.maintenance, control_id=self.cfg.control_id)
            if why:
                self.stats.counts["forbidden"] += 1
                cs.errors += 1
                msg = f"transaction {k + 1} of {n} ({describe(t)}): {why}"
                self._reply(envelope, encode_reply(OP_TRANSACT, Status.FORBIDDEN, req.req_id, [], msg))
                return
        if self._stopping:
            self._reply(envelope, encode_reply(OP_TRANSACT, Status.SHUTTING_DOWN, req.req_id, [], "mdport is stopping"))
            return
        limit = self.cfg.max_request
        wait = min(req.deadline_ms / 1000.0, limit) if req.deadline_ms else limit
        t_ref = now
        if req.sent_us and self._local:  # the client's clock is ours: count from when it sent the request
            sent = req.sent_us / 1e6
            if now - 60.0 <= sent <= now + 0.001:
                t_ref = min(now, sent)
        job = Job(ident, envelope, req, now, time.perf_counter(), t_ref + wait)
        refused = self.sched.add(job)
        if refused:
            self.stats.counts["busy"] += 1
            cs.errors += 1
            self._reply(envelope, encode_reply(OP_TRANSACT, Status.BUSY, req.req_id, [], refused))
            return
        asyncio.get_running_loop().call_at(job.deadline, self._expire_queued, job)
        self._wake.set()

    def _expire_queued(self, job: Job) -> None:
        """A queued request whose deadline passed before it was picked: answered "expired" now, never sent."""
        if not self.sched.remove(job):
            return
        self.stats.counts["expired"] += len(job.req.transactions)
        results = [Result(Status.EXPIRED)] * len(job.req.transactions)
        waited = (time.monotonic() - job.t_in) * 1e3
        msg = f"deadline passed while queued ({waited:.1f} ms in the queue)"
        self._reply(job, encode_reply(OP_TRANSACT, Status.EXPIRED, job.req.req_id, results, msg))

    def _bad(self, envelope: list[bytes], cs: ClientStats, data: bytes, msg: str, req_id: int | None = None) -> None:
        self.stats.counts["bad_request"] += 1
        cs.errors += 1
        rid = peek_req_id(data) if req_id is None else req_id
        self._reply(envelope, encode_reply(0 if req_id is None else OP_TRANSACT, Status.BAD_REQUEST, rid, [], msg))

    # --- serving ---------------------------------------------------------------------------------------------
    def _limits(self, job: Job, t: Transaction) -> tuple[float, int, float, float]:
        """Timeout (with the frames' time on the line), retries, the quiet wait still owed after the last
        failure, and the frames' own time (s) of ``t`` for ``job``."""
        dev = self.cfg.device_timeout(t.device)
        req = job.req
        timeout = min(dev, req.timeout_ms / 1000.0) if req.timeout_ms else dev
        retries = self.cfg.retries if req.retries == DEFAULT_RETRIES else min(req.retries, self.cfg.retries)
        frames = self._frames_s(t.fc, t.count, len(t.values), t.device != 0)
        before = self.master.quiet_left(self.cfg.quiet_s) if self.master is not None else 0.0
        return timeout + frames, retries, before, frames

    @functools.lru_cache(maxsize=1024)  # noqa: B019 (one Mdport per process; a few transaction shapes)
    def _frames_s(self, fc: int, count: int, nvalues: int, answered: bool) -> float:
        """The frames' own time (s) on the line of a transaction of this shape, at the spec's gaps."""
        n_req = request_bytes(fc, count, nvalues)
        n_rsp = response_bytes(fc, count, nvalues) if answered else 0
        return LineTiming(self.cfg.baud, gap_s=spec_gap(self.cfg.baud)).transaction_s(n_req, n_rsp)

    async def _step(self, job: Job) -> bool:
        """Advance ``job`` by one transaction; False when its client is gone (the job is dropped)."""
        req = job.req
        t = req.transactions[len(job.results)]
        cs = self.stats.clients.get(job.ident)
        # (a priority request, a control cycle run whole and back to back, is checked before its first transaction)
        if (not job.priority or not job.results) and not self._present(job):
            self._gone(job.ident)
            self.dropped_for_gone += len(req.transactions) - len(job.results)
            self.stats.counts["dropped_requests"] += 1
            return False
        if not job.results:
            job.t_start = time.perf_counter()
            job.line0 = self.master.line_wait if self.master else 0.0
        if job.failed and req.flags & FLAG_STOP_ON_ERROR:
            job.results.append(Result(Status.SKIPPED))
            return True
        if t.device in job.silent:  # it did not answer this request before: do not spend another timeout on it
            job.results.append(Result(Status.SKIPPED))
            job.failed = True
            return True
        timeout, retries, before, frames = self._limits(job, t)
        worst = before + (retries + 1) * timeout + retries * self.cfg.quiet_s
        left = job.deadline - time.monotonic()
        if worst > left:  # not enough time for every try: one try, shortened to end by the deadline, or none
            timeout, retries = left - before, 0
            if timeout < frames + MIN_TRY:
                job.results.append(Result(Status.EXPIRED))
                job.failed = True
                self.stats.counts["expired"] += 1
                return True
        t0 = time.perf_counter()
        if self.master is None or not self.line.up:
            r = Result(Status.PORT_DOWN)
        else:
            r = await self.master.transact(t, timeout, retries, self.cfg.quiet_s)
        self.stats.transaction(t.device, r.status, time.perf_counter() - t0, cs)
        job.results.append(r)
        if r.status != Status.OK:
            job.failed = True
            if r.status == Status.TIMEOUT:
                job.silent.add(t.device)
        return True

    def _finish(self, job: Job) -> None:
        req = job.req
        self.stats.counts["priority_requests" if job.priority else "requests"] += 1
        bad = [r.status for r in job.results if r.status != Status.OK]
        overall = bad[0] if bad else Status.OK
        msg = ""
        if Status.EXPIRED in bad:
            waited = (time.monotonic() - job.t_in) * 1e3
            msg = f"deadline {(job.deadline - job.t_in) * 1e3:.0f} ms after arrival, {waited:.1f} ms passed"
        self._reply(job, encode_reply(OP_TRANSACT, overall, req.req_id, job.results, msg))
        line = (self.master.line_wait if self.master else 0.0) - job.line0
        t_end = time.perf_counter()
        self.stats.request_timing(max(0.0, job.t_start - job.t_perf), line, t_end - job.t_perf)

    async def _work(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            job = self.sched.pick()
            if job is None:
                self._wake.clear()
                await self._wake.wait()
                continue
            self._inflight = job
            alive = True
            if job.priority:
                while alive and not job.done:
                    alive = await self._step(job)
            else:
                alive = await self._step(job)
            self._inflight = None
            if alive:
                if job.done:
                    self._finish(job)
                else:
                    self.sched.resume(job)
            self._readable()  # sending may have consumed the FD's edge: look for requests now

    async def _housekeeping(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            await asyncio.sleep(1.0)
            self.stats.expire(time.monotonic())

    # --- statistics -----------------------------------------------------------------------------------------
    def stats_dict(self) -> dict[str, Any]:
        """Everything ``itech-arm mdport stats`` shows."""
        c = self.cfg
        return {
            **self.stats.as_dict(),
            "serial": c.serial,
            "baud": c.baud,
            "bind": c.bind,
            "maintenance": c.maintenance,
            "write_policy": "off (maintenance mode)"
            if c.maintenance
            else "guarded registers, broadcasts and the emulator's control device refused",
            "port_up": self.line.up,
            "port_state": self.port_state,
            "port_losses": self.port_losses,
            "port_busy": self.port_busy,
            "reconnects": self.reconnects,
            "last_port_error": self.last_port_error,
            "timeout_ms": c.timeout * 1e3,
            "device_timeouts_ms": {str(d): v * 1e3 for d, v in sorted(c.device_timeouts.items())},
            "retries": c.retries,
            "quiet_ms": c.quiet_s * 1e3,
            "worst_transaction_ms": round(c.worst_transaction * 1e3, 3),
            "max_request_ms": c.max_request * 1e3,
            "queued": self.sched.queued,
            "queue_max": self.sched.queue_max,
            "dropped_for_gone": self.dropped_for_gone,
            "line_wait_s": round(self.master.line_wait if self.master else 0.0, 6),
            "peers": {"accepted": self.peers.accepted, "refused": dict(self.peers.refused)},
            "allowed_uids": sorted(self.peers.uids),
            "authentication": "curve" if self.curve else "uid (SO_PEERCRED)" if ipc_path(c.bind) else "in-process",
        }

    # --- life cycle ----------------------------------------------------------------------------------------
    def _bind(self) -> Path | None:
        """Set up the ROUTER (and the ZAP handler) and bind; returns the ipc socket file, if any."""
        ctx = self._ctx = zmq.Context()
        zap = self._zap = ctx.socket(zmq.REP)
        zap.setsockopt(zmq.LINGER, 0)
        zap.bind(ZAP_ENDPOINT)
        s = self._sock = ctx.socket(zmq.ROUTER)
        s.setsockopt(zmq.LINGER, 0)
        s.setsockopt(zmq.RCVHWM, 10000)
        s.setsockopt(zmq.SNDHWM, 10000)
        s.setsockopt(zmq.ROUTER_MANDATORY, 1)
        s.setsockopt(zmq.MAXMSGSIZE, MAX_MESSAGE)
        s.setsockopt(zmq.ZAP_DOMAIN, ZAP_DOMAIN)
        if self.curve is not None:
            s.setsockopt(zmq.CURVE_SERVER, 1)
            s.setsockopt(zmq.CURVE_SECRETKEY, self.curve.secret)
            s.setsockopt(zmq.CURVE_PUBLICKEY, self.curve.public)
        path = ipc_path(self.cfg.bind)
        shared = bool(self.cfg.allow_uids)
        try:
            if path is not None:
                private_directory(path.parent, shared=shared)
                _claim_ipc(path, ctx)
            old = os.umask(0o111 if shared else 0o177)
            try:
                s.bind(self.cfg.bind)
            finally:
                os.umask(old)
            if path is not None:
                os.chmod(path, 0o666 if shared else 0o600)
        except zmq.ZMQError as exc:
            self._close_sockets()
            raise OSError(f"cannot bind {self.cfg.bind}: {exc}") from None
        except BaseException:
            self._close_sockets()
            raise
        return path

    def _close_sockets(self) -> None:
        for sock in (self._sock, self._zap):
            if sock is not None:
                sock.close()
        if self._ctx is not None:
            self._ctx.term()
        self._sock = self._zap = None
        self._ctx = None

    async def run(self, stop: asyncio.Event, ready: Callable[[], None] | None = None) -> None:
        """Open the port, bind, serve until ``stop``; then answer what is queued with "shutting down"."""
        loop = asyncio.get_running_loop()
        self.master = RtuMaster(self.line, broadcast_delay=self.cfg.broadcast_delay)
        if not self._open_port(loop):
            if not self.cfg.wait_for_port:
                if self.port_state == "busy":
                    raise PortBusyError(self.last_port_error)
                raise OSError(f"{self.last_port_error} (mdport can wait for it)")
            log.warning(
                "serial port %s not usable yet (%s); retrying every %g s",
                self.cfg.serial,
                self.last_port_error,
                self.cfg.reconnect_interval,
            )
        try:
            path = self._bind()
        except BaseException:
            self.line.close()
            raise
        assert self._sock is not None and self._zap is not None
        fds = [int(self._sock.getsockopt(zmq.FD)), int(self._zap.getsockopt(zmq.FD))]
        for fd in fds:
            loop.add_reader(fd, self._readable)
        loop.call_soon(self._readable)
        tasks = [
            asyncio.ensure_future(self._work(stop)),
            asyncio.ensure_future(self._watch_port(stop)),
            asyncio.ensure_future(self._housekeeping(stop)),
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
            for fd in fds:
                loop.remove_reader(fd)
            for t in tasks:
                t.cancel()
            for t in tasks:
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await t
            pending = self.sched.drain()
            if self._inflight is not None and self._inflight not in pending:
                pending.insert(0, self._inflight)
            for job in pending:
                n = len(job.req.transactions)
                results = job.results + [Result(Status.SHUTTING_DOWN)] * (n - len(job.results))
                with contextlib.suppress(Exception):
                    self._reply(
                        job, encode_reply(OP_TRANSACT, Status.SHUTTING_DOWN, job.req.req_id, results, "mdport stopped")
                    )
            self._close_sockets()
            self.line.close()
            if path is not None:
                with contextlib.suppress(OSError):
                    path.unlink()


def _claim_ipc(path: Path, ctx: zmq.Context[zmq.Socket[bytes]]) -> None:
    """Refuse a foreign or live socket file; remove a stale one of ours left by a crash."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if not stat.S_ISSOCK(st.st_mode):
        raise PermissionError(f"{path} exists and is not a socket: refusing to replace it")
    if st.st_uid != os.geteuid():
        raise PermissionError(f"{path} belongs to uid {st.st_uid}: refusing to take over someone else's socket")
    probe = ctx.socket(zmq.DEALER)
    probe.setsockopt(zmq.LINGER, 0)
    try:
        probe.connect(f"ipc://{path}")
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
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)

    async def main() -> None:
        md = Mdport(config)
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)

        def ready() -> None:
            if announce is not None:
                mode = "MAINTENANCE MODE (write policy off)" if config.maintenance else "write policy on"
                announce(
                    f"mdport: {config.serial} at {config.baud} baud, serving {config.bind} "
                    f"(timeout {config.timeout * 1e3:g} ms, retries {config.retries}, {mode})"
                )

        await md.run(stop, ready)

    asyncio.run(main())
