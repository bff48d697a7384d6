"""The demonstration file: a documented, versioned recording of a teaching session.

Format (``demo.npz``, a NumPy zip archive, version 1 or 2):

* ``meta``: a JSON string with ``format = "itech-arm-demonstration"``, ``version``, ``kind`` (``stage1``,
  ``stage2`` or, from version 2, ``one_stage``), ``rate`` (Hz) and ``parameters`` (everything the run was made
  with: arm file, plate, contact, demonstration, gains, timing, seed);
* arrays of one row per control tick: ``t (N,)`` s; ``q, qd (N, 6)`` rad, rad/s (encoders); ``wrench (N, 6)``
  N, Nm (the wrist sensor, sensor frame); ``f_contact (N,)`` N (the true normal contact force, simulator only,
  NaN on hardware); ``plate_y (N,)`` m (the plate's displacement); and, when present, ``f_learned (N,)`` N
  (stage 2's recorded contact force, the learned reference), ``hand (N, 6)`` (the virtual operator's wrench,
  frame 0), ``plan_p (N, 3)``, ``plan_w (N,)``, ``plan_force (N,)``, ``stroke (N,)``.

Version 2 adds the kind ``one_stage`` (:mod:`itech_arm.tasks.one_stage_teaching`): motion and contact force recorded in
one demonstration, the operator's force estimated by the momentum observer. Its recording carries the taught
``q``, ``qd`` and the learned ``f_learned`` like a stage-2 one, plus ``residual (N, 6)`` Nm (the observer's
estimate of the external joint torque) and ``tau_measured (N, 6)`` Nm (the drivers' current readings). A file
is written as version 2 only when it is of kind ``one_stage``; stage-1 and stage-2 files stay version 1, so
older readers keep reading them and refuse a one-stage file with a clear version message.

Writing is crash-safe: the final file is written to a temporary name, fsynced and renamed. During a long
session a journal (``demo.npz.journal``) receives a CRC-checked chunk at least once a second (appended and
fsynced), so a crash or Ctrl-C loses at most the last second; :func:`load` recovers a session from its journal
when the final file is missing. Loading checks the format, the version and the contents and rejects a bad file
with one :class:`DemoFileError` line.
"""

from __future__ import annotations

import io
import json
import os
import struct
import time
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.files import atomic_open, fsync_dir

FloatArray = NDArray[np.float64]
FORMAT = "itech-arm-demonstration"
VERSION = 2  # the newest version this code reads and writes
READABLE = (1, 2)
KINDS = {"stage1": 1, "stage2": 1, "one_stage": 2}  # kind -> the version that introduced it
REQUIRED = ("t", "q", "qd", "wrench", "f_contact", "plate_y")
SHAPES = {"q": 6, "qd": 6, "wrench": 6, "hand": 6, "plan_p": 3, "residual": 6, "tau_measured": 6}
_MAGIC = b"ITJ1"


class DemoFileError(ValueError):
    """A demonstration file is unreadable, of another format or version, or inconsistent (one line)."""


@dataclass
class Recording:
    """A teaching session's recording (see the module docstring for the fields)."""

    kind: str
    rate: float
    arrays: dict[str, NDArray[Any]]
    parameters: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> NDArray[Any]:
        return self.arrays[name]

    def __contains__(self, name: str) -> bool:
        return name in self.arrays

    @property
    def n(self) -> int:
        """Number of ticks."""
        return int(self.arrays["t"].shape[0])

    @property
    def duration(self) -> float:
        """Recorded time (s)."""
        t = self.arrays["t"]
        return float(t[-1] - t[0]) if len(t) else 0.0

    def meta(self) -> dict[str, Any]:
        """The JSON header."""
        return {
            "format": FORMAT,
            "version": KINDS.get(self.kind, VERSION),
            "kind": self.kind,
            "rate": self.rate,
            "parameters": self.parameters,
        }


def evenly_sampled(rec: Recording) -> Recording:
    """``rec`` on ticks evenly spaced at its ``rate`` from its first one: itself when they are already (the
    simulator's), otherwise every array resampled (linearly; integer arrays such as ``stroke`` take the sample
    at or before each tick). On hardware the ticks come when the bus and the controller allow (the hil stack's
    first tick of stage 1 came 0.83 s after the clock started, while the robot held the arm), and stage 2 and
    the application index a recording by its rate (:class:`~itech_arm.control.reference.TaskReference`):
    taken as they were, such ticks replay the motion as slowly as its first interval was long.

    >>> r = Recording("stage1", 10.0, {"t": np.array([0.0, 0.3, 0.4]), "x": np.array([0.0, 3.0, 4.0])})
    >>> evenly_sampled(r)["t"].round(3).tolist(), evenly_sampled(r)["x"].round(3).tolist()
    ([0.0, 0.1, 0.2, 0.3, 0.4], [0.0, 1.0, 2.0, 3.0, 4.0])
    """
    t = np.asarray(rec.arrays["t"], dtype=np.float64)
    dt = 1.0 / rec.rate
    if len(t) < 2 or np.abs(np.diff(t) - dt).max() <= 1e-6:
        return rec
    n = int(np.floor((t[-1] - t[0]) / dt + 1e-6)) + 1
    tu = t[0] + np.arange(n) * dt
    before = np.clip(np.searchsorted(t, tu + 1e-9, side="right") - 1, 0, len(t) - 1)
    arrays: dict[str, NDArray[Any]] = {}
    for name, a in rec.arrays.items():
        if name == "t":
            arrays[name] = tu
        elif a.ndim == 0 or a.shape[0] != len(t):
            arrays[name] = a
        elif not np.issubdtype(a.dtype, np.floating):
            arrays[name] = a[before].copy()
        else:
            flat = a.reshape(len(t), -1)
            out = np.column_stack([np.interp(tu, t, flat[:, j]) for j in range(flat.shape[1])])
            arrays[name] = out.reshape((n, *a.shape[1:])).astype(a.dtype)
    return Recording(rec.kind, rec.rate, arrays, rec.parameters)


def save(path: str | Path, rec: Recording) -> Path:
    """Write ``rec`` to ``path`` (``.npz``) atomically; checks it first."""
    validate(rec, str(path))
    buf = io.BytesIO()
    arrays: dict[str, Any] = {"meta": np.array(json.dumps(rec.meta())), **rec.arrays}
    np.savez_compressed(buf, **arrays)
    with atomic_open(path, "wb") as f:
        f.write(buf.getvalue())
    j = journal_path(path)
    if j.exists():
        j.unlink()
        fsync_dir(j.parent)
    return Path(path)


def journal_path(path: str | Path) -> Path:
    """Where the journal of ``path`` lives."""
    p = Path(path)
    return p.with_name(p.name + ".journal")


def load(path: str | Path) -> Recording:
    """Read and check a demonstration file (or recover an interrupted session from its journal).

    Raises :class:`DemoFileError` with one line naming the file and the problem.
    """
    p = Path(path)
    if p.is_dir():  # a run directory: the teach run's demo.npz or the learn run's learned.npz
        found = [p / f for f in ("learned.npz", "demo.npz") if (p / f).exists() or journal_path(p / f).exists()]
        p = found[0] if found else p / "demo.npz"
    if not p.exists():
        j = journal_path(p)
        if j.exists():
            return recover(j)
        raise DemoFileError(f"{p}: no such demonstration file")
    try:
        with np.load(p, allow_pickle=False) as z:
            if "meta" not in z:
                raise DemoFileError(f"{p}: not an itech-arm demonstration (no meta header)")
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in z.files if k != "meta"}
    except DemoFileError:
        raise
    except (OSError, ValueError, EOFError, zlib.error, KeyError, zipfile.BadZipFile) as exc:
        raise DemoFileError(f"{p}: unreadable or truncated ({type(exc).__name__}: {exc})") from None
    if meta.get("format") != FORMAT:
        raise DemoFileError(f"{p}: format {meta.get('format')!r} is not {FORMAT!r}")
    if meta.get("version") not in READABLE:
        raise DemoFileError(
            f"{p}: version {meta.get('version')!r}; this itech-arm reads versions {', '.join(map(str, READABLE))}"
        )
    rec = Recording(str(meta.get("kind", "")), float(meta.get("rate", 0.0)), arrays, dict(meta.get("parameters", {})))
    if KINDS.get(rec.kind, 0) > int(meta["version"]):
        raise DemoFileError(f"{p}: kind {rec.kind!r} needs version {KINDS[rec.kind]}, the file says {meta['version']}")
    validate(rec, str(p))
    return rec


def validate(rec: Recording, source: str) -> None:
    """Check a recording's contents; raise :class:`DemoFileError` naming the first problem."""
    if rec.kind not in KINDS:
        raise DemoFileError(f"{source}: kind {rec.kind!r} is not one of {', '.join(KINDS)}")
    if not rec.rate > 0:
        raise DemoFileError(f"{source}: rate must be positive, got {rec.rate}")
    for name in REQUIRED:
        if name not in rec.arrays:
            raise DemoFileError(f"{source}: missing array {name!r}")
    n = rec.arrays["t"].shape[0]
    if n < 2:
        raise DemoFileError(f"{source}: fewer than 2 samples")
    for name, a in rec.arrays.items():
        if a.shape[0] != n:
            raise DemoFileError(f"{source}: {name} has {a.shape[0]} rows, t has {n}")
        want = SHAPES.get(name)
        if want is not None and (a.ndim != 2 or a.shape[1] != want):
            raise DemoFileError(f"{source}: {name} must have {want} columns, has shape {a.shape}")
        if name in ("t", "q", "qd", "wrench") and not np.isfinite(a).all():
            raise DemoFileError(f"{source}: {name} contains NaN or infinite values")
    t = rec.arrays["t"]
    if not (np.diff(t) > 0).all():
        raise DemoFileError(f"{source}: time stamps are not strictly increasing")
    if "f_learned" in rec.arrays and rec.kind == "stage1":
        raise DemoFileError(f"{source}: a stage-1 recording cannot carry f_learned")
    if rec.kind == "one_stage" and "f_learned" not in rec.arrays:
        raise DemoFileError(f"{source}: a one-stage recording needs f_learned")


class Journal:
    """Append-only, CRC-checked chunks of a session in progress; flushed and fsynced at most every
    ``interval`` seconds (and on :meth:`close`)."""

    def __init__(self, path: str | Path, meta: dict[str, Any], interval: float = 1.0) -> None:
        self.path = journal_path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.interval = interval
        self._f = self.path.open("wb")
        self._write_block(json.dumps(meta).encode())
        self._pending: dict[str, list[NDArray[Any]]] = {}
        self._last = time.monotonic()
        self.rows = 0  # samples handed to the journal so far (all of them are on disk after close)

    def _write_block(self, payload: bytes) -> None:
        self._f.write(_MAGIC + struct.pack("<II", len(payload), zlib.crc32(payload)) + payload)

    def append(self, **rows: NDArray[Any]) -> None:
        """Queue rows (arrays of equal first dimension); flush if ``interval`` has passed."""
        for k, v in rows.items():
            self._pending.setdefault(k, []).append(np.asarray(v))
        if "t" in rows:
            self.rows += len(rows["t"])
        if time.monotonic() - self._last >= self.interval:
            self.flush()

    def flush(self) -> None:
        """Write queued rows as one chunk and fsync."""
        if self._pending:
            buf = io.BytesIO()
            chunk: dict[str, Any] = {k: np.concatenate(v) for k, v in self._pending.items()}
            np.savez(buf, **chunk)
            self._write_block(buf.getvalue())
            self._pending = {}
        self._f.flush()
        os.fsync(self._f.fileno())
        self._last = time.monotonic()

    def close(self) -> None:
        """Flush and close (the journal stays until the final file replaces it)."""
        if not self._f.closed:
            self.flush()
            self._f.close()


def recover(journal: str | Path) -> Recording:
    """Rebuild a recording from a journal, keeping every chunk whose CRC checks (a torn last chunk is dropped)."""
    j = Path(journal)
    data = j.read_bytes()
    blocks: list[bytes] = []
    i = 0
    while i + 12 <= len(data) and data[i : i + 4] == _MAGIC:
        length, crc = struct.unpack("<II", data[i + 4 : i + 12])
        payload = data[i + 12 : i + 12 + length]
        if len(payload) < length or zlib.crc32(payload) != crc:
            break
        blocks.append(payload)
        i += 12 + length
    if not blocks:
        raise DemoFileError(f"{j}: no valid journal header")
    meta = json.loads(blocks[0])
    parts: dict[str, list[NDArray[Any]]] = {}
    for b in blocks[1:]:
        with np.load(io.BytesIO(b), allow_pickle=False) as z:
            for k in z.files:
                parts.setdefault(k, []).append(z[k])
    arrays = {k: np.concatenate(v) for k, v in parts.items()}
    if not arrays:
        raise DemoFileError(f"{j}: the session was interrupted before its first second was flushed")
    n = min(a.shape[0] for a in arrays.values())
    arrays = {k: v[:n] for k, v in arrays.items()}
    planned = meta.get("planned_samples")
    recovery = {"samples": n, "planned_samples": planned, "torn_bytes": len(data) - i, "journal": str(j)}
    rec = Recording(
        str(meta.get("kind", "stage1")),
        float(meta.get("rate", 0.0)),
        arrays,
        {**meta.get("parameters", {}), "recovered_from_journal": True, "recovery": recovery},
    )
    validate(rec, str(j))
    return rec


def recovery_note(rec: Recording) -> str | None:
    """One line on a recording rebuilt from its journal: how much it keeps and how much of the planned
    session was lost (None for a recording read from its final file).

    >>> rec = Recording("stage1", 1000.0, {"t": np.arange(2000) / 1000.0}, {"recovered_from_journal": True,
    ...     "recovery": {"samples": 2000, "planned_samples": 5300, "journal": "demo.npz.journal"}})
    >>> recovery_note(rec)
    'recovered from the journal demo.npz.journal: 2.0 s kept of the 5.3 s planned (3.3 s lost)'
    """
    if not rec.parameters.get("recovered_from_journal"):
        return None
    info = rec.parameters.get("recovery", {})
    kept = rec.n / rec.rate
    where = f" {info['journal']}" if info.get("journal") else ""
    planned = info.get("planned_samples")
    if planned:
        lost = max(0.0, planned / rec.rate - kept)
        total = planned / rec.rate
        return f"recovered from the journal{where}: {kept:.1f} s kept of the {total:.1f} s planned ({lost:.1f} s lost)"
    return f"recovered from the journal{where}: {kept:.1f} s kept (the session's planned length is not recorded)"


def stroke_count(rec: Recording | dict[str, NDArray[Any]], threshold: float = 0.5) -> int:
    """The strokes of a demonstration, counted one way for teaching and application alike: the planned strokes
    (distinct ``stroke`` ids >= 0) where the recording carries them, else the runs of samples where the force
    (``f_learned``, or else the true ``f_contact``) exceeds ``threshold`` N.

    >>> stroke_count({"stroke": np.array([-1, 0, 0, -1, 1, 1, -1])})
    2
    >>> stroke_count({"f_contact": np.array([0.0, 1.0, 1.0, 0.0, 2.0, 0.0])})
    2
    """
    arrays = rec.arrays if isinstance(rec, Recording) else rec
    if "stroke" in arrays:
        ids = np.asarray(arrays["stroke"])
        return int(len(np.unique(ids[ids >= 0])))
    f = arrays["f_learned"] if "f_learned" in arrays else arrays["f_contact"]
    on = np.concatenate([[False], np.nan_to_num(np.asarray(f, dtype=np.float64)) > threshold, [False]])
    return int(np.count_nonzero(on[1:] & ~on[:-1]))


def journal_hook(journal: Journal | None, log: Any, every: int = 1000) -> Callable[[int, Any, Any], None]:
    """An ``after`` hook for :func:`itech_arm.run.loop.run` that hands the journal the last ``every`` ticks
    of ``log`` (a :class:`~itech_arm.run.loop.Log`) each time that many have been logged; the journal then
    flushes at its own interval (one second)."""

    def after(k: int, _state: Any, _command: Any) -> None:
        if journal is not None and (k + 1) % every == 0:
            s = slice(k + 1 - every, k + 1)
            journal.append(
                t=log.t[s],
                q=log.q[s],
                qd=log.qd[s],
                wrench=log.wrench[s],
                f_contact=log.contact_force[s],
                plate_y=log.plate_y[s],
            )

    return after
