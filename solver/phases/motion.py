"""The position update x += Δt v, and the ejection of particles thrown out too fast (`FailurePolicy.max_ejected`)."""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure
from functools import cache

import warp as wp

from ..stats import Counters
from .basis import PARTIALS, KernelSpec, basis

NONFINITE_V, EJECTED = Counters.NONFINITE_V, Counters.EJECTED


@cache
def integrate(k: KernelSpec):
    b = basis(k)
    T, vec3, xvec, vvec, S = b.dtype, b.vec3, b.xvec, b.vvec, b.S
    pos, vel, with_pos, lost = b.pos, b.vel, b.with_pos, b.lost

    @k.codegen.kernel
    def integrate(
        # State in:
        v: wp.array(dtype=vvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        nb: S,
        # In:
        dt: T,
        eject_speed: T,  # a particle faster than this is taken out of the fluid (FailurePolicy.max_ejected > 0; else out of reach)
        # Out:
        x: wp.array(dtype=xvec),
        speed_front: wp.array(dtype=wp.float32),  # partial maxima: [slot]: |v| (containment.contain writes the front)
        flags: wp.array(dtype=wp.int32),  # Counters: NONFINITE_V, EJECTED
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        if lost(nb, i):
            return  # left the domain since the last sort: frozen, not counted, compacted at the next sort
        vi = vel(v[i])
        if not wp.isfinite(vi):
            flags[NONFINITE_V] = 1
            return
        xo = x[i]
        speed = wp.length(vi)
        if speed > eject_speed:
            # thrown out (on the 288 k dam break at Δt = 3 ms: single particles just after the far-wall impact): placed
            # one cell outside the grid, it leaves the fluid at the next index pass like a particle that crossed a wall, and is counted
            wp.atomic_add(flags, EJECTED, 1)
            x[i] = with_pos(xo, nb.origin - vec3(T(1.0) / nb.inv_cell))
            return
        p = pos(xo) + vi * dt
        x[i] = with_pos(xo, p)
        wp.atomic_max(speed_front, i % PARTIALS, wp.float32(speed))

    return integrate
