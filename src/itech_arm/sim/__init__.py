"""The MuJoCo simulator: the scene generated from the description file, and ``SimRobot``.

Offscreen rendering needs an OpenGL back-end chosen before mujoco is imported: without a display this package
defaults ``MUJOCO_GL`` to ``osmesa`` (Debian's libosmesa6; set ``MUJOCO_GL=egl`` for a GPU).
"""

import os

if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "osmesa")

from itech_arm.sim.plate import Custom, PlateMotion, Ramp, Sine, Still
from itech_arm.sim.robot import DriverGains, Sensing, SensorConfig, SimRobot, Truth
from itech_arm.sim.scene import PlateConfig, SceneConfig, build_mjcf

__all__ = [
    "Custom",
    "DriverGains",
    "PlateConfig",
    "PlateMotion",
    "Ramp",
    "SceneConfig",
    "Sensing",
    "SensorConfig",
    "SimRobot",
    "Sine",
    "Still",
    "Truth",
    "build_mjcf",
]
