"""The hardware path: the Keler drive protocol, the mdport gatekeeper, the emulators, the Net F/T client and
:class:`HardwareRobot`. See ``docs/hardware.md``.

Importing this package is cheap: pymodbus is only loaded by the daemon and the emulator.
"""

from itech_arm.hardware.client import AsyncMdportClient, MdportClient
from itech_arm.hardware.errors import (
    MdportBadRequestError,
    MdportBusyError,
    MdportError,
    MdportExpiredError,
    MdportFrameError,
    MdportModbusError,
    MdportPermissionError,
    MdportPortDownError,
    MdportShuttingDownError,
    MdportSkippedError,
    MdportTimeoutError,
    MdportUnavailableError,
)
from itech_arm.hardware.netft import NetFT, NetFTEmulator, NetFTTimeoutError, WrenchSource
from itech_arm.hardware.robot import (
    DriveFaultError,
    EmergencyStopError,
    HardwareError,
    HardwareRobot,
    LoopStarvedError,
    SafetyRegisterError,
    open_robot,
)

__all__ = [
    "AsyncMdportClient",
    "DriveFaultError",
    "EmergencyStopError",
    "HardwareError",
    "HardwareRobot",
    "LoopStarvedError",
    "MdportBadRequestError",
    "MdportBusyError",
    "MdportClient",
    "MdportError",
    "MdportExpiredError",
    "MdportFrameError",
    "MdportModbusError",
    "MdportPermissionError",
    "MdportPortDownError",
    "MdportShuttingDownError",
    "MdportSkippedError",
    "MdportTimeoutError",
    "MdportUnavailableError",
    "NetFT",
    "NetFTEmulator",
    "NetFTTimeoutError",
    "SafetyRegisterError",
    "WrenchSource",
    "open_robot",
]
