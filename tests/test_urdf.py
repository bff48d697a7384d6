"""The URDF export, read back by Pinocchio's own URDF parser (independent of our model builder)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from itech_arm import Arm
from itech_arm.kinematics.urdf import to_urdf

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
