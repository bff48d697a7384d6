"""Runs that several tests read, made once per test session across xdist workers (see :func:`shared_run`)."""

from __future__ import annotations

import fcntl
import os
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest


def shared_run(tmp_path_factory: pytest.TempPathFactory, name: str, make: Callable[[Path], Any]) -> Any:
    """``make(folder)``, run once per test session however many modules (and xdist workers) ask for it: the first
    to ask runs it into ``folder`` under the session's temporary root and keeps its result there (pickled); the
    others wait for it and read that (each its own copy). For expensive runs that tests only read (the result and
    the folder): a module-scoped fixture is otherwise made again on each xdist worker that runs one of its
    module's tests, and a run several modules make identically (the taught "IT") again in each."""
    root = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        root = root.parent  # the root the session's workers share
    result = root / f"shared_{name}.pickle"
    with (root / f"shared_{name}.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if result.is_file():
            return pickle.loads(result.read_bytes())
        folder = root / f"shared_{name}"
        folder.mkdir(exist_ok=True)
        made = make(folder)
        part = result.with_suffix(".part")
        part.write_bytes(pickle.dumps(made))
        part.replace(result)
        return made
