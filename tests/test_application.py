"""The application stage (Eq. 34-38) and the impedance study (Eq. 39-41) in closed loop on the simulator."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from itech_arm import Arm
from itech_arm.cli.main import main
from itech_arm.control.hybrid import ReferenceUpdate, condition_reference, selection_matrices, unit_step
from itech_arm.control.impedance import modification_gains
from itech_arm.control.surface import ContactModel, SurfaceObserver
from itech_arm.tasks.apply import apply, metrics_for
from itech_arm.tasks.demonstrations import word
from itech_arm.tasks.impedance_circle import CircleSetup, impedance_run
from itech_arm.tasks.two_stage import LearnSetup, TeachSetup, learn, teach

ARM = Arm.default()


@pytest.fixture(scope="module")
def learned_IT(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("learn_IT")
    rec, _ = teach(ARM, TeachSetup(word("IT")))
    learned, _ = learn(ARM, rec, LearnSetup(K=1.0), out=out)
    return learned, out


@given(st.floats(-5, 5), st.floats(-5, 5))
def test_selection_matrices_complement_and_case_table(f_r: float, f_s: float) -> None:
    S, Sf = selection_matrices(f_r, f_s)
    np.testing.assert_array_equal(S + Sf, np.eye(6))
    assert np.diag(Sf).tolist()[:1] + np.diag(Sf).tolist()[2:] == [0.0] * 5  # only y switches
    assert Sf[1, 1] == float(unit_step(f_r) or unit_step(f_s))  # Eq. 37: OR
    assert S[1, 1] == float(not (unit_step(f_r) or unit_step(f_s)))  # Eq. 36: NOR


def test_eq38_moves_the_reference_only_in_contact_and_beyond_eps() -> None:
    r = ReferenceUpdate(eps=0.002, dt=0.001)
    for _ in range(1000):
        r.update(e_y=0.001, f_s=3.0)  # inside the dead band
    assert r.offset == 0.0
    for _ in range(1000):
        r.update(e_y=0.01, f_s=0.0)  # no contact
    assert r.offset == 0.0
    for _ in range(1000):
        r.update(e_y=0.01, f_s=3.0)
    assert r.offset == pytest.approx(-0.01)


def test_reference_conditioning_clips_rates_both_ways() -> None:
    f = np.zeros(1000)
    f[400:420] = 10.0  # a 20 ms spike
    f[500:800] = 3.0
    g = condition_reference(f, 1000.0, 25.0)
    assert np.abs(np.diff(g)).max() <= 0.025 + 1e-12
    assert g.max() <= 3.0 + 1e-9 and g[650] == pytest.approx(3.0)
    assert (g >= 0).all()


def test_surface_observer_finds_a_sinusoidal_plate() -> None:
    cm = ContactModel(10_000.0, 100.0, 0.40)
    ob = SurfaceObserver(cm, 0.001)
    rng = np.random.default_rng(0)
    for k in range(8000):
        t = k * 0.001
        s = 0.02 * np.sin(1.7 * t + 0.3)
        touching = (k // 1500) % 2 == 0  # in contact 1.5 s out of 3: the gaps between letters
        f = 2.5 + rng.normal(0, 0.03) if touching else 0.0
        ob.observe(t, 0.40 + s + 2.5 / 10_000.0, f)
    assert ob.confident and ob.omega == pytest.approx(1.7, rel=0.01)
    t = 9.0  # a prediction into a gap
    s, sd, _ = ob.predict(t)
    assert s == pytest.approx(0.02 * np.sin(1.7 * t + 0.3), abs=3e-4)
    assert sd == pytest.approx(0.02 * 1.7 * np.cos(1.7 * t + 0.3), abs=5e-3)


def test_contact_identification() -> None:
    t = np.arange(2000) * 0.001
    y = 0.4 + 2e-4 * (1.2 - np.cos(3.0 * t))
    yd = 2e-4 * 3.0 * np.sin(3.0 * t)
    f = 9000 * (y - 0.4) + 80 * yd
    cm = ContactModel.identify(y, yd, f, np.array([0, 1.0, 0]))
    assert cm.stiffness == pytest.approx(9000, rel=1e-6) and cm.damping == pytest.approx(80, rel=1e-4)
    with pytest.raises(ValueError, match="fewer than 10"):
        ContactModel.identify(y, yd, np.zeros_like(y), np.array([0, 1.0, 0]))


def test_metrics_count_a_missed_stroke_fully() -> None:
    t = np.arange(2000) * 0.001
    f_ref = np.where((t > 0.5) & (t < 1.5), 2.0, 0.0)
    p = np.zeros((2000, 3))
    m = metrics_for(t, p, p, np.zeros(2000), f_ref, np.array([0, 1.0, 0]))
    assert m["force_rms_error_pct"] == pytest.approx(100.0) and m["out_of_contact_pct"] == pytest.approx(100.0)
    assert m["recontact_peak_ratio"] == float("inf")


def test_hybrid_on_a_still_plate(learned_IT, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    learned, _ = learned_IT
    m = apply(ARM, learned, plate="still", probe=0.0, out=tmp_path)
    assert m["inplane_rms_mm"] < 1.0
    assert m["force_rms_error_pct"] < 15.0
    assert m["out_of_contact_pct"] < 2.0
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in ("x", "z", "x_ref", "z_ref", "f_ref", "f_contact"):
        assert col in header
    assert (tmp_path / "fig9.png").exists() and (tmp_path / "force.png").exists()


def test_hybrid_follows_the_moving_plate_after_the_probe(learned_IT) -> None:  # type: ignore[no-untyped-def]
    learned, _ = learned_IT
    m = apply(ARM, learned, plate="sine", probe=5.0)
    assert m["surface_observer"]["confident"]
    assert m["surface_observer"]["omega"] == pytest.approx(2.0, rel=0.01)
    assert m["inplane_rms_mm"] < 1.0
    assert m["out_of_contact_pct"] < 5.0
    assert m["recontact_peak_ratio"] < 2.5
    assert m["force_rms_error_pct"] < 15.0


def test_eq38_alone_is_worse_than_prediction_on_the_moving_plate(learned_IT) -> None:  # type: ignore[no-untyped-def]
    learned, _ = learned_IT
    eq38 = apply(ARM, learned, plate="sine", probe=5.0, reference_update="eq38")
    pred = apply(ARM, learned, plate="sine", probe=5.0, reference_update="predict")
    assert pred["force_rms_error_pct"] < eq38["force_rms_error_pct"]


def test_impedance_gains_give_the_desired_stiffness() -> None:
    kf1, kf2 = modification_gains([100.0, np.inf], [50.0, 0.0], [20_000.0, 20_000.0], [2_000.0, 2_000.0])
    K1, K2 = 20_000.0, 2_000.0
    z0 = K1 / (1 + K1 * kf1[0])  # Z(0)
    assert z0 == pytest.approx(100.0)
    h = 1e-6
    z = lambda s: (K1 + K2 * s) / (1 + K1 * kf1[0] + K2 * kf2[0] * s)  # noqa: E731
    assert (z(h) - z(-h)) / (2 * h) == pytest.approx(50.0, rel=1e-4)
    assert kf1[1] == 0.0 and kf2[1] == 0.0


def test_impedance_circle_on_the_moving_plate(tmp_path: Path) -> None:
    m = impedance_run(ARM, CircleSetup(plate="sine", duration=8.0, plate_start=2.0, plate_stop=6.0), out=tmp_path)
    assert m["rms_error_mm"] < 2.0
    assert m["contact_fraction"] > 0.95
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in ("x", "y", "z", "x_ref", "y_ref", "z_ref"):
        assert col in header


def test_apply_cli(learned_IT, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    _, learn_dir = learned_IT
    code = main(["apply", str(learn_dir), "--plate", "still", "--probe", "0", "--out", str(tmp_path), "--json"])
    assert code == 0
    d = json.loads(capsys.readouterr().out)
    assert d["strokes"] >= 2
    assert main(["apply", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2


def test_estimated_normal_keeps_the_targets_on_a_tilted_plate(learned_IT) -> None:  # type: ignore[no-untyped-def]
    import math

    learned, _ = learned_IT
    known = apply(ARM, learned, plate="still", probe=5.0, tilt=math.radians(20.0))
    est = apply(ARM, learned, plate="still", probe=5.0, tilt=math.radians(20.0), estimate_normal=True)
    assert est["normal_error_deg_final"] < 1.0 and known["normal_error_deg_final"] == pytest.approx(20.0, abs=0.1)
    assert known["inplane_rms_mm"] > 1.0  # told the wrong normal, the pen slides across the tilted plate
    assert est["inplane_rms_mm"] < 1.0 and est["force_rms_error_pct"] < 12.0
