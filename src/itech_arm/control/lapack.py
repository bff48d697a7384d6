"""A 6x6 linear solve from compiled kernels without allocating: LAPACK's ``gesv``, called as numba's
``np.linalg.solve`` calls it, on the caller's scratch space.

numba's ``np.linalg.solve`` copies the matrix into Fortran order and the right-hand side into a new array,
allocates the pivots, calls LAPACK's ``gesv`` (``numba_xgesv``: scipy's, as numpy's solve calls its own: the same
results to the last bit, ``docs/speed.md``) and returns a new array; a control tick that solves twice allocates
eight arrays for it (about 0.1 us each between two physics steps). :func:`solve6` makes the same call, with the
same arguments, into arrays its caller owns: the same bits, nothing allocated. Where numba's raises
``LinAlgError`` (a matrix or right-hand side that is not finite, a singular matrix) it writes the reason into
``status`` instead (:data:`NOT_FINITE`, :data:`SINGULAR`; a C callback cannot raise): the caller raises
:func:`error` for it. Under ``NUMBA_DISABLE_JIT=1``, ``np.linalg.solve``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import config, types
from numba.extending import intrinsic
from numba.np.linalg import _LAPACK, F_INT_nbtype
from numpy.typing import NDArray

from itech_arm.compiled import kernel

FloatArray = NDArray[np.float64]
N = 6
SCRATCH = N * N + 4  # floats: the matrix in Fortran order, then room for the pivots (6 Fortran integers)
NOT_FINITE, SINGULAR = 1.0, 2.0  # what status[0] says when the solve did not succeed (numba's LinAlgError)
_PLAIN = bool(getattr(config, "DISABLE_JIT", False))


def _pivots_typer(typingctx: Any, address: Any) -> Any:  # pragma: no cover  (runs in numba's compiler)
    pointer = types.CPointer(F_INT_nbtype)  # type: ignore[no-untyped-call]

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], context.get_value_type(pointer))

    return pointer(types.intp), codegen


_pivots: Any = intrinsic(_pivots_typer)
_xgesv: Any = _LAPACK().numba_xgesv(types.float64)  # type: ignore[no-untyped-call]


@kernel
def _solve6(J: FloatArray, b: FloatArray, x: FloatArray, scratch: FloatArray, status: FloatArray) -> None:
    a = scratch[: N * N]
    for i in range(N):  # (numba's _check_finite_matrix: the matrix first, then the right-hand side)
        for j in range(N):
            if not np.isfinite(J[i, j]):
                status[0] = NOT_FINITE
                return
    for i in range(N):
        if not np.isfinite(b[i]):
            status[0] = NOT_FINITE
            return
    for j in range(N):  # (_copy_to_fortran_order)
        for i in range(N):
            a[j * N + i] = J[i, j]
    for i in range(N):
        x[i] = b[i]
    r = _xgesv(ord("d"), N, 1, a.ctypes, N, _pivots(scratch.ctypes.data + 8 * N * N), x.ctypes, N)
    if r != 0:
        status[0] = SINGULAR


def _solve6_plain(J: FloatArray, b: FloatArray, x: FloatArray, scratch: FloatArray, status: FloatArray) -> None:
    try:
        x[:] = np.linalg.solve(J, b)
    except np.linalg.LinAlgError as e:
        status[0] = SINGULAR if "singular" in str(e) else NOT_FINITE


solve6: Any = _solve6_plain if _PLAIN else _solve6
"""``solve6(J, b, x, scratch, status)``: ``x = J^-1 b`` for a 6x6 ``J`` (any layout) and ``b`` (6,) into ``x`` (6,
contiguous, not ``b``), ``scratch`` (:data:`SCRATCH` contiguous floats) its working space; bit for bit numba's
``np.linalg.solve(J, b)``. Where that raises, ``status[0]`` is set (:data:`NOT_FINITE`, :data:`SINGULAR`) and ``x``
is left as it was or undefined."""


def error(status: float) -> np.linalg.LinAlgError:
    """The error numba's ``np.linalg.solve`` raises for what :func:`solve6` wrote into its status."""
    if status == NOT_FINITE:
        return np.linalg.LinAlgError("Array must not contain infs or NaNs.")
    return np.linalg.LinAlgError("Matrix is singular to machine precision.")
