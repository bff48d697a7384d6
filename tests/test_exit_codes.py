"""Every command family's exit codes, as the README states them: 0 ok, 1 a run failed or missed its target,
2 bad input (one line naming the value, the range and the unit), 3 unreachable, 130 interrupted (saying what
was kept). Where a family has no natural way to fail at run time or to be interrupted in a test, the task is
made to raise what a failing run raises, and the test checks the command's answer to it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from itech_arm.cli.main import build_parser, main
from itech_arm.run import demo_file

FAMILIES_OF_MINE = (
    "model", "fk", "ik", "plan", "export", "analyze", "sim", "teach", "learn", "study", "identify", "apply",
    "impedance", "demo",
)  # fmt: skip


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def _interrupt(*_a: Any, **_kw: Any) -> Any:
    raise KeyboardInterrupt


def _fail(*_a: Any, **_kw: Any) -> Any:
    raise OSError("the bus went away")


# --- 2: bad input, one line, before any work ------------------------------------------------------------------
@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["fk", "0", "1", "0"], ["needs 6 joint angles, got 3"]),
        (["fk", "0", "1", "0", "1", "0", "0", "0"], ["needs 6 joint angles, got 7"]),
        (["ik", "--pose", "0.2", "0", "0"], ["--pose needs 6 values", "got 3"]),
        (
            ["plan", "--from", *["0.1"] * 6, "--to", *["0.2"] * 6, "--rate", "0"],
            ["sample rate", "1-100000 Hz, got 0 Hz"],
        ),
        (["analyze", "torque", "--rate", "0"], ["rate"]),
        (["sim", "track", "--duration", "nan"], ["move duration", "s, got nan"]),
        (["sim", "track", "--bandwidth", "inf"], ["bandwidth", "rad/s"]),
        (["sim", "collide", "--impact-force", "-5"], ["push force", "N, got -5 N"]),
        (["teach", "--force", "-1"], ["press force must be above 0 and at most 30 N, got -1 N"]),
        (["teach", "--duration", "-5", "--ft", "udp://127.0.0.1"], ["session length", "got -5 s"]),
        (["teach", "--stiffness", "-80"], ["contact stiffness", "N/m, got -80 N/m"]),
        (["learn", "x", "--filter", "-3"], ["low-pass", "Hz, got -3 Hz"]),
        (["learn", "x", "--k", "inf"], ["stage-2 stiffness scale"]),
        (["study", "teaching", "--k", "0"], ["stage-2 stiffness scale"]),
        (["identify", "x", "--cutoff", "0"], ["low-pass", "0.5-200 Hz"]),
        (["sim", "excite", "--periods", "0"], ["periods", "got 0"]),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys: pytest.CaptureFixture[str], argv: list[str], words: list[str]) -> None:
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == "" and err.count("\n") == 1, err
    for w in words:
        assert w in err, (w, err)


def test_an_output_folder_that_cannot_be_written_is_refused_before_the_run(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for argv in (["teach", "--out", str(blocker / "sub")], ["plan", "--from", *["0.1"] * 6, "--to", *["0.2"] * 6,
                                                              "--out", str(blocker)]):  # fmt: skip
        code, _, err = run(capsys, *argv)
        assert code == 2 and "--out" in err and err.count("\n") == 1, err


def test_a_demonstration_without_contact_is_refused(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    n = 200
    arrays = {
        "t": np.arange(n) / 1000.0,
        "q": np.zeros((n, 6)),
        "qd": np.zeros((n, 6)),
        "wrench": np.zeros((n, 6)),
        "f_contact": np.full(n, 0.2),  # the pen never pressed
        "plate_y": np.zeros(n),
    }
    demo_file.save(tmp_path / "demo.npz", demo_file.Recording("stage1", 1000.0, arrays, {}))
    code, _, err = run(capsys, "learn", str(tmp_path), "--out", str(tmp_path / "learn"))
    assert code == 2 and "never presses on the plate" in err and err.count("\n") == 1


# --- 3: unreachable -------------------------------------------------------------------------------------------
def test_unreachable_exits_3(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "ik", "--all", "--pose", "2", "0", "0", "0", "0", "0", "--json")
    assert code == 3 and all(b["q"] is None for b in json.loads(out)["branches"])
    code, _, err = run(capsys, "ik", "--pose", "2", "0", "0", "0", "0", "0")
    assert code == 3 and "out of reach" in err
    code, _, err = run(capsys, "analyze", "torque", "--to-pose", "2", "0", "0", "0", "0", "0")
    assert code == 3 and "out of reach" in err


# --- 0 and 1: ok, and a missed target or a failed run ---------------------------------------------------------
def test_ok_exits_0_and_a_missed_target_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(capsys, "fk", "0", "1", "0", "1", "0", "0")[0] == 0
    assert run(capsys, "plan", "--from", *["0.1"] * 6, "--to", *["0.2"] * 6)[0] == 0
    assert run(capsys, "analyze", "torque", "--check")[0] == 0
    code, out, _ = run(capsys, "analyze", "torque", "--payload", "20", "--check")
    assert code == 1 and "NO" in out  # 20 kg at the tool exceeds the shoulder's torque limit


def test_a_run_that_fails_exits_1(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    code, _, err = run(capsys, "teach", "--ft", "udp://127.0.0.1:9", "--duration", "1")  # no sensor answers
    assert code == 1 and err.count("\n") == 1
    import itech_arm.tasks.arm_queries as aq
    import itech_arm.tasks.track as tr

    monkeypatch.setattr(aq, "fk_report", _fail)
    monkeypatch.setattr(tr, "track", _fail)
    for argv in (["fk", *["0.5"] * 6], ["sim", "track"]):
        code, _, err = run(capsys, *argv)
        assert code == 1 and "the bus went away" in err


# --- 130: interrupted -----------------------------------------------------------------------------------------
def test_ctrl_c_exits_130_and_says_what_was_kept(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import itech_arm.tasks.arm_queries as aq
    import itech_arm.tasks.teaching_session as ts

    real_run = ts.run

    def cut_short(*a: Any, **kw: Any) -> Any:
        after = kw["after"]

        def after2(k: int, s: Any, c: Any) -> None:
            after(k, s, c)
            if k == 1500:
                raise KeyboardInterrupt

        kw["after"] = after2
        return real_run(*a, **kw)

    monkeypatch.setattr(ts, "run", cut_short)
    code, _, err = run(capsys, "teach", "--text", "I", "--out", str(tmp_path))
    assert code == 130 and err.count("\n") == 1
    assert "keeps 1.0 s" in err and f"itech-arm learn {tmp_path}" in err
    monkeypatch.setattr(aq, "fk_report", _interrupt)
    code, _, err = run(capsys, "fk", *["0.5"] * 6)
    assert code == 130 and "nothing was kept" in err


def test_learn_says_it_recovered_a_journal(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    j = demo_file.Journal(tmp_path / "demo.npz", {"kind": "stage1", "rate": 1000.0, "parameters": {},
                                                   "planned_samples": 3000})  # fmt: skip
    n = 1000
    j.append(t=np.arange(n) / 1000.0, q=np.zeros((n, 6)), qd=np.zeros((n, 6)), wrench=np.zeros((n, 6)),
             f_contact=np.zeros(n), plate_y=np.zeros(n))  # fmt: skip
    j.close()
    code, _, err = run(capsys, "learn", str(tmp_path), "--out", str(tmp_path / "l"))
    assert "recovered from the journal" in err and "1.0 s kept of the 3.0 s planned (2.0 s lost)" in err
    assert code == 2  # (and then refused: that session never pressed on the plate)


# --- help ------------------------------------------------------------------------------------------------------
def _options(parser: Any, path: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], Any]]:
    out = []
    for action in parser._actions:
        if action.__class__.__name__ == "_SubParsersAction":
            for name, sub in action.choices.items():
                out += _options(sub, (*path, name))
        elif action.option_strings and action.dest not in ("help", "version"):
            out.append((path, action))
    return out


def test_every_option_has_help_and_shows_its_default() -> None:
    parser = build_parser()
    for path, action in _options(parser):
        if not path or path[0] not in FAMILIES_OF_MINE:
            continue
        where = f"{' '.join(path)} {action.option_strings[0]}"
        assert action.help, f"{where} has no help text"
        if action.default not in (None, False):
            sub = parser
            for name in path:
                sub = next(a for a in sub._actions if a.__class__.__name__ == "_SubParsersAction").choices[name]
            assert "default" in sub._get_formatter()._get_help_string(action), f"{where}: default not shown"


def test_commands_that_use_the_arm_take_arm(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    have = {path for path, a in _options(parser) if "--arm" in a.option_strings}
    for cmd in (("sim", "collide"), ("identify",), ("sim", "excite"), ("teach",), ("learn",), ("fk",), ("ik",)):
        assert cmd in have, cmd
