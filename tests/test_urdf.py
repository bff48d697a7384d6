"""The URDF export, read back by Pinocchio's own URDF parser (independent of our model builder), by MuJoCo's URDF
import and by check_urdf."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from itech_arm import Arm
from itech_arm.kinematics.urdf import read_transmissions, to_urdf

URDF = to_urdf(Arm.default().description)
MODEL = pin.buildModelFromXML(URDF)


@given(arrays(np.float64, 6, elements=st.floats(-3.1, 3.1)))
def test_urdf_fk_equals_ours(q: np.ndarray) -> None:
    arm = Arm.default()
    data = MODEL.createData()
    pin.framesForwardKinematics(MODEL, data, q)
    f0 = data.oMf[MODEL.getFrameId("frame0")]
    for name in ("tool", "ft_sensor", "link3", "link5"):
        T = (f0.inverse() * data.oMf[MODEL.getFrameId(name)]).homogeneous
        np.testing.assert_allclose(T, arm.frame_pose(q, name), atol=1e-10)


def test_urdf_content() -> None:
    arm = Arm.default()
    d = arm.description
    assert [MODEL.names[i] for i in range(1, 7)] == [f"joint{i}" for i in range(1, 7)]
    np.testing.assert_allclose(MODEL.lowerPositionLimit, d.lower)
    np.testing.assert_allclose(MODEL.upperPositionLimit, d.upper)
    np.testing.assert_allclose(MODEL.effortLimit, d.torque_limits)
    total = sum(inertia.mass for inertia in MODEL.inertias)
    assert abs(total - (sum(link.mass for link in d.links) + d.sensor.mass + d.pen.mass)) < 1e-9
    # gravity along -z of the body: frame 0's x axis points down
    data = MODEL.createData()
    pin.framesForwardKinematics(MODEL, data, np.zeros(6))
    np.testing.assert_allclose(data.oMf[MODEL.getFrameId("frame0")].rotation[:, 0], [0, 0, -1], atol=1e-12)


def test_urdf_gravity_torque_matches_pinocchio_model_without_armature() -> None:
    arm = Arm.default()
    q = arm.home + 0.3
    data = MODEL.createData()
    g_urdf = pin.computeGeneralizedGravity(MODEL, data, q)
    d2 = arm.model.createData()
    g_ours = pin.computeGeneralizedGravity(arm.model, d2, q)
    np.testing.assert_allclose(g_urdf, g_ours, atol=1e-10)


# --- what the file carries beyond kinematics: geometry, friction, transmissions (issue 14, item 5) -------------

_KIND = {2: "sphere", 3: "capsule", 5: "cylinder"}  # mjtGeom values


def _solids(model, body: str) -> list[tuple[float, ...]]:  # type: ignore[no-untyped-def]
    """A body's geoms as cylinders and spheres in the body frame (a capsule counts as a cylinder and two
    spheres), each ``(kind, centre xyz, axis xyz, radius, half-length)`` rounded, sorted: comparable across
    models whatever primitive each writes."""
    import mujoco

    b = model.body(body).id
    out = []
    for g in np.flatnonzero(model.geom_bodyid == b):
        kind = _KIND[int(model.geom_type[g])]
        pos, size = model.geom_pos[g], model.geom_size[g]
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, model.geom_quat[g])
        axis = R.reshape(3, 3)[:, 2]
        axis = axis if axis[np.argmax(np.abs(axis))] > 0 else -axis
        if kind == "sphere":
            out.append((0.0, *pos, 0.0, 0.0, 0.0, size[0], 0.0))
            continue
        out.append((1.0, *pos, *axis, size[0], size[1]))
        if kind == "capsule":
            out += [(0.0, *(pos + s * size[1] * axis), 0.0, 0.0, 0.0, size[0], 0.0) for s in (-1.0, 1.0)]
    return sorted(tuple(round(float(x), 9) + 0.0 for x in row) for row in out)


def _mujoco_from_urdf(text: str, armature: bool = True):  # type: ignore[no-untyped-def]
    """docs/urdf.md's recipe: MuJoCo's URDF import, with the transmissions' reflected rotor inertia applied."""
    import mujoco

    spec = mujoco.MjSpec.from_string(text)
    if armature:
        for t in read_transmissions(text):
            spec.joint(t.joint).armature = t.armature
    return spec.compile()


def test_urdf_geometry_is_the_mujoco_scenes() -> None:
    import mujoco

    from itech_arm.sim.scene import SceneConfig, build_mjcf

    d = Arm.default().description
    imported = _mujoco_from_urdf(URDF)
    scene = mujoco.MjModel.from_xml_string(build_mjcf(d, SceneConfig(plate=None)))
    assert imported.ngeom > 0
    for ours, theirs in [(f"link{i}", f"link{i}") for i in range(1, 7)] + [("ft_sensor", "pen")]:
        assert _solids(imported, ours) == _solids(scene, theirs), ours
    # visual and collision alike, and Pinocchio's geometry reader sees every primitive
    collision = pin.buildGeomFromUrdfString(MODEL, URDF, pin.COLLISION)
    visual = pin.buildGeomFromUrdfString(MODEL, URDF, pin.VISUAL)
    assert collision.ngeoms == visual.ngeoms == imported.ngeom


def test_urdf_friction_and_transmissions() -> None:
    import xml.etree.ElementTree as ET

    d = Arm.default().description
    imported = _mujoco_from_urdf(URDF)
    np.testing.assert_allclose(imported.dof_damping, [j.viscous for j in d.joints])
    np.testing.assert_allclose(imported.dof_frictionloss, [j.coulomb for j in d.joints])
    np.testing.assert_allclose(imported.dof_armature, d.armature)
    ts = read_transmissions(URDF)
    assert [t.joint for t in ts] == [f"joint{i}" for i in range(1, 7)]
    assert [t.reduction for t in ts] == [j.actuator.ratio for j in d.joints]
    assert [t.rotor_inertia for t in ts] == [j.actuator.rotor_inertia for j in d.joints]
    root = ET.fromstring(URDF)
    rc = root.find("ros2_control")
    assert rc is not None and rc.findtext("hardware/plugin") == "mock_components/GenericSystem"
    for t in rc.iterfind("transmission"):
        assert t.findtext("plugin") == "transmission_interface/SimpleTransmission"
    # the ROS 1 / Gazebo form: <type>, and the reduction on the actuator (an integer: ROS 1 reads it with atoi)
    top = root.findall("transmission")
    assert [t.findtext("actuator/mechanicalReduction") for t in top] == ["160", "160", "100", "100", "100", "100"]
    assert all(t.findtext("type") == "transmission_interface/SimpleTransmission" for t in top)
    drake = "{http://drake.mit.edu}"
    assert [float(t.find(f"actuator/{drake}rotor_inertia").get("value")) for t in top] == [  # type: ignore[union-attr]
        j.actuator.rotor_inertia for j in d.joints
    ]


@given(
    arrays(np.float64, 6, elements=st.floats(0.0, 1.0)),
    arrays(np.float64, 6, elements=st.floats(-2.0, 2.0)),
    arrays(np.float64, 6, elements=st.floats(-6.0, 6.0)),
)
def test_mujoco_import_matches_our_inverse_dynamics_once_armature_is_applied(
    s: np.ndarray, qd: np.ndarray, qdd: np.ndarray
) -> None:
    import mujoco

    arm = Arm.default()
    lo, hi = arm.joint_limits
    q = lo + s * (hi - lo)
    viscous = np.array([j.viscous for j in arm.description.joints])
    ours = arm.inverse_dynamics(q, qd, qdd) + viscous * qd  # Eq. 27 with rotor inertia, plus the URDF's damping
    for armature in (True, False):
        m = _MODELS[armature]
        data = mujoco.MjData(m)
        data.qpos[:], data.qvel[:], data.qacc[:] = q, qd, qdd
        mujoco.mj_inverse(m, data)
        if armature:
            np.testing.assert_allclose(data.qfrc_inverse, ours, atol=1e-9)
        else:  # without it the import is a different arm: the reflected inertia's share of the torque is missing
            np.testing.assert_allclose(data.qfrc_inverse, ours - arm.description.armature * qdd, atol=1e-9)
    # Pinocchio's own URDF reader, with the same recipe
    pdata = _PIN_ARMATURE.createData()
    np.testing.assert_allclose(pin.rnea(_PIN_ARMATURE, pdata, q, qd, qdd) + viscous * qd, ours, atol=1e-9)


def _constraint_free(armature: bool):  # type: ignore[no-untyped-def]
    import mujoco

    m = _mujoco_from_urdf(URDF, armature)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # joint friction and contacts: not in Eq. 27
    return m


_MODELS = {a: _constraint_free(a) for a in (True, False)}
_PIN_ARMATURE = pin.buildModelFromXML(URDF)
_PIN_ARMATURE.armature[:] = [t.armature for t in read_transmissions(URDF)]


@pytest.mark.skipif(shutil.which("check_urdf") is None, reason="check_urdf (Debian liburdfdom-tools) not installed")
def test_check_urdf_accepts_it(tmp_path: Path) -> None:
    f = tmp_path / "arm.urdf"
    f.write_text(URDF)
    r = subprocess.run(["check_urdf", str(f)], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    assert "Successfully Parsed XML" in r.stdout and "child(2):  tool" in r.stdout
