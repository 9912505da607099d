"""The sort: every travelling array gathered along the index pass's permutation (cell by cell in key order, the
lost particles last), which then becomes the identity; then copied back. The travelling arrays are the State's
(x, v, ks, kvs, pid) and the cell keys of `Data`; the rest are recomputed every step."""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure
from functools import cache

import warp as wp

from .basis import KernelSpec, basis


@cache
def reorder(k: KernelSpec):
    b = basis(k)
    T, xvec, vvec = b.dtype, b.xvec, b.vvec

    @k.codegen.kernel
    def reorder(
        # State in:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        ks: wp.array(dtype=T),
        kvs: wp.array(dtype=T),
        pid: wp.array(dtype=wp.int32),
        # Data in:
        keys: wp.array(dtype=wp.int32),
        cell_start: wp.array(dtype=wp.int32),
        # In:
        n_keys: int,
        # Out:
        perm: wp.array(dtype=wp.int32),  # read, then the identity
        x2: wp.array(dtype=xvec),
        v2: wp.array(dtype=vvec),
        ks2: wp.array(dtype=T),
        kvs2: wp.array(dtype=T),
        pid2: wp.array(dtype=wp.int32),
        keys2: wp.array(dtype=wp.int32),
        n_active: wp.array(dtype=wp.int32),
    ):
        t = wp.tid()
        j = perm[t]
        x2[t] = x[j]
        v2[t] = v[j]
        ks2[t] = ks[j]
        kvs2[t] = kvs[j]
        pid2[t] = pid[j]
        keys2[t] = keys[j]
        perm[t] = t
        if t == 0:
            n_active[0] = cell_start[n_keys]

    return reorder


@cache
def reorder_back(k: KernelSpec):
    b = basis(k)
    T, xvec, vvec = b.dtype, b.xvec, b.vvec

    @k.codegen.kernel
    def reorder_back(
        # Data in:
        x2: wp.array(dtype=xvec),
        v2: wp.array(dtype=vvec),
        ks2: wp.array(dtype=T),
        kvs2: wp.array(dtype=T),
        pid2: wp.array(dtype=wp.int32),
        keys2: wp.array(dtype=wp.int32),
        # Out:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        ks: wp.array(dtype=T),
        kvs: wp.array(dtype=T),
        pid: wp.array(dtype=wp.int32),
        keys: wp.array(dtype=wp.int32),
    ):
        # copy back rather than swap, so buffers keep their addresses (a captured graph stays valid);
        # one kernel rather than six memcpys: fewer graph nodes, and legal inside a conditional node
        t = wp.tid()
        x[t] = x2[t]
        v[t] = v2[t]
        ks[t] = ks2[t]
        kvs[t] = kvs2[t]
        pid[t] = pid2[t]
        keys[t] = keys2[t]

    return reorder_back
