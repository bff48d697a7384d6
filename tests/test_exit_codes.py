"""Every command family's exit codes, as the README states them: 0 ok, 1 a run failed or missed its target,
2 bad input (one line naming the value, the range and the unit), 3 unreachable, 130 interrupted (saying what
was kept). Where a family has no natural way to fail at run time or to be interrupted in a test, the task is
made to raise what a failing run raises, and the test checks the command's answer to it."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from itech_arm.cli.main import build_parser, main
from itech_arm.run import demo_file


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


# --- 141: the reader closed the pipe -------------------------------------------------------------------------
def test_a_closed_pipe_ends_the_command_quietly() -> None:
    """`itech-arm fk ... | head -0`: no error message, no traceback, the shell's 141 (128 + SIGPIPE)."""
    import subprocess
    import sys

    r, w = os.pipe()
    os.close(r)  # the reader is gone before the command writes
    cmd = [sys.executable, "-m", "itech_arm.cli.main", "fk", "0", "1.5708", "0", "0.5", "0", "0"]
    proc = subprocess.run(cmd, stdout=w, stderr=subprocess.PIPE, text=True, check=False)
    os.close(w)
    assert proc.returncode == 141 and proc.stderr == "", proc.stderr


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
        if not path:
            continue
        where = f"{' '.join(path)} {action.option_strings[0]}"
        assert (action.help or "").strip(), f"{where} has no help text"
        if action.default is not None and not isinstance(action.default, bool) and action.default != []:
            sub = parser
            for name in path:
                sub = next(a for a in sub._actions if a.__class__.__name__ == "_SubParsersAction").choices[name]
            assert "default" in sub._get_formatter()._get_help_string(action), f"{where}: default not shown"


def _arguments(parser: Any, path: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], str, Any]]:
    """Every positional argument and every subcommand of every (sub)command, with the help text each shows."""
    out = []
    for action in parser._actions:
        if action.__class__.__name__ == "_SubParsersAction":
            listed = {choice.dest: choice.help for choice in action._choices_actions}
            for name, sub in action.choices.items():
                out.append(((*path, name), "(its line in the list of commands)", listed.get(name)))
                out += _arguments(sub, (*path, name))
        elif not action.option_strings:
            out.append((path, action.metavar or action.dest, action.help))
    return out


def test_every_argument_and_subcommand_has_help() -> None:
    """Issue 14 point 7, beyond the options: positional arguments and each subcommand's line in its parent's
    help."""
    arguments = _arguments(build_parser())
    missing = [f"{' '.join(path)} {what}" for path, what, text in arguments if not (text or "").strip()]
    assert not missing, f"no help text: {missing}"


def test_commands_that_use_the_arm_take_arm(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    have = {path for path, a in _options(parser) if "--arm" in a.option_strings}
    for cmd in (("sim", "collide"), ("identify",), ("sim", "excite"), ("teach",), ("learn",), ("fk",), ("ik",)):
        assert cmd in have, cmd


# --- apply, impedance, demo: 0, 1 and 2 each --------------------------------------------------------------------
@pytest.fixture(scope="module")
def learned_I(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The letter I, taught and learned (K = 1) on the still plate: the shortest task apply can write."""
    from itech_arm import Arm
    from itech_arm.tasks.demonstrations import word
    from itech_arm.tasks.two_stage import LearnSetup, TeachSetup, learn, teach

    arm = Arm.default()
    out = tmp_path_factory.mktemp("learned_I")
    rec, _ = teach(arm, TeachSetup(word("I")))
    learn(arm, rec, LearnSetup(K=1.0), out=out)
    return out


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["apply", "LEARNED", "--probe", "-1"], ["probe duration must be 0-60 s, got -1 s"]),
        (["apply", "LEARNED", "--amplitude", "0.5"], ["plate sine amplitude", "0-0.1 m, got 0.5 m"]),
        (["apply", "LEARNED", "--tilt", "95"], ["plate tilt", "deg, got 95 deg"]),
        (["apply", "LEARNED", "--rate", "300"], ["must divide the 1 kHz physics rate"]),
        (["apply", "LEARNED", "--plate", "wobble"], ["--plate wobble", "unknown plate motion"]),
        (["impedance", "--radius", "1"], ["circle radius must be 0.005-0.15 m, got 1 m"]),
        (["impedance", "--duration", "nan"], ["run length", "got nan"]),
        (["demo", "--text", " "], ["the demo's word must not be empty"]),
        (["study", "contact", "--workers", "0"], ["worker processes", "got 0"]),
    ],
)
def test_apply_impedance_demo_bad_input_exits_2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, learned_I: Path, argv: list[str], words: list[str]
) -> None:
    argv = [str(learned_I) if a == "LEARNED" else a for a in argv]
    code, out, err = run(capsys, *argv, "--out", str(tmp_path / "o"))
    assert code == 2 and out == "" and err.count("\n") == 1, err
    for w in words:
        assert w in err, (w, err)


def test_apply_exits_0_when_every_target_is_met_and_1_when_one_is_missed(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, learned_I: Path
) -> None:
    code, out, _ = run(capsys, "apply", str(learned_I), "--plate", "still", "--probe", "0", "--out",
                       str(tmp_path / "ok"), "--json")  # fmt: skip
    d = json.loads(out)
    assert code == 0 and d["targets_met"] and d["strokes"] == 1
    # a plate swinging at 200 mm/s (100 mm at 2 rad/s, beyond the 60 mm/s the targets cover) strikes the pen
    # far above 10 N: the first-touch target is missed
    code, out, _ = run(capsys, "apply", str(learned_I), "--amplitude", "0.1", "--omega", "2", "--probe", "0",
                       "--out", str(tmp_path / "fast"))  # fmt: skip
    assert code == 1 and "first_touch_peak_N" in out.split("missed: ")[1]


def test_impedance_exits_0_when_the_rms_target_is_met_and_1_when_missed(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, out, _ = run(capsys, "impedance", "--plate", "still", "--duration", "2", "--out", str(tmp_path / "a"))
    assert code == 0 and "RMS error after 1 s [mm]" in out
    # a 150 mm circle in half a second is beyond the arm: the RMS target (2 mm) is missed
    code, out, _ = run(capsys, "impedance", "--plate", "still", "--duration", "2", "--period", "0.5",
                       "--radius", "0.15", "--out", str(tmp_path / "b"), "--json")  # fmt: skip
    assert code == 1 and json.loads(out)["rms_error_mm"] > 2.0


def test_impedance_exits_1_when_the_pen_left_the_plate_though_the_rms_target_is_met(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The circle's RMS error alone does not say the pen stayed on the plate (a 100 Hz circle once gave 0.64 mm
    at 23.9% contact and exited 0): time out of contact after the first second is a target too. The run's
    metrics are a real run's (a still plate, 2 s), with its contact figure set to that run's."""
    import itech_arm.tasks.impedance_circle as circle

    real = circle.impedance_run
    code, out, _ = run(capsys, "impedance", "--plate", "still", "--duration", "2", "--out", str(tmp_path / "a"))
    assert code == 0 and "out of contact after 1 s [%]" in out

    def left_the_plate(*args: object, **kwargs: object) -> dict[str, object]:
        m = real(*args, **kwargs)  # type: ignore[arg-type]
        m["contact_fraction"] = 0.239
        return m

    monkeypatch.setattr(circle, "impedance_run", left_the_plate)
    code, out, _ = run(capsys, "impedance", "--plate", "still", "--duration", "2", "--out", str(tmp_path / "b"),
                       "--json")  # fmt: skip
    d = json.loads(out)
    assert code == 1 and d["rms_error_mm"] <= 2.0 and d["target_out_of_contact_pct"] == 5.0


def test_demo_exits_0_when_every_target_is_met_and_1_when_one_is_missed(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import itech_arm.tasks.demo as demo_task
    from itech_arm.sim import Sine

    done: dict[str, list[Any]] = {}

    def kept(name: str) -> Any:  # each stage's real result, kept for the second demo
        real = getattr(demo_task, name)

        def stage(*a: Any, **kw: Any) -> Any:
            if done.get(name):
                return done[name].pop(0)
            result = real(*a, **kw)
            done.setdefault("_" + name, []).append(result)
            return result

        monkeypatch.setattr(demo_task, name, stage)

    for name in ("teach", "learn", "impedance_run"):
        kept(name)
    # on exact sensing: with the realistic default the letter I's later contacts reach 2.07x (target 2x), and the
    # demo rightly exits 1; this test needs one run that meets every target
    ok = str(tmp_path / "ok")
    code, out, _ = run(capsys, "demo", "--text", "I", "--no-render", "--ideal", "--out", ok, "--json")
    d = json.loads(out)
    assert code == 0 and d["targets_met"] and d["missed"] == []
    # the same demo (its teaching, learning and impedance runs as they came out), the word now written on a
    # plate swinging at 200 mm/s (the real run): the first-touch target is missed and the demo exits 1
    for name in ("teach", "learn", "impedance_run"):
        done[name] = list(done["_" + name])
    real_apply = demo_task.apply

    def fast(arm: Any, learned: Any, setup: Any, **kw: Any) -> Any:
        from dataclasses import replace

        return real_apply(arm, learned, replace(setup, plate=Sine(amplitude=0.1, omega=2.0)), **kw)

    monkeypatch.setattr(demo_task, "apply", fast)
    code, out, _ = run(capsys, "demo", "--text", "I", "--no-render", "--ideal", "--out", str(tmp_path / "fast"))
    assert code == 1 and "MISSED: " in out and "apply: first_touch_peak_N" in out


@pytest.mark.parametrize(("raised", "code_expected"), [("estop", 1), ("ctrl-c", 130)])
def test_a_run_stopped_in_its_loop_keeps_what_it_recorded(
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
    raised: str,
    code_expected: int,
) -> None:
    """An emergency stop (the hardware robot's, raised in the loop as a drive fault or a speed check would) or
    Ctrl-C half a second into the impedance circle: the 500 ticks the loop recorded are written (timeseries.csv,
    stopped.json saying why), never a metrics.json, and the error line says where they are."""
    from itech_arm.control.impedance import Impedance
    from itech_arm.hardware.robot import EmergencyStopError

    real = Impedance.update

    def stops_at_half_a_second(self: Impedance, state: Any) -> Any:
        if state.t >= 0.5 - 1e-9:  # the ticks at 0 ... 0.499 s done
            if raised == "estop":
                raise EmergencyStopError("emergency stop: joint 6 (wrist) runs at -3.760 rad/s, over 1.5x its limit")
            raise KeyboardInterrupt
        return real(self, state)

    monkeypatch.setattr(Impedance, "update", stops_at_half_a_second)
    out = tmp_path / "circle"
    code, _, err = run(capsys, "impedance", "--plate", "still", "--duration", "2", "--out", str(out))
    assert code == code_expected
    assert "kept in" in err and str(out) in err and "timeseries.csv" in err
    stopped = json.loads((out / "stopped.json").read_text())
    assert stopped["ticks"] == 500 and stopped["t_last_s"] == pytest.approx(0.499, abs=1e-6)
    if raised == "estop":
        assert stopped["stopped"].startswith("EmergencyStopError: emergency stop: joint 6")
    data = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    assert len(data) == 500 and data["t"][-1] == pytest.approx(0.499, abs=1e-6)
    assert np.isfinite(data["q1"]).all()
    assert not (out / "metrics.json").exists()


def test_sigterm_stops_a_run_as_ctrl_c_does_and_keeps_what_it_recorded(tmp_path: Path) -> None:
    """A real SIGTERM (a service manager's stop, `timeout`) to a running `itech-arm impedance --realtime`: taken
    as Ctrl-C, the loop's ticks kept (stopped.json, timeseries.csv), exit 130 and the line saying where; Python's
    default would end the process at once, nothing kept and nothing held."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "circle"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-m", "itech_arm.cli.main", "impedance", "--plate", "still", "--duration", "30",
           "--realtime", "--out", str(out)]  # fmt: skip
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    try:
        # the progress bar's first report (stderr) says the loop runs: read until it shows
        deadline = time.monotonic() + 240.0
        seen = ""
        while "impedance (still plate)" not in seen and time.monotonic() < deadline and p.poll() is None:
            seen += p.stderr.read(1) if p.stderr else ""
        assert "impedance (still plate)" in seen, seen[-500:]
        time.sleep(1.0)  # a second of the paced loop
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err[-500:]
    assert "interrupted: the ticks recorded until then are kept in" in err
    stopped = json.loads((out / "stopped.json").read_text())
    assert stopped["stopped"] == "KeyboardInterrupt" and stopped["ticks"] > 100
    assert not (out / "metrics.json").exists()
