"""Rigid-body dynamics of the arm on Pinocchio (Eq. 27), from the same description file as the kinematics.

``tau = D(q) qdd + C(q, qd) qd + g(q)`` (Eq. 27). D includes each motor's rotor inertia reflected through its
gear (armature ``J_rotor ratio^2``), which dominates the arm's own inertia. An optional payload (kg) is a point
mass at the tool point. Friction is kept apart from the rigid-body terms (:func:`friction_torque`): it is a
property of the harmonic drives, modelled by the simulator and compensated (or not) by controllers.

Pinocchio is the engine; this module only builds its models and gives the terms the paper's names.
"""

from itech_arm.dynamics.model import Dynamics, friction_torque

__all__ = ["Dynamics", "friction_torque"]
