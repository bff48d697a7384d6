"""Forward kinematics of the chain: Eq. 2 (the six link transforms) and Eq. 4 (the tool frame).

These are the reference implementations, vectorised over configurations. ``Arm.fk`` evaluates the same chain
through Pinocchio for speed; the tests hold the two against each other.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from itech_arm.kinematics.dh import link_transform
from itech_arm.model.description import DHRow

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    FloatArray = NDArray[np.float64]


def fk_frames(dh: Sequence[DHRow], T_tool: FloatArray, q: ArrayLike) -> FloatArray:
    """Every frame of the chain in frame 0: Eq. 2 built up link by link, then Eq. 4.

    Args:
        dh: the modified DH rows (Table 1).
        T_tool: ``T_E^6`` (Eq. 3), 4x4.
        q: joint angles (rad), shape ``(6,)`` or ``(N, 6)``.

    Returns:
        Shape ``(8, 4, 4)`` (or ``(N, 8, 4, 4)``): index 0 is frame 0 (identity), 1..6 the link frames
        ``T_i^0``, and 7 the tool frame ``T_E^0``.

    >>> from itech_arm.model import load_description
    >>> d = load_description()
    >>> F = fk_frames(d.dh, d.tool_transform(), np.zeros(6))
    >>> np.round(F[7, :3, 3], 5) + 0.0  # the arm stretched along +z0: LA + LF + LE
    array([0.     , 0.     , 0.60531])
    """
    qa = np.asarray(q, dtype=np.float64)
    batch = qa.shape[:-1]
    out = np.empty(batch + (8, 4, 4))
    out[..., 0, :, :] = np.eye(4)
    T = np.broadcast_to(np.eye(4), batch + (4, 4))
    for i, row in enumerate(dh):
        T = T @ link_transform(row.alpha, row.a, row.d, qa[..., i])  # Eq. 2, one link at a time
        out[..., i + 1, :, :] = T
    out[..., 7, :, :] = T @ T_tool  # Eq. 4: T_E^0 = T_6^0 T_E^6
    return out


def fk(dh: Sequence[DHRow], T_tool: FloatArray, q: ArrayLike) -> FloatArray:
    """The tool pose ``T_E^0`` (Eq. 4), shape ``(4, 4)`` or ``(N, 4, 4)``."""
    return fk_frames(dh, T_tool, q)[..., 7, :, :]
