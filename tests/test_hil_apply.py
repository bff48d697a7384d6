"""The application stage through the hardware-in-the-loop stack (issue 12, point 6): a short apply on the emulated
line (a socat pty, driver-sim with the MuJoCo scene behind six emulated drives, mdport, the plant's Net F/T
stream over UDP), from a recording taught and learned in the simulator, at a rate this machine's line carries.

At the 50 Hz it carries with 3.5-character gaps, the hybrid controller's 1 kHz gains diverged through the stack
(force RMS 483%, 68 N, the torques saturated; with FC23 the robot's speed check stopped it: docs/hardware.md,
issue 12); the controller keeps each law's
frequency within its loop's reach (:func:`itech_arm.control.hybrid.rate_limited`), and the run is stable. The test
runs the FC23 cycle (one exchange a period, the command a period late, told to the controller): the read-write
cycle (the command 4-6 ms after the state) gave better figures on a quiet machine (6.8-15.6% against 18-20%), but its
two exchanges took 17 ms of the 20 ms period at load 4.5, the loop overran (56 times) and diverged."""

from __future__ import annotations

import json
import os
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from hw_fixtures import STARVED, needs_socat, skip_if_starved
from itech_arm import Arm
from itech_arm.cli.main import main
from itech_arm.tasks.apply import missed_targets
from itech_arm.tasks.demonstrations import word
from itech_arm.tasks.two_stage import LearnSetup, TeachSetup, learn, teach

ARM = Arm.default()
RATE = 50.0  # Hz: what this 2-core VM's emulated line carries with 3.5-character gaps under load (53-91 cycles/s)

# The controller's normal force from the Net F/T stream against the plant's true contact force while in contact.
# Its lag (s): the shift of the truth that fits the reading best, searched over +-40 ms, is the Net F/T's 52 Hz
# filter's 3 ms (2-5 ms in eleven runs at 50 and 100 Hz); a truth read a control period (20 ms) off the task's
# clock would be 20 ms off. Where the force changes slowly (under 20 N/s) the difference (N) is the sensor's noise
# through its filter (0.02 N) and what is left of its drift (0.05 N, re-measured between letters): 0.035-0.054 N
# RMS, mean +0.017-0.030 N in those runs. At the best lag the whole contact's residual (N) is the sensor's noise
# and the impacts' steep edges: 0.04-0.14 N (the largest with a 24.8 N bounce after the first touch).
LAG_RANGE = (0.0, 0.010)
STEADY_RMS, STEADY_MEAN = 0.15, 0.10
RESIDUAL_RMS = 0.3


@pytest.fixture(scope="module")
def learned_I(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The word I taught (the virtual operator) and learned (K = 1) in the simulator at 100 Hz: 8 s."""
    out = tmp_path_factory.mktemp("learn_I")
    rec, _ = teach(ARM, TeachSetup(word("I"), rate=100.0))
    learn(ARM, rec, LearnSetup(K=1.0), out=out)
    return out


class _Watch:
    """Every process whose command line names ``directory`` (the stack's pty, socket and files are in it), seen
    while it runs: polled from /proc every 0.1 s in a thread."""

    def __init__(self, directory: Path) -> None:
        self.key = str(directory).encode()
        self.seen: dict[int, str] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)

    def matching(self) -> dict[int, str]:
        found = {}
        for entry in os.scandir("/proc"):
            if not entry.name.isdigit():
                continue
            try:
                with open(f"/proc/{entry.name}/cmdline", "rb") as f:
                    cmd = f.read()
                with open(f"/proc/{entry.name}/stat") as f:
                    zombie = f.read().rsplit(")", 1)[1].split()[0] == "Z"
            except OSError:  # (gone meanwhile)
                continue
            if self.key in cmd and not zombie:
                found[int(entry.name)] = cmd.replace(b"\0", b" ").decode(errors="replace")
        return found

    def _poll(self) -> None:
        while not self._stop.wait(0.1):
            self.seen.update(self.matching())

    def __enter__(self) -> _Watch:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def _starved_line(out: Path) -> str:
    """What says that the machine, not the controller, failed the loop of the run in ``out`` (empty: nothing): an
    exchange's 99th percentile over 5 control periods (the controller's gains assume its period; 100 ms at 50 Hz
    leaves the arm five periods without a command, and the delay the robot measured on its move and tare, which
    the controller is told, grows with such stalls). Runs that kept to the targets' side of the assertions: p99
    14-78 ms (up to 7 missed cycles, in the suite at load 3); one the machine starved at load 6 (the suite's other
    worker and other users): 139 ms, told a 37 ms delay, and it diverged (405%, 48.7 N)."""
    f = out / "metrics.json"
    if not f.exists():
        return ""
    line = json.loads(f.read_text())["line"]
    if line["exchange_ms_p99"] > 5e3 / RATE:
        return f"{line['missed_cycles']} missed cycles, exchange p99 {line['exchange_ms_p99']:.0f} ms"
    return ""


@pytest.fixture
def stack_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A temporary directory of the test's own, where the stack makes its private one (``tempfile``'s)."""
    d = tmp_path / "tmp"
    d.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(d))
    yield d


@needs_socat
def test_a_short_apply_runs_through_the_hil_stack(
    learned_I: Path, stack_tmp: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The learned I written on the still plate through the stack at 50 Hz (run again once if this machine starved
    the line, :func:`_starved_line`; skipped if it did twice): the run is stable and ends; the pen
    wrote on the plate (the plant's true contact force, read back from its truth log); the force the task measured
    over UDP agrees with it; the line's figures are reported; the exit code and the summary follow the targets;
    and every process the stack started is gone afterwards."""
    args = [
        "apply",
        str(learned_I),
        "--backend",
        "hil",
        "--line-gap",
        "0.0385",
        "--rate",
        f"{RATE:g}",
        "--cycle",
        "fc23",
    ]
    with _Watch(stack_tmp) as watch:
        for attempt in range(2):  # a run the machine starved (the suite's other worker, other users) is run again
            out = tmp_path / f"apply{attempt}"
            code = main([*args, "--plate", "still", "--out", str(out)])
            cap = capsys.readouterr()
            stopped = code == 1 and not (out / "metrics.json").exists() and any(s in cap.err for s in STARVED)
            late = _starved_line(out)
            if not (stopped or late):
                break
            if attempt == 1:
                skip_if_starved(cap.err)
                pytest.skip(f"this machine could not keep the emulated line's time here: {late}")
    assert (out / "metrics.json").exists(), cap.err  # a run that failed says why on stderr
    assert "Traceback" not in cap.err
    m = json.loads((out / "metrics.json").read_text())
    # the exit code and the summary follow the targets
    missed = missed_targets(m)
    assert code == (1 if missed else 0)
    assert ("missed: " + ", ".join(missed) if missed else "every target met") in cap.out
    # the stack and its truth: the plant's contact force, plate and tool, lined up with the task's clock
    assert m["backend"]["kind"] == "hil" and m["truth_missing"] == {}
    line = m["line"]
    assert line["asked_hz"] == RATE and line["exchange_ms_median"] > 1.0 and line["missed_cycles"] >= 0
    assert line["timing"]["cycle"] == "fc23" and line["timing"]["samples"] > 50
    ts = pd.read_csv(out / "timeseries.csv")
    # the line carried the rate (what the bus check refuses below half of it), over the whole run
    assert m["realtime_factor"] > 0.5 and line["cycles"] > 0.5 * RATE * float(ts["t"].iloc[-1])
    # at 50 Hz the laws are kept within the loop's reach (at 1 kHz's 60 rad/s the force law diverged here)
    assert m["gains"]["rate_limited"] and m["gains"]["force_omega"] <= 0.6 * RATE + 1e-9
    f_true, f_meas = ts["f_contact"].to_numpy(), ts["f_measured"].to_numpy()
    # the pen reached the plate and wrote: the plant's true contact force, most of the stroke in contact
    assert m["first_touch"]["touched"] and f_true.max() > 1.0
    assert m["out_of_contact_pct"] < 25.0
    # stable: the force and the path held (through the stack with 1 kHz's gains: 483%, 15.6 mm, 68 N, or the speed
    # check's stop; in six recorded runs with the gains kept 16-20%, 0.26-0.40 mm, peaks 4.7-5.9 N and once, a
    # bounce after the first touch on this cycle, 24.8 N)
    assert m["force_rms_error_pct"] < 50.0 and m["inplane_rms_mm"] < 1.0 and m["peak_force_N"] < 40.0
    # the force measured over UDP (the Net F/T RDT stream) against the plant's true contact force
    t = ts["t"].to_numpy()
    touching = f_true > 0.5
    assert touching.sum() > 0.5 * RATE  # more than half a second of contact
    lags = np.arange(-40, 41) * 1e-3
    residual = [float(np.sqrt(np.mean((f_meas - np.interp(t - lag, t, f_true))[touching] ** 2))) for lag in lags]
    lag = float(lags[int(np.argmin(residual))])
    assert LAG_RANGE[0] <= lag <= LAG_RANGE[1] and min(residual) < RESIDUAL_RMS, (lag, min(residual))
    steady = touching & (np.abs(np.gradient(f_true, t)) < 20.0)
    err = f_meas[steady] - f_true[steady]
    assert steady.sum() > 0.5 * RATE
    assert float(np.sqrt(np.mean(err**2))) < STEADY_RMS and abs(float(err.mean())) < STEADY_MEAN
    # every process the stack started is gone, and its private directory with it
    assert len(watch.seen) >= 3, watch.seen  # socat, driver-sim and mdport were seen running
    assert watch.matching() == {}
    assert not list(stack_tmp.glob("itech-hil-*"))
