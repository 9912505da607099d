"""Surface tension of Akinci et al. 2013 ("Versatile surface tension and adhesion for SPH fluids"): cohesion and
curvature between fluid particles, added to the velocities after the other non-pressure forces.

    n_i = h Σ_j (m/ρ_j) ∇W_ij                                         (h: the support radius)
    a_i = Σ_j K_ij [−γ m C(|x_ij|) x_ij/|x_ij| − γ (n_i − n_j)],   K_ij = 2ρ0 / (ρ_i + ρ_j)
    C(r) = 32/(π h⁹) · { (h − r)³ r³ for h/2 < r ≤ h;  2 (h − r)³ r³ − h⁶/64 for 0 < r ≤ h/2;  0 beyond }

γ is `Physics.surface_tension` (SPlisHSPlasH's `surfaceTension` of this model). A scene without it builds none of
this (`SurfaceTension.of` gives None): the step has no extra pass. Adhesion to the boundary is not modelled.
"""

import math

import warp as wp

from .kernels import make_kernel_eval
from .neighbors import make_layout_funcs, make_nb_funcs

_CACHE: dict = {}


def make_surface_tension_kernels(dtype, features, cg):
    key = (dtype, features, cg)
    if key in _CACHE:
        return _CACHE[key]
    vec3 = wp.types.vector(3, dtype)
    W, gradW = make_kernel_eval(dtype, features.kernel_eval)
    xvec, vvec, L = make_layout_funcs(dtype, features.layout)
    pos, mass_of, vel, with_vel, density_of, load = L["pos"], L["mass_of"], L["vel"], L["with_vel"], L["density_of"], L["load"]
    N = make_nb_funcs(dtype, features.curve, features.table, features.perm, features.cells, cg.row_ranges, features.bcells,
                      features.bshared)
    S, NR, query_cell = N["S"], N["NR"], N["query_cell"]
    fluid_range, fluid_index, fluid_ok = N["fluid_range"], N["fluid_index"], N["fluid_ok"]
    zero = dtype(0.0)

    @wp.func
    def cohesion(r: dtype, h: dtype):
        c = dtype(32.0) / (dtype(math.pi) * h * h * h * h * h * h * h * h * h)
        q = (h - r) * (h - r) * (h - r) * r * r * r
        out = zero
        if r <= h and r > dtype(0.0):
            if dtype(2.0) * r > h:
                out = c * q
            else:
                out = c * (dtype(2.0) * q - h * h * h * h * h * h / dtype(64.0))
        return out

    @cg.kernel
    def normals(mass: dtype, h: dtype, x: wp.array(dtype=xvec), v: wp.array(dtype=vvec), rho: wp.array(dtype=dtype),
                n_active: wp.array(dtype=wp.int32), nb: S, normal: wp.array(dtype=vec3)):
        i = wp.tid()
        if i >= n_active[0]:
            return
        p = pos(x[i])
        ci = query_cell(p, nb)
        g = vec3()
        for c in range(NR):
            rg = fluid_range(nb, i, ci, c)
            for k in range(rg[0], rg[1]):
                j = fluid_index(nb, i, k)
                xj = load(x, j)
                d = p - pos(xj)
                if fluid_ok(nb, i, j, wp.dot(d, d)):
                    g += gradW(d, wp.length(d), h, nb.ktab) * (mass_of(xj, mass) / density_of(load(v, j), rho, j))
        normal[i] = g * h

    @cg.kernel
    def apply(mass: dtype, h: dtype, gamma: dtype, rho0: dtype, dt: dtype, x: wp.array(dtype=xvec), v: wp.array(dtype=vvec),
              rho: wp.array(dtype=dtype), normal: wp.array(dtype=vec3), n_active: wp.array(dtype=wp.int32), nb: S,
              v_out: wp.array(dtype=vvec)):
        i = wp.tid()
        if i >= n_active[0]:
            return
        vo = v[i]
        p = pos(x[i])
        ni = normal[i]
        rhoi = density_of(vo, rho, i)
        ci = query_cell(p, nb)
        acc = vec3()
        for c in range(NR):
            rg = fluid_range(nb, i, ci, c)
            for k in range(rg[0], rg[1]):
                j = fluid_index(nb, i, k)
                xj = load(x, j)
                d = p - pos(xj)
                if fluid_ok(nb, i, j, wp.dot(d, d)):
                    l = wp.length(d)
                    kij = dtype(2.0) * rho0 / (rhoi + density_of(load(v, j), rho, j))
                    a = -(ni - normal[j])
                    if l > dtype(1e-6) * h:
                        a -= d * (mass_of(xj, mass) * cohesion(l, h) / l)
                    acc += a * (kij * gamma)
        v_out[i] = with_vel(vo, vel(vo) + acc * dt)

    _CACHE[key] = {"normals": normals, "apply": apply}
    return _CACHE[key]


class SurfaceTension:
    """The pass and its scratch (the normals) for one simulation; the pass writes through the non-pressure pass's
    output buffer (`Data.v2`), free again once that pass has been copied back."""

    def __init__(self, model, backend, gamma: float, launch):
        self.model, self.gamma, self.launch = model, gamma, launch
        self.kernels = make_surface_tension_kernels(model.dtype, model.features, backend.codegen)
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
