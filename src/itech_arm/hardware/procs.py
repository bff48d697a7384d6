"""Real transports for tests, benchmarks and demos: socat pseudo-terminal pairs and the daemons as processes.

::

    with SocatPair(tmp) as pty, Daemon.driver_sim(pty.a) as sim, Daemon.mdport(pty.b, endpoint) as md:
        ...

Every process is started in its own process group and stopped with SIGTERM (SIGKILL after a grace period), so
nothing outlives the ``with`` block. :meth:`SocatPair.unplug` and :meth:`SocatPair.replug` remove and recreate the
pair under the same names, which is what unplugging and replugging a USB-RS485 adapter looks like to the programs
holding them.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path


def have_socat() -> bool:
    return shutil.which("socat") is not None


def _raise_priority(nice: int) -> None:
    """In the child, before exec: set its nice value to ``nice`` (unless 0) where allowed (root, or CAP_SYS_NICE);
    elsewhere it keeps the parent's priority. Linux also sends it SIGTERM when its parent dies (even by SIGKILL),
    so a rig never outlives the program that started it."""
    if nice:
        with contextlib.suppress(OSError):
            os.setpriority(os.PRIO_PROCESS, 0, nice)  # absolute: a parent raised for its control loop adds nothing
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _stop(proc: subprocess.Popen[bytes], grace: float = 5.0) -> int:
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(grace)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(grace)
    return int(proc.returncode)


CONTROL_NICE = -5  # a control loop's priority where it may be raised: above the PC's other work, below the rig's


def raise_priority(nice: int = CONTROL_NICE) -> Callable[[], None]:
    """Run this process's threads at nice ``nice`` where allowed (root, or CAP_SYS_NICE; Linux keeps a nice value
    per thread, and new threads inherit their creator's), as a real installation runs its control loop above the
    PC's other work (libfranka asks for a real-time scheduler). Returns what restores the values before; where
    the priority cannot be raised, nothing changes."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    before: list[tuple[int, int]] = []
    for tid in tids:
        with contextlib.suppress(OSError):
            old = os.getpriority(os.PRIO_PROCESS, tid)
            if old > nice:
                os.setpriority(os.PRIO_PROCESS, tid, nice)
                before.append((tid, old))

    def restore() -> None:
        try:  # only threads still ours (a thread id may be reused by another process once its thread ended)
            ours = {int(t) for t in os.listdir("/proc/self/task")}
        except OSError:
            ours = {tid for tid, _ in before}
        for tid, old in before:
            if tid in ours:
                with contextlib.suppress(OSError):
                    os.setpriority(os.PRIO_PROCESS, tid, old)

    return restore


class SocatPair:
    """A pseudo-terminal pair made by socat: bytes written to ``a`` come out of ``b`` and back."""

    def __init__(self, directory: str | Path, name: str = "tty", *, nice: int = 0) -> None:
        if not have_socat():
            raise OSError("socat is not installed (apt-get install socat)")
        d = Path(directory)
        self.a = str(d / f"{name}A")
        self.b = str(d / f"{name}B")
        self.nice = nice
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, timeout: float = 5.0) -> SocatPair:
        for p in (self.a, self.b):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(p)
        self.proc = subprocess.Popen(
            ["socat", f"pty,raw,echo=0,link={self.a}", f"pty,raw,echo=0,link={self.b}"],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
            preexec_fn=lambda: _raise_priority(self.nice),
        )
        deadline = time.monotonic() + timeout
        while not (os.path.exists(self.a) and os.path.exists(self.b)):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise OSError("socat did not create the pty pair")
            time.sleep(0.01)
        return self

    def stop(self) -> None:
        if self.proc is not None:
            _stop(self.proc)
            self.proc = None
        for p in (self.a, self.b):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(p)

    def unplug(self) -> None:
        """Remove the pair (socat exits, both names disappear)."""
        self.stop()

    def replug(self) -> None:
        """Create the pair again under the same names."""
        self.start()

    def __enter__(self) -> SocatPair:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class Daemon:
    """An ``itech-arm`` command running in the background; ready once it printed its first line.

    Its stdout and stderr are collected in :attr:`output` (read by a thread, so the pipe never fills). ``cpu``
    pins it to those CPUs; ``nice`` (negative: a higher priority, where the user may raise it) sets its nice value.
    """

    def __init__(
        self, argv: Sequence[str], *, ready_timeout: float = 30.0, cpu: set[int] | None = None, nice: int = 0
    ) -> None:
        self.argv = [sys.executable, "-m", "itech_arm.cli.main", *argv]
        self.ready_timeout = ready_timeout
        self.cpu = cpu
        self.nice = nice
        self.proc: subprocess.Popen[bytes] | None = None
        self.lines: list[str] = []
        self._ready = threading.Event()
        self._reader: threading.Thread | None = None

    @staticmethod
    def driver_sim(port: str, *extra: str, **kwargs: object) -> Daemon:
        return Daemon(["driver-sim", "--serial", port, *extra], **kwargs)  # type: ignore[arg-type]

    @staticmethod
    def mdport(port: str, endpoint: str, *extra: str, **kwargs: object) -> Daemon:
        return Daemon(["mdport", "--serial", port, "--bind", endpoint, *extra], **kwargs)  # type: ignore[arg-type]

    @property
    def output(self) -> str:
        return "\n".join(self.lines)

    def _read(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for raw in self.proc.stdout:
            self.lines.append(raw.decode(errors="replace").rstrip("\n"))
            self._ready.set()
        self._ready.set()

    def start(self) -> Daemon:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        cpu, nice = self.cpu, self.nice

        def pin() -> None:
            if cpu:
                os.sched_setaffinity(0, cpu)
            _raise_priority(nice)

        self.proc = subprocess.Popen(
            self.argv,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env=env,
            preexec_fn=pin,  # only sets the CPU affinity, the priority and the end with the parent
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        if not self._ready.wait(self.ready_timeout) or self.proc.poll() is not None:
            out = self.output
            self.stop()
            raise OSError(f"{' '.join(self.argv[3:5])} did not start: {out[-2000:]}")
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def signal(self, sig: int) -> None:
        assert self.proc is not None
        os.killpg(self.proc.pid, sig)

    def stop(self, grace: float = 5.0) -> int:
        """SIGTERM (SIGKILL after ``grace`` s); returns the exit code."""
        if self.proc is None:
            return 0
        code = _stop(self.proc, grace)
        if self._reader is not None:
            self._reader.join(1.0)
        return code

    def __enter__(self) -> Daemon:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
