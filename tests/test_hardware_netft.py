"""The ATI Net F/T client against the emulator over real UDP on loopback: scaling, bias, lost and reordered
records, the sequence wrap, timeouts; and the two commands."""

from __future__ import annotations

import itertools
import json
import re
import socket
import time
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from itech_arm.cli.main import main
from itech_arm.hardware.netft import (
    RECORD,
    NetFT,
    NetFTEmulator,
    NetFTTimeoutError,
    Record,
    SequenceTracker,
    decode_request,
    encode_request,
)
from itech_arm.hardware.procs import Daemon
from itech_arm.model import load_description

SENSOR = load_description().sensor
W = (1.5, -2.25, 10.0, 0.125, -0.5, 0.0625)


def test_wire_formats() -> None:
    assert encode_request(0x0042) == bytes.fromhex("1234004200000000")
    assert decode_request(encode_request(2, 10)) == (2, 10)
    with pytest.raises(ValueError, match="header"):
        decode_request(bytes.fromhex("4321000200000000"))
    r = Record(2**32 - 1, 7, 0x80000000, (-(2**31), 2**31 - 1, 0, 1, -1, 5))
    assert len(r.encode()) == RECORD.size == 36 and Record.decode(r.encode()) == r


@given(st.integers(0, 2**32 - 1), st.lists(st.integers(1, 5), min_size=1, max_size=50), st.integers(0, 10))
def test_tracker_counts_gaps_across_the_wrap(start: int, steps: list[int], swaps: int) -> None:
    """A stream with known gaps (steps > 1), then some adjacent pairs swapped: lost = gaps - late arrivals."""
    seqs = [start]
    for s in steps:
        seqs.append((seqs[-1] + s) % 2**32)
    gaps = sum(s - 1 for s in steps)
    order = list(seqs)
    swapped = 0
    for k in range(1, min(swaps, len(order) // 2) * 2, 2):  # disjoint adjacent swaps
        if k + 1 < len(order):
            order[k], order[k + 1] = order[k + 1], order[k]
            swapped += 1
    t = SequenceTracker()
    accepted = [s for s in order if t.accept(s)]
    assert t.reordered == swapped and t.lost == gaps and t.duplicates == 0
    assert accepted[-1] == seqs[-1]
    assert all((b - a) % 2**32 < 2**31 for a, b in itertools.pairwise(accepted))  # never backwards


def test_reads_scaled_wrench_and_bias() -> None:
    with NetFTEmulator(SENSOR, port=0, rate=2000, wrench=W).start() as em, NetFT("127.0.0.1", em.port) as ft:
        ft.start()
        assert np.allclose(ft.read(), W, atol=1e-6)
        b = ft.bias(50)
        assert np.allclose(b, W, atol=1e-6)
        assert np.allclose(ft.read(), 0.0, atol=1e-6)
        ft.clear_bias()
        ft.bias_device()  # the sensor's own bias (command 0x0042)
        time.sleep(0.05)
        assert np.allclose(ft.next(timeout=1.0).wrench, 0.0, atol=1e-6)
        acc = ft.stats()
        assert acc["lost"] == 0 and acc["reordered"] == 0 and acc["received"] > 50


def test_other_calibration_scales_counts() -> None:
    with (
        NetFTEmulator(SENSOR, port=0, wrench=W).start() as em,
        NetFT("127.0.0.1", em.port, counts_per_force=2e6, counts_per_torque=4e6) as ft,  # another calibration
    ):
        w = ft.read()
    assert np.allclose(w[:3], np.array(W[:3]) / 2) and np.allclose(w[3:], np.array(W[3:]) / 4)


def test_lost_and_reordered_records_over_udp() -> None:
    n = 3000
    start = 2**32 - 1500  # the sequence wraps past 0 half-way
    em = NetFTEmulator(SENSOR, port=0, rate=3000, wrench=W, drop=0.05, reorder=0.05, seed=3, start_sequence=start)
    with em.start(), NetFT("127.0.0.1", em.port, timeout=5.0) as ft:
        ft.start(samples=n)
        # done once the start was taken (``_remaining`` is also 0 before that) and the count ran out
        done = wait_until(lambda: bool(em.commands) and em._remaining == 0, 60.0)
        assert done, f"the emulator sent only {em.sent} of {n} (commands {em.commands})"
        time.sleep(0.2)  # the last datagrams in flight
        acc = ft.stats()
        last = ft.reading(timeout=2.0).rdt_sequence
    assert n - 1 <= em.sent + em.dropped <= n  # every record was sent once or dropped (one may still be held)
    assert em.dropped > 50 and em.reordered > 50  # the emulator really did both (5% of 3000 each)
    assert acc["received"] == em.sent  # nothing lost on loopback besides what the emulator dropped
    assert acc["reordered"] == em.reordered
    assert em.dropped - 1 <= acc["lost"] <= em.dropped  # a dropped last record cannot be seen as lost
    assert (last - start) % 2**32 >= n - 2  # the newest record is from the end of the stream, across the wrap


def wait_until(cond: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def test_timeout_when_nothing_answers() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:  # a "sensor" that never answers
        silent.bind(("127.0.0.1", 0))
        port = silent.getsockname()[1]
        with NetFT("127.0.0.1", port, timeout=0.2) as ft, pytest.raises(NetFTTimeoutError, match=f"127.0.0.1:{port}"):
            ft.read()
        assert silent.recv(64) == bytes.fromhex("1234000200000000")  # it did ask for streaming


def test_ft_commands_over_udp(capsys: pytest.CaptureFixture[str]) -> None:
    with Daemon(["ft-sim", "--port", "0", "--wrench", *map(str, W), "--rate", "2000"]) as d:
        m = re.search(r"udp 127\.0\.0\.1:(\d+)", d.output)
        assert m, d.output
        port = int(m.group(1))
        assert main(["ft", "read", "--port", str(port), "--samples", "200", "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["samples"] == 200 and np.allclose(out["mean"], W, atol=1e-6) and out["lost"] == 0
        assert d.stop() == 0  # SIGTERM: clean exit
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))
        port = silent.getsockname()[1]
        assert main(["ft", "read", "--port", str(port), "--samples", "5", "--timeout", "0.2"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no new data from the Net F/T" in err


def _forge(em: NetFTEmulator, rec: Record) -> None:
    """A datagram that looks as if the sensor sent it (from its own address and port)."""
    em._sock.sendto(rec.encode(), em._peer)


def test_implausible_records_are_rejected_and_counted() -> None:
    """The issue's forged record (Fz = 2147.5 N) and a fault status are never returned; both are counted."""
    with NetFTEmulator(SENSOR, port=0, rate=1000, wrench=W).start() as em, NetFT("127.0.0.1", em.port) as ft:
        first = ft.reading(timeout=2.0)
        seq = (first.rdt_sequence + 3) % 2**32
        _forge(em, Record(seq, 0, 0, (0, 0, 2**31 - 1, 0, 0, 0)))  # beyond the Mini45's 580 N
        _forge(em, Record(seq + 1, 0, 0x80000000, (1, 2, 3, 4, 5, 6)))  # the sensor reports a fault
        time.sleep(0.2)
        worst = max(abs(ft.read()[2]) for _ in range(50))
        st = ft.stats()
        assert worst < 20.0 and np.allclose(ft.read(), W, atol=1e-6)
        assert st["rejected_range"] == 1 and st["rejected_status"] == 1 and st["rejected"] >= 2
        em.status = 0x40000000  # now every record carries a fault status
        time.sleep(ft.timeout + 0.1)
        with pytest.raises(NetFTTimeoutError, match="with a fault status"):
            ft.reading(timeout=0.3)
        em.status = 0
        assert np.allclose(ft.next(timeout=2.0).wrench, W, atol=1e-6)  # believed again once healthy


def test_one_forged_sequence_number_changes_nothing() -> None:
    with NetFTEmulator(SENSOR, port=0, rate=1000, wrench=W).start() as em, NetFT("127.0.0.1", em.port) as ft:
        r = ft.reading(timeout=2.0)
        _forge(em, Record((r.rdt_sequence + 2**31) % 2**32, 0, 0, (0,) * 6))  # a wild jump, plausible values
        time.sleep(0.05)
        fresh = ft.collect(20, timeout=2.0)  # the real stream goes on being accepted
        assert all(np.allclose(x.wrench, W, atol=1e-6) for x in fresh)
        st = ft.stats()
        assert st["rejected_sequence"] == 1 and st["reanchors"] == 0


def test_a_sensor_restart_is_followed_within_a_few_records() -> None:
    """The sensor reboots (its numbering restarts at 0) after a long run: the client re-anchors at once,
    instead of being blind for as long as the old stream had run."""
    with (
        NetFTEmulator(SENSOR, port=0, rate=2000, wrench=W, start_sequence=3_000_000).start() as em,
        NetFT("127.0.0.1", em.port) as ft,
    ):
        ft.reading(timeout=2.0)
        em.rdt_sequence = 0  # restart
        t0 = time.monotonic()
        r = ft.next(timeout=2.0)
        while r.rdt_sequence > 1_000_000:
            r = ft.next(timeout=2.0)
        took = time.monotonic() - t0
        st = ft.stats()
    assert r.rdt_sequence < 100 and st["reanchors"] == 1 and st["rejected_sequence"] <= 3
    assert took < 0.5  # a few records at 2 kHz, not the 25 minutes the old stream had run
