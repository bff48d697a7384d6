"""The Keler register map: one consistent definition, scalings from the description, framing arithmetic checked
against pymodbus's own frames."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from itech_arm.cli.main import main
from itech_arm.hardware import registers as regmap
from itech_arm.hardware import rtu
from itech_arm.model import load_description

DESC = load_description()


def test_map_is_consistent() -> None:
    rows = regmap.table()
    names = [r["name"] for r in rows]
    assert len(names) == len(set(names))
    used: set[int] = set()
    for r in rows:
        span = set(range(r["address"], r["address"] + r["words"]))
        assert not span & used, r["name"]
        used |= span
        assert r["type"] in ("u16", "i16", "u32", "i32") and r["access"] in ("R", "RW", "W")
        assert r["scale"] > 0 and r["unit"]
    # the cycle's two blocks are contiguous: one FC23 writes all references and reads all measurements
    assert regmap.span(regmap.COMMAND_BLOCK) == (0x40, 6)
    assert regmap.span(regmap.STATE_BLOCK) == (0x50, 6)


@pytest.mark.parametrize("name", [r.name for r in regmap.BY_ADDRESS.values()])
def test_encode_decode_limits(name: str) -> None:
    reg = regmap.REGISTERS[name]
    lo, hi = reg.raw_range
    for raw in (lo, hi, 0, 1):
        words = regmap.encode(reg, raw)
        assert len(words) == reg.words and all(0 <= w <= 0xFFFF for w in words)
        assert regmap.decode(reg, words) == raw
    with pytest.raises(ValueError, match=name):
        regmap.encode(reg, hi + 1)
    with pytest.raises(ValueError, match=name):
        regmap.encode(reg, lo - 1)


@given(st.sampled_from(sorted(regmap.REGISTERS)), st.data())
def test_round_trip_any_value(name: str, data: st.DataObject) -> None:
    reg = regmap.REGISTERS[name]
    lo, hi = reg.raw_range
    raw = data.draw(st.integers(lo, hi))
    assert regmap.decode(reg, regmap.encode(reg, raw)) == raw
    value = regmap.from_raw(reg, raw)
    assert regmap.to_raw(reg, value) == raw


@given(st.lists(st.integers(0, 0xFFFF), min_size=6, max_size=6))
def test_pack_unpack_state_block(words: list[int]) -> None:
    raw = regmap.unpack(words, regmap.STATE_BLOCK)
    assert regmap.pack(raw, regmap.STATE_BLOCK) == words


def test_to_raw_refuses_out_of_range_and_nan() -> None:
    with pytest.raises(ValueError, match="current_limit"):
        regmap.to_raw(regmap.REGISTERS["current_limit"], 70.0)
    with pytest.raises(ValueError, match="finite"):
        regmap.to_raw(regmap.REGISTERS["target_current"], math.nan)


def test_factory_values_come_from_the_description() -> None:
    for joint in DESC.joints:
        a = joint.actuator
        raw = regmap.factory_raw(joint, DESC.driver)
        assert raw["encoder_counts"] == a.encoder_counts
        assert raw["gear_ratio"] == round(a.ratio * 100)
        assert raw["current_limit"] == round(DESC.driver.max_current * 1000)
        s = regmap.JointScaling.from_actuator(a)
        assert raw["position_limit_min"] == s.position_to_raw(joint.lower)
        assert raw["position_limit_max"] == s.position_to_raw(joint.upper)
        assert regmap.JointScaling.from_registers(raw) == regmap.JointScaling(
            a.encoder_counts, a.ratio, a.torque_constant
        )
        assert regmap.check_drive_config(DESC, DESC.joints.index(joint), raw) == []


def test_check_drive_config_names_the_wrong_scaling() -> None:
    raw = regmap.factory_raw(DESC.joints[2], DESC.driver)
    raw["gear_ratio"] = 16000
    (problem,) = regmap.check_drive_config(DESC, 2, raw)
    assert "gear_ratio = 160" in problem and "says 100" in problem


@given(st.floats(-3.0, 3.0), st.floats(-2.0, 2.0), st.floats(-50.0, 50.0))
def test_joint_scaling_round_trips(q: float, qd: float, tau: float) -> None:
    s = regmap.JointScaling.from_actuator(DESC.joints[0].actuator)
    assert abs(s.position_from_raw(s.position_to_raw(q)) - q) <= 0.5 / s.counts_per_rad + 1e-12
    assert abs(s.velocity_from_raw(s.velocity_to_raw(qd)) - qd) <= 0.5 / s.raw_velocity_per_rad_s + 1e-12
    assert s.torque_for_current(s.current_for_torque(tau)) == pytest.approx(tau)


def test_statusword_states() -> None:
    for state, bits in regmap.Statusword.BITS.items():
        assert regmap.Statusword.state_of(bits | 0x0600) == state


@given(st.binary(min_size=2, max_size=256))
def test_crc_matches_pymodbus(data: bytes) -> None:
    from pymodbus.framer.rtu import FramerRTU

    ours = rtu.crc16(data)
    theirs = FramerRTU.compute_CRC(data)  # byte-swapped: high byte is the one sent first
    assert theirs == ((ours & 0xFF) << 8) | (ours >> 8)
    adu = rtu.frame(data)
    assert rtu.check(adu) and rtu.crc16(adu) == 0  # the CRC of a frame with its CRC is 0
    assert not rtu.check(adu[:-1] + bytes([adu[-1] ^ 1]))


@pytest.mark.parametrize(("read", "write"), [(6, 6), (1, 1), (125, 121), (3, 0)])
def test_frame_sizes_match_pymodbus(read: int, write: int) -> None:
    from pymodbus.framer.rtu import FramerRTU
    from pymodbus.pdu import DecodePDU
    from pymodbus.pdu.register_message import (
        ReadHoldingRegistersRequest,
        ReadHoldingRegistersResponse,
        ReadWriteMultipleRegistersRequest,
        ReadWriteMultipleRegistersResponse,
        WriteMultipleRegistersRequest,
    )

    f = FramerRTU(DecodePDU(False))
    if write:
        req = ReadWriteMultipleRegistersRequest(
            read_address=0, read_count=read, write_address=0, write_registers=[0] * write, dev_id=1
        )
        assert len(f.buildFrame(req)) == rtu.request_bytes(23, read, write)
        rsp = ReadWriteMultipleRegistersResponse(registers=[0] * read, dev_id=1)
        assert len(f.buildFrame(rsp)) == rtu.response_bytes(23, read)
        w = WriteMultipleRegistersRequest(address=0, registers=[0] * write, dev_id=1)
        assert len(f.buildFrame(w)) == rtu.request_bytes(16, 0, write)
    r = ReadHoldingRegistersRequest(address=0, count=read, dev_id=1)
    assert len(f.buildFrame(r)) == rtu.request_bytes(3, read)
    assert len(f.buildFrame(ReadHoldingRegistersResponse(registers=[0] * read, dev_id=1))) == rtu.response_bytes(
        3, read
    )


def test_bus_time_arithmetic() -> None:
    t = rtu.LineTiming(1_000_000)
    assert t.char_s == pytest.approx(11e-6) and t.gap == pytest.approx(38.5e-6)
    # 6 x (25 + 17 bytes x 11 us + 2 gaps of 38.5 us)
    assert rtu.cycle_bus_time(t, 6, 6, 6) == pytest.approx(6 * (42 * 11e-6 + 77e-6))
    slow = rtu.LineTiming(1_000_000, gap_s=1.75e-3)
    assert rtu.cycle_bus_time(slow, 6, 6, 6) == pytest.approx(6 * (42 * 11e-6 + 3.5e-3))


def test_cli_registers_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["driver", "registers", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    by = {r["name"]: r for r in rows}
    assert by["target_position"] == {**by["target_position"], "address": 0x41, "type": "i32", "access": "RW"}
    assert {"name", "address", "access", "type", "scale", "unit"} <= set(rows[0])
    assert main(["driver", "registers", "--group", "state"]) == 0
    assert "statusword" in capsys.readouterr().out
    assert main(["driver", "registers", "--group", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown group" in err
