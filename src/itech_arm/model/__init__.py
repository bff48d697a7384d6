"""The arm as data: the description file (``itech_arm.toml``) and its validation."""

from itech_arm.model.description import (
    Actuator,
    ArmDescription,
    DescriptionError,
    DHRow,
    Joint,
    Link,
    load_description,
)

__all__ = ["Actuator", "ArmDescription", "DHRow", "DescriptionError", "Joint", "Link", "load_description"]
