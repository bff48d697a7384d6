"""mdport's transport: the serial port, held exclusively, and one Modbus RTU transaction at a time on it.

:class:`SerialLine` opens the port through pyserial (``serial_for_url``: a device, or ``socket://HOST:PORT`` for
RTU over TCP) with its advisory lock (``flock``, pyserial's ``exclusive``) and the tty's exclusive mode
(``TIOCEXCL``: any further open by an unprivileged program fails with EBUSY), so that no second program can
talk on the line or steal answers from it. A port that another program holds is reported as **busy**, with
that program's pid where ``/proc`` tells, never as unplugged; a port whose reads fail or end is **lost**.

:class:`RtuMaster` puts one transaction on the line with pymodbus's request PDUs and RTU framer (CRC
included), reads the answer as it arrives and decodes it with pymodbus's response decoder, checks that it is
the answer to this request, and retries. RTU frames carry no transaction id, so after a timeout or a garbled
answer it waits until the line has been quiet for ``quiet`` seconds and discards everything received: a late
answer is never taken for the next one.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import fcntl
import os
import select
import termios
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from itech_arm.hardware.protocol import Result, Status, Transaction


class PortBusyError(OSError):
    """The serial port is held by another program (its lock or its exclusive mode)."""


def holders(port: str) -> list[tuple[int, str]]:
    """``(pid, command)`` of the other processes that have ``port`` open (as far as ``/proc`` shows)."""
    try:
        target = os.path.realpath(port)
    except OSError:
        return []
    me = os.getpid()
    out: list[tuple[int, str]] = []
    for proc in Path("/proc").glob("[0-9]*"):
        pid = int(proc.name)
        if pid == me:
            continue
        try:
            for fd in (proc / "fd").iterdir():
                if os.readlink(fd) == target:
                    out.append((pid, (proc / "comm").read_text().strip()))
                    break
        except OSError:
            continue
    return out


def _busy_message(port: str, why: str) -> str:
    who = holders(port)
    by = ", ".join(f"pid {p} ({c})" for p, c in who) if who else "another program"
    return f"serial port {port} is busy: held by {by} ({why})"


def _hung_up(fd: int) -> bool:
    p = select.poll()
    p.register(fd, select.POLLIN | select.POLLHUP | select.POLLERR)
    return any(ev & (select.POLLHUP | select.POLLERR | select.POLLNVAL) for _, ev in p.poll(0))


class SerialLine:
    """One serial port, opened exclusively; bytes received are appended to :attr:`rx` by the event loop."""

    def __init__(self, port: str, *, baud: int, parity: str = "N", stopbits: int = 1) -> None:
        self.port = port
        self.baud = baud
        self.parity = parity
        self.stopbits = stopbits
        self.rx = bytearray()
        self.last_rx = 0.0  # perf_counter of the last bytes received
        self.on_data: Callable[[], None] | None = None
        self.lost: str | None = None  # why the port was lost, once it was
        self._ser: Any = None
        self._fd = -1
        self._is_url = False
        self._loop: asyncio.AbstractEventLoop | None = None

    @property
    def up(self) -> bool:
        return self._fd >= 0

    def open(self, loop: asyncio.AbstractEventLoop) -> None:
        """Open and lock the port and start reading it. PortBusyError when another program holds it, another
        OSError when it cannot be opened (missing, unplugged)."""
        import serial

        self.close()
        is_url = "://" in self.port
        try:
            ser = serial.serial_for_url(
                self.port,
                baudrate=self.baud,
                parity=self.parity,
                stopbits=self.stopbits,
                bytesize=8,
                timeout=0,
                exclusive=None if is_url else True,
            )
        except serial.SerialException as exc:
            code = exc.errno if isinstance(exc.errno, int) else getattr(exc.__context__, "errno", None)
            text = str(exc)
            if code in (errno.EBUSY, errno.EAGAIN, errno.EWOULDBLOCK) or "exclusively lock" in text:
                raise PortBusyError(_busy_message(self.port, "locked or in exclusive use")) from None
            raise OSError(f"cannot open serial port {self.port}: {text}") from None
        try:
            fd = int(ser.fileno())
        except Exception:  # a pyserial URL handler without a descriptor
            ser.close()
            raise OSError(f"serial port {self.port}: no file descriptor to wait on") from None
        if not is_url:
            try:
                fcntl.ioctl(fd, termios.TIOCEXCL)
            except OSError as exc:
                ser.close()
                raise OSError(f"cannot take serial port {self.port} for exclusive use: {exc.strerror}") from None
        os.set_blocking(fd, False)
        with contextlib.suppress(Exception):
            ser.reset_input_buffer()
        self._ser, self._fd, self._loop = ser, fd, loop
        self._is_url = is_url
        self.rx.clear()
        self.lost = None
        loop.add_reader(fd, self._readable)

    def _readable(self) -> None:
        try:
            data = os.read(self._fd, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._lose(f"read failed: {exc.strerror or exc}")
            return
        if not data:
            # On a socket that is the end. On a tty an empty read is not: another program that opened it (as
            # root, past the exclusive mode) may have taken the bytes first; only a hang-up means it is gone.
            if self._is_url or _hung_up(self._fd):
                self._lose("the port was closed (end of file or hang-up)")
            return
        self.rx += data
        self.last_rx = time.perf_counter()
        if self.on_data is not None:
            self.on_data()

    def write(self, frame: bytes) -> None:
        """Put ``frame`` on the line now (OSError if the port went away)."""
        if self._fd < 0:
            raise ConnectionError(f"serial port {self.port} is not open")
        view = memoryview(frame)
        deadline = time.monotonic() + 0.1
        while view:
            try:
                n = os.write(self._fd, view)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError as exc:
                self._lose(f"write failed: {exc.strerror or exc}")
                raise ConnectionError(f"serial port {self.port} lost") from None
            view = view[n:]
            if view and time.monotonic() > deadline:
                raise ConnectionError(f"serial port {self.port}: output blocked")

    def _lose(self, why: str) -> None:
        self.lost = why
        self.close()
        if self.on_data is not None:
            self.on_data()

    def close(self) -> None:
        if self._fd >= 0 and self._loop is not None:
            with contextlib.suppress(Exception):
                self._loop.remove_reader(self._fd)
        if self._ser is not None:
            with contextlib.suppress(Exception):
                self._ser.close()
        self._ser, self._fd = None, -1


class RtuMaster:
    """Transactions on a :class:`SerialLine`, framed and decoded by pymodbus."""

    def __init__(self, line: SerialLine, *, broadcast_delay: float = 0.002) -> None:
        from pymodbus.framer import FramerRTU
        from pymodbus.pdu import DecodePDU

        self.line = line
        self.broadcast_delay = broadcast_delay
        self._framer = FramerRTU(DecodePDU(is_server=False))
        self._fut: asyncio.Future[None] | None = None
        line.on_data = self._data
        self.line_wait = 0.0  # seconds between a frame written and its answer read, summed (for the benchmark)
        self.dirty = False  # a try failed: the line must be quiet before the next frame goes out
        self._t_fail = 0.0  # perf_counter of the last failed try

    def _data(self) -> None:
        if self._fut is not None and not self._fut.done():
            self._fut.set_result(None)

    async def _until(self, left: float) -> None:
        """Until bytes arrive (or the port goes) or ``left`` seconds pass."""
        loop = asyncio.get_running_loop()
        fut = self._fut = loop.create_future()
        handle = loop.call_later(left, self._data)
        try:
            await fut
        finally:
            handle.cancel()
            self._fut = None

    @staticmethod
    def pdu(t: Transaction) -> Any:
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

    def frame(self, t: Transaction) -> bytes:
        """The request ADU (device id, PDU, CRC) of ``t``."""
        return bytes(self._framer.buildFrame(self.pdu(t)))

    def quiet_left(self, quiet: float) -> float:
        """How long (s) the line must still stay quiet before the next frame, after a failed try (0 if none)."""
        if not self.dirty:
            return 0.0
        return max(0.0, max(self.line.last_rx, self._t_fail) + quiet - time.perf_counter())

    async def flush(self, quiet: float) -> None:
        """Wait until the line has been silent for ``quiet`` seconds since the failed try (at most 10x that), then
        drop everything received."""
        t_end = time.perf_counter() + 10 * quiet + 0.001
        since = self._t_fail
        while self.line.up:
            now = time.perf_counter()
            left = max(self.line.last_rx, since) + quiet - now
            if left <= 0 or now >= t_end:
                break
            await asyncio.sleep(left)
        self.line.rx.clear()

    def _match(self, t: Transaction, rsp: Any) -> Result | None:
        """The result if ``rsp`` answers ``t`` (None: it is some other frame)."""
        if int(rsp.dev_id) != t.device:
            return None
        if rsp.isError():
            if rsp.function_code & 0x7F != t.fc:
                return None
            return Result(Status.MODBUS_EXCEPTION, int(rsp.exception_code))
        if rsp.function_code != t.fc:
            return None
        if t.fc in (3, 4, 23):
            regs = tuple(int(v) for v in rsp.registers)
            return Result(Status.OK, 0, regs) if len(regs) == t.count else None
        if t.fc == 6:
            ok = rsp.address == t.write_address and list(rsp.registers) == list(t.values)
            return Result(Status.OK) if ok else None
        ok = rsp.address == t.write_address and rsp.count == len(t.values)
        return Result(Status.OK) if ok else None

    async def _once(self, t: Transaction, timeout: float) -> Result:
        line = self.line
        line.rx.clear()
        frame = self.frame(t)
        t_tx = time.perf_counter()
        line.write(frame)
        if t.device == 0:
            await asyncio.sleep(self.broadcast_delay)  # the drives execute it; nobody answers
            return Result(Status.OK)
        deadline = t_tx + timeout
        seen = False
        while True:
            if line.rx:
                seen = True
                used, rsp = self._framer.handleFrame(bytes(line.rx), 0, 0)
                if rsp is not None:
                    r = self._match(t, rsp)
                    if r is not None:
                        self.line_wait += line.last_rx - t_tx
                        del line.rx[:used]
                        return r
                    del line.rx[:used]  # a frame, but not the answer to this request
                    continue
                if used:
                    del line.rx[:used]  # a complete frame that failed its CRC: garbled
            if not line.up:
                raise ConnectionError(line.lost or "port closed")
            left = deadline - time.perf_counter()
            if left <= 0:
                return Result(Status.BAD_FRAME if seen else Status.TIMEOUT)
            await self._until(left)

    async def transact(self, t: Transaction, timeout: float, retries: int, quiet: float) -> Result:
        """One transaction, with up to ``retries`` further tries after a timeout or a garbled answer. After a
        failed try the line must be quiet for ``quiet`` s before the next frame: that wait comes before the next
        try, or before the next transaction (so a failure is reported without waiting for it)."""
        r = Result(Status.TIMEOUT)
        for _ in range(retries + 1):
            if self.dirty:
                await self.flush(quiet)
                self.dirty = False
            if not self.line.up:
                return Result(Status.PORT_DOWN)
            try:
                r = await self._once(t, timeout)
            except (ConnectionError, OSError):
                return Result(Status.PORT_DOWN)
            if r.status not in (Status.TIMEOUT, Status.BAD_FRAME):
                return r
            self.dirty = True
            self._t_fail = time.perf_counter()
        return r
