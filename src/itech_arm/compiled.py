"""Compiled per-tick algebra: numba's ``njit`` with the project's settings, typed for mypy.

A control tick is a few dozen multiply-adds on 6-vectors and 3x3 matrices. From Python every numpy call on
arrays that small costs more than its arithmetic (0.5-2 us each, measured in docs/speed.md), so a controller
written as numpy expressions spends its tick in call overhead. A :func:`kernel` does one tick's algebra in one
compiled call: plain loops over scalars, with the equation numbers of the Python it replaces. Every kernel has a
test against that plain numpy version, to 1e-12.

Settings: ``cache=True`` (compiled once per machine into ``__pycache__``, or numba's user-wide cache where the
package is read-only, and loaded by every later process), no ``fastmath`` (IEEE arithmetic in source order, so
kernel and plain version agree to rounding), ``error_model="numpy"`` (a division by zero gives inf or NaN, as
numpy does, instead of raising). The first compiled call of a process pays numba's start-up (about 1 s here,
once); ``NUMBA_DISABLE_JIT=1`` runs every kernel as the plain Python it is written in. (A kernel defined
interactively, outside a file, is compiled without the cache.)

The cache is per source file: a cached kernel is compiled again when its own file changes, but not when a kernel
or a module constant of another file that it calls or reads changes (numba's documented limitation; measured
here: a changed callee in another file left its caller running the old code, and the kernel-against-numpy test
still passing). So a kernel's callees sit in its own file where they can (:mod:`itech_arm.sim.stepping` keeps
the sensing stage beside the physics that calls it). Where a kernel calls into another file (the controllers'
kernels call :mod:`itech_arm.control.actuation`'s, :mod:`itech_arm.control.task_space`'s,
:mod:`itech_arm.control.compensation`'s and :mod:`itech_arm.addressed`'s, Eq. 28's native tick
:mod:`itech_arm.dynamics.native.call`'s), delete the cache after editing the callee
(``find src -name '*.nbi' -delete``), and after a pull or a merge that changes only a callee's file; a fresh
clone or a reinstall compiles anew.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray

F = TypeVar("F", bound=Callable[..., Any])


def kernel(f: F) -> F:
    """``f`` compiled by numba (nopython, cached); called like ``f`` with the same arrays and numbers.

    >>> import numpy as np
    >>> @kernel
    ... def dot6(a, b):
    ...     s = 0.0
    ...     for i in range(6):
    ...         s += a[i] * b[i]
    ...     return s
    >>> dot6(np.arange(6.0), np.ones(6))
    15.0
    """
    import numba

    from_a_file = not f.__code__.co_filename.startswith("<")  # a doctest or a console has nowhere to cache
    return cast(F, numba.njit(cache=from_a_file, error_model="numpy")(f))


def entry(f: F, *argtypes: Any) -> F:
    """The compiled code of kernel ``f`` for arguments of exactly the numba types ``argtypes``, called without
    numba's per-call dispatch (typing every argument and choosing an overload: about 0.1 us an array on this
    machine, Python run between two physics steps). Compiled, or loaded from the cache, on the process's first
    call for these types; later calls give the same code at once (a controller's first tick asks for a dozen).

    Nothing is checked when it is called: an argument of another type is read as if it had the given one. So
    only for arguments whose types the caller owns (buffers it allocated) or has checked: ``SimRobot.tick``
    checks the command once per command object, the controllers the state's arrays once per array object
    (:func:`vector`). Under ``NUMBA_DISABLE_JIT=1``, ``f`` itself.

    >>> import numpy as np
    >>> from numba import types
    >>> @kernel
    ... def total(a):
    ...     s = 0.0
    ...     for x in a:
    ...         s += x
    ...     return s
    >>> summed = entry(total, types.Array(types.float64, 1, "A"))
    >>> float(summed(np.arange(6.0))), float(summed(np.arange(12.0)[::2]))  # (layout "A": strided views too)
    (15.0, 30.0)
    """
    compile_ = getattr(f, "compile", None)
    if compile_ is None:  # NUMBA_DISABLE_JIT: the plain function
        return f
    key = (f, tuple(argtypes))
    found = _ENTRIES.get(key)
    if found is None:  # (numba's lookup of a compiled signature: about 40 us, paid at every controller's first tick)
        found = _ENTRIES[key] = compile_(key[1])
    return cast(F, found)


_ENTRIES: dict[tuple[Any, tuple[Any, ...]], Any] = {}  # entry's compiled code, per kernel and argument types


_F64 = np.dtype(np.float64)


def vector(x: Any) -> NDArray[np.float64]:
    """``x`` as an argument of a kernel's :func:`entry` typed for a 1-D float64 array of any layout
    (:func:`array`): ``x`` itself if it is one (the common case: a backend's own buffers), else a float64 copy.
    ValueError unless it is 1-D.

    >>> a = np.zeros(6)
    >>> vector(a) is a, vector([1, 2]).dtype.name
    (True, 'float64')
    """
    if type(x) is np.ndarray and x.ndim == 1 and x.dtype is _F64:
        return x
    v = np.asarray(x, dtype=np.float64)
    if v.ndim != 1:
        raise ValueError(f"expected a 1-D array, got shape {v.shape}")
    return v


def array(ndim: int = 1, layout: str = "A", dtype: str = "float64") -> Any:
    """numba's type of a ``dtype`` array of ``ndim`` dimensions and ``layout`` ("A": any strides, for arrays
    that come from elsewhere, Pinocchio's results and views; "C": contiguous, for the caller's own buffers), for
    :func:`entry`."""
    from numba import types

    make: Any = types.Array
    return make(getattr(types, dtype), ndim, layout)
