"""Debian's mbpoll (libmodbus) as the master against the driver emulator on a socat pty, the line paced at
115200 baud: our RTU framing, the exception codes, silence for absent ids and the bad-CRC fault, checked by code
we did not write."""

from __future__ import annotations

import re
import subprocess
from collections.abc import Iterator

import pytest

from hw_fixtures import Line, line, needs_mbpoll, needs_socat
from itech_arm.hardware import registers as regmap
from itech_arm.model import load_description

pytestmark = [needs_socat, needs_mbpoll]
R = regmap.REGISTERS


@pytest.fixture(scope="module")
def ln(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Line]:
    with line(
        tmp_path_factory.mktemp("mbpoll"),
        sim_args=("--baud", "115200", "--fault", "5:crc"),
        with_mdport=False,
        paced=True,
    ) as lnx:
        yield lnx


def mbpoll(ln: Line, device: int, *args: str, write: int | None = None) -> tuple[int, str]:
    """Run mbpoll once: 0-based addresses, 115200 8N1, 0.5 s timeout; with ``write``, write that value."""
    cmd = ["mbpoll", "-m", "rtu", "-b", "115200", "-P", "none", "-a", str(device), "-0", "-1", "-o", "0.5", *args]
    cmd.append(ln.pty.b)
    if write is not None:
        cmd.append(str(write))
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    return p.returncode, p.stdout + p.stderr


def values(out: str) -> dict[int, int]:
    return {int(a): int(v) for a, v in re.findall(r"^\[(\d+)\]:\s+(-?\d+)", out, re.M)}


def test_mbpoll_reads_identity(ln: Line) -> None:
    for d in (1, 2, 6):
        code, out = mbpoll(ln, d, "-t", "4", "-r", "0", "-c", "3")
        assert code == 0, out
        assert values(out) == {0: regmap.DEVICE_TYPE, 1: 0x0103, 2: d}


def test_mbpoll_writes_and_reads_back(ln: Line) -> None:
    a = R["profile_time"].address
    code, out = mbpoll(ln, 3, "-t", "4", "-r", str(a), write=4321)
    assert code == 0 and "Written 1 references" in out, out
    code, out = mbpoll(ln, 3, "-t", "4", "-r", str(a), "-c", "1")
    assert values(out) == {a: 4321}


def test_mbpoll_reads_a_32_bit_position_high_word_first(ln: Line) -> None:
    desc = load_description()
    s = regmap.JointScaling.from_actuator(desc.joints[2].actuator)
    a = R["position_actual"].address
    code, out = mbpoll(ln, 3, "-t", "4:int", "-B", "-r", str(a), "-c", "1")
    assert code == 0, out
    assert values(out) == {a: s.position_to_raw(desc.home[2])}  # the emulator boots homed


def test_mbpoll_sees_exceptions_silence_and_bad_crc(ln: Line) -> None:
    code, out = mbpoll(ln, 2, "-t", "4", "-r", str(R["statusword"].address), write=1)
    assert code != 0 and "Illegal data address" in out
    code, out = mbpoll(ln, 2, "-t", "4", "-r", "3", "-c", "1")  # a gap in the map
    assert code != 0 and "Illegal data address" in out
    code, out = mbpoll(ln, 9, "-t", "4", "-r", "0", "-c", "1")  # nobody has id 9: no reply at all
    assert code != 0 and "timed out" in out
    code, out = mbpoll(ln, 5, "-t", "4", "-r", "0", "-c", "1")  # drive 5 garbles its CRC
    assert code != 0 and "CRC" in out, out


def test_mbpoll_sees_illegal_function_and_illegal_value(ln: Line) -> None:
    for table in ("0", "1"):  # coils (FC1) and discrete inputs (FC2): a Keler drive has neither
        code, out = mbpoll(ln, 2, "-t", table, "-r", "0", "-c", "1")
        assert code != 0 and "Illegal function" in out, out
    code, out = mbpoll(ln, 2, "-t", "0", "-r", "0", write=1)  # FC5 write coil
    assert code != 0 and "Illegal function" in out, out
    code, out = mbpoll(ln, 2, "-t", "4", "-r", str(R["current_limit"].address), write=9000)  # 9 A > 5 A
    assert code != 0 and "Illegal data value" in out, out
    code, out = mbpoll(ln, 2, "-t", "4", "-r", "0", "-c", "3")  # and the drive still answers
    assert code == 0 and values(out) == {0: regmap.DEVICE_TYPE, 1: 0x0103, 2: 2}
