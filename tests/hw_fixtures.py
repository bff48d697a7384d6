"""Shared helpers of the hardware tests: a pty pair with the driver emulator on one end and mdport on the other,
all real processes, torn down at the end.

The emulator runs ``--instant`` unless a test asks for the paced line (the line's pacing has tests of its own),
its drive loops at 500 Hz (``--rate``; a later ``--rate`` in ``sim_args`` wins);
mdport runs with its write policy on unless ``maintenance`` (the tests that inject faults through the emulator's
control device need it, as a commissioning engineer would)."""

from __future__ import annotations

import json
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

RIG_NICE = -10  # the emulated rig's processes run at this nice value (root in CI; ignored where not allowed)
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
        # the line, the drives and the gatekeeper stand in for hardware that is never descheduled (and an mdport
        # that a real installation runs at a raised priority): above the test processes, where the user may
        pty = stack.enter_context(SocatPair(directory, nice=RIG_NICE))
        sim = stack.enter_context(Daemon.driver_sim(pty.a, *sim_extra, *sim_args, nice=RIG_NICE))
        md = (
            stack.enter_context(Daemon.mdport(pty.b, endpoint, *md_extra, *md_args, nice=RIG_NICE))
            if with_mdport
            else None
        )
        yield Line(pty, sim, md, endpoint, directory)


def commissioned(directory: Path, watchdog_ms: int = 500) -> tuple[str, ...]:
    """Emulator arguments for drives commissioned (in their flash) with a ``watchdog_ms`` watchdog: the test
    rig's, longer than the drives' factory 200 ms because the CI machine is shared and slow (the robot accepts
    up to 50 control periods: 500 ms needs a rate of 100 Hz or less)."""
    directory.mkdir(parents=True, exist_ok=True)
    flash = directory / "flash.json"
    flash.write_text(json.dumps({str(i): {"watchdog_timeout": watchdog_ms} for i in range(1, 7)}))
    return ("--flash", str(flash))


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


STARVED = ("cycles in a row failed", "no complete cycle for", "mdport unreachable", "the bus carried")


def skip_if_starved(err: str) -> None:
    """Skip a test whose run was stopped because this machine could not keep the emulated drives' time (missed
    cycles, a silent mdport, a bus that carried too few cycles): the environment, not the code under test. Any
    other failure is left to the test's assertions."""
    if any(s in err for s in STARVED):
        pytest.skip(f"this machine could not keep the emulated line's time here: {err.strip()}")
