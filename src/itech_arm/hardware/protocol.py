"""mdport's wire format on ZeroMQ: compact binary requests and replies (big-endian).

Sockets: mdport binds a ROUTER; each client connects a DEALER (one per thread), so a client may have several
requests in flight and matches replies by ``req_id``. Every message is one ZeroMQ frame.

Request::

    magic 'M' u8 | version u8 | op u8 | flags u8 | req_id u32 | timeout_ms u16 | retries u8 | n u8
    | deadline_ms u16 | sent_us u64 | n x transaction

    transaction: fc u8 | device u8 | address u16 | count u16 | write_address u16 | nvalues u16 | nvalues x u16

``op``: :data:`OP_TRANSACT` (run the n transactions in order, back to back), :data:`OP_STATS` (n = 0; the reply
carries JSON), :data:`OP_PING`. ``flags``: :data:`FLAG_PRIORITY` (the real-time lane), :data:`FLAG_STOP_ON_ERROR`
(skip the rest of a batch after a failed transaction). The daemon sets each device's timeout and retries;
``timeout_ms`` and ``retries`` may only ask for less (0 and 255: the daemon's). ``deadline_ms``: counted from
when the client sent it (``sent_us``, its ``CLOCK_MONOTONIC`` in microseconds, believed from clients on the
same host) or else from its arrival, no transaction of it is started that could not be finished by then (0 =
the daemon's longest); the rest is answered "expired", never sent late: a client that gave up must not see its write
executed afterwards, and a stale real-time reference is better not sent at all. At most :data:`MAX_BATCH`
transactions, :data:`MAX_MESSAGE` bytes.

Per function code: 3 and 4 read ``count`` registers from ``address``; 6 writes one value at ``write_address``;
16 writes the values at ``write_address``; 23 writes the values at ``write_address`` and then reads ``count``
from ``address`` in one transaction. Device 0 is a broadcast (writes only, nobody answers).

Reply::

    magic u8 | version u8 | op u8 | status u8 | req_id u32 | n u8 | n x result | message (UTF-8, the rest)

    result: status u8 | exception_code u8 | count u16 | count x u16

``status`` is one of :class:`Status`; the message explains a failed request (or holds the stats' JSON).

>>> t = Transaction(23, 2, 0x50, 6, 0x40, (15, 0, 100))
>>> decode_request(encode_request(7, [t], timeout_ms=20)).transactions == [t]
True
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

MAGIC = 0x4D
VERSION = 2
OP_TRANSACT, OP_STATS, OP_PING = 1, 2, 3
FLAG_PRIORITY = 0x01
FLAG_STOP_ON_ERROR = 0x02
DEFAULT_RETRIES = 0xFF
MAX_BATCH = 64
READ_FCS = (3, 4)
WRITE_FCS = (6, 16)
FUNCTION_CODES = (3, 4, 6, 16, 23)

_REQ_HEAD = struct.Struct(">BBBBIHBBHQ")
_TXN_HEAD = struct.Struct(">BBHHHH")
MAX_MESSAGE = _REQ_HEAD.size + MAX_BATCH * (_TXN_HEAD.size + 2 * 123)  # the largest valid request (bytes)
_REP_HEAD = struct.Struct(">BBBBIB")
_RES_HEAD = struct.Struct(">BBH")


class Status(enum.IntEnum):
    """Outcome of a request or of one transaction."""

    OK = 0
    TIMEOUT = 1  # no reply from the device in time
    BAD_FRAME = 2  # bytes came back but no valid frame (CRC error, garbled)
    MODBUS_EXCEPTION = 3  # the device answered with an exception code
    BAD_REQUEST = 4  # malformed or invalid request (nothing was sent)
    PORT_DOWN = 5  # the serial port is not open (adapter unplugged); nothing was sent
    BUSY = 6  # the client's queue is full
    EXPIRED = 7  # its deadline passed before it could be sent; not sent
    SKIPPED = 8  # not sent: an earlier transaction of a stop-on-error batch failed
    INTERNAL = 9
    SHUTTING_DOWN = 10
    FORBIDDEN = 11  # refused by mdport's write policy (guarded register, broadcast, emulator control device)
    UNREACHABLE = 12  # (client side only) no reply from mdport at all


@dataclass(frozen=True)
class Transaction:
    """One Modbus transaction: function code, device id, read address and count, write address and values."""

    fc: int
    device: int
    address: int = 0
    count: int = 0
    write_address: int = 0
    values: tuple[int, ...] = ()

    def validate(self) -> str | None:
        """The reason this transaction cannot go on the bus, or None."""
        if self.fc not in FUNCTION_CODES:
            return f"function code {self.fc} not supported (use 3, 4, 6, 16 or 23)"
        if not 0 <= self.device <= 247:
            return f"device id {self.device} outside 0..247"
        if self.device == 0 and self.fc not in WRITE_FCS:
            return "device 0 is the broadcast address: writes only (function 6 or 16)"
        if self.fc in READ_FCS + (23,):
            if not 1 <= self.count <= 125:
                return f"read count {self.count} outside 1..125"
            if self.address + self.count > 0x10000:
                return f"read of {self.count} registers from {self.address} runs past address 65535"
        if self.fc == 6 and len(self.values) != 1:
            return "function 6 writes exactly one value"
        if self.fc in (16, 23):
            top = 123 if self.fc == 16 else 121
            if not 1 <= len(self.values) <= top:
                return f"write of {len(self.values)} values outside 1..{top}"
        if self.fc in WRITE_FCS + (23,) and self.write_address + len(self.values) > 0x10000:
            return f"write of {len(self.values)} registers at {self.write_address} runs past address 65535"
        if any(not 0 <= v <= 0xFFFF for v in self.values):
            return "register values must be 0..65535"
        return None


@dataclass(frozen=True)
class Request:
    """A decoded request."""

    op: int
    req_id: int
    flags: int = 0
    timeout_ms: int = 0
    retries: int = DEFAULT_RETRIES
    deadline_ms: int = 0
    transactions: list[Transaction] = field(default_factory=list)
    sent_us: int = 0

    @property
    def priority(self) -> bool:
        return bool(self.flags & FLAG_PRIORITY)


@dataclass(frozen=True)
class Result:
    """The outcome of one transaction: status, Modbus exception code, registers read."""

    status: Status
    exception_code: int = 0
    values: tuple[int, ...] = ()


@dataclass(frozen=True)
class Reply:
    """A decoded reply."""

    op: int
    status: Status
    req_id: int
    results: list[Result]
    message: str = ""


class ProtocolError(ValueError):
    """A message that does not follow this format."""


def encode_request(
    req_id: int,
    transactions: Sequence[Transaction],
    *,
    op: int = OP_TRANSACT,
    flags: int = 0,
    timeout_ms: int = 0,
    retries: int = DEFAULT_RETRIES,
    deadline_ms: int = 0,
    sent_us: int = 0,
) -> bytes:
    """Encode a request (the client side). Raises ProtocolError for values the format cannot carry."""
    if len(transactions) > MAX_BATCH:
        raise ProtocolError(f"at most {MAX_BATCH} transactions per request, got {len(transactions)}")
    try:
        parts = [
            _REQ_HEAD.pack(
                MAGIC, VERSION, op, flags, req_id, timeout_ms, retries, len(transactions), deadline_ms, sent_us
            )
        ]
        for t in transactions:
            parts.append(_TXN_HEAD.pack(t.fc, t.device, t.address, t.count, t.write_address, len(t.values)))
            if t.values:
                parts.append(struct.pack(f">{len(t.values)}H", *t.values))
    except struct.error as exc:
        raise ProtocolError(f"cannot encode request: {exc}") from None
    return b"".join(parts)


def decode_request(data: bytes) -> Request:
    """Decode a request (the daemon side). Raises ProtocolError naming what is wrong."""
    if len(data) < _REQ_HEAD.size:
        raise ProtocolError(f"request too short ({len(data)} bytes, the header alone is {_REQ_HEAD.size})")
    if len(data) > MAX_MESSAGE:
        raise ProtocolError(f"request of {len(data)} bytes, the largest valid one is {MAX_MESSAGE}")
    magic, version, op, flags, req_id, timeout_ms, retries, n, deadline, sent = _REQ_HEAD.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError(f"not an mdport request (magic byte {magic:#04x})")
    if version != VERSION:
        raise ProtocolError(f"protocol version {version} not supported (this mdport speaks {VERSION})")
    if op not in (OP_TRANSACT, OP_STATS, OP_PING):
        raise ProtocolError(f"unknown operation {op}")
    if n > MAX_BATCH:
        raise ProtocolError(f"{n} transactions in one request, at most {MAX_BATCH}")
    off = _REQ_HEAD.size
    txns: list[Transaction] = []
    for k in range(n):
        if len(data) < off + _TXN_HEAD.size:
            raise ProtocolError(f"request truncated in transaction {k + 1} of {n}")
        fc, dev, addr, count, waddr, nv = _TXN_HEAD.unpack_from(data, off)
        off += _TXN_HEAD.size
        if len(data) < off + 2 * nv:
            raise ProtocolError(f"request truncated in the values of transaction {k + 1} of {n}")
        values = struct.unpack_from(f">{nv}H", data, off) if nv else ()
        off += 2 * nv
        txns.append(Transaction(fc, dev, addr, count, waddr, tuple(values)))
    if off != len(data):
        raise ProtocolError(f"{len(data) - off} stray bytes after the last transaction")
    if op == OP_TRANSACT and not txns:
        raise ProtocolError("a transact request needs at least one transaction")
    return Request(op, req_id, flags, timeout_ms, retries, deadline, txns, sent)


def peek_req_id(data: bytes) -> int:
    """The request id of a message too broken to decode (0 if even that is missing)."""
    return int(struct.unpack_from(">I", data, 4)[0]) if len(data) >= 8 else 0


def encode_reply(op: int, status: Status, req_id: int, results: Sequence[Result], message: str = "") -> bytes:
    """Encode a reply (the daemon side)."""
    parts = [_REP_HEAD.pack(MAGIC, VERSION, op, int(status), req_id & 0xFFFFFFFF, len(results))]
    for r in results:
        parts.append(_RES_HEAD.pack(int(r.status), r.exception_code, len(r.values)))
        if r.values:
            parts.append(struct.pack(f">{len(r.values)}H", *r.values))
    parts.append(message.encode("utf-8"))
    return b"".join(parts)


def decode_reply(data: bytes) -> Reply:
    """Decode a reply (the client side). Raises ProtocolError."""
    if len(data) < _REP_HEAD.size:
        raise ProtocolError(f"reply too short ({len(data)} bytes)")
    magic, version, op, status, req_id, n = _REP_HEAD.unpack_from(data)
    if magic != MAGIC or version != VERSION:
        raise ProtocolError("not an mdport reply (bad magic or version)")
    off = _REP_HEAD.size
    results: list[Result] = []
    for _ in range(n):
        if len(data) < off + _RES_HEAD.size:
            raise ProtocolError("reply truncated")
        st, exc, count = _RES_HEAD.unpack_from(data, off)
        off += _RES_HEAD.size
        if len(data) < off + 2 * count:
            raise ProtocolError("reply truncated")
        values = struct.unpack_from(f">{count}H", data, off) if count else ()
        off += 2 * count
        try:
            results.append(Result(Status(st), exc, tuple(values)))
        except ValueError:
            raise ProtocolError(f"unknown status {st} in reply") from None
    try:
        overall = Status(status)
    except ValueError:
        raise ProtocolError(f"unknown status {status} in reply") from None
    return Reply(op, overall, req_id, results, data[off:].decode("utf-8", errors="replace"))
