"""Who may talk to mdport, and whom a client trusts as mdport.

**mdport's side** (:class:`PeerPolicy`, a ZeroMQ ZAP handler, RFC 27): on ipc:// every connecting peer's uid is
read from the kernel (SO_PEERCRED; ZeroMQ passes it to the handler as ``host:uid:gid:pid``) and must be mdport's
own or on the allow-list; on tcp:// the peer must prove a CURVE key on the list of authorised clients. Anything
else is refused during the handshake: not one byte of it reaches the request decoder.

**The client's side** (:func:`check_daemon`): before it sends anything to an ipc:// endpoint, the client checks
that the socket's directory and file belong to its own uid (or an allowed one), that nobody else may write to
that directory, and asks the kernel who is listening (SO_PEERCRED on a probe connection): a fake daemon put up
by another user, in a directory that user controls, is not trusted. On tcp:// the CURVE handshake authenticates
the server by its public key.

Allow-lists: ``$ITECH_ARM_MDPORT_UIDS`` (comma-separated uids) on both sides, or the arguments. CURVE keys are
ZeroMQ certificate files (``zmq.auth.create_certificates``; ``itech-arm mdport keys DIR`` makes a set); a
client finds its pair in ``$ITECH_ARM_MDPORT_CURVE`` = ``CLIENT_SECRET_FILE:SERVER_PUBLIC_FILE``.
"""

from __future__ import annotations

import os
import socket
import stat
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from itech_arm.hardware.endpoint import ipc_path

ENV_UIDS = "ITECH_ARM_MDPORT_UIDS"
ENV_CURVE = "ITECH_ARM_MDPORT_CURVE"
ZAP_ENDPOINT = "inproc://zeromq.zap.01"
ZAP_DOMAIN = b"mdport"
_PEERCRED = struct.Struct("3i")  # pid, uid, gid


def env_uids() -> frozenset[int]:
    """The uids in ``$ITECH_ARM_MDPORT_UIDS`` (ValueError if it is not a comma-separated list of integers)."""
    text = os.environ.get(ENV_UIDS, "").strip()
    if not text:
        return frozenset()
    try:
        return frozenset(int(p) for p in text.split(",") if p.strip())
    except ValueError:
        raise ValueError(f"${ENV_UIDS} must be comma-separated uids, got {text!r}") from None


def user_name(uid: int) -> str:
    """``uid 65534 (nobody)``."""
    try:
        import pwd

        return f"uid {uid} ({pwd.getpwuid(uid).pw_name})"
    except (KeyError, ImportError):
        return f"uid {uid}"


@dataclass(frozen=True)
class CurveKeys:
    """A CURVE key pair (z85-encoded bytes) and, for a client, the server's public key."""

    public: bytes
    secret: bytes
    server_public: bytes | None = None

    @staticmethod
    def load(secret_file: str | Path, server_public_file: str | Path | None = None) -> CurveKeys:
        """From ZeroMQ certificate files: one's own ``*.key_secret`` (and the server's ``*.key``)."""
        import zmq.auth

        try:
            public, secret = zmq.auth.load_certificate(str(secret_file))
            server = None if server_public_file is None else zmq.auth.load_certificate(str(server_public_file))[0]
        except (OSError, ValueError) as exc:
            raise ValueError(f"cannot read CURVE certificate: {exc}") from None
        if secret is None:
            raise ValueError(f"{secret_file} holds no secret key (use the *.key_secret file)")
        return CurveKeys(public, secret, server)

    @staticmethod
    def from_env() -> CurveKeys | None:
        """The client's keys from ``$ITECH_ARM_MDPORT_CURVE`` (None when unset)."""
        text = os.environ.get(ENV_CURVE, "").strip()
        if not text:
            return None
        secret, sep, server = text.partition(":")
        if not sep or not secret or not server:
            raise ValueError(f"${ENV_CURVE} must be CLIENT_SECRET_FILE:SERVER_PUBLIC_FILE, got {text!r}")
        return CurveKeys.load(secret, server)


def load_public_keys(directory: str | Path) -> frozenset[bytes]:
    """Every public key in ``directory``'s ``*.key`` certificates (the authorised clients)."""
    import zmq.auth

    d = Path(directory)
    if not d.is_dir():
        raise ValueError(f"{d} is not a directory of client certificates")
    keys = []
    for f in sorted(d.glob("*.key")):
        try:
            keys.append(zmq.auth.load_certificate(str(f))[0])
        except (OSError, ValueError) as exc:
            raise ValueError(f"cannot read CURVE certificate {f}: {exc}") from None
    if not keys:
        raise ValueError(f"no client certificates (*.key) in {d}")
    return frozenset(keys)


def make_keys(directory: str | Path) -> dict[str, Path]:
    """A server and a client certificate pair in ``directory`` (created 0700): what ``mdport keys`` writes."""
    import zmq.auth

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    out: dict[str, Path] = {}
    for name in ("server", "client"):
        public, secret = zmq.auth.create_certificates(str(d), name)
        os.chmod(secret, 0o600)
        out[f"{name}_public"] = Path(public)
        out[f"{name}_secret"] = Path(secret)
    (d / "clients").mkdir(exist_ok=True)
    (d / "clients" / "client.key").write_bytes(Path(out["client_public"]).read_bytes())
    out["clients"] = d / "clients"
    return out


@dataclass
class PeerPolicy:
    """mdport's ZAP handler: ipc peers by uid, tcp peers by CURVE key. ``refused`` counts who was turned away."""

    uids: frozenset[int]
    curve_clients: frozenset[bytes] = frozenset()
    refused: dict[str, int] = field(default_factory=dict)
    accepted: int = 0

    @staticmethod
    def for_this_user(extra: Iterable[int] = (), curve_clients: Iterable[bytes] = ()) -> PeerPolicy:
        return PeerPolicy(frozenset({os.geteuid(), *extra, *env_uids()}), frozenset(curve_clients))

    def decide(self, mechanism: bytes, address: bytes, credentials: list[bytes]) -> tuple[bool, str]:
        """Allow or refuse one connection; the text says who and why."""
        if mechanism == b"CURVE":
            key = credentials[0] if credentials else b""
            import zmq.utils.z85

            if len(key) == 32 and zmq.utils.z85.encode(key) in self.curve_clients:
                return True, "curve"
            return False, f"unknown CURVE key from {address.decode(errors='replace')}"
        if mechanism != b"NULL":
            return False, f"mechanism {mechanism.decode(errors='replace')} not accepted"
        parts = address.decode(errors="replace").rsplit(":", 3)
        if len(parts) == 4 and parts[1].isdigit():  # ipc: host:uid:gid:pid from SO_PEERCRED
            uid, pid = int(parts[1]), parts[3]
            if uid in self.uids:
                return True, f"uid {uid}"
            return False, f"{user_name(uid)} (pid {pid}) is not allowed"
        if address == b"":  # inproc: this very process
            return True, "inproc"
        return False, f"unauthenticated peer {address.decode(errors='replace')}"

    def handle(self, frames: list[bytes]) -> list[bytes]:
        """One ZAP request -> its reply (RFC 27: version, request id, status code, text, user id, metadata)."""
        if len(frames) < 6 or frames[0] != b"1.0":
            return [b"1.0", frames[1] if len(frames) > 1 else b"", b"500", b"bad ZAP request", b"", b""]
        request_id, _domain, address, _identity, mechanism = frames[1:6]
        ok, why = self.decide(mechanism, address, list(frames[6:]))
        if ok:
            self.accepted += 1
            return [b"1.0", request_id, b"200", b"OK", why.encode(), b""]
        self.refused[why] = self.refused.get(why, 0) + 1
        return [b"1.0", request_id, b"400", why.encode(), b"", b""]


def peer_credentials(path: Path, timeout: float = 1.0) -> tuple[int, int, int]:
    """``(pid, uid, gid)`` of the process listening on the Unix socket ``path`` (SO_PEERCRED on a probe
    connection). OSError when nothing listens there."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        s.settimeout(timeout)
        s.connect(str(path))
        pid, uid, gid = _PEERCRED.unpack(s.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, _PEERCRED.size))
        return pid, uid, gid
    finally:
        s.close()


def check_daemon(endpoint: str, uids: Iterable[int] = ()) -> None:
    """Refuse to trust the mdport at an ipc ``endpoint`` unless it, its socket file and the socket's directory
    belong to this user or an allowed uid, and nobody else may write to that directory (see the module
    docstring). Raises PermissionError (not to be trusted) or FileNotFoundError / ConnectionRefusedError
    (nothing is listening). Other schemes are not checked here (tcp is authenticated by CURVE)."""
    path = ipc_path(endpoint)
    if path is None:
        return
    if str(path).startswith("@"):
        raise PermissionError(f"refusing {endpoint}: an abstract socket has no owner, anyone could be serving it")
    trusted = frozenset({os.geteuid(), *uids, *env_uids()})
    d = path.parent
    try:
        dst = os.lstat(d)
    except FileNotFoundError:
        raise FileNotFoundError(f"nothing at {endpoint}: directory {d} does not exist") from None
    if not stat.S_ISDIR(dst.st_mode) or dst.st_uid not in trusted or stat.S_IMODE(dst.st_mode) & 0o022:
        why = (
            "is not a directory"
            if not stat.S_ISDIR(dst.st_mode)
            else f"belongs to {user_name(dst.st_uid)}"
            if dst.st_uid not in trusted
            else f"may be written by others (mode {stat.S_IMODE(dst.st_mode):04o})"
        )
        raise PermissionError(f"refusing to trust mdport at {endpoint}: its directory {d} {why}")
    try:
        sst = os.lstat(path)
    except FileNotFoundError:
        raise FileNotFoundError(f"nothing at {endpoint}: no socket {path}") from None
    if not stat.S_ISSOCK(sst.st_mode):
        raise PermissionError(f"refusing to trust mdport at {endpoint}: {path} is not a socket")
    if sst.st_uid not in trusted:
        raise PermissionError(f"refusing to trust mdport at {endpoint}: the socket belongs to {user_name(sst.st_uid)}")
    pid, uid, _gid = peer_credentials(path)
    if uid not in trusted:
        raise PermissionError(
            f"refusing to trust mdport at {endpoint}: the process serving it (pid {pid}) runs as {user_name(uid)}, "
            "not as this user or an allowed one"
        )
