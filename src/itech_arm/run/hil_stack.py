"""The hardware-in-the-loop stack, started and stopped by the program that uses it (``--backend hil``).

:class:`HilStack` brings up what a bench with the real electronics has, with the arm and its world simulated:

* a socat pseudo-terminal pair: the RS485 line;
* ``itech-arm driver-sim --plant scene`` on one end: the six Keler drives (the emulated firmware) moving the full
  MuJoCo scene (pen, plate and its motion, contact, the virtual operator), its wrist sensor a Net F/T RDT stream
  over UDP, the line paced as a real one at ``baud`` (every frame its 11-bit characters and the silent gap);
* ``itech-arm mdport`` on the other end: the gatekeeper every client talks to.

The drives are commissioned with a ``watchdog_ms`` watchdog (their flash file; default 500 ms: the factory 200 ms
is tight for a PC that runs the arm's whole world besides the controller; the robot accepts up to 50 control
periods, at least 250 ms, so 500 ms serves control rates up to 100 Hz). Their loops run at ``drive_rate``
(default 500 Hz, the plant's period; the scene's physics keeps its own 1 ms step inside it): half the
emulator's work of 1 kHz, which a 2-core PC that also runs the controller and mdport needs. Every process is
stopped when the stack closes, on Ctrl-C and on failure (and, on Linux, when the program that started them dies).
A task reaches the plant's scenario socket through :meth:`HilStack.ask` (:mod:`itech_arm.run.hil_plant` lists the
commands).
"""

from __future__ import annotations

import contextlib
import json
import re
import shutil
import socket
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

RIG_NICE = -10  # the rig's processes stand in for hardware that is never descheduled: above the task, where allowed


@dataclass(frozen=True)
class HilLine:
    """How the stack's line and drives are set up: ``baud``, the silent gap (``gap_ms``; None: the spec's t3.5,
    1.75 ms above 19200 baud), the drives' loop rate (Hz; the plant's physics period), their watchdog (ms) and the
    simulated arm (``truth``: a description file; None: the shipped arm).

    >>> HilLine().describe()
    'emulated drives on a pty at 1000000 baud, gap t3.5 (1.75 ms), drive loops 500 Hz, watchdog 500 ms'
    """

    baud: int = 1_000_000
    gap_ms: float | None = None
    drive_rate: float = 500.0
    watchdog_ms: int = 500
    truth: str | None = None

    def __post_init__(self) -> None:
        if not 1200 <= self.baud <= 12_000_000:
            raise ValueError(f"the line's baud must be 1200..12000000, got {self.baud}")
        if self.gap_ms is not None and not 0.0 <= self.gap_ms <= 100.0:
            raise ValueError(f"the line's silent gap must be 0..100 ms, got {self.gap_ms:g}")
        if not 100.0 <= self.drive_rate <= 10_000.0:
            raise ValueError(f"the drives' loop rate must be 100..10000 Hz, got {self.drive_rate:g}")
        if not 50 <= self.watchdog_ms <= 10_000:
            raise ValueError(f"the drives' watchdog must be 50..10000 ms, got {self.watchdog_ms}")

    def describe(self) -> str:
        from itech_arm.hardware.rtu import spec_gap

        gap = f"t3.5 ({spec_gap(self.baud) * 1e3:.3g} ms)" if self.gap_ms is None else f"{self.gap_ms:g} ms"
        return (
            f"emulated drives on a pty at {self.baud} baud, gap {gap}, drive loops {self.drive_rate:g} Hz, "
            f"watchdog {self.watchdog_ms} ms"
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "baud": self.baud,
            "gap_ms": self.gap_ms,
            "drive_rate": self.drive_rate,
            "watchdog_ms": self.watchdog_ms,
            "truth": self.truth,
        }


class HilStack:
    """The stack of the module docstring for ``line``; started by :meth:`start` (or ``with``), or on first use
    by :meth:`ensure`. ``endpoint`` (mdport), ``ft`` (the Net F/T's ``udp://`` address) and ``directory`` (its
    files: the line, the flash, the truth logs) are set once it runs."""

    def __init__(self, line: HilLine | None = None, directory: str | Path | None = None) -> None:
        self.line = line or HilLine()
        self._given = Path(directory) if directory is not None else None
        self.directory: Path | None = None
        self.endpoint = ""
        self.ft = ""
        self.scenario: tuple[str, int] | None = None
        self.started_s = 0.0  # wall time the stack took to come up
        self._stack: contextlib.ExitStack | None = None
        self._sock: socket.socket | None = None
        self._daemons: dict[str, Any] = {}
        self._runs = 0
        self._asked = 0

    @property
    def running(self) -> bool:
        return self._stack is not None

    def ensure(self) -> HilStack:
        """Start the stack unless it runs."""
        return self if self.running else self.start()

    def start(self) -> HilStack:
        """Bring up the pty pair, the drives with the scene and mdport; raise (everything stopped) if one fails."""
        from itech_arm.hardware.procs import Daemon, SocatPair

        if self.running:
            return self
        t0 = time.perf_counter()
        stack = contextlib.ExitStack()
        try:
            if self._given is not None:
                d = self._given
                d.mkdir(parents=True, exist_ok=True)
            else:
                d = Path(tempfile.mkdtemp(prefix="itech-hil-"))
                stack.callback(shutil.rmtree, d, True)
            d.chmod(0o700)  # mdport's socket lives here: private
            flash = d / "flash.json"
            flash.write_text(json.dumps({str(i): {"watchdog_timeout": self.line.watchdog_ms} for i in range(1, 7)}))
            pty = stack.enter_context(SocatPair(d, "hil", nice=RIG_NICE))
            args = ["--plant", "scene", "--paced", "--baud", str(self.line.baud), "--flash", str(flash)]
            args += ["--rate", f"{self.line.drive_rate:g}"]
            if self.line.gap_ms is not None:
                args += ["--gap-ms", f"{self.line.gap_ms:g}"]
            if self.line.truth is not None:
                args += ["--arm", self.line.truth]
            sim = stack.enter_context(Daemon.driver_sim(pty.a, *args, nice=RIG_NICE, ready_timeout=60.0))
            deadline = time.monotonic() + 10.0
            while not any("scenario udp://" in x for x in sim.lines) and time.monotonic() < deadline and sim.alive():
                time.sleep(0.02)
            announce = next((x for x in sim.lines if "scenario udp://" in x), "\n".join(sim.lines[-3:]))
            ft = re.search(r"wrist sensor (udp://[\d.]+:\d+)", announce)
            sc = re.search(r"scenario udp://([\d.]+):(\d+)", announce)
            if ft is None or sc is None:
                raise OSError(f"driver-sim did not announce its wrist sensor and scenario socket: {announce!r}")
            endpoint = f"ipc://{d}/mdport.ipc"
            md = stack.enter_context(Daemon.mdport(pty.b, endpoint, "--timeout", "0.1", nice=RIG_NICE))
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            stack.callback(sock.close)
        except BaseException:
            stack.close()
            raise
        self._stack, self._sock, self.directory = stack, sock, d
        self._daemons = {"driver-sim": sim, "mdport": md}
        self.endpoint, self.ft, self.scenario = endpoint, ft.group(1), (sc.group(1), int(sc.group(2)))
        self.started_s = time.perf_counter() - t0
        return self

    def ask(self, message: dict[str, Any], timeout: float = 10.0) -> dict[str, Any]:
        """Send a scenario command to the (running) plant and return its answer, matched to the command by its
        ``id`` (a late answer to an earlier command is dropped); an error answer raises ValueError."""
        if self._sock is None or self.scenario is None:
            raise OSError("the hardware-in-the-loop stack is not running")
        self._asked += 1
        ident = self._asked
        self._sock.sendto(json.dumps({**message, "id": ident}).encode(), self.scenario)
        deadline = time.monotonic() + timeout
        what = message.get("cmd")
        while True:
            self._sock.settimeout(max(deadline - time.monotonic(), 1e-3))
            try:
                reply: dict[str, Any] = json.loads(self._sock.recv(1 << 20).decode())
            except TimeoutError as exc:
                raise OSError(f"the hardware-in-the-loop plant did not answer {what!r} in {timeout:g} s") from exc
            if reply.get("id") == ident:
                break
        if not reply.get("ok"):
            raise ValueError(f"the hardware-in-the-loop plant refused {message.get('cmd')!r}: {reply.get('error')}")
        return reply

    def probe(self, seconds: float = 1.5) -> float:
        """How many full control cycles per second the line carries (the robot holding the arm as fast as it
        can cycle, for ``seconds``): what a task's control rate must stay below."""
        from itech_arm.arm import Arm
        from itech_arm.hardware import open_robot
        from itech_arm.hardware.robot import carried_rate

        self.ensure()
        arm = Arm.from_file(self.line.truth) if self.line.truth is not None else Arm.default()
        # as the tasks do, in the cycle of one exchange a tick: the line's full cycles (a task's read-write
        # cycle takes two exchanges, and is used where they fit its period)
        r = open_robot(self.endpoint, arm, dt=0.001, watchdog=self.line.watchdog_ms / 1e3, cycle="fc23")
        try:
            return carried_rate(r, seconds)[0]
        finally:
            r.close()

    def output(self, name: str) -> list[str]:
        """What the stack's ``driver-sim`` or ``mdport`` printed so far (its lines)."""
        d = self._daemons.get(name)
        return list(d.lines) if d is not None else []

    def truth_file(self, name: str) -> Path:
        """A fresh path in the stack's directory for a run's truth log (``name``: what the run is); the stack is
        started if it does not run yet."""
        self.ensure()
        assert self.directory is not None
        self._runs += 1
        return self.directory / f"truth-{self._runs:02d}-{re.sub(r'[^A-Za-z0-9_.-]', '_', name)}.npz"

    def close(self) -> None:
        """Stop every process the stack started (idempotent)."""
        stack, self._stack, self._sock = self._stack, None, None
        if stack is not None:
            stack.close()

    def __enter__(self) -> HilStack:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
