"""The ATI Net F/T wrist sensor over RDT (UDP): a client and an emulator (``itech-arm ft-sim``).

RDT (ATI's Raw Data Transfer): the client sends an 8-byte request to UDP port 49152 (big-endian uint16 header
0x1234, uint16 command, uint32 sample count, 0 = endless); the sensor answers with 36-byte records (uint32
rdt_sequence, uint32 ft_sequence, uint32 status, then Fx Fy Fz Tx Ty Tz as int32 counts). Counts become N and Nm
through the calibration's counts per force and per torque (1,000,000 is common; read yours from the sensor's
calibration page, the description file holds the arm's). ``rdt_sequence`` counts records the sensor sent,
so gaps are lost packets and a step back is a record overtaken on the way; it wraps at 2**32.

::

    from itech_arm.hardware import NetFT

    with NetFT("192.168.1.1") as ft:          # counts per force/torque from the arm's description
        ft.start()                            # real-time streaming (command 0x0002)
        ft.bias(samples=200)                  # software bias: the mean of the next 200 records
        w = ft.read()                         # latest wrench (6,): fx fy fz (N), tx ty tz (Nm), bias removed

``read()`` returns the newest record (a record overtaken by a newer one is counted and ignored, never
returned) and raises :class:`NetFTTimeoutError` when nothing acceptable arrived for ``timeout`` seconds. The
object is a wrench source for :class:`~itech_arm.hardware.robot.HardwareRobot` (anything with ``read() -> (6,)``).

The client doubts every datagram (UDP carries no authentication, a sensor may restart, a gauge may saturate):

* only datagrams from the sensor's address reach it (the socket is connected), and only 36-byte ones decode;
* a record whose status word is not 0 (the sensor reports a fault or saturation) or whose wrench lies outside
  the sensor's range (the description's ``force_range`` / ``torque_range``) is rejected, never returned;
* the sequence number must move forward by a plausible step (:data:`MAX_STEP`); a record far ahead or far
  behind is not believed on its own: only when :data:`CONFIRM` records in a row continue from it (a sensor
  restart, or a real jump) does the client re-anchor on the new numbering, so one forged sequence number
  changes nothing and a restart blinds it for a few records, not for as long as the old stream had run;
* :meth:`NetFT.stats` counts received, lost (dropped on the way), reordered, duplicated and rejected datagrams
  (by reason) and re-anchorings.
"""

from __future__ import annotations

import contextlib
import math
import random
import signal
import socket
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from itech_arm.model.description import Sensor

FloatArray = NDArray[np.float64]

RDT_PORT = 49152
RDT_HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START = 0x0002  # real-time streaming
CMD_BUFFERED = 0x0003
CMD_BIAS = 0x0042  # set the sensor's software bias
REQUEST = struct.Struct(">HHI")
RECORD = struct.Struct(">IIIiiiiii")
_WRAP = 1 << 32
IDLE_WAIT = 0.05  # s: how long the emulator waits for a request while it is not streaming (its stop check)
MAX_STEP = 4096  # records: the largest forward step believed at once (0.6 s of loss at 7 kHz)
REORDER_WINDOW = 256  # records: how far back a late record still counts as reordered
CONFIRM = 3  # consecutive records that make a new numbering believed


class WrenchSource(Protocol):
    """What :class:`~itech_arm.hardware.robot.HardwareRobot` needs from a wrist sensor."""

    def read(self) -> FloatArray:
        """The latest wrench ``[fx, fy, fz, tx, ty, tz]`` (N, Nm)."""


class NetFTTimeoutError(OSError):
    """No record from the sensor within the timeout."""


@dataclass(frozen=True)
class Record:
    """One RDT record: sequence numbers, status word and the six raw counts."""

    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple[int, int, int, int, int, int]

    def encode(self) -> bytes:
        return RECORD.pack(self.rdt_sequence, self.ft_sequence, self.status, *self.counts)

    @staticmethod
    def decode(data: bytes) -> Record:
        """Decode 36 bytes; ValueError for any other length.

        >>> Record.decode(Record(1, 2, 0, (1, -2, 3, -4, 5, -6)).encode()).counts
        (1, -2, 3, -4, 5, -6)
        """
        if len(data) != RECORD.size:
            raise ValueError(f"an RDT record is {RECORD.size} bytes, got {len(data)}")
        f = RECORD.unpack(data)
        return Record(f[0], f[1], f[2], (f[3], f[4], f[5], f[6], f[7], f[8]))


def encode_request(command: int, samples: int = 0) -> bytes:
    """An RDT request.

    >>> encode_request(CMD_START).hex()
    '1234000200000000'
    """
    return REQUEST.pack(RDT_HEADER, command, samples)


def decode_request(data: bytes) -> tuple[int, int]:
    """``(command, samples)`` of an RDT request; ValueError if it is not one."""
    if len(data) != REQUEST.size:
        raise ValueError(f"an RDT request is {REQUEST.size} bytes, got {len(data)}")
    header, command, samples = REQUEST.unpack(data)
    if header != RDT_HEADER:
        raise ValueError(f"bad RDT header {header:#06x}")
    return command, samples


class SequenceTracker:
    """Lost, reordered and implausible records from ``rdt_sequence``, modulo 2**32.

    A record up to :data:`MAX_STEP` ahead of the last accepted one is accepted, and the gap counts as lost; one
    up to :data:`REORDER_WINDOW` behind (or a repeat) is rejected and counted as reordered (or duplicate), and
    if it filled a gap, that record is no longer lost. Anything else is a discontinuity: rejected, and held as a
    candidate anchor; when :data:`CONFIRM` records in a row follow on from the candidate, the tracker re-anchors
    there (a sensor restart or a real jump) and counts it in ``reanchors``.

    >>> s = SequenceTracker()
    >>> [s.accept(x) for x in (2**32 - 2, 2**32 - 1, 1, 0)]
    [True, True, True, False]
    >>> s.lost, s.reordered
    (0, 1)
    >>> [s.accept(x) for x in (2, 2**31, 3, 4000, 7000)]  # one forged number far ahead changes nothing
    [True, False, True, True, True]
    >>> [s.accept(x) for x in (0, 1, 2, 3)], s.reanchors   # the sensor restarted: believed after 3 records
    ([False, False, True, True], 1)
    """

    def __init__(self) -> None:
        self.last: int | None = None
        self.received = 0
        self.lost = 0
        self.reordered = 0
        self.duplicates = 0
        self.implausible = 0
        self.reanchors = 0
        self._candidate: int | None = None
        self._streak = 0

    def accept(self, seq: int) -> bool:
        self.received += 1
        if self.last is None:
            self.last = seq
            return True
        d = (seq - self.last) % _WRAP
        if d == 0:
            self.duplicates += 1
            return False
        if d <= MAX_STEP:
            self.lost += d - 1
            self.last = seq
            return True
        if _WRAP - d <= REORDER_WINDOW:
            self.reordered += 1
            if self.lost > 0:
                self.lost -= 1
            return False
        # a discontinuity: believe it only when the records that follow agree
        if self._candidate is not None and 0 < (seq - self._candidate) % _WRAP <= CONFIRM:
            self._streak += 1
            self._candidate = seq
        else:
            self._candidate, self._streak = seq, 1
        if self._streak >= CONFIRM:
            self.last, self._candidate, self._streak = seq, None, 0
            self.reanchors += 1
            return True
        self.implausible += 1
        return False


@dataclass(frozen=True)
class Reading:
    """A decoded record: arrival time (``time.monotonic``), sequence numbers, status, wrench (N, Nm) after
    the software bias."""

    t: float
    rdt_sequence: int
    ft_sequence: int
    status: int
    wrench: FloatArray


class NetFT:
    """An ATI Net F/T sensor. See the module docstring.

    Args:
        host, port: the sensor (UDP).
        counts_per_force, counts_per_torque: its calibration (default: the arm description's sensor).
        timeout: how old the newest record may be before :meth:`read` raises (s).
        force_range, torque_range: the sensor's range per axis (N, Nm; default the description's); a record
            beyond it is rejected.
    """

    def __init__(
        self,
        host: str,
        port: int = RDT_PORT,
        *,
        counts_per_force: float | None = None,
        counts_per_torque: float | None = None,
        timeout: float = 0.5,
        force_range: Sequence[float] | None = None,
        torque_range: Sequence[float] | None = None,
    ) -> None:
        if counts_per_force is None or counts_per_torque is None or force_range is None or torque_range is None:
            from itech_arm.model.description import load_description

            s = load_description().sensor
            counts_per_force = s.counts_per_force if counts_per_force is None else counts_per_force
            counts_per_torque = s.counts_per_torque if counts_per_torque is None else counts_per_torque
            force_range = s.force_range if force_range is None else force_range
            torque_range = s.torque_range if torque_range is None else torque_range
        rng = np.array([*force_range, *torque_range], dtype=np.float64)
        if rng.shape != (6,) or not np.all(rng > 0):
            raise ValueError("the sensor's force and torque ranges need 3 positive values each")
        if not (counts_per_force > 0 and counts_per_torque > 0):
            raise ValueError("counts per force and per torque must be positive")
        if not timeout > 0:
            raise ValueError(f"timeout must be positive, got {timeout}")
        self.host, self.port = host, port
        self.timeout = timeout
        self._scale = np.array([1.0 / counts_per_force] * 3 + [1.0 / counts_per_torque] * 3)
        self.range = rng
        try:
            self._sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self._sock.connect((host, port))
        except OSError as exc:
            raise OSError(f"cannot reach the Net F/T at {host}:{port}: {exc.strerror or exc}") from None
        self._sock.settimeout(0.05)
        self.tracker = SequenceTracker()
        self.bias_value = np.zeros(6)
        self.rejected_size = 0  # datagrams that are not a 36-byte record
        self.rejected_status = 0  # records whose status word reports a problem
        self.rejected_range = 0  # records beyond the sensor's range
        self.last_status = 0
        self._latest: Reading | None = None
        self._cond = threading.Condition()
        self._running = False
        self._thread: threading.Thread | None = None
        self._streaming = False

    @staticmethod
    def from_sensor(host: str, sensor: Sensor, port: int = RDT_PORT, **kwargs: Any) -> NetFT:
        """With the calibration of a description's ``[sensor]``."""
        return NetFT(
            host,
            port,
            counts_per_force=sensor.counts_per_force,
            counts_per_torque=sensor.counts_per_torque,
            force_range=sensor.force_range,
            torque_range=sensor.torque_range,
            **kwargs,
        )

    # --- streaming ---------------------------------------------------------------------------------------
    def start(self, samples: int = 0) -> None:
        """Ask for real-time streaming (``samples`` records, 0 = until :meth:`stop`)."""
        if self._thread is None:
            self._running = True
            self._thread = threading.Thread(target=self._receive, name="netft-rx", daemon=True)
            self._thread.start()
        self._send(CMD_START, samples)
        self._streaming = True

    def stop(self) -> None:
        """Stop streaming (the receiving thread stays, for a later :meth:`start`)."""
        if self._streaming:
            self._send(CMD_STOP, 0)
            self._streaming = False

    def bias_device(self) -> None:
        """Command 0x0042: the sensor biases itself on its present reading."""
        self._send(CMD_BIAS, 0)

    def _send(self, command: int, samples: int) -> None:
        try:
            self._sock.send(encode_request(command, samples))
        except OSError as exc:
            raise OSError(f"cannot send to the Net F/T at {self.host}:{self.port}: {exc.strerror or exc}") from None

    def _receive(self) -> None:
        while self._running:
            try:
                data = self._sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:  # ICMP port unreachable, socket closed
                if not self._running:
                    return
                time.sleep(0.01)
                continue
            t = time.monotonic()
            try:
                rec = Record.decode(data)
            except ValueError:
                self.rejected_size += 1
                continue
            if rec.status:  # the sensor says this reading is not to be trusted
                self.rejected_status += 1
                self.last_status = rec.status
                continue
            w = np.asarray(rec.counts, dtype=np.float64) * self._scale
            if np.any(np.abs(w) > self.range):
                self.rejected_range += 1
                continue
            if not self.tracker.accept(rec.rdt_sequence):
                continue
            with self._cond:
                self._latest = Reading(t, rec.rdt_sequence, rec.ft_sequence, rec.status, w)  # before the bias
                self._cond.notify_all()

    def _biased(self, r: Reading) -> Reading:
        return Reading(r.t, r.rdt_sequence, r.ft_sequence, r.status, r.wrench - self.bias_value)

    # --- reading -----------------------------------------------------------------------------------------
    def reading(self, timeout: float | None = None) -> Reading:
        """The newest record, waiting up to ``timeout`` (default: the sensor's) for a first or fresh one."""
        if not self._streaming:
            self.start()
        wait = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + wait
        with self._cond:
            while self._latest is None or time.monotonic() - self._latest.t > self.timeout:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise NetFTTimeoutError(
                        f"no data from the Net F/T at {self.host}:{self.port} for {wait:g} s {self._why_none()}"
                    )
                self._cond.wait(left)
            return self._biased(self._latest)

    def _why_none(self) -> str:
        bad = []
        if self.rejected_status:
            bad.append(f"{self.rejected_status} with a fault status (last {self.last_status:#010x})")
        if self.rejected_range:
            bad.append(f"{self.rejected_range} beyond the sensor's range")
        if bad:
            return "(records rejected so far: " + ", ".join(bad) + ")"
        return "(address, port, or streaming not started?)"

    def read(self) -> FloatArray:
        """The newest wrench ``[fx, fy, fz, tx, ty, tz]`` (N, Nm), bias removed."""
        return self.reading().wrench.copy()

    def next(self, after: int | None = None, timeout: float | None = None) -> Reading:
        """The first record newer than ``after`` (an rdt_sequence; default: the newest now); after the client
        re-anchored on a new numbering (a sensor restart), the first record of the new numbering."""
        if not self._streaming:
            self.start()
        base = after if after is not None else (self._latest.rdt_sequence if self._latest else None)
        epoch = self.tracker.reanchors
        wait = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + wait
        with self._cond:
            while self._latest is None or (
                self.tracker.reanchors == epoch
                and base is not None
                and not 0 < (self._latest.rdt_sequence - base) % _WRAP < _WRAP // 2
            ):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise NetFTTimeoutError(f"no new data from the Net F/T at {self.host}:{self.port} for {wait:g} s")
                self._cond.wait(left)
            return self._biased(self._latest)

    def collect(self, n: int, timeout: float | None = None) -> list[Reading]:
        """``n`` consecutive new readings (each newer than the one before)."""
        out: list[Reading] = []
        last: int | None = None
        for _ in range(n):
            r = self.next(last, timeout)
            out.append(r)
            last = r.rdt_sequence
        return out

    def bias(self, samples: int = 100) -> FloatArray:
        """Software bias: the mean of the next ``samples`` readings becomes zero. Returns the bias (N, Nm)."""
        if samples < 1:
            raise ValueError("bias needs at least one sample")
        raw = np.mean([r.wrench for r in self.collect(samples)], axis=0) + self.bias_value
        self.bias_value = np.asarray(raw, dtype=np.float64)
        return self.bias_value.copy()

    def clear_bias(self) -> None:
        self.bias_value = np.zeros(6)

    def stats(self) -> dict[str, int]:
        """Datagrams received and what became of them: lost on the way (gaps in the numbering), reordered,
        duplicated; rejected for their size, their status word, their range or an implausible sequence number;
        and how often the client re-anchored on a new numbering."""
        t = self.tracker
        rejected = self.rejected_size + self.rejected_status + self.rejected_range + t.implausible
        return {
            "received": t.received + self.rejected_size + self.rejected_status + self.rejected_range,
            "lost": t.lost,
            "reordered": t.reordered,
            "duplicates": t.duplicates,
            "rejected": rejected,
            "rejected_size": self.rejected_size,
            "rejected_status": self.rejected_status,
            "rejected_range": self.rejected_range,
            "rejected_sequence": t.implausible,
            "reanchors": t.reanchors,
        }

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.stop()
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self._sock.close()

    def __enter__(self) -> NetFT:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- the emulator ----------------------------------------------------------------------------------------------


class NetFTEmulator:
    """An emulated Net F/T answering RDT on UDP, in a background thread.

    Args:
        sensor: calibration (counts per force/torque) and noise levels.
        host, port: where to listen (port 0: any free port, see :attr:`port`).
        rate: records per second while streaming.
        wrench: the applied wrench (N, Nm), constant, or a function of time (s) since start.
        noise: add Gaussian noise of the description's force and torque noise.
        drop, reorder: probabilities that a record is lost, or held back and sent after the next one.
        start_sequence: the first rdt_sequence (near 2**32 to exercise the wrap).
        status: the status word sent (0 = healthy).
    """

    def __init__(
        self,
        sensor: Sensor,
        *,
        host: str = "127.0.0.1",
        port: int = RDT_PORT,
        rate: float = 1000.0,
        wrench: Sequence[float] | Callable[[float], Sequence[float]] = (0.0,) * 6,
        noise: bool = False,
        drop: float = 0.0,
        reorder: float = 0.0,
        seed: int = 0,
        start_sequence: int = 0,
        status: int = 0,
    ) -> None:
        if not 0 < rate <= 20000:
            raise ValueError(f"rate must be in (0, 20000] records/s, got {rate:g}")
        if not (0 <= drop < 1 and 0 <= reorder < 1):
            raise ValueError("drop and reorder are probabilities in [0, 1)")
        self.sensor = sensor
        self.rate = rate
        self.wrench = wrench
        self.noise = noise
        self.drop, self.reorder = drop, reorder
        self.rng = random.Random(seed)
        self.nrng = np.random.default_rng(seed)
        self.rdt_sequence = start_sequence % _WRAP
        self.ft_sequence = 0
        self.status = status
        self.device_bias = np.zeros(6, dtype=np.int64)
        self.sent = 0
        self.dropped = 0
        self.reordered = 0
        self.commands: list[tuple[int, int, Any]] = []  # every request received: command, samples, sender
        try:
            self._sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
            self._sock.bind((host, port))
        except OSError as exc:
            raise OSError(f"ft-sim cannot listen on {host}:{port}: {exc.strerror or exc}") from None
        self._sock.settimeout(0.002)
        self.host, self.port = host, int(self._sock.getsockname()[1])
        self._t0 = time.monotonic()
        self._peer: Any = None
        self._remaining = 0  # records still to send; -1 = endless
        self._held: bytes | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def counts(self, t: float) -> tuple[int, int, int, int, int, int]:
        """The raw counts the sensor reads at time ``t`` (s since start), device bias removed."""
        w = np.asarray(self.wrench(t) if callable(self.wrench) else self.wrench, dtype=np.float64)
        if self.noise:
            sd = np.array([self.sensor.force_noise] * 3 + [self.sensor.torque_noise] * 3)
            w = w + self.nrng.normal(0.0, 1.0, 6) * sd
        c = np.rint(w * np.array([self.sensor.counts_per_force] * 3 + [self.sensor.counts_per_torque] * 3))
        c = c.astype(np.int64) - self.device_bias
        c = np.clip(c, -(1 << 31), (1 << 31) - 1)
        return (int(c[0]), int(c[1]), int(c[2]), int(c[3]), int(c[4]), int(c[5]))

    def _handle(self, data: bytes, peer: Any) -> None:
        try:
            command, samples = decode_request(data)
        except ValueError:
            return
        self.commands.append((command, samples, peer))
        if command in (CMD_START, CMD_BUFFERED):
            self._peer = peer
            self._remaining = samples if samples else -1
        elif command == CMD_STOP:
            self._remaining = 0
        elif command == CMD_BIAS:
            self.device_bias = np.asarray(self.counts(time.monotonic() - self._t0), dtype=np.int64) + self.device_bias

    def _emit(self, t: float) -> None:
        self.ft_sequence = (self.ft_sequence + 1) % _WRAP
        rec = Record(self.rdt_sequence, self.ft_sequence, self.status, self.counts(t))
        self.rdt_sequence = (self.rdt_sequence + 1) % _WRAP
        if self._remaining > 0:
            self._remaining -= 1
        if self.drop and self.rng.random() < self.drop:
            self.dropped += 1
            return
        data = rec.encode()
        if self._held is None and self.reorder and self.rng.random() < self.reorder:
            self._held = data
            return
        with contextlib.suppress(OSError):
            self._sock.sendto(data, self._peer)
            self.sent += 1
            if self._held is not None:
                self._sock.sendto(self._held, self._peer)
                self.sent += 1
                self.reordered += 1
        self._held = None

    def _run(self) -> None:
        period = 1.0 / self.rate
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                data, peer = self._sock.recvfrom(64)
                self._handle(data, peer)
            except (TimeoutError, BlockingIOError):
                pass
            except OSError:
                if self._stop.is_set():
                    return
            now = time.monotonic()
            if self._remaining == 0 or self._peer is None:
                next_t = now
                self._sock.settimeout(IDLE_WAIT)  # not streaming: wait for a request (no 2 ms polling)
                continue
            while next_t <= now and self._remaining != 0:
                self._emit(next_t - self._t0)
                next_t += period
            self._sock.settimeout(max(0.0, min(0.002, next_t - time.monotonic())))

    def start(self) -> NetFTEmulator:
        """Serve in a background thread."""
        self._thread = threading.Thread(target=self._run, name="ft-sim", daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Serve in this thread until :meth:`close` (or a signal handler calling it)."""
        self._run()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self._sock.close()

    def __enter__(self) -> NetFTEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_ft_sim(
    sensor: Sensor,
    *,
    host: str,
    port: int,
    rate: float,
    wrench: Sequence[float],
    noise: bool,
    drop: float,
    reorder: float,
    seed: int,
    announce: Callable[[str], None] | None = None,
) -> None:
    """The ``ft-sim`` command: serve until SIGINT or SIGTERM."""
    if not all(math.isfinite(w) for w in wrench):
        raise ValueError("the emulated wrench must be finite")
    em = NetFTEmulator(
        sensor,
        host=host,
        port=port,
        rate=rate,
        wrench=tuple(wrench),
        noise=noise,
        drop=drop,
        reorder=reorder,
        seed=seed,
    )
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        em._stop.set()
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if announce is not None:
            announce(f"ft-sim: Net F/T (RDT) on udp {em.host}:{em.port}, {rate:g} records/s")
        em.serve_forever()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        em.close()


def read_summary(sensor: Sensor, *, host: str, port: int, samples: int, bias: bool, timeout: float) -> dict[str, Any]:
    """The ``ft read`` command: stream ``samples`` records and summarise them."""
    if samples < 1:
        raise ValueError(f"the number of samples must be at least 1, got {samples}")
    with NetFT.from_sensor(host, sensor, port, timeout=timeout) as ft:
        ft.start()
        biased = None
        if bias:
            biased = ft.bias(samples)
        recs = ft.collect(samples, timeout)
        ft.stop()
        acc = ft.stats()
    mean = np.mean([r.wrench for r in recs], axis=0)
    return {
        "host": host,
        "port": port,
        "samples": len(recs),
        "mean": mean,
        "std": np.std([r.wrench for r in recs], axis=0),
        "bias": biased,
        "lost": acc["lost"],
        "reordered": acc["reordered"],
        "rejected": acc["rejected"],
        "status": recs[-1].status,
        "first_sequence": recs[0].rdt_sequence,
        "last_sequence": recs[-1].rdt_sequence,
    }
