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


# --- every key known, every number in its range with its unit (issue 14, item 1) ------------------------------


def _leaves(doc: object, path: tuple[object, ...] = ()):  # type: ignore[no-untyped-def]
    """Every numeric leaf of a parsed document, as a path of keys and indices."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _leaves(v, (*path, i))
    elif isinstance(doc, int | float) and not isinstance(doc, bool) and path != ("format",):
        yield path


def _field(path: tuple[object, ...]) -> str:
    """The field name our messages use: ``joint[2].friction.coulomb``, ``home.q[1]``."""
    out = ""
    for k in path:
        if isinstance(k, int):
            out += f"[{k + 1}]" if out in ("joint", "link") else f"[{k}]"
        else:
            out += f".{k}" if out else str(k)
    return out


def _set(doc: dict, path: tuple[object, ...], value: object) -> dict:  # type: ignore[type-arg]
    import copy

    new = copy.deepcopy(doc)
    node = new
    for k in path[:-1]:
        node = node[k]  # type: ignore[index]
    node[path[-1]] = value  # type: ignore[index]
    return new


LEAVES = list(_leaves(tomllib.loads(shipped_text())))


@pytest.mark.parametrize("path", LEAVES, ids=_field)
def test_every_number_out_of_range_is_named_with_value_range_and_unit(path: tuple[object, ...]) -> None:
    from itech_arm.model.description import parse_description

    doc = tomllib.loads(shipped_text())
    for bad in (1e13, math.inf, "12"):
        with pytest.raises(DescriptionError) as exc:
            parse_description(_set(doc, path, bad), "arm.toml")
        msg = str(exc.value)
        assert msg.startswith(f"arm.toml: {_field(path)}: ") and "\n" not in msg, msg
        assert repr(bad) in msg, msg
        if bad == 1e13:
            assert "must be " in msg and (" between " in msg or " positive and at most " in msg), msg


def test_units_are_named() -> None:
    from itech_arm.model.description import parse_description

    doc = tomllib.loads(shipped_text())
    cases = {
        ("geometry", "LA"): "must be positive and at most 5 m, got -0.24 m",
        ("link", 1, "mass"): "must be positive and at most 1000 kg, got 0.0 kg",
        ("joint", 0, "friction", "viscous"): "must be between 0 and 10,000 Nm s/rad, got -1.0 Nm s/rad",
        ("actuator", "ec90_cpl20", "rotor_inertia"): "must be between 0 and 10 kg m^2, got -1.0 kg m^2",
        ("actuator", "ec90_cpl20", "encoder_counts"): "must be a whole number, positive and at most 2,147,483,648 "
        "counts per motor turn, got 8192.5 counts per motor turn",
        ("driver", "max_current"): "must be positive and at most 1000 A, got 0.0 A",
    }
    values = {("geometry", "LA"): -0.24, ("link", 1, "mass"): 0.0, ("actuator", "ec90_cpl20", "encoder_counts"): 8192.5}
    for path, want in cases.items():
        with pytest.raises(DescriptionError) as exc:
            parse_description(_set(doc, path, values.get(path, -1.0 if "current" not in path[-1] else 0.0)), "a")
        assert str(exc.value) == f"a: {_field(path)}: {want}"


@pytest.mark.parametrize(
    ("path", "key", "message"),
    [
        ((), "jiont", "a: unknown key 'jiont' (did you mean 'joint'?)"),
        (("geometry",), "LX", "a: geometry: unknown key 'LX' (known: LA, LF, LE)"),
        (("link", 1), "mas", "a: link[2]: unknown key 'mas' (did you mean 'mass'?)"),
        (("joint", 2), "frction", "a: joint[3]: unknown key 'frction' (did you mean 'friction'?)"),
        (("joint", 0, "dh"), "alfa", "a: joint[1].dh: unknown key 'alfa' (did you mean 'alpha'?)"),
        (("joint", 0, "limits"), "uper", "a: joint[1].limits: unknown key 'uper' (did you mean 'upper'?)"),
        (("joint", 0, "friction"), "colomb", "a: joint[1].friction: unknown key 'colomb' (did you mean 'coulomb'?)"),
        (
            ("actuator", "ec60_cpl17"),
            "rotor_intertia",
            "a: actuator.ec60_cpl17: unknown key 'rotor_intertia' (did you mean 'rotor_inertia'?)",
        ),
        (("sensor",), "ofset", "a: sensor: unknown key 'ofset' (did you mean 'offset'?)"),
        (("pen",), "radios", "a: pen: unknown key 'radios' (did you mean 'radius'?)"),
        (("tool",), "rpy_deg", "a: tool: unknown key 'rpy_deg' (did you mean 'rpy'?)"),
        (("mounting",), "gravity", "a: mounting: unknown key 'gravity' (did you mean 'gravity_body'?)"),
        (("home",), "qq", "a: home: unknown key 'qq' (did you mean 'q'?)"),
        (("driver",), "voltage", "a: driver: unknown key 'voltage' (did you mean 'supply_voltage'?)"),
    ],
)
def test_unknown_keys_are_refused_with_the_closest_known_name(path: tuple[object, ...], key: str, message: str) -> None:
    from itech_arm.model.description import parse_description

    doc = tomllib.loads(shipped_text())
    node = doc
    for k in path:
        node = node[k]  # type: ignore[index]
    node[key] = 1.0  # type: ignore[index]
    with pytest.raises(DescriptionError) as exc:
        parse_description(doc, "a")
    assert str(exc.value) == message


def test_written_descriptions_still_load() -> None:
    """The writer (identification, perturbed arms) writes only keys the reader knows."""
    from itech_arm.model.writer import dump_description, perturbed

    d = perturbed(load_description(), 0.2, seed=3)
    from itech_arm.model.description import parse_description

    again = parse_description(tomllib.loads(dump_description(d)), "w")
    assert again.links[1].mass == d.links[1].mass
