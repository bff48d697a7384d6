"""Where mdport listens: the default endpoint and the rule that keeps the arm's bus off the network.

The default is an ipc:// socket in the user's runtime directory (``$XDG_RUNTIME_DIR``, else ``/tmp``), or
``$ITECH_ARM_MDPORT`` when set. mdport binds ipc://, inproc:// and loopback tcp:// endpoints; anything else
(another interface, a wildcard, multicast) only with ``allow_remote``: whoever reaches the endpoint moves the
arm.

>>> check_bind("tcp://127.0.0.1:5555")
>>> check_bind("tcp://0.0.0.0:5555")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: refusing to bind mdport to tcp://0.0.0.0:5555: not a loopback address ...
"""

from __future__ import annotations

import ipaddress
import os
import tempfile
from pathlib import Path

ENV = "ITECH_ARM_MDPORT"


def default_endpoint() -> str:
    """``$ITECH_ARM_MDPORT``, else ``ipc://$XDG_RUNTIME_DIR/itech-arm-mdport`` (or under the temp dir)."""
    env = os.environ.get(ENV)
    if env:
        return env
    base = os.environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir()
    return f"ipc://{Path(base) / f'itech-arm-mdport-{os.getuid()}'}"


def check_bind(endpoint: str, allow_remote: bool = False) -> None:
    """Raise ValueError unless ``endpoint`` is ipc://, inproc:// or loopback tcp:// (or ``allow_remote``)."""
    scheme, sep, rest = endpoint.partition("://")
    if not sep or not rest:
        raise ValueError(f"not a ZeroMQ endpoint: {endpoint!r} (expected ipc://PATH or tcp://127.0.0.1:PORT)")
    if scheme in ("ipc", "inproc"):
        return
    if scheme != "tcp":
        if allow_remote:
            return
        raise ValueError(f"refusing to bind mdport to {endpoint}: only ipc:// and loopback tcp:// by default")
    host = rest.rsplit(":", 1)[0] if ":" in rest else rest
    host = host.strip("[]")
    if host == "localhost":
        return
    try:
        loop = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loop = False  # an interface name or a wildcard
    if not loop and not allow_remote:
        raise ValueError(
            f"refusing to bind mdport to {endpoint}: not a loopback address (anyone who reaches it moves the arm); "
            "use ipc:// or 127.0.0.1, or pass --allow-remote"
        )


def ipc_path(endpoint: str) -> Path | None:
    """The socket file of an ipc:// endpoint (None for other schemes)."""
    return Path(endpoint[len("ipc://") :]) if endpoint.startswith("ipc://") else None
