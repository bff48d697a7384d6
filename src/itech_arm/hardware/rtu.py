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
