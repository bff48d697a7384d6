"""ZYX Euler angles and the transformation between their rates and the angular velocity (Eq. 30, 31, 33).

The pose vector of the teaching and application controllers is ``x = [p; phi]`` with ``phi = (alpha, beta,
gamma)`` the ZYX Euler angles of ``R = Rz(alpha) Ry(beta) Rx(gamma)``: alpha about Z, beta about Y, gamma about X.
``T(phi)`` maps Euler-angle rates to the angular velocity in the *end-effector (body) frame* (SPEC.md 6.5).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    FloatArray = NDArray[np.float64]


def zyx_from_matrix(R: ArrayLike) -> FloatArray:
    """ZYX Euler angles ``(alpha, beta, gamma)`` (rad) of a rotation matrix, beta in [-pi/2, pi/2].

    >>> np.round(zyx_from_matrix(matrix_from_zyx([0.3, -0.2, 0.1])), 6)
    array([ 0.3, -0.2,  0.1])
    """
    M = np.asarray(R, dtype=np.float64)
    alpha = np.arctan2(M[..., 1, 0], M[..., 0, 0])
    beta = np.arcsin(np.clip(-M[..., 2, 0], -1.0, 1.0))
    gamma = np.arctan2(M[..., 2, 1], M[..., 2, 2])
    return np.stack([alpha, beta, gamma], axis=-1)


def matrix_from_zyx(phi: ArrayLike) -> FloatArray:
    """``R = Rz(alpha) Ry(beta) Rx(gamma)`` for ``phi = (alpha, beta, gamma)`` (rad)."""
    a, b, g = (np.asarray(phi, dtype=np.float64)[..., k] for k in range(3))
    ca, sa, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    R = np.empty(np.shape(a) + (3, 3))
    R[..., 0, 0] = ca * cb
    R[..., 0, 1] = ca * sb * sg - sa * cg
    R[..., 0, 2] = ca * sb * cg + sa * sg
    R[..., 1, 0] = sa * cb
    R[..., 1, 1] = sa * sb * sg + ca * cg
    R[..., 1, 2] = sa * sb * cg - ca * sg
    R[..., 2, 0] = -sb
    R[..., 2, 1] = cb * sg
    R[..., 2, 2] = cb * cg
    return R


def euler_rate_matrix(phi: ArrayLike) -> FloatArray:
    """Eq. 31: ``T(phi)``, with ``omega_body = T(phi) phi_dot`` for ZYX angles (depends on beta, gamma).

    ``det T = -cos(beta)``: the representation is singular at beta = +-pi/2.

    >>> np.round(euler_rate_matrix([0.0, 0.0, 0.0]), 3) + 0.0
    array([[0., 0., 1.],
           [0., 1., 0.],
           [1., 0., 0.]])
    """
    p = np.asarray(phi, dtype=np.float64)
    b, g = p[..., 1], p[..., 2]
    cb, sb, cg, sg = np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    T = np.zeros(np.shape(b) + (3, 3))
    T[..., 0, 0] = -sb
    T[..., 0, 2] = 1.0
    T[..., 1, 0] = sg * cb
    T[..., 1, 1] = cg
    T[..., 2, 0] = cg * cb
    T[..., 2, 1] = -sg
    return T


def euler_rate_matrix_inv(phi: ArrayLike) -> FloatArray:
    """``T(phi)^-1`` in closed form, so that ``phi_dot = T^-1 omega_body`` (Eq. 33). Singular at cos(beta) = 0.

    >>> phi = np.array([0.2, 0.3, -0.4])
    >>> bool(np.allclose(euler_rate_matrix_inv(phi) @ euler_rate_matrix(phi), np.eye(3)))
    True
    """
    p = np.asarray(phi, dtype=np.float64)
    b, g = p[..., 1], p[..., 2]
    cb, sb, cg, sg = np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    Ti = np.zeros(np.shape(b) + (3, 3))
    Ti[..., 0, 1] = sg / cb
    Ti[..., 0, 2] = cg / cb
    Ti[..., 1, 1] = cg
    Ti[..., 1, 2] = -sg
    Ti[..., 2, 0] = 1.0
    Ti[..., 2, 1] = sg * sb / cb
    Ti[..., 2, 2] = cg * sb / cb
    return Ti


def H_matrix(phi: ArrayLike) -> FloatArray:
    """Eq. 30: ``H = blockdiag(I_3, T(phi))``, so that ``[p_dot; omega_body] = H x_dot``.

    >>> H_matrix([0.0, 0.0, 0.0]).shape
    (6, 6)
    """
    p = np.asarray(phi, dtype=np.float64)
    H = np.zeros(p.shape[:-1] + (6, 6))
    H[..., :3, :3] = np.eye(3)
    H[..., 3:, 3:] = euler_rate_matrix(p)
    return H


def euler_rates(phi: ArrayLike, omega_body: ArrayLike) -> FloatArray:
    """Eq. 33: ``phi_dot = T(phi)^-1 omega_body`` (rad/s), omega in the end-effector frame.

    >>> phi = np.array([0.1, 0.2, 0.3])
    >>> rates = np.array([0.5, -0.25, 1.0])
    >>> bool(np.allclose(euler_rates(phi, euler_rate_matrix(phi) @ rates), rates))
    True
    """
    return np.asarray(euler_rate_matrix_inv(phi) @ np.asarray(omega_body, dtype=np.float64), dtype=np.float64)


def wrap_angle(x: ArrayLike) -> FloatArray:
    """Wrap angles into (-pi, pi].

    >>> float(wrap_angle(3 * math.pi / 2))
    -1.5707963267948966
    """
    y = np.asarray(x, dtype=np.float64)
    return np.asarray(math.pi - np.mod(math.pi - y, 2 * math.pi), dtype=np.float64)
