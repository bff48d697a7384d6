"""Arrays a compiled kernel finds by address: what a control tick passes its kernels instead of its own buffers.

From Python every array argument of a compiled call costs its unboxing (numba wraps each in a record of its
own, allocated and freed per call: about 0.06 us an array here, more between two physics steps). The arrays a
controller owns never change (its parameters, its buffer, its saturation counts, its reference's samples, the
views of its Pinocchio data), so a tick passes them as one address: :class:`Block` packs ``[address, size]`` of
each, keeps them alive, and the kernel takes them back with :func:`floats`, :func:`ints`, :func:`rows` and
:func:`fmatrix` (``itech_arm.sim.stepping`` finds MuJoCo's arrays the same way). Only what changes every tick
(the measured state, Pinocchio's results) goes as arrays.

>>> import numpy as np
>>> from itech_arm.compiled import kernel
>>> @kernel
... def total(address):
...     b = block_at(address, 2)
...     return floats(b, 0).sum() + rows(b, 1, 3).sum()
>>> blk = Block(np.arange(4.0), np.ones((2, 3)))
>>> float(total(blk.address))
12.0
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np
from numba import config, types
from numba.extending import intrinsic, register_jitable
from numba.np.numpy_support import carray, farray
from numpy.typing import NDArray


def _pointer_to(dtype: Any) -> Any:
    def typer(typingctx: Any, address: Any) -> Any:
        pointer = types.CPointer(dtype)  # type: ignore[no-untyped-call]

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            return builder.inttoptr(args[0], context.get_value_type(pointer))

        return pointer(types.intp), codegen

    return intrinsic(typer)


def _ctypes_pointer(ctype: Any) -> Any:
    def pointer(address: int) -> Any:
        return ctypes.cast(int(address), ctypes.POINTER(ctype))

    return pointer


# ``float_at(address)``, ``int_at(address)``: a float64 or int64 pointer from an address (an int), for
# ``numba.carray``; when the kernels run as plain Python (NUMBA_DISABLE_JIT=1), the same pointers through ctypes.
_PLAIN = bool(getattr(config, "DISABLE_JIT", False))
float_at: Any = _ctypes_pointer(ctypes.c_double) if _PLAIN else _pointer_to(types.float64)
int_at: Any = _ctypes_pointer(ctypes.c_int64) if _PLAIN else _pointer_to(types.int64)


@register_jitable
def block_at(address: int, n: int) -> Any:
    """The :class:`Block` of ``n`` arrays at ``address``: ``[address, size]`` per array."""
    return carray(int_at(address), 2 * n)


@register_jitable
def floats(block: Any, i: int) -> Any:
    """The block's ``i``-th array as a 1-D float64 array (all of its elements)."""
    return carray(float_at(block[2 * i]), block[2 * i + 1])


@register_jitable
def ints(block: Any, i: int) -> Any:
    """The block's ``i``-th array as a 1-D int64 array."""
    return carray(int_at(block[2 * i]), block[2 * i + 1])


@register_jitable
def rows(block: Any, i: int, width: int) -> Any:
    """The block's ``i``-th array as a C-ordered float64 matrix of ``width`` columns."""
    return carray(float_at(block[2 * i]), (block[2 * i + 1] // width, width))


@register_jitable
def fmatrix(block: Any, i: int, width: int) -> Any:
    """The block's ``i``-th array as a Fortran-ordered float64 matrix of ``width`` columns (Pinocchio's
    rotations)."""
    return farray(float_at(block[2 * i]), (block[2 * i + 1] // width, width))


class Block:
    """``[address, size]`` of each of ``arrays`` (contiguous, float64 or int64: C order, or Fortran order for a
    matrix that :func:`fmatrix` reads), as one int64 array at :attr:`address`; the arrays are kept alive with it.
    The kernel that reads the block must know its order and types; a block is only ever built by the code that
    reads it."""

    def __init__(self, *arrays: NDArray[Any]) -> None:
        for a in arrays:
            if type(a) is not np.ndarray or a.dtype not in (np.float64, np.int64):
                raise TypeError(f"a block holds float64 or int64 arrays, got {type(a).__name__} {a!r}")
            if not (a.flags.c_contiguous or a.flags.f_contiguous):
                raise ValueError("a block holds contiguous arrays")
        self.arrays = arrays
        self.block = np.array([x for a in arrays for x in (a.ctypes.data, a.size)], dtype=np.int64)
        self.address = int(self.block.ctypes.data)
