"""Crash-safe files: write to a temporary name next to the target, fsync, rename. A crash or Ctrl-C leaves
either the old file or the complete new one, never half of one. Used by every layer that writes files."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary name next to ``path`` for a writer that takes a path (Rerun's, numpy's); when the block ends
    without an error the file is fsynced, given the permissions ``open()`` would give it and renamed over
    ``path``; on an error (Ctrl-C included) it is removed.

    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_path(d / "b.bin") as tmp:
    ...     _ = tmp.write_bytes(b"42")
    >>> (d / "b.bin").read_bytes(), sorted(p.name for p in d.iterdir())
    (b'42', ['b.bin'])
    """
    import tempfile  # here, not at the top: a command that prints its result starts without it (and shutil)

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with tmp.open("rb+") as f:
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600
        os.replace(tmp, p)
        fsync_dir(p.parent)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w") -> Iterator[IO[Any]]:
    """Open a temporary file next to ``path``; on success fsync it and rename it over ``path``
    (:func:`atomic_path`).

    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_open(d / "a.txt") as f:
    ...     _ = f.write("hello")
    >>> (d / "a.txt").read_text(), sorted(p.name for p in d.iterdir())
    ('hello', ['a.txt'])
    """
    with atomic_path(path) as tmp:
        f: IO[Any]
        with open(tmp, mode) if "b" in mode else open(tmp, mode, encoding="utf-8", newline="") as f:
            yield f


def fsync_dir(d: Path) -> None:
    """Flush a directory entry (after a rename) where the platform allows it."""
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
