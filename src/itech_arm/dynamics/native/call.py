"""numba's side of the native RNEA: :func:`call_rnea`, a call through a function's address from a kernel.

The address and the model's handle are arguments (integers the caller finds in its own block), not constants of
the compiled code: a kernel that calls ``pinocchio::rnea`` this way is cached on disk like any other (a ctypes
function referenced from a kernel would make numba refuse to cache it, and recompile it in every process).
Under ``NUMBA_DISABLE_JIT=1`` the same call goes through ctypes.
"""

from __future__ import annotations

import ctypes
from typing import Any

from numba import config, types
from numba.extending import intrinsic

_PLAIN = bool(getattr(config, "DISABLE_JIT", False))


def _call_rnea_typer(
    typingctx: Any, function: Any, handle: Any, q: Any, v: Any, a: Any, tau: Any
) -> Any:  # pragma: no cover  (runs in numba's compiler)
    from llvmlite import ir

    arguments = (function, handle, q, v, a, tau)
    if not all(isinstance(x, types.Integer) for x in arguments):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        i8p, f8p = ir.IntType(8).as_pointer(), ir.DoubleType().as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, f8p, f8p, f8p, f8p])
        values = [context.cast(builder, x, t, types.intp) for x, t in zip(args, signature.args, strict=True)]
        fn = builder.inttoptr(values[0], fnty.as_pointer())
        builder.call(fn, [builder.inttoptr(values[1], i8p), *(builder.inttoptr(x, f8p) for x in values[2:])])
        return context.get_dummy_value()

    return types.none(*arguments), codegen


_RNEA = ctypes.CFUNCTYPE(None, *[ctypes.c_void_p] * 5)


def _call_rnea_plain(function: int, handle: int, q: int, v: int, a: int, tau: int) -> None:
    _RNEA(int(function))(int(handle), int(q), int(v), int(a), int(tau))


call_rnea: Any = _call_rnea_plain if _PLAIN else intrinsic(_call_rnea_typer)
"""``call_rnea(function, handle, q, v, a, tau)``: ``itech_rnea`` at address ``function`` on the model ``handle``
(:class:`~itech_arm.dynamics.native.NativeRnea`'s two integers), the arrays by address (``x.ctypes.data``): q
(nq,) rad, v (nv,) rad/s, a (nv,) rad/s^2 read, tau (nv,) N m written. Contiguous float64 arrays only; nothing
is checked."""
