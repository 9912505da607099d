"""The MLS boundary pressure's kernels (`physics.boundary_pressure = mls`; the model: docs/algorithm.md, "MLS boundary pressure").

Each boundary particle b gets the pressure coefficient κ_b/ρ_b of a weighted linear least-squares fit of its fluid
neighbours' κ/ρ, k(x) = k_b + ∇k·(x − x_b), with the weights W_bf (after Band, Gissler, Peer and Teschner 2018). The
fit is linear in the fluid's values with coefficients that depend only on the positions, so it is split in two:

- once a step (`moments`, `coefficients`): M_b = Σ_f W_bf q_f q_fᵀ with q_f = (1, (x_f − x_b)/h), and from it the
  row c_b with k_b = c_b · Σ_f W_bf k_f q_f (the fit's value at x_b, the gradient kept only where the neighbours span a
  direction), the fallback flag where they are too few, and the hydrostatic term of the directions they do not span;
- before every pressure apply (`gather`, `extrapolate`): the right-hand side Σ_f W_bf kr_f q_f of this iteration's kr,
  then kr_b = c_b · it.

The fluid → boundary sums go through the fluid particles' boundary neighbours (`neighbor_sum.boundary_sum`) with one
atomic add per pair: the lists are the fluid's, and a boundary particle's fluid neighbours are the fluid particles
that list it.
"""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure
from functools import cache

import warp as wp

from .basis import KernelSpec, basis
from .neighbor_sum import boundary_sum
from .solid_force import solid_push


@cache
def mls_types(dtype):
    vec4 = wp.types.vector(4, dtype)
    mat44 = wp.types.matrix((4, 4), dtype)
    mat33 = wp.types.matrix((3, 3), dtype)
    return vec4, mat44, mat33


@cache
def moments(k: KernelSpec):
    """M_b += W_ib q q^T for every fluid particle i and its boundary neighbours b (M zeroed before)."""
    b = basis(k)
    T, vec3, xvec, S = b.dtype, b.vec3, b.xvec, b.S
    W, pos = b.W, b.pos
    vec4, mat44, _ = mls_types(T)

    @wp.struct
    class MomentCtx:
        h: T
        ktab: wp.array(dtype=T)
        mom: wp.array(dtype=mat44)

    @wp.func
    def moment_term(acc: int, ctx: MomentCtx, i: int, bi: int, d: vec3):
        u = d / ctx.h  # (x_i − x_b)/h
        q = vec4(T(1.0), u[0], u[1], u[2])
        wp.atomic_add(ctx.mom, bi, wp.outer(q, q) * W(wp.length(d), ctx.h, ctx.ktab))
        return acc + 1

    over_boundary = boundary_sum(b, moment_term)

    @k.codegen.kernel
    def mls_moments(
        # Model:
        h: T,
        bx: wp.array(dtype=vec3),
        # State in:
        x: wp.array(dtype=xvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        nb: S,
        # Out:
        mom: wp.array(dtype=mat44),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        p = pos(x[i])
        ctx = MomentCtx()
        ctx.h = h
        ctx.ktab = nb.ktab
        ctx.mom = mom
        over_boundary(i, p, b.query_cell(p, nb), nb, bx, ctx, 0)

    return mls_moments


@cache
def coefficients(k: KernelSpec):
    """Per boundary particle: the fit's row c_b, the fallback flag, the hydrostatic term; zeroes the sums of the step."""
    T = k.dtype
    vec3 = wp.types.vector(3, T)
    vec4, mat44, mat33 = mls_types(T)
    zero, one = T(0.0), T(1.0)

    @wp.func
    def spanned(lam: T, tau: T):
        return lam > tau

    @k.codegen.kernel
    def mls_coefficients(
        # Model:
        h: T,
        rho0: T,
        gravity: vec3,
        # Data in:
        mom: wp.array(dtype=mat44),
        # In:
        min_weight: T,  # Σ_f W_bf below this: too few neighbours, the fluid particle's own value instead
        min_spread: T,  # an eigenvalue of the neighbours' weighted covariance (in h²) below this: a direction they do not span
        hydrostatic: int,  # 1: the directions not spanned carry the hydrostatic gradient ρ0 g
        # Out:
        coef: wp.array(dtype=vec4),
        mirror: wp.array(dtype=T),
        prior: wp.array(dtype=T),
        rhs: wp.array(dtype=vec4),
        bkr_sum: wp.array(dtype=T),
    ):
        bi = wp.tid()
        M = mom[bi]
        m0 = M[0, 0]
        rhs[bi] = vec4()
        bkr_sum[bi] = zero
        if m0 < min_weight or m0 <= zero:
            coef[bi] = vec4()
            mirror[bi] = one
            prior[bi] = zero
            return
        mu = vec3(M[0, 1], M[0, 2], M[0, 3]) / m0  # the neighbours' weighted centroid, from x_b, in h
        C = mat33()
        for r in range(3):
            for c in range(3):
                C[r, c] = M[r + 1, c + 1] / m0 - mu[r] * mu[c]
        Q, lam = wp.eig3(C)
        pmu = vec3()  # P μ, P the covariance's inverse on the spanned directions
        perp = vec3()  # μ's part in the directions not spanned
        for e in range(3):
            qe = vec3(Q[0, e], Q[1, e], Q[2, e])
            if spanned(lam[e], min_spread):
                pmu = pmu + qe * (wp.dot(qe, mu) / lam[e])
            else:
                perp = perp + qe * wp.dot(qe, mu)
        # k_b = k̄ − μ·g with g = P (Σ W k u / m0 − μ k̄), k̄ = Σ W k / m0: a row on (Σ W k, Σ W k u)
        coef[bi] = vec4((one + wp.dot(mu, pmu)) / m0, -pmu[0] / m0, -pmu[1] / m0, -pmu[2] / m0)
        mirror[bi] = zero
        pr = zero
        if hydrostatic != 0:
            # ∇(κ/ρ) = ∇p/ρ0² = g/ρ0 along what the fit cannot see: from the centroid back to x_b (x_b − x̄ = −h μ)
            pr = -h * wp.dot(perp, gravity) / rho0
        prior[bi] = pr

    return mls_coefficients


@cache
def gather(k: KernelSpec):
    """rhs_b += W_ib kr_i q for every fluid particle i with pressure this iteration and its boundary neighbours b."""
    b = basis(k)
    T, vec3, xvec, S = b.dtype, b.vec3, b.xvec, b.S
    W, pos = b.W, b.pos
    vec4, _, _ = mls_types(T)
    zero = b.zero

    @wp.struct
    class GatherCtx:
        h: T
        ktab: wp.array(dtype=T)
        rhs: wp.array(dtype=vec4)
        ki: T

    @wp.func
    def gather_term(acc: int, ctx: GatherCtx, i: int, bi: int, d: vec3):
        u = d / ctx.h
        wk = W(wp.length(d), ctx.h, ctx.ktab) * ctx.ki
        wp.atomic_add(ctx.rhs, bi, vec4(wk, wk * u[0], wk * u[1], wk * u[2]))
        return acc + 1

    over_boundary = boundary_sum(b, gather_term)

    @k.codegen.kernel
    def mls_gather(
        # Model:
        h: T,
        bx: wp.array(dtype=vec3),
        # State in:
        x: wp.array(dtype=xvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        kr: wp.array(dtype=T),
        nb: S,
        # Out:
        rhs: wp.array(dtype=vec4),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        ki = kr[i]
        if ki == zero:
            return
        p = pos(x[i])
        ctx = GatherCtx()
        ctx.h = h
        ctx.ktab = nb.ktab
        ctx.rhs = rhs
        ctx.ki = ki
        over_boundary(i, p, b.query_cell(p, nb), nb, bx, ctx, 0)

    return mls_gather


@cache
def extrapolate(k: KernelSpec):
    """kr_b = c_b · rhs_b, added to the step's sum; rhs cleared for the next apply."""
    T = k.dtype
    vec4, _, _ = mls_types(T)

    @k.codegen.kernel
    def mls_extrapolate(
        # Data in:
        coef: wp.array(dtype=vec4),
        # Out:
        rhs: wp.array(dtype=vec4),
        bkr: wp.array(dtype=T),
        bkr_sum: wp.array(dtype=T),
    ):
        bi = wp.tid()
        kb = wp.dot(coef[bi], rhs[bi])
        rhs[bi] = vec4()
        bkr[bi] = kb
        bkr_sum[bi] = bkr_sum[bi] + kb

    return mls_extrapolate


@cache
def prior_push(k: KernelSpec):
    """v_i −= Δt Σ_b Ψ_b k⊥_b ∇W_ib: the hydrostatic part of the boundary pressure the fit cannot see, once a step."""
    b = basis(k)
    T, vec3, xvec, vvec, S = b.dtype, b.vec3, b.xvec, b.vvec, b.S
    gradW, mass_of, pos, vel, with_vel, at = b.gradW, b.mass_of, b.pos, b.vel, b.with_vel, b.at
    SolidPush, start, push, flush = solid_push(k)

    @wp.struct
    class PriorCtx:
        h: T
        ktab: wp.array(dtype=T)
        bpsi: wp.array(dtype=T)
        bsolid: wp.array(dtype=wp.int32)
        prior: wp.array(dtype=T)
        force: wp.array(dtype=wp.vec3d)
        p: vec3
        mi: T

    @wp.func
    def prior_term(acc: SolidPush, ctx: PriorCtx, i: int, bi: int, d: vec3):
        gb = gradW(d, wp.length(d), ctx.h, ctx.ktab) * (at(ctx.bpsi, bi) * at(ctx.prior, bi))
        return push(acc, gb, ctx.bsolid, bi, ctx.force, i, ctx.p, ctx.mi)

    over_boundary = boundary_sum(b, prior_term)

    @k.codegen.kernel
    def mls_prior_push(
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
        nb: S,
        prior: wp.array(dtype=T),
        # In:
        dt: T,
        # Out:
        v: wp.array(dtype=vvec),
        force: wp.array(dtype=wp.vec3d),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        xi = x[i]
        p = pos(xi)
        ctx = PriorCtx()
        ctx.h = h
        ctx.ktab = nb.ktab
        ctx.bpsi = bpsi
        ctx.bsolid = bsolid
        ctx.prior = prior
        ctx.force = force
        ctx.p = p
        ctx.mi = mass_of(xi, mass)
        acc = over_boundary(i, p, b.query_cell(p, nb), nb, bx, ctx, start(vec3()))
        flush(acc, force, i, p, ctx.mi)
        vo = v[i]
        v[i] = with_vel(vo, vel(vo) - acc.dv * dt)

    return mls_prior_push
