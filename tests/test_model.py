"""The description file: content from the paper, and one clear error per bad field."""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from itech_arm import Arm, DescriptionError
from itech_arm.model import load_description


def shipped_text() -> str:
    return resources.files("itech_arm.model").joinpath("itech_arm.toml").read_text()


def test_paper_values() -> None:
    d = load_description()
    assert [j.dh.alpha for j in d.joints] == pytest.approx(
        [0, -math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, -math.pi / 2]
    )
    assert [j.dh.d for j in d.joints] == pytest.approx([0, 0, 0.240, 0, 0.199, 0])
    assert all(j.dh.a == 0 for j in d.joints)
    assert pytest.approx(0.439) == d.LA + d.LF
    assert pytest.approx(0.60531) == d.LA + d.LF + d.LE
    assert [link.mass for link in d.links] == pytest.approx([1.45, 1.78, 1.15, 1.45, 1.15, 1.45])
    assert d.joints[0].actuator.torque_limit == pytest.approx(71.0)
    assert d.joints[1].actuator.motor_torque_at_joint == pytest.approx(71.04)
    assert "EC 90" in d.joints[0].actuator.motor and "CPL-20" in d.joints[1].actuator.gear
    assert all("EC 60" in j.actuator.motor and "CPL-17" in j.actuator.gear for j in d.joints[2:])
    # theta2 and theta4 are kept away from 0 in software and never reach pi
    for k in (1, 3):
        assert d.joints[k].lower > 0 and d.joints[k].upper < math.pi
    np.testing.assert_allclose(d.mounting.gravity, [9.81, 0, 0])
    # armature = rotor inertia x ratio^2 outweighs the wrist link inertia
    assert d.armature[5] > 100 * max(d.links[5].inertia)


def test_every_com_inside_its_link() -> None:
    d = load_description()
    lengths = [0.05, 0.05, d.LA, 0.05, d.LF, 0.05]
    for link, L in zip(d.links, lengths, strict=True):
        assert np.linalg.norm(link.com) <= L


def test_from_file_round_trip(tmp_path: Path) -> None:
    p = tmp_path / "arm.toml"
    p.write_text(shipped_text())
    a = Arm.from_file(p)
    np.testing.assert_allclose(a.fk(a.home), Arm.default().fk(a.home))


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda s: s.replace("LA = 0.240", "LA = -0.240"), "geometry.LA: must be positive"),
        (lambda s: s.replace("LA = 0.240", 'LA = "abc"'), "geometry.LA: expected a number"),
        (
            lambda s: s.replace(
                "limits = { lower = 0.0873, upper = 2.7925 }", "limits = { lower = 3.0, upper = 2.7925 }"
            ),
            "joint[2].limits",
        ),
        (lambda s: s.replace('actuator = "ec60_cpl17"', 'actuator = "nope"', 1), "joint[3].actuator: unknown actuator"),
        (lambda s: s.replace("mass = 1.78", "mass = 0.0"), "link[2].mass: must be positive"),
        (lambda s: s.replace("format = 1", "format = 99"), "format: unsupported format"),
        (lambda s: s.replace("[pen]\nmass = 0.030\n", "[pen]\n"), "pen.mass: missing"),
        (lambda s: s.replace("torque_limit = 71.0 ", "torque_limit = 500.0 "), "exceeds the gear's repeated peak"),
        (
            lambda s: s.replace(
                "inertia = [1.7128e-03, 1.7128e-03, 1.4681e-03", "inertia = [1.7128e-03, 1.7128e-03, 9.0e-03"
            ),
            "link[1].inertia: not a physical inertia",
        ),
        (lambda s: s.replace('d = "LA"', 'd = "LX"'), "unknown length 'LX'"),
        (
            lambda s: s.replace(
                "q = [0.0, 1.5708, 1.5708, 1.5708, 0.0, 0.0]", "q = [0.0, 0.0, 1.5708, 1.5708, 0.0, 0.0]"
            ),
            "home.q[1]",
        ),
    ],
)
def test_invalid_field_named(tmp_path: Path, edit, field: str) -> None:  # type: ignore[no-untyped-def]
    text = edit(shipped_text())
    assert text != shipped_text(), "the edit did not apply"
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(DescriptionError) as exc:
        Arm.from_file(p)
    msg = str(exc.value)
    assert msg.startswith(str(p)) and field in msg and "\n" not in msg


def test_not_toml_and_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "x.toml"
    p.write_text("this is = = not toml")
    with pytest.raises(DescriptionError, match="not valid TOML"):
        load_description(p)
    with pytest.raises(DescriptionError, match="cannot read"):
        load_description(tmp_path / "missing.toml")


def test_shipped_file_is_plain_toml() -> None:
    doc = tomllib.loads(shipped_text())
    assert doc["format"] == 1 and len(doc["joint"]) == 6 and len(doc["link"]) == 6
