"""The arm's visual and collision shapes, from the description file: one definition for the MuJoCo scene and the
URDF export.

Each link carries capsules along its modules; the pen side of the wrist sensor carries the sensor disc (a
cylinder), the pen's body and its cone (capsules) and the ball tip (a sphere). Coordinates are those of the body
that carries a shape: link frame i (Craig's modified DH) for the links, the sensor's measuring frame (z along the
tool, see :func:`itech_arm.kinematics.chain.sensor_placement`) for the pen. Metres throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

from itech_arm.model.description import ArmDescription

Point = tuple[float, float, float]

PEN_TIP_RADIUS = 0.0015  # m, the ball at the pen's tip (its centre sits one radius behind the tool point)


@dataclass(frozen=True)
class Shape:
    """A primitive in its body's frame (m): a ``capsule`` or ``cylinder`` from ``p0`` to ``p1``, or a ``sphere``
    centred on ``p0`` (``p1 == p0``), of ``radius``. ``part`` says which material it wears (``arm``, ``joint``,
    ``sensor``, ``pen``, ``tip``)."""

    name: str
    kind: str
    p0: Point
    p1: Point
    radius: float
    part: str


def link_capsules(desc: ArmDescription) -> list[list[tuple[Point, Point, float]]]:
    """Per link, its capsules ``(from, to, radius)`` in link coordinates: the module housings along each link.

    >>> from itech_arm.model import load_description
    >>> caps = link_capsules(load_description())
    >>> len(caps), caps[2][0][0]  # the upper arm runs along -z3 from the elbow up to the shoulder
    (6, (0, 0, -0.18))
    """
    LA, LF = desc.LA, desc.LF
    return [
        [((0, 0, -0.045), (0, 0, 0.045), 0.045)],  # shoulder yoke
        [((0, 0, 0), (0, -0.07, 0), 0.04)],  # along axis 3 (-y2)
        [((0, 0, -LA + 0.06), (0, 0, -0.045), 0.035), ((0, -0.045, 0), (0, 0.045, 0), 0.04)],  # upper arm + elbow
        [((0, 0, 0), (0, -0.07, 0), 0.035)],  # along axis 5 (-y4)
        [((0, 0, -LF + 0.06), (0, 0, -0.04), 0.03), ((0, -0.04, 0), (0, 0.04, 0), 0.035)],  # forearm + wrist
        [((0, 0, 0), (0, -(desc.sensor.offset - 0.005), 0), 0.03)],  # hand flange to the sensor
    ]


def link_shapes(desc: ArmDescription) -> list[list[Shape]]:
    """:func:`link_capsules` as named :class:`Shape` s (``link{i}_geom{k}``; the first of a link is its housing,
    the others its joint modules)."""
    return [
        [
            Shape(f"link{i + 1}_geom{k}", "capsule", p0, p1, r, "arm" if k == 0 else "joint")
            for k, (p0, p1, r) in enumerate(caps)
        ]
        for i, caps in enumerate(link_capsules(desc))
    ]


def pen_shapes(desc: ArmDescription) -> list[Shape]:
    """The tool side of the wrist sensor, in the sensor's frame (z along the tool): the sensor disc, the pen's
    body, its cone and the ball tip whose surface touches the tool point E.

    >>> from itech_arm.model import load_description
    >>> d = load_description()
    >>> tip = pen_shapes(d)[-1]
    >>> tip.kind, round(tip.p0[2] + tip.radius, 5) == round(d.LE - d.sensor.offset, 5)
    ('sphere', True)
    """
    h, L, r = desc.sensor.height, desc.pen_length, desc.pen.radius
    tipz = desc.LE - desc.sensor.offset - PEN_TIP_RADIUS  # the tip ball's centre
    cone = h + L - 0.012  # where the pen's body narrows to the cone
    return [
        Shape("sensor_disc", "cylinder", (0.0, 0.0, 0.0), (0.0, 0.0, h), desc.sensor.diameter / 2, "sensor"),
        Shape("pen_body", "capsule", (0.0, 0.0, h + r), (0.0, 0.0, cone), r, "pen"),
        Shape("pen_cone", "capsule", (0.0, 0.0, cone), (0.0, 0.0, tipz), 0.003, "pen"),
        Shape("pen_tip", "sphere", (0.0, 0.0, tipz), (0.0, 0.0, tipz), PEN_TIP_RADIUS, "tip"),
    ]
