"""Run directories: the files a scenario writes (JSON, CSV, PNG), each written atomically through
:mod:`itech_arm.files` (temporary name, fsync, rename)."""

from __future__ import annotations

import datetime as _dt
import io
import json
import platform
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from itech_arm.files import atomic_open, write_text

if TYPE_CHECKING:  # the annotations' types only: --json starts without numpy.typing
    from numpy.typing import NDArray


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as indented JSON, atomically. NaN and infinities are written as null. A run directory's
    ``metrics.json`` (or the demo's ``summary.json``) finishes it: its Rerun recording is written beside it
    (:func:`itech_arm.run.recording.finished`)."""
    p = write_text(path, json.dumps(_jsonable(obj), indent=2, allow_nan=False) + "\n")
    if p.name in ("metrics.json", "summary.json"):
        from itech_arm.run import recording

        recording.finished(p.parent, obj)
    return p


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
