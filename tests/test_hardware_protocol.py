"""mdport's wire format and endpoint policy."""

from __future__ import annotations

import os

import pytest
from hypothesis import given
from hypothesis import strategies as st

from itech_arm.hardware import protocol
from itech_arm.hardware.endpoint import check_bind, default_endpoint
from itech_arm.hardware.errors import MdportBadRequestError, MdportModbusError, MdportTimeoutError, error_for

u16 = st.integers(0, 0xFFFF)
txn = st.builds(
    protocol.Transaction,
    fc=st.sampled_from(protocol.FUNCTION_CODES),
    device=st.integers(0, 247),
    address=u16,
    count=st.integers(0, 125),
    write_address=u16,
    values=st.lists(u16, max_size=8).map(tuple),
)


@given(
    st.integers(0, 2**32 - 1),
    st.lists(txn, min_size=1, max_size=8),
    st.integers(0, 3),
    u16,
    st.integers(0, 255),
    u16,
)
def test_request_round_trip(
    req_id: int, txns: list[protocol.Transaction], flags: int, tmo: int, retries: int, wait: int
) -> None:
    data = protocol.encode_request(req_id, txns, flags=flags, timeout_ms=tmo, retries=retries, deadline_ms=wait)
    r = protocol.decode_request(data)
    assert (r.req_id, r.flags, r.timeout_ms, r.retries, r.deadline_ms, r.transactions) == (
        req_id,
        flags,
        tmo,
        retries,
        wait,
        txns,
    )


@given(
    st.integers(0, 2**32 - 1),
    st.lists(
        st.tuples(st.sampled_from(list(protocol.Status)), st.integers(0, 255), st.lists(u16, max_size=10)), max_size=8
    ),
    st.text(max_size=40),
)
def test_reply_round_trip(req_id: int, results: list[tuple[protocol.Status, int, list[int]]], msg: str) -> None:
    rs = [protocol.Result(s, e, tuple(v)) for s, e, v in results]
    r = protocol.decode_reply(protocol.encode_reply(protocol.OP_TRANSACT, protocol.Status.OK, req_id, rs, msg))
    assert (r.req_id, r.results, r.message) == (req_id, rs, msg)


@given(st.binary(max_size=64))
def test_garbage_never_crashes_the_decoder(data: bytes) -> None:
    try:
        protocol.decode_request(data)
    except protocol.ProtocolError as exc:
        assert str(exc)


def test_malformed_requests_are_named() -> None:
    good = protocol.encode_request(1, [protocol.Transaction(3, 1, 0, 2)])
    with pytest.raises(protocol.ProtocolError, match="magic"):
        protocol.decode_request(b"X" + good[1:])
    with pytest.raises(protocol.ProtocolError, match="truncated"):
        protocol.decode_request(good[:-3])
    with pytest.raises(protocol.ProtocolError, match="stray"):
        protocol.decode_request(good + b"\0")
    with pytest.raises(protocol.ProtocolError, match="version"):
        protocol.decode_request(good[:1] + b"\x09" + good[2:])


@pytest.mark.parametrize(
    ("t", "why"),
    [
        (protocol.Transaction(5, 1, 0, 1), "function code 5"),
        (protocol.Transaction(3, 0, 0, 1), "broadcast"),
        (protocol.Transaction(3, 1, 0, 0), "read count 0"),
        (protocol.Transaction(3, 1, 65535, 2), "past address 65535"),
        (protocol.Transaction(16, 1, write_address=0, values=()), "write of 0 values"),
        (protocol.Transaction(6, 1, write_address=0, values=(1, 2)), "exactly one"),
        (protocol.Transaction(23, 1, 0, 1, 0, tuple(range(122))), "outside 1..121"),
        (protocol.Transaction(3, 248, 0, 1), "outside 0..247"),
    ],
)
def test_transaction_validation(t: protocol.Transaction, why: str) -> None:
    assert why in (t.validate() or "")


def test_valid_transactions_pass() -> None:
    assert protocol.Transaction(23, 6, 0x50, 6, 0x40, (1,) * 6).validate() is None
    assert protocol.Transaction(16, 0, write_address=0x40, values=(2,)).validate() is None  # broadcast write


def test_errors_name_device_and_transaction() -> None:
    t = protocol.Transaction(23, 3, 0x50, 6, 0x40, (15, 0, 0))
    e = error_for(protocol.Status.TIMEOUT, t)
    assert isinstance(e, MdportTimeoutError) and isinstance(e, OSError)
    assert str(e).startswith("device 3, FC23 write 3 at 0x0040 + read 6 at 0x0050: no answer")
    m = error_for(protocol.Status.MODBUS_EXCEPTION, t, exception_code=2)
    assert isinstance(m, MdportModbusError) and m.exception_code == 2 and "illegal data address" in str(m)
    b = error_for(protocol.Status.BAD_REQUEST, None, detail="boom")
    assert isinstance(b, MdportBadRequestError) and isinstance(b, ValueError)


@pytest.mark.parametrize("ep", ["ipc:///tmp/x", "inproc://a"])
def test_bind_allows_local_sockets(ep: str) -> None:
    check_bind(ep)


@pytest.mark.parametrize("ep", ["tcp://127.0.0.1:5555", "tcp://127.8.0.1:1", "tcp://[::1]:5555", "tcp://localhost:1"])
def test_bind_tcp_needs_curve_keys_even_on_loopback(ep: str) -> None:
    with pytest.raises(ValueError, match="without CURVE keys"):
        check_bind(ep)
    check_bind(ep, curve=True)


@pytest.mark.parametrize("ep", ["tcp://0.0.0.0:5555", "tcp://*:5555", "tcp://eth0:5555", "tcp://192.168.1.5:1"])
def test_bind_refuses_remote_unless_allowed_and_keyed(ep: str) -> None:
    with pytest.raises(ValueError, match="refusing"):
        check_bind(ep, curve=True)
    with pytest.raises(ValueError, match="without CURVE keys"):
        check_bind(ep, allow_remote=True)  # no key, no bind
    check_bind(ep, allow_remote=True, curve=True)


@pytest.mark.parametrize("ep", ["ipc://@mdport", "pgm://eth0;239.1.1.1:5555", "udp://127.0.0.1:5"])
def test_bind_refuses_abstract_sockets_and_unauthenticated_transports(ep: str) -> None:
    with pytest.raises(ValueError, match="refusing"):
        check_bind(ep, allow_remote=True, curve=True)


def test_request_size_and_batch_are_capped() -> None:
    t = protocol.Transaction(16, 1, write_address=0, values=(0,) * 123)
    big = protocol.encode_request(1, [t] * protocol.MAX_BATCH)
    assert len(big) == protocol.MAX_MESSAGE and protocol.decode_request(big).transactions == [t] * 64
    with pytest.raises(protocol.ProtocolError, match="at most 64"):
        protocol.encode_request(1, [t] * 65)
    head = bytearray(protocol.encode_request(1, [protocol.Transaction(3, 1, 0, 1)]))
    head[11] = 65  # n, forged
    with pytest.raises(protocol.ProtocolError, match="65 transactions in one request, at most 64"):
        protocol.decode_request(bytes(head))
    with pytest.raises(protocol.ProtocolError, match="the largest valid one"):
        protocol.decode_request(big + b"\0")


def test_default_endpoint_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ITECH_ARM_MDPORT", "tcp://127.0.0.1:7000")
    assert default_endpoint() == "tcp://127.0.0.1:7000"
    monkeypatch.delenv("ITECH_ARM_MDPORT")
    monkeypatch.setenv("XDG_RUNTIME_DIR", "/run/user/5")
    assert default_endpoint() == "ipc:///run/user/5/itech-arm-mdport/mdport"
    monkeypatch.delenv("XDG_RUNTIME_DIR")
    assert default_endpoint().endswith(f"/itech-arm-mdport-{os.getuid()}/mdport")
