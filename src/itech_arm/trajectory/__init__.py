"""Trajectory planning: joint-space profiles (Eq. 26 and friends) and Cartesian paths through the IK."""

from itech_arm.trajectory.profiles import (
    PROFILES,
    JointPath,
    Trajectory,
    cubic,
    min_duration,
    plan,
    quintic,
    trapezoid,
)

__all__ = ["PROFILES", "JointPath", "Trajectory", "cubic", "min_duration", "plan", "quintic", "trapezoid"]
