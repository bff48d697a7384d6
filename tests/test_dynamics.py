"""Eq. 27 on Pinocchio: identities that any correct rigid-body model must satisfy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from itech_arm import Arm

ARM = Arm.default()
angles = arrays(np.float64, 6, elements=st.floats(-3.0, 3.0))
rates = arrays(np.float64, 6, elements=st.floats(-2.0, 2.0))


@given(angles, rates, rates)
def test_eq27_decomposition(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> None:
    tau = ARM.inverse_dynamics(q, qd, qdd)
    rhs = ARM.mass_matrix(q) @ qdd + ARM.coriolis_matrix(q, qd) @ qd + ARM.gravity_torque(q)
    np.testing.assert_allclose(tau, rhs, atol=1e-10)
    np.testing.assert_allclose(ARM.forward_dynamics(q, qd, tau), qdd, atol=1e-8)


@given(angles)
def test_mass_matrix_spd_with_armature(q: np.ndarray) -> None:
    D = ARM.mass_matrix(q)
    np.testing.assert_allclose(D, D.T, atol=1e-14)
    ev = np.linalg.eigvalsh(D)
    assert ev.min() > 0
    assert (np.diag(D) >= ARM.description.armature - 1e-12).all()


@given(angles, rates)
def test_ddot_minus_2c_skew(q: np.ndarray, qd: np.ndarray) -> None:
    h = 1e-6
    Ddot = (ARM.mass_matrix(q + h * qd) - ARM.mass_matrix(q - h * qd)) / (2 * h)
    S = Ddot - 2 * ARM.coriolis_matrix(q, qd)
    np.testing.assert_allclose(S, -S.T, atol=1e-6)


@given(angles)
def test_gravity_is_gradient_of_potential(q: np.ndarray) -> None:
    h = 1e-6
    grad = np.array(
        [
            (ARM.dynamics.potential_energy(q + h * e) - ARM.dynamics.potential_energy(q - h * e)) / (2 * h)
            for e in np.eye(6)
        ]
    )
    # Pinocchio's potential energy is -m g.p; g(q) = dV/dq
    np.testing.assert_allclose(ARM.gravity_torque(q), grad, atol=1e-6)


@given(angles, st.floats(0.1, 6.0))
def test_payload_share_is_jv_transpose_weight(q: np.ndarray, m: float) -> None:
    dg = ARM.gravity_torque(q, payload_kg=m) - ARM.gravity_torque(q)
    Jv = ARM.jacobian(q)[:3]
    weight = m * ARM.gravity  # the force gravity exerts on the payload, frame 0
    np.testing.assert_allclose(dg, -Jv.T @ weight, atol=1e-9)


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="6 joint values"):
        ARM.mass_matrix(np.zeros(5))
    with pytest.raises(ValueError, match="NaN"):
        ARM.gravity_torque([np.nan] * 6)
    with pytest.raises(ValueError, match="payload"):
        ARM.gravity_torque(np.zeros(6), payload_kg=-1.0)


def test_results_are_fresh_arrays() -> None:
    # The wrappers hand out Pinocchio's results without copying; that is only safe while every call returns a
    # new array rather than a view of the model's data.
    q1, q2, v = np.full(6, 0.3), np.full(6, 1.1), np.ones(6)
    for f in (
        lambda q: ARM.mass_matrix(q),
        lambda q: ARM.coriolis_matrix(q, v),
        lambda q: ARM.gravity_torque(q),
        lambda q: ARM.inverse_dynamics(q, v, v),
        lambda q: ARM.forward_dynamics(q, v, v),
        lambda q: ARM.dynamics.bias_torque(q, v),
        lambda q: ARM.jacobian(q),
    ):
        a = f(q1)
        a0 = a.copy()
        b = f(q2)
        assert not np.shares_memory(a, b)
        np.testing.assert_array_equal(a, a0)


def test_fast_path_validation() -> None:
    with pytest.raises(ValueError, match="NaN"):
        ARM.mass_matrix(np.array([0.0, 0.0, np.inf, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="NaN"):
        ARM.jacobian(np.array([0.0, np.nan, 0.0, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="6 joint values"):
        ARM.coriolis_matrix(np.zeros(6), np.zeros(7))
    with pytest.raises(ValueError, match="6 numbers"):
        ARM.gravity_torque(["a"] * 6)  # type: ignore[list-item]
    # finite values whose sum overflows are still accepted (the exact test clears them)
    big = np.array([1e308, 1e308, 0.0, 0.0, 0.0, 0.0])
    from itech_arm.dynamics.model import _vec6

    assert _vec6(big, "q") is big
    assert ARM.mass_matrix([0, 1, 0, 1, 0, 0]).shape == (6, 6)  # lists go through the general path


def test_vector_terms_name_the_bad_input() -> None:
    z = np.zeros(6)
    bad = np.array([0.0, 0.0, 0.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match=r"^qdd contains NaN"):
        ARM.inverse_dynamics(z, z, bad)
    with pytest.raises(ValueError, match=r"^qd contains NaN"):
        ARM.forward_dynamics(z, bad, z)
    with pytest.raises(ValueError, match=r"^tau contains NaN"):
        ARM.forward_dynamics(z, z, bad)
    with pytest.raises(ValueError, match=r"^qd contains NaN"):
        ARM.dynamics.bias_torque(z, np.full(6, np.inf))
    with pytest.raises(ValueError, match="too large"):
        ARM.inverse_dynamics(z, z, np.full(6, 1e308))  # finite inputs, overflowing result
    with pytest.raises(ValueError, match="6 joint values"):
        ARM.inverse_dynamics(z, z, np.zeros(7))
    assert ARM.inverse_dynamics([0.0] * 6, z, z).shape == (6,)  # lists go through the general path
