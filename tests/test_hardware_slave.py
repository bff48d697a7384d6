"""The emulated drive as a Modbus slave, frame by frame over a real pty (pyserial on the master's end), against
the Modbus application protocol and the serial-line spec: exception codes, the order of checks, FC23 checked
whole, silence where a real line is silent, resynchronisation after noise, and a line paced at its baud."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import serial
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hw_fixtures import Line, line, needs_socat
from itech_arm.hardware import registers as regmap
from itech_arm.hardware.emulator import SUPPORTED_FCS
from itech_arm.hardware.rtu import LineTiming, check, frame, request_bytes, response_bytes, spec_gap

pytestmark = needs_socat
R = regmap.REGISTERS
TV = R["target_velocity"].address


class Master:
    """The master's end of the pty: raw frames out, whatever comes back in."""

    def __init__(self, port: str) -> None:
        self.ser = serial.serial_for_url(port, baudrate=1_000_000, timeout=0)

    def ask(self, body: bytes, expect: int | None = None, wait: float = 0.3) -> bytes:
        """Send ``body`` with its CRC; the answer (``expect`` bytes, or whatever arrives within ``wait``)."""
        self.ser.reset_input_buffer()
        self.ser.write(frame(body))
        out = b""
        end = time.monotonic() + wait
        while time.monotonic() < end and (expect is None or len(out) < expect):
            out += self.ser.read(256)
            time.sleep(0.0005)
        return out

    def raw(self, data: bytes) -> None:
        self.ser.write(data)


@pytest.fixture(scope="module")
def ln(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Line]:
    with line(tmp_path_factory.mktemp("slave"), sim_args=("--rate", "100"), with_mdport=False) as lnx:
        yield lnx


@pytest.fixture(scope="module")
def m(ln: Line) -> Iterator[Master]:
    mm = Master(ln.pty.b)
    yield mm
    mm.ser.close()


def exception(dev: int, fc: int, code: int) -> bytes:
    return frame(bytes([dev, fc | 0x80, code]))


def test_every_unimplemented_function_answers_exception_01(m: Master) -> None:
    for fc in range(1, 128):
        if fc in SUPPORTED_FCS:
            continue
        body = bytes([2, fc, 0, 0x10, 0, 1])  # the 0x41, 0x5A, 0x7F, 24, 20, 1, 2, 5, 15, 22 among them
        assert m.ask(body, 5) == exception(2, fc, 1), f"function {fc}"


def test_quantities_addresses_and_values_in_the_spec_order(m: Master) -> None:
    cases = [
        (bytes.fromhex("0203005000 00"), exception(2, 3, 3)),  # FC3 count 0
        (bytes.fromhex("020300500 07e".replace(" ", "")), exception(2, 3, 3)),  # FC3 count 126
        (bytes.fromhex("020300030000"), exception(2, 3, 3)),  # count checked before the (bad) address
        (bytes.fromhex("020300030001"), exception(2, 3, 2)),  # a gap in the map
        (bytes.fromhex("020400030001"), exception(2, 4, 2)),  # FC4 reads the same map
        (bytes.fromhex("020600500001"), exception(2, 6, 2)),  # statusword is read-only
        (bytes.fromhex("020600130fa0"), exception(2, 6, 3)),  # current_limit 4 A... is fine; 0x0fa0 = 4000 mA
        (bytes.fromhex("0210004300020400"), exception(2, 16, 3)),  # byte count 4, 1 value byte: malformed
        (bytes.fromhex("02100043007c" + "f8" + "00" * 248), exception(2, 16, 3)),  # 124 registers
        (bytes.fromhex("021700500006004000010300"), exception(2, 23, 3)),  # byte count 3 for 1 register
    ]
    for body, want in cases:
        got = m.ask(body, len(want))
        if body.hex() == "020600130fa0":
            assert got == frame(body)  # 4 A is within the board's 5 A: an echo, as FC6 answers
            continue
        assert got == want, (body.hex(), got.hex())
    assert m.ask(bytes.fromhex("020600131770"), 5) == exception(2, 6, 3)  # 6 A: illegal data value
    assert m.ask(bytes.fromhex("020600131388"), 8) == frame(bytes.fromhex("020600131388"))  # restore 5 A


def test_fc23_is_checked_whole_before_any_write(m: Master) -> None:
    assert m.ask(bytes([3, 16, 0, TV, 0, 2, 4, 0, 0, 0, 0]), 8)[:2] == b"\x03\x10"  # target_velocity := 0
    bad_read = bytes([3, 23, 0, 0x03, 0, 1, 0, TV, 0, 2, 4, 0x12, 0x34, 0x56, 0x78])  # read a gap, write tv
    assert m.ask(bad_read, 5) == exception(3, 23, 2)
    bad_write = bytes([3, 23, 0, 0x50, 0, 6, 0, 0x50, 0, 1, 2, 0, 1])  # read fine, write the read-only statusword
    assert m.ask(bad_write, 5) == exception(3, 23, 2)
    got = m.ask(bytes([3, 3, 0, TV, 0, 2]), 9)
    assert got[3:7] == b"\x00\x00\x00\x00", got.hex()  # the write of the refused FC23 did not happen
    good = bytes([3, 23, 0, TV, 0, 2, 0, TV, 0, 2, 4, 0x12, 0x34, 0x56, 0x78])
    assert m.ask(good, 9) == frame(bytes([3, 23, 4, 0x12, 0x34, 0x56, 0x78]))  # written, then read


def test_silence_where_a_real_line_is_silent(m: Master) -> None:
    assert m.ask(bytes.fromhex("090300000001"), None, 0.15) == b""  # nobody has id 9 (pymodbus would say 04)
    assert m.ask(bytes.fromhex("000600300008"), None, 0.15) == b""  # a broadcast is executed, never answered
    assert m.ask(bytes.fromhex("0103000000"), 5) == exception(1, 3, 3)  # CRC fine, PDU one byte short: 03
    m.ser.reset_input_buffer()
    m.raw(bytes.fromhex("01030000"))  # truncated, no CRC: not a frame, no answer
    time.sleep(0.1)
    assert m.ser.read(256) == b""
    body = bytearray(frame(bytes.fromhex("010300000001")))
    body[-1] ^= 0xFF
    m.ser.reset_input_buffer()
    m.raw(bytes(body))  # a bad CRC: ignored
    time.sleep(0.1)
    assert m.ser.read(256) == b""
    assert m.ask(bytes.fromhex("808100000001"), None, 0.15) == b""  # 0x81 is no function code at all


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(min_size=1, max_size=40))
def test_noise_then_silence_then_requests_are_answered(m: Master, noise: bytes) -> None:
    """After line noise or a truncated frame, the silent gap resynchronises: the next valid requests are both
    answered (the issue saw the next two ignored)."""
    m.ser.reset_input_buffer()
    m.raw(noise)
    time.sleep(0.01)  # much more than t3.5
    for dev in (1, 2):
        got = m.ask(bytes([dev, 3, 0, 2, 0, 1]), 7)
        assert got == frame(bytes([dev, 3, 2, 0, dev])), (noise.hex(), dev, got.hex())


def test_two_frames_in_one_write_are_both_served(m: Master) -> None:
    m.ser.reset_input_buffer()
    m.raw(frame(bytes.fromhex("000600300008")) + frame(bytes.fromhex("040300020001")))  # a broadcast, then a read
    out = b""
    end = time.monotonic() + 0.3
    while time.monotonic() < end and len(out) < 7:
        out += m.ser.read(64)
    assert out == frame(bytes.fromhex("0403020004"))


@pytest.mark.parametrize("baud", [9600, 115200, 1_000_000])
def test_the_paced_line_takes_the_time_a_real_one_takes(tmp_path_factory: pytest.TempPathFactory, baud: int) -> None:
    """Paced (the default): each frame takes its 11-bit characters at the baud, and the silent gap t3.5 before
    the answer (3.5 characters, 1.75 ms above 19200 baud). A transaction is never faster than that."""
    req = bytes([2, 23, 0, 0x50, 0, 6, 0, 0x40, 0, 6, 12]) + bytes(12)
    timing = LineTiming(baud, gap_s=spec_gap(baud))
    floor = (request_bytes(23, 6, 6) + response_bytes(23, 6)) * timing.char_s + timing.gap  # write to answer
    with line(
        tmp_path_factory.mktemp(f"paced{baud}"), sim_args=("--baud", str(baud)), with_mdport=False, paced=True
    ) as lx:
        mm = Master(lx.pty.b)
        try:
            times = []
            for _ in range(15):
                t0 = time.perf_counter()
                got = mm.ask(req, 17, 2.0)
                times.append(time.perf_counter() - t0)
                assert check(got) and got[:3] == bytes([2, 23, 12])
                time.sleep(timing.gap)
        finally:
            mm.ser.close()
    assert min(times) >= floor * 0.98, (min(times), floor)
    print(
        f"\n{baud} baud: FC23 write 6 + read 6 answered after {min(times) * 1e3:.2f} ms (line floor {floor * 1e3:.2f})"
    )
