"""Start-up: ``--help``, ``--version`` and every command's ``--help`` load no numerical library, the
kinematics commands (``model``, ``fk``, ``ik``, ``plan`` without ``--out``, ``export urdf``) load numpy and
nothing heavier, and a command alone parses exactly as in the whole parser (its module is the only one
imported). The time itself is measured in bench/bench_startup.py, not here."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from typing import Any

import pytest

from itech_arm.cli import common
from itech_arm.cli.main import GROUPS, build_parser

HEAVY = ("numpy", "scipy", "pinocchio", "mujoco", "matplotlib", "rerun", "numba", "zmq", "pymodbus", "pyarrow")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, Any]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _paths(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """Every (sub)command of ``parser``, as the words that name it."""
    out = []
    for name, sub in _subparsers(parser).items():
        out += [(*path, name), *_paths(sub, (*path, name))]
    return out


def _helps(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()) -> dict[tuple[str, ...], str]:
    out = {path: parser.format_help()}
    for name, sub in _subparsers(parser).items():
        out |= _helps(sub, (*path, name))
    return out


def test_the_groups_table_names_what_each_module_registers() -> None:
    import importlib

    for name, commands in GROUPS.items():
        p = common.Parser(prog="itech-arm")
        importlib.import_module(f"itech_arm.cli.{name}").register(p.add_subparsers())
        assert tuple(_subparsers(p)) == commands, name
    assert tuple(_subparsers(build_parser())) == sum(GROUPS.values(), ())  # the help's order


def test_a_command_alone_parses_and_helps_as_in_the_whole_parser(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COLUMNS", "120")
    whole = _helps(build_parser())
    commands = sum(GROUPS.values(), ())
    for own in GROUPS.values():
        for command in own:
            alone = build_parser([command, "--help"])
            assert tuple(_subparsers(alone)) == own  # its module's commands only
            for path, text in _helps(alone).items():
                if path:
                    assert text == whole[path], path
    args = build_parser(["fk"]).parse_args(["fk", "0", "1", "0", "1", "0", "0", "--deg"])
    assert args.q == [0, 1, 0, 1, 0, 0] and args.deg and args.func.__name__ == "cmd_fk"
    assert len(_subparsers(build_parser(["--help", "fk"]))) == len(commands)  # an option first: all of them
    assert _subparsers(build_parser(["--version", "fk"])) == {}  # it prints and exits before the command


# One process: every help and --version, then (the control: the check sees an import when there is one) fk.
_PROBE = """
import contextlib, io, json, sys
from itech_arm.cli.main import main
heavy = {heavy!r}
out = {{}}
for argv in {argvs!r}:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    out[" ".join(argv)] = [code, len(buf.getvalue()), [m for m in heavy if m in sys.modules]]
with contextlib.redirect_stdout(io.StringIO()):
    fk = main(["fk", "0", "1", "0", "1", "0", "0"])
out["fk"] = [fk, 0, [m for m in heavy if m in sys.modules]]
print(json.dumps(out))
"""


def test_help_and_version_import_no_numerical_library() -> None:
    argvs = [["--version"], ["--help"], *([*path, "--help"] for path in _paths(build_parser()))]
    probe = _PROBE.format(heavy=HEAVY, argvs=argvs)
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True)
    result = json.loads(done.stdout.splitlines()[-1])
    assert len(result) == len(argvs) + 1 and len(argvs) > 30
    for argv, (code, printed, loaded) in result.items():
        if argv == "fk":
            assert code == 0 and "numpy" in loaded  # the check does see a library that was imported
        else:
            assert code == 0 and printed > 0, argv  # it printed its help (or the version)
            assert loaded == [], f"itech-arm {argv} imports {', '.join(loaded)}"


# The commands bench/bench_startup.py times against the 0.35 s target: numpy is all they need of the numerical
# stack (the closed-form kinematics; the planner; the URDF writer), and none of the package's heavier layers.
_POSE = ["0.24", "0.36531", "0", "3.14159265", "0", "0"]
KINEMATICS = [
    ["model"],
    ["fk", "0", "1", "0", "1", "0", "0"],
    ["ik", "--pose", *_POSE],
    ["ik", "--all", "--pose", *_POSE],
    ["plan", "--from", *["0.1"] * 6, "--to", *["0.2"] * 6],
    ["export", "urdf"],
]
OWN_LAYERS = ("itech_arm.dynamics", "itech_arm.sim", "itech_arm.run.recording", "itech_arm.run.video")
TYPES_ONLY = ("numpy.typing",)  # the annotations' types (TYPE_CHECKING), 2.5 ms of CPU at start-up here
# For writing files only (argparse imports shutil to size its help, tempfile brings it too): a command that prints
# its result needs neither (shutil with zlib, bz2 and lzma: 3-4 ms of CPU at start-up here)
FILES_ONLY = ("shutil", "tempfile")

_KINEMATICS_PROBE = """
import contextlib, io, json, sys
from itech_arm.cli.main import main
buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    code = main({argv!r})
loaded = [m for m in {watched!r} if any(k == m or k.startswith(m + ".") for k in sys.modules)]
print(json.dumps([code, len(buf.getvalue()), loaded]))
"""


def test_kinematics_commands_import_numpy_and_nothing_heavier() -> None:
    json_too = [[*argv, "--json"] for argv in KINEMATICS if argv[0] != "export"]  # (export has no --json)
    for argv in [*KINEMATICS, *json_too]:  # a fresh process each: what one command loads is not charged to the next
        probe = _KINEMATICS_PROBE.format(argv=argv, watched=(*HEAVY, *TYPES_ONLY, *OWN_LAYERS, *FILES_ONLY))
        done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True)
        code, printed, loaded = json.loads(done.stdout.splitlines()[-1])
        name = " ".join(argv)
        assert code == 0 and printed > 0, name  # it ran and printed its result
        assert loaded == ["numpy"], f"itech-arm {name} imports {', '.join(loaded)}"  # numpy: the check sees it


@pytest.mark.parametrize("columns", [None, "120", "45", "0", "-3", "wide"])
def test_the_help_is_as_wide_as_argparse_makes_it(monkeypatch: pytest.MonkeyPatch, columns: str | None) -> None:
    """:func:`common.terminal_columns` (which spares every start shutil's import) is the width argparse takes
    from ``shutil.get_terminal_size()``: ``COLUMNS``, else the terminal, else 80."""
    import shutil

    if columns is None:
        monkeypatch.delenv("COLUMNS", raising=False)
    else:
        monkeypatch.setenv("COLUMNS", columns)
    assert common.terminal_columns() == shutil.get_terminal_size().columns
    assert common.HelpFormatter("itech-arm")._width == argparse.HelpFormatter("itech-arm")._width
