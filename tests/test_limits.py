"""Joint limits as the kinematics layer reports them (``Arm.check_limits``), and the reason IK gives for a pose on
the shoulder singularity (issue 14, item 1)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from itech_arm import Arm, UnreachableError

ARM = Arm.default()
LO, HI = ARM.joint_limits


@given(arrays(np.float64, 6, elements=st.floats(-4.0, 4.0)))
def test_check_limits_names_exactly_the_joints_outside(q: np.ndarray) -> None:
    out = ARM.check_limits(q)
    assert [v.joint for v in out] == [j for j in range(6) if not LO[j] <= q[j] <= HI[j]]
    for v in out:
        assert v.name == ARM.joint_names[v.joint] and v.value == q[v.joint]
        assert v.excess == pytest.approx(q[v.joint] - (HI[v.joint] if v.excess > 0 else LO[v.joint]))
        assert (v.excess > 0) == (q[v.joint] > HI[v.joint])
        assert f"{abs(v.excess):.4f} rad" in str(v)
    assert ARM.check_limits(np.clip(q, LO, HI)) == []


def test_check_limits_tolerance_and_bad_input() -> None:
    q = ARM.home.copy()
    q[5] = HI[5] + 1e-6
    assert ARM.check_limits(q, tol=1e-5) == [] and len(ARM.check_limits(q)) == 1
    with pytest.raises(ValueError):
        ARM.check_limits([0.0] * 5)


@settings(max_examples=60)
@given(arrays(np.float64, 6, elements=st.floats(0.0, 1.0)), st.sampled_from([0.0, np.pi]))
def test_a_pose_on_the_shoulder_singularity_is_singular_not_a_limit(s: np.ndarray, theta2: float) -> None:
    q = LO + s * (HI - LO)
    q[1] = theta2  # axes 1 and 3 collinear (kept out of the limits in software for that reason)
    T = ARM.fk(q)
    try:
        sol = ARM.ik(T)
    except UnreachableError as exc:
        assert exc.reason == "singular", str(exc)
        assert "shoulder" in str(exc) and "shoulder2's limits" in str(exc)  # the singularity, the limit it breaks
    else:  # another branch reaches it within the limits
        np.testing.assert_allclose(ARM.fk(sol), T, atol=1e-9)
        assert ARM.check_limits(sol, tol=1e-9) == []
