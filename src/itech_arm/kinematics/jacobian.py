"""The geometric Jacobian, its determinant in closed form (Eq. 25, corrected) and the singularity report.

``J(q)`` maps joint rates to the tool point's twist in frame 0, rows ``[v; omega]`` (m/s; rad/s). Its
determinant does not depend on the reference point or frame, and not on LE (SPEC.md 3.5).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from itech_arm.kinematics.forward import fk_frames
from itech_arm.model.description import DHRow

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    FloatArray = NDArray[np.float64]


def jacobian_from_frames(frames: FloatArray) -> FloatArray:
    """Geometric Jacobian of the tool point from the frames of :func:`fk_frames` (``(..., 8, 4, 4)``).

    Column i is ``[z_i x (p_E - o_i); z_i]`` for revolute joint i, with ``z_i`` and ``o_i`` from frame i.
    """
    z = frames[..., 1:7, :3, 2]
    o = frames[..., 1:7, :3, 3]
    pE = frames[..., 7, :3, 3]
    Jv = np.cross(z, pE[..., None, :] - o)
    J = np.concatenate([Jv, z], axis=-1)  # (..., 6 joints, 6 rows)
    return np.asarray(np.swapaxes(J, -1, -2), dtype=np.float64)


def jacobian(dh: Sequence[DHRow], T_tool: FloatArray, q: ArrayLike) -> FloatArray:
    """Geometric Jacobian (6x6, or (N, 6, 6)) of the tool point in frame 0, by the cross-product rule.

    >>> from itech_arm.model import load_description
    >>> d = load_description()
    >>> J = jacobian(d.dh, d.tool_transform(), [0.1, 1.0, 0.2, 1.2, 0.3, 0.4])
    >>> J.shape
    (6, 6)
    """
    return jacobian_from_frames(fk_frames(dh, T_tool, q))


def det_jacobian(q: ArrayLike, LA: float, LF: float) -> FloatArray:
    """Eq. 25, corrected: ``det J = -LA^2 LF sin(theta2) sin(theta4)^2 cos(theta5)``.

    The paper prints ``L4 x LF cos(theta5) sin(theta?) ((cos theta?)^2 - 1)`` with garbled symbols; for this DH
    table the determinant is the expression above (``LA^2 LF c5 s2 (c4^2 - 1)``), checked against numerical
    determinants in the tests. It vanishes at theta2 = 0 or pi (shoulder), theta4 = 0 or pi (elbow) and
    theta5 = +-pi/2 (wrist).

    >>> round(float(det_jacobian([0, np.pi / 2, 0, np.pi / 2, 0, 0], 0.24, 0.199)), 6)
    -0.011462
    """
    qa = np.asarray(q, dtype=np.float64)
    return np.asarray(
        -(LA**2) * LF * np.sin(qa[..., 1]) * np.sin(qa[..., 3]) ** 2 * np.cos(qa[..., 4]), dtype=np.float64
    )


@dataclass(frozen=True)
class SingularityReport:
    """Which singularity is near at a configuration, and how well conditioned the Jacobian is.

    ``shoulder``: |sin theta2| below the threshold (axes 1 and 3 collinear); ``elbow``: |sin theta4| below it
    (elbow straight or folded, axes 3 and 5 collinear); ``wrist``: |cos theta5| below it (axis 6 in the plane of
    the shoulder, elbow and wrist points). ``manipulability`` is Yoshikawa's sqrt(det(J J^T)) = |det J|;
    ``condition`` the 2-norm condition number of J (inf at a singularity).
    """

    shoulder: bool
    elbow: bool
    wrist: bool
    sin_theta2: float
    sin_theta4: float
    cos_theta5: float
    det: float
    manipulability: float
    condition: float

    @property
    def singular(self) -> bool:
        """True if any of the three is near."""
        return self.shoulder or self.elbow or self.wrist

    def as_dict(self) -> dict[str, float | bool]:
        """Plain values for JSON output."""
        d: dict[str, float | bool] = asdict(self)
        d["singular"] = self.singular
        return d


def singularity_report(q: ArrayLike, J: FloatArray, LA: float, LF: float, threshold: float = 0.05) -> SingularityReport:
    """Build the :class:`SingularityReport` for configuration ``q`` with Jacobian ``J``."""
    qa = np.asarray(q, dtype=np.float64)
    s2, s4, c5 = float(np.sin(qa[1])), float(np.sin(qa[3])), float(np.cos(qa[4]))
    sv = np.linalg.svd(J, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 1e-300 else float("inf")
    det = float(det_jacobian(qa, LA, LF))
    return SingularityReport(
        shoulder=abs(s2) < threshold,
        elbow=abs(s4) < threshold,
        wrist=abs(c5) < threshold,
        sin_theta2=s2,
        sin_theta4=s4,
        cos_theta5=c5,
        det=det,
        manipulability=abs(det),
        condition=cond,
    )
