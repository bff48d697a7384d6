"""Collision detection: thresholds, the detector, the obstacle scenario with its reactions, pushes, false alarms."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from itech_arm import Arm
from itech_arm.cli.main import main
from itech_arm.control.collision import CollisionDetector, Thresholds, accel_band, slow_mask
from itech_arm.run.backend import Backend
from itech_arm.sim import PlateConfig
from itech_arm.tasks import collide as col
from itech_arm.tasks.collision_replay import alarms
from itech_arm.tasks.collision_sessions import record_demos

# The monitor's behaviour on exact encoders (--ideal). On the realistic default (whole counts, the drive's 4 ms
# velocity estimate) the residual carries about 1 Nm of velocity-estimate noise: the fixed thresholds below then
# raise a false alarm before the forearm reaches the obstacle (measured at 0.75 s), and thresholds calibrated
# on that noise catch 1 of 6 pushes of 20 N within 20 ms (target 5): a finding for issue 12, not hidden here.
EXACT = Backend(ideal=True)


def _thresholds(arm: Arm) -> Thresholds:
    fc = np.array([j.coulomb for j in arm.description.joints])
    return Thresholds(np.full(6, 0.4), accel_band(arm, 0.02), 1.5 * fc)


def test_thresholds_grow_with_acceleration_and_where_a_joint_sticks(arm: Arm) -> None:
    th = _thresholds(arm)
    slow = np.array([True, False, False, False, False, False])
    a = th.at(np.zeros(6), np.zeros(6, dtype=bool))
    b = th.at(np.full(6, 2.0), slow)
    assert (b > a).all()
    assert b[0] - a[0] == pytest.approx(th.stick[0] + 2.0 * th.accel[0])
    back = Thresholds.from_dict(json.loads(json.dumps(th.to_dict())))
    np.testing.assert_array_equal(back.stick, th.stick)
    with pytest.raises(ValueError, match="base must be 6 numbers"):
        Thresholds.from_dict({**th.to_dict(), "base": [1, 2]})
    with pytest.raises(ValueError, match="malformed"):
        Thresholds.from_dict({"accel": [0] * 6})


def test_detector_latches_the_first_joint_over_its_threshold() -> None:
    det = CollisionDetector(Thresholds(np.ones(6), np.zeros(6), np.full(6, 5.0)))
    none = np.zeros(6, dtype=bool)
    assert not det.check(0.0, np.full(6, 0.9), np.zeros(6), none)
    r = np.array([0.0, 0.0, 1.5, 0.0, -2.0, 0.0])
    stuck = np.array([False, False, False, False, True, False])  # joint 5 sticks: its band is 6 Nm
    assert det.check(0.001, r, np.zeros(6), stuck)
    assert det.detection is not None and det.detection.joints == (2,) and det.detection.t == 0.001
    assert det.check(0.002, np.zeros(6), np.zeros(6), none)  # latched
    det.reset()
    assert not det.check(0.003, np.zeros(6), np.zeros(6), none)


def test_slow_mask_looks_before_and_after() -> None:
    qd = np.full((200, 6), 0.5)
    qd[100, 2] = 0.0
    m = slow_mask(qd, 1000.0, speed=0.02, window=0.01)
    assert m[90:111, 2].all() and not m[88, 2] and not m[113, 2] and not m[:, 0].any()


@pytest.mark.parametrize("reaction", ["stop", "compliant", "none"])
def test_forearm_hits_a_soft_obstacle(arm: Arm, reaction: str) -> None:
    m = col.collide(arm, arm, _thresholds(arm), reaction=reaction, stiffness=3000.0, backend=EXACT)
    assert m["contact_onset_s"] is not None and not m["alarm_before_contact"]
    assert m["delay_ms"] is not None and m["delay_ms"] <= 20.0
    assert m["force_at_detection_N"] < 25.0
    if reaction == "none":
        assert m["final_force_N"] > 100.0  # the arm keeps pushing: why a reaction is needed
    elif reaction == "stop":
        assert m["peak_force_N"] < 30.0 and m["final_force_N"] < 5.0
    else:
        assert m["final_force_N"] < 2.0


def test_rigid_obstacle_is_detected_at_once(arm: Arm, tmp_path: Path) -> None:
    m = col.collide(arm, arm, _thresholds(arm), reaction="stop", stiffness=None, out=tmp_path, backend=EXACT)
    assert m["delay_ms"] is not None and m["delay_ms"] <= 2.0
    assert (tmp_path / "collision.png").stat().st_size > 10_000
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert "r_unexplained1" in header and "tau_ext_elsewhere_true6" in header and "obstacle_force" in header


@pytest.fixture(scope="module")
def writing(arm: Arm) -> tuple[list[object], Thresholds]:
    recs = record_demos(arm, [("word", "IT")], PlateConfig(), seed=0)
    th, info, _ = col.calibrate(arm, arm, recs, seed=5, margin=3.0, backend=EXACT)  # a short calibration: a wide margin
    assert info["duration_s"] > 5.0 and max(info["slow_fraction"]) > 0.1
    return recs, th


def test_writing_is_explained_by_the_wrist_sensor_and_raises_no_alarm(
    arm: Arm, writing: tuple[list[object], Thresholds]
) -> None:
    recs, th = writing
    assert (th.stick > th.base).any()  # joints that stick need the wide band
    m, log, ml, quiet = col.false_alarms(arm, arm, recs, th, minutes=0.4, seed=77, backend=EXACT)  # type: ignore[arg-type]
    assert alarms(quiet, th) == []  # the offline evaluation agrees with the monitor
    assert m["false_alarms"] == 0 and m["pen_contact_fraction"] > 0.2
    assert max(m["max_residual_over_threshold"]) < 1.0
    # the pen's contact is in the residual, and the wrist sensor's share takes it out
    k = log.n
    in_contact = log.contact_force[:k] > 1.0
    r, u, s = ml.residual[:k][in_contact], ml.unexplained[:k][in_contact], ml.true_external[:k][in_contact]
    share = r - u  # the sensor's (filtered) share, against the true torque of the pen's contact
    assert np.abs(s).max() > 0.3
    assert np.sqrt(np.mean((share - s) ** 2)) < 0.2 * np.sqrt(np.mean(s**2))
    np.testing.assert_allclose(ml.true_elsewhere[:k], 0.0, atol=1e-9)


def test_pushes_of_20N_are_detected_within_20ms(arm: Arm, writing: tuple[list[object], Thresholds]) -> None:
    recs, th = writing
    m, _, _, _, dets, trace = col.impacts(arm, arm, recs, th, count=6, force=20.0, seed=3, backend=EXACT)  # type: ignore[arg-type]
    assert [int(round(d.t * 1000)) for d in dets] == alarms(trace, th)  # offline = online
    assert m["pushes"] == 6 and m["false_alarms_outside_pushes"] == 0
    assert m["within_20ms"] >= 5  # a push on joints that all stick in their friction can go unseen
    assert m["delay_ms_median"] < 10.0


def test_cli_collide(arm: Arm, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    th = tmp_path / "th.json"
    th.write_text(json.dumps(_thresholds(arm).to_dict()))
    code = main(
        ["sim", "collide", "--out", str(tmp_path / "c"), "--thresholds", str(th), "--impacts", "0", "--ideal", "--json"]
    )
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert data["collision"]["delay_ms"] <= 20.0
    assert (tmp_path / "c" / "collision" / "collision.png").exists() and (tmp_path / "c" / "metrics.json").exists()
    (tmp_path / "bad.json").write_text("{")
    assert main(["sim", "collide", "--out", str(tmp_path / "d"), "--thresholds", str(tmp_path / "bad.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--thresholds" in err[0]
    assert main(["sim", "collide", "--out", str(tmp_path / "d"), "--margin", "0.5"]) == 2
