"""Controllers. They see only the :class:`~itech_arm.robot.Robot` interface's measurements and commands."""

from itech_arm.control.computed_torque import ComputedTorque, PDGravity, gains_for_bandwidth, reference_from

__all__ = ["ComputedTorque", "PDGravity", "gains_for_bandwidth", "reference_from"]
