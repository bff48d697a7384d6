"""Run directories and crash-safe files: every file is written to a temporary name, fsynced and renamed, so a
crash or Ctrl-C leaves either the old file or the complete new one, never half of one.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import io
import json
import os
import platform
import sys
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file next to ``path``; on success fsync it and rename it over ``path``."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        f: IO[Any]
        with os.fdopen(fd, mode) if "b" in mode else os.fdopen(fd, mode, encoding="utf-8", newline="") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
        _fsync_dir(p.parent)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _fsync_dir(d: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(d, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    with atomic_open(path, "w") as f:
        f.write(text)
    return Path(path)


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as indented JSON, atomically. NaN and infinities are written as null."""
    return write_text(path, json.dumps(_jsonable(obj), indent=2, allow_nan=False) + "\n")


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def to_jsonable(obj: Any) -> Any:
    """Plain Python values for ``json.dumps`` (numpy arrays and scalars converted, non-finite floats to None)."""
    return _jsonable(obj)


def write_csv(path: str | Path, columns: Sequence[str], data: NDArray[np.float64], fmt: str = "%.9g") -> Path:
    """Write a table (one column per name) as CSV with a header line, atomically."""
    arr = np.asarray(data, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != len(columns):
        raise ValueError(f"data shape {arr.shape} does not match {len(columns)} columns")
    buf = io.StringIO()
    np.savetxt(buf, arr, delimiter=",", header=",".join(columns), comments="", fmt=fmt)
    return write_text(path, buf.getvalue())


def read_csv(path: str | Path) -> tuple[list[str], NDArray[np.float64]]:
    """Read a CSV written by :func:`write_csv`: ``(columns, data)``."""
    p = Path(path)
    with p.open(encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    data = np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)
    return header, data


def save_figure(fig: Any, path: str | Path, dpi: int = 120) -> Path:
    """Save a matplotlib figure as PNG atomically and close it."""
    import matplotlib.pyplot as plt

    with atomic_open(path, "wb") as f:
        fig.savefig(f, format="png", dpi=dpi)
    plt.close(fig)
    return Path(path)


def run_info(command: str, **params: Any) -> dict[str, Any]:
    """What produced a run: the command, its parameters, versions and time (UTC)."""
    from itech_arm import __version__

    return {
        "command": command,
        "parameters": _jsonable(params),
        "itech_arm": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "argv": sys.argv,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    }


def prepare_out(out: str | Path) -> Path:
    """Create the run directory ``out`` (and parents); refuses a path that is an existing file."""
    p = Path(out)
    if p.exists() and not p.is_dir():
        raise ValueError(f"--out {p}: exists and is not a directory")
    p.mkdir(parents=True, exist_ok=True)
    return p
