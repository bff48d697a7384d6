"""Shared helpers of the hardware tests: a pty pair with the driver emulator on one end and mdport on the other,
all real processes, torn down at the end.

The emulator runs ``--instant`` unless a test asks for the paced line (the line's pacing has tests of its own),
its drive loops at 500 Hz (``--rate``; a later ``--rate`` in ``sim_args`` wins);
mdport runs with its write policy on unless ``maintenance`` (the tests that inject faults through the emulator's
control device need it, as a commissioning engineer would)."""

from __future__ import annotations

import shutil
import socket
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

from itech_arm.hardware.client import MdportClient
from itech_arm.hardware.emulator import CONTROL_ID, FaultKind, fault_registers
from itech_arm.hardware.procs import Daemon, SocatPair

needs_socat = pytest.mark.skipif(shutil.which("socat") is None, reason="socat not installed")
needs_mbpoll = pytest.mark.skipif(shutil.which("mbpoll") is None, reason="mbpoll not installed")


@dataclass
class Line:
    pty: SocatPair
    sim: Daemon
    md: Daemon | None
    endpoint: str
    directory: Path

    def client(self, **kwargs: object) -> MdportClient:
        return MdportClient(self.endpoint, **kwargs)  # type: ignore[arg-type]


@contextmanager
def line(
    directory: Path,
    *,
    sim_args: tuple[str, ...] = (),
    md_args: tuple[str, ...] = ("--timeout", "0.1", "--retries", "0", "--quiet", "0.02"),
    with_mdport: bool = True,
    maintenance: bool = False,
    paced: bool = False,
) -> Iterator[Line]:
    directory.mkdir(parents=True, exist_ok=True)
    directory.chmod(0o700)
    endpoint = f"ipc://{directory}/mdport.ipc"
    # the drives' loops at 500 Hz: half the emulator's CPU of the default 1 kHz, on a machine the tests share
    sim_extra = ("--rate", "500") + (() if paced else ("--instant",))
    md_extra = ("--maintenance",) if maintenance else ()
    with ExitStack() as stack:
        pty = stack.enter_context(SocatPair(directory))
        sim = stack.enter_context(Daemon.driver_sim(pty.a, *sim_extra, *sim_args))
        md = stack.enter_context(Daemon.mdport(pty.b, endpoint, *md_extra, *md_args)) if with_mdport else None
        yield Line(pty, sim, md, endpoint, directory)


def set_fault(c: MdportClient, drive: int, kind: FaultKind, param: int = 0) -> None:
    addr, values = fault_registers(drive, kind, param)
    c.write_registers(CONTROL_ID, addr, values)


def wait_for(cond: Callable[[], bool], timeout: float = 10.0, every: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(every)
    return cond()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
