"""Input checks shared by every layer: six joint values, finite, as float64 arrays, and numbers within their
allowed range (:class:`Range`, from :mod:`itech_arm.bounds`, which needs no numpy), with one-line errors."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from itech_arm.bounds import Range

if TYPE_CHECKING:  # the types only: numpy.typing is not loaded at run time (start-up, bench/bench_startup.py)
    from numpy.typing import ArrayLike, NDArray

    FloatArray = NDArray[np.float64]

__all__ = ["F64", "SHAPE6", "Range", "checked", "joint_vector"]

F64 = np.dtype(np.float64)
SHAPE6 = (6,)


def joint_vector(x: ArrayLike, name: str = "q") -> FloatArray:
    """``x`` as a float array of 6 finite joint values, or a ValueError naming the problem.

    Fast path for float64 arrays of shape (6,): the sum of the values is finite unless one is NaN or infinite
    (or they overflow, which the exact test then clears).

    >>> joint_vector([0, 1, 2, 3, 4, 5]).tolist()
    [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    >>> joint_vector([0.0] * 5, "qd")
    Traceback (most recent call last):
    ...
    ValueError: qd must have 6 joint values, got shape (5,)
    """
    if type(x) is np.ndarray and x.dtype is F64 and x.shape == SHAPE6:
        a, b, c, d, e, f = x.tolist()
        s = a + b + c + d + e + f
        if s - s == 0.0:  # 0.0 for every finite sum; NaN if a value is NaN or infinite
            return x
    return checked(x, name)


def checked(x: ArrayLike, name: str) -> FloatArray:
    """The general path of :func:`joint_vector`: convert, then check the shape and every value."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be 6 numbers") from None
    if a.shape != SHAPE6:
        raise ValueError(f"{name} must have 6 joint values, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or infinite values")
    return a
