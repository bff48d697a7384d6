"""Module-level case functions for tests/test_cases.py (a worker process imports a case's function by name)."""

from __future__ import annotations

import os
import time
from pathlib import Path


def nap(seconds: float, started: str) -> int:
    """A case that writes its worker's pid to ``started``, then sleeps ``seconds``."""
    Path(started).write_text(str(os.getpid()), encoding="utf-8")
    time.sleep(seconds)
    return os.getpid()


def die(after: str) -> None:
    """A case whose worker process ends in the middle of it (as a crash in compiled code would end it), once the
    file ``after`` exists (another case has started)."""
    deadline = time.monotonic() + 60
    while not Path(after).exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    os._exit(9)


def recording_state(key: str) -> tuple[str, bool, int]:
    """A case that reports whether a run directory it finished would get its Rerun recording, in its worker."""
    from itech_arm.run import recording

    return key, recording.enabled(), os.getpid()
