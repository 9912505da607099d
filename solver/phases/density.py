"""Density and the DFSPH factor: ρ_i = Σ m W_ij + Σ Ψ_b W_ib and ``a_i = α_i/ρ_i =
1/(|Σ m∇W_ij + Σ Ψ_b∇W_ib|² + Σ|m∇W_ij|²)`` (docs/algorithm.md), and the velocity divergence the solvers'
sources read, ``Dρ_i/Dt = Σ_j m (v_i − v_j)·∇W_ij + Σ_b Ψ_b (v_i − v_b)·∇W_ib`` (v_b = 0 unless a solid moves)."""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure
from functools import cache

import warp as wp

from .basis import KernelSpec, basis
from .neighbor_sum import boundary_sum, fluid_sum, map_sum

# SPlisHSPlasH's free-surface rule for the divergence solver: fewer neighbours, no correction (at h = 2d; a wider support
# scales it with the support's volume: `KernelSpec.min_divergence_neighbors`, solver/support.py)
MIN_DIVERGENCE_NEIGHBORS = 20


@cache
def kernel_ctx(dtype):
    """What a term that only evaluates W and ∇W reads."""

    @wp.struct
    class KernelCtx:
        mass: dtype  # the fluid particles' mass (layout vec4: x.w instead)
        h: dtype
        ktab: wp.array(dtype=dtype)  # kernel_eval=table: the W / ∇W samples
        bpsi: wp.array(dtype=dtype)  # Ψ_b of the boundary particles

    return KernelCtx


@cache
def density_funcs(k: KernelSpec):
    """`density_and_alpha(i, …)`: writes ρ_i (and v.w with vec4) and a_i."""
    b = basis(k)
    T, vec3, xvec, vvec, S = b.dtype, b.vec3, b.xvec, b.vvec, b.S
    W, gradW, mass_of, pos, with_density, at = b.W, b.gradW, b.mass_of, b.pos, b.with_density, b.at
    zero = b.zero
    KernelCtx = kernel_ctx(T)
    mirrored, has_boundary, rho_in_v, n_maps = k.mirrored, k.has_boundary, k.rho_in_v, k.n_maps
    WB_EXTRA = T(k.boundary.weight - 1.0)  # w − 1: α's denominator is (G_f + G_b)·(G_f + w·G_b) + Σ|m∇W|²

    @wp.struct
    class DensitySum:
        r: T  # ρ
        g: vec3  # Σ m∇W over the fluid (and Ψ∇W over the boundary, unless mirrored)
        gb: vec3  # mirrored: Σ Ψ∇W over the boundary
        g2: T  # Σ |m∇W|² over the fluid

    @wp.func
    def fluid_term(acc: DensitySum, ctx: KernelCtx, i: int, j: int, xj: xvec, d: vec3):
        l = wp.length(d)
        mj = mass_of(xj, ctx.mass)
        gw = gradW(d, l, ctx.h, ctx.ktab) * mj
        out = acc
        out.r = acc.r + mj * W(l, ctx.h, ctx.ktab)
        out.g = acc.g + gw
        out.g2 = acc.g2 + wp.dot(gw, gw)
        return out

    @wp.func
    def boundary_term(acc: DensitySum, ctx: KernelCtx, i: int, bi: int, d: vec3):
        l = wp.length(d)
        out = acc
        psi = at(ctx.bpsi, bi)
        out.r = acc.r + psi * W(l, ctx.h, ctx.ktab)
        if wp.static(mirrored):
            out.gb = acc.gb + gradW(d, l, ctx.h, ctx.ktab) * psi
        else:
            out.g = acc.g + gradW(d, l, ctx.h, ctx.ktab) * psi
        return out

    over_fluid = fluid_sum(b, fluid_term)
    over_boundary = boundary_sum(b, boundary_term)
    over_maps = map_sum(b, boundary_term, n_maps)

    @wp.func
    def density_and_alpha(i: int, ctx: KernelCtx, bx: wp.array(dtype=vec3), x: wp.array(dtype=xvec), nb: S,
                          rho: wp.array(dtype=T), a: wp.array(dtype=T), v: wp.array(dtype=vvec)):
        xi = x[i]
        p = pos(xi)
        acc = DensitySum()
        acc.r = mass_of(xi, ctx.mass) * W(zero, ctx.h, ctx.ktab)
        acc.g = vec3()
        acc.gb = vec3()
        acc.g2 = zero
        ci = b.query_cell(p, nb)
        acc = over_fluid(i, p, ci, nb, x, ctx, acc)
        if wp.static(has_boundary):
            acc = over_boundary(i, p, ci, nb, bx, ctx, acc)
        if wp.static(n_maps > 0):
            acc = over_maps(i, p, bx, ctx.bpsi, x.shape[0], ctx, acc)
        g = acc.g
        if wp.static(mirrored):
            g = g + acc.gb
            den = wp.dot(g, g + acc.gb * WB_EXTRA) + acc.g2
        else:
            den = wp.dot(g, g) + acc.g2
        r = acc.r
        rho[i] = r
        if wp.static(rho_in_v):
            v[i] = with_density(v[i], r)
        # guard: an isolated particle has no gradient to act on
        scale = ctx.mass * T(8.0 / 3.141592653589793) / (ctx.h * ctx.h * ctx.h * ctx.h)
        if den > T(1.0e-6) * scale * scale:
            a[i] = T(1.0) / den
        else:
            a[i] = zero

    return density_and_alpha


@cache
def divergence_funcs(k: KernelSpec):
    """(velocity_divergence, divergence_rate): Dρ_i/Dt and the neighbours it summed over; and the divergence
    solver's Dρ/Dt, zero where too few neighbours to trust it (the free surface, splashes)."""
    b = basis(k)
    T, vec3, xvec, vvec, S = b.dtype, b.vec3, b.xvec, b.vvec, b.S
    gradW, mass_of, pos, vel, load, at = b.gradW, b.mass_of, b.pos, b.vel, b.load, b.at
    zero = b.zero
    KernelCtx = kernel_ctx(T)
    has_boundary, moving, n_maps = k.has_boundary, k.moving, k.n_maps
    min_neighbors = k.min_divergence_neighbors

    @wp.struct
    class DivergenceCtx:
        kern: KernelCtx
        v: wp.array(dtype=vvec)
        vi: vec3
        bv: wp.array(dtype=vec3)  # moving: the boundary particles' velocities

    @wp.struct
    class DivergenceSum:
        s: T
        n: int

    @wp.func
    def fluid_term(acc: DivergenceSum, ctx: DivergenceCtx, i: int, j: int, xj: xvec, d: vec3):
        out = acc
        out.s = acc.s + mass_of(xj, ctx.kern.mass) * wp.dot(ctx.vi - vel(load(ctx.v, j)), gradW(d, wp.length(d), ctx.kern.h, ctx.kern.ktab))
        out.n = acc.n + 1
        return out

    @wp.func
    def boundary_term(acc: DivergenceSum, ctx: DivergenceCtx, i: int, bi: int, d: vec3):
        out = acc
        if wp.static(moving):
            out.s = acc.s + at(ctx.kern.bpsi, bi) * wp.dot(ctx.vi - ctx.bv[bi], gradW(d, wp.length(d), ctx.kern.h, ctx.kern.ktab))
        else:
            out.s = acc.s + at(ctx.kern.bpsi, bi) * wp.dot(ctx.vi, gradW(d, wp.length(d), ctx.kern.h, ctx.kern.ktab))
        out.n = acc.n + 1
        return out

    over_fluid = fluid_sum(b, fluid_term)
    over_boundary = boundary_sum(b, boundary_term)
    over_maps = map_sum(b, boundary_term, n_maps)

    @wp.func
    def velocity_divergence(i: int, kern: KernelCtx, bx: wp.array(dtype=vec3), x: wp.array(dtype=xvec), v: wp.array(dtype=vvec), nb: S,
                            bv: wp.array(dtype=vec3)):
        p = pos(x[i])
        ctx = DivergenceCtx()
        ctx.kern = kern
        ctx.v = v
        ctx.vi = vel(v[i])
        ctx.bv = bv
        acc = DivergenceSum()
        acc.s = zero
        acc.n = 0
        ci = b.query_cell(p, nb)
        acc = over_fluid(i, p, ci, nb, x, ctx, acc)
        if wp.static(has_boundary):
            acc = over_boundary(i, p, ci, nb, bx, ctx, acc)
        if wp.static(n_maps > 0):
            acc = over_maps(i, p, bx, kern.bpsi, x.shape[0], ctx, acc)
        return acc.s, acc.n

    @wp.func
    def divergence_rate(i: int, kern: KernelCtx, bx: wp.array(dtype=vec3), x: wp.array(dtype=xvec), v: wp.array(dtype=vvec), nb: S,
                        bv: wp.array(dtype=vec3)):
        s = zero
        div, n = velocity_divergence(i, kern, bx, x, v, nb, bv)
        if n >= wp.static(min_neighbors):
            s = div
        return s

    return velocity_divergence, divergence_rate


@cache
def density_alpha(k: KernelSpec, with_mask: bool):
    """ρ and a of every particle; `with_mask`: also the `splishsplash` divergence warm start's mask
    (CodeGen.fuse_divergence_mask)."""
    b = basis(k)
    T, vec3, xvec, vvec, S = b.dtype, b.vec3, b.xvec, b.vvec, b.S
    KernelCtx = kernel_ctx(T)
    density_and_alpha = density_funcs(k)
    _, divergence_rate = divergence_funcs(k)
    zero = b.zero

    @k.codegen.kernel
    def density_alpha(
        # Model:
        mass: T,
        h: T,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=T),
        bv: wp.array(dtype=vec3),  # moving: the boundary particles' velocities
        # State in:
        x: wp.array(dtype=xvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        nb: S,
        # Out:
        rho: wp.array(dtype=T),
        a: wp.array(dtype=T),
        v: wp.array(dtype=vvec),  # layout vec4: ρ goes to v.w too
        src: wp.array(dtype=T),  # with_mask: the divergence warm start's mask, max(Dρ/Dt, 0) as divergence_source writes it
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        kern = KernelCtx()
        kern.mass = mass
        kern.h = h
        kern.ktab = nb.ktab
        kern.bpsi = bpsi
        density_and_alpha(i, kern, bx, x, nb, rho, a, v)
        if wp.static(with_mask):
            # it needs only the velocities before the solve, which this kernel leaves alone (it writes v.w,
            # the density; velocity_divergence reads v.xyz)
            src[i] = wp.max(divergence_rate(i, kern, bx, x, v, nb, bv), zero)

    return density_alpha
