"""Prefetch hints to the memory system, callable from the kernels.

LLVM's ``llvm.prefetch`` as numba intrinsics: ask for the cache line that
holds an array element, without waiting for it and without an instruction
that depends on it (a load, even unused, holds its place in the core's
window until the memory answers). They change no value: the kernels give
the same floats with or without them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["prefetch", "prefetch2"]

_READ, _KEEP_IN_ALL_LEVELS, _DATA = 0, 3, 1  # llvm.prefetch's rw, locality, cache type


def _typed(arr: Any, ndim: int, *indices: Any) -> bool:
    return (
        isinstance(arr, types.Array)
        and arr.ndim == ndim
        and all(isinstance(i, types.Integer) for i in indices)
    )


def _codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
    """Prefetch ``args[0][args[1:]]``."""
    aryty = signature.args[0]
    ary = context.make_array(aryty)(context, builder, args[0])
    inds = [
        context.cast(builder, v, t, types.intp)
        for v, t in zip(args[1:], signature.args[1:], strict=True)
    ]
    ptr = cgutils.get_item_pointer2(
        context,
        builder,
        data=ary.data,
        shape=cgutils.unpack_tuple(builder, ary.shape),
        strides=cgutils.unpack_tuple(builder, ary.strides),
        layout=aryty.layout,
        inds=inds,
    )
    i8p, i32 = ir.IntType(8).as_pointer(), ir.IntType(32)
    fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
    fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0i8")
    flags = [ir.Constant(i32, v) for v in (_READ, _KEEP_IN_ALL_LEVELS, _DATA)]
    builder.call(fn, [builder.bitcast(ptr, i8p), *flags])
    return context.get_dummy_value()


@intrinsic
def _prefetch(typingctx: Any, arr: Any, i: Any) -> Any:
    if not _typed(arr, 1, i):
        return None
    return types.void(arr, i), _codegen


@intrinsic
def _prefetch2(typingctx: Any, arr: Any, i: Any, j: Any) -> Any:
    if not _typed(arr, 2, i, j):
        return None
    return types.void(arr, i, j), _codegen


# as the kernels call them (the intrinsics' own signatures take the typing context)
prefetch: Callable[..., None] = _prefetch
"""``prefetch(arr, i)``: the line of ``arr[i]`` (a 1-D array), for reading."""
prefetch2: Callable[..., None] = _prefetch2
"""``prefetch2(arr, i, j)``: the line of ``arr[i, j]`` (a 2-D array), for reading."""
