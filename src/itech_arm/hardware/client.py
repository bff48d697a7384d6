"""``MdportClient`` (blocking) and ``AsyncMdportClient`` (asyncio): talk to the drives through mdport.

::

    from itech_arm.hardware import MdportClient, MdportTimeoutError

    with MdportClient("ipc:///run/user/1000/itech-arm-mdport/mdport") as c:
        c.read_registers(2, 0x50, 6)              # -> [statusword, position (2 words), velocity (2), current]
        c.write_registers(2, 0x40, [0x06])        # controlword: shutdown
        c.read_write_registers(2, 0x50, 6, 0x40, [0x0F, 0, 0])   # FC23: write, then read, one transaction

Each client owns one ZeroMQ DEALER socket: use one client per thread (the supported way to use mdport
concurrently), or one :class:`AsyncMdportClient` per event loop, whose calls may overlap. Failures raise
subclasses of :class:`~itech_arm.hardware.errors.MdportError` whose message names the device and the
transaction.

Trust: before the first request the client checks who serves the endpoint (:func:`~itech_arm.hardware.access.
check_daemon`: on ipc the socket's directory, file and listening process must belong to this user or an allowed
uid; tcp needs CURVE keys, ``curve`` or ``$ITECH_ARM_MDPORT_CURVE``). No request is sent to an mdport it does
not trust.

Time: mdport sets the bus timeouts and retries; ``timeout`` (s) and ``retries`` can only ask for less. Every
request carries a deadline, ``reply_timeout`` (s) unless a call gives its own: mdport starts no transaction it
could not finish by then, and the client waits that long (plus a little for the trip back), so a call that
failed on the client's side was not executed later on mdport's. A connection that drops while a call waits
(mdport killed) fails the call at once: :class:`~itech_arm.hardware.errors.MdportUnavailableError`, "mdport
unreachable".
"""

from __future__ import annotations

import asyncio
import json
import random
import time
from collections.abc import Sequence
from typing import Any

import zmq
import zmq.asyncio
from zmq.utils.monitor import parse_monitor_message

from itech_arm.hardware.access import CurveKeys, check_daemon
from itech_arm.hardware.endpoint import default_endpoint, is_tcp
from itech_arm.hardware.errors import MdportError, MdportPermissionError, MdportUnavailableError, error_for
from itech_arm.hardware.protocol import (
    DEFAULT_RETRIES,
    FLAG_PRIORITY,
    FLAG_STOP_ON_ERROR,
    OP_PING,
    OP_STATS,
    OP_TRANSACT,
    ProtocolError,
    Reply,
    Result,
    Status,
    Transaction,
    decode_reply,
    encode_request,
)

GRACE = 0.02  # s the client waits beyond a request's deadline for the reply's trip back
_EVENTS = zmq.EVENT_DISCONNECTED | zmq.EVENT_HANDSHAKE_SUCCEEDED | zmq.EVENT_HANDSHAKE_FAILED_AUTH
_EVENTS |= zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL


def read(device: int, address: int, count: int, *, input_registers: bool = False) -> Transaction:
    """A read of ``count`` holding (FC3) or input (FC4) registers."""
    return Transaction(4 if input_registers else 3, device, address, count)


def write(device: int, address: int, values: Sequence[int]) -> Transaction:
    """A write of one (FC6) or more (FC16) registers."""
    vals = tuple(int(v) for v in values)
    return Transaction(6 if len(vals) == 1 else 16, device, write_address=address, values=vals)


def read_write(
    device: int, read_address: int, read_count: int, write_address: int, values: Sequence[int]
) -> Transaction:
    """One FC23 transaction: write ``values`` at ``write_address``, then read ``read_count`` from
    ``read_address``."""
    return Transaction(23, device, read_address, read_count, write_address, tuple(int(v) for v in values))


def check(results: Sequence[Result], transactions: Sequence[Transaction]) -> list[list[int]]:
    """The registers read by each transaction; raises the error of the first failed one."""
    for r, t in zip(results, transactions, strict=True):
        if r.status != Status.OK:
            raise error_for(r.status, t, exception_code=r.exception_code)
    return [list(r.values) for r in results]


class _Base:
    """What both clients share: arguments, the socket, the trust check, request encoding, connection events."""

    def __init__(
        self,
        ctx: zmq.Context[Any],
        endpoint: str | None,
        timeout: float | None,
        retries: int | None,
        reply_timeout: float,
        curve: CurveKeys | None,
        trusted_uids: Sequence[int],
    ) -> None:
        self.endpoint = endpoint or default_endpoint()
        if timeout is not None and not 0 < timeout <= 65.0:
            raise ValueError(f"timeout must be in (0, 65] s, got {timeout}")
        if retries is not None and not 0 <= retries < DEFAULT_RETRIES:
            raise ValueError(f"retries must be 0..254, got {retries}")
        if not 0 < reply_timeout <= 65.0:
            raise ValueError(f"reply_timeout must be in (0, 65] s, got {reply_timeout}")
        self.timeout_ms = 0 if timeout is None else max(1, round(timeout * 1000))
        self.retries = DEFAULT_RETRIES if retries is None else retries
        self.reply_timeout = reply_timeout
        self.trusted_uids = tuple(trusted_uids)
        self._next = random.randrange(1 << 31)
        self._curve = curve if curve is not None else CurveKeys.from_env() if is_tcp(self.endpoint) else None
        if is_tcp(self.endpoint) and self._curve is None:
            raise MdportPermissionError(
                f"refusing to talk to {self.endpoint} without CURVE keys: a tcp endpoint could be anyone's "
                "(give this client's secret key and the server's public key)"
            )
        self._sock = ctx.socket(zmq.DEALER)
        self._sock.setsockopt(zmq.LINGER, 0)
        if self._curve is not None:
            if self._curve.server_public is None:
                raise ValueError("CURVE keys for a client need the server's public key")
            self._sock.setsockopt(zmq.CURVE_SERVERKEY, self._curve.server_public)
            self._sock.setsockopt(zmq.CURVE_PUBLICKEY, self._curve.public)
            self._sock.setsockopt(zmq.CURVE_SECRETKEY, self._curve.secret)
        self._monitor = self._sock.get_monitor_socket(_EVENTS)
        self._connected = False  # the socket is connected (the trust check passed)
        self._up = False  # a handshake with mdport succeeded and the connection has not dropped since
        self._refused = ""  # why mdport refused the handshake, if it did
        self._lost = False  # the connection dropped after it had been up

    def _connect(self) -> None:
        """Check who serves the endpoint, then connect (once)."""
        if self._connected:
            return
        try:
            check_daemon(self.endpoint, self.trusted_uids)
        except PermissionError as exc:
            raise MdportPermissionError(str(exc)) from None
        except OSError as exc:  # nothing listens there
            raise MdportUnavailableError(f"mdport unreachable: {exc} (is `itech-arm mdport` running?)") from None
        try:
            self._sock.connect(self.endpoint)
        except zmq.ZMQError as exc:
            raise ValueError(f"cannot connect to {self.endpoint!r}: {exc}") from None
        self._connected = True

    def _event(self, frames: list[bytes]) -> None:
        ev = parse_monitor_message(frames)
        e = int(ev["event"])
        if e == zmq.EVENT_HANDSHAKE_SUCCEEDED:
            self._up, self._lost, self._refused = True, False, ""
        elif e == zmq.EVENT_DISCONNECTED:
            if self._up:
                self._lost = True
            self._up = False
        elif e == zmq.EVENT_HANDSHAKE_FAILED_AUTH:
            self._refused = f"mdport refused this connection (status {ev['value']}: this user is not allowed)"
        else:
            self._refused = "the ZeroMQ handshake with mdport failed (wrong keys or not an mdport?)"

    def _request(
        self,
        op: int,
        txns: Sequence[Transaction],
        priority: bool,
        stop_on_error: bool,
        deadline: float,
        timeout: float | None = None,
    ) -> tuple[int, bytes]:
        self._next = (self._next + 1) & 0xFFFFFFFF
        timeout_ms = self.timeout_ms if timeout is None else max(1, min(65535, round(timeout * 1000)))
        flags = (FLAG_PRIORITY if priority else 0) | (FLAG_STOP_ON_ERROR if stop_on_error else 0)
        try:
            data = encode_request(
                self._next,
                txns,
                op=op,
                flags=flags,
                timeout_ms=timeout_ms,
                retries=self.retries,
                deadline_ms=max(1, min(65535, round(deadline * 1000))),
                sent_us=time.monotonic_ns() // 1000,
            )
        except ProtocolError as exc:
            raise error_for(Status.BAD_REQUEST, None, detail=str(exc)) from None
        return self._next, data

    def _unreachable(self, wait: float | None = None) -> MdportError:
        if self._refused:
            return MdportPermissionError(f"mdport at {self.endpoint}: {self._refused}")
        if self._lost:
            return MdportUnavailableError(f"mdport unreachable at {self.endpoint}: the connection was lost")
        return MdportUnavailableError(
            f"mdport unreachable at {self.endpoint}: no reply within {wait:g} s (is it running, or hung?)"
        )

    @staticmethod
    def _overall(reply: Reply, txns: Sequence[Transaction]) -> list[Result]:
        if reply.status not in (Status.OK,) and not reply.results:
            raise error_for(reply.status, None, detail=reply.message)
        if len(reply.results) != len(txns) and reply.op == OP_TRANSACT:
            raise MdportError(f"mdport answered {len(reply.results)} results for {len(txns)} transactions")
        return reply.results

    def _close_sockets(self) -> None:
        self._sock.disable_monitor()
        self._monitor.close()
        self._sock.close()


class MdportClient(_Base):
    """Blocking client (one per thread). See the module docstring.

    Args:
        endpoint: mdport's endpoint (default: ``$ITECH_ARM_MDPORT`` or the per-user ipc socket).
        timeout, retries: ask mdport for a shorter bus timeout (s) or fewer retries than its own.
        reply_timeout: the deadline of each request (s), and so how long a call waits.
        curve: CURVE keys for a tcp endpoint (default: ``$ITECH_ARM_MDPORT_CURVE``).
        trusted_uids: uids besides this user's whose mdport is trusted.
    """

    def __init__(
        self,
        endpoint: str | None = None,
        *,
        timeout: float | None = None,
        retries: int | None = None,
        reply_timeout: float = 5.0,
        curve: CurveKeys | None = None,
        trusted_uids: Sequence[int] = (),
    ) -> None:
        super().__init__(zmq.Context.instance(), endpoint, timeout, retries, reply_timeout, curve, trusted_uids)
        self._poller = zmq.Poller()
        self._poller.register(self._sock, zmq.POLLIN)
        self._poller.register(self._monitor, zmq.POLLIN)

    def connect(self) -> MdportClient:
        """Check mdport and connect now (else the first call does)."""
        self._connect()
        return self

    # --- the general call --------------------------------------------------------------------------------
    def transact(
        self,
        transactions: Sequence[Transaction],
        *,
        priority: bool = False,
        stop_on_error: bool = False,
        reply_timeout: float | None = None,
        timeout: float | None = None,
    ) -> list[Result]:
        """Run ``transactions`` back to back on the bus; one :class:`Result` each (errors are not raised here:
        see :func:`check`). ``priority`` puts the request in the real-time lane; ``reply_timeout`` (s) is its
        deadline (default: the client's); ``timeout`` asks for a shorter bus timeout than the client's."""
        reply = self._call(OP_TRANSACT, transactions, priority, stop_on_error, reply_timeout, timeout)
        return self._overall(reply, transactions)

    def _drain_events(self) -> None:
        while self._monitor.poll(0):
            self._event(self._monitor.recv_multipart())

    def _call(
        self,
        op: int,
        txns: Sequence[Transaction],
        priority: bool = False,
        stop_on_error: bool = False,
        reply_timeout: float | None = None,
        timeout: float | None = None,
    ) -> Reply:
        self._connect()
        wait = self.reply_timeout if reply_timeout is None else reply_timeout
        req_id, data = self._request(op, txns, priority, stop_on_error, wait, timeout)
        self._drain_events()
        if self._lost or self._refused:
            raise self._unreachable()
        end = time.monotonic() + wait + GRACE
        while True:  # not a blocking send: with no peer to take it (a handshake refused or not done) it never returns
            try:
                self._sock.send(data, zmq.NOBLOCK)
                break
            except zmq.Again:
                self._drain_events()
                if self._lost or self._refused:
                    raise self._unreachable() from None
                if time.monotonic() >= end:
                    raise self._unreachable(wait) from None
                self._monitor.poll(10)  # (a handshake's outcome, within 10 ms)
        while True:
            left = end - time.monotonic()
            ready = dict(self._poller.poll(max(0, int(left * 1000)) if left > 0 else 0))
            if self._sock in ready:  # replies first: one sent just before the connection closed still counts
                while self._sock.poll(0):
                    msg = self._sock.recv()
                    if not msg:
                        continue  # mdport's liveness probe
                    try:
                        reply = decode_reply(msg)
                    except ProtocolError as exc:
                        raise MdportError(f"garbled reply from mdport at {self.endpoint}: {exc}") from None
                    if reply.req_id == req_id:
                        return reply
                    # a reply to an earlier request this client gave up on: dropped
            if self._monitor in ready:
                self._drain_events()
                if self._lost or self._refused:
                    raise self._unreachable()
            if not ready and left <= 0:
                raise self._unreachable(wait)

    # --- conveniences ------------------------------------------------------------------------------------
    def read_registers(self, device: int, address: int, count: int, *, input_registers: bool = False) -> list[int]:
        """``count`` registers from ``address`` of ``device`` (FC3, or FC4 with ``input_registers``)."""
        t = [read(device, address, count, input_registers=input_registers)]
        return check(self.transact(t), t)[0]

    def write_registers(self, device: int, address: int, values: Sequence[int]) -> None:
        """Write ``values`` from ``address`` (FC16; FC6 for a single value). Device 0 broadcasts."""
        t = [write(device, address, values)]
        check(self.transact(t), t)

    def write_register(self, device: int, address: int, value: int) -> None:
        """Write one register (FC6)."""
        self.write_registers(device, address, [value])

    def read_write_registers(
        self, device: int, read_address: int, read_count: int, write_address: int, values: Sequence[int]
    ) -> list[int]:
        """FC23: write ``values`` at ``write_address`` then read ``read_count`` from ``read_address``."""
        t = [read_write(device, read_address, read_count, write_address, values)]
        return check(self.transact(t), t)[0]

    def stats(self, reply_timeout: float | None = None) -> dict[str, Any]:
        """mdport's statistics (see ``itech-arm mdport stats``)."""
        reply = self._call(OP_STATS, [], reply_timeout=reply_timeout)
        if reply.status != Status.OK:
            raise error_for(reply.status, None, detail=reply.message)
        result: dict[str, Any] = json.loads(reply.message)
        return result

    def ping(self, reply_timeout: float | None = None) -> float:
        """Round trip to mdport and back (s), without touching the bus."""
        t0 = time.perf_counter()
        self._call(OP_PING, [], reply_timeout=reply_timeout)
        return time.perf_counter() - t0

    def close(self) -> None:
        self._close_sockets()

    def __enter__(self) -> MdportClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class AsyncMdportClient(_Base):
    """asyncio client: the same calls as coroutines; several may be in flight at once on one client."""

    def __init__(
        self,
        endpoint: str | None = None,
        *,
        timeout: float | None = None,
        retries: int | None = None,
        reply_timeout: float = 5.0,
        curve: CurveKeys | None = None,
        trusted_uids: Sequence[int] = (),
    ) -> None:
        super().__init__(zmq.asyncio.Context.instance(), endpoint, timeout, retries, reply_timeout, curve, trusted_uids)
        self._pending: dict[int, asyncio.Future[Reply]] = {}
        self._tasks: list[asyncio.Task[None]] = []

    async def _read_loop(self) -> None:
        while True:
            data = await self._sock.recv()
            if not data:
                continue  # mdport's liveness probe
            try:
                reply = decode_reply(data)
            except ProtocolError:
                continue
            fut = self._pending.pop(reply.req_id, None)
            if fut is not None and not fut.done():
                fut.set_result(reply)

    async def _event_loop(self) -> None:
        while True:
            self._event(await self._monitor.recv_multipart())
            if self._lost or self._refused:
                err = self._unreachable()
                for fut in self._pending.values():
                    if not fut.done():
                        fut.set_exception(err)

    async def _call(
        self,
        op: int,
        txns: Sequence[Transaction],
        priority: bool = False,
        stop_on_error: bool = False,
        reply_timeout: float | None = None,
    ) -> Reply:
        self._connect()
        if not self._tasks or any(t.done() for t in self._tasks):
            for t in self._tasks:
                t.cancel()
            self._tasks = [asyncio.ensure_future(self._read_loop()), asyncio.ensure_future(self._event_loop())]
        wait = self.reply_timeout if reply_timeout is None else reply_timeout
        req_id, data = self._request(op, txns, priority, stop_on_error, wait)
        if self._lost or self._refused:
            raise self._unreachable()
        fut: asyncio.Future[Reply] = asyncio.get_running_loop().create_future()
        self._pending[req_id] = fut
        try:
            await self._sock.send(data)
            return await asyncio.wait_for(fut, wait + GRACE)
        except TimeoutError:
            raise self._unreachable(wait) from None
        finally:
            self._pending.pop(req_id, None)

    async def transact(
        self,
        transactions: Sequence[Transaction],
        *,
        priority: bool = False,
        stop_on_error: bool = False,
        reply_timeout: float | None = None,
    ) -> list[Result]:
        """See :meth:`MdportClient.transact`."""
        reply = await self._call(OP_TRANSACT, transactions, priority, stop_on_error, reply_timeout)
        return self._overall(reply, transactions)

    async def read_registers(
        self, device: int, address: int, count: int, *, input_registers: bool = False
    ) -> list[int]:
        t = [read(device, address, count, input_registers=input_registers)]
        return check(await self.transact(t), t)[0]

    async def write_registers(self, device: int, address: int, values: Sequence[int]) -> None:
        t = [write(device, address, values)]
        check(await self.transact(t), t)

    async def write_register(self, device: int, address: int, value: int) -> None:
        await self.write_registers(device, address, [value])

    async def read_write_registers(
        self, device: int, read_address: int, read_count: int, write_address: int, values: Sequence[int]
    ) -> list[int]:
        t = [read_write(device, read_address, read_count, write_address, values)]
        return check(await self.transact(t), t)[0]

    async def stats(self) -> dict[str, Any]:
        reply = await self._call(OP_STATS, [])
        if reply.status != Status.OK:
            raise error_for(reply.status, None, detail=reply.message)
        result: dict[str, Any] = json.loads(reply.message)
        return result

    async def ping(self) -> float:
        t0 = time.perf_counter()
        await self._call(OP_PING, [])
        return time.perf_counter() - t0

    def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for fut in self._pending.values():
            if not fut.done():
                fut.cancel()
        self._close_sockets()

    async def __aenter__(self) -> AsyncMdportClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()
