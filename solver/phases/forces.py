"""The non-pressure forces: gravity, XSPH viscosity ``v_i += c Σ_j (m/ρ_j)(v_j − v_i) W_ij`` (c dimensionless),
the settling phase's damping, and the mirrored boundary pressure's hydrostatic push (`BoundaryPressure`)."""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure
from functools import cache

import warp as wp

from .basis import KernelSpec, basis
from .neighbor_sum import boundary_sum, fluid_sum
from .solid_force import solid_push


@cache
def non_pressure(k: KernelSpec):
    b = basis(k)
    T, vec3, xvec, vvec, S = b.dtype, b.vec3, b.xvec, b.vvec, b.S
    W, gradW, mass_of, pos, vel, with_vel, load, density_of = b.W, b.gradW, b.mass_of, b.pos, b.vel, b.with_vel, b.load, b.density_of
    hydrostatic, viscous = k.hydrostatic, k.viscous
    WB_EXTRA = T(k.boundary.weight - 1.0)  # w − 1
    SolidPush, start, push, flush = solid_push(k)

    @wp.struct
    class ViscosityCtx:
        mass: T
        h: T
        ktab: wp.array(dtype=T)
        v: wp.array(dtype=vvec)
        rho: wp.array(dtype=T)
        vi: vec3  # v_i after the damping
        keep: T  # 1 − damping

    @wp.func
    def viscosity_term(acc: vec3, ctx: ViscosityCtx, i: int, j: int, xj: xvec, d: vec3):
        vj = load(ctx.v, j)
        return acc + (vel(vj) * ctx.keep - ctx.vi) * (mass_of(xj, ctx.mass) / density_of(vj, ctx.rho, j) * W(wp.length(d), ctx.h, ctx.ktab))

    @wp.struct
    class HydrostaticCtx:
        h: T
        ktab: wp.array(dtype=T)
        bx: wp.array(dtype=vec3)
        bpsi: wp.array(dtype=T)
        bsolid: wp.array(dtype=wp.int32)
        force: wp.array(dtype=wp.vec3d)
        gravity: vec3
        coef: T  # (w − 1) ρ0 / ρ_i²
        p: vec3
        mi: T

    @wp.func
    def hydrostatic_term(acc: SolidPush, ctx: HydrostaticCtx, i: int, bi: int, d: vec3):
        gb = gradW(d, wp.length(d), ctx.h, ctx.ktab) * (ctx.bpsi[bi] * ctx.coef * wp.dot(ctx.gravity, ctx.bx[bi] - ctx.p))
        return push(acc, gb, ctx.bsolid, bi, ctx.force, i, ctx.p, ctx.mi)

    over_fluid = fluid_sum(b, viscosity_term)
    over_boundary = boundary_sum(b, hydrostatic_term)

    @k.codegen.kernel
    def non_pressure(
        # Model:
        mass: T,
        h: T,
        rho0: T,
        gravity: vec3,
        visc: T,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=T),
        bsolid: wp.array(dtype=wp.int32),
        # State in:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        rho: wp.array(dtype=T),
        nb: S,
        # In:
        dt: T,
        damping: T,  # the settling phase only: this fraction of the velocity is removed first
        # Out:
        v_out: wp.array(dtype=vvec),
        force: wp.array(dtype=wp.vec3d),  # per probed solid: the hydrostatic boundary term's reaction (with BoundaryPressure.hydrostatic)
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        vo = v[i]
        vi = vel(vo) * (T(1.0) - damping)
        dhyd = vec3()
        if wp.static(hydrostatic):
            # the mirrored boundary pressure's part beyond p_i: (w − 1) Ψ_b ρ0 g·(x_b − x_i)/ρ_i² ∇W_ib, a fixed push per
            # configuration, applied once here (the solves then correct what is left)
            xi = x[i]
            p = pos(xi)
            ci = b.query_cell(p, nb)
            hc = HydrostaticCtx()
            hc.h = h
            hc.ktab = nb.ktab
            hc.bx = bx
            hc.bpsi = bpsi
            hc.bsolid = bsolid
            hc.force = force
            hc.gravity = gravity
            hc.coef = WB_EXTRA * rho0 / (rho[i] * rho[i])
            hc.p = p
            hc.mi = mass_of(xi, mass)
            acc = over_boundary(i, p, ci, nb, bx, hc, start(dhyd))
            flush(acc, force, i, p, hc.mi)
            dhyd = acc.dv
        dvis = vec3()
        if wp.static(viscous):
            p = pos(x[i])
            ci = b.query_cell(p, nb)
            vc = ViscosityCtx()
            vc.mass = mass
            vc.h = h
            vc.ktab = nb.ktab
            vc.v = v
            vc.rho = rho
            vc.vi = vi
            vc.keep = T(1.0) - damping
            dvis = over_fluid(i, p, ci, nb, x, vc, dvis)
        v_out[i] = with_vel(vo, vi + gravity * dt + dvis * visc - dhyd * dt)

    return non_pressure
