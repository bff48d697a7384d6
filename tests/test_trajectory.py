"""Trajectory planning: boundary conditions, continuity, synchronisation, limits never exceeded."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from itech_arm import Arm, UnreachableError
from itech_arm.trajectory import cubic, min_duration, plan
from itech_arm.trajectory.cartesian import arc, line

six = arrays(np.float64, 6, elements=st.floats(-2.0, 2.0, allow_nan=False))
profiles = st.sampled_from(["cubic", "trapezoid", "quintic"])


def test_eq26_closed_form() -> None:
    th0, thf, tf = 0.2, 1.4, 2.0
    t = np.linspace(0, tf, 11)
    q, qd, qdd = cubic(th0, thf, tf, t)
    np.testing.assert_allclose(q, th0 + 3 * (thf - th0) * t**2 / tf**2 - 2 * (thf - th0) * t**3 / tf**3)
    assert qd.max() == pytest.approx(1.5 * (thf - th0) / tf)
    assert np.abs(qdd).max() == pytest.approx(6 * (thf - th0) / tf**2)


@given(six, six, profiles)
def test_plan_boundaries_sync_and_limits(q0: np.ndarray, qf: np.ndarray, profile: str) -> None:
    arm = Arm.default()
    vmax, amax = arm.description.velocity_limits, arm.description.acceleration_limits
    path = plan([q0, qf], profile=profile, vmax=vmax, amax=amax)  # type: ignore[arg-type]
    tr = path.sample(2000.0)
    np.testing.assert_allclose(tr.q[0], q0, atol=1e-12)
    np.testing.assert_allclose(tr.q[-1], qf, atol=1e-9)
    np.testing.assert_allclose(tr.qd[[0, -1]], 0.0, atol=1e-9)
    assert (np.abs(tr.qd) <= vmax * (1 + 1e-6) + 1e-12).all()
    assert (np.abs(tr.qdd) <= amax * (1 + 1e-6) + 1e-12).all()
    # continuity: position steps bounded by vmax dt, velocity steps by amax dt
    dt = np.diff(tr.t)[:, None]
    assert (np.abs(np.diff(tr.q, axis=0)) <= vmax * dt * (1 + 1e-6) + 1e-12).all()
    assert (np.abs(np.diff(tr.qd, axis=0)) <= amax * dt * (1 + 1e-6) + 1e-9).all()
    # synchronised: the slowest joint sets the time, every joint arrives at the end together
    assert path.duration == pytest.approx(min_duration(qf - q0, vmax, amax, profile))  # type: ignore[arg-type]
    moving = np.abs(qf - q0) > 1e-6
    if moving.any() and path.duration > 0.01:
        half = tr.q[len(tr) // 2]
        frac = (half - q0)[moving] / (qf - q0)[moving]
        assert (frac > 0.05).all() and (frac < 0.95).all()


@given(st.lists(six, min_size=3, max_size=5), profiles)
def test_multi_waypoint(ws: list[np.ndarray], profile: str) -> None:
    arm = Arm.default()
    path = plan(ws, profile=profile, vmax=arm.description.velocity_limits, amax=arm.description.acceleration_limits)  # type: ignore[arg-type]
    assert len(path.segments) == len(ws) - 1
    for k, w in enumerate(ws):
        t = path.starts[k] if k < len(path.segments) else path.duration
        q, qd, _ = path.evaluate(np.array([t]))
        np.testing.assert_allclose(q[0], w, atol=1e-9)
        np.testing.assert_allclose(qd[0], 0.0, atol=1e-9)


def test_plan_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="at least 2"):
        plan([[0.0] * 6], vmax=1.0, amax=1.0)
    with pytest.raises(ValueError, match="unknown profile"):
        plan([[0.0] * 6, [1.0] * 6], vmax=1.0, amax=1.0, profile="sine")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="below"):
        plan([[0.0] * 6, [1.0] * 6], vmax=1.0, amax=1.0, duration=0.1)
    with pytest.raises(ValueError, match="NaN"):
        plan([[0.0] * 6, [np.nan] * 6], vmax=1.0, amax=1.0)


def test_cartesian_line_on_one_branch(arm: Arm) -> None:
    T0 = arm.fk(arm.home)
    T1 = T0.copy()
    T1[:3, 3] += [0.05, 0.0, 0.06]
    tr = line(arm, T0, T1, rate=500.0)
    P = arm.fk_batch(tr.q)[:, :3, 3]
    d = T1[:3, 3] - T0[:3, 3]
    s = (P - T0[:3, 3]) @ d / (d @ d)
    np.testing.assert_allclose(P, T0[:3, 3] + np.outer(s, d), atol=1e-9)  # on the straight line
    assert (np.diff(s) >= -1e-12).all()
    np.testing.assert_allclose(arm.fk(tr.q[-1]), T1, atol=1e-9)
    # joint rates consistent with the positions
    qd_fd = np.gradient(tr.q, tr.t, axis=0)
    assert np.abs(qd_fd - tr.qd)[2:-2].max() < 1e-3


def test_cartesian_arc_and_unreachable(arm: Arm) -> None:
    T0 = arm.fk(arm.home)
    c = T0[:3, 3] + [0.04, 0.0, 0.0]
    tr = arc(arm, T0, c, [0, 1, 0], np.pi, rate=300.0)
    P = arm.fk_batch(tr.q)[:, :3, 3]
    np.testing.assert_allclose(np.linalg.norm(P - c, axis=1), 0.04, atol=1e-9)
    np.testing.assert_allclose(P[-1], c + [0.04, 0.0, 0.0], atol=1e-9)
    T1 = T0.copy()
    T1[:3, 3] += [0.0, 0.5, 0.0]  # half a metre further forward: out of reach
    with pytest.raises(UnreachableError, match="t ="):
        line(arm, T0, T1, rate=200.0)
