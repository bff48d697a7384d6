"""Closed-form kinematics against independent computations: the paper's test vectors, the DH chain in numpy,
finite differences and Pinocchio's numerical IK."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import assume, example, given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from itech_arm import Arm, UnreachableError
from itech_arm.kinematics import euler
from itech_arm.kinematics.forward import fk as fk_numpy
from itech_arm.kinematics.inverse import branch_of, wtopi
from itech_arm.kinematics.jacobian import det_jacobian
from itech_arm.kinematics.jacobian import jacobian as jacobian_numpy

PI = math.pi
angles = arrays(np.float64, 6, elements=st.floats(-PI, PI, allow_nan=False))


def wrapped_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs((a - b + PI) % (2 * PI) - PI)


def well_conditioned(q: np.ndarray, margin: float = 1e-3) -> bool:
    return abs(math.sin(q[1])) > margin and abs(math.sin(q[3])) > margin and abs(math.cos(q[4])) > margin


@pytest.mark.parametrize(
    ("q", "p", "R"),
    [
        ((0, 0, 0, 0, 0, 0), ("0", "0", "LA+LF+LE"), [[1, 0, 0], [0, 0, 1], [0, -1, 0]]),
        ((0, PI / 2, 0, 0, 0, 0), ("LA+LF+LE", "0", "0"), [[0, -1, 0], [0, 0, 1], [-1, 0, 0]]),
        ((0, PI / 2, 0, PI / 2, 0, 0), ("LA", "0", "-(LF+LE)"), [[-1, 0, 0], [0, 0, 1], [0, 1, 0]]),
        ((PI / 2, PI / 2, 0, PI / 2, 0, 0), ("0", "LA", "-(LF+LE)"), [[0, 0, -1], [-1, 0, 0], [0, 1, 0]]),
        ((0, PI / 2, 0, PI / 2, 0, PI / 2), ("LA-LE", "0", "-LF"), [[0, 1, 0], [0, 0, 1], [1, 0, 0]]),
    ],
)
def test_spec_vectors(arm: Arm, q, p, R) -> None:  # type: ignore[no-untyped-def]
    env = {"LA": arm.LA, "LF": arm.LF, "LE": arm.LE}
    T = arm.fk(q)
    np.testing.assert_allclose(T[:3, 3], [eval(s, {}, env) for s in p], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-12)


@given(angles)
def test_pinocchio_fk_equals_dh_chain_and_wrist_formula(q: np.ndarray) -> None:
    arm = Arm.default()
    d = arm.description
    T = arm.fk(q)
    np.testing.assert_allclose(T, fk_numpy(d.dh, d.tool_transform(), q), atol=1e-12)
    s, c = np.sin(q), np.cos(q)
    LA, LF, LE = arm.LA, arm.LF, arm.LE
    W = np.array(
        [
            LA * c[0] * s[1] + LF * ((c[0] * c[1] * c[2] - s[0] * s[2]) * s[3] + c[0] * s[1] * c[3]),
            LA * s[0] * s[1] + LF * ((s[0] * c[1] * c[2] + c[0] * s[2]) * s[3] + s[0] * s[1] * c[3]),
            LA * c[1] + LF * (c[1] * c[3] - s[1] * c[2] * s[3]),
        ]
    )  # SPEC.md 3.3, derived independently of the code
    frames = arm.fk_frames(q)
    np.testing.assert_allclose(frames[5, :3, 3], W, atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], W - LE * frames[6, :3, 1], atol=1e-12)


@given(angles)
def test_ik_round_trip_every_branch(q: np.ndarray) -> None:
    arm = Arm.default()
    T = arm.fk(q)
    Q = arm.ik_all(T)
    assert Q.shape == (8, 6)
    assert not np.isnan(Q).any(), "a pose produced by FK has all 8 branches"
    # within 1e-3 of a singularity the pose itself pins sin(theta4) to sqrt(eps) only: solved to ~1e-8 m
    tol = 1e-9 if well_conditioned(q) else 1e-7
    for b, row in enumerate(Q):
        np.testing.assert_allclose(arm.fk(row), T, atol=tol, err_msg=f"branch {b}")
        if well_conditioned(row):
            assert branch_of(row) == b
    assert (Q[:, 5] >= 0).all() and (Q[:, 5] < 2 * PI).all()  # theta6 wrapped by wtopi
    assert (np.abs(Q[:, :5]) <= PI).all()
    if well_conditioned(q):
        assert wrapped_diff(Q, q).max(axis=1).min() < 1e-7, "the source configuration is among the branches"


@given(st.lists(angles, min_size=1, max_size=20))
@example([np.array([0.03, 0.0, 0.03, -1.1920929e-07, 1.66158594, 0.03])])  # theta4 at 1e-7: some branches NaN
def test_batch_equals_single(qs: list[np.ndarray]) -> None:
    arm = Arm.default()
    Ts = arm.fk_batch(np.array(qs))
    QB = arm.ik_all_batch(Ts)
    for q, T, QBk in zip(qs, Ts, QB, strict=True):
        if well_conditioned(q):
            np.testing.assert_allclose(wrapped_diff(QBk, arm.ik_all(T)), 0.0, atol=1e-10)
        else:  # at a singularity threshold the two may pick different representatives: both must be exact
            rows = [row for row in QBk if np.isfinite(row).all()]  # (NaN rows: branches that do not exist there)
            assert rows, q
            for row in rows:
                np.testing.assert_allclose(arm.fk(row), T, atol=1e-7)


@given(angles, angles)
def test_ik_selects_least_motion_within_limits(u: np.ndarray, v: np.ndarray) -> None:
    arm = Arm.default()
    lo, hi = arm.joint_limits
    q = lo + (hi - lo) * (u + PI) / (2 * PI)  # a configuration inside the limits
    assume(well_conditioned(q, 1e-2))
    T = arm.fk(q)
    sol = arm.ik(T, q_near=q)
    np.testing.assert_allclose(sol, q, atol=1e-7)
    near = lo + (hi - lo) * (v + PI) / (2 * PI)
    sol2 = arm.ik(T, q_near=near)
    assert ((sol2 >= lo - 1e-9) & (sol2 <= hi + 1e-9)).all()
    np.testing.assert_allclose(arm.fk(sol2), T, atol=1e-9)
    # no other admissible branch is closer to `near`
    for row in arm.ik_all(T):
        w = lo + np.mod(row - lo, 2 * PI)
        if ((w <= hi) & (np.abs(np.sin(w[[1, 3]])) > 1e-7).all()).all():
            assert np.abs(sol2 - near).sum() <= np.abs(w - near).sum() + 1e-9


def test_unreachable_reasons(arm: Arm) -> None:
    far = np.eye(4)
    far[:3, 3] = [0.9, 0.0, 0.0]
    with pytest.raises(UnreachableError, match="out of reach") as e1:
        arm.ik(far)
    assert e1.value.reason == "out_of_reach" and np.isnan(arm.ik_all(far)).all()
    # every branch of this pose needs |theta5| > 85 deg, beyond the joint limit
    q = np.array([0.3, 1.0, 0.2, 1.0, math.radians(88), 0.1])
    with pytest.raises(UnreachableError, match="outside the joint limits") as e2:
        arm.ik(arm.fk(q))
    assert e2.value.reason == "joint_limits"


@pytest.mark.parametrize(
    "q", [(0.3, 0.0, 0.2, 1.0, 0.4, 0.1), (0.3, 1.0, 0.2, 0.0, 0.4, 0.1), (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)]
)
def test_singular_targets(arm: Arm, q) -> None:  # type: ignore[no-untyped-def]
    T = arm.fk(q)
    Q = arm.ik_all(T)
    assert not np.isnan(Q).any(), "representatives, never silent NaN"
    for row in Q:
        np.testing.assert_allclose(arm.fk(row), T, atol=1e-9)
    with pytest.raises(UnreachableError) as exc:
        arm.ik(T)
    assert exc.value.reason in ("singular", "joint_limits")
    assert arm.singularity(q).singular


@pytest.mark.parametrize(
    ("T", "msg"),
    [
        (np.eye(3), "4x4"),
        (np.full((4, 4), np.nan), "NaN"),
        (np.diag([2.0, 1.0, 1.0, 1.0]), "not a rotation"),
        (np.diag([-1.0, 1.0, 1.0, 1.0]), "not a rotation"),
        (np.diag([1.0, 1.0, 1.0, 2.0]), "last row"),
        ("not a matrix", "4x4"),
    ],
)
def test_bad_pose_input(arm: Arm, T, msg: str) -> None:  # type: ignore[no-untyped-def]
    for f in (arm.ik_all, arm.ik):
        with pytest.raises(ValueError, match=msg):
            f(T)
    if isinstance(T, np.ndarray) and T.shape == (4, 4):
        with pytest.raises(ValueError):
            arm.ik_all_batch(T[None])


@pytest.mark.parametrize("q", [np.zeros(5), [np.nan] * 6, "abcdef", np.zeros((2, 6))])
def test_bad_q_input(arm: Arm, q) -> None:  # type: ignore[no-untyped-def]
    for f in (arm.fk, arm.jacobian, arm.singularity):
        with pytest.raises(ValueError):
            f(q)


@given(angles)
def test_jacobian_against_finite_differences(q: np.ndarray) -> None:
    arm = Arm.default()
    J = arm.jacobian(q)
    d = arm.description
    np.testing.assert_allclose(J, jacobian_numpy(d.dh, d.tool_transform(), q), atol=1e-12)
    h = 1e-6
    T = arm.fk(q)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        Tp, Tm = arm.fk(q + dq), arm.fk(q - dq)
        np.testing.assert_allclose(J[:3, i], (Tp[:3, 3] - Tm[:3, 3]) / (2 * h), atol=1e-8)
        w = pin.log3(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)  # angular velocity in frame 0
        np.testing.assert_allclose(J[3:, i], w, atol=1e-7)
    # the Arm shares one Pinocchio data between calls: results at q must not depend on what came before
    JA = arm.jacobian_analytic(q)
    arm.jacobian(q + 0.5)
    arm.fk(q - 0.3)
    np.testing.assert_allclose(arm.fk(q), fk_numpy(d.dh, d.tool_transform(), q), atol=1e-12)
    np.testing.assert_allclose(arm.jacobian(q), J, atol=1e-12)
    np.testing.assert_allclose(arm.jacobian_analytic(q), JA, atol=1e-12)
    np.testing.assert_allclose(T, fk_numpy(d.dh, d.tool_transform(), q), atol=1e-12)


@given(angles)
def test_det_closed_form(q: np.ndarray) -> None:
    arm = Arm.default()
    np.testing.assert_allclose(np.linalg.det(arm.jacobian(q)), det_jacobian(q, arm.LA, arm.LF), atol=1e-12)


@given(angles)
def test_analytic_jacobian(q: np.ndarray) -> None:
    arm = Arm.default()
    x = arm.pose_vector(q)
    assume(abs(math.cos(x[4])) > 0.05)
    JA = arm.jacobian_analytic(q)
    h = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        dx = arm.pose_vector(q + dq) - arm.pose_vector(q - dq)
        dx[3:] = (dx[3:] + PI) % (2 * PI) - PI
        np.testing.assert_allclose(JA[:, i], dx / (2 * h), atol=2e-6)


@given(arrays(np.float64, 3, elements=st.floats(-1.4, 1.4)), arrays(np.float64, 3, elements=st.floats(-2, 2)))
def test_euler_T_maps_rates_to_body_angular_velocity(phi: np.ndarray, rates: np.ndarray) -> None:
    h = 1e-6
    R0 = euler.matrix_from_zyx(phi)
    R1 = euler.matrix_from_zyx(phi + h * rates)
    w_body = pin.log3(R0.T @ R1) / h
    np.testing.assert_allclose(euler.euler_rate_matrix(phi) @ rates, w_body, atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(euler.euler_rate_matrix(phi)), -math.cos(phi[1]), atol=1e-12)
    np.testing.assert_allclose(euler.zyx_from_matrix(R0), phi, atol=1e-9)


def test_singularity_report(arm: Arm) -> None:
    r = arm.singularity([0.1, 0.01, 0.2, 1.0, 0.1, 0.0])
    assert r.shoulder and not r.elbow and not r.wrist
    r = arm.singularity([0.1, 1.0, 0.2, 0.01, 0.1, 0.0])
    assert r.elbow and not r.shoulder
    r = arm.singularity([0.1, 1.0, 0.2, 1.0, PI / 2 - 0.01, 0.0])
    assert r.wrist
    r = arm.singularity(arm.home)
    assert not r.singular and r.condition < 100 and r.manipulability > 0
    assert math.isinf(arm.singularity([0, 0, 0, 0, 0, 0]).condition) or arm.singularity([0] * 6).condition > 1e12


def test_numeric_ik_agrees_with_closed_form(arm: Arm, rng: np.random.Generator) -> None:
    lo, hi = arm.joint_limits
    for _ in range(10):
        q = rng.uniform(lo + 0.2, hi - 0.2)
        T = arm.fk(q)
        qn = arm.ik_numeric(T, q0=q + rng.normal(0, 0.05, 6))
        np.testing.assert_allclose(arm.fk(qn), T, atol=1e-8)
        np.testing.assert_allclose(arm.ik(T, q_near=qn), qn, atol=1e-6)
    far = np.eye(4)
    far[:3, 3] = [1.0, 0, 0]
    with pytest.raises(UnreachableError):
        arm.ik_numeric(far, max_iter=50)


def test_wtopi() -> None:
    x = np.linspace(-10, 10, 101)
    w = wtopi(x)
    assert ((w >= 0) & (w < 2 * PI)).all()
    np.testing.assert_allclose(np.cos(w), np.cos(x), atol=1e-12)
