"""itech_arm: software for the I-TECH 6-DOF humanoid robot arm.

The arm as data (:mod:`itech_arm.model`), closed-form kinematics (:mod:`itech_arm.kinematics`), trajectory
planning (:mod:`itech_arm.trajectory`), and the :class:`Arm` that ties them together.

The names below are loaded when first used, so that a command which needs neither Pinocchio nor the arm
(``--help``, the hardware path's daemons) starts without importing them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from itech_arm.arm import Arm
    from itech_arm.kinematics.inverse import UnreachableError
    from itech_arm.model.description import DescriptionError

__version__ = "0.1.0"
__all__ = ["Arm", "DescriptionError", "UnreachableError", "__version__"]

_LAZY = {
    "Arm": "itech_arm.arm",
    "UnreachableError": "itech_arm.kinematics.inverse",
    "DescriptionError": "itech_arm.model.description",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'itech_arm' has no attribute {name!r}")
