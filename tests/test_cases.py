"""A study's cases in worker processes and on a Dask cluster (itech_arm.run.cases): the same results as one after
another, a failing case's own error, a dead worker, and Ctrl-C stopping every worker while keeping what finished."""

from __future__ import annotations

import _thread
import json
import math
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from case_fixtures import die, nap
from itech_arm import Arm
from itech_arm.cli.main import main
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


STIFFNESSES = (10_000.0, 2000.0)
CASES = ("stage1_10000", "stage1_2000", "stage2_10000_K1", "stage2_2000_K1")


@pytest.fixture(scope="module")
def serial(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, dict[str, Any], Path]:
    """A two-stiffness teaching study on a 6 mm line, one case after another: the reference."""
    tmp = tmp_path_factory.mktemp("study_serial")
    (tmp / "line.csv").write_text("u,v\n0,0\n0.006,0\n", encoding="utf-8")
    demo = from_csv(tmp / "line.csv")
    return demo, study(Arm.default(), demo, Ks=(1.0,), stiffnesses=STIFFNESSES, out=tmp / "out", workers=1), tmp


def _same_as_serial(serial: tuple[Any, dict[str, Any], Path], data: dict[str, Any], out: Path) -> None:
    """Every figure of study.json and every recorded sample of every case bit for bit the serial run's."""
    ref = serial[2] / "out"
    assert len(serial[1]["rows"]) == 2
    assert data["rows"] == serial[1]["rows"]
    assert json.loads((out / "study.json").read_text())["rows"] == serial[1]["rows"]
    for case in CASES:
        name = "demo.npz" if case.startswith("stage1") else "learned.npz"
        a, b = load(ref / case / name), load(out / case / name)
        assert a.n > 2000 and sorted(b.arrays) == sorted(a.arrays)
        for field, values in a.arrays.items():
            np.testing.assert_array_equal(b[field], values, err_msg=f"{case} {field}")
        assert (out / case / "metrics.json").is_file() and (out / case / "timeseries.csv").is_file()


def test_teaching_study_in_two_workers_equals_the_serial_one(serial, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """Two stiffnesses: their stage 1 side by side, then each stage 2 as soon as its stage 1 is done."""
    data = study(Arm.default(), serial[0], Ks=(1.0,), stiffnesses=STIFFNESSES, out=tmp_path, workers=2)
    _same_as_serial(serial, data, tmp_path)


def test_teaching_study_on_a_dask_cluster_equals_the_serial_one(serial, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    """A local Dask cluster (one worker process): only the cases' descriptions go out, the results and the run
    directories' files come back into --out."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
    ) as cluster:
        data = study(
            Arm.default(),
            serial[0],
            Ks=(1.0,),
            stiffnesses=STIFFNESSES,
            out=tmp_path,
            cluster=cluster.scheduler_address,
        )
    _same_as_serial(serial, data, tmp_path)


def test_an_unreachable_cluster_is_exit_code_3(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    argv = ["study", "teaching", "--k", "1", "--stiffness", "1000", "--cluster", "tcp://127.0.0.1:9", "--json"]
    assert main([*argv, "--out", str(tmp_path)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no Dask scheduler answers at tcp://127.0.0.1:9" in err[0]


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

    # Ctrl-C as the terminal delivers it: Python's own SIGINT handler (interrupt_main does nothing where an earlier
    # test in this process left another; seen once in a fresh clone's whole suite, not reproduced alone)
    was = signal.signal(signal.SIGINT, signal.default_int_handler)
    threading.Thread(target=press_ctrl_c, daemon=True).start()
    t0 = time.monotonic()
    try:
        with pytest.raises(StudyInterrupted) as stop:
            run_cases(cases, workers=2)
    finally:
        signal.signal(signal.SIGINT, was)
    assert time.monotonic() - t0 < 50
    assert list(stop.value.done) == ["quick"] and stop.value.total == 3
    for key in ("slow", "slower"):
        pid = int((tmp_path / key).read_text())
        assert not _alive(pid), f"the worker running {key} is still alive"
