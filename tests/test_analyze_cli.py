"""``itech-arm analyze``: run directories, --json, and one-line errors with meaningful exit codes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from itech_arm.cli.main import main

PNG = b"\x89PNG\r\n\x1a\n"


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_torque_writes_run_directory(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, _ = run(
        capsys, "analyze", "torque", "--to", "20", "60", "30", "60", "10", "10", "--deg", "--payload", "1.5",
        "--profile", "trapezoid", "--rate", "100", "--out", str(tmp_path), "--json",
    )  # fmt: skip
    assert code == 0
    d = json.loads(out)
    assert d["payload_kg"] == 1.5 and d["profile"] == "trapezoid" and len(d["joints"]) == 6
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t" and "tau_gear6" in header and len(header) == 37
    assert json.loads((tmp_path / "metrics.json").read_text())["run"]["command"] == "analyze torque"
    assert (tmp_path / "torque.png").read_bytes()[:8] == PNG
    code, out, _ = run(capsys, "analyze", "torque", "--rate", "50")  # text, defaults: extended pose to home
    assert code == 0 and "within limits: yes" in out and "shoulder2" in out


def test_torque_from_poses_and_check(capsys: pytest.CaptureFixture[str]) -> None:
    # by IK from tool poses: the home pose's tool point, then 5 cm lower
    code, out, _ = run(capsys, "fk", "0", "90", "90", "90", "0", "0", "--deg", "--json")
    tool = json.loads(out)["tool"]
    p, a = tool["position"], tool["zyx"]
    pose = [str(v) for v in p + a]
    lower = [str(p[0] + 0.05), str(p[1]), str(p[2])] + [str(v) for v in a]
    code, out, _ = run(capsys, "analyze", "torque", "--from-pose", *pose, "--to-pose", *lower, "--rate", "50", "--json")
    assert code == 0
    assert json.loads(out)["waypoints"][0] == pytest.approx([0, math.pi / 2, math.pi / 2, math.pi / 2, 0, 0], abs=1e-9)
    code, out, _ = run(capsys, "analyze", "torque", "--payload", "40", "--rate", "50", "--check")
    assert code == 1 and "within limits: NO" in out and "not met" in out


def test_payload_json_and_files(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, _ = run(
        capsys, "analyze", "payload", "--profile", "cubic", "--point", "wrist", "--masses", "paper_total",
        "--rate", "30", "--tol", "0.01", "--out", str(tmp_path), "--json",
    )  # fmt: skip
    assert code == 0
    d = json.loads(out)
    assert [r["label"] for r in d["readings"]] == ["wrist, 7.2 kg"]
    assert d["readings"][0]["link_mass_total"] == pytest.approx(7.2)
    assert (tmp_path / "payload.png").read_bytes()[:8] == PNG
    rows = (tmp_path / "payload.csv").read_text().splitlines()
    assert rows[0].startswith("point,masses,profile") and len(rows) == 1 + 2 * (6 + 1)  # 2 starts
    code, out, _ = run(capsys, "analyze", "payload", "--profile", "quintic", "--point", "tool", "--rate", "30")
    assert code == 0 and "paper" in out and "shoulder 2 holding torque" in out and "29.18" in out


def test_workspace_json(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out, _ = run(
        capsys, "analyze", "workspace", "--samples", "20000", "--voxel", "0.06", "--out", str(tmp_path), "--json"
    )
    assert code == 0
    d = json.loads(out)
    assert d["volume_inner_m3"] < d["volume_m3"] < d["volume_outer_m3"]
    assert len(d["bbox_min"]) == 3 and (tmp_path / "workspace.png").read_bytes()[:8] == PNG
    code, out, _ = run(capsys, "analyze", "workspace", "--samples", "5000", "--voxel", "0.08")
    assert code == 0 and "m^3" in out and "bounding box" in out


@pytest.mark.parametrize(
    ("argv", "code", "message"),
    [
        (["torque", "--payload", "-1"], 2, "payload"),
        (["torque", "--from", "0", "0", "0", "0", "0", "0"], 2, "outside"),
        (["torque", "--to-pose", "2", "0", "0", "0", "0", "0"], 3, "out of reach"),
        (["torque", "--rate", "0"], 2, "rate"),
        (["torque", "--duration", "0.01"], 2, "duration"),
        (["payload", "--stroke", "0"], 2, "stroke"),
        (["payload", "--payload", "nan"], 2, "payload"),
        (["payload", "--tol", "0", "--profile", "cubic"], 2, "tolerance"),
        (["workspace", "--voxel", "0"], 2, "voxel"),
        (["workspace", "--samples", "0"], 2, "samples"),
    ],
)
def test_bad_input_is_one_line(capsys: pytest.CaptureFixture[str], argv: list[str], code: int, message: str) -> None:
    got, out, err = run(capsys, "analyze", *argv)
    assert got == code and message in err and err.count("\n") == 1 and out == ""


def test_help(capsys: pytest.CaptureFixture[str]) -> None:
    for sub in ("torque", "payload", "workspace"):
        with pytest.raises(SystemExit) as e:
            main(["analyze", sub, "--help"])
        assert e.value.code == 0
        assert "--json" in capsys.readouterr().out
