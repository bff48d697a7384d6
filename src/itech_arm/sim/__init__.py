"""The MuJoCo simulator: the scene generated from the description file, and ``SimRobot``."""

from itech_arm.sim.plate import Custom, PlateMotion, Ramp, Sine, Still
from itech_arm.sim.robot import DriverGains, SensorConfig, SimRobot, Truth
from itech_arm.sim.scene import PlateConfig, SceneConfig, build_mjcf

__all__ = [
    "Custom",
    "DriverGains",
    "PlateConfig",
    "PlateMotion",
    "Ramp",
    "SceneConfig",
    "SensorConfig",
    "SimRobot",
    "Sine",
    "Still",
    "Truth",
    "build_mjcf",
]
