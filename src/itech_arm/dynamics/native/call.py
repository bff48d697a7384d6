"""numba's side of the native library: :func:`call_rnea`, :func:`call_forward_kinematics`, calls through a
function's address from a kernel.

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


def _call_forward_kinematics_typer(
    typingctx: Any, function: Any, handle: Any, q: Any, v: Any, out: Any
) -> Any:  # pragma: no cover  (runs in numba's compiler)
    from llvmlite import ir

    arguments = (function, handle, q, v, out)
    if not all(isinstance(x, types.Integer) for x in arguments):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        i8p, f8p, i64p = ir.IntType(8).as_pointer(), ir.DoubleType().as_pointer(), ir.IntType(64).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [i8p, f8p, f8p, i64p])
        values = [context.cast(builder, x, t, types.intp) for x, t in zip(args, signature.args, strict=True)]
        fn = builder.inttoptr(values[0], fnty.as_pointer())
        pointers = [builder.inttoptr(x, t) for x, t in zip(values[1:], (i8p, f8p, f8p, i64p), strict=True)]
        builder.call(fn, pointers)
        return context.get_dummy_value()

    return types.none(*arguments), codegen


_RNEA = ctypes.CFUNCTYPE(None, *[ctypes.c_void_p] * 5)
_FORWARD_KINEMATICS = ctypes.CFUNCTYPE(None, *[ctypes.c_void_p] * 4)


def _call_rnea_plain(function: int, handle: int, q: int, v: int, a: int, tau: int) -> None:
    _RNEA(int(function))(int(handle), int(q), int(v), int(a), int(tau))


call_rnea: Any = _call_rnea_plain if _PLAIN else intrinsic(_call_rnea_typer)
"""``call_rnea(function, handle, q, v, a, tau)``: ``itech_rnea`` at address ``function`` on the model ``handle``
(:class:`~itech_arm.dynamics.native.NativeRnea`'s two integers), the arrays by address (``x.ctypes.data``): q
(nq,) rad, v (nv,) rad/s, a (nv,) rad/s^2 read, tau (nv,) N m written. Contiguous float64 arrays only; nothing
is checked."""


def _call_forward_kinematics_plain(function: int, handle: int, q: int, v: int, out: int) -> None:
    _FORWARD_KINEMATICS(int(function))(int(handle), int(q), int(v), int(out))


call_forward_kinematics: Any = _call_forward_kinematics_plain if _PLAIN else intrinsic(_call_forward_kinematics_typer)
"""``call_forward_kinematics(function, handle, q, v, out)``: ``itech_forward_kinematics`` at address ``function``
on the model ``handle`` (:class:`~itech_arm.dynamics.native.NativeRnea`'s :attr:`~NativeRnea.kinematics` and
:attr:`~NativeRnea.handle`): ``pinocchio::forwardKinematics(q, v, 0)``, q (nq,) rad and v (nv,) rad/s by address,
its joints' placements, velocities and accelerations copied to the addresses of the int64 table at ``out``
(:meth:`~itech_arm.dynamics.native.NativeRnea.outputs`). Nothing is checked."""
