"""One-stage teaching: the observer-driven guidance, its recording (demonstration file version 2), the command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from itech_arm import Arm
from itech_arm.cli.main import main
from itech_arm.control.one_stage import ObserverGuidance, deadband
from itech_arm.dynamics.observer import MomentumObserver
from itech_arm.run import demo_file as recording
from itech_arm.tasks.demonstrations import word
from itech_arm.tasks.one_stage_teaching import OneStageSetup, model_error, teach_one_stage, with_friction


@pytest.fixture(scope="module")
def low_friction(arm: Arm) -> Arm:
    return Arm(with_friction(arm.description, 0.1))


@pytest.fixture(scope="module")
def taught(low_friction: Arm, tmp_path_factory: pytest.TempPathFactory) -> tuple[recording.Recording, dict, Path]:  # type: ignore[type-arg]
    out = tmp_path_factory.mktemp("one_stage")
    rec, m = teach_one_stage(low_friction, low_friction, OneStageSetup(word("I")), out=out)
    return rec, m, out


def test_one_stage_records_motion_and_force_in_one_session(
    taught: tuple[recording.Recording, dict, Path],  # type: ignore[type-arg]
) -> None:
    rec, m, _ = taught
    assert rec.kind == "one_stage"
    # the wrist sensor, free of the operator, measures the contact force itself
    assert m["mean_relative_error"] < 0.02 and m["samples_above_1N"] > 300
    assert m["contact_fraction_in_strokes"] > 0.9
    assert m["mean_force_in_strokes"] == pytest.approx(m["planned_force"], rel=0.25)
    assert m["operator_time_s"] == m["session_time_s"]
    # the observer follows the true external torque (operator + contact) closely in this low-friction arm
    assert max(m["observer_error_rms_Nm"]) < 0.5


def test_one_stage_file_is_version_2_and_round_trips(
    taught: tuple[recording.Recording, dict, Path],  # type: ignore[type-arg]
    tmp_path: Path,
) -> None:
    rec, _, out = taught
    back = recording.load(out)
    assert back.kind == "one_stage" and back.meta()["version"] == 2
    np.testing.assert_array_equal(back["f_learned"], rec["f_learned"])
    assert back["residual"].shape == (rec.n, 6)
    # a stage-1 file is still written as version 1, so older readers keep reading it
    assert recording.Recording("stage1", 1000.0, {}, {}).meta()["version"] == 1
    # a one-stage recording claiming version 1 is refused: the kind came with version 2
    meta = {**back.meta(), "version": 1}
    bad = tmp_path / "bad.npz"
    np.savez(bad, meta=np.array(json.dumps(meta)), **back.arrays)
    with pytest.raises(recording.DemoFileError, match="needs version 2"):
        recording.load(bad)
    no_force = recording.Recording("one_stage", 1000.0, {k: v for k, v in back.arrays.items() if k != "f_learned"})
    with pytest.raises(recording.DemoFileError, match="needs f_learned"):
        recording.save(tmp_path / "x.npz", no_force)


def test_static_friction_hides_the_operator_from_the_observer(arm: Arm, low_friction: Arm) -> None:
    """The physical limit: a joint stuck in its harmonic drive's friction holds the operator's torque and
    neither the currents nor the encoders change, so guiding from the observer degrades with friction."""
    _, full = teach_one_stage(arm, arm, OneStageSetup(word("I")))
    _, low = teach_one_stage(low_friction, low_friction, OneStageSetup(word("I")))
    assert full["contact_fraction_in_strokes"] < low["contact_fraction_in_strokes"] - 0.15
    assert full["hand_path_lag_rms_mm"] > 1.5 * low["hand_path_lag_rms_mm"]
    assert full["hand_force_peak"] > 2.0 * low["hand_force_peak"]  # the operator must break the friction by hand


def test_guidance_reads_only_encoders_and_currents(arm: Arm) -> None:
    seen: list[np.ndarray] = []

    def measure(tau: np.ndarray) -> np.ndarray:
        seen.append(tau.copy())
        return tau

    obs = MomentumObserver(arm.description, 100.0)
    ctrl = ObserverGuidance(arm, obs, measure)
    from itech_arm.robot import State

    q = arm.home
    s = State(0.0, q, np.zeros(6), np.full(6, np.nan))  # the wrist sensor's reading is never used
    c1 = ctrl.update(s)
    c2 = ctrl.update(s._replace(t=0.001))
    assert np.isfinite(c1.value).all() and np.isfinite(c2.value).all()
    np.testing.assert_allclose(seen[1], c1.value)  # the observer got the drivers' report of the last command
    np.testing.assert_allclose(c1.value, arm.gravity_torque(q), atol=1e-9)  # at rest, nothing felt: hold
    with pytest.raises(ValueError, match="deadband"):
        ObserverGuidance(arm, obs, measure, band=-1.0)
    np.testing.assert_array_equal(deadband(np.array([3.0, -0.1]), np.array([1.0, 1.0])), [2.0, 0.0])


def test_model_error_scales_the_inertia(arm: Arm) -> None:
    d = model_error(arm.description, inertia=0.1, friction=-0.5)
    assert [a.mass for a in d.links] == pytest.approx([1.1 * b.mass for b in arm.description.links])
    np.testing.assert_allclose(d.armature, 1.1 * arm.description.armature)
    assert d.joints[0].coulomb == pytest.approx(0.5 * arm.description.joints[0].coulomb)
    D0, D1 = arm.mass_matrix(arm.home), Arm(d).mass_matrix(arm.home)
    np.testing.assert_allclose(np.diag(D1), 1.1 * np.diag(D0), rtol=0.01)  # the sensor and pen are not scaled


def test_cli_teach_one_stage(low_friction: Arm, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    from itech_arm.model.writer import write_description

    f = write_description(tmp_path / "low.toml", low_friction.description)
    out = tmp_path / "t"
    code = main(["teach", "--one-stage", "--demo", "word", "--text", "I", "--arm", str(f), "--out", str(out), "--json"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["contact_fraction_in_strokes"] > 0.9
    for name in ("demo.npz", "timeseries.csv", "metrics.json", "one_stage.png", "observer.png"):
        assert (out / name).exists()
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert "r1" in header and "tau_ext_true6" in header and "F_tool_est_fx" in header
    assert main(["teach", "--one-stage", "--band", "-1", "--out", str(tmp_path / "u")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
