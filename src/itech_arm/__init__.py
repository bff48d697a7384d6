"""itech_arm: software for the I-TECH 6-DOF humanoid robot arm.

The arm as data (:mod:`itech_arm.model`), closed-form kinematics (:mod:`itech_arm.kinematics`), trajectory
planning (:mod:`itech_arm.trajectory`), and the :class:`Arm` that ties them together.
"""

from itech_arm.arm import Arm
from itech_arm.kinematics.inverse import UnreachableError
from itech_arm.model.description import DescriptionError

__version__ = "0.1.0"
__all__ = ["Arm", "DescriptionError", "UnreachableError", "__version__"]
