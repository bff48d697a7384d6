"""Modbus RTU arithmetic: the CRC, frame lengths and how long frames occupy an RS485 line.

The CRC is written out here (not borrowed from pymodbus) so that tests can check pymodbus's framing against an
independent implementation, and so the emulator can corrupt it on purpose.

>>> hex(crc16(bytes.fromhex("010300000001")))
'0xa84'
>>> frame(bytes.fromhex("010300000001")).hex()
'010300000001840a'
"""

from __future__ import annotations

from dataclasses import dataclass

_TABLE: list[int] = []
for _b in range(256):
    _c = _b
    for _ in range(8):
        _c = (_c >> 1) ^ 0xA001 if _c & 1 else _c >> 1
    _TABLE.append(_c)


def crc16(data: bytes) -> int:
    """Modbus CRC-16: initial value 0xFFFF, reflected polynomial 0xA001. Sent low byte first."""
    crc = 0xFFFF
    for b in data:
        crc = (crc >> 8) ^ _TABLE[(crc ^ b) & 0xFF]
    return crc


def frame(body: bytes) -> bytes:
    """``body`` (address, function, data) with its CRC appended, low byte first."""
    c = crc16(body)
    return body + bytes((c & 0xFF, c >> 8))


def check(adu: bytes) -> bool:
    """True if the last two bytes of ``adu`` are the CRC of the rest."""
    return len(adu) >= 4 and frame(adu[:-2]) == adu


# --- frame sizes (bytes on the line, CRC included) --------------------------------------------------------


def request_bytes(fc: int, read_count: int = 0, write_count: int = 0) -> int:
    """Length of a request ADU.

    >>> request_bytes(23, read_count=6, write_count=6)
    25
    """
    if fc in (3, 4):
        return 8
    if fc == 6:
        return 8
    if fc == 16:
        return 9 + 2 * write_count
    if fc == 23:
        return 13 + 2 * write_count
    raise ValueError(f"unsupported function code {fc}")


def response_bytes(fc: int, read_count: int = 0, write_count: int = 0) -> int:
    """Length of a normal response ADU (an exception response is 5 bytes).

    >>> response_bytes(23, read_count=6)
    17
    """
    if fc in (3, 4, 23):
        return 5 + 2 * read_count
    if fc in (6, 16):
        return 8
    raise ValueError(f"unsupported function code {fc}")


def spec_gap(baud: int) -> float:
    """The silent interval t3.5 (s) that ends a frame: 3.5 character times of 11 bits, fixed at 1.75 ms above
    19200 baud (Modbus over serial line, 2.5.1.1).

    >>> round(spec_gap(9600) * 1e3, 3), spec_gap(1_000_000)
    (4.01, 0.00175)
    """
    return 0.00175 if baud > 19200 else 3.5 * 11 / baud


@dataclass(frozen=True)
class LineTiming:
    """How long bytes and gaps take on an RS485 line.

    ``bits_per_char``: 11 (start, 8 data, parity or a second stop bit, stop) as the RTU spec counts them.
    ``gap_chars``: the silent interval before every frame in character times (3.5 is the spec's t3.5), or
    ``gap_s`` to fix it in seconds (the spec fixes 1.75 ms above 19200 baud). ``turnaround_s``: the drive's own
    time between the end of a request and the start of its reply beyond the gap (firmware latency).
    """

    baud: int
    bits_per_char: int = 11
    gap_chars: float = 3.5
    gap_s: float | None = None
    turnaround_s: float = 0.0

    @property
    def char_s(self) -> float:
        return self.bits_per_char / self.baud

    @property
    def gap(self) -> float:
        return self.gap_s if self.gap_s is not None else self.gap_chars * self.char_s

    def transaction_s(self, request: int, response: int) -> float:
        """One request and its reply: both frames' bytes, a gap before each, and the drive's turnaround."""
        return (request + response) * self.char_s + 2 * self.gap + self.turnaround_s

    def describe(self) -> str:
        g = f"{self.gap * 1e6:.1f} us" + (f" ({self.gap_chars:g} chars)" if self.gap_s is None else " (fixed)")
        return f"{self.baud} baud, {self.bits_per_char} bits/char, gap {g}, turnaround {self.turnaround_s * 1e6:g} us"


def cycle_bus_time(timing: LineTiming, drives: int, write_count: int, read_count: int) -> float:
    """Bus time (s) of one control cycle: one FC23 per drive writing ``write_count`` and reading ``read_count``
    registers.

    >>> round(cycle_bus_time(LineTiming(1_000_000), 6, 6, 6) * 1e6, 1)
    3234.0
    """
    req = request_bytes(23, read_count, write_count)
    resp = response_bytes(23, read_count, write_count)
    return drives * timing.transaction_s(req, resp)


def request_length(data: bytes) -> int:
    """Length of the RTU request at the start of ``data``, from its function code: 0 if more bytes are needed
    to tell, -1 if the function code does not tell (then only the silent gap ends the frame).

    >>> [request_length(bytes.fromhex(h)) for h in ("0103005000068000", "011000", "012b00")]
    [8, 0, -1]
    """
    if len(data) < 2:
        return 0
    fc = data[1]
    if fc in (1, 2, 3, 4, 5, 6):
        return 8
    if fc in (15, 16):
        return 9 + data[6] if len(data) > 6 else 0
    if fc == 23:
        return 13 + data[10] if len(data) > 10 else 0
    return -1


class FrameSplitter:
    """Cuts the bytes a slave receives into RTU frames, as the serial-line spec defines them: a silence of at
    least ``gap`` seconds (t3.5) ends a frame. Within one burst of bytes (a pty delivers what the master wrote
    at once, several frames may share a read), a frame whose function code gives its length and whose CRC
    checks is cut off at once; anything else waits for the gap and is then judged whole.

    :meth:`feed` returns the frames completed, each with the time its first bytes arrived; :meth:`at_gap` (call
    it once ``gap`` has passed with nothing new) the rest of the burst as one frame, or None. Noise or a
    truncated frame is thereby dropped at the next silence, and the next request is read cleanly
    (resynchronisation).

    >>> fs = FrameSplitter(0.00175)
    >>> fs.feed(bytes.fromhex("010300"), 0.0)                 # a truncated request ...
    []
    >>> [(f.hex(), t) for f, t in fs.feed(frame(bytes.fromhex("010300000001")), 0.010)]  # silence, a good one
    [('010300000001840a', 0.01)]
    >>> fs.dropped
    1
    """

    def __init__(self, gap: float) -> None:
        self.gap = gap
        self.buf = bytearray()
        self.t_last = 0.0  # time the last bytes arrived
        self.t_first = 0.0  # time the first bytes of the pending frame arrived
        self.dropped = 0  # bursts thrown away: bad CRC, noise, truncated frames
        self._stuck = False  # the pending bytes cannot be cut by length: wait for the gap

    def feed(self, data: bytes, now: float) -> list[tuple[bytes, float]]:
        out: list[tuple[bytes, float]] = []
        if self.buf and now - self.t_last >= self.gap:
            t0 = self.t_first
            rest = self.at_gap()
            if rest is not None:
                out.append((rest, t0))
        if not self.buf:
            self.t_first = now
        self.buf += data
        self.t_last = now
        while self.buf and not self._stuck:
            n = request_length(bytes(self.buf[:11]))
            if n == 0:
                break
            if n < 0 or len(self.buf) < n:
                if n < 0:
                    self._stuck = True
                break
            if not check(bytes(self.buf[:n])):
                self._stuck = True  # garbled: the whole burst goes at the gap
                break
            out.append((bytes(self.buf[:n]), self.t_first))
            del self.buf[:n]
            self.t_first = now
        return out

    def at_gap(self) -> bytes | None:
        """The silence came: the pending bytes as one frame if its CRC checks (a function the length rules do
        not know), else dropped (None)."""
        data = bytes(self.buf)
        self.buf.clear()
        self._stuck = False
        if not data:
            return None
        if len(data) >= 4 and check(data):
            return data
        self.dropped += 1
        return None
