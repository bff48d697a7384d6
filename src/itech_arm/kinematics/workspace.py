"""The reachable workspace of the tool point within the joint limits, sampled, and its manipulability.

The workspace is estimated on a grid of cubic voxels: configurations drawn uniformly within the joint limits
mark the voxels their tool points (Eq. 1-4) fall in; then, round after round, each configuration that found a
new voxel spawns a few random neighbours in joint space (clipped to the limits), until no new voxel turns up.
Uniform joint-space samples alone fill the grid slowly, because the tool points bunch up where the Jacobian is
small: 4 million of them still miss 2% of the 2 cm voxels and 11% of the 1 cm ones. The flood from the frontier
finds those with about a million more. Every marked voxel holds a reachable tool point, so the marked set never
overstates the sampled reach; self-collision and the torso are not modelled.

Volumes: ``outer`` counts every marked voxel, ``inner`` only those whose six face neighbours are marked too;
the true volume lies between, and their mean is the estimate. For this arm the mean is 0.901, 0.892 and
0.891 m^3 at 4, 2 and 1 cm voxels (the bounds close from 0.82-0.99 to 0.87-0.91); on a ball, a voxel of 4% of
the radius puts it 4% high.

Manipulability is Yoshikawa's ``sqrt(det(J J^T))``, which for the square Jacobian is ``|det J|`` (m^3 with
``[v; omega]`` rows), in closed form by Eq. 25: ``LA^2 LF |sin theta2| sin^2 theta4 |cos theta5|``. It depends
on theta2, theta4 and theta5 only; its singular surfaces are theta2 = 0 or pi (shoulder), theta4 = 0 or pi
(elbow) and theta5 = +-pi/2 (wrist).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from itech_arm.kinematics.jacobian import det_jacobian
from itech_arm.model.description import DHRow

FloatArray = NDArray[np.float64]


def sample_configurations(lower: ArrayLike, upper: ArrayLike, n: int, seed: int = 0) -> FloatArray:
    """``n`` configurations (rad), uniform within ``[lower, upper]`` per joint, ``(n, 6)``."""
    if not (isinstance(n, int) and n > 0):
        raise ValueError(f"the number of samples must be a positive integer, got {n!r}")
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, lo.shape[0]))


def tool_points(dh: Sequence[DHRow], T_tool: FloatArray, Q: ArrayLike) -> FloatArray:
    """Tool-point positions (m, frame 0) of configurations ``Q (n, 6)``, ``(n, 3)``: Eq. 1-4 evaluated on the
    columns of the rotation only (about 30 times faster than the full frames of :func:`fk_frames`).

    Per link, ``p_i = p_{i-1} + a x_{i-1} + d z_i`` and ``R_i = R_{i-1} Rot_x(alpha) Rot_z(theta_i)`` (columns
    x, y, z); then ``P = p_6 + R_6 t`` with t the translation of ``T_E^6`` (Eq. 3-4).

    >>> from itech_arm.model import load_description
    >>> d = load_description()
    >>> np.round(tool_points(d.dh, d.tool_transform(), np.zeros((1, 6))), 5) + 0.0
    array([[0.     , 0.     , 0.60531]])
    """
    Qa = np.asarray(Q, dtype=np.float64)
    if Qa.ndim != 2 or Qa.shape[1] != len(dh):
        raise ValueError(f"configurations must have shape (n, {len(dh)}), got {Qa.shape}")
    n = Qa.shape[0]
    X, Y, Z = (np.tile(e, (n, 1)) for e in np.eye(3))
    p = np.zeros((n, 3))
    for i, row in enumerate(dh):
        ca, sa = math.cos(row.alpha), math.sin(row.alpha)
        p = p + row.a * X
        Y, Z = ca * Y + sa * Z, ca * Z - sa * Y  # Rot_x(alpha)
        p = p + row.d * Z
        c, s = np.cos(Qa[:, i : i + 1]), np.sin(Qa[:, i : i + 1])
        X, Y = c * X + s * Y, c * Y - s * X  # Rot_z(theta_i)
    t = T_tool[:3, 3]
    return np.asarray(p + t[0] * X + t[1] * Y + t[2] * Z, dtype=np.float64)


def grid_volumes(occupied: NDArray[np.bool_], voxel: float) -> tuple[float, float]:
    """``(inner, outer)`` volumes (m^3) of a voxel set: the voxels whose six face neighbours are all in the set,
    and all of them. Their mean estimates the volume of the set the voxels sample.

    >>> g = np.zeros((12, 12, 12), dtype=bool)
    >>> g[1:11, 1:11, 1:11] = True  # a cube of 10 x 10 x 10 voxels
    >>> grid_volumes(g, 0.1)  # 8 x 8 x 8 interior voxels; 1000 in all
    (0.512, 1.0)
    """
    if not (math.isfinite(voxel) and voxel > 0):
        raise ValueError(f"voxel size must be a positive length in m, got {voxel!r}")
    g = np.pad(np.asarray(occupied, dtype=bool), 1)
    inner = g[1:-1, 1:-1, 1:-1].copy()
    for axis in range(3):
        for shift in (-1, 1):
            inner &= np.roll(g, shift, axis=axis)[1:-1, 1:-1, 1:-1]
    v3 = voxel**3
    return float(inner.sum() * v3), float(g.sum() * v3)


@dataclass(frozen=True)
class Workspace:
    """A sampled workspace: the voxel grid (``occupied``, edge ``voxel`` m, corner ``origin`` m in frame 0),
    the evaluated configurations' count and rounds, the tool points' bounding box (m, frame 0) and largest
    distance from the shoulder centre, and the initial uniform sample ``q``/``points`` (for plots)."""

    voxel: float
    origin: FloatArray
    occupied: NDArray[np.bool_]
    evaluations: int
    rounds: int
    bbox_min: FloatArray
    bbox_max: FloatArray
    reach_max: float
    q: FloatArray
    points: FloatArray

    @property
    def volumes(self) -> tuple[float, float]:
        """``(inner, outer)``, see :func:`grid_volumes`."""
        return grid_volumes(self.occupied, self.voxel)

    @property
    def volume(self) -> float:
        """The volume estimate (m^3): the mean of the inner and outer volumes."""
        inner, outer = self.volumes
        return 0.5 * (inner + outer)


def reachable_workspace(
    dh: Sequence[DHRow],
    T_tool: FloatArray,
    lower: ArrayLike,
    upper: ArrayLike,
    *,
    voxel: float = 0.02,
    samples: int = 500_000,
    seed: int = 0,
    sigma: float = 0.05,
    spawn: int = 8,
    max_rounds: int = 500,
    progress: Callable[[int, int], object] | None = None,
) -> Workspace:
    """Sample the tool point's reachable workspace on a voxel grid (see the module docstring).

    Args:
        dh, T_tool: the chain (Table 1) and ``T_E^6`` (Eq. 3).
        lower, upper: joint limits (rad).
        voxel: voxel edge (m).
        samples: uniform configurations to start with.
        seed: random seed.
        sigma: standard deviation (rad) of the joint-space steps that spawn neighbours.
        spawn: neighbours per configuration that found a new voxel.
        max_rounds: a bound on the rounds of spawning.
        progress: called as ``progress(round, new voxels)`` after each round.
    """
    if not (math.isfinite(voxel) and voxel > 0):
        raise ValueError(f"voxel size must be a positive length in m, got {voxel!r}")
    if not (math.isfinite(sigma) and sigma > 0) or spawn < 1 or max_rounds < 0:
        raise ValueError("sigma must be positive and spawn at least 1")
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    rng = np.random.default_rng(seed)
    reach = sum(abs(r.a) + abs(r.d) for r in dh) + float(np.linalg.norm(T_tool[:3, 3]))
    nb = math.ceil(2 * reach / voxel) + 2
    if nb**3 > 200_000_000:
        raise ValueError(f"voxel {voxel} m is too fine for a {2 * reach:.2f} m grid ({nb}^3 voxels)")
    origin = np.full(3, -reach - voxel)
    grid = np.zeros((nb, nb, nb), dtype=bool)
    bmin, bmax, rmax = np.full(3, np.inf), np.full(3, -np.inf), np.zeros(1)

    def mark(Q: FloatArray) -> tuple[FloatArray, FloatArray]:
        P = tool_points(dh, T_tool, Q)
        np.minimum(bmin, P.min(axis=0), out=bmin)
        np.maximum(bmax, P.max(axis=0), out=bmax)
        np.maximum(rmax, np.sqrt((P * P).sum(axis=1)).max(), out=rmax)
        lin = np.ravel_multi_index(np.floor((P - origin) / voxel).astype(np.int64).T, grid.shape)
        u, first = np.unique(lin, return_index=True)
        new = ~grid.flat[u]
        grid.flat[u[new]] = True
        return Q[first[new]], P

    Q0 = sample_configurations(lo, hi, samples, seed)
    seeds, P0 = mark(Q0)
    evaluations, rounds = samples, 0
    while len(seeds) and rounds < max_rounds:
        Qn = np.clip(
            np.repeat(seeds, spawn, axis=0) + rng.normal(0.0, sigma, (len(seeds) * spawn, lo.shape[0])), lo, hi
        )
        evaluations += len(Qn)
        rounds += 1
        seeds, _ = mark(Qn)
        if progress is not None:
            progress(rounds, len(seeds))
    return Workspace(
        voxel=voxel,
        origin=origin,
        occupied=grid,
        evaluations=evaluations,
        rounds=rounds,
        bbox_min=bmin,
        bbox_max=bmax,
        reach_max=float(rmax[0]),
        q=Q0,
        points=P0,
    )


def manipulability(Q: ArrayLike, LA: float, LF: float) -> FloatArray:
    """``|det J|`` (Eq. 25) for configurations ``Q (..., 6)``: ``LA^2 LF |sin theta2| sin^2 theta4 |cos theta5|``.

    >>> round(float(manipulability([0, np.pi / 2, 0, np.pi / 2, 0, 0], 0.24, 0.199)), 6)  # its maximum LA^2 LF
    0.011462
    """
    return np.asarray(np.abs(det_jacobian(Q, LA, LF)), dtype=np.float64)
