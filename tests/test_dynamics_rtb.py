"""Eq. 27 against a second, independent engine: Robotics Toolbox for Python's recursive Newton-Euler on a
DHRobot built from the same description file (skipped when roboticstoolbox is not installed)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from itech_arm import Arm
from itech_arm.dynamics.crosscheck import rtb_robot

rtb = pytest.importorskip("roboticstoolbox")

ARM = Arm.default()
ROBOT = rtb_robot(ARM.description)
ROBOT_2KG = rtb_robot(ARM.description, payload_kg=2.0)
angles = arrays(np.float64, 6, elements=st.floats(-3.0, 3.0))
rates = arrays(np.float64, 6, elements=st.floats(-2.0, 2.0))
accels = arrays(np.float64, 6, elements=st.floats(-8.0, 8.0))
TOL = 1e-8  # Nm, kg m^2: the bar; the two engines agree to about 1e-14 here


def test_same_arm() -> None:
    q = np.array([0.3, 1.2, -0.4, 1.0, 0.5, -0.6])
    np.testing.assert_allclose(ROBOT.fkine(q).A, ARM.fk(q), atol=1e-12)
    np.testing.assert_allclose(ROBOT.gravity, [9.81, 0.0, 0.0])
    # armature: Robotics Toolbox's G^2 Jm is Pinocchio's rotor inertia x ratio^2
    np.testing.assert_allclose([lk.G**2 * lk.Jm for lk in ROBOT.links], ARM.description.armature, rtol=1e-15)


@given(angles, rates, accels)
def test_inverse_dynamics_matches_rne(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> None:
    np.testing.assert_allclose(ARM.inverse_dynamics(q, qd, qdd), ROBOT.rne(q, qd, qdd), atol=TOL, rtol=0)
    np.testing.assert_allclose(
        ARM.inverse_dynamics(q, qd, qdd, payload_kg=2.0), ROBOT_2KG.rne(q, qd, qdd), atol=TOL, rtol=0
    )


@given(angles)
def test_mass_matrix_and_gravity_match(q: np.ndarray) -> None:
    np.testing.assert_allclose(ARM.mass_matrix(q), ROBOT.inertia(q), atol=TOL, rtol=0)
    np.testing.assert_allclose(ARM.gravity_torque(q), ROBOT.gravload(q), atol=TOL, rtol=0)
    np.testing.assert_allclose(ARM.gravity_torque(q, payload_kg=2.0), ROBOT_2KG.gravload(q), atol=TOL, rtol=0)


@settings(max_examples=25)  # Robotics Toolbox's coriolis takes about 3 ms per call
@given(angles, rates)
def test_coriolis_matches(q: np.ndarray, qd: np.ndarray) -> None:
    # Both build C from the Christoffel symbols, so the matrices (not only C qd) agree.
    np.testing.assert_allclose(ARM.coriolis_matrix(q, qd), ROBOT.coriolis(q, qd), atol=TOL, rtol=0)


def test_bad_payload() -> None:
    with pytest.raises(ValueError, match="payload"):
        rtb_robot(ARM.description, payload_kg=float("nan"))
