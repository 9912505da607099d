"""Warp kernels of one DFSPH step, generated per (precision, scene features, numerics switches).

A scene without boundary particles, without a probed solid or without viscosity gets kernels
with that code compiled out (``wp.static``), so it pays nothing for it. The `Numerics` switches
are compile-time too (`Features`): the neighbour loops are written once over the access functions
of `neighbors.make_nb_funcs` (stored lists or the 27 cells on the fly, through the permutation
between sorts), positions and velocities are loaded through `neighbors.make_layout_funcs` (vec3,
or vec4 with m in x.w and ρ in v.w), and W/∇W come from `kernels.make_kernel_eval` (direct, table,
constant-memory table). Notation as in docs/algorithm.md: ``a_i = α_i/ρ_i =
1/(|Σ m∇W_ij + Σ Ψ_b∇W_ib|² + Σ|m∇W_ij|²)`` and the solvers carry ``kr_i = κ_i/ρ_i``; the velocity
update of both solvers is ``v_i −= Δt [Σ_j m (kr_i + kr_j) ∇W_ij + Σ_b Ψ_b kr_i ∇W_ib]``.
"""

from dataclasses import dataclass

import warp as wp

from .config import CodeGen
from .kernels import make_kernel_eval
from .neighbors import make_layout_funcs, make_nb_funcs
from .stats import Counters, make_stats_struct

# SPlisHSPlasH's free-surface rule for the divergence solver: fewer neighbours, no correction.
MIN_DIVERGENCE_NEIGHBORS = 20
# Sums and maxima over all particles go to PARTIALS slots (thread i → slot i % PARTIALS) instead of
# one address: a million same-address atomics serialise (~1 ms a pass on an H100), spread ones don't.
PARTIALS = 2048
# A solid's force and torque go to FORCE_SLOTS partial sums each (fluid particle i → slot i % FORCE_SLOTS), for the same
# reason: every particle touching the solid adds to them in every solver iteration.
FORCE_SLOTS = 64
# Two-sided (projected) updates are under-relaxed both ways: a full Jacobi step both ways overshoots.
RELAX_TWO_SIDED = 0.5
# the source kernels' skip_from when no iteration may skip its source pass (above any iteration cap)
SKIP_NEVER = 2**30


@dataclass(frozen=True)
class BoundaryPressure:
    """How a boundary particle's pressure enters the fluid's pressure force (`Physics.boundary_*`)."""

    weight: float = 1.0  # w: Ψ_b·w·(κ_i/ρ_i)·∇W_ib
    hydrostatic: bool = False  # the mirrored part carries ρ0·g·(x_b − x_i) on top of p_i

    @staticmethod
    def of(physics) -> "BoundaryPressure":
        return BoundaryPressure(float(physics.boundary_pressure_weight), bool(physics.boundary_hydrostatic))


@dataclass(frozen=True)
class Features:
    """The compile-time switches of `Backend` the kernels depend on."""

    curve: str = "xyz"
    table: bool = False  # curve_table
    perm: bool = False  # cell ranges index a permutation (random curve, or sort_every > 1)
    cells: bool = False  # neighbor_storage == "cells"
    layout: str = "vec3"
    kernel_eval: str = "direct"
    bcells: bool = False  # boundary neighbours by walking the boundary cells (boundary_storage == "cells")
    bshared: bool = False  # boundary neighbours after the fluid ones in the fluid list (boundary_storage == "shared")

    @staticmethod
    def of(backend) -> "Features":
        cells = backend.neighbor_storage == "cells"
        bcells = cells or backend.boundary_storage == "cells"
        # with stored lists only the DFSPH kernels never compute a cell key: one build serves every curve
        curve, table = (backend.curve, backend.curve_table) if bcells else ("xyz", False)
        return Features(curve, table, backend.curve == "random" or backend.sort_every > 1, cells, backend.layout,
                        backend.kernel_eval, bcells, not bcells and backend.boundary_storage == "shared")


_CACHE: dict = {}


def make_dfsph_kernels(dtype, has_boundary: bool, n_probed: int, viscous: bool, features: Features = Features(), cg: CodeGen | None = None,
                       boundary: BoundaryPressure = BoundaryPressure(), moving: bool = False):
    """The step's kernels; `n_probed` solids get their force measured (0: that code compiled out); `moving`: the
    boundary particles have velocities (`bv`, solver/moving_boundary.py), which enter Dρ/Dt (else `bv` is never read)."""
    cg = cg or CodeGen()
    key = (dtype, has_boundary, n_probed, viscous, features, cg, boundary, moving)
    if key in _CACHE:
        return _CACHE[key]
    probe = n_probed > 0
    Stats = make_stats_struct(n_probed)
    NONFINITE_X, NONFINITE_V, EJECTED, RETURNED = Counters.NONFINITE_X, Counters.NONFINITE_V, Counters.EJECTED, Counters.RETURNED
    vec3 = wp.types.vector(3, dtype)
    W, gradW = make_kernel_eval(dtype, features.kernel_eval)
    xvec, vvec, L = make_layout_funcs(dtype, features.layout)
    pos, mass_of, with_pos, vel, with_vel = L["pos"], L["mass_of"], L["with_pos"], L["vel"], L["with_vel"]
    density_of, with_density, load = L["density_of"], L["with_density"], L["load"]
    vec4 = features.layout != "vec3"  # ρ in v.w
    kr_in_x = features.layout == "vec4_kappa"  # κ/ρ in x.w, written with kr
    N = make_nb_funcs(dtype, features.curve, features.table, features.perm, features.cells, cg.row_ranges, features.bcells,
                      features.bshared)
    S, NR, NRB, query_cell, lost = N["S"], N["NR"], N["NRB"], N["query_cell"], N["lost"]
    fluid_range, fluid_index, fluid_ok = N["fluid_range"], N["fluid_index"], N["fluid_ok"]
    boundary_range, boundary_index, boundary_ok = N["boundary_range"], N["boundary_index"], N["boundary_ok"]
    zero = dtype(0.0)
    WB = dtype(boundary.weight)  # w
    WB_EXTRA = dtype(boundary.weight - 1.0)  # w − 1: α's denominator is (G_f + G_b)·(G_f + w·G_b) + Σ|m∇W|²
    mirrored = boundary.weight != 1.0  # the Akinci term (w = 1) compiles exactly as it always did
    hydrostatic = has_boundary and boundary.hydrostatic and mirrored

    @wp.func
    def density_and_alpha(
        i: int,
        mass: dtype,
        h: dtype,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=dtype),
        x: wp.array(dtype=xvec),
        nb: S,
        rho: wp.array(dtype=dtype),
        a: wp.array(dtype=dtype),
        v: wp.array(dtype=vvec),  # layout vec4: ρ goes to v.w too
    ):
        xi = x[i]
        p = pos(xi)
        r = mass_of(xi, mass) * W(zero, h, nb.ktab)
        g = vec3()
        g2 = zero
        ci = query_cell(p, nb)
        for c in range(NR):
            rg = fluid_range(nb, i, ci, c)
            for k in range(rg[0], rg[1]):
                j = fluid_index(nb, i, k)
                xj = load(x, j)
                d = p - pos(xj)
                if fluid_ok(nb, i, j, wp.dot(d, d)):
                    l = wp.length(d)
                    mj = mass_of(xj, mass)
                    gw = gradW(d, l, h, nb.ktab) * mj
                    r += mj * W(l, h, nb.ktab)
                    g += gw
                    g2 += wp.dot(gw, gw)
        gb = vec3()
        if wp.static(has_boundary):
            for c in range(NRB):
                rg = boundary_range(nb, i, ci, c)
                for k in range(rg[0], rg[1]):
                    b = boundary_index(nb, i, k)
                    d = p - bx[b]
                    if boundary_ok(nb, wp.dot(d, d)):
                        l = wp.length(d)
                        r += bpsi[b] * W(l, h, nb.ktab)
                        if wp.static(mirrored):
                            gb += gradW(d, l, h, nb.ktab) * bpsi[b]
                        else:
                            g += gradW(d, l, h, nb.ktab) * bpsi[b]
        if wp.static(mirrored):
            g += gb
            den = wp.dot(g, g + gb * WB_EXTRA) + g2
        else:
            den = wp.dot(g, g) + g2
        rho[i] = r
        if wp.static(vec4):
            v[i] = with_density(v[i], r)
        # guard: an isolated particle has no gradient to act on
        scale = mass * dtype(8.0 / 3.141592653589793) / (h * h * h * h)
        if den > dtype(1.0e-6) * scale * scale:
            a[i] = dtype(1.0) / den
        else:
            a[i] = zero

    @wp.func
    def velocity_divergence(
        i: int,
        mass: dtype,
        h: dtype,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=dtype),
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        nb: S,
        bv: wp.array(dtype=vec3),
    ):
        # Dρ_i/Dt = Σ_j m (v_i − v_j)·∇W_ij + Σ_b Ψ_b (v_i − v_b)·∇W_ib (v_b = 0 unless `moving`), and the
        # number of neighbours (fluid + boundary) it summed over
        p = pos(x[i])
        vi = vel(v[i])
        s = zero
        n = int(0)
        ci = query_cell(p, nb)
        for c in range(NR):
            rg = fluid_range(nb, i, ci, c)
            for k in range(rg[0], rg[1]):
                j = fluid_index(nb, i, k)
                xj = load(x, j)
                d = p - pos(xj)
                if fluid_ok(nb, i, j, wp.dot(d, d)):
                    s += mass_of(xj, mass) * wp.dot(vi - vel(load(v, j)), gradW(d, wp.length(d), h, nb.ktab))
                    n += 1
        if wp.static(has_boundary):
            for c in range(NRB):
                rg = boundary_range(nb, i, ci, c)
                for k in range(rg[0], rg[1]):
                    b = boundary_index(nb, i, k)
                    d = p - bx[b]
                    if boundary_ok(nb, wp.dot(d, d)):
                        if wp.static(moving):
                            s += bpsi[b] * wp.dot(vi - bv[b], gradW(d, wp.length(d), h, nb.ktab))
                        else:
                            s += bpsi[b] * wp.dot(vi, gradW(d, wp.length(d), h, nb.ktab))
                        n += 1
        return s, n

    @wp.func
    def divergence_rate(i: int, mass: dtype, h: dtype, bx: wp.array(dtype=vec3), bpsi: wp.array(dtype=dtype),
                        x: wp.array(dtype=xvec), v: wp.array(dtype=vvec), nb: S, bv: wp.array(dtype=vec3)):
        # the divergence solver's Dρ/Dt: zero where too few neighbours to trust it (the free surface, splashes)
        s = zero
        div, n = velocity_divergence(i, mass, h, bx, bpsi, x, v, nb, bv)
        if n >= MIN_DIVERGENCE_NEIGHBORS:
            s = div
        return s

    def make_density_alpha(with_mask: bool):
        @cg.kernel
        def density_alpha(
            # Model:
            mass: dtype,
            h: dtype,
            bx: wp.array(dtype=vec3),
            bpsi: wp.array(dtype=dtype),
            # Data in:
            x: wp.array(dtype=xvec),
            n_active: wp.array(dtype=wp.int32),
            nb: S,
            # Data out:
            rho: wp.array(dtype=dtype),
            a: wp.array(dtype=dtype),
            v: wp.array(dtype=vvec),  # layout vec4: ρ goes to v.w too
            src: wp.array(dtype=dtype),  # with_mask: the divergence warm start's mask, max(Dρ/Dt, 0) as divergence_source writes it
            bv: wp.array(dtype=vec3),  # moving: the boundary particles' velocities
        ):
            i = wp.tid()
            if i >= n_active[0]:
                return
            density_and_alpha(i, mass, h, bx, bpsi, x, nb, rho, a, v)
            if wp.static(with_mask):
                # the mask pass of the `splishsplash` divergence warm start folded in (CodeGen.fuse_divergence_mask):
                # it needs only the velocities before the solve, which this kernel leaves alone (it writes v.w,
                # the density; velocity_divergence reads v.xyz)
                src[i] = wp.max(divergence_rate(i, mass, h, bx, bpsi, x, v, nb, bv), zero)

        return density_alpha

    @wp.func
    def add_force(force: wp.array(dtype=wp.vec3d), solid: int, i: int, at: vec3, f: vec3):
        # the force a fluid particle at `at` exerts on a solid, and its moment about the origin: each pair's force lies
        # along x_i − x_b, so Σ_b x_b × f_b = x_i × Σ_b f_b
        slot = i % FORCE_SLOTS
        wp.atomic_add(force, 2 * solid * FORCE_SLOTS + slot, wp.vec3d(f))
        wp.atomic_add(force, (2 * solid + 1) * FORCE_SLOTS + slot, wp.vec3d(wp.cross(at, f)))

    @wp.func
    def projected_correction(c: dtype, gain: dtype, kappa: dtype, two_sided: int):
        # One Jacobi update of κ/ρ from the constraint value c (compression, or compression rate).
        # One-sided (DFSPH): only c > 0 is corrected. Two-sided (the `projected` warm start): where
        # the particle already carries pressure, c < 0 lowers it too, down to zero (κ ≥ 0 is the
        # projection), so pressure carried over from the previous step that is now too high gets
        # taken back instead of pushing the fluid apart. Returns (Δ(κ/ρ), residual ≥ 0).
        k = zero
        e = zero
        if c > zero:
            k = c * gain
            if two_sided != 0:
                k = k * dtype(RELAX_TWO_SIDED)
            e = c
        elif two_sided != 0 and kappa > zero:
            k = wp.max(c * gain * dtype(RELAX_TWO_SIDED), -kappa)
            e = k / gain * dtype(-1.0)
        return k, e

    @cg.kernel
    def divergence_source(
        mass: dtype,
        h: dtype,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=dtype),
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        a: wp.array(dtype=dtype),
        n_active: wp.array(dtype=wp.int32),
        nb: S,
        dt: dtype,
        kappa: wp.array(dtype=dtype),
        two_sided: int,
        it: wp.array(dtype=wp.int32),  # [1]: the solver's iterations so far
        skip_from: int,  # it[0] ≥ skip_from: this is the capped last iteration, whose error nobody reads
        # Data out:
        src: wp.array(dtype=dtype),
        kr: wp.array(dtype=dtype),
        err_sum: wp.array(dtype=wp.float64),
        bv: wp.array(dtype=vec3),  # moving: the boundary particles' velocities
    ):
        i = wp.tid()
        if i >= n_active[0] or it[0] >= skip_from:
            return
        s = divergence_rate(i, mass, h, bx, bpsi, x, v, nb, bv)
        k, e = projected_correction(s, a[i] / dt, kappa[i], two_sided)
        src[i] = wp.max(s, zero)
        kr[i] = k
        if wp.static(kr_in_x):
            # other threads read x[i] whole (16 bytes) in this pass but use only its position, never w
            xo = x[i]
            x[i] = xvec(xo[0], xo[1], xo[2], k)
        if e > zero:
            wp.atomic_add(err_sum, i % PARTIALS, wp.float64(e))

    @cg.kernel
    def density_source(
        mass: dtype,
        h: dtype,
        rho0: dtype,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=dtype),
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        rho: wp.array(dtype=dtype),
        a: wp.array(dtype=dtype),
        n_active: wp.array(dtype=wp.int32),
        nb: S,
        dt: dtype,
        kappa: wp.array(dtype=dtype),
        two_sided: int,
        it: wp.array(dtype=wp.int32),  # [1]: the solver's iterations so far
        skip_from: int,  # it[0] ≥ skip_from: this is the capped last iteration, whose error nobody reads
        # Data out:
        src: wp.array(dtype=dtype),
        kr: wp.array(dtype=dtype),
        err_sum: wp.array(dtype=wp.float64),
        bv: wp.array(dtype=vec3),  # moving: the boundary particles' velocities
    ):
        i = wp.tid()
        if i >= n_active[0] or it[0] >= skip_from:
            return
        # predicted density
        div, n = velocity_divergence(i, mass, h, bx, bpsi, x, v, nb, bv)
        rs = rho[i] + dt * div
        k, e = projected_correction(rs - rho0, a[i] / (dt * dt), kappa[i], two_sided)
        src[i] = wp.max(rs - rho0, zero)
        kr[i] = k
        if wp.static(kr_in_x):
            xo = x[i]
            x[i] = xvec(xo[0], xo[1], xo[2], k)
        if e > zero:
            wp.atomic_add(err_sum, i % PARTIALS, wp.float64(e))

    @cg.kernel
    def apply_pressure(
        mass: dtype,
        h: dtype,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=dtype),
        bsolid: wp.array(dtype=wp.int32),
        x: wp.array(dtype=xvec),
        kr: wp.array(dtype=dtype),
        n_active: wp.array(dtype=wp.int32),
        nb: S,
        dt: dtype,
        # Data out:
        v: wp.array(dtype=vvec),
        kappa: wp.array(dtype=dtype),  # Σ kr over the solve: the warm-start store
        force: wp.array(dtype=wp.vec3d),  # per probed solid s: FORCE_SLOTS partial forces, then as many torques
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        ki = kr[i]
        xi = x[i]
        p = pos(xi)
        dv = vec3()
        ci = query_cell(p, nb)
        for c in range(NR):
            rg = fluid_range(nb, i, ci, c)
            for k in range(rg[0], rg[1]):
                j = fluid_index(nb, i, k)
                kj = zero
                if wp.static(cg.apply_skip_zero or not kr_in_x):
                    kj = kr[j]
                if wp.static(cg.apply_skip_zero):
                    if ki == zero and kj == zero:
                        continue  # no pressure on either side: skip the gather of x_j
                xj = load(x, j)
                if wp.static(kr_in_x):
                    kj = xj[3]  # came with the position: no second gather
                d = p - pos(xj)
                if fluid_ok(nb, i, j, wp.dot(d, d)):
                    dv += gradW(d, wp.length(d), h, nb.ktab) * (mass_of(xj, mass) * (ki + kj))
        if wp.static(has_boundary):
            if ki != zero:
                mi = mass_of(xi, mass)
                fb = vec3()
                sid = int(-1)
                for c in range(NRB):
                    rg = boundary_range(nb, i, ci, c)
                    for k in range(rg[0], rg[1]):
                        b = boundary_index(nb, i, k)
                        d = p - bx[b]
                        if boundary_ok(nb, wp.dot(d, d)):
                            gb = gradW(d, wp.length(d), h, nb.ktab) * (bpsi[b] * ki)
                            if wp.static(mirrored):
                                gb = gb * WB
                            dv += gb
                            if wp.static(probe):
                                s = bsolid[b]
                                if s >= 0:
                                    if s != sid and sid >= 0:
                                        add_force(force, sid, i, p, fb * mi)
                                        fb = vec3()
                                    sid = s
                                    fb += gb
                if wp.static(probe):
                    if sid >= 0:
                        # reaction on the solid: the opposite of the fluid's momentum change / Δt
                        add_force(force, sid, i, p, fb * mi)
        vo = v[i]
        v[i] = with_vel(vo, vel(vo) - dv * dt)
        kappa[i] = kappa[i] + ki

    @cg.kernel
    def warm_start_kr(
        src: wp.array(dtype=dtype),
        store: wp.array(dtype=dtype),
        n_active: wp.array(dtype=wp.int32),
        clamp: dtype,
        scale: dtype,
        factor: dtype,
        only_compressed: int,
        rho: wp.array(dtype=dtype),
        rho_min: dtype,  # no warm start below this density (the free surface, splashes); 0: everywhere
        # Data out:
        kr: wp.array(dtype=dtype),
        kappa: wp.array(dtype=dtype),
        x: wp.array(dtype=xvec),  # layout vec4_kappa: κ/ρ goes to x.w too
    ):
        # SPlisHSPlasH 2.x: start from half the clamped stored value where the particle is
        # compressed (resp. diverging), else from zero. `store` is Δt-independent; `scale` brings
        # it back to kr units for the current Δt.
        i = wp.tid()
        if i >= n_active[0]:
            return
        k = zero
        if (src[i] > zero or only_compressed == 0) and rho[i] >= rho_min:
            k = factor * wp.min(store[i], clamp) * scale
        kr[i] = k
        kappa[i] = zero
        if wp.static(kr_in_x):
            xo = x[i]
            x[i] = xvec(xo[0], xo[1], xo[2], k)

    @cg.kernel
    def zero_kappa(n_active: wp.array(dtype=wp.int32), kappa: wp.array(dtype=dtype)):
        i = wp.tid()
        if i < n_active[0]:
            kappa[i] = zero

    @cg.kernel
    def store_kappa(n_active: wp.array(dtype=wp.int32), kappa: wp.array(dtype=dtype), scale: dtype, blend: dtype,
                    store: wp.array(dtype=dtype)):
        # blend = 1: keep this step's κ; < 1: an exponential average over steps (the `filtered` warm start)
        i = wp.tid()
        if i < n_active[0]:
            store[i] = store[i] * (dtype(1.0) - blend) + kappa[i] * scale * blend

    @cg.kernel
    def non_pressure(
        mass: dtype,
        h: dtype,
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        rho: wp.array(dtype=dtype),
        n_active: wp.array(dtype=wp.int32),
        nb: S,
        gravity: vec3,
        visc: dtype,
        dt: dtype,
        damping: dtype,
        rho0: dtype,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=dtype),
        bsolid: wp.array(dtype=wp.int32),
        # Data out:
        v_out: wp.array(dtype=vvec),
        force: wp.array(dtype=wp.vec3d),  # per probed solid: the hydrostatic boundary term's reaction (with BoundaryPressure.hydrostatic)
    ):
        # gravity, and XSPH viscosity: v_i += c Σ_j (m/ρ_j)(v_j − v_i) W_ij (c dimensionless);
        # `damping` (settling phase only) removes that fraction of the velocity first.
        i = wp.tid()
        if i >= n_active[0]:
            return
        vo = v[i]
        vi = vel(vo) * (dtype(1.0) - damping)
        dhyd = vec3()
        if wp.static(hydrostatic):
            # the mirrored boundary pressure's part beyond p_i: (w − 1) Ψ_b ρ0 g·(x_b − x_i)/ρ_i² ∇W_ib, a fixed push per
            # configuration, applied once here (the solves then correct what is left)
            xi = x[i]
            p = pos(xi)
            ci = query_cell(p, nb)
            coef = WB_EXTRA * rho0 / (rho[i] * rho[i])
            fb = vec3()
            sid = int(-1)
            for c in range(NRB):
                rg = boundary_range(nb, i, ci, c)
                for k in range(rg[0], rg[1]):
                    b = boundary_index(nb, i, k)
                    d = p - bx[b]
                    if boundary_ok(nb, wp.dot(d, d)):
                        gb = gradW(d, wp.length(d), h, nb.ktab) * (bpsi[b] * coef * wp.dot(gravity, bx[b] - p))
                        dhyd += gb
                        if wp.static(probe):
                            s = bsolid[b]
                            if s >= 0:
                                if s != sid and sid >= 0:
                                    add_force(force, sid, i, p, fb * mass_of(xi, mass))
                                    fb = vec3()
                                sid = s
                                fb += gb
            if wp.static(probe):
                if sid >= 0:
                    add_force(force, sid, i, p, fb * mass_of(xi, mass))
        dvis = vec3()
        if wp.static(viscous):
            p = pos(x[i])
            ci = query_cell(p, nb)
            for c in range(NR):
                rg = fluid_range(nb, i, ci, c)
                for k in range(rg[0], rg[1]):
                    j = fluid_index(nb, i, k)
                    xj = load(x, j)
                    d = p - pos(xj)
                    if fluid_ok(nb, i, j, wp.dot(d, d)):
                        vj = load(v, j)
                        dvis += (vel(vj) * (dtype(1.0) - damping) - vi) * (
                            mass_of(xj, mass) / density_of(vj, rho, j) * W(wp.length(d), h, nb.ktab))
        v_out[i] = with_vel(vo, vi + gravity * dt + dvis * visc - dhyd * dt)

    @cg.kernel
    def integrate(
        v: wp.array(dtype=vvec),
        n_active: wp.array(dtype=wp.int32),
        nb: S,
        dt: dtype,
        eject_speed: dtype,  # a particle faster than this is taken out of the fluid (FailurePolicy.max_ejected > 0; else out of reach)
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
            x[i] = with_pos(xo, nb.origin - vec3(dtype(1.0) / nb.inv_cell))
            return
        p = pos(xo) + vi * dt
        x[i] = with_pos(xo, p)
        k = i % PARTIALS
        wp.atomic_max(speed_front, k, wp.float32(speed))


    @cg.kernel
    def solver_condition(
        err_sum: wp.array(dtype=wp.float64),
        n_active: wp.array(dtype=wp.int32),  # [1]: particles inside the domain
        scale: wp.float64,  # converts the mean source into the threshold's units
        threshold: wp.float64,
        min_iter: int,
        max_iter: int,
        advance: int,
        prev_stats: wp.array(dtype=Stats),  # the previous step's (its max_speed)
        adapt_speed: wp.float64,  # > 0: adaptive threshold, η · clip(v_max / adapt_speed, lo, hi)
        adapt_lo: wp.float64,
        adapt_hi: wp.float64,
        stale_at_cap: int,  # 1: the source pass of the capped last iteration was skipped, keep the error it was computed from
        # Data out:
        it: wp.array(dtype=wp.int32),
        cond: wp.array(dtype=wp.int32),
        err: wp.array(dtype=wp.float64),
    ):
        # One block (`wp.launch_tiled`, dim 1): decides whether the solver loop runs another
        # iteration, on the device, so the loop needs no host round trip (and can live in a graph's
        # conditional node). The block sums the partial slots together: one thread summing 2048
        # doubles took 94 µs, 1.5 ms of an 11.9 ms step (H100, benchmarks/NOTES.md).
        _blk, lane = wp.tid()
        total = wp.tile_sum(wp.tile_load(err_sum, shape=PARTIALS))[0]
        # every load is done once the sum is known: the slots can be cleared for the next pass
        for k in range(lane, PARTIALS, wp.block_dim()):
            err_sum[k] = wp.float64(0.0)
        if lane == 0:
            n = it[0] + advance
            it[0] = n
            e = wp.float64(0.0)
            if n_active[1] > 0:
                e = total / wp.float64(n_active[1]) * scale
            if stale_at_cap != 0 and advance != 0 and n >= max_iter:
                e = err[0]  # nothing was summed: report the error the last correction was computed from
            err[0] = e
            thr = threshold
            if adapt_speed > wp.float64(0.0):
                thr = threshold * wp.clamp(prev_stats[0].max_speed / adapt_speed, adapt_lo, adapt_hi)
            go = int(0)
            if n < max_iter and (n < min_iter or e > thr):
                go = 1
            cond[0] = go

    @cg.kernel
    def reorder(
        perm: wp.array(dtype=wp.int32),
        cell_start: wp.array(dtype=wp.int32),
        n_keys: int,
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        ks: wp.array(dtype=dtype),
        kvs: wp.array(dtype=dtype),
        pid: wp.array(dtype=wp.int32),
        keys: wp.array(dtype=wp.int32),
        # Data out:
        x2: wp.array(dtype=xvec),
        v2: wp.array(dtype=vvec),
        ks2: wp.array(dtype=dtype),
        kvs2: wp.array(dtype=dtype),
        pid2: wp.array(dtype=wp.int32),
        keys2: wp.array(dtype=wp.int32),
        n_active: wp.array(dtype=wp.int32),
    ):
        # the sort: gather every slot along the index pass's permutation (cell by cell in key order,
        # the lost particles last), which then becomes the identity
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

    @cg.kernel
    def reorder_back(
        x2: wp.array(dtype=xvec),
        v2: wp.array(dtype=vvec),
        ks2: wp.array(dtype=dtype),
        kvs2: wp.array(dtype=dtype),
        pid2: wp.array(dtype=wp.int32),
        keys2: wp.array(dtype=wp.int32),
        # Data out:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        ks: wp.array(dtype=dtype),
        kvs: wp.array(dtype=dtype),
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

    @cg.kernel
    def gather_stats(
        n_active: wp.array(dtype=wp.int32),
        flags: wp.array(dtype=wp.int32),
        overflow: wp.array(dtype=wp.int32),
        speed_front: wp.array(dtype=wp.float32),
        it_density: wp.array(dtype=wp.int32),
        it_divergence: wp.array(dtype=wp.int32),
        err_density: wp.array(dtype=wp.float64),
        err_divergence: wp.array(dtype=wp.float64),
        force: wp.array(dtype=wp.vec3d),  # per probed solid: partial forces and torques about the origin (apply_pressure)
        n_force: int,
        contained: wp.array(dtype=wp.int32),  # the put-backs of this step (containment.PAST_WALLS, INSIDE_SOLIDS)
        penetration: wp.array(dtype=wp.float32),  # their partial maximum depths [m] (PARTIALS slots)
        # Data out: the step's one host read
        stats: wp.array(dtype=Stats),
    ):
        # one block (`wp.launch_tiled`, dim 1), the maxima reduced by the block
        _blk, lane = wp.tid()
        vmax = wp.tile_max(wp.tile_load(speed_front, shape=PARTIALS))[0]
        front = wp.tile_max(wp.tile_load(speed_front, shape=PARTIALS, offset=PARTIALS))[0]
        deepest = wp.tile_max(wp.tile_load(penetration, shape=PARTIALS))[0]
        if lane == 0:
            s = Stats()
            s.inside = n_active[1]
            s.nonfinite = flags[NONFINITE_X] + flags[NONFINITE_V]
            s.fluid_overflow = overflow[0]
            s.boundary_overflow = overflow[1]
            s.max_speed = wp.float64(vmax)
            s.front_x = wp.float64(front)
            s.density_iterations = it_density[0]
            s.divergence_iterations = it_divergence[0]
            s.density_error = err_density[0]
            s.divergence_error = err_divergence[0]
            s.ejected = flags[EJECTED]
            s.returned = flags[RETURNED]
            s.past_walls = contained[0]
            s.inside_solids = contained[1]
            s.penetration = wp.float64(deepest)
            f = s.forces
            t = s.torques
            for k in range(n_force):
                fk = wp.vec3d()
                tk = wp.vec3d()
                for slot in range(FORCE_SLOTS):
                    fk += force[2 * k * FORCE_SLOTS + slot]
                    tk += force[(2 * k + 1) * FORCE_SLOTS + slot]
                for c in range(3):
                    f[k, c] = fk[c]
                    t[k, c] = tk[c]
            s.forces = f
            s.torques = t
            stats[0] = s

    @cg.kernel
    def pressure_of(
        mass: dtype,
        h: dtype,
        x: wp.array(dtype=xvec),
        rho: wp.array(dtype=dtype),
        kappa: wp.array(dtype=dtype),  # Σ κ/ρ of the last density solve
        kappa_divergence: wp.array(dtype=dtype),  # Σ κ/ρ of the last divergence solve (zero when it did not run)
        n_active: wp.array(dtype=wp.int32),
        nb: S,
        # Data out:
        p: wp.array(dtype=dtype),  # [Pa]
    ):
        # The solvers' κ/ρ is p/ρ² (their velocity update is the SPH pressure force Σ m (p_i/ρ_i² + p_j/ρ_j²) ∇W), and
        # both solves apply theirs over the same Δt, so p_i = (κ_i + κ^v_i)/ρ_i · ρ_i²; read out as its Shepard
        # average over the fluid neighbours, Σ V_j p_j W_ij / Σ V_j W_ij, which removes the odd–even layering of
        # h = 2d (docs/algorithm.md, "Pressure")
        i = wp.tid()
        if i >= n_active[0]:
            return
        xi = x[i]
        q = pos(xi)
        ri = rho[i]
        w = mass_of(xi, mass) / ri * W(zero, h, nb.ktab)
        num = w * (kappa[i] + kappa_divergence[i]) * ri * ri
        den = w
        ci = query_cell(q, nb)
        for c in range(NR):
            rg = fluid_range(nb, i, ci, c)
            for k in range(rg[0], rg[1]):
                j = fluid_index(nb, i, k)
                xj = load(x, j)
                d = q - pos(xj)
                if fluid_ok(nb, i, j, wp.dot(d, d)):
                    rj = rho[j]
                    wj = mass_of(xj, mass) / rj * W(wp.length(d), h, nb.ktab)
                    num += wj * (kappa[j] + kappa_divergence[j]) * rj * rj
                    den += wj
        p[i] = num / den

    kernels = dict(
        pressure_of=pressure_of,
        gather_stats=gather_stats,
        reorder=reorder,
        reorder_back=reorder_back,
        density_alpha=make_density_alpha(False),
        density_alpha_mask=make_density_alpha(True),
        divergence_source=divergence_source,
        density_source=density_source,
        apply_pressure=apply_pressure,
        warm_start_kr=warm_start_kr,
        zero_kappa=zero_kappa,
        store_kappa=store_kappa,
        non_pressure=non_pressure,
        integrate=integrate,
        solver_condition=solver_condition,
    )
    _CACHE[key] = kernels
    return kernels
