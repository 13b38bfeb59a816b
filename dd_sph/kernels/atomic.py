"""Atomic exchange on an array element, for ``parallel=True`` Numba kernels.

Numba has atomics for neither exchange nor compare-and-swap on CPU arrays, so
this intrinsic emits LLVM's ``atomicrmw xchg`` (sequentially consistent) on
``&ary[idx]`` and returns the value that was there before.
"""
from numba import types
from numba.core import cgutils
from numba.core.extending import intrinsic


@intrinsic
def atomic_xchg(typingctx, ary, idx, val):
    """``old = ary[idx]; ary[idx] = val; return old`` as one atomic operation."""
    if not (isinstance(ary, types.Array) and ary.ndim == 1
            and isinstance(ary.dtype, types.Integer) and isinstance(idx, types.Integer)):
        return None
    sig = ary.dtype(ary, types.intp, ary.dtype)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary_v, idx_v, val_v = args
        arr = context.make_array(aryty)(context, builder, ary_v)
        ptr = cgutils.get_item_pointer(context, builder, aryty, arr, [idx_v], wraparound=False)
        return builder.atomic_rmw("xchg", ptr, val_v, "seq_cst")

    return sig, codegen
