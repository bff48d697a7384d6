"""The command line: every command runs, --json parses, errors are one line with a meaningful exit code."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from itech_arm.cli.main import main


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_model_fk_ik_json(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "model", "--json")
    assert code == 0 and json.loads(out)["LA"] == 0.24
    code, out, _ = run(capsys, "fk", "0", "90", "90", "90", "0", "0", "--deg", "--json")
    d = json.loads(out)
    assert code == 0 and np.allclose(d["tool"]["position"], [0.24, 0.36531, 0.0])
    code, out, _ = run(capsys, "ik", "--pose", "0.24", "0.36531", "0", "180", "0", "0", "--deg", "--json")
    assert code == 0 and np.allclose(np.degrees(json.loads(out)["q"]), [0, 90, 90, 90, 0, 0], atol=1e-6)  # JSON is SI
    code, out, _ = run(capsys, "ik", "--pose", "0.24", "0.36531", "0", "3.14159265", "0", "0", "--all", "--json")
    assert code == 0 and len(json.loads(out)["branches"]) == 8


def test_errors_are_one_line(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, _, err = run(capsys, "ik", "--pose", "2", "0", "0", "0", "0", "0")
    assert code == 3 and err.count("\n") == 1 and "out of reach" in err
    code, _, err = run(capsys, "ik", "--matrix", *(["1"] * 12), "0", "0", "0", "1")
    assert code == 2 and "not a rotation" in err and err.count("\n") == 1
    bad = tmp_path / "bad.toml"
    bad.write_text("format = 1\n")
    code, _, err = run(capsys, "model", "--arm", str(bad))
    assert code == 2 and str(bad) in err and err.count("\n") == 1
    code, _, err = run(capsys, "plan", "--from", *["0"] * 6, "--to", *["1"] * 6)
    assert code == 2 and "outside" in err  # shoulder2 = 0 is below its limit


def test_plan_writes_csv_and_png(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, _ = run(
        capsys,
        "plan",
        "--from",
        "0",
        "1.5",
        "1.5",
        "1.5",
        "0",
        "0",
        "--to",
        "0.5",
        "1.2",
        "1.0",
        "1.0",
        "0.3",
        "0.2",
        "--profile",
        "trapezoid",
        "--out",
        str(tmp_path),
        "--json",
    )
    assert code == 0
    d = json.loads(out)
    header = (tmp_path / "plan.csv").read_text().splitlines()[0].split(",")
    assert header[:2] == ["t", "q1"] and len(header) == 19
    assert (tmp_path / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert all(p <= v + 1e-9 for p, v in zip(d["peak_velocity"], d["velocity_limit"], strict=True))


def test_export_urdf_and_help(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    f = tmp_path / "arm.urdf"
    code, _, _ = run(capsys, "export", "urdf", str(f))
    assert code == 0 and "<robot" in f.read_text()
    for cmd in (["--help"], ["ik", "--help"], ["plan", "--help"], ["export", "urdf", "--help"]):
        with pytest.raises(SystemExit) as e:
            main(cmd)
        assert e.value.code == 0


def test_console_script_runs(tmp_path: Path) -> None:
    exe = Path(sys.executable).with_name("itech-arm")
    r = subprocess.run(
        [str(exe), "fk", "0", "1", "0", "1", "0", "0", "--json"], capture_output=True, text=True, check=False
    )
    assert r.returncode == 0 and "position" in json.loads(r.stdout)["tool"]
