"""The MuJoCo scene, generated from the description file (never a hand-kept copy).

World frame: the torso's body frame B (REP-103: x forward, y left, z up; gravity -z). The arm's frame 0 sits at
the mounting pose of the description file. Names other tools rely on:

* hinge joints ``joint1`` .. ``joint6`` (range, armature = rotor inertia x ratio^2, damping = viscous friction,
  frictionloss = Coulomb friction: the harmonic drives' resistance to back-driving), torque motors
  ``motor1`` .. ``motor6`` limited to each actuator's torque limit;
* sites ``frame0`` (the shoulder centre), ``tool`` (frame E, the pen tip) and ``ft_sensor`` (the wrist sensor's
  measuring frame, z along the tool), with MuJoCo ``force``/``torque`` sensors ``ft_force``/``ft_torque`` on it,
  and a ``touch`` sensor ``tip_touch`` around the pen tip (the true normal contact force, for evaluation);
* the body ``pen`` (everything on the tool side of the sensor) and the writing plate: a body ``plate_base``
  moved along the plate normal by the prescribed motion (slide joint ``plate_drive``), and the body ``plate``,
  the writing surface, held to the base by the slide joint ``plate_spring``.

Contact model: the paper models the surface as a spring-damper between pen and plate, and so does the scene, in
one of two ways (``PlateConfig.surface_mass``):

* ``surface_mass = 0`` (default), a direct contact: the pen tip meets the plate through a MuJoCo contact pair
  whose soft-constraint parameters are set so that its force is the configured ``stiffness`` (N/m) times the
  penetration plus ``damping`` (N s/m) times its rate, with nothing in between. MuJoCo's soft contact is defined
  in acceleration space, ``f = (K d x + B v - a0) / (A + R)`` with the impedance ``d``, the true inverse inertia
  ``A`` and the regulariser ``R = (1 - d) / d * A0`` (``A0`` from the bodies' ``invweight0``, a model
  constant); with a small constant impedance (``d = contact_impedance``, 0.001) ``R`` dominates and the force is
  ``d^2 K x / ((1 - d) A0) + d B v / ((1 - d) A0)`` to within ``d A / A0`` (about 0.1%): :func:`build_mjcf`
  compiles the model once to read ``A0`` and writes ``solref = (-K d^2, -B d)`` for the wanted N/m and N s/m.
  The force does not depend on the arm's configuration or its effective mass, and the physics step is free.
* ``surface_mass > 0``: the plate's surface is a body of that mass held by a linear spring-damper of the configured
  stiffness and damping along its normal (slide joint ``plate_spring``), met by the pen through a stiff
  frictionless contact (time constant ``contact_timeconst``, at least two physics steps). Meeting the pen stops
  that mass rigidly, a force of about ``surface_mass x closing speed`` per millisecond of contact time before the
  spring has moved; a light surface (0.02 kg) needs a 0.25 ms physics step to resolve it.

``penetration`` is measured from the surface's rest plane.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from itech_arm.kinematics.chain import sensor_placement, tool_inertias
from itech_arm.kinematics.dh import link_transform
from itech_arm.kinematics.shapes import PEN_TIP_RADIUS as _PEN_TIP_RADIUS
from itech_arm.kinematics.shapes import link_capsules as _link_shapes
from itech_arm.model.description import ArmDescription

FloatArray = NDArray[np.float64]

# Rotation from frame 0 to a plate frame whose y axis is the plate normal: identity (the normal is y0).


@dataclass(frozen=True)
class PlateConfig:
    """The writing plate, in frame 0 (m, rad): surface centre, tilt, size, spring contact parameters.

    The plate's normal is its local y axis; untilted it is y0 (forward, away from the robot), so the pen
    presses along +y0. ``tilt`` rotates the plate about its local x axis (the writing plane's vertical) by
    ``tilt[0]`` and about its local z axis by ``tilt[1]``.
    """

    center: tuple[float, float, float] = (0.15, 0.40, 0.0)
    tilt: tuple[float, float] = (0.0, 0.0)
    half_size: tuple[float, float] = (0.20, 0.22)  # along the plate's x and z
    thickness: float = 0.01
    stiffness: float = 10_000.0  # N/m, the paper's spring model
    damping: float = 100.0  # N s/m
    # kg: 0, the pen meets the spring-damper directly; > 0, a surface body of this mass held by the spring-damper
    # and met through a stiff contact (its momentum is stopped rigidly at touch-down)
    surface_mass: float = 0.0
    contact_timeconst: float = 0.002  # s, the stiff pen-surface contact of a surface body (>= 2 physics steps)
    contact_impedance: float = 0.001  # MuJoCo impedance d of the direct contact (the smaller, the closer to k x + c v)
    tilt_rate: float = 0.0  # rad/s: the plate turns about its vertical axis during the task (0: fixed tilt)
    tilt_max: float = 0.35  # rad, where a tilting plate stops

    def rotation(self) -> FloatArray:
        """Plate frame in frame 0 (3x3): columns are the plate's x, y (normal) and z axes."""
        a, b = self.tilt
        Rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
        Rz = np.array([[math.cos(b), -math.sin(b), 0], [math.sin(b), math.cos(b), 0], [0, 0, 1]])
        return np.asarray(Rx @ Rz, dtype=np.float64)

    def normal(self) -> FloatArray:
        """The plate normal in frame 0 (unit, pointing away from the robot)."""
        return np.asarray(self.rotation()[:, 1], dtype=np.float64)


@dataclass(frozen=True)
class SceneConfig:
    """Everything the generated scene depends on besides the arm description."""

    plate: PlateConfig | None = field(default_factory=PlateConfig)
    timestep: float = 0.001  # s, physics step (a surface body needs one that resolves it, see PlateConfig)
    friction: bool = True  # joint Coulomb and viscous friction (off for dynamics cross-checks)
    obstacle: tuple[float, float, float] | None = None  # a fixed sphere's centre in frame 0 (collision studies)
    obstacle_radius: float = 0.03
    # None: the obstacle is fixed (rigid). A number (N/m): it is a body of obstacle_mass held at its centre by
    # a spring of that stiffness along x, y and z (with obstacle_damping, N s/m), like a person's arm.
    obstacle_stiffness: float | None = None
    obstacle_mass: float = 1.5  # kg
    obstacle_damping: float = 30.0  # N s/m
    payload_kg: float = 0.0  # a point mass at the tool point, carried by the pen body


def _fmt(v: object) -> str:
    if isinstance(v, list | tuple | np.ndarray):
        return " ".join(f"{float(x):.17g}" for x in np.asarray(v, dtype=np.float64).ravel())
    return f"{float(v):.17g}"  # type: ignore[arg-type]


def _quat(R: FloatArray) -> FloatArray:
    """MuJoCo quaternion (w, x, y, z) of a rotation matrix."""
    q = pin.Quaternion(np.asarray(R, dtype=np.float64)).coeffs()  # x, y, z, w
    return np.array([q[3], q[0], q[1], q[2]])


def _look_at(eye: FloatArray, target: FloatArray) -> FloatArray:
    """MuJoCo camera ``xyaxes`` for a camera at ``eye`` looking at ``target`` with z up."""
    f = target - eye
    f = f / np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x)
    y = np.cross(x, f)
    return np.concatenate([x, y])


def _inertial(parent: ET.Element, inertia: pin.Inertia) -> None:
    I = inertia.inertia
    ET.SubElement(
        parent,
        "inertial",
        pos=_fmt(inertia.lever),
        mass=_fmt(inertia.mass),
        fullinertia=_fmt([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]),
    )


def build_mjcf(desc: ArmDescription, config: SceneConfig | None = None) -> str:
    """The scene as MJCF text.

    >>> from itech_arm.model import load_description
    >>> xml = build_mjcf(load_description())
    >>> '<joint name="joint6"' in xml and 'name="ft_sensor"' in xml and '<body name="plate"' in xml
    True
    """
    cfg = config or SceneConfig()
    root = ET.Element("mujoco", model="itech_arm")
    root.append(ET.Comment(f" generated by itech_arm from {desc.source}; world = body frame B (z up) "))
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(
        root,
        "option",
        timestep=_fmt(cfg.timestep),
        gravity=_fmt(desc.mounting.gravity_body),
        integrator="implicitfast",
        cone="pyramidal",
    )
    vis = ET.SubElement(root, "visual")
    ET.SubElement(vis, "global", offwidth="1280", offheight="960")
    ET.SubElement(vis, "quality", shadowsize="2048")
    asset = ET.SubElement(root, "asset")
    ET.SubElement(
        asset,
        "texture",
        name="grid",
        type="2d",
        builtin="checker",
        rgb1="0.92 0.92 0.9",
        rgb2="0.85 0.85 0.82",
        width="256",
        height="256",
    )
    ET.SubElement(asset, "material", name="floor", texture="grid", texrepeat="8 8")
    ET.SubElement(asset, "material", name="arm", rgba="0.72 0.74 0.78 1", specular="0.4")
    ET.SubElement(asset, "material", name="joint", rgba="0.25 0.27 0.32 1")
    ET.SubElement(asset, "material", name="plate", rgba="0.93 0.95 0.98 0.55")
    ET.SubElement(asset, "material", name="pen", rgba="0.15 0.35 0.8 1")
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", pos="0.6 -0.8 1.5", dir="-0.2 0.4 -1", diffuse="0.7 0.7 0.7", castshadow="true")
    ET.SubElement(world, "light", pos="1.5 -1.5 0.5", dir="-1 1 -0.3", diffuse="0.4 0.4 0.4", castshadow="false")
    ET.SubElement(
        world,
        "geom",
        name="floor",
        type="plane",
        size="2 2 0.05",
        pos="0 0 -0.9",
        material="floor",
        contype="0",
        conaffinity="0",
    )
    ET.SubElement(
        world,
        "geom",
        name="torso",
        type="box",
        size="0.08 0.10 0.25",
        pos=_fmt([0.0, 0.03, -0.15]),
        rgba="0.55 0.57 0.62 1",
        contype="0",
        conaffinity="0",
    )
    # Cameras look at the writing area, in front of the shoulder (x0 down, y0 forward): the writing point.
    target = np.asarray(desc.mounting.position) + desc.mounting.rotation @ np.array([0.2, 0.3, 0.0])
    cams = (
        ("overview", (0.55, -1.05, 0.25)),
        ("side", (0.30, -1.25, -0.20)),
        ("front", (1.3, -0.2, -0.1)),
        ("writer", (-0.25, -0.55, 0.15)),
    )  # writer: over the robot's shoulder, the text reads the right way
    for name, eye in cams:
        ET.SubElement(world, "camera", name=name, pos=_fmt(eye), xyaxes=_fmt(_look_at(np.array(eye), target)))

    R_B0 = desc.mounting.rotation
    base = ET.SubElement(world, "body", name="frame0", pos=_fmt(desc.mounting.position), quat=_fmt(_quat(R_B0)))
    ET.SubElement(base, "site", name="frame0", size="0.01", rgba="1 0 0 0.5")

    parent = base
    shapes = _link_shapes(desc)
    Ts = sensor_placement(desc)
    (ms, cs, Is), (mp, cp, Ip) = tool_inertias(desc)
    for i, (joint, link) in enumerate(zip(desc.joints, desc.links, strict=True)):
        P = link_transform(joint.dh.alpha, joint.dh.a, joint.dh.d, 0.0)
        body = ET.SubElement(parent, "body", name=f"link{i + 1}", pos=_fmt(P[:3, 3]), quat=_fmt(_quat(P[:3, :3])))
        inertia = pin.Inertia(link.mass, np.array(link.com), link.inertia_matrix())
        if i == 5:
            inertia = inertia + pin.Inertia(ms, cs, Is)  # the sensor's mass sits on the arm side
        _inertial(body, inertia)
        a = joint.actuator
        attrs = {
            "name": f"joint{i + 1}",
            "type": "hinge",
            "axis": "0 0 1",
            "range": _fmt([joint.lower, joint.upper]),
            "armature": _fmt(a.armature),
        }
        if cfg.friction:
            attrs.update(damping=_fmt(joint.viscous), frictionloss=_fmt(joint.coulomb))
        ET.SubElement(body, "joint", attrs)
        for k, (p0, p1, r) in enumerate(shapes[i]):
            ET.SubElement(
                body,
                "geom",
                name=f"link{i + 1}_geom{k}",
                type="capsule",
                fromto=_fmt([*p0, *p1]),
                size=_fmt(r),
                material="arm" if k == 0 else "joint",
                contype="2",
                conaffinity="0",
                mass="0",
            )
        parent = body
    # The tool side of the sensor: the pen, with the sensor site at its origin.
    pen = ET.SubElement(parent, "body", name="pen", pos=_fmt(Ts[:3, 3]), quat=_fmt(_quat(Ts[:3, :3])))
    Rs = Ts[:3, :3]
    pen_inertia = pin.Inertia(mp, Rs.T @ (cp - Ts[:3, 3]), Rs.T @ Ip @ Rs)
    if cfg.payload_kg > 0:
        tool_in_pen = Rs.T @ (desc.tool_transform()[:3, 3] - Ts[:3, 3])
        pen_inertia = pen_inertia + pin.Inertia(cfg.payload_kg, tool_in_pen, np.zeros((3, 3)))
    _inertial(pen, pen_inertia)
    ET.SubElement(pen, "site", name="ft_sensor", size="0.008", rgba="0.9 0.6 0.1 1")
    h, L = desc.sensor.height, desc.pen_length
    ET.SubElement(
        pen,
        "geom",
        name="sensor_disc",
        type="cylinder",
        size=_fmt([desc.sensor.diameter / 2, h / 2]),
        pos=_fmt([0, 0, h / 2]),
        rgba="0.75 0.55 0.2 1",
        contype="0",
        conaffinity="0",
        mass="0",
    )
    ET.SubElement(
        pen,
        "geom",
        name="pen_body",
        type="capsule",
        fromto=_fmt([0, 0, h + desc.pen.radius, 0, 0, h + L - 0.012]),
        size=_fmt(desc.pen.radius),
        material="pen",
        contype="0",
        conaffinity="0",
        mass="0",
    )
    tipz = desc.LE - desc.sensor.offset
    ET.SubElement(
        pen,
        "geom",
        name="pen_tip",
        type="sphere",
        size=_fmt(_PEN_TIP_RADIUS),
        pos=_fmt([0, 0, tipz - _PEN_TIP_RADIUS]),
        rgba="0.1 0.1 0.1 1",
        contype="1",
        conaffinity="0",
        condim="1",
        mass="0",
        solref=_fmt([cfg.plate.contact_timeconst if cfg.plate else 0.002, 1.0]),
    )
    ET.SubElement(
        pen,
        "site",
        name="pen_tip",
        type="sphere",
        size=_fmt(3 * _PEN_TIP_RADIUS),
        pos=_fmt([0, 0, tipz - _PEN_TIP_RADIUS]),
        rgba="0 0 0 0",
    )
    ET.SubElement(
        pen,
        "geom",
        name="pen_cone",
        type="capsule",
        fromto=_fmt([0, 0, h + L - 0.012, 0, 0, tipz - _PEN_TIP_RADIUS]),
        size=_fmt(0.003),
        material="pen",
        contype="0",
        conaffinity="0",
        mass="0",
    )
    T_tool = desc.tool_transform()
    R_ts = Rs.T @ T_tool[:3, :3]
    ET.SubElement(
        pen,
        "site",
        name="tool",
        pos=_fmt(Rs.T @ (T_tool[:3, 3] - Ts[:3, 3])),
        quat=_fmt(_quat(R_ts)),
        size="0.003",
        rgba="1 0 0 1",
    )

    if cfg.plate is not None:
        pc = cfg.plate
        Rp = R_B0 @ pc.rotation()
        pos = np.asarray(desc.mounting.position) + R_B0 @ np.asarray(pc.center)
        pbase = ET.SubElement(world, "body", name="plate_base", pos=_fmt(pos), quat=_fmt(_quat(Rp)))
        ET.SubElement(pbase, "inertial", pos="0 0 0", mass="10", diaginertia="0.1 0.1 0.1")
        ET.SubElement(pbase, "joint", name="plate_drive", type="slide", axis="0 1 0")
        parent_body = pbase
        if pc.tilt_rate != 0.0:  # a plate that tilts during the task: a driven hinge about its vertical (x) axis
            tb = ET.SubElement(pbase, "body", name="plate_tilt")
            ET.SubElement(tb, "inertial", pos="0 0 0", mass="5", diaginertia="0.05 0.05 0.05")
            ET.SubElement(tb, "joint", name="plate_tilt", type="hinge", axis="1 0 0")
            parent_body = tb
        plate = ET.SubElement(parent_body, "body", name="plate")
        direct = pc.surface_mass <= 0.0
        if not direct:  # a surface body on the spring-damper, met through a stiff contact
            ET.SubElement(
                plate,
                "inertial",
                pos=_fmt([0, pc.thickness / 2, 0]),
                mass=_fmt(pc.surface_mass),
                diaginertia=_fmt([pc.surface_mass * 0.02] * 3),
            )
            ET.SubElement(
                plate,
                "joint",
                name="plate_spring",
                type="slide",
                axis="0 1 0",
                stiffness=_fmt(pc.stiffness),
                damping=_fmt(pc.damping),
                springref="0",
            )
        ET.SubElement(
            plate,
            "geom",
            name="plate",
            type="box",
            size=_fmt([pc.half_size[0], pc.thickness / 2, pc.half_size[1]]),
            pos=_fmt([0, pc.thickness / 2, 0]),
            material="plate",
            contype="0",
            conaffinity="0" if direct else "1",  # the direct contact is the explicit pair below
            condim="1",
            mass="0",
            solref=_fmt([pc.contact_timeconst, 1.0]),
        )
        ET.SubElement(plate, "site", name="plate", size="0.005", rgba="0 0.6 0 0")
    if cfg.obstacle is not None:
        pos = np.asarray(desc.mounting.position) + R_B0 @ np.asarray(cfg.obstacle)
        ob = ET.SubElement(world, "body", name="obstacle", pos=_fmt(pos))
        if cfg.obstacle_stiffness is not None:
            m_ob = cfg.obstacle_mass
            ET.SubElement(ob, "inertial", pos="0 0 0", mass=_fmt(m_ob), diaginertia=_fmt([m_ob * 4e-4] * 3))
            for axis, name in (("1 0 0", "x"), ("0 1 0", "y"), ("0 0 1", "z")):
                ET.SubElement(
                    ob,
                    "joint",
                    name=f"obstacle_{name}",
                    type="slide",
                    axis=axis,
                    stiffness=_fmt(cfg.obstacle_stiffness),
                    damping=_fmt(cfg.obstacle_damping),
                    springref="0",
                )
        ET.SubElement(
            ob,
            "geom",
            name="obstacle",
            type="sphere",
            size=_fmt(cfg.obstacle_radius),
            rgba="0.8 0.2 0.2 0.8",
            contype="0",
            conaffinity="2",
            condim="1",
        )

    act = ET.SubElement(root, "actuator")
    for i, joint in enumerate(desc.joints):
        tmax = joint.actuator.torque_limit
        ET.SubElement(
            act,
            "general",
            name=f"motor{i + 1}",
            joint=f"joint{i + 1}",
            gainprm="1",
            biasprm="0 0 0",
            ctrlrange=_fmt([-1e9, 1e9]),
            forcerange=_fmt([-tmax, tmax]),
        )
    sens = ET.SubElement(root, "sensor")
    ET.SubElement(sens, "force", name="ft_force", site="ft_sensor")
    ET.SubElement(sens, "torque", name="ft_torque", site="ft_sensor")
    ET.SubElement(sens, "touch", name="tip_touch", site="pen_tip")  # ground truth: normal contact force
    if cfg.plate is not None and cfg.plate.surface_mass <= 0.0:
        _direct_contact(root, cfg.plate)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def direct_contact_solref(stiffness: float, damping: float, impedance: float, a0: float) -> tuple[float, float]:
    """MuJoCo ``solref`` (negative: direct stiffness and damping) of a contact with constant impedance ``d`` that
    exerts ``stiffness`` (N/m) x penetration + ``damping`` (N s/m) x its rate. MuJoCo's soft contact gives
    ``f = (K d x + B v - a_0) / (A + R)``, ``K = -solref[0] / d^2``, ``B = -solref[1] / d``, ``R = (1 - d) / d * a0``
    (``a0`` the contact's ``invweight0`` sum, 1/kg); with ``R >> A`` the force is ``-solref[0] x / ((1 - d) a0)``
    ``- solref[1] v / ((1 - d) a0)``.

    >>> direct_contact_solref(10_000.0, 100.0, 0.001, 0.5)
    (-4995.0, -49.95)
    """
    s = (1.0 - impedance) * a0
    return -stiffness * s, -damping * s


def _direct_contact(root: ET.Element, pc: PlateConfig) -> None:
    """The pen tip - plate contact pair with the direct spring-damper (see the module docstring): compile the scene
    once for the bodies' ``invweight0``, then write the calibrated ``solref``."""
    import mujoco

    d = pc.contact_impedance
    if not 1e-4 <= d <= 0.1:
        raise ValueError(f"the contact impedance must be within 0.0001-0.1, got {d}")
    contact = ET.SubElement(root, "contact")
    pair = ET.SubElement(
        contact,
        "pair",
        name="pen_plate",
        geom1="pen_tip",
        geom2="plate",
        condim="1",
        solref=_fmt([-1.0, -1.0]),
        solimp=_fmt([d, d, 0.001, 0.5, 2.0]),
    )
    model = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    pen = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pen"))
    plate = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "plate"))
    a0 = float(model.body_invweight0[pen, 0] + model.body_invweight0[plate, 0])
    pair.set("solref", _fmt(direct_contact_solref(pc.stiffness, pc.damping, d, a0)))
