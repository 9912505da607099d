"""Surface tension of Akinci et al. 2013 ("Versatile surface tension and adhesion for SPH fluids"): cohesion and
curvature between fluid particles, added to the velocities after the other non-pressure forces.

    n_i = h Σ_j (m/ρ_j) ∇W_ij                                         (h: the support radius)
    a_i = Σ_j K_ij [−γ m C(|x_ij|) x_ij/|x_ij| − γ (n_i − n_j)],   K_ij = 2ρ0 / (ρ_i + ρ_j)
    C(r) = 32/(π h⁹) · { (h − r)³ r³ for h/2 < r ≤ h;  2 (h − r)³ r³ − h⁶/64 for 0 < r ≤ h/2;  0 beyond }

γ is `Physics.surface_tension` (SPlisHSPlasH's `surfaceTension` of this model). A scene without it builds none of
this (`SurfaceTension.of` gives None): the step has no extra pass. Adhesion to the boundary is not modelled.
"""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure
import math
from functools import cache

import warp as wp

from .phases.basis import KernelSpec, basis
from .phases.neighbor_sum import fluid_sum


@cache
def surface_tension_kernels(k: KernelSpec):
    b = basis(k)
    T, vec3, xvec, vvec, S = b.dtype, b.vec3, b.xvec, b.vvec, b.S
    gradW, mass_of, pos, vel, with_vel, load, density_of = b.gradW, b.mass_of, b.pos, b.vel, b.with_vel, b.load, b.density_of

    @wp.func
    def cohesion(r: T, h: T):
        c = T(32.0) / (T(math.pi) * h * h * h * h * h * h * h * h * h)
        q = (h - r) * (h - r) * (h - r) * r * r * r
        out = T(0.0)
        if r <= h and r > T(0.0):
            if T(2.0) * r > h:
                out = c * q
            else:
                out = c * (T(2.0) * q - h * h * h * h * h * h / T(64.0))
        return out

    @wp.struct
    class NormalCtx:
        mass: T
        h: T
        ktab: wp.array(dtype=T)
        v: wp.array(dtype=vvec)
        rho: wp.array(dtype=T)

    @wp.func
    def normal_term(acc: vec3, ctx: NormalCtx, i: int, j: int, xj: xvec, d: vec3):
        return acc + gradW(d, wp.length(d), ctx.h, ctx.ktab) * (mass_of(xj, ctx.mass) / density_of(load(ctx.v, j), ctx.rho, j))

    @wp.struct
    class TensionCtx:
        mass: T
        h: T
        rho0: T
        gamma: T
        v: wp.array(dtype=vvec)
        rho: wp.array(dtype=T)
        normal: wp.array(dtype=vec3)
        ni: vec3
        rhoi: T

    @wp.func
    def tension_term(acc: vec3, ctx: TensionCtx, i: int, j: int, xj: xvec, d: vec3):
        l = wp.length(d)
        kij = T(2.0) * ctx.rho0 / (ctx.rhoi + density_of(load(ctx.v, j), ctx.rho, j))
        a = -(ctx.ni - ctx.normal[j])
        if l > T(1e-6) * ctx.h:
            a = a - d * (mass_of(xj, ctx.mass) * cohesion(l, ctx.h) / l)
        return acc + a * (kij * ctx.gamma)

    over_normals = fluid_sum(b, normal_term)
    over_tension = fluid_sum(b, tension_term)

    @k.codegen.kernel
    def normals(
        # Model:
        mass: T,
        h: T,
        # State in:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        rho: wp.array(dtype=T),
        nb: S,
        # Out:
        normal: wp.array(dtype=vec3),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        p = pos(x[i])
        ctx = NormalCtx()
        ctx.mass = mass
        ctx.h = h
        ctx.ktab = nb.ktab
        ctx.v = v
        ctx.rho = rho
        normal[i] = over_normals(i, p, b.query_cell(p, nb), nb, x, ctx, vec3()) * h

    @k.codegen.kernel
    def tension(
        # Model:
        mass: T,
        h: T,
        rho0: T,
        gamma: T,
        # State in:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        rho: wp.array(dtype=T),
        nb: S,
        normal: wp.array(dtype=vec3),
        # In:
        dt: T,
        # Out:
        v_out: wp.array(dtype=vvec),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        vo = v[i]
        p = pos(x[i])
        ctx = TensionCtx()
        ctx.mass = mass
        ctx.h = h
        ctx.rho0 = rho0
        ctx.gamma = gamma
        ctx.v = v
        ctx.rho = rho
        ctx.normal = normal
        ctx.ni = normal[i]
        ctx.rhoi = density_of(vo, rho, i)
        acc = over_tension(i, p, b.query_cell(p, nb), nb, x, ctx, vec3())
        v_out[i] = with_vel(vo, vel(vo) + acc * dt)

    return {"normals": normals, "apply": tension}


class SurfaceTension:
    """The pass and its scratch (the normals) for one simulation; the pass writes through the non-pressure pass's
    output buffer (`Data.v2`), free again once that pass has been copied back."""

    def __init__(self, model, backend, gamma: float, launch):
        self.model, self.gamma, self.launch = model, gamma, launch
        self.kernels = surface_tension_kernels(KernelSpec.of(model, backend))
        self.normal = None

    @staticmethod
    def of(model, backend, launch) -> "SurfaceTension | None":
        """The pass, or None where the scene has none (γ = 0)."""
        gamma = float(getattr(model, "surface_tension", 0.0))
        if gamma <= 0.0:
            return None
        return SurfaceTension(model, backend, gamma, launch)

    def allocate(self, capacity: int) -> None:
        self.normal = wp.zeros(capacity, dtype=self.model.vec3, device=self.model.device)

    def apply(self, state, data, dt: float) -> None:
        m, s, d = self.model, state, data
        T = m.dtype
        if self.normal is None or self.normal.shape[0] < s.capacity:
            self.allocate(s.capacity)
        self.launch(self.kernels["normals"], s, mass=T(m.mass), h=T(m.h), x=s.x, v=s.v, rho=d.rho, n_active=s.n_active, nb=d.nb,
                    normal=self.normal)
        self.launch(self.kernels["apply"], s, mass=T(m.mass), h=T(m.h), gamma=T(self.gamma), rho0=T(m.rho0), dt=T(dt), x=s.x,
                    v=s.v, rho=d.rho, normal=self.normal, n_active=s.n_active, nb=d.nb, v_out=d.v2)
        wp.copy(s.v, d.v2)
