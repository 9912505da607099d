"""Particle shifting (`Physics.shifting`; docs/algorithm.md, "Particle shifting"): once a step, after the density solve and
before x += Δt v, every fluid particle moves down the gradient of the particle concentration (Lind et al. 2012):

    C_i  = Σ_j V_j W_ij + Σ_b (Ψ_b/ρ0) W_ib                       (V_j = m_j/ρ0: C = ρ/ρ0 of the density sum)
    G_i  = Σ_j V_j (1 + R (W_ij/W(d))⁴) ∇W_ij + the same over b     (Lind et al.'s anti-clumping factor)
    δr_i = −D G_i,  D = A h² (fixed) or A h |v_i| Δt (speed),  |δr_i| ≤ max_shift · d

The boundary particles (and volume maps' virtual particles) count in C like fluid, so a particle near a wall is pushed
off it, never into it; with `near_walls: along` the part of δr_i along the boundary's own share of ∇C is removed
instead, so a particle next to a wall slides along it, neither off nor in. Where C_i < surface_concentration (a free
surface within about two layers), the part of δr_i along n = ∇C/|∇C| (the plain gradient) is removed: such a particle
slides along the surface, neither out of it nor in.
The velocities are not corrected for the move. A scene without shifting builds none of this (`ParticleShift.of`: None).
"""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure
from functools import cache

import warp as wp

from ..kernels import reference_w
from .basis import KernelSpec, basis
from .neighbor_sum import boundary_sum, fluid_sum, map_sum


@cache
def shift_kernel(k: KernelSpec):
    b = basis(k)
    T, vec3, xvec, vvec, S = b.dtype, b.vec3, b.xvec, b.vvec, b.S
    W, gradW, mass_of, pos, vel, with_pos, lost, at = b.W, b.gradW, b.mass_of, b.pos, b.vel, b.with_pos, b.lost, b.at
    has_boundary, n_maps = k.has_boundary, k.n_maps

    @wp.struct
    class Concentration:
        c: T  # C_i
        g: vec3  # ∇C_i
        gr: vec3  # ∇C_i with the anti-clumping factor
        gb: vec3  # the boundary's part of ∇C_i

    @wp.struct
    class Ctx:
        mass: T
        inv_rho0: T
        h: T
        ktab: wp.array(dtype=T)
        bpsi: wp.array(dtype=T)
        inv_wd: T  # 1/W(d)
        repulsion: T  # R

    @wp.func
    def add(acc: Concentration, ctx: Ctx, vol: T, d: vec3):
        l = wp.length(d)
        w = W(l, ctx.h, ctx.ktab)
        gw = gradW(d, l, ctx.h, ctx.ktab) * vol
        q = w * ctx.inv_wd
        out = acc
        out.c = acc.c + vol * w
        out.g = acc.g + gw
        out.gr = acc.gr + gw * (T(1.0) + ctx.repulsion * q * q * q * q)
        return out

    @wp.func
    def fluid_term(acc: Concentration, ctx: Ctx, i: int, j: int, xj: xvec, d: vec3):
        return add(acc, ctx, mass_of(xj, ctx.mass) * ctx.inv_rho0, d)

    @wp.func
    def boundary_term(acc: Concentration, ctx: Ctx, i: int, bi: int, d: vec3):
        vol = at(ctx.bpsi, bi) * ctx.inv_rho0
        out = add(acc, ctx, vol, d)
        out.gb = acc.gb + gradW(d, wp.length(d), ctx.h, ctx.ktab) * vol
        return out

    over_fluid = fluid_sum(b, fluid_term)
    over_boundary = boundary_sum(b, boundary_term)
    over_maps = map_sum(b, boundary_term, n_maps)

    @k.codegen.kernel
    def shift(
        # Model:
        mass: T,
        h: T,
        rho0: T,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=T),
        # State in:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        nb: S,
        # In:
        d_fixed: T,  # A h² (diffusion fixed; else 0)
        d_speed: T,  # A h Δt (diffusion speed; else 0)
        inv_wd: T,
        repulsion: T,
        surface_c: T,
        along_walls: int,  # 1: the part of δr along the boundary's own ∇C removed (`near_walls: along`)
        max_shift: T,  # [m]
        # Out:
        x_out: wp.array(dtype=xvec),  # every slot: the shifted position (the others copied)
    ):
        i = wp.tid()
        xi = x[i]
        if i >= n_active[0]:
            x_out[i] = xi
            return
        if lost(nb, i):
            x_out[i] = xi
            return
        p = pos(xi)
        ctx = Ctx()
        ctx.mass = mass
        ctx.inv_rho0 = T(1.0) / rho0
        ctx.h = h
        ctx.ktab = nb.ktab
        ctx.bpsi = bpsi
        ctx.inv_wd = inv_wd
        ctx.repulsion = repulsion
        acc = Concentration()
        acc.c = mass_of(xi, mass) * ctx.inv_rho0 * W(T(0.0), h, nb.ktab)
        acc.g = vec3()
        acc.gr = vec3()
        acc.gb = vec3()
        ci = b.query_cell(p, nb)
        acc = over_fluid(i, p, ci, nb, x, ctx, acc)
        if wp.static(has_boundary):
            acc = over_boundary(i, p, ci, nb, bx, ctx, acc)
        if wp.static(n_maps > 0):
            acc = over_maps(i, p, bx, bpsi, x.shape[0], ctx, acc)
        dr = acc.gr * (-(d_fixed + d_speed * wp.length(vel(v[i]))))
        if acc.c < surface_c:
            gl = wp.length(acc.g)
            if gl > T(0.0):
                n = acc.g / gl
                dr = dr - n * wp.dot(dr, n)
        if along_walls != 0:
            bl = wp.length(acc.gb)
            if bl > T(0.0):
                wall_n = acc.gb / bl
                dr = dr - wall_n * wp.dot(dr, wall_n)
        l = wp.length(dr)
        if l > max_shift:
            dr = dr * (max_shift / l)
        x_out[i] = with_pos(xi, p + dr)

    return shift


class ParticleShift:
    """The shifting pass of one simulation: the shifted positions into `Data.x2` (free between sorts), copied back."""

    def __init__(self, model, spec: KernelSpec, settings, bx, bpsi, launch):
        self.model, self.settings, self.bx, self.bpsi, self.launch = model, settings, bx, bpsi, launch
        self.kernel = shift_kernel(spec)
        self.inv_wd = 1.0 / float(reference_w(model.spacing, model.h, model.kernel))

    @staticmethod
    def of(model, spec: KernelSpec, bx, bpsi, launch) -> "ParticleShift | None":
        """The pass, or None where the scene shifts nothing (method none, or A = 0)."""
        settings = getattr(model, "shifting", None)
        if settings is None or not settings.enabled:
            return None
        return ParticleShift(model, spec, settings, bx, bpsi, launch)

    def apply(self, state, data, dt: float) -> None:
        m, s, d, T, c = self.model, state, data, self.model.dtype, self.settings
        fixed = c.diffusion == "fixed"
        self.launch(self.kernel, s, mass=T(m.mass), h=T(m.h), rho0=T(m.rho0), bx=self.bx, bpsi=self.bpsi, x=s.x, v=s.v,
                    n_active=s.n_active, nb=d.nb, d_fixed=T(c.coefficient * m.h * m.h if fixed else 0.0),
                    d_speed=T(0.0 if fixed else c.coefficient * m.h * dt), inv_wd=T(self.inv_wd), repulsion=T(c.repulsion),
                    surface_c=T(c.surface_concentration), along_walls=int(c.near_walls == "along"),
                    max_shift=T(c.max_shift * m.spacing), x_out=d.x2)
        wp.copy(s.x, d.x2)
