"""Closed-form geometric inverse kinematics of the I-TECH arm (Eq. 5-24), every branch, and the paper's choice.

The method is the paper's (Section 4.1): because the shoulder is spherical, the shoulder centre seen from the
tool frame depends only on theta4, theta5 and theta6, which are solved first from the position part of the
inverted target (Eq. 5-16); the orientation then gives theta1, theta2, theta3 (Eq. 17-24). The printed
equations carry sign and scale errors (SPEC.md 3.4, 9.17-18); the versions here are re-derived and checked
branch by branch against forward kinematics:

* ``p = R^T P`` (the negative of Eq. 5's position column) so that Eqs. 7-10 hold;
* Eq. 15 reads ``theta6 + gamma = atan2(-(LA c4 + LF), -LA s4 c5)``;
* ``M = R (R_6^3)^T = Rz(theta1) Ry(theta2) Rz(theta3)``; Eqs. 17-24 then become ``c2 = M22``,
  ``theta1 = atan2(s2 M12, s2 M02)`` and ``theta3 = atan2(s2 M21, -s2 M20)`` with the sign of s2 (the
  printed Eq. 21 and 24 lack it and are wrong on the theta2 < 0 branches).

Branches are indexed ``b = 4 [s4 < 0] + 2 [c5 < 0] + [s2 < 0]``: the signs chosen in Eq. 11, 13 and 18.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

    FloatArray = NDArray[np.float64]


TWO_PI = 2.0 * math.pi
NAN = math.nan
_ROW_NAN = [NAN] * 6
# Below this |sin| the elbow (theta4) or shoulder (theta2) is treated as exactly singular: the branch pair
# collapses and a representative solution of the continuum is returned. sin(theta4) comes from
# sqrt(1 - cos^2), which carries an error of about sqrt(2 eps) = 2e-8 from rounding alone, so a pose produced
# at theta4 = 0 must snap to the singular case; poses this close to the boundary are solved to about 1e-8 m.
SINGULAR_TOL = 5e-8
# Rounding slack allowed on |cos| and |sin| values before a branch is declared to have no real solution.
_SLACK = 1e-9
_ROT_TOL = 1e-6


class UnreachableError(ValueError):
    """No admissible IK solution. ``reason`` is ``"out_of_reach"``, ``"joint_limits"`` or ``"singular"``."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def wtopi(x: ArrayLike) -> FloatArray:
    """The paper's ``wtopi``: wrap an angle into [0, 2 pi) (like MATLAB's ``wrapTo2Pi``), applied to theta6.

    >>> float(wtopi(-math.pi / 2))
    4.71238898038469
    """
    y = np.mod(np.asarray(x, dtype=np.float64), TWO_PI)
    return np.asarray(np.where(y >= TWO_PI, 0.0, y), dtype=np.float64)


def check_pose(T: ArrayLike) -> FloatArray:
    """Return ``T`` as a float (4, 4) array or raise ``ValueError`` naming what is wrong with it.

    >>> check_pose(np.ones((3, 3)))
    Traceback (most recent call last):
    ...
    ValueError: pose must be a 4x4 homogeneous transform, got shape (3, 3)
    """
    if type(T) is np.ndarray and T.dtype == np.float64:
        A = T
    else:
        try:
            A = np.asarray(T, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("pose must be a 4x4 array of numbers") from None
    if A.shape != (4, 4):
        raise ValueError(f"pose must be a 4x4 homogeneous transform, got shape {A.shape}")
    _check_rows(A.tolist())
    return A


def _check_rows(t: list[list[float]]) -> None:
    """Validate a pose given as nested lists (finite, last row [0 0 0 1], rotation block): plain Python."""
    (r00, r01, r02, P0), (r10, r11, r12, P1), (r20, r21, r22, P2), last = t
    s = r00 + r01 + r02 + r10 + r11 + r12 + r20 + r21 + r22 + P0 + P1 + P2
    if s - s != 0.0:
        raise ValueError("pose contains NaN or infinite values")
    if last != [0.0, 0.0, 0.0, 1.0]:
        raise ValueError(f"pose's last row must be [0, 0, 0, 1], got {last}")
    tol = _ROT_TOL
    if (
        abs(r00 * r00 + r10 * r10 + r20 * r20 - 1.0) > tol
        or abs(r01 * r01 + r11 * r11 + r21 * r21 - 1.0) > tol
        or abs(r00 * r01 + r10 * r11 + r20 * r21) > tol
        or abs(r10 * r21 - r20 * r11 - r02) > tol
        or abs(r20 * r01 - r00 * r21 - r12) > tol
        or abs(r00 * r11 - r10 * r01 - r22) > tol
    ):
        raise ValueError("pose's 3x3 block is not a rotation matrix (orthonormal, determinant +1)")


def ik_all(T: ArrayLike, LA: float, LF: float, LE: float) -> FloatArray:
    """Every branch of the closed-form IK (Eq. 5-24): an ``(8, 6)`` array, NaN rows where there is none.

    Args:
        T: the target tool pose ``T_E^0`` (4x4, frame 0, metres).
        LA, LF, LE: upper-arm, forearm and end-effector lengths (m).

    Returns:
        Joint angles (rad), theta1..theta5 in (-pi, pi], theta6 in [0, 2 pi) (the paper's ``wtopi``). Joint
        limits are not applied. At an exact elbow or shoulder singularity one representative of the continuum
        of solutions is returned for each branch pair.

    Raises:
        ValueError: ``T`` is not a 4x4 homogeneous transform with a rotation block.

    Example: the stretched arm rotated down (q = (0, pi/2, 0, pi/2, 0, 0)) is among the 8 branches.

    >>> from itech_arm.kinematics.forward import fk
    >>> from itech_arm.model import load_description
    >>> d = load_description()
    >>> q = np.array([0.0, np.pi / 2, 0.0, np.pi / 2, 0.0, 0.0])
    >>> Q = ik_all(fk(d.dh, d.tool_transform(), q), d.LA, d.LF, d.LE)
    >>> Q.shape, bool(np.isclose(Q, q, atol=1e-9).all(axis=1).any())
    ((8, 6), True)
    """
    A = check_pose(T)
    return np.array(ik_rows(A.tolist(), LA, LF, LE), dtype=np.float64)


def _flip(x: float) -> float:
    """``atan2(-y, -x)`` from ``x = atan2(y, x)``: the angle plus pi, kept in (-pi, pi]."""
    return x - math.pi if x > 0.0 else x + math.pi


def ik_rows(t: list[list[float]], LA: float, LF: float, LE: float) -> list[list[float]]:
    """The 8 branches for a validated pose given as nested lists (``T.tolist()``); plain Python floats.

    Two symmetries halve the work. Flipping the signs of both s4 and c5 leaves s4 c5, hence theta6, and the
    third column of ``R_6^3`` unchanged, so theta1 and theta2 stay and theta3, theta5 move by pi, theta4 changes
    sign. Flipping the sign of s2 moves theta1 and theta3 by pi and changes the sign of theta2.
    """
    (r00, r01, r02, P0), (r10, r11, r12, P1), (r20, r21, r22, P2) = t[0], t[1], t[2]
    sqrt, atan2, pi = math.sqrt, math.atan2, math.pi
    # Eq. 5 and the reading of SPEC.md 3.4: p = R^T P, the tool position seen along the tool's own axes.
    px = r00 * P0 + r10 * P1 + r20 * P2
    py = r01 * P0 + r11 * P1 + r21 * P2
    pz = r02 * P0 + r12 * P1 + r22 * P2
    yy = py + LE
    rho2 = px * px + yy * yy
    # Eq. 10: the law of cosines between the upper arm and the forearm.
    C4 = (rho2 + pz * pz - (LA * LA + LF * LF)) / (2.0 * LA * LF)
    if C4 > 1.0:
        if C4 > 1.0 + _SLACK:
            return [_ROW_NAN] * 8
        C4 = 1.0
    elif C4 < -1.0:
        if C4 < -1.0 - _SLACK:
            return [_ROW_NAN] * 8
        C4 = -1.0
    s4 = sqrt(1.0 - C4 * C4)  # Eq. 11, branch s4 > 0
    if s4 < SINGULAR_TOL:
        s4, C4 = 0.0, (1.0 if C4 > 0.0 else -1.0)
    th4 = atan2(s4, C4)
    if s4 == 0.0:
        S5 = 0.0  # elbow straight or folded: axes 3 and 5 collinear, theta5 folds into theta3
    else:
        S5 = pz / (LA * s4)  # Eq. 12
        # Near the elbow singularity s4 = sqrt(1 - C4^2) carries a rounding error of about 1e-15 / s4, so S5 is
        # only known to about 1e-15 / s4^2: accept (and clip) that much; the clip moves the tool < 1e-8 m.
        slack = _SLACK + 1e-15 / (s4 * s4)
        if S5 > 1.0:
            if S5 > 1.0 + slack:
                return [_ROW_NAN] * 8
            S5 = 1.0
        elif S5 < -1.0:
            if S5 < -1.0 - slack:
                return [_ROW_NAN] * 8
            S5 = -1.0
    c5abs = sqrt(1.0 - S5 * S5)
    B = -(LA * C4 + LF)
    rho = sqrt(rho2)
    rows: list[list[float]] = [_ROW_NAN] * 8
    for i5, c5 in ((0, c5abs), (2, -c5abs)):
        th5 = atan2(S5, c5)  # Eq. 13
        # Eq. 14-16 with the corrected sign: theta6 + gamma = atan2(B, A), gamma = atan2(yy, px); cos and sin
        # of theta6 follow algebraically from the two angle's sines and cosines.
        Acs = -LA * s4 * c5
        den = rho * sqrt(Acs * Acs + B * B)
        if den < 1e-300:
            c6, s6 = 1.0, 0.0  # shoulder centre on axis 6: theta6 is free, take 0
        else:
            c6 = (Acs * px + B * yy) / den
            s6 = (B * px - Acs * yy) / den
        th6 = atan2(s6, c6)  # then the paper's wtopi, into [0, 2 pi)
        if th6 < 0.0:
            th6 += TWO_PI
            if th6 >= TWO_PI:
                th6 = 0.0
        # R_6^3 rows a, b, c; M = R (R_6^3)^T = R_3^0 = Rz(theta1) Ry(theta2) Rz(theta3) (Eq. 17-23 re-derived)
        a0 = C4 * c5 * c6 - s4 * s6
        a1 = -C4 * c5 * s6 - s4 * c6
        a2 = -C4 * S5
        b0 = S5 * c6
        b1 = -S5 * s6
        c0 = -s4 * c5 * c6 - C4 * s6
        c1 = s4 * c5 * s6 - C4 * c6
        c2 = s4 * S5
        M02 = r00 * c0 + r01 * c1 + r02 * c2
        M12 = r10 * c0 + r11 * c1 + r12 * c2
        M22 = r20 * c0 + r21 * c1 + r22 * c2
        M20 = r20 * a0 + r21 * a1 + r22 * a2
        M21 = r20 * b0 + r21 * b1 + r22 * c5
        if M22 > 1.0:
            M22 = 1.0
        elif M22 < -1.0:
            M22 = -1.0
        s2 = sqrt(1.0 - M22 * M22)
        if s2 < SINGULAR_TOL:
            # Shoulder singular (axes 1 and 3 collinear): only theta1 +- theta3 is defined; take theta1 = 0.
            M00 = r00 * a0 + r01 * a1 + r02 * a2
            M10 = r10 * a0 + r11 * a1 + r12 * a2
            th1, th2, th3 = (0.0, 0.0, atan2(M10, M00)) if M22 > 0 else (0.0, pi, atan2(M10, -M00))
            th1m, th2m, th3m = th1, th2, th3
        else:
            th2 = atan2(s2, M22)  # Eq. 18, s2 > 0
            th1 = atan2(M12, M02)  # Eq. 22-24
            th3 = atan2(M21, -M20)  # Eq. 19-21
            th1m, th2m, th3m = _flip(th1), -th2, _flip(th3)  # the s2 < 0 branch
        th5f = _flip(th5)
        rows[i5] = [th1, th2, th3, th4, th5, th6]
        rows[i5 + 1] = [th1m, th2m, th3m, th4, th5, th6]
        j = 6 - i5  # partner with both s4 and c5 flipped: branch 6 for 0, 4 for 2
        if s2 < SINGULAR_TOL:
            rows[j] = [th1, th2, _flip(th3), -th4, th5f, th6]
            rows[j + 1] = list(rows[j])
        else:
            rows[j] = [th1, th2, _flip(th3), -th4, th5f, th6]
            rows[j + 1] = [th1m, th2m, th3, -th4, th5f, th6]
    return rows


def ik_all_batch(Ts: ArrayLike, LA: float, LF: float, LE: float) -> FloatArray:
    """:func:`ik_all` vectorised over poses: ``(N, 4, 4) -> (N, 8, 6)``, no Python loop over poses.

    Poses with no real solution give NaN rows. Same algebra and branch order as :func:`ik_rows`.

    >>> from itech_arm.model import load_description
    >>> from itech_arm.kinematics.forward import fk
    >>> d = load_description()
    >>> q = np.random.default_rng(0).uniform(0.3, 1.2, size=(5, 6))
    >>> Q = ik_all_batch(fk(d.dh, d.tool_transform(), q), d.LA, d.LF, d.LE)
    >>> Q.shape
    (5, 8, 6)
    """
    A = np.asarray(Ts, dtype=np.float64)
    if A.ndim != 3 or A.shape[1:] != (4, 4):
        raise ValueError(f"poses must have shape (N, 4, 4), got {A.shape}")
    N = A.shape[0]
    out = np.empty((8, 6, N))
    # Work in chunks that stay in cache; within a chunk, one contiguous row per matrix entry. The result is
    # laid out branch-major and returned as an (N, 8, 6) view.
    for k in range(0, N, _CHUNK):
        C = np.ascontiguousarray(A[k : k + _CHUNK].reshape(-1, 16).T)
        _ik_columns(C, LA, LF, LE, k, out[:, :, k : k + _CHUNK])
    return np.asarray(out.transpose(2, 0, 1), dtype=np.float64)


_CHUNK = 2048


def _ik_columns(C: FloatArray, LA: float, LF: float, LE: float, offset: int, out: FloatArray) -> None:
    """Batch IK on a chunk given as ``(16, n)`` matrix entries, written into ``out`` ``(8, 6, n)``."""
    if not np.isfinite(C).all():
        raise ValueError(f"pose {offset + int(np.argmin(np.isfinite(C).all(axis=0)))} contains NaN or infinite values")
    r00, r01, r02, P0, r10, r11, r12, P1, r20, r21, r22, P2 = C[:12]
    tol = _ROT_TOL
    bad = np.abs(r00 * r00 + r10 * r10 + r20 * r20 - 1.0) > tol
    bad |= np.abs(r01 * r01 + r11 * r11 + r21 * r21 - 1.0) > tol
    bad |= np.abs(r00 * r01 + r10 * r11 + r20 * r21) > tol
    bad |= np.abs(r10 * r21 - r20 * r11 - r02) > tol
    bad |= np.abs(r20 * r01 - r00 * r21 - r12) > tol
    bad |= np.abs(r00 * r11 - r10 * r01 - r22) > tol
    bad |= (C[12] != 0.0) | (C[13] != 0.0) | (C[14] != 0.0) | (C[15] != 1.0)
    if bad.any():
        raise ValueError(f"pose {offset + int(np.argmax(bad))} is not a homogeneous transform with a rotation block")
    px = r00 * P0 + r10 * P1 + r20 * P2
    yy = r01 * P0 + r11 * P1 + r21 * P2 + LE
    pz = r02 * P0 + r12 * P1 + r22 * P2
    rho2 = px * px + yy * yy
    C4 = (rho2 + pz * pz - (LA * LA + LF * LF)) / (2.0 * LA * LF)
    ok = np.abs(C4) <= 1.0 + _SLACK
    np.clip(C4, -1.0, 1.0, out=C4)
    s4 = np.sqrt(1.0 - C4 * C4)
    sing4 = s4 < SINGULAR_TOL
    if sing4.any():
        s4[sing4] = 0.0
        C4[sing4] = np.where(C4[sing4] > 0.0, 1.0, -1.0)
    th4 = np.arctan2(s4, C4)
    nth4 = -th4
    with np.errstate(divide="ignore", invalid="ignore"):
        S5 = pz / (LA * s4)
    if sing4.any():
        S5[sing4] = 0.0
    with np.errstate(divide="ignore"):
        ok &= np.abs(S5) <= 1.0 + _SLACK + 1e-15 / (s4 * s4)
    np.clip(S5, -1.0, 1.0, out=S5)
    c5abs = np.sqrt(1.0 - S5 * S5)
    B = -(LA * C4 + LF)
    rho = np.sqrt(rho2)
    for i5, sg in ((0, 1.0), (2, -1.0)):
        c5 = c5abs if sg > 0 else -c5abs
        th5 = np.arctan2(S5, c5)
        Acs = (-LA * sg) * s4 * c5abs
        den = rho * np.sqrt(Acs * Acs + B * B)
        free6 = den < 1e-300
        if free6.any():
            den[free6] = np.inf  # theta6 free: c6 = s6 = 0 here, fixed to (1, 0) below
        c6 = (Acs * px + B * yy) / den
        s6 = (B * px - Acs * yy) / den
        if free6.any():
            c6[free6] = 1.0
        th6 = np.arctan2(s6, c6)
        th6 += (th6 < 0.0) * TWO_PI  # the paper's wtopi, into [0, 2 pi)
        th6 -= (th6 >= TWO_PI) * TWO_PI
        s4c5 = s4 * c5
        C4c5 = C4 * c5
        a0 = C4c5 * c6 - s4 * s6
        a1 = -C4c5 * s6 - s4 * c6
        a2 = -C4 * S5
        c0 = -s4c5 * c6 - C4 * s6
        c1 = s4c5 * s6 - C4 * c6
        c2 = s4 * S5
        M02 = r00 * c0 + r01 * c1 + r02 * c2
        M12 = r10 * c0 + r11 * c1 + r12 * c2
        M22 = r20 * c0 + r21 * c1 + r22 * c2
        np.clip(M22, -1.0, 1.0, out=M22)
        M20 = r20 * a0 + r21 * a1 + r22 * a2
        M21 = (r20 * c6 - r21 * s6) * S5 + r22 * c5
        s2 = np.sqrt(1.0 - M22 * M22)
        th2 = np.arctan2(s2, M22)
        th1 = np.arctan2(M12, M02)
        th3 = np.arctan2(M21, -M20)
        th1m, th3m, th5f = _flip_arr(th1), _flip_arr(th3), _flip_arr(th5)
        th3f = th3m
        th2m = -th2
        sing2 = s2 < SINGULAR_TOL
        th3fm = th3
        if sing2.any():
            # Shoulder singular: theta1 = 0 and theta3 carries theta1 +- theta3; both s2 branches coincide.
            M00 = r00 * a0 + r01 * a1 + r02 * a2
            M10 = r10 * a0 + r11 * a1 + r12 * a2
            t3 = np.where(M22 > 0, np.arctan2(M10, M00), np.arctan2(M10, -M00))[sing2]
            th1[sing2] = 0.0
            th2[sing2] = np.where(M22[sing2] > 0, 0.0, math.pi)
            th3[sing2] = t3
            th1m[sing2] = 0.0
            th2m[sing2] = th2[sing2]
            th3f = th3m.copy()
            th3m[sing2] = t3
            th3fm = th3.copy()
            th3f[sing2] = _flip_arr(t3)
            th3fm[sing2] = th3f[sing2]
        j = 6 - i5
        for b, cols in (
            (i5, (th1, th2, th3, th4, th5, th6)),
            (i5 + 1, (th1m, th2m, th3m, th4, th5, th6)),
            (j, (th1, th2, th3f, nth4, th5f, th6)),
            (j + 1, (th1m, th2m, th3fm, nth4, th5f, th6)),
        ):
            row = out[b]
            for k, col in enumerate(cols):
                row[k] = col
    if not ok.all():
        out[:, :, ~ok] = np.nan


def _flip_arr(x: FloatArray) -> FloatArray:
    """Vectorised :func:`_flip`."""
    y = x - math.pi
    y += (x <= 0.0) * TWO_PI
    return y


def branch_of(q: ArrayLike) -> int:
    """The branch index of a configuration: ``4 [sin q4 < 0] + 2 [cos q5 < 0] + [sin q2 < 0]``.

    >>> branch_of([0.0, 1.0, 0.0, -1.0, 0.0, 0.0])
    4
    """
    qa = np.asarray(q, dtype=np.float64)
    return int(4 * (math.sin(qa[3]) < 0) + 2 * (math.cos(qa[4]) < 0) + (math.sin(qa[1]) < 0))


@dataclass(frozen=True)
class LimitViolation:
    """A joint outside its limits: index (0-based), name, the value and the limits (rad), and ``excess`` (rad),
    how far past the nearer limit it is: positive above ``upper``, negative below ``lower``."""

    joint: int
    name: str
    value: float
    lower: float
    upper: float
    excess: float

    def __str__(self) -> str:
        side = "above" if self.excess > 0 else "below"
        bound = self.upper if self.excess > 0 else self.lower
        return (
            f"{self.name} at {self.value:.4f} rad is {abs(self.excess):.4f} rad {side} its limit {bound:.4f} rad "
            f"(limits [{self.lower:.4f}, {self.upper:.4f}])"
        )


def limit_violations(
    q: ArrayLike, lower: ArrayLike, upper: ArrayLike, names: tuple[str, ...] | None = None, tol: float = 0.0
) -> list[LimitViolation]:
    """The joints of ``q`` (rad) outside ``[lower - tol, upper + tol]``, in joint order (empty when all fit).
    Angles are taken as given, not wrapped by 2 pi: a joint's coordinate is what its encoder and its limits use.

    >>> [str(v) for v in limit_violations([0.0, 3.0], [-1.0, -1.0], [1.0, 2.5], ("a", "b"))]
    ['b at 3.0000 rad is 0.5000 rad above its limit 2.5000 rad (limits [-1.0000, 2.5000])']
    """
    qa, lo, hi = (np.asarray(x, dtype=np.float64) for x in (q, lower, upper))
    out = []
    for j in range(len(qa)):
        x = float(qa[j])
        if x > hi[j] + tol or x < lo[j] - tol:
            excess = x - float(hi[j]) if x > hi[j] else x - float(lo[j])
            name = names[j] if names else f"joint {j + 1}"
            out.append(LimitViolation(j, name, x, float(lo[j]), float(hi[j]), excess))
    return out


def wrap_into_limits(Q: ArrayLike, lower: ArrayLike, upper: ArrayLike, tol: float = 1e-9) -> FloatArray:
    """Shift each angle by a multiple of 2 pi into ``[lower, upper]`` (the paper's wtopi, generalised).

    Angles that fit nowhere in their joint's range become NaN. Works on any array ending in 6 joints.

    >>> round(float(wrap_into_limits([0.0, 0.0, 0.0, 0.0, 0.0, 6.0], [-1] * 6, [1] * 6)[5]), 6)
    -0.283185
    """
    q = np.asarray(Q, dtype=np.float64)
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    w = lo + np.mod(q - lo + tol, TWO_PI) - tol
    return np.asarray(np.where(w <= hi + tol, w, np.nan), dtype=np.float64)


def select(
    Q: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    q_near: FloatArray,
    names: tuple[str, ...] | None = None,
    LA: float = 0.0,
    LF: float = 0.0,
    reach: float | None = None,
) -> FloatArray:
    """The paper's choice among the branches ``Q (8, 6)``: keep those within the joint limits, take the one
    with the least joint motion ``sum |q - q_near|`` (rad). Raises :class:`UnreachableError` saying why.
    """
    if np.isnan(Q).all():
        if reach is not None:
            raise UnreachableError(
                "out_of_reach",
                f"out of reach: the shoulder centre is {reach:.4f} m from the wrist point, "
                f"the arm spans {abs(LA - LF):.4f} to {LA + LF:.4f} m",
            )
        raise UnreachableError("out_of_reach", "out of reach: no branch has a real solution")
    valid = np.asarray(~np.isnan(Q).any(axis=1))
    W = wrap_into_limits(Q, lower, upper)
    inside = ~np.isnan(W).any(axis=1)
    s2 = np.asarray(np.abs(np.sin(Q[:, 1])))
    s4 = np.asarray(np.abs(np.sin(Q[:, 3])))
    singular = np.asarray((s2 < 1e-7) | (s4 < 1e-7))
    ok = inside & ~singular
    if not ok.any():
        sb = valid & singular
        if sb.any():  # the pose lies on a singular surface: that is the reason, whatever limits it also breaks
            shoulder = bool((s2[sb] < 1e-7).any())
            which = "shoulder (theta2 = 0 or pi)" if shoulder else "elbow (theta4 = 0 or pi)"
            k = 1 if shoulder else 3
            vals = Q[sb, k]
            extra = ""
            if not ((vals >= lower[k]) & (vals <= upper[k])).any():
                kname = names[k] if names else f"joint {k + 1}"
                extra = (
                    f"; {kname}'s limits [{float(lower[k]):.4f}, {float(upper[k]):.4f}] rad keep it out "
                    f"(theta{k + 1} = {float(vals[0]):.4f} rad)"
                )
            raise UnreachableError(
                "singular", f"singular: the pose needs the {which}; solutions form a continuum{extra}"
            )
        # Report the branch closest to fitting: the smallest total violation.
        viol = np.where(valid[:, None], np.maximum(lower - Q, 0) + np.maximum(Q - upper, 0), np.inf)
        # angles may wrap: measure the violation after the best 2 pi shift
        Qw = lower + np.mod(Q - lower, TWO_PI)
        viol = np.minimum(viol, np.where(valid[:, None], np.maximum(Qw - upper, 0), np.inf))
        b = int(np.argmin(viol.sum(axis=1)))
        j = int(np.argmax(viol[b]))
        jname = names[j] if names else f"joint {j + 1}"
        raise UnreachableError(
            "joint_limits",
            f"reachable only outside the joint limits: the nearest branch needs {jname} at "
            f"{float(Q[b, j]):.4f} rad, limits [{float(lower[j]):.4f}, {float(upper[j]):.4f}]",
        )
    cost = np.where(ok, np.abs(W - q_near).sum(axis=1), np.inf)
    return np.asarray(W[int(np.argmin(cost))], dtype=np.float64)
