"""Where mdport listens: the default endpoint and the rules that keep the arm's bus to its owner.

The default is an ipc:// socket in a directory of the user's own, ``$XDG_RUNTIME_DIR/itech-arm-mdport/mdport``
(else ``/tmp/itech-arm-mdport-UID/mdport``), or ``$ITECH_ARM_MDPORT`` when set. What mdport binds:

* ``ipc://PATH``: a Unix socket in a directory that only mdport's user can enter (mdport creates it 0700, or
  refuses one that someone else owns or that others may write to), the socket itself 0600; every peer's uid
  is checked on connection (:mod:`itech_arm.hardware.access`). Abstract sockets (``ipc://@name``) have no owner
  and no permissions, so anyone on the host could connect: refused.
* ``tcp://``: only with CURVE keys (ZeroMQ's authenticated encryption): no key, no bind. Interfaces other than
  loopback need ``allow_remote`` as well: whoever reaches the endpoint moves the arm.
* ``inproc://``: the same process only (tests).

>>> check_bind("ipc:///run/user/1000/itech-arm-mdport/mdport")
>>> check_bind("tcp://127.0.0.1:5555", curve=True)
>>> check_bind("tcp://127.0.0.1:5555")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: refusing to bind mdport to tcp://127.0.0.1:5555 without CURVE keys: ...
>>> check_bind("ipc://@mdport")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: refusing to bind mdport to ipc://@mdport: an abstract socket ...
"""

from __future__ import annotations

import contextlib
import ipaddress
import os
import stat
import tempfile
from pathlib import Path

ENV = "ITECH_ARM_MDPORT"
SOCKET_NAME = "mdport"


def default_endpoint() -> str:
    """``$ITECH_ARM_MDPORT``, else ``ipc://$XDG_RUNTIME_DIR/itech-arm-mdport/mdport`` (or
    ``/tmp/itech-arm-mdport-UID/mdport``)."""
    env = os.environ.get(ENV)
    if env:
        return env
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    d = (
        Path(runtime) / "itech-arm-mdport"
        if runtime
        else Path(tempfile.gettempdir()) / f"itech-arm-mdport-{os.getuid()}"
    )
    return f"ipc://{d / SOCKET_NAME}"


def check_bind(endpoint: str, allow_remote: bool = False, curve: bool = False) -> None:
    """Raise ValueError unless mdport may bind ``endpoint`` (see the module docstring)."""
    scheme, sep, rest = endpoint.partition("://")
    if not sep or not rest:
        raise ValueError(f"not a ZeroMQ endpoint: {endpoint!r} (expected ipc://PATH or tcp://HOST:PORT)")
    if scheme == "inproc":
        return
    if scheme == "ipc":
        if rest.startswith("@"):
            raise ValueError(
                f"refusing to bind mdport to {endpoint}: an abstract socket has no owner and no permissions, "
                "anyone on this host could connect; use a socket path"
            )
        return
    if scheme != "tcp":
        raise ValueError(f"refusing to bind mdport to {endpoint}: only ipc:// and tcp:// (with CURVE keys)")
    if not curve:
        raise ValueError(
            f"refusing to bind mdport to {endpoint} without CURVE keys: any program that reaches a TCP port "
            "could move the arm; use an ipc:// socket, or give mdport a server key and the clients' public keys"
        )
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
            "remote binding must be allowed explicitly"
        )


def ipc_path(endpoint: str) -> Path | None:
    """The socket file of an ipc:// endpoint (None for other schemes)."""
    return Path(endpoint[len("ipc://") :]) if endpoint.startswith("ipc://") else None


def is_tcp(endpoint: str) -> bool:
    return endpoint.startswith("tcp://")


def private_directory(directory: Path, *, shared: bool = False) -> None:
    """Make sure ``directory`` exists, is a real directory owned by this user and that nobody else may write
    to it. Creates it if missing, mode 0700 (0711 with ``shared``: others may reach a socket inside but not list
    or add anything); an existing one is left as it is. Raises PermissionError naming the problem otherwise."""
    mode = 0o711 if shared else 0o700
    if not os.path.lexists(directory):
        directory.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.suppress(FileExistsError):
            os.mkdir(directory, mode)
            os.chmod(directory, mode)  # whatever the umask
    st = os.lstat(directory)
    if not stat.S_ISDIR(st.st_mode):
        raise PermissionError(f"{directory} is not a directory (a symlink or a file): refusing to put mdport there")
    if st.st_uid != os.geteuid():
        raise PermissionError(
            f"{directory} belongs to uid {st.st_uid}, not to this user ({os.geteuid()}): refusing to put mdport's "
            "socket where someone else controls it"
        )
    if stat.S_IMODE(st.st_mode) & 0o022:
        raise PermissionError(
            f"{directory} may be written by others (mode {stat.S_IMODE(st.st_mode):04o}): mdport needs a directory "
            "only its user controls"
        )
