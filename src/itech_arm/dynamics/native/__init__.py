"""Pinocchio's own C++ inverse dynamics (``pinocchio::rnea``) called from compiled kernels, no Python between.

``pin.rnea`` through Pinocchio's Python binding costs about 1.4 us alone and 3-3.5 us inside a control tick, most
of it the binding's conversion of its arguments; the algorithm itself takes about 0.9 us for this arm. This module
builds a small shared library (``rnea.cpp`` beside this file) that exposes ``pinocchio::rnea`` through a C ABI of
raw double pointers, compiled against the Pinocchio headers the installed ``pin`` wheel ships (the same Pinocchio
version as the binding) and Eigen's headers (the ``cmeel-eigen`` package, or Debian's ``libeigen3-dev``). The
model it runs is the Python model itself, passed through Pinocchio's own serialization (``Model.saveToString``
here, ``Model::loadFromString`` there): every field, the armature and a payload included. The dynamics stays
Pinocchio's; only the call path changes.

A kernel calls it with :func:`call_rnea` on a :class:`NativeRnea`'s :attr:`~NativeRnea.function` and
:attr:`~NativeRnea.handle` (plain integers: the compiled kernel stays cacheable, nothing of this process is baked
into it). :func:`native_rnea` gives one for a model, or None when the library cannot be had (no C++ compiler, no
Eigen headers, ``ITECH_ARM_NATIVE=0``): the callers then keep ``pin.rnea``, after one warning line.

The library is built once per machine and set of inputs (the source, the compiler's flags, the Pinocchio version
and the headers' places: a hash in its file name) into ``$ITECH_ARM_NATIVE_CACHE`` or
``~/.cache/itech-arm/native``: by ``scripts/setup`` (``python -m itech_arm.dynamics.native``), or on first use
(about a minute: the headers of Pinocchio and Boost take that to compile). Concurrent builds wait on a lock.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

SOURCE = Path(__file__).with_name("rnea.cpp")
ABI = 2  # itech_rnea_abi() of the library this module speaks to
FLAGS = (
    "-O2", "-DNDEBUG", "-std=c++17", "-shared", "-fPIC", "-fvisibility=hidden", "-Wno-deprecated-declarations",
    # (the compile definitions of Pinocchio's own CMake target, as the wheel's pinocchioTargets.cmake gives them)
    "-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30", "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
)  # fmt: skip

FloatArray = NDArray[np.float64]


class NativeUnavailableError(RuntimeError):
    """The native library cannot be built or loaded here (the message says why)."""


def cache_dir() -> Path:
    """Where the built library goes: ``$ITECH_ARM_NATIVE_CACHE``, else ``$XDG_CACHE_HOME/itech-arm/native``, else
    ``~/.cache/itech-arm/native``."""
    env = os.environ.get("ITECH_ARM_NATIVE_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "itech-arm" / "native"


def _prefix() -> Path:
    """The ``cmeel.prefix`` the ``pin`` wheel installed: Pinocchio's and Boost's headers (include/) and Boost's
    serialization library (lib/)."""
    import pinocchio

    for parent in Path(pinocchio.__file__).resolve().parents:
        if (parent / "include" / "pinocchio" / "algorithm" / "rnea.hpp").is_file():
            return parent
    raise NativeUnavailableError("the pin wheel's Pinocchio headers (cmeel.prefix/include/pinocchio) were not found")


def _eigen(prefix: Path) -> Path:
    """Eigen's headers: the ``cmeel-eigen`` package's (beside Pinocchio's), else Debian's ``libeigen3-dev``."""
    for d in (prefix / "include" / "eigen3", Path("/usr/include/eigen3"), Path("/usr/local/include/eigen3")):
        if (d / "Eigen" / "Core").is_file():
            return d
    raise NativeUnavailableError("no Eigen headers (pip install cmeel-eigen, or apt-get install libeigen3-dev)")


def _command(output: Path) -> list[str]:
    """The compiler's command line building the library into ``output``."""
    import pinocchio  # noqa: F401  (the prefix is pinocchio's)

    prefix = _prefix()
    cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    if cxx is None:
        raise NativeUnavailableError("no C++ compiler (g++) on PATH")
    lib = prefix / "lib"
    if not any(lib.glob("libboost_serialization.so*")):
        raise NativeUnavailableError(f"Boost's serialization library is not in {lib}")
    return [
        cxx, *FLAGS, f"-I{prefix / 'include'}", f"-I{_eigen(prefix)}", str(SOURCE), "-o", str(output),
        f"-L{lib}", "-lboost_serialization", f"-Wl,-rpath,{lib}",
    ]  # fmt: skip


def library_path() -> Path:
    """The library's file for this source, flags, compiler, headers, Pinocchio version and Boost serialization
    library: ``rnea-<hash>.so`` in :func:`cache_dir`."""
    import pinocchio

    command = _command(Path("out.so"))
    boost = sorted(p.resolve().name for p in (_prefix() / "lib").glob("libboost_serialization.so*"))
    h = hashlib.sha256()
    for part in (
        SOURCE.read_bytes(),
        " ".join(command).encode(),
        str(pinocchio.__version__).encode(),
        *map(str.encode, boost),
    ):
        h.update(part)
        h.update(b"\0")
    return cache_dir() / f"rnea-{h.hexdigest()[:16]}.so"


def build(*, force: bool = False, quiet: bool = False) -> Path:
    """Build the library if it is not there yet (or ``force``), and return its path. About a minute on this
    machine; a concurrent build of the same library is waited for (a lock file beside it), and the file appears
    whole (written beside it, then renamed). :class:`NativeUnavailableError` when it cannot be built."""
    path = library_path()
    if path.is_file() and not force:
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if path.is_file() and not force:  # (built by another process meanwhile)
            return path
        if not quiet:
            print(f"itech-arm: building Pinocchio's native RNEA into {path} (once, about a minute)", file=sys.stderr)
        fd, tmp = tempfile.mkstemp(suffix=".so", dir=path.parent)
        os.close(fd)
        t0 = time.monotonic()
        try:
            out = subprocess.run(_command(Path(tmp)), capture_output=True, text=True, timeout=1800)
            if out.returncode != 0:
                lines = [x.strip() for x in out.stderr.splitlines() if x.strip()] or [f"exit status {out.returncode}"]
                first = next((x for x in lines if "error" in x), lines[-1])  # (one line: the first error)
                raise NativeUnavailableError(f"the native RNEA did not compile: {first[:300]}")
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        if not quiet:
            print(f"itech-arm: built in {time.monotonic() - t0:.0f} s", file=sys.stderr)
    return path


_LIB: ctypes.CDLL | None = None
_FAILED: str | None = None


def library() -> ctypes.CDLL:
    """The native library of this process, built (:func:`build`) and loaded at the first call.
    :class:`NativeUnavailableError` when ``ITECH_ARM_NATIVE=0`` or it cannot be built or loaded."""
    global _LIB, _FAILED
    if os.environ.get("ITECH_ARM_NATIVE", "1") == "0":
        raise NativeUnavailableError("ITECH_ARM_NATIVE=0")
    if _LIB is not None:
        return _LIB
    if _FAILED is not None:
        raise NativeUnavailableError(_FAILED)
    try:
        lib = ctypes.CDLL(str(build()))
        lib.itech_rnea_abi.restype = ctypes.c_int64
        if lib.itech_rnea_abi() != ABI:
            raise NativeUnavailableError(f"the native library speaks ABI {lib.itech_rnea_abi()}, not {ABI}")
    except (NativeUnavailableError, OSError, AttributeError, subprocess.SubprocessError) as e:
        _FAILED = str(e)
        raise NativeUnavailableError(_FAILED) from e
    lib.itech_rnea_create.restype = ctypes.c_void_p
    lib.itech_rnea_create.argtypes = [ctypes.c_char_p, ctypes.c_int64]
    lib.itech_rnea_error.restype = ctypes.c_char_p
    lib.itech_rnea_free.argtypes = [ctypes.c_void_p]
    lib.itech_rnea_free.restype = None
    for name in ("itech_rnea_nq", "itech_rnea_nv"):
        getattr(lib, name).restype = ctypes.c_int64
        getattr(lib, name).argtypes = [ctypes.c_void_p]
    lib.itech_rnea.restype = None
    lib.itech_rnea.argtypes = [ctypes.c_void_p] * 5
    lib.itech_forward_kinematics.restype = None
    lib.itech_forward_kinematics.argtypes = [ctypes.c_void_p] * 4
    _LIB = lib
    return lib


class NativeRnea:
    """``pinocchio::rnea`` on a copy of ``model`` (made through Pinocchio's serialization) and data of its own,
    called through the C ABI: from a kernel with :func:`call_rnea` (``function``, ``handle``), from Python by
    calling the object (tests). :class:`NativeUnavailableError` when the library cannot be had."""

    def __init__(self, model: Any) -> None:
        lib = library()
        text = model.saveToString().encode()
        handle = lib.itech_rnea_create(text, len(text))
        if not handle:
            raise NativeUnavailableError(f"the native RNEA could not load the model: {lib.itech_rnea_error().decode()}")
        self._lib = lib
        self.handle: int = int(handle)
        """The model and data in the library (an address)."""
        self.function: int = int(ctypes.cast(lib.itech_rnea, ctypes.c_void_p).value or 0)
        """``itech_rnea(handle, q, v, a, tau)``'s address."""
        self.kinematics: int = int(ctypes.cast(lib.itech_forward_kinematics, ctypes.c_void_p).value or 0)
        """``itech_forward_kinematics(handle, q, v, out)``'s address (:meth:`forward_kinematics`)."""
        self.njoints = int(model.njoints)
        self.nq = int(lib.itech_rnea_nq(handle))
        self.nv = int(lib.itech_rnea_nv(handle))
        if (self.nq, self.nv) != (model.nq, model.nv):
            raise NativeUnavailableError(f"native model nq, nv {self.nq}, {self.nv}, not {model.nq}, {model.nv}")

    def __call__(self, q: FloatArray, v: FloatArray, a: FloatArray) -> FloatArray:
        """``tau = RNEA(q, v, a)`` (N m) for q (rad), v (rad/s), a (rad/s^2); a new array."""
        q, v, a = (np.ascontiguousarray(x, dtype=np.float64) for x in (q, v, a))
        if q.shape != (self.nq,) or v.shape != (self.nv,) or a.shape != (self.nv,):
            raise ValueError(f"expected q ({self.nq},), v and a ({self.nv},)")
        tau = np.empty(self.nv)
        self._lib.itech_rnea(self.handle, q.ctypes.data, v.ctypes.data, a.ctypes.data, tau.ctypes.data)
        return tau

    def outputs(self, data: Any) -> NDArray[np.int64]:
        """The table of addresses :meth:`forward_kinematics` (and a kernel's
        :func:`~itech_arm.dynamics.native.call_forward_kinematics`) copies its results to: the views of a Python
        ``pinocchio.Data`` of the same model (``liMi``, ``oMi`` rotation and translation, ``v``, ``a`` linear and
        angular, for each joint 1 .. njoints - 1). The addresses live as long as ``data`` does."""
        if len(data.oMi) != self.njoints:
            raise ValueError(f"expected the data of a model of {self.njoints} joints, got {len(data.oMi)}")
        views = []
        for k in range(1, self.njoints):
            views += [data.liMi[k].rotation, data.liMi[k].translation, data.oMi[k].rotation, data.oMi[k].translation]
            views += [data.v[k].linear, data.v[k].angular, data.a[k].linear, data.a[k].angular]
        for x in views:  # (Pinocchio's own memory, column-major: what the C side writes)
            if x.dtype != np.float64 or not x.flags.f_contiguous:
                raise TypeError("expected views of the data's Eigen arrays")
        return np.array([x.ctypes.data for x in views], dtype=np.int64)

    def forward_kinematics(self, q: FloatArray, v: FloatArray, out: NDArray[np.int64]) -> None:
        """``pinocchio::forwardKinematics(q, v, 0)`` (q rad, v rad/s) on this object's own data, its joints'
        placements, velocities and accelerations copied to the addresses ``out`` (:meth:`outputs` of a Python
        data: it then holds what ``pin.forwardKinematics`` would have left in those arrays)."""
        q, v = (np.ascontiguousarray(x, dtype=np.float64) for x in (q, v))
        if q.shape != (self.nq,) or v.shape != (self.nv,) or out.shape != (8 * (self.njoints - 1),):
            raise ValueError(f"expected q ({self.nq},), v ({self.nv},) and {8 * (self.njoints - 1)} addresses")
        out = np.ascontiguousarray(out, dtype=np.int64)
        self._lib.itech_forward_kinematics(self.handle, q.ctypes.data, v.ctypes.data, out.ctypes.data)

    def __del__(self) -> None:
        handle, self.handle = getattr(self, "handle", 0), 0
        if handle:
            with contextlib.suppress(Exception):  # (at exit ctypes may be gone already: the process frees it)
                self._lib.itech_rnea_free(handle)


_WARNED = False


def native_rnea(model: Any) -> NativeRnea | None:
    """A :class:`NativeRnea` for ``model``, or None (one warning per process, naming why) when the native library
    cannot be had: the caller keeps ``pin.rnea``."""
    global _WARNED
    try:
        return NativeRnea(model)
    except NativeUnavailableError as e:
        if not _WARNED and os.environ.get("ITECH_ARM_NATIVE", "1") != "0":
            _WARNED = True
            warnings.warn(f"itech-arm: Pinocchio's native RNEA unavailable, using pin.rnea ({e})", stacklevel=2)
        return None


from itech_arm.dynamics.native.call import call_forward_kinematics, call_rnea  # noqa: E402  (numba's side)

__all__ = [
    "NativeRnea", "NativeUnavailableError", "build", "cache_dir", "call_forward_kinematics", "call_rnea", "library",
    "native_rnea",
]  # fmt: skip
