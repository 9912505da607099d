"""The two pressure solves' kernels: sources and error, the pressure apply, the warm start, the stop test.

The solvers carry ``kr_i = κ_i/ρ_i``; the velocity update of both is
``v_i −= Δt [Σ_j m (kr_i + kr_j) ∇W_ij + Σ_b Ψ_b (w kr_i + kr_b) ∇W_ib]`` (docs/algorithm.md; kr_b = 0 unless
`physics.boundary_pressure = mls`, solver/mls_pressure.py).
"""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure
from functools import cache

import warp as wp

from ..stats import make_stats_struct
from .basis import PARTIALS, KernelSpec, basis
from .density import divergence_funcs, kernel_ctx
from .neighbor_sum import boundary_sum, fluid_sum, map_sum
from .solid_force import solid_push

# Two-sided (projected) updates are under-relaxed both ways: a full Jacobi step both ways overshoots.
RELAX_TWO_SIDED = 0.5
# the source kernels' skip_from when no iteration may skip its source pass (above any iteration cap)
SKIP_NEVER = 2**30


@cache
def projected_correction(dtype):
    zero = dtype(0.0)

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

    return projected_correction


@cache
def source(k: KernelSpec, density: bool):
    """One solver iteration's source and error: the predicted compression ρ + Δt Dρ/Dt − ρ0 (`density`), or the
    divergence-free solver's Dρ/Dt; writes this iteration's kr and adds the residual to the partial sums."""
    b = basis(k)
    T, vec3, xvec, vvec, S = b.dtype, b.vec3, b.xvec, b.vvec, b.S
    KernelCtx = kernel_ctx(T)
    velocity_divergence, divergence_rate = divergence_funcs(k)
    correct = projected_correction(T)
    zero, kr_in_x = b.zero, k.kr_in_x

    @k.codegen.kernel
    def source_pass(
        # Model:
        mass: T,
        h: T,
        rho0: T,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=T),
        bv: wp.array(dtype=vec3),  # moving: the boundary particles' velocities
        # State in:
        v: wp.array(dtype=vvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        rho: wp.array(dtype=T),  # density solve only
        a: wp.array(dtype=T),
        nb: S,
        kappa: wp.array(dtype=T),
        it: wp.array(dtype=wp.int32),  # [1]: the solver's iterations so far
        # In:
        dt: T,
        two_sided: int,
        relax: T,  # ω: the Jacobi update of kr scaled by it (1: DFSPH's)
        skip_from: int,  # it[0] ≥ skip_from: this is the capped last iteration, whose error nobody reads
        summed: int,  # 0: the warm start's mask pass, whose error nobody reads (its sums stay out of err_sum)
        # Out:
        x: wp.array(dtype=xvec),  # layout vec4_kappa: kr goes to x.w (other threads read only the position here)
        src: wp.array(dtype=T),
        kr: wp.array(dtype=T),
        err_sum: wp.array(dtype=wp.float64),
    ):
        i = wp.tid()
        if i >= n_active[0] or it[0] >= skip_from:
            return
        kern = KernelCtx()
        kern.mass = mass
        kern.h = h
        kern.ktab = nb.ktab
        kern.bpsi = bpsi
        if wp.static(density):
            div, n = velocity_divergence(i, kern, bx, x, v, nb, bv)
            rs = rho[i] + dt * div  # predicted density
            kk, e = correct(rs - rho0, relax * a[i] / (dt * dt), kappa[i], two_sided)
            src[i] = wp.max(rs - rho0, zero)
        else:
            s = divergence_rate(i, kern, bx, x, v, nb, bv)
            kk, e = correct(s, relax * a[i] / dt, kappa[i], two_sided)
            src[i] = wp.max(s, zero)
        kr[i] = kk
        if wp.static(kr_in_x):
            # other threads read x[i] whole (16 bytes) in this pass but use only its position, never w
            xo = x[i]
            x[i] = xvec(xo[0], xo[1], xo[2], kk)
        if e > zero and summed != 0:
            wp.atomic_add(err_sum, i % PARTIALS, wp.float64(e))

    return source_pass


@cache
def apply_pressure(k: KernelSpec):
    """v_i −= Δt Σ (the pressure acceleration of this iteration's kr); κ_i += kr_i; the solids' reactions."""
    b = basis(k)
    T, vec3, xvec, vvec, S = b.dtype, b.vec3, b.xvec, b.vvec, b.S
    gradW, mass_of, pos, vel, with_vel, at = b.gradW, b.mass_of, b.pos, b.vel, b.with_vel, b.at
    zero, kr_in_x, mirrored, has_boundary, n_maps, phased = b.zero, k.kr_in_x, k.mirrored, k.has_boundary, k.n_maps, k.phased
    mls = k.mls
    skip_zero = k.codegen.apply_skip_zero
    read_kr = skip_zero or not kr_in_x
    WB = T(k.boundary.weight)  # w
    SolidPush, start, push, flush = solid_push(k)

    @wp.struct
    class PressureCtx:
        mass: T
        h: T
        ktab: wp.array(dtype=T)
        kr: wp.array(dtype=T)
        ki: T
        bpsi: wp.array(dtype=T)
        bsolid: wp.array(dtype=wp.int32)
        force: wp.array(dtype=wp.vec3d)
        p: vec3
        mi: T
        bkr: wp.array(dtype=T)
        bmirror: wp.array(dtype=T)

    @wp.func
    def has_pressure(ctx: PressureCtx, i: int, j: int):
        # CodeGen.apply_skip_zero: no pressure on either side, skip the gather of x_j
        return not (ctx.ki == zero and at(ctx.kr, j) == zero)

    @wp.func
    def fluid_term(acc: vec3, ctx: PressureCtx, i: int, j: int, xj: xvec, d: vec3):
        kj = zero
        if wp.static(read_kr):
            kj = at(ctx.kr, j)
        if wp.static(kr_in_x):
            kj = xj[3]  # came with the position: no second gather
        return acc + gradW(d, wp.length(d), ctx.h, ctx.ktab) * (mass_of(xj, ctx.mass) * (ctx.ki + kj))

    @wp.func
    def boundary_term(acc: SolidPush, ctx: PressureCtx, i: int, bi: int, d: vec3):
        k = ctx.ki
        if wp.static(mls):
            # plus the boundary particle's own κ_b/ρ_b (its MLS fit), or κ_i/ρ_i mirrored where the fit fell back
            k = k + at(ctx.bkr, bi) + at(ctx.bmirror, bi) * ctx.ki
        gb = gradW(d, wp.length(d), ctx.h, ctx.ktab) * (at(ctx.bpsi, bi) * k)
        if wp.static(mirrored):
            gb = gb * WB
        return push(acc, gb, ctx.bsolid, bi, ctx.force, i, ctx.p, ctx.mi)

    over_fluid = fluid_sum(b, fluid_term, has_pressure if skip_zero else None)
    over_boundary = boundary_sum(b, boundary_term)
    over_maps = map_sum(b, boundary_term, n_maps)

    @k.codegen.kernel
    def apply_pressure(
        # Model:
        mass: T,
        h: T,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=T),
        bsolid: wp.array(dtype=wp.int32),
        # State in:
        x: wp.array(dtype=xvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        kr: wp.array(dtype=T),
        nb: S,
        inv_s: wp.array(dtype=T),  # phased: 1/s_i = ρ0/ρ0,k(i) (solver/fluid_phases.py); else a placeholder nobody reads
        bkr: wp.array(dtype=T),  # mls: each boundary particle's κ_b/ρ_b of this iteration (solver/mls_pressure.py); else a placeholder
        bmirror: wp.array(dtype=T),  # mls: 1 where its fit fell back to the fluid particle's own value
        # In:
        dt: T,
        # Out:
        v: wp.array(dtype=vvec),
        kappa: wp.array(dtype=T),  # Σ kr over the solve: the warm-start store
        force: wp.array(dtype=wp.vec3d),  # per probed solid s: FORCE_SLOTS partial forces, then as many torques
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        ki = kr[i]
        xi = x[i]
        p = pos(xi)
        ctx = PressureCtx()
        ctx.mass = mass
        ctx.h = h
        ctx.ktab = nb.ktab
        ctx.kr = kr
        ctx.ki = ki
        ctx.bpsi = bpsi
        ctx.bsolid = bsolid
        ctx.force = force
        ctx.p = p
        ctx.bkr = bkr
        ctx.bmirror = bmirror
        ci = b.query_cell(p, nb)
        dv = over_fluid(i, p, ci, nb, x, ctx, vec3())
        if wp.static(has_boundary and n_maps == 0):
            touched = ki != zero
            if wp.static(mls):
                touched = True  # the boundary's own pressure pushes a particle that has none
            if touched:
                ctx.mi = mass_of(xi, mass)
                acc = over_boundary(i, p, ci, nb, bx, ctx, start(dv))
                flush(acc, force, i, p, ctx.mi)
                dv = acc.dv
        if wp.static(n_maps > 0):
            if ki != zero:
                ctx.mi = mass_of(xi, mass)
                acc = start(dv)
                if wp.static(has_boundary):
                    acc = over_boundary(i, p, ci, nb, bx, ctx, acc)
                acc = over_maps(i, p, bx, bpsi, x.shape[0], ctx, acc)
                flush(acc, force, i, p, ctx.mi)
                dv = acc.dv
        if wp.static(phased):
            # kr carries s_i: the solids' reactions above (m·Ψ_b·kr ∇W) are those of i's mass s_i·m, its change is 1/s_i
            dv = dv * inv_s[i]
        vo = v[i]
        v[i] = with_vel(vo, vel(vo) - dv * dt)
        kappa[i] = kappa[i] + ki

    return apply_pressure


@cache
def warm_start_kr(k: KernelSpec):
    b = basis(k)
    T, xvec = b.dtype, b.xvec
    zero, kr_in_x = b.zero, k.kr_in_x

    @k.codegen.kernel
    def warm_start_kr(
        # State in:
        store: wp.array(dtype=T),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        src: wp.array(dtype=T),
        rho: wp.array(dtype=T),
        # In:
        clamp: T,
        scale: T,
        factor: T,
        only_compressed: int,
        rho_min: T,  # no warm start below this density (the free surface, splashes); 0: everywhere
        # Out:
        kr: wp.array(dtype=T),
        kappa: wp.array(dtype=T),
        x: wp.array(dtype=xvec),  # layout vec4_kappa: κ/ρ goes to x.w too
    ):
        # SPlisHSPlasH 2.x: start from half the clamped stored value where the particle is
        # compressed (resp. diverging), else from zero. `store` is Δt-independent; `scale` brings
        # it back to kr units for the current Δt.
        i = wp.tid()
        if i >= n_active[0]:
            return
        kk = zero
        if (src[i] > zero or only_compressed == 0) and rho[i] >= rho_min:
            kk = factor * wp.min(store[i], clamp) * scale
        kr[i] = kk
        kappa[i] = zero
        if wp.static(kr_in_x):
            xo = x[i]
            x[i] = xvec(xo[0], xo[1], xo[2], kk)

    return warm_start_kr


@cache
def zero_kappa(k: KernelSpec):
    T, zero = k.dtype, k.dtype(0.0)

    @k.codegen.kernel
    def zero_kappa(
        # State in:
        n_active: wp.array(dtype=wp.int32),
        # Out:
        kappa: wp.array(dtype=T),
    ):
        i = wp.tid()
        if i < n_active[0]:
            kappa[i] = zero

    return zero_kappa


@cache
def store_kappa(k: KernelSpec):
    T = k.dtype

    @k.codegen.kernel
    def store_kappa(
        # State in:
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        kappa: wp.array(dtype=T),
        # In:
        scale: T,
        blend: T,
        # Out:
        store: wp.array(dtype=T),
    ):
        # blend = 1: keep this step's κ; < 1: an exponential average over steps (the `filtered` warm start)
        i = wp.tid()
        if i < n_active[0]:
            store[i] = store[i] * (T(1.0) - blend) + kappa[i] * scale * blend

    return store_kappa


@cache
def solver_condition(k: KernelSpec):
    Stats = make_stats_struct(k.n_probed)

    @k.codegen.kernel
    def solver_condition(
        # State in:
        n_active: wp.array(dtype=wp.int32),  # [1]: particles inside the domain
        # Data in:
        prev_stats: wp.array(dtype=Stats),  # the previous step's (its max_speed)
        # In:
        scale: wp.float64,  # converts the mean source into the threshold's units
        threshold: wp.float64,
        min_iter: int,
        max_iter: int,
        advance: int,  # 0: the loop's start (the count starts from 0), 1: one more iteration done
        adapt_speed: wp.float64,  # > 0: adaptive threshold, η · clip(v_max / adapt_speed, lo, hi)
        adapt_lo: wp.float64,
        adapt_hi: wp.float64,
        stale_at_cap: int,  # 1: the source pass of the capped last iteration was skipped, keep the error it was computed from
        # Out:
        err_sum: wp.array(dtype=wp.float64),  # the partial sums, read and cleared for the next pass
        it: wp.array(dtype=wp.int32),
        cond: wp.array(dtype=wp.int32),
        err: wp.array(dtype=wp.float64),
    ):
        # One block (`wp.launch_tiled`, dim 1): decides whether the solver loop runs another
        # iteration, on the device, so the loop needs no host round trip (and can live in a graph's
        # conditional node). The block sums the partial slots together: one thread summing 2048
        # doubles took 94 µs, 1.5 ms of an 11.9 ms step (H100, benchmarks/NOTES.md).
        _blk, lane = wp.tid()
        # each thread sums its slots (strided: a warp's loads coalesce) and clears them for the next pass, then one
        # block sum of the threads' values
        part = wp.float64(0.0)
        for s in range(lane, PARTIALS, wp.block_dim()):
            part += err_sum[s]
            err_sum[s] = wp.float64(0.0)
        total = wp.tile_sum(wp.tile(part))[0]
        if lane == 0:
            n = int(0)
            if advance != 0:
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

    return solver_condition
