"""The same arm in Robotics Toolbox for Python: a second, independent dynamics engine for cross-checks.

:func:`rtb_robot` builds a ``roboticstoolbox.DHRobot`` of ``RevoluteMDH`` links straight from the description
file, without going through Pinocchio: each link's mass ``m``, centre of mass ``r`` and inertia ``I`` (about the
centre of mass, link frame), and the motor as ``Jm`` (rotor inertia, kg m^2) and ``G`` (gear ratio). Robotics
Toolbox adds ``G^2 Jm qdd`` to each joint's torque, which is exactly Pinocchio's armature ``J_rotor ratio^2``.
The F/T sensor, the pen and an optional payload point mass are merged into link 6 with the parallel-axis
theorem (written out here, independently of Pinocchio's ``Inertia`` algebra). Friction is left out (``B = 0``,
``Tc = 0``), as in :class:`~itech_arm.dynamics.Dynamics`.

Gravity: Robotics Toolbox takes the gravitational acceleration in the base frame (its default is
``[0, 0, -9.81]``, i.e. z up). Here it is set to the arm's gravity in frame 0, ``+9.81`` along x0 for the
shipped mounting.

Robotics Toolbox is optional (``pip install roboticstoolbox-python``; the ``dev`` and ``bench`` extras have it).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.kinematics.chain import tool_inertias
from itech_arm.model.description import ArmDescription

FloatArray = NDArray[np.float64]


def combine_inertias(parts: list[tuple[float, FloatArray, FloatArray]]) -> tuple[float, FloatArray, FloatArray]:
    """Merge rigid bodies ``(mass kg, centre of mass m, inertia about it kg m^2)`` given in one frame.

    Returns the total mass, the common centre of mass and the inertia about it (parallel-axis theorem,
    ``I + m (|r|^2 E - r r^T)`` for each part's offset r from the common centre).

    >>> m, c, I = combine_inertias([(1.0, np.array([0.0, 0, 0]), np.zeros((3, 3))),
    ...                             (1.0, np.array([0.0, 0, 2]), np.zeros((3, 3)))])
    >>> m, c.tolist(), np.diag(I).tolist()  # two unit masses 2 m apart: 2 x 1 kg x (1 m)^2 about x and y
    (2.0, [0.0, 0.0, 1.0], [2.0, 2.0, 0.0])
    """
    mass = float(sum(p[0] for p in parts))
    if not mass > 0:
        raise ValueError("combined mass must be positive")
    com = sum((p[0] * np.asarray(p[1], dtype=np.float64) for p in parts), np.zeros(3)) / mass
    inertia = np.zeros((3, 3))
    for m, c, I in parts:
        r = np.asarray(c, dtype=np.float64) - com
        inertia += np.asarray(I, dtype=np.float64) + m * (float(r @ r) * np.eye(3) - np.outer(r, r))
    return mass, com, inertia


def link6_inertia(desc: ArmDescription, payload_kg: float = 0.0) -> tuple[float, FloatArray, FloatArray]:
    """Link 6 with the sensor, the pen and a payload point mass at the tool point, in link frame 6."""
    link = desc.links[5]
    parts: list[tuple[float, FloatArray, FloatArray]] = [(link.mass, np.array(link.com), link.inertia_matrix())]
    parts += tool_inertias(desc)
    if payload_kg > 0:
        parts.append((payload_kg, desc.tool_transform()[:3, 3].copy(), np.zeros((3, 3))))
    return combine_inertias(parts)


def rtb_robot(desc: ArmDescription, payload_kg: float = 0.0) -> Any:
    """A Robotics Toolbox ``DHRobot`` (modified DH) of the arm with its inertial parameters and motor inertias.

    Raises ImportError if Robotics Toolbox for Python is not installed.
    """
    if not (np.isfinite(payload_kg) and payload_kg >= 0):
        raise ValueError(f"payload_kg must be a finite number >= 0, got {payload_kg!r}")
    import roboticstoolbox as rtb
    from spatialmath import SE3

    links = []
    for i, (joint, link) in enumerate(zip(desc.joints, desc.links, strict=True)):
        if i == 5:
            m, r, I = link6_inertia(desc, payload_kg)
        else:
            m, r, I = link.mass, np.array(link.com), link.inertia_matrix()
        links.append(
            rtb.RevoluteMDH(
                alpha=joint.dh.alpha,
                a=joint.dh.a,
                d=joint.dh.d,
                m=m,
                r=r,
                I=I,
                Jm=joint.actuator.rotor_inertia,
                G=joint.actuator.ratio,
                B=0.0,
                Tc=[0.0, 0.0],
                qlim=[joint.lower, joint.upper],
                name=joint.name,
            )
        )
    return rtb.DHRobot(
        links, name="itech_arm", tool=SE3(desc.tool_transform(), check=False), gravity=desc.mounting.gravity
    )
