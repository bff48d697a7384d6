"""Craig's modified Denavit-Hartenberg link transform (Eq. 1).

Frames follow Craig's convention: ``T_i^{i-1}`` gives frame {i} in frame {i-1}.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    FloatArray = NDArray[np.float64]


def link_transform(alpha: float, a: float, d: float, theta: ArrayLike) -> FloatArray:
    """Eq. 1: ``T_i^{i-1} = Rot_x(alpha_{i-1}) Trans_x(a_{i-1}) Rot_z(theta_i) Trans_z(d_i)``.

    Args:
        alpha: link twist ``alpha_{i-1}`` (rad).
        a: link length ``a_{i-1}`` (m).
        d: link offset ``d_i`` (m).
        theta: joint angle ``theta_i`` (rad), a scalar or an array of any shape ``S``.

    Returns:
        The homogeneous transform(s), shape ``S + (4, 4)``.

    Example: row 3 of Table 1 (alpha = pi/2, d = LA) at theta = 0 puts frame 3 a distance LA along -y2.

    >>> T = link_transform(np.pi / 2, 0.0, 0.24, 0.0)
    >>> np.round(T, 3)
    array([[ 1.  ,  0.  ,  0.  ,  0.  ],
           [ 0.  ,  0.  , -1.  , -0.24],
           [ 0.  ,  1.  ,  0.  ,  0.  ],
           [ 0.  ,  0.  ,  0.  ,  1.  ]])
    """
    th = np.asarray(theta, dtype=np.float64)
    ct, st = np.cos(th), np.sin(th)
    ca, sa = np.cos(alpha), np.sin(alpha)
    T = np.zeros(th.shape + (4, 4))
    T[..., 0, 0] = ct
    T[..., 0, 1] = -st
    T[..., 0, 3] = a
    T[..., 1, 0] = st * ca
    T[..., 1, 1] = ct * ca
    T[..., 1, 2] = -sa
    T[..., 1, 3] = -sa * d
    T[..., 2, 0] = st * sa
    T[..., 2, 1] = ct * sa
    T[..., 2, 2] = ca
    T[..., 2, 3] = ca * d
    T[..., 3, 3] = 1.0
    return T
