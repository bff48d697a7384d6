"""Damped-least-squares numerical IK, for cross-checks and for user arms where the closed form does not apply.

Iterates ``dq = J^T (J J^T + lambda^2 I)^-1 e`` with ``e = log6(T(q)^-1 T_target)`` the pose error in the tool
frame and ``J`` the tool Jacobian in the tool frame, clamping to the joint limits.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from itech_arm.kinematics.inverse import UnreachableError

if TYPE_CHECKING:
    import pinocchio as pin
    from numpy.typing import NDArray

    FloatArray = NDArray[np.float64]


def ik_dls(
    model: pin.Model,
    data: pin.Data,
    frame_id: int,
    T: FloatArray,
    q0: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    *,
    damping: float = 1e-3,
    tol_pos: float = 1e-9,
    tol_rot: float = 1e-9,
    max_iter: int = 500,
) -> FloatArray:
    """Solve ``fk(q) = T`` from ``q0`` by damped least squares within ``[lower, upper]``.

    Raises :class:`UnreachableError` (reason ``"out_of_reach"``) if it does not converge to the tolerances
    (metres and radians) within ``max_iter`` iterations.
    """
    import pinocchio as pin

    target = pin.SE3(T[:3, :3].copy(), T[:3, 3].copy())
    q = np.clip(np.asarray(q0, dtype=np.float64).copy(), lower, upper)
    lam2 = damping * damping
    err = np.full(6, np.inf)
    for _ in range(max_iter):
        pin.framesForwardKinematics(model, data, q)
        iMd = data.oMf[frame_id].actInv(target)
        err = pin.log6(iMd).vector
        if np.linalg.norm(err[:3]) < tol_pos and np.linalg.norm(err[3:]) < tol_rot:
            return q
        J = pin.computeFrameJacobian(model, data, q, frame_id, pin.LOCAL)
        J = pin.Jlog6(iMd.inverse()) @ J  # d err / dq = -Jlog6(iMd^-1) J; the sign folds into the step
        dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), err)
        q = np.clip(q + dq, lower, upper)
    raise UnreachableError(
        "out_of_reach",
        f"numerical IK did not converge: residual {np.linalg.norm(err[:3]):.2e} m, "
        f"{np.linalg.norm(err[3:]):.2e} rad after {max_iter} iterations",
    )
