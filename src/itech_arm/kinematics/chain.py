"""The arm as a Pinocchio rigid-body model, built from the description file.

One model serves both the kinematics (fast frame placements and Jacobians) and the dynamics layer (which wraps
Pinocchio's algorithms). Each joint's placement is Eq. 1 at theta = 0: because ``Rot_z(theta)`` and
``Trans_z(d)`` commute, ``T_i^{i-1}(theta) = [Rot_x(alpha) Trans_x(a) Trans_z(d)] Rot_z(theta)``, which is
exactly a fixed placement followed by a revolute-Z joint.

Frames added: ``frame0`` (the shoulder centre, Pinocchio's universe), ``link1`` .. ``link6``, ``ft_sensor``
(the wrist sensor's measuring frame, z along the tool) and ``tool`` (the pen tip, frame E of Eq. 3-4).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from itech_arm.kinematics.dh import link_transform
from itech_arm.model.description import ArmDescription

if TYPE_CHECKING:
    import pinocchio as pin
    from numpy.typing import NDArray

    FloatArray = NDArray[np.float64]


# Rotation from link frame 6 to the sensor frame: z_s = -y6, x_s = x6, y_s = z6 (Rot_x(+pi/2)).
R6_SENSOR = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def sensor_placement(desc: ArmDescription) -> FloatArray:
    """``T_S^6``: the F/T sensor's measuring frame in link frame 6 (4x4)."""
    T = np.eye(4)
    T[:3, :3] = R6_SENSOR
    T[:3, 3] = [0.0, -desc.sensor.offset, 0.0]
    return T


def tool_inertias(desc: ArmDescription) -> list[tuple[float, FloatArray, FloatArray]]:
    """The sensor and the pen as ``(mass, com in frame 6, inertia about com in frame 6)`` solid cylinders."""
    s, pen = desc.sensor, desc.pen
    out: list[tuple[float, FloatArray, FloatArray]] = []
    r, h = s.diameter / 2, s.height
    Iax, Irad = s.mass * r * r / 2, s.mass * (3 * r * r + h * h) / 12
    out.append((s.mass, np.array([0.0, -(s.offset + h / 2), 0.0]), np.diag([Irad, Iax, Irad])))
    L = desc.pen_length
    Iax, Irad = pen.mass * pen.radius**2 / 2, pen.mass * (3 * pen.radius**2 + L * L) / 12
    out.append((pen.mass, np.array([0.0, -(s.offset + h + L / 2), 0.0]), np.diag([Irad, Iax, Irad])))
    return out


def build_model(
    desc: ArmDescription, payload_kg: float = 0.0, *, armature: bool = True, with_tool: bool = True
) -> pin.Model:
    """A Pinocchio model of the arm.

    Args:
        desc: the arm description.
        payload_kg: a point mass at the tool point (kg), carried by link 6.
        armature: add each motor's rotor inertia reflected through its gear (``J_rotor ratio^2``) as
            ``model.armature``.
        with_tool: include the F/T sensor and the pen in link 6's inertia.

    >>> from itech_arm.model import load_description
    >>> m = build_model(load_description())
    >>> m.nq, [f.name for f in m.frames][-2:]
    (6, ['ft_sensor', 'tool'])
    """
    import pinocchio as pin  # here, not at import: the closed-form commands start without it

    if not np.isfinite(payload_kg) or payload_kg < 0:
        raise ValueError(f"payload_kg must be a finite number >= 0, got {payload_kg!r}")
    model = pin.Model()
    model.name = "itech_arm"
    model.addFrame(pin.Frame("frame0", 0, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    parent = 0
    for i, (joint, link) in enumerate(zip(desc.joints, desc.links, strict=True)):
        P = link_transform(joint.dh.alpha, joint.dh.a, joint.dh.d, 0.0)
        jid = model.addJoint(
            parent,
            pin.JointModelRZ(),
            pin.SE3(P[:3, :3], P[:3, 3]),
            f"joint{i + 1}",
            np.array([joint.actuator.torque_limit]),
            np.array([joint.actuator.velocity_limit]),
            np.array([joint.lower]),
            np.array([joint.upper]),
        )
        inertia = pin.Inertia(link.mass, np.array(link.com), link.inertia_matrix())
        if i == 5 and with_tool:
            for m, c, I in tool_inertias(desc):
                inertia = inertia + pin.Inertia(m, c, I)
            if payload_kg > 0:
                T_tool = desc.tool_transform()
                inertia = inertia + pin.Inertia(payload_kg, T_tool[:3, 3].copy(), np.zeros((3, 3)))
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        model.addFrame(pin.Frame(f"link{i + 1}", jid, 0, pin.SE3.Identity(), pin.FrameType.BODY))
        parent = jid
    Ts = sensor_placement(desc)
    model.addFrame(pin.Frame("ft_sensor", parent, 0, pin.SE3(Ts[:3, :3], Ts[:3, 3]), pin.FrameType.OP_FRAME))
    Tt = desc.tool_transform()
    model.addFrame(pin.Frame("tool", parent, 0, pin.SE3(Tt[:3, :3], Tt[:3, 3]), pin.FrameType.OP_FRAME))
    model.gravity.linear = desc.mounting.gravity
    if armature:
        model.armature = desc.armature.copy()
    return model
