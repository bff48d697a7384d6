"""An arm that is not its model (issue 12, point 5): ``--truth FILE`` on every task of the simulator sets the
simulated arm, while the controllers keep ``--arm``'s description."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from itech_arm.cli.main import main

SHIPPED = Path(__file__).resolve().parents[1] / "src" / "itech_arm" / "model" / "itech_arm.toml"


def _other(tmp_path: Path) -> Path:
    """The shipped arm with twice the friction of its description in every joint (the harmonic drives' back-
    driving friction is an assumption of the file, the first thing a real arm differs in)."""
    text, n = SHIPPED.read_text(), 0
    out = []
    for line in text.splitlines():
        if line.startswith("friction = {"):
            c = float(line.split("coulomb =")[1].split(",")[0])
            v = float(line.split("viscous =")[1].split("}")[0])
            line = f"friction = {{ coulomb = {2 * c:g}, viscous = {2 * v:g} }}"
            n += 1
        out.append(line)
    assert n == 6
    path = tmp_path / "other.toml"
    path.write_text("\n".join(out) + "\n")
    return path


def _track(capsys: pytest.CaptureFixture[str], *extra: str) -> dict[str, float]:
    code = main(["sim", "track", "--ideal", "--bandwidth", "20", "--json", *extra])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    return json.loads(cap.out)  # type: ignore[no-any-return]


def test_the_simulated_arm_is_the_truth_and_the_controller_keeps_its_model(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = _other(tmp_path)
    nominal = _track(capsys)
    same = _track(capsys, "--truth", str(SHIPPED))
    off = _track(capsys, "--truth", str(other))
    assert same["rms_error_mrad"] == pytest.approx(nominal["rms_error_mrad"], rel=1e-9)  # the truth is the model
    # twice the friction the description says: the arm tracks worse
    assert off["rms_error_mrad"] > 1.5 * nominal["rms_error_mrad"]
    # without --truth the simulated arm is --arm's (the computed-torque law of `sim track` uses no friction model,
    # so the same simulated arm tracks the same way)
    default = _track(capsys, "--arm", str(other))
    assert default["rms_error_mrad"] == pytest.approx(off["rms_error_mrad"], rel=1e-9)


def test_a_bad_truth_file_is_one_line_before_any_work(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "track", "--truth", str(tmp_path / "none.toml")]) == 2
    assert main(["impedance", "--backend", "hardware", "--truth", str(SHIPPED), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "none.toml" in err and "on hardware the arm is what it is" in err and "Traceback" not in err
