"""``itech-arm driver-sim``: six emulated Keler drives on one Modbus RTU line (pymodbus server).

The line behaves like an RS485 bus with drives 1..6 on it: each id answers with its own register file
(:class:`~itech_arm.hardware.firmware.KelerFirmware`), ids nobody has stay silent (pymodbus alone would answer
them with exception 04), broadcasts (id 0) are executed by every drive without a reply, and the drives move an
emulated arm (:mod:`itech_arm.hardware.plant`) in real time.

Faults are switched per drive, at start-up (``--fault``) or at run time through the emulator's **control
device** (id :data:`CONTROL_ID` on the same line, emulator-only, absent on a real bus). Its holding registers:

======================  =====================================================================================
address                 meaning
======================  =====================================================================================
0                       0x454D ("EM"): this is the emulator's control device
1                       number of drives
2-3                     requests answered since the last reset (u32, high word first)
4-5                     total turnaround, from a complete request to its reply handed to the OS (u32, us)
6                       write 1: reset 2-5
16*i + 0 (i = 1..15)    line fault of drive i: 0 none, 1 gone, 2 drop, 3 late, 4 bad CRC (:class:`LineFault`)
16*i + 1                its parameter: delay in ms (late), or probability per mille (drop, bad CRC; 0 = 1000)
16*i + 2                drive fault bits held active (``FaultBits``; the drive faults, and a fault reset
                        fails until this is written back to 0)
======================  =====================================================================================

"gone" is a drive that does nothing at all; "drop" loses requests (the drive never sees them); "late" answers
after the delay (a slow or confused drive: the reply may land in the master's next transaction); "bad CRC"
processes the request and garbles its reply's CRC.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import json
import logging
import os
import random
import signal
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from itech_arm.hardware import registers as regmap
from itech_arm.hardware.firmware import DriveLine
from itech_arm.hardware.plant import Plant, WorldPlant, default_start, make_plant
from itech_arm.hardware.policy import EMULATOR_CONTROL_ID
from itech_arm.hardware.rtu import FrameSplitter, LineTiming, spec_gap
from itech_arm.model.description import ArmDescription

CONTROL_ID = EMULATOR_CONTROL_ID
CONTROL_MAGIC = 0x454D
CONTROL_SIZE = 16 * 16
_WRITE_FCS = (6, 16, 23)
TICK_S = 0.005  # s: the world is advanced at least this often when nobody talks to the drives
SPIN_S = 0.0005  # s: a reply due within this (about its own characters at 1 Mbaud) is sent on time by waiting
STALL_S = 0.05  # s: a longer silence of the emulator's own loop is a stall of its process (see DriverEmulator.now)
SUPPORTED_FCS = (3, 4, 6, 16, 23)  # what a Keler drive implements; every other function answers exception 01

log = logging.getLogger("itech_arm.driver_sim")


class FaultKind(enum.IntEnum):
    """Line faults the emulator can inject per drive."""

    NONE = 0
    GONE = 1
    DROP = 2
    LATE = 3
    BAD_CRC = 4


@dataclass
class LineFault:
    """A drive's line fault: ``kind`` and its parameter (``delay_ms`` for late answers, ``per_mille`` for the
    drop and bad-CRC probabilities)."""

    kind: FaultKind = FaultKind.NONE
    param: int = 0

    @staticmethod
    def parse(text: str) -> tuple[int, LineFault]:
        """``ID:gone``, ``ID:drop[:PER_MILLE]``, ``ID:late:MS``, ``ID:crc[:PER_MILLE]`` (the ``--fault`` option).

        >>> LineFault.parse("3:late:80")
        (3, LineFault(kind=<FaultKind.LATE: 3>, param=80))
        """
        parts = text.split(":")
        names = {"gone": FaultKind.GONE, "drop": FaultKind.DROP, "late": FaultKind.LATE, "crc": FaultKind.BAD_CRC}
        try:
            dev = int(parts[0])
            kind = names[parts[1]]
            param = int(parts[2]) if len(parts) > 2 else 0
        except (ValueError, IndexError, KeyError):
            raise ValueError(
                f"bad fault {text!r}: expected ID:gone, ID:drop[:PER_MILLE], ID:late:MS or ID:crc[:PER_MILLE]"
            ) from None
        if kind == FaultKind.LATE and param <= 0:
            raise ValueError(f"bad fault {text!r}: a late answer needs a delay in ms (ID:late:MS)")
        if not 1 <= dev <= 15 or not 0 <= param <= 65535:
            raise ValueError(f"bad fault {text!r}: id must be 1..15 and the parameter 0..65535")
        return dev, LineFault(kind, param)


def fault_registers(drive: int, kind: FaultKind, param: int = 0) -> tuple[int, list[int]]:
    """``(address, values)`` to write to the control device to set ``drive``'s line fault."""
    return 16 * drive, [int(kind), param]


class DriverEmulator:
    """The drives, their faults and the Modbus server in front of them.

    Args:
        desc: the arm (actuators, limits, driver).
        plant: ``"joints"`` or ``"arm"`` (see :mod:`itech_arm.hardware.plant`), or a plant object; a
            :class:`~itech_arm.hardware.plant.WorldPlant` (the hardware-in-the-loop scene) also gets its wrist
            sensor served as a Net F/T stream (``ft``) and its scenario commands on a UDP socket (``scenario``).
        max_catch_up: at most this many loop periods per bus access (None: all that are due); a slower machine
            then slows the emulated world down instead of delaying the line (see
            :meth:`~itech_arm.hardware.firmware.DriveLine.advance_to`).
        ft: ``(host, port)`` of the wrist sensor's Net F/T stream (a world plant only; port 0: any free one).
        ft_rate: its records per second.
        scenario: ``(host, port)`` of the scenario socket (a world plant only; port 0: any free one).
        ids: the drives' Modbus ids, joint 1 first.
        q0: initial joint angles (rad); default: the home pose (``joints``) or a rest pose where gravity does not
            overcome friction (``arm``). The drives boot homed: position_actual is the true joint angle.
        dt: the drives' loop period (s).
        flash_file: a JSON file holding each drive's saved registers; read at start, written on save.
        faults: initial line faults by drive id.
        control_id: the control device's id (0: none).
        seed: for the random drop and bad-CRC faults.
    """

    def __init__(
        self,
        desc: ArmDescription,
        *,
        plant: str | Plant = "joints",
        ids: tuple[int, ...] = (1, 2, 3, 4, 5, 6),
        q0: np.ndarray | None = None,
        dt: float = 1e-3,
        flash_file: str | Path | None = None,
        faults: dict[int, LineFault] | None = None,
        control_id: int = CONTROL_ID,
        seed: int = 0,
        max_catch_up: int | None = None,
        ft: tuple[str, int] | None = None,
        ft_rate: float = 1000.0,
        scenario: tuple[str, int] | None = None,
    ) -> None:
        if control_id in ids:
            raise ValueError(f"control device id {control_id} clashes with a drive id")
        self.desc = desc
        self.flash_file = Path(flash_file) if flash_file else None
        flash = self._load_flash()
        if isinstance(plant, str):
            q = default_start(plant, desc) if q0 is None else np.array(q0, dtype=np.float64)
            if q.shape != (6,) or not np.all((desc.lower - 0.05 <= q) & (q <= desc.upper + 0.05)):
                raise ValueError(f"start pose {q.tolist()} must be 6 angles within the joint limits")
            the_plant: Plant = make_plant(plant, desc, q)
        else:
            the_plant = plant
        self.line = DriveLine(
            desc, the_plant, ids=ids, dt=dt, flash=flash, on_save=self._save, max_catch_up=max_catch_up
        )
        self.world: WorldPlant | None = the_plant if hasattr(the_plant, "command") else None  # type: ignore[assignment]
        self.ft_address = ft
        self.ft_rate = ft_rate
        self.scenario_address = scenario
        self.ft_server: Any = None
        self.scenario_port: int | None = None
        self.ids = frozenset(ids)
        self.control_id = control_id
        self.faults: dict[int, LineFault] = dict(faults or {})
        self.rng = random.Random(seed)
        self.t0 = time.monotonic()
        self._last_now = 0.0  # the emulated time last asked for (s)
        self.stalls = 0  # times this process was not scheduled for longer than STALL_S
        self.stalled_s = 0.0  # the time they took, not counted as emulated time
        self.control = [0] * CONTROL_SIZE
        self.control[0] = CONTROL_MAGIC
        self.control[1] = len(ids)
        self.served = 0
        self.turnaround_us = 0.0
        self.unknown_ids = 0
        self.noise_frames = 0
        self.baud = 1_000_000
        self._flash = flash
        self._tick_timer: asyncio.TimerHandle | None = None
        self._advance: Callable[[], None] = self._advance_now  # the world to now, before a drive's request

    # --- flash ---------------------------------------------------------------------------------------------
    def _load_flash(self) -> dict[int, dict[str, int]]:
        if self.flash_file is None or not self.flash_file.exists():
            return {}
        try:
            data = json.loads(self.flash_file.read_text(encoding="utf-8"))
            return {int(k): {str(n): int(v) for n, v in regs.items()} for k, regs in data.items()}
        except (OSError, ValueError, AttributeError) as exc:
            raise ValueError(f"{self.flash_file}: not a flash file written by driver-sim ({exc})") from None

    def _save(self, node: int, regs: dict[str, int]) -> None:
        self._flash[node] = dict(regs)
        if self.flash_file is not None:  # atomically: a crash leaves the old flash or the new one
            text = json.dumps({str(k): v for k, v in sorted(self._flash.items())}, indent=2) + "\n"
            tmp = self.flash_file.with_name(f".{self.flash_file.name}.tmp")
            tmp.write_text(text, encoding="utf-8")
            os.replace(tmp, self.flash_file)

    # --- time and faults -----------------------------------------------------------------------------------
    def now(self) -> float:
        """Emulated time (s) since start: the wall clock, less the stalls of this process.

        The world is advanced at least every 5 ms (by the drives' requests, else :meth:`_tick`); a longer
        silence than ``STALL_S`` means the emulator itself was not scheduled (a loaded machine). A drive's
        firmware is never descheduled, so that time does not pass for the drives: otherwise, when the process
        runs again, their watchdog would fire on commands still waiting in the line's buffer. A controller that
        stops sending still trips it: the emulator keeps running meanwhile."""
        raw = time.monotonic() - self.t0 - self.stalled_s
        gap = raw - self._last_now
        if gap > STALL_S:
            self.stalls += 1
            self.stalled_s += gap - TICK_S
            log.info("the emulator's process stalled %.0f ms (not counted as the drives' time)", gap * 1e3)
            raw -= gap - TICK_S
        self._last_now = raw
        return raw

    def fault_of(self, dev: int) -> LineFault:
        k = self.control[16 * dev] if 1 <= dev <= 15 else 0
        if k:
            try:
                return LineFault(FaultKind(k), self.control[16 * dev + 1])
            except ValueError:
                return LineFault()
        return self.faults.get(dev, LineFault())

    def _chance(self, per_mille: int) -> bool:
        return per_mille == 0 or self.rng.random() * 1000.0 < per_mille

    # --- the datastore hooks pymodbus calls (via SimDevice.action) ------------------------------------------
    async def drive_action(
        self, dev: int, fc: int, start: int, address: int, count: int, regs: list[int], values: Any
    ) -> Any:
        from pymodbus.constants import ExcCodes

        self._advance()
        fw = self.line.by_id[dev]
        if values is not None and fc in _WRITE_FCS:
            code = fw.write_words(address, list(values), self.line.t)
            # (pymodbus copies ``values`` into its own register list, which no reply reads: every read comes from
            # the firmware, below)
            return ExcCodes(code) if code else None
        try:
            words = fw.read_words(address, count)
        except ValueError:
            return ExcCodes.ILLEGAL_ADDRESS
        regs[address - start : address - start + count] = words
        return None

    async def control_action(self, fc: int, start: int, address: int, count: int, regs: list[int], values: Any) -> Any:
        from pymodbus.constants import ExcCodes

        if values is not None and fc in _WRITE_FCS:
            if address < 6 or address + len(values) > CONTROL_SIZE:
                return ExcCodes.ILLEGAL_ADDRESS  # 0-5 are read-only
            for k, v in enumerate(values):
                a = address + k
                if a == 6:
                    if v == 1:
                        self.served = 0
                        self.turnaround_us = 0.0
                    continue
                self.control[a] = v
                if a >= 16 and a % 16 == 2:
                    self._inject(a // 16, v)
            values[:] = [0 if address + k == 6 else self.control[address + k] for k in range(len(values))]
            return None
        self.control[2:4] = _u32(self.served)
        self.control[4:6] = _u32(round(self.turnaround_us))
        regs[address - start : address - start + count] = self.control[address : address + count]
        return None

    def _inject(self, dev: int, bits: int) -> None:
        fw = self.line.by_id.get(dev)
        if fw is None:
            return
        self.line.advance_to(self.now())
        fw.injected = regmap.FaultBits(bits & 0x1FF)
        if fw.injected:
            fw.fault(fw.injected, self.line.t)

    # --- the pymodbus server -------------------------------------------------------------------------------
    def devices(self) -> list[Any]:
        """One pymodbus SimDevice per drive (and the control device), each covering the register map."""
        from pymodbus.simulator import DataType, SimData, SimDevice

        blocks = [
            SimData(r.address, count=r.words, values=0, datatype=DataType.REGISTERS)
            for r in sorted(regmap.BY_ADDRESS.values(), key=lambda r: r.address)
        ]
        out = [SimDevice(id=i, simdata=list(blocks), action=partial(self.drive_action, i)) for i in sorted(self.ids)]
        if self.control_id:
            out.append(
                SimDevice(
                    id=self.control_id,
                    simdata=[SimData(0, count=CONTROL_SIZE, values=0, datatype=DataType.REGISTERS)],
                    action=self.control_action,
                )
            )
        return out

    # --- the Modbus slave ----------------------------------------------------------------------------------
    def check_address(self, dev: int, pdu: bytes) -> int:
        """The exception code (02 or 03) for a well-formed request whose addresses or values the device refuses,
        before anything is executed (an FC23 is checked whole: its read and its write); 0 if it may run."""
        fc = pdu[0]
        reads: list[tuple[int, ...]] = []
        write: tuple[int, list[int]] | None = None
        if fc in (3, 4):
            reads.append(_u16(pdu, 1, 2))
        elif fc == 6:
            write = (_u16(pdu, 1, 2)[0], [_u16(pdu, 1, 2)[1]])
        elif fc == 16:
            write = (_u16(pdu, 1, 1)[0], list(_u16(pdu, 6, len(pdu[6:]) // 2)))
        elif fc == 23:
            reads.append(_u16(pdu, 1, 2))
            write = (_u16(pdu, 5, 1)[0], list(_u16(pdu, 10, len(pdu[10:]) // 2)))
        for a, n in reads:
            if a + n > 0x10000:
                return 2
            if dev == self.control_id:
                if a + n > CONTROL_SIZE:
                    return 2
            elif self.line.by_id[dev].check_read(a, n):
                return 2
        if write is not None:
            a, words = write
            if a + len(words) > 0x10000:
                return 2
            if dev == self.control_id:
                if a < 6 or a + len(words) > CONTROL_SIZE:
                    return 2
            elif code := self.line.by_id[dev].check_write(a, words):
                return code
        return 0

    def handler_class(self, disconnected: Callable[[], None], timing: LineTiming | None) -> type:
        """A pymodbus request handler that frames by the spec's silent gap, answers only for our ids, checks
        each request as the application protocol orders it, paces the line (``timing``; None: instant) and
        applies the line faults."""
        from pymodbus.pdu import DecodePDU, ExceptionResponse
        from pymodbus.pdu.register_message import (
            ReadHoldingRegistersResponse,
            ReadInputRegistersResponse,
            ReadWriteMultipleRegistersResponse,
        )
        from pymodbus.server.requesthandler import ServerRequestHandler

        em = self
        read_responses = {3: ReadHoldingRegistersResponse, 4: ReadInputRegistersResponse}

        def serve_drive(dev: int, pdu: bytes) -> Any:
            """A drive's answer (pymodbus's response PDU) to a read (FC3, FC4) or read/write (FC23) that passed
            the request checks: the firmware at once, at the line's present time, the write before the read
            (as pymodbus's datastore orders it). These are every control cycle's requests; the other functions
            and the control device go through pymodbus's datastore (:meth:`devices`)."""
            em._advance()
            fw = em.line.by_id[dev]
            fc = pdu[0]
            if fc == 23:
                ra, rc, wa, wc = _u16(pdu, 1, 4)
                code = fw.write_words(wa, list(_u16(pdu, 10, wc)), em.line.t)
                if code:
                    return ExceptionResponse(fc, code)
                return ReadWriteMultipleRegistersResponse(registers=fw.read_words(ra, rc), dev_id=dev)
            a, n = _u16(pdu, 1, 2)
            return read_responses[fc](registers=fw.read_words(a, n), dev_id=dev)

        gap = timing.gap if timing is not None else spec_gap(self.baud)
        decoder = DecodePDU(is_server=True)

        class Handler(ServerRequestHandler):
            tasks: ClassVar[set[asyncio.Task[None]]] = set()

            def __init__(self, *args: Any) -> None:
                super().__init__(*args)  # type: ignore[no-untyped-call]
                self.splitter = FrameSplitter(gap)
                self.line_free = 0.0  # loop time at which the line is free again (paced)
                self.gap_timer: asyncio.TimerHandle | None = None

            def callback_data(self, data: bytes, addr: tuple[Any, ...] | None = None) -> int:
                now = self.loop.time()
                for adu, t_first in self.splitter.feed(data, now):
                    self._frame(adu, t_first)
                if self.splitter.buf:
                    if self.gap_timer is not None:
                        self.gap_timer.cancel()
                    self.gap_timer = self.loop.call_later(gap, self._at_gap)
                em.noise_frames = self.splitter.dropped
                return len(data)

            def _at_gap(self) -> None:
                self.gap_timer = None
                if self.loop.time() - self.splitter.t_last < gap * 0.99:
                    self.gap_timer = self.loop.call_later(gap, self._at_gap)
                    return
                t_first = self.splitter.t_first
                adu = self.splitter.at_gap()
                em.noise_frames = self.splitter.dropped
                if adu is not None:
                    self._frame(adu, t_first)

            def _frame(self, adu: bytes, t_first: float) -> None:
                """A complete frame (CRC checked): answer it, if it is for us, when the line allows."""
                dev, fc = adu[0], adu[1]
                ours = dev in em.ids or (em.control_id and dev == em.control_id)
                if dev != 0 and not ours:
                    em.unknown_ids += 1
                    return  # nobody on the line has this id
                if fc == 0 or fc >= 0x80:
                    return  # not a function code at all
                if dev != 0 and dev != em.control_id:
                    fault = em.fault_of(dev)
                    if fault.kind == FaultKind.GONE or (fault.kind == FaultKind.DROP and em._chance(fault.param)):
                        return
                t_ready = self.loop.time()
                if timing is not None:  # the request's characters, then the silence that ends it
                    t_ready = max(t_first, self.line_free) + len(adu) * timing.char_s + timing.gap
                    self.line_free = t_ready
                if dev in em.ids and fc in (3, 4, 23) and not Handler.tasks:
                    self._answer(adu, t_ready)  # a control cycle's request: at once, no task
                    return
                # (behind a frame still being handled, in its task's turn: the drives act in the line's order. A
                # read answered at once once overtook a broadcast whose task had not run yet, on a stalled
                # machine: drive 1 reported the register before the broadcast's write, 2-6 after it)
                task = asyncio.ensure_future(self._handle(adu, t_ready))
                Handler.tasks.add(task)
                task.add_done_callback(Handler.tasks.discard)

            def _answer(self, adu: bytes, t_ready: float) -> None:
                """A drive's read or read/write request: checked as the application protocol orders it
                (:func:`check_request`, then the addresses), executed, answered when the line allows."""
                t_rx = time.perf_counter()
                dev, pdu_bytes = adu[0], adu[1:-2]
                fc = pdu_bytes[0]
                code = check_request(pdu_bytes) or em.check_address(dev, pdu_bytes)
                response: Any
                if code:
                    response = ExceptionResponse(fc, code, device_id=dev)
                else:
                    try:
                        response = serve_drive(dev, pdu_bytes)
                    except Exception:  # a bug in the emulator must not look like silence
                        log.exception("device %d failed on a request", dev)
                        response = ExceptionResponse(fc, 4)
                self._reply(dev, response, t_ready, t_rx)

            async def _handle(self, adu: bytes, t_ready: float) -> None:
                # the drive acts on the request at once; only its answer waits for the line (one timer, not two)
                t_rx = time.perf_counter()
                dev, pdu_bytes = adu[0], adu[1:-2]
                fc = pdu_bytes[0]
                code = check_request(pdu_bytes)
                if dev == 0:  # broadcast: writes only, every drive executes them, nobody answers
                    if code == 0 and fc in (6, 16):
                        pdu = decoder.decode(pdu_bytes)
                        for i in sorted(em.ids):
                            if em.fault_of(i).kind in (FaultKind.GONE, FaultKind.DROP):
                                continue
                            if pdu is not None and not em.check_address(i, pdu_bytes):
                                with contextlib.suppress(Exception):
                                    await pdu.datastore_update(self.server.context, i)
                    return
                if code == 0:
                    code = em.check_address(dev, pdu_bytes)
                response: Any
                if code:
                    response = ExceptionResponse(fc, code, device_id=dev)
                else:
                    pdu = decoder.decode(pdu_bytes)
                    if pdu is None:
                        response = ExceptionResponse(fc, 3, device_id=dev)
                    else:
                        pdu.dev_id = dev
                        try:
                            response = await pdu.datastore_update(self.server.context, dev)
                        except Exception:  # a bug in the emulator must not look like silence
                            log.exception("device %d failed on a request", dev)
                            response = ExceptionResponse(fc, 4)
                self._reply(dev, response, t_ready, t_rx)

            def _reply(self, dev: int, response: Any, t_ready: float, t_rx: float) -> None:
                """Frame ``response`` (pymodbus's RTU framer), apply the line faults and send it when the line
                allows: not before ``t_ready`` (loop time), after its own characters on a paced line."""
                response.dev_id = dev
                packet = self.framer.buildFrame(response)
                fault = em.fault_of(dev) if dev != em.control_id else LineFault()
                if fault.kind == FaultKind.BAD_CRC and em._chance(fault.param):
                    bad = bytearray(packet)
                    bad[-1] ^= 0x5A
                    packet = bytes(bad)
                late = max(fault.param, 1) / 1000.0 if fault.kind == FaultKind.LATE else 0.0
                t_send = max(self.loop.time(), t_ready) + late
                if timing is not None:  # the answer's characters (their last one arrives then), then a silence
                    t_send += len(packet) * timing.char_s
                    self.line_free = t_send + timing.gap
                if t_send - self.loop.time() <= SPIN_S:  # due (nearly): on time without a timer's wake-up
                    while self.loop.time() < t_send:
                        pass
                    self._send_raw(packet)
                else:
                    self.loop.call_at(t_send, self._send_raw, packet)
                em.served += 1
                em.turnaround_us += (time.perf_counter() - t_rx) * 1e6

            def _send_raw(self, packet: bytes) -> None:
                if self.transport:
                    self.recv_buffer = b""  # (as ModbusProtocol.send)
                    _write_now(self.transport, packet)

            def callback_disconnected(self, exc: Exception | None) -> None:
                super().callback_disconnected(exc)
                disconnected()

        return Handler

    async def serve(
        self,
        *,
        serial: str | None = None,
        baud: int = 1_000_000,
        tcp: tuple[str, int] | None = None,
        stop: asyncio.Event | None = None,
        ready: Callable[[], None] | None = None,
        paced: bool = True,
        gap: float | None = None,
    ) -> None:
        """Serve until ``stop`` is set. ``paced``: each frame takes its character times (11 bits) at ``baud``
        and every frame ends with the silent gap (``gap`` s; default the spec's t3.5, 1.75 ms above 19200
        baud), so a master sees a real line's rate and latency; otherwise bytes pass at once (a pty's speed).
        On a serial port that goes away (pty removed, adapter unplugged) the emulator waits for it to come
        back and listens again."""
        from pymodbus.framer import FramerType
        from pymodbus.server import ModbusSerialServer, ModbusTcpServer

        logging.getLogger("pymodbus").setLevel(logging.CRITICAL)
        stop = stop or asyncio.Event()
        world_transport = await self._serve_world()
        tick = asyncio.ensure_future(self._tick(stop))
        lost = asyncio.Event()
        self.baud = baud
        timing = LineTiming(baud, gap_s=spec_gap(baud) if gap is None else gap) if paced else None
        handler = self.handler_class(lost.set, timing)
        devices = self.devices()
        announced = False
        try:
            while not stop.is_set():
                server: Any
                if tcp is not None:
                    server = ModbusTcpServer(devices, framer=FramerType.RTU, address=tcp)
                else:
                    assert serial is not None
                    server = ModbusSerialServer(
                        devices, framer=FramerType.RTU, port=serial, baudrate=baud, reconnect_delay=0
                    )
                server.callback_new_connection = lambda s=server: handler(s, None, None, None)
                lost.clear()
                ok = (serial is None or os.path.exists(serial)) and await server.listen()
                if not ok:
                    if tcp is not None:
                        raise OSError(f"cannot listen on {tcp[0]}:{tcp[1]}")
                    if not announced:
                        raise OSError(f"cannot open serial port {serial}")
                    await _wait_any(stop, None, 0.1)
                    continue
                if not announced:
                    announced = True
                    if ready is not None:
                        ready()
                else:
                    log.warning("serial port %s is back", serial)
                await _wait_any(stop, lost if tcp is None else None, None)
                server.close()
                if lost.is_set() and not stop.is_set():
                    log.warning("serial port %s lost; waiting for it to come back", serial)
                    await _wait_any(stop, None, 0.1)
        finally:
            tick.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await tick
            if world_transport is not None:
                world_transport.close()
            if self.ft_server is not None:
                self.ft_server.close()
            if self.world is not None:
                self.world.close()

    async def _serve_world(self) -> Any:
        """A world plant's wrist sensor (a Net F/T stream in a thread of its own) and its scenario socket (JSON
        datagrams, each answered, carried out in this loop between bus requests)."""
        world = self.world
        if world is None:
            return None
        from itech_arm.hardware.netft import NetFTEmulator

        host, port = self.ft_address or ("127.0.0.1", 0)
        self.ft_server = NetFTEmulator(
            self.desc.sensor, host=host, port=port, rate=self.ft_rate, wrench=lambda _t: world.wrench().tolist()
        ).start()
        em, w = self, world

        class Scenario(asyncio.DatagramProtocol):
            def connection_made(self, transport: Any) -> None:
                self.transport = transport

            def datagram_received(self, data: bytes, addr: Any) -> None:
                msg: Any = None
                try:
                    msg = json.loads(data.decode())
                    if not isinstance(msg, dict):
                        raise ValueError("a scenario command is a JSON object")
                    em.line.advance_to(em.now())
                    reply = w.command(msg, em.line.t)
                except Exception as exc:  # a bad command is answered, never the end of the emulator
                    reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
                if isinstance(msg, dict) and "id" in msg:  # the asker matches answers to its commands by it
                    reply["id"] = msg["id"]
                self.transport.sendto(json.dumps(reply).encode(), addr)

        loop = asyncio.get_running_loop()
        sh, sp = self.scenario_address or ("127.0.0.1", 0)
        transport, _ = await loop.create_datagram_endpoint(Scenario, local_addr=(sh, sp))
        self.scenario_port = int(transport.get_extra_info("sockname")[1])
        return transport

    async def _tick(self, stop: asyncio.Event) -> None:
        """Keep the emulated world moving when nobody talks to it (the watchdog must fire on time): the world is
        advanced whenever ``TICK_S`` passes without a drive's request having advanced it. Every request pushes
        that timer back (:meth:`_advance`), so a busy line costs no wake-ups of its own: on this VM a wake-up
        of the process costs more than the loop periods it runs (200 a second took 5% of a core)."""
        loop = asyncio.get_running_loop()

        def due() -> None:
            self._tick_timer = None
            self._advance()

        def advance() -> None:
            self.line.advance_to(self.now())
            if self._tick_timer is not None:
                self._tick_timer.cancel()  # (a cancelled timer wakes nobody: asyncio drops it)
            self._tick_timer = loop.call_later(TICK_S, due)

        self._advance = advance
        advance()
        try:
            await stop.wait()
        finally:
            if self._tick_timer is not None:
                self._tick_timer.cancel()
            self._advance = self._advance_now
            self._tick_timer = None

    def _advance_now(self) -> None:
        """Advance the world to now (the emulator's time)."""
        self.line.advance_to(self.now())


def _write_now(transport: Any, packet: bytes) -> None:
    """Hand ``packet`` to the serial port at once: pymodbus's serial transport queues every write and writes it
    from the event loop's next turn (an add_writer, an extra turn and two epoll changes per frame); when its
    queue is empty this writes the bytes to the descriptor directly and queues only what the port did not take.
    Any other transport (TCP: asyncio's own, which writes at once) is written as usual."""
    ser = getattr(transport, "sync_serial", None)
    if ser is None or getattr(transport, "intern_write_buffer", True):
        transport.write(packet)
        return
    try:
        n = os.write(ser.fileno(), packet)
    except (BlockingIOError, InterruptedError):
        n = 0
    except OSError:
        transport.write(packet)  # (the transport reports the lost port as it does)
        return
    if n < len(packet):
        transport.write(packet[n:])


def check_request(pdu: bytes) -> int:
    """The exception code a slave answers for a request PDU (function code and data) by the first two checks of
    the Modbus application protocol, 0 if it passes them: 01 for a function this drive does not implement
    (everything but 3, 4, 6, 16 and 23), 03 for a quantity outside its range or a byte count that does not
    match. Addresses are checked next, by the device (:meth:`DriverEmulator.check_address`).

    >>> [check_request(bytes.fromhex(h)) for h in ("0300500006", "0300500000", "03005000 7e", "14", "0500010000")]
    [0, 3, 3, 1, 1]
    """
    fc = pdu[0]
    if fc not in SUPPORTED_FCS:
        return 1
    n = len(pdu)
    if fc in (3, 4):
        return 0 if n == 5 and 1 <= _u16(pdu, 3, 1)[0] <= 125 else 3
    if fc == 6:
        return 0 if n == 5 else 3
    if fc == 16:
        if n < 6:
            return 3
        count, bc = _u16(pdu, 3, 1)[0], pdu[5]
        return 0 if 1 <= count <= 123 and bc == 2 * count and n == 6 + bc else 3
    if n < 10:
        return 3
    rc, wc, bc = _u16(pdu, 3, 1)[0], _u16(pdu, 7, 1)[0], pdu[9]
    return 0 if 1 <= rc <= 125 and 1 <= wc <= 121 and bc == 2 * wc and n == 10 + bc else 3


def _u16(data: bytes, offset: int, n: int) -> tuple[int, ...]:
    return struct.unpack_from(f">{n}H", data, offset)


def _u32(v: int) -> list[int]:
    v = max(0, min(int(v), 0xFFFFFFFF))
    return [v >> 16, v & 0xFFFF]


async def _wait_any(stop: asyncio.Event, other: asyncio.Event | None, timeout: float | None) -> None:
    waits = [asyncio.ensure_future(stop.wait())]
    if other is not None:
        waits.append(asyncio.ensure_future(other.wait()))
    _done, pending = await asyncio.wait(waits, timeout=timeout, return_when=asyncio.FIRST_COMPLETED)
    for p in pending:
        p.cancel()


def run_driver_sim(
    desc: ArmDescription,
    *,
    serial: str | None,
    baud: int,
    tcp: tuple[str, int] | None,
    announce: Callable[[str], None] | None = None,
    paced: bool = True,
    gap: float | None = None,
    **kwargs: Any,
) -> None:
    """Run the emulator in the foreground until SIGINT or SIGTERM (the ``driver-sim`` command)."""
    if (serial is None) == (tcp is None):
        raise ValueError("the emulator needs exactly one of a serial port or a TCP address")
    if serial is not None and not os.path.exists(serial) and "://" not in serial:
        raise FileNotFoundError(f"serial port {serial} does not exist")
    if gap is not None and not 0 <= gap <= 1:
        raise ValueError(f"the silent gap must be within 0..1 s, got {gap:g}")

    async def main() -> None:
        em = DriverEmulator(desc, **kwargs)
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        where = serial if serial is not None else f"tcp {tcp[0]}:{tcp[1]}" if tcp else ""
        ids = ",".join(str(i) for i in sorted(em.ids))

        g = spec_gap(baud) if gap is None else gap
        line = f"paced at {baud} baud, gap {g * 1e3:g} ms" if paced else "instant (unpaced)"

        def ready() -> None:
            if announce is not None:
                world = ""
                if em.world is not None:
                    fh, fp = em.ft_server.host, em.ft_server.port
                    world = f"; wrist sensor udp://{fh}:{fp}; scenario udp://127.0.0.1:{em.scenario_port}"
                announce(
                    f"driver-sim: drives {ids} on {where}, {line} (control device {em.control_id or 'off'}){world}"
                )

        await em.serve(serial=serial, baud=baud, tcp=tcp, stop=stop, ready=ready, paced=paced, gap=gap)

    asyncio.run(main())
