"""Writing a description file: an :class:`ArmDescription` back to TOML that :func:`load_description` reads.

Used by the identification (an identified arm is written as a description file next to the nominal one) and by
the simulation studies that need a "true" arm different from the nominal file (:func:`perturbed`). Numbers are
written with 17 significant digits, so ``load_description(dump(d))`` gives ``d`` back exactly (up to its
``source``). Every joint keeps its actuator key; joints whose actuators differ (an identified rotor inertia per
joint) get one ``[actuator.KEY]`` table each.

>>> import tomllib
>>> from itech_arm.model import load_description
>>> d = load_description()
>>> doc = tomllib.loads(dump_description(d, header="a copy"))
>>> doc["geometry"]["LA"], doc["joint"][0]["actuator"], len(doc["link"])
(0.24, 'ec90_cpl20', 6)
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from itech_arm.files import write_text
from itech_arm.model.description import FORMAT_VERSION, Actuator, ArmDescription, Link, parse_description


def _num(x: float) -> str:
    v = float(x)
    if not math.isfinite(v):
        raise ValueError(f"cannot write a non-finite number ({v}) to a description file")
    if v == int(v) and abs(v) < 1e15:
        return f"{v:.1f}"
    return repr(v)  # shortest text that reads back to the same double


def _str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _vec(v: object) -> str:
    return "[" + ", ".join(_num(x) for x in np.asarray(v, dtype=np.float64).ravel()) + "]"


def dump_description(desc: ArmDescription, header: str = "") -> str:
    """The description as TOML text. ``header`` (any number of lines) is written as comments at the top."""
    out: list[str] = [f"# {line}" if line else "#" for line in header.splitlines()]
    if out:
        out.append("")
    out += [f"format = {FORMAT_VERSION}", f"name = {_str(desc.name)}", "", "[geometry]"]
    out += [f"LA = {_num(desc.LA)}", f"LF = {_num(desc.LF)}", f"LE = {_num(desc.LE)}", ""]
    actuators: dict[str, Actuator] = {}
    for j in desc.joints:
        a = j.actuator
        if a.key in actuators and actuators[a.key] != a:
            raise ValueError(f"two different actuators share the key {a.key!r}; give each its own key")
        actuators[a.key] = a
        out += [
            "[[joint]]",
            f"name = {_str(j.name)}",
            f"dh = {{ alpha = {_num(j.dh.alpha)}, a = {_num(j.dh.a)}, d = {_num(j.dh.d)} }}",
            f"limits = {{ lower = {_num(j.lower)}, upper = {_num(j.upper)} }}",
            f"actuator = {_str(a.key)}",
            f"friction = {{ coulomb = {_num(j.coulomb)}, viscous = {_num(j.viscous)} }}",
            "",
        ]
    for link in desc.links:
        out += [
            "[[link]]",
            f"name = {_str(link.name)}",
            f"mass = {_num(link.mass)}",
            f"com = {_vec(link.com)}",
            f"inertia = {_vec(link.inertia)}",
            "",
        ]
    out += ["[tool]", f"translation = {_vec(desc.tool_translation)}", f"rpy = {_vec(desc.tool_rpy)}", ""]
    s = desc.sensor
    out += [
        "[sensor]",
        f"model = {_str(s.model)}",
        f"offset = {_num(s.offset)}",
        f"mass = {_num(s.mass)}",
        f"diameter = {_num(s.diameter)}",
        f"height = {_num(s.height)}",
        f"force_range = {_vec(s.force_range)}",
        f"torque_range = {_vec(s.torque_range)}",
        f"force_noise = {_num(s.force_noise)}",
        f"torque_noise = {_num(s.torque_noise)}",
        f"counts_per_force = {_num(s.counts_per_force)}",
        f"counts_per_torque = {_num(s.counts_per_torque)}",
        "",
        "[pen]",
        f"mass = {_num(desc.pen.mass)}",
        f"radius = {_num(desc.pen.radius)}",
        "",
        "[mounting]",
        f"position = {_vec(desc.mounting.position)}",
        "rotation = [" + ", ".join(_vec(row) for row in desc.mounting.rotation) + "]",
        f"gravity_body = {_vec(desc.mounting.gravity_body)}",
        "",
        "[home]",
        f"q = {_vec(desc.home)}",
        "",
    ]
    for key, a in actuators.items():
        out += [
            f"[actuator.{key}]",
            f"motor = {_str(a.motor)}",
            f"gear = {_str(a.gear)}",
            f"ratio = {_num(a.ratio)}",
            f"motor_continuous_torque = {_num(a.motor_continuous_torque)}",
            f"motor_peak_torque = {_num(a.motor_peak_torque)}",
            f"torque_constant = {_num(a.torque_constant)}",
            f"rotor_inertia = {_num(a.rotor_inertia)}",
            f"gear_rated_torque = {_num(a.gear_rated_torque)}",
            f"gear_repeated_peak_torque = {_num(a.gear_repeated_peak_torque)}",
            f"gear_momentary_peak_torque = {_num(a.gear_momentary_peak_torque)}",
            f"torque_limit = {_num(a.torque_limit)}",
            f"velocity_limit = {_num(a.velocity_limit)}",
            f"acceleration_limit = {_num(a.acceleration_limit)}",
            f"encoder_counts = {a.encoder_counts}",
            "",
        ]
    out += [
        "[driver]",
        f"supply_voltage = {_num(desc.driver.supply_voltage)}",
        f"max_current = {_num(desc.driver.max_current)}",
    ]
    text = "\n".join(out) + "\n"
    import tomllib

    parse_description(tomllib.loads(text), "<written>")  # never write a file the loader would refuse
    return text


def write_description(path: str | Path, desc: ArmDescription, header: str = "") -> Path:
    """Write ``desc`` to ``path`` (TOML) atomically; see :func:`dump_description`."""
    return write_text(path, dump_description(desc, header))


def with_inertial(
    desc: ArmDescription,
    links: tuple[Link, ...] | None = None,
    *,
    armature: object = None,
    coulomb: object = None,
    viscous: object = None,
    name: str | None = None,
) -> ArmDescription:
    """A copy of ``desc`` with new links, per-joint armatures (kg m^2, written as rotor inertias through each
    joint's own actuator key ``<key>_j<i>``), and per-joint friction (Nm, Nm s/rad)."""
    joints = list(desc.joints)
    arm_v = None if armature is None else np.broadcast_to(np.asarray(armature, dtype=np.float64), (6,))
    fc_v = None if coulomb is None else np.broadcast_to(np.asarray(coulomb, dtype=np.float64), (6,))
    fv_v = None if viscous is None else np.broadcast_to(np.asarray(viscous, dtype=np.float64), (6,))
    for i, j in enumerate(joints):
        a = j.actuator
        if arm_v is not None:
            base = a.key.split("_j")[0]
            a = replace(a, key=f"{base}_j{i + 1}", rotor_inertia=float(arm_v[i]) / a.ratio**2)
        joints[i] = replace(
            j,
            actuator=a,
            coulomb=j.coulomb if fc_v is None else float(fc_v[i]),
            viscous=j.viscous if fv_v is None else float(fv_v[i]),
        )
    return replace(
        desc,
        joints=tuple(joints),
        links=desc.links if links is None else tuple(links),
        name=desc.name if name is None else name,
    )


def perturbed(desc: ArmDescription, level: float = 0.2, seed: int = 0) -> ArmDescription:
    """A "true" arm for simulation studies: ``desc`` with its inertial and friction parameters off by about
    ``level`` (0.2 = 20%), as a real arm is off from its CAD file. Kinematics, actuators' ratios and limits,
    sensor and tool are unchanged.

    Per link: mass times ``1 + U(-level, level)``; centre of mass moved by ``U(-1, 1) * level * 0.05`` m per
    axis; principal moments about the centre of mass times ``1 + U(-level, level)`` (kept physical: the
    triangle rule holds). Per joint: armature times ``1 + U(-level / 2, level)`` (the gear's wave generator adds
    to the datasheet rotor), Coulomb and viscous friction times ``1 + U(-level, level)``.

    >>> from itech_arm.model import load_description
    >>> d = load_description()
    >>> t = perturbed(d, 0.2, seed=1)
    >>> 0.8 <= t.links[1].mass / d.links[1].mass <= 1.2, t.links[1].mass != d.links[1].mass
    (True, True)
    """
    if not (0.0 <= level < 0.9):
        raise ValueError(f"perturbation level must be in [0, 0.9), got {level}")
    rng = np.random.default_rng(seed)
    links: list[Link] = []
    for link in desc.links:
        m = link.mass * (1 + rng.uniform(-level, level))
        com = np.asarray(link.com) + rng.uniform(-1, 1, 3) * level * 0.05
        I = link.inertia_matrix()
        ev, V = np.linalg.eigh(I)
        ev = ev * (1 + rng.uniform(-level, level, 3))
        a, b, c = np.sort(ev)
        if a + b < c:  # keep the triangle rule of a physical body
            ev[int(np.argmax(ev))] = 0.98 * (a + b)
        I2 = V @ np.diag(ev) @ V.T
        links.append(
            Link(
                link.name,
                float(m),
                (float(com[0]), float(com[1]), float(com[2])),
                (float(I2[0, 0]), float(I2[1, 1]), float(I2[2, 2]), float(I2[0, 1]), float(I2[0, 2]), float(I2[1, 2])),
            )
        )
    armature = desc.armature * (1 + rng.uniform(-level / 2, level, 6))
    fc = np.array([j.coulomb for j in desc.joints]) * (1 + rng.uniform(-level, level, 6))
    fv = np.array([j.viscous for j in desc.joints]) * (1 + rng.uniform(-level, level, 6))
    return with_inertial(
        desc, tuple(links), armature=armature, coulomb=fc, viscous=fv, name=f"{desc.name} (perturbed {level:g})"
    )
