"""A study's cases in worker processes (itech_arm.run.cases): the same results as one after another, a failing
case's own error, and Ctrl-C stopping every worker while keeping what finished."""

from __future__ import annotations

import _thread
import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from case_fixtures import die, nap
from itech_arm import Arm
from itech_arm.run.cases import Case, StudyInterrupted, WorkerDiedError, run_cases
from itech_arm.run.demo_file import load
from itech_arm.tasks.demonstrations import from_csv
from itech_arm.tasks.two_stage import study


def _alive(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text(encoding="utf-8")
    except FileNotFoundError:
        return False
    return "\nState:\tZ" not in status


def test_teaching_study_in_two_workers_equals_the_serial_one(tmp_path: Path) -> None:
    """Two stiffnesses (their stage 1 side by side, then each stage 2 as its stage 1 is done): every figure of
    study.json and every recorded sample the same, bit for bit."""
    line = tmp_path / "line.csv"
    line.write_text("u,v\n0,0\n0.006,0\n", encoding="utf-8")
    demo, arm = from_csv(line), Arm.default()
    runs = {
        w: study(arm, demo, Ks=(1.0,), stiffnesses=(10_000.0, 2000.0), out=tmp_path / f"w{w}", workers=w)
        for w in (1, 2)
    }
    assert len(runs[1]["rows"]) == 2
    assert runs[2]["rows"] == runs[1]["rows"]
    assert json.loads((tmp_path / "w2" / "study.json").read_text())["rows"] == runs[1]["rows"]
    for case in ("stage1_10000", "stage1_2000", "stage2_10000_K1", "stage2_2000_K1"):
        name = "demo.npz" if case.startswith("stage1") else "learned.npz"
        a, b = load(tmp_path / "w1" / case / name), load(tmp_path / "w2" / case / name)
        assert a.n > 2000 and sorted(b.arrays) == sorted(a.arrays)
        for field, values in a.arrays.items():
            np.testing.assert_array_equal(b[field], values, err_msg=f"{case} {field}")


def test_a_failing_case_raises_its_own_error_from_a_worker() -> None:
    cases = [Case("ok", math.sqrt, (4.0,)), Case("bad", math.sqrt, (-1.0,)), Case("after", abs, (-3,))]
    assert run_cases(cases[:1] + cases[2:], workers=2) == {"ok": 2.0, "after": 3}
    with pytest.raises(ValueError, match="math domain error"):
        run_cases(cases, workers=2)


def test_a_worker_that_dies_in_a_case_stops_the_study(tmp_path: Path) -> None:
    cases = [Case("dies", die, (str(tmp_path / "sleeps"),)), Case("sleeps", nap, (60.0, str(tmp_path / "sleeps")))]
    t0 = time.monotonic()
    with pytest.raises(WorkerDiedError, match="case 'dies'"):
        run_cases(cases, workers=2)
    assert time.monotonic() - t0 < 50
    assert not _alive(int((tmp_path / "sleeps").read_text()))


def test_ctrl_c_stops_every_worker_and_keeps_what_finished(tmp_path: Path) -> None:
    """Ctrl-C while two cases sleep in two workers: both workers are gone at once, the finished case is kept."""
    cases = [
        Case("quick", nap, (0.05, str(tmp_path / "quick"))),
        Case("slow", nap, (60.0, str(tmp_path / "slow"))),
        Case("slower", nap, (60.0, str(tmp_path / "slower"))),
    ]

    def press_ctrl_c() -> None:  # once both sleepers run (the quick one made room for the second)
        deadline = time.monotonic() + 60
        while not ((tmp_path / "slow").exists() and (tmp_path / "slower").exists()):
            if time.monotonic() > deadline:
                return
            time.sleep(0.05)
        time.sleep(0.5)  # (the quick case's result on its way back)
        _thread.interrupt_main()

    threading.Thread(target=press_ctrl_c, daemon=True).start()
    t0 = time.monotonic()
    with pytest.raises(StudyInterrupted) as stop:
        run_cases(cases, workers=2)
    assert time.monotonic() - t0 < 50
    assert list(stop.value.done) == ["quick"] and stop.value.total == 3
    for key in ("slow", "slower"):
        pid = int((tmp_path / key).read_text())
        assert not _alive(pid), f"the worker running {key} is still alive"
