"""``timeseries.csv``: one row per control tick, the same columns in every run directory.

Columns (SI units; positions in the task frame, which is frame 0 for the shipped plate):

* ``t`` (s); ``q1..q6`` (rad), ``qd1..qd6`` (rad/s) from the encoders;
* ``tau1..tau6``: the command sent that tick (Nm in torque mode; rad or rad/s in the drivers' other modes);
* ``q_ref1..q_ref6`` (rad): the joint reference, where the controller has one;
* ``x y z`` (m): the tool point from the encoders through forward kinematics; ``x_ref y_ref z_ref``: its
  reference, where there is one;
* ``fx fy fz tx ty tz`` (N, Nm): the wrist sensor's reading, in the sensor frame;
* ``f_contact`` (N): the true normal contact force between pen and plate (simulator only);
* ``plate_y`` (m): the plate's prescribed displacement along its normal (simulator only);
* then any run-specific columns (documented by the run's metrics.json under ``columns``).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.run.loop import Log
from itech_arm.run.rundir import write_csv

FloatArray = NDArray[np.float64]

J = range(1, 7)
BASE_COLUMNS = ["t", *[f"q{i}" for i in J], *[f"qd{i}" for i in J], *[f"tau{i}" for i in J]]


def timeseries(
    arm: Arm,
    log: Log,
    *,
    q_ref: FloatArray | None = None,
    x_ref: FloatArray | None = None,
    extra: dict[str, FloatArray] | None = None,
) -> tuple[list[str], FloatArray]:
    """The standard columns for a run's log, plus optional references and extra columns."""
    n = log.n
    cols: list[str] = list(BASE_COLUMNS)
    parts: list[FloatArray] = [log.t[:n, None], log.q[:n], log.qd[:n], log.command[:n]]
    if q_ref is not None:
        cols += [f"q_ref{i}" for i in J]
        parts.append(q_ref[:n])
    cols += ["x", "y", "z"]
    parts.append(arm.fk_batch(log.q[:n])[:, :3, 3])
    if x_ref is not None:
        cols += ["x_ref", "y_ref", "z_ref"]
        parts.append(x_ref[:n])
    cols += ["fx", "fy", "fz", "tx", "ty", "tz", "f_contact", "plate_y"]
    parts += [log.wrench[:n], log.contact_force[:n, None], log.plate_y[:n, None]]
    if n and log.exchange_s[:n].any():  # a real bus (hardware, hil): each tick's exchange with the drives
        cols.append("exchange_s")
        parts.append(log.exchange_s[:n, None])
    for name, values in (extra or {}).items():
        cols.append(name)
        parts.append(np.asarray(values, dtype=np.float64)[:n, None])
    return cols, np.hstack(parts)


def write_timeseries(path: str | Path, columns: list[str], data: FloatArray) -> Path:
    """Write the table atomically (see :func:`itech_arm.run.rundir.write_csv`)."""
    return write_csv(path, columns, data)


STOPPED_FILE = "stopped.json"  # beside timeseries.csv in a run directory whose loop stopped before its end


@contextmanager
def kept_on_stop(out: Path | None, arm: Arm, log: Log, command: str, **params: Any) -> Iterator[None]:
    """Around a task's control loop: when the loop ends by an exception (an emergency stop, a drive's fault, a
    bus failure, Ctrl-C), the ticks ``log`` recorded until then are written to the run directory ``out``
    (``timeseries.csv``, the standard columns, and ``stopped.json``: why, how many ticks, until when, what ran)
    before the exception goes on, with the files' paths in its ``kept`` attribute. Nothing is written when
    ``out`` is None or no tick was recorded; a failure to write never hides the stop. Put the robot's own
    context (which holds the arm) inside this one, so that the arm is held before anything is written.

    >>> import tempfile
    >>> from itech_arm.run.loop import Log
    >>> log = Log.allocate(10)
    >>> log.n = 3
    >>> d = Path(tempfile.mkdtemp())
    >>> try:
    ...     with kept_on_stop(d, Arm.default(), log, "apply"):
    ...         raise OSError("emergency stop: joint 6 (wrist) runs at 3.8 rad/s")
    ... except OSError as exc:
    ...     sorted(Path(f).name for f in exc.kept)  # type: ignore[attr-defined]
    ['stopped.json', 'timeseries.csv']
    >>> import json; json.loads((d / "stopped.json").read_text())["ticks"]
    3
    >>> import shutil; shutil.rmtree(d)
    """
    try:
        yield
    except BaseException as exc:
        if out is not None and log.n > 0:
            try:
                files = write_stopped(Path(out), arm, log, exc, command, **params)
            except Exception:  # (the stop is what the caller must see)
                pass
            else:
                exc.kept = files  # type: ignore[attr-defined]
        raise


def write_stopped(out: Path, arm: Arm, log: Log, exc: BaseException, command: str, **params: Any) -> list[str]:
    """``timeseries.csv`` of the ticks ``log`` holds and ``stopped.json`` (the stop's kind and message, the ticks,
    the last tick's time, :func:`~itech_arm.run.rundir.run_info`) in ``out``, each written atomically; returns
    their paths. (Not ``metrics.json``: the run did not finish, and nothing should take it for one that did.)"""
    from itech_arm.run.rundir import run_info, write_json

    cols, data = timeseries(arm, log)
    csv = write_timeseries(out / "timeseries.csv", cols, data)
    n = log.n
    stopped = {
        "stopped": f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__,
        "ticks": int(n),
        "t_last_s": float(log.t[n - 1]),
        "run": run_info(command, **params),
    }
    return [str(write_json(out / STOPPED_FILE, stopped)), str(csv)]
