"""Collision detection replayed offline: which ticks a :class:`~itech_arm.control.collision.CollisionMonitor`
(reaction ``none``) would alarm on with other thresholds, from one run's residuals, and the trade-off between
detection and false alarms over calibrations. The thresholds per tick are
:meth:`~itech_arm.control.collision.Thresholds.at`, vectorised, the same the monitor uses."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from itech_arm.arm import Arm
from itech_arm.control.collision import (
    Thresholds,
    accel_band,
    slow_mask,
)
from itech_arm.tasks.collision_sessions import RATE, Push

FloatArray = NDArray[np.float64]


@dataclass
class Trace:
    """A session's collision-free (or test) residuals, for evaluating other thresholds offline: the unexplained
    residual (N, 6) Nm and the reference rates the thresholds use. With the reaction ``none`` the residual does
    not depend on the thresholds, so an offline evaluation is exact."""

    unexplained: FloatArray
    qd_ref: FloatArray
    qdd_ref: FloatArray


def alarms(trace: Trace, th: Thresholds, rearm: float = 0.3) -> list[int]:
    """The ticks where :class:`CollisionMonitor` (reaction ``none``) would raise an alarm with ``th``: the first
    tick over a threshold, re-armed ``rearm`` s later once every joint is back under its threshold."""
    slow = slow_mask(trace.qd_ref, RATE, th.slow, th.window)
    band = th.at(trace.qdd_ref, slow)  # (N, 6): the monitor's thresholds at every tick
    over: NDArray[np.bool_] = np.asarray((np.abs(trace.unexplained) > band).any(axis=1), dtype=np.bool_)
    out: list[int] = []
    k, n, wait = 0, len(over), int(round(rearm * RATE))
    idx = np.nonzero(over)[0]
    j = 0
    while j < len(idx):
        k = int(idx[j])
        out.append(k)
        k2 = k + wait
        while k2 < n and over[k2]:
            k2 += 1
        j = int(np.searchsorted(idx, k2 + 1))
    return out


def tradeoff(
    model: Arm,
    calibration: Trace,
    quiet: Trace,
    pushed: Trace,
    pushes: Sequence[Push],
    *,
    margins: Sequence[float] = (1.25, 1.5, 2.0, 2.5, 3.0),
    slows: Sequence[tuple[float, float]] = ((0.002, 0.03), (0.005, 0.03), (0.01, 0.04), (0.02, 0.06)),
    inertia_uncertainty: float = 0.02,
) -> list[dict[str, Any]]:
    """Detection against false alarms for other calibrations of the same runs: per calibration margin and
    slow-band definition (speed rad/s, window s), thresholds from ``calibration``, false alarms over ``quiet``
    (collision-free) and the pushes of ``pushed`` detected within 20 ms (and at all)."""
    accel = accel_band(model, inertia_uncertainty)
    rows = []
    for speed, window in slows:
        slow = slow_mask(calibration.qd_ref, RATE, speed, window)
        for margin in margins:
            th = Thresholds.calibrate(
                calibration.unexplained,
                calibration.qdd_ref,
                slow,
                accel=accel,
                margin=margin,
                slow_speed=speed,
                window=window,
            )
            fa = len(alarms(quiet, th))
            hits = alarms(pushed, th)
            delays = []
            for p in pushes:
                k0 = int(math.ceil(p.t0 * RATE - 1e-9))  # the first tick of the push
                d = [k - k0 for k in hits if k0 <= k <= k0 + int(p.duration * RATE)]
                delays.append(d[0] if d else None)
            ok = [d for d in delays if d is not None]
            rows.append(
                {
                    "slow_speed": speed,
                    "window": window,
                    "margin": margin,
                    "false_alarms": fa,
                    "quiet_minutes": len(quiet.unexplained) / RATE / 60.0,
                    "detected": len(ok),
                    "within_20ms": sum(1 for d in ok if d <= 20),
                    "pushes": len(pushes),
                    "slow_fraction": float(slow_mask(quiet.qd_ref, RATE, speed, window).mean()),
                }
            )
    return rows
