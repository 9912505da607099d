"""The force and torque the fluid exerts on each measured solid, summed pair by pair in a boundary loop."""

from functools import cache

import warp as wp

from .basis import FORCE_SLOTS, KernelSpec, basis


@cache
def solid_push(k: KernelSpec):
    """(SolidPush, push, flush): a boundary term's sum, and its share on the measured solids.

    `push` adds one pair's term gb (a velocity change per unit mass) to the sum and, for a measured solid, to the part
    of the solid met last; a new solid first flushes that part into its force slots (the reaction, times m_i).
    """
    b = basis(k)
    T, vec3 = b.dtype, b.vec3
    probe = k.probe

    @wp.func
    def add_force(force: wp.array(dtype=wp.vec3d), solid: int, i: int, at: vec3, f: vec3):
        # the force a fluid particle at `at` exerts on a solid, and its moment about the origin: each pair's force lies
        # along x_i − x_b, so Σ_b x_b × f_b = x_i × Σ_b f_b
        slot = i % FORCE_SLOTS
        wp.atomic_add(force, 2 * solid * FORCE_SLOTS + slot, wp.vec3d(f))
        wp.atomic_add(force, (2 * solid + 1) * FORCE_SLOTS + slot, wp.vec3d(wp.cross(at, f)))

    @wp.struct
    class SolidPush:
        dv: vec3  # Σ over the boundary neighbours of the term
        fb: vec3  # its part on the solid met last, not yet in that solid's slots
        sid: int  # that solid's force slot (-1: none yet)

    @wp.func
    def start(dv: vec3):
        s = SolidPush()
        s.dv = dv
        s.fb = vec3()
        s.sid = -1
        return s

    @wp.func
    def push(acc: SolidPush, gb: vec3, bsolid: wp.array(dtype=wp.int32), bi: int, force: wp.array(dtype=wp.vec3d), i: int,
             p: vec3, mi: T):
        out = acc
        out.dv = acc.dv + gb
        if wp.static(probe):
            s = bsolid[bi]
            if s >= 0:
                if s != out.sid and out.sid >= 0:
                    add_force(force, out.sid, i, p, out.fb * mi)
                    out.fb = vec3()
                out.sid = s
                out.fb = out.fb + gb
        return out

    @wp.func
    def flush(acc: SolidPush, force: wp.array(dtype=wp.vec3d), i: int, p: vec3, mi: T):
        if wp.static(probe):
            if acc.sid >= 0:
                # reaction on the solid: the opposite of the fluid's momentum change / Δt
                add_force(force, acc.sid, i, p, acc.fb * mi)

    return SolidPush, start, push, flush
