"""Errors of the hardware path. All are ``OSError`` s (the CLI prints them as one line, exit code 1), except a
bad request, which is also a ``ValueError`` (exit code 2)."""

from __future__ import annotations

from itech_arm.hardware.protocol import Status, Transaction

MODBUS_EXCEPTIONS = {
    1: "illegal function",
    2: "illegal data address",
    3: "illegal data value",
    4: "device failure",
    5: "acknowledge",
    6: "device busy",
    8: "memory parity error",
    10: "gateway path unavailable",
    11: "gateway target failed to respond",
}


class MdportError(OSError):
    """A transaction through mdport failed. ``status`` is the :class:`~itech_arm.hardware.protocol.Status`."""

    status: Status = Status.INTERNAL

    def __init__(self, message: str, *, device: int | None = None) -> None:
        super().__init__(message)
        self.device = device

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class MdportTimeoutError(MdportError):
    """The device did not answer in time."""

    status = Status.TIMEOUT


class MdportFrameError(MdportError):
    """The device answered with a broken frame (CRC error or garbled bytes)."""

    status = Status.BAD_FRAME


class MdportModbusError(MdportError):
    """The device answered with a Modbus exception; ``exception_code`` says which."""

    status = Status.MODBUS_EXCEPTION

    def __init__(self, message: str, *, device: int | None = None, exception_code: int = 0) -> None:
        super().__init__(message, device=device)
        self.exception_code = exception_code


class MdportBadRequestError(MdportError, ValueError):
    """The request was malformed or invalid; nothing was sent on the bus."""

    status = Status.BAD_REQUEST


class MdportPortDownError(MdportError):
    """mdport's serial port is not open (adapter unplugged); nothing was sent."""

    status = Status.PORT_DOWN


class MdportBusyError(MdportError):
    """This client has too many requests queued in mdport."""

    status = Status.BUSY


class MdportExpiredError(MdportError):
    """The request's deadline passed before this transaction could be sent; it was dropped unsent."""

    status = Status.EXPIRED


class MdportSkippedError(MdportError):
    """Not sent: an earlier transaction of a stop-on-error batch failed."""

    status = Status.SKIPPED


class MdportUnavailableError(MdportError):
    """No reply from mdport at all: "mdport unreachable" (not running, killed, hung, or not to be trusted)."""

    status = Status.UNREACHABLE


class MdportShuttingDownError(MdportUnavailableError):
    """mdport answered that it is stopping; nothing more was sent."""

    status = Status.SHUTTING_DOWN


class MdportPermissionError(MdportError, PermissionError):
    """mdport's write policy refused the request: a guarded register, a broadcast or the emulator's control
    device, outside maintenance mode; or a peer mdport does not trust. Nothing was sent."""

    status = Status.FORBIDDEN


_BY_STATUS: dict[Status, type[MdportError]] = {
    c.status: c
    for c in (
        MdportTimeoutError,
        MdportFrameError,
        MdportModbusError,
        MdportBadRequestError,
        MdportPortDownError,
        MdportBusyError,
        MdportExpiredError,
        MdportSkippedError,
        MdportUnavailableError,
        MdportShuttingDownError,
        MdportPermissionError,
    )
}
_BY_STATUS[Status.INTERNAL] = MdportError


def describe(t: Transaction) -> str:
    """``device 3, FC23 write 6 at 0x0040 + read 6 at 0x0050``."""
    if t.fc in (3, 4):
        what = f"FC{t.fc} read {t.count} at {t.address:#06x}"
    elif t.fc in (6, 16):
        what = f"FC{t.fc} write {len(t.values)} at {t.write_address:#06x}"
    else:
        what = f"FC23 write {len(t.values)} at {t.write_address:#06x} + read {t.count} at {t.address:#06x}"
    who = "broadcast" if t.device == 0 else f"device {t.device}"
    return f"{who}, {what}"


def error_for(status: Status, t: Transaction | None, *, exception_code: int = 0, detail: str = "") -> MdportError:
    """The exception for a failed transaction (``t``) or request (``t`` None)."""
    where = describe(t) + ": " if t is not None else ""
    text = {
        Status.TIMEOUT: "no answer in time (device absent, unpowered or the line broken?)",
        Status.BAD_FRAME: "the answer failed its CRC check or was garbled",
        Status.MODBUS_EXCEPTION: f"Modbus exception {exception_code} "
        f"({MODBUS_EXCEPTIONS.get(exception_code, 'unknown')})",
        Status.BAD_REQUEST: "bad request",
        Status.PORT_DOWN: "mdport's serial port is not open (adapter unplugged?)",
        Status.BUSY: "too many requests queued for this client",
        Status.EXPIRED: "dropped unsent: the request's deadline passed first",
        Status.SKIPPED: "not sent: an earlier transaction of the batch failed",
        Status.SHUTTING_DOWN: "mdport is shutting down",
        Status.FORBIDDEN: "refused by mdport's write policy",
        Status.UNREACHABLE: "mdport unreachable",
        Status.INTERNAL: "mdport internal error",
    }.get(status, f"failed ({status.name})")
    if detail:
        colon = (Status.BAD_REQUEST, Status.INTERNAL, Status.FORBIDDEN, Status.UNREACHABLE)
        text = f"{text}: {detail}" if status in colon else f"{text} ({detail})"
    cls = _BY_STATUS.get(status, MdportError)
    device = t.device if t is not None else None
    if cls is MdportModbusError:
        return MdportModbusError(where + text, device=device, exception_code=exception_code)
    return cls(where + text, device=device)
