"""URDF export of the arm, from the same description file as every other model.

The root link ``body`` is the torso mounting frame (REP-103: x forward, y left, z up), so URDF tools that
assume gravity along -z see the right direction. A fixed joint ``mount`` places ``frame0`` (the shoulder
centre, frame 0 of the kinematics); ``joint1`` .. ``joint6`` follow Table 1 (the placement of each is Eq. 1 at
theta = 0), then fixed joints to ``ft_sensor`` (the wrist sensor's measuring frame) and ``tool`` (frame E).

What the file carries besides the kinematics and the link inertias:

* visual and collision geometry: the shapes of the MuJoCo scene (:mod:`itech_arm.kinematics.shapes`); URDF has
  no capsule, so each capsule is written as a cylinder with a sphere on each end (the same solid);
* ``<dynamics damping friction>`` per joint: the harmonic drives' viscous (Nm s/rad) and Coulomb (Nm) friction;
* each actuator's gear ratio and rotor inertia, twice, for the two conventions that read transmissions:
  a ``<ros2_control>`` block (``transmission_interface/SimpleTransmission`` with the joint's
  ``<mechanical_reduction>``; the rotor inertia, which ros2_control has no field for, as the transmission's
  ``<param name="rotor_inertia">`` (kg m^2, motor side) beside ``reflected_inertia`` = J N^2 at the joint), and
  top-level ``<transmission>`` elements in the ROS 1 / Gazebo ``gazebo_ros_control`` form (``<type>``,
  ``<actuator><mechanicalReduction>``) whose actuators also hold ``<drake:rotor_inertia>`` and
  ``<drake:gear_ratio>``, which Drake's URDF parser applies as reflected inertia;
* a ``<mujoco><compiler .../></mujoco>`` extension (MuJoCo's URDF import reads it) that keeps the sensor and tool
  frames as bodies.

URDF has no armature field and no URDF reader we know of (Pinocchio, MuJoCo, urdfdom) applies the transmissions'
inertia, so a simulator that imports this file must add ``rotor_inertia * reduction**2`` to each joint itself:
:func:`read_transmissions` reads them back, and docs/urdf.md shows it for MuJoCo and Pinocchio.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from itech_arm.kinematics.chain import sensor_placement, tool_inertias
from itech_arm.kinematics.dh import link_transform
from itech_arm.kinematics.shapes import Shape, link_shapes, pen_shapes
from itech_arm.model.description import ArmDescription

if TYPE_CHECKING:
    from numpy.typing import NDArray

    FloatArray = NDArray[np.float64]


DRAKE_NS = "http://drake.mit.edu"
ET.register_namespace("drake", DRAKE_NS)

# Colours of the MuJoCo scene's materials, per Shape.part.
_MATERIALS = {
    "arm": "0.72 0.74 0.78 1",
    "joint": "0.25 0.27 0.32 1",
    "sensor": "0.75 0.55 0.2 1",
    "pen": "0.15 0.35 0.8 1",
    "tip": "0.1 0.1 0.1 1",
}


@dataclass(frozen=True)
class Transmission:
    """One joint's drive as the URDF states it: gear ``reduction`` (motor turns per joint turn) and the motor's
    ``rotor_inertia`` (kg m^2, motor side). ``armature`` is what a simulator adds to the joint's inertia."""

    joint: str
    actuator: str
    reduction: float
    rotor_inertia: float

    @property
    def armature(self) -> float:
        """Rotor inertia reflected through the gear, ``rotor_inertia * reduction**2`` (kg m^2 at the joint)."""
        return self.rotor_inertia * self.reduction**2


def _rpy(R: FloatArray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (fixed X, Y, Z; R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation matrix."""
    pitch = math.asin(max(-1.0, min(1.0, -float(R[2, 0]))))
    if abs(math.cos(pitch)) > 1e-9:
        roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
        yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    else:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = math.atan2(-float(R[0, 1]), float(R[1, 1]))
    return roll, pitch, yaw


def _fmt(v: tuple[float, ...] | FloatArray) -> str:
    return " ".join(f"{float(x):.17g}" for x in v)


def _origin(parent: ET.Element, T: FloatArray) -> None:
    ET.SubElement(parent, "origin", xyz=_fmt(T[:3, 3]), rpy=_fmt(_rpy(T[:3, :3])))


def _inertial(link: ET.Element, mass: float, com: FloatArray, I: FloatArray) -> None:
    el = ET.SubElement(link, "inertial")
    ET.SubElement(el, "origin", xyz=_fmt(com), rpy="0 0 0")
    ET.SubElement(el, "mass", value=f"{mass:.17g}")
    ET.SubElement(
        el,
        "inertia",
        ixx=f"{I[0, 0]:.17g}",
        ixy=f"{I[0, 1]:.17g}",
        ixz=f"{I[0, 2]:.17g}",
        iyy=f"{I[1, 1]:.17g}",
        iyz=f"{I[1, 2]:.17g}",
        izz=f"{I[2, 2]:.17g}",
    )


def _z_towards(d: FloatArray) -> FloatArray:
    """A rotation whose z axis is the unit vector ``d``."""
    z = d / np.linalg.norm(d)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _primitives(shape: Shape) -> list[tuple[str, FloatArray, ET.Element]]:
    """URDF primitives ``(name, origin 4x4, <geometry>)`` of a shape: a capsule is a cylinder and two spheres."""
    p0, p1 = np.array(shape.p0, dtype=np.float64), np.array(shape.p1, dtype=np.float64)
    r = f"{shape.radius:.17g}"

    def sphere(name: str, c: FloatArray) -> tuple[str, FloatArray, ET.Element]:
        T = np.eye(4)
        T[:3, 3] = c
        g = ET.Element("geometry")
        ET.SubElement(g, "sphere", radius=r)
        return name, T, g

    if shape.kind == "sphere":
        return [sphere(shape.name, p0)]
    T = np.eye(4)
    T[:3, :3] = _z_towards(p1 - p0)
    T[:3, 3] = (p0 + p1) / 2
    g = ET.Element("geometry")
    ET.SubElement(g, "cylinder", radius=r, length=f"{float(np.linalg.norm(p1 - p0)):.17g}")
    out = [(shape.name, T, g)]
    if shape.kind == "capsule":
        out += [sphere(f"{shape.name}_end0", p0), sphere(f"{shape.name}_end1", p1)]
    return out


def _geometry(link: ET.Element, shapes: list[Shape]) -> None:
    """Visual and collision elements of ``shapes`` (link coordinates) on a link."""
    for tag in ("visual", "collision"):
        for shape in shapes:
            for name, T, g in _primitives(shape):
                el = ET.SubElement(link, tag, name=name)
                _origin(el, T)
                el.append(g)
                if tag == "visual":
                    ET.SubElement(el, "material", name=shape.part)


def _fmt_ratio(x: float) -> str:
    # ROS 1's transmission parser reads mechanicalReduction with atoi: write whole ratios without a decimal point
    return str(int(x)) if float(x).is_integer() else f"{x:.17g}"


def _transmissions(robot: ET.Element, desc: ArmDescription) -> None:
    """Each joint's gear and rotor inertia, for ros2_control and for the ROS 1 / Gazebo / Drake readers."""
    rc = ET.SubElement(robot, "ros2_control", name="itech_arm", type="system")
    hw = ET.SubElement(rc, "hardware")
    ET.SubElement(hw, "plugin").text = "mock_components/GenericSystem"  # ros2_control's own stand-in hardware
    for i, joint in enumerate(desc.joints):
        j = ET.SubElement(rc, "joint", name=f"joint{i + 1}")
        ci = ET.SubElement(j, "command_interface", name="effort")
        ET.SubElement(ci, "param", name="min").text = f"{-joint.actuator.torque_limit:.17g}"
        ET.SubElement(ci, "param", name="max").text = f"{joint.actuator.torque_limit:.17g}"
        for s in ("position", "velocity", "effort"):
            ET.SubElement(j, "state_interface", name=s)
    for i, joint in enumerate(desc.joints):
        a = joint.actuator
        t = ET.SubElement(rc, "transmission", name=f"joint{i + 1}_transmission")
        ET.SubElement(t, "plugin").text = "transmission_interface/SimpleTransmission"
        ET.SubElement(t, "actuator", name=f"motor{i + 1}", role="actuator1")
        tj = ET.SubElement(t, "joint", name=f"joint{i + 1}", role="joint1")
        ET.SubElement(tj, "mechanical_reduction").text = _fmt_ratio(a.ratio)
        ET.SubElement(tj, "offset").text = "0.0"
        ET.SubElement(t, "param", name="rotor_inertia").text = f"{a.rotor_inertia:.17g}"
        ET.SubElement(t, "param", name="reflected_inertia").text = f"{a.armature:.17g}"
    for i, joint in enumerate(desc.joints):
        a = joint.actuator
        t = ET.SubElement(robot, "transmission", name=f"joint{i + 1}_trans")
        ET.SubElement(t, "type").text = "transmission_interface/SimpleTransmission"
        tj = ET.SubElement(t, "joint", name=f"joint{i + 1}")
        ET.SubElement(tj, "hardwareInterface").text = "hardware_interface/EffortJointInterface"
        act = ET.SubElement(t, "actuator", name=f"motor{i + 1}")
        ET.SubElement(act, "hardwareInterface").text = "hardware_interface/EffortJointInterface"
        ET.SubElement(act, "mechanicalReduction").text = _fmt_ratio(a.ratio)
        ET.SubElement(act, f"{{{DRAKE_NS}}}rotor_inertia", value=f"{a.rotor_inertia:.17g}")
        ET.SubElement(act, f"{{{DRAKE_NS}}}gear_ratio", value=f"{a.ratio:.17g}")


def read_transmissions(urdf: str) -> list[Transmission]:
    """The gear ratio and rotor inertia of every joint from a URDF written by :func:`to_urdf` (its
    ``<ros2_control>`` transmissions), in the order they appear.

    >>> from itech_arm.model import load_description
    >>> t = read_transmissions(to_urdf(load_description()))[0]
    >>> t.joint, t.reduction, round(t.armature, 4)
    ('joint1', 160.0, 7.8336)
    """
    root = ET.fromstring(urdf)
    out = []
    for t in root.iterfind("ros2_control/transmission"):
        j, a = t.find("joint"), t.find("actuator")
        params = {p.get("name"): p.text for p in t.iterfind("param")}
        red = j.findtext("mechanical_reduction") if j is not None else None
        rotor = params.get("rotor_inertia")
        if j is None or a is None or red is None or rotor is None:
            raise ValueError(f"transmission {t.get('name')!r}: needs a joint, an actuator, a reduction, rotor_inertia")
        out.append(Transmission(str(j.get("name")), str(a.get("name")), float(red), float(rotor)))
    return out


def _fixed(robot: ET.Element, name: str, parent: str, child: str, T: FloatArray) -> None:
    j = ET.SubElement(robot, "joint", name=name, type="fixed")
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    _origin(j, T)


def to_urdf(desc: ArmDescription) -> str:
    """The arm as a URDF document (a string).

    >>> from itech_arm.model import load_description
    >>> text = to_urdf(load_description())
    >>> text.startswith('<?xml') and '<joint name="joint6" type="revolute">' in text
    True
    """
    robot = ET.Element("robot", name="itech_arm")
    robot.append(ET.Comment(f" generated by itech_arm from {desc.source}; frame0 is the shoulder centre "))
    mj = ET.SubElement(robot, "mujoco")  # MuJoCo's URDF extension: keep the sensor and tool frames as bodies
    ET.SubElement(mj, "compiler", fusestatic="false", discardvisual="true")
    for part, rgba in _MATERIALS.items():
        ET.SubElement(ET.SubElement(robot, "material", name=part), "color", rgba=rgba)
    ET.SubElement(robot, "link", name="body")
    ET.SubElement(robot, "link", name="frame0")
    M = np.eye(4)
    M[:3, :3] = desc.mounting.rotation
    M[:3, 3] = desc.mounting.position
    _fixed(robot, "mount", "body", "frame0", M)
    parent = "frame0"
    shapes = link_shapes(desc)
    for i, (joint, link) in enumerate(zip(desc.joints, desc.links, strict=True)):
        child = f"link{i + 1}"
        el = ET.SubElement(robot, "link", name=child)
        _inertial(el, link.mass, np.array(link.com), link.inertia_matrix())
        _geometry(el, shapes[i])
        j = ET.SubElement(robot, "joint", name=f"joint{i + 1}", type="revolute")
        ET.SubElement(j, "parent", link=parent)
        ET.SubElement(j, "child", link=child)
        _origin(j, link_transform(joint.dh.alpha, joint.dh.a, joint.dh.d, 0.0))
        ET.SubElement(j, "axis", xyz="0 0 1")
        ET.SubElement(
            j,
            "limit",
            lower=f"{joint.lower:.17g}",
            upper=f"{joint.upper:.17g}",
            effort=f"{joint.actuator.torque_limit:.17g}",
            velocity=f"{joint.actuator.velocity_limit:.17g}",
        )
        ET.SubElement(j, "dynamics", damping=f"{joint.viscous:.17g}", friction=f"{joint.coulomb:.17g}")
        parent = child
    # The sensor and the pen as fixed links, with their inertias expressed in their own frames.
    Ts = sensor_placement(desc)
    (ms, cs, Is), (mp, cp, Ip) = tool_inertias(desc)
    Rs = Ts[:3, :3]
    sensor = ET.SubElement(robot, "link", name="ft_sensor")
    _inertial(sensor, ms, Rs.T @ (cs - Ts[:3, 3]), Rs.T @ Is @ Rs)
    _geometry(sensor, pen_shapes(desc))  # the pen's shapes live in the sensor's frame, as in the MuJoCo scene
    _fixed(robot, "ft_sensor_joint", "link6", "ft_sensor", Ts)
    Tt = desc.tool_transform()
    tool = ET.SubElement(robot, "link", name="tool")
    Rt = Tt[:3, :3]
    _inertial(tool, mp, Rt.T @ (cp - Tt[:3, 3]), Rt.T @ Ip @ Rt)
    _fixed(robot, "tool_joint", "link6", "tool", Tt)
    _transmissions(robot, desc)
    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
