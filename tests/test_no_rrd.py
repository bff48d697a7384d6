"""``--no-rrd`` on every command that writes a run directory: without it the run directories get their Rerun
recording (run.rrd), with it none does, in a study's worker processes and on a cluster too (the setting goes
with each case, :mod:`itech_arm.run.cases`). The recordings are on here (``ITECH_ARM_RRD=1``; the suite turns
them off elsewhere, tests/conftest.py): what is checked is whether ``run.rrd`` is written, not what is in it
(tests/test_recording.py reads recordings back)."""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from case_fixtures import recording_state
from itech_arm import Arm
from itech_arm.cli.main import build_parser, main
from itech_arm.control.collision import Thresholds, accel_band
from itech_arm.run import cases, recording
from itech_arm.run.cases import Case, run_cases

pytest.importorskip("rerun")

# every command that writes a run directory (a timeseries.csv finished by its metrics.json)
RUN_COMMANDS = (
    ("sim", "track"),
    ("sim", "excite"),
    ("sim", "collide"),
    ("identify",),
    ("analyze", "torque"),
    ("teach",),
    ("learn",),
    ("apply",),
    ("impedance",),
    ("demo",),
    ("study", "teaching"),
    ("study", "normal"),
    ("study", "regions"),
    ("study", "contact"),
)


@pytest.fixture(autouse=True)
def recordings_on(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ITECH_ARM_RRD", "1")
    monkeypatch.setenv("ITECH_ARM_RRD_PROCESS", "0")  # written in the command's process: no second process here


def _run(*argv: str) -> int:
    return main([*argv, "--json"])


def _recordings(out: Path) -> list[str]:
    return sorted(str(p.relative_to(out)) for p in out.rglob("run.rrd"))


def _runs(out: Path) -> list[str]:
    """The run directories under ``out`` (those a timeseries.csv and a metrics.json finish) as ``.../run.rrd``."""
    return sorted(
        str((p.parent / "run.rrd").relative_to(out))
        for p in out.rglob("timeseries.csv")
        if (p.parent / "metrics.json").is_file()
    )


def _subparser(parser: argparse.ArgumentParser, path: tuple[str, ...]) -> argparse.ArgumentParser:
    for name in path:
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = action.choices[name]
    return parser


def test_every_command_that_writes_a_run_directory_takes_no_rrd() -> None:
    parser = build_parser()
    for path in RUN_COMMANDS:
        options = {o for a in _subparser(parser, path)._actions for o in a.option_strings}
        assert "--no-rrd" in options, " ".join(path)


def test_analyze_torque(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _run("analyze", "torque", "--out", str(tmp_path / "a")) == 0
    assert _recordings(tmp_path / "a") == ["run.rrd"]
    assert _run("analyze", "torque", "--out", str(tmp_path / "b"), "--no-rrd") == 0
    assert _recordings(tmp_path / "b") == [] and (tmp_path / "b" / "timeseries.csv").is_file()


EXCITE = ("--periods", "1", "--period", "2", "--candidates", "1", "--iterations", "0", "--ideal")


def test_sim_excite_and_identify(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Each with and without --no-rrd: an excitation recorded, identified without a recording; an excitation
    not recorded, identified with one."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert _run("sim", "excite", "--out", str(a), *EXCITE) == 0
    assert _recordings(a) == ["run.rrd"]
    assert _run("sim", "excite", "--out", str(b), *EXCITE, "--no-rrd") == 0
    assert _recordings(b) == [] and (b / "timeseries.csv").is_file()
    # (two seconds of excitation miss the 5% target: exit code 1, the run directory written all the same)
    assert _run("identify", str(a), "--decimate", "50", "--no-rrd") in (0, 1)
    assert _recordings(a) == ["run.rrd"] and (a / "identify" / "timeseries.csv").is_file()
    assert _run("identify", str(b), "--decimate", "50") in (0, 1)
    assert _recordings(b) == ["identify/run.rrd"]


def test_sim_collide(arm: Arm, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fc = np.array([j.coulomb for j in arm.description.joints])
    th = tmp_path / "thresholds.json"
    th.write_text(json.dumps(Thresholds(np.full(6, 0.4), accel_band(arm, 0.02), 1.5 * fc).to_dict()))
    argv = ("sim", "collide", "--thresholds", str(th), "--impacts", "0", "--ideal", "--workers", "1")
    assert _run(*argv, "--out", str(tmp_path / "a")) == 0
    assert _recordings(tmp_path / "a") == _runs(tmp_path / "a") == ["collision/run.rrd"]
    assert _run(*argv, "--out", str(tmp_path / "b"), "--no-rrd") == 0
    assert _recordings(tmp_path / "b") == [] and _runs(tmp_path / "b") == ["collision/run.rrd"]


def test_study_teaching_in_worker_processes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A 6 mm line at two stiffnesses in two worker processes: four run directories, each recorded by the
    worker that ran it, or none with --no-rrd."""
    (tmp_path / "line.csv").write_text("u,v\n0,0\n0.006,0\n", encoding="utf-8")
    argv = ("study", "teaching", "--demo", str(tmp_path / "line.csv"), "--k", "1", "--stiffness", "10000", "2000")
    assert _run(*argv, "--workers", "2", "--out", str(tmp_path / "a")) == 0
    assert len(_runs(tmp_path / "a")) == 4 and _recordings(tmp_path / "a") == _runs(tmp_path / "a")
    assert _run(*argv, "--workers", "2", "--out", str(tmp_path / "b"), "--no-rrd") == 0
    assert len(_runs(tmp_path / "b")) == 4 and _recordings(tmp_path / "b") == []


def _states(**where: Any) -> dict[str, bool]:
    done = run_cases([Case(k, recording_state, (k,)) for k in ("a", "b")], **where)
    return {key: on for key, on, _ in done.values()}


def test_the_setting_goes_with_each_case_to_a_fresh_worker(monkeypatch: pytest.MonkeyPatch) -> None:
    """Workers that do not inherit this process's state (spawned interpreters, as where fork is not used) are
    told the study's setting; this process's session decides, not the workers' environment (ITECH_ARM_RRD=1)."""
    monkeypatch.setattr(cases, "_context", lambda modules: mp.get_context("spawn"))
    with recording.session(rrd=False):
        assert _states(workers=2) == {"a": False, "b": False}
    with recording.session(rrd=True, background=False):
        assert _states(workers=2) == {"a": True, "b": True}


def test_the_setting_goes_with_each_case_to_a_cluster_worker() -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
    ) as cluster:
        with recording.session(rrd=False):
            assert _states(cluster=cluster.scheduler_address) == {"a": False, "b": False}
        with recording.session(rrd=True, background=False):
            assert _states(cluster=cluster.scheduler_address) == {"a": True, "b": True}
