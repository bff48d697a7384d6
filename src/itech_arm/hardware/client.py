"""``MdportClient`` (blocking) and ``AsyncMdportClient`` (asyncio): talk to the drives through mdport.

::

    from itech_arm.hardware import MdportClient, MdportTimeoutError

    with MdportClient("ipc:///run/user/1000/itech-arm-mdport") as c:
        c.read_registers(2, 0x50, 6)              # -> [statusword, position (2 words), velocity (2), current]
        c.write_registers(2, 0x40, [0x06])        # controlword: shutdown
        c.read_write_registers(2, 0x50, 6, 0x40, [0x0F, 0, 0])   # FC23: write, then read, one transaction

Each client owns one ZeroMQ DEALER socket: use one client per thread (the supported way to use mdport
concurrently), or one :class:`AsyncMdportClient` per event loop, whose calls may overlap. Failures raise
subclasses of :class:`~itech_arm.hardware.errors.MdportError` whose message names the device and the
transaction. ``timeout`` (s) is the time one try on the bus may take and ``retries`` the further tries; both
default to the daemon's settings. ``reply_timeout`` (s) bounds the wait for mdport itself: past it the call
raises :class:`~itech_arm.hardware.errors.MdportUnavailableError` (is the daemon running?).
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

from itech_arm.hardware.endpoint import default_endpoint
from itech_arm.hardware.errors import MdportError, MdportUnavailableError, error_for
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
    def __init__(self, endpoint: str | None, timeout: float | None, retries: int | None, reply_timeout: float) -> None:
        self.endpoint = endpoint or default_endpoint()
        if timeout is not None and not 0 < timeout <= 65.0:
            raise ValueError(f"timeout must be in (0, 65] s, got {timeout}")
        if retries is not None and not 0 <= retries < DEFAULT_RETRIES:
            raise ValueError(f"retries must be 0..254, got {retries}")
        if not reply_timeout > 0:
            raise ValueError(f"reply_timeout must be positive, got {reply_timeout}")
        self.timeout_ms = 0 if timeout is None else max(1, round(timeout * 1000))
        self.retries = DEFAULT_RETRIES if retries is None else retries
        self.reply_timeout = reply_timeout
        self._next = random.randrange(1 << 31)

    def _request(
        self,
        op: int,
        txns: Sequence[Transaction],
        priority: bool,
        stop_on_error: bool,
        max_wait: float | None,
    ) -> tuple[int, bytes]:
        self._next = (self._next + 1) & 0xFFFFFFFF
        flags = (FLAG_PRIORITY if priority else 0) | (FLAG_STOP_ON_ERROR if stop_on_error else 0)
        wait_ms = 0 if max_wait is None else max(1, min(65535, round(max_wait * 1000)))
        try:
            data = encode_request(
                self._next,
                txns,
                op=op,
                flags=flags,
                timeout_ms=self.timeout_ms,
                retries=self.retries,
                max_wait_ms=wait_ms,
            )
        except ProtocolError as exc:
            raise error_for(Status.BAD_REQUEST, None, detail=str(exc)) from None
        return self._next, data

    def _no_reply(self, wait: float) -> MdportUnavailableError:
        return MdportUnavailableError(
            f"no reply from mdport at {self.endpoint} within {wait:g} s (is `itech-arm mdport` running there?)"
        )

    @staticmethod
    def _overall(reply: Reply, txns: Sequence[Transaction]) -> list[Result]:
        if reply.status not in (Status.OK,) and not reply.results:
            raise error_for(reply.status, None, detail=reply.message)
        if len(reply.results) != len(txns) and reply.op == OP_TRANSACT:
            raise MdportError(f"mdport answered {len(reply.results)} results for {len(txns)} transactions")
        return reply.results


class MdportClient(_Base):
    """Blocking client (one per thread). See the module docstring."""

    def __init__(
        self,
        endpoint: str | None = None,
        *,
        timeout: float | None = None,
        retries: int | None = None,
        reply_timeout: float = 5.0,
    ) -> None:
        super().__init__(endpoint, timeout, retries, reply_timeout)
        self._sock: zmq.Socket[bytes] = zmq.Context.instance().socket(zmq.DEALER)
        self._sock.setsockopt(zmq.LINGER, 0)
        try:
            self._sock.connect(self.endpoint)
        except zmq.ZMQError as exc:
            self._sock.close()
            raise ValueError(f"cannot connect to {self.endpoint!r}: {exc}") from None

    # --- the general call --------------------------------------------------------------------------------
    def transact(
        self,
        transactions: Sequence[Transaction],
        *,
        priority: bool = False,
        stop_on_error: bool = False,
        max_wait: float | None = None,
        reply_timeout: float | None = None,
    ) -> list[Result]:
        """Run ``transactions`` back to back on the bus; one :class:`Result` each (errors are not raised here:
        see :func:`check`). ``priority`` puts the request in the real-time lane; ``max_wait`` (s) drops it
        unsent if it queued longer."""
        reply = self._call(OP_TRANSACT, transactions, priority, stop_on_error, max_wait, reply_timeout)
        return self._overall(reply, transactions)

    def _call(
        self,
        op: int,
        txns: Sequence[Transaction],
        priority: bool = False,
        stop_on_error: bool = False,
        max_wait: float | None = None,
        reply_timeout: float | None = None,
    ) -> Reply:
        req_id, data = self._request(op, txns, priority, stop_on_error, max_wait)
        wait = self.reply_timeout if reply_timeout is None else reply_timeout
        deadline = time.monotonic() + wait
        self._sock.send(data)
        while True:
            left = deadline - time.monotonic()
            if left <= 0 or not self._sock.poll(max(1, int(left * 1000))):
                raise self._no_reply(wait)
            try:
                reply = decode_reply(self._sock.recv())
            except ProtocolError as exc:
                raise MdportError(f"garbled reply from mdport at {self.endpoint}: {exc}") from None
            if reply.req_id == req_id:
                return reply
            # a reply to an earlier request this client gave up on: drop it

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

    def stats(self) -> dict[str, Any]:
        """mdport's statistics (see ``itech-arm mdport stats``)."""
        reply = self._call(OP_STATS, [])
        if reply.status != Status.OK:
            raise error_for(reply.status, None, detail=reply.message)
        result: dict[str, Any] = json.loads(reply.message)
        return result

    def ping(self) -> float:
        """Round trip to mdport and back (s), without touching the bus."""
        t0 = time.perf_counter()
        self._call(OP_PING, [])
        return time.perf_counter() - t0

    def close(self) -> None:
        self._sock.close()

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
    ) -> None:
        super().__init__(endpoint, timeout, retries, reply_timeout)
        self._sock: zmq.asyncio.Socket = zmq.asyncio.Context.instance().socket(zmq.DEALER)
        self._sock.setsockopt(zmq.LINGER, 0)
        try:
            self._sock.connect(self.endpoint)
        except zmq.ZMQError as exc:
            self._sock.close()
            raise ValueError(f"cannot connect to {self.endpoint!r}: {exc}") from None
        self._pending: dict[int, asyncio.Future[Reply]] = {}
        self._reader: asyncio.Task[None] | None = None

    async def _read_loop(self) -> None:
        while True:
            data = await self._sock.recv()
            try:
                reply = decode_reply(data)
            except ProtocolError:
                continue
            fut = self._pending.pop(reply.req_id, None)
            if fut is not None and not fut.done():
                fut.set_result(reply)

    async def _call(
        self,
        op: int,
        txns: Sequence[Transaction],
        priority: bool = False,
        stop_on_error: bool = False,
        max_wait: float | None = None,
        reply_timeout: float | None = None,
    ) -> Reply:
        if self._reader is None or self._reader.done():
            self._reader = asyncio.ensure_future(self._read_loop())
        req_id, data = self._request(op, txns, priority, stop_on_error, max_wait)
        fut: asyncio.Future[Reply] = asyncio.get_running_loop().create_future()
        self._pending[req_id] = fut
        wait = self.reply_timeout if reply_timeout is None else reply_timeout
        try:
            await self._sock.send(data)
            return await asyncio.wait_for(fut, wait)
        except TimeoutError:
            raise self._no_reply(wait) from None
        finally:
            self._pending.pop(req_id, None)

    async def transact(
        self,
        transactions: Sequence[Transaction],
        *,
        priority: bool = False,
        stop_on_error: bool = False,
        max_wait: float | None = None,
        reply_timeout: float | None = None,
    ) -> list[Result]:
        """See :meth:`MdportClient.transact`."""
        reply = await self._call(OP_TRANSACT, transactions, priority, stop_on_error, max_wait, reply_timeout)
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
        if self._reader is not None:
            self._reader.cancel()
        for fut in self._pending.values():
            if not fut.done():
                fut.cancel()
        self._sock.close()

    async def __aenter__(self) -> AsyncMdportClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()
