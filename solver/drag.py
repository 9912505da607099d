"""Air drag on the fluid's particles (`Physics.drag`; the models: docs/algorithm.md, "Air drag"), as SPlisHSPlasH 2.19's
DragForce_Gissler2017 (dragMethod 2) and DragForce_Macklin2014 (dragMethod 1) compute it, with the air's velocity v_a:

    gissler2017:   a_i = k ρ_a/(2 m) · C_D,i A_i · |v_rel| v_rel,   v_rel = v_a − v_i
                   (a droplet's drag coefficient and cross-section, blended towards a flat face of d² by the neighbour
                   count and cut to nothing where a neighbour lies upstream)
    macklin2014:   a_i = −k/m · (v_i − v_a) (1 − ρ_i/ρ0)

k is `Drag.coefficient`. Both are evaluated on the velocities before gravity and viscosity and added beside them (as
SPlisHSPlasH sums its non-pressure accelerations from one velocity field): the pass adds Δt a_i into the non-pressure
pass's output (`Data.v2`) before that is copied back. A scene without drag builds none of this (`Drag.of` gives None).
"""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure
import math
from dataclasses import dataclass
from functools import cache

import warp as wp

from .errors import ConfigError
from .phases.basis import KernelSpec, basis
from .phases.neighbor_sum import boundary_sum, fluid_sum, map_sum

# Gissler et al. 2017's constants as SPlisHSPlasH 2.19 fixes them (DragForce_Gissler2017.h): air at 20 °C, water's
# surface tension and viscosity, and the paper's coefficients of its droplet-deformation model (its Table 1)
RHO_AIR = 1.2041  # ρ_a [kg/m³]
MU_AIR = 0.00001845  # μ_a [Pa s]
SIGMA = 0.0724  # σ of water [N/m]
MU_LIQUID = 0.00102  # μ_l of water [Pa s]
C_F, C_K, C_D, C_B = 1.0 / 3.0, 8.0, 5.0, 0.5
N_FULL = 38.0  # neighbours of a particle inside the fluid in the paper's set-up; 2/3 of it counts as fully surrounded
RE_FLOOR = 0.1  # the Reynolds number's lower bound (halved: Re = 2·max(ρ_a|v|L/μ_a, 0.1))
RE_NEWTON = 1000.0  # above it a sphere's drag coefficient is the constant 0.424
CD_NEWTON = 0.424
LIU = 2.632  # Liu et al.'s growth of the drag coefficient with the droplet's deformation
STILL = 1.0e-6  # |v_rel| [m/s] at or below which no drag acts (and no direction is defined)


@dataclass(frozen=True)
class GisslerConstants:
    """What the model fixes per scene from the spacing d and ρ0 (double precision on the host)."""

    L: float  # the droplet's radius: the sphere of a particle's volume d³ [m]
    y_coeff: float  # y_max = min(y_coeff·|v_rel|², 1): the droplet's largest deformation [s²/m²]
    n23: float  # ⅔ N_FULL: the neighbour count from which a particle is taken as inside the fluid
    face: float  # d²: an inside particle's cross-section [m²]

    @staticmethod
    def of(d: float, rho0: float) -> "GisslerConstants":
        L = (0.75 / math.pi) ** (1.0 / 3.0) * d
        inv_td = 0.5 * C_D * MU_LIQUID / (rho0 * L * L)  # the oscillation's damping rate 1/t_d
        td = 1.0 / inv_td
        omega2 = max(C_K * SIGMA / (rho0 * L**3) - inv_td * inv_td, 0.0)
        if omega2 <= 0.0:
            raise ConfigError(f"physics.drag: Gissler et al. 2017's droplet does not oscillate at spacing {d:g} m and rest density "
                              f"{rho0:g} kg/m³ (its deformation is undefined there); use method macklin2014")
        omega = math.sqrt(omega2)
        # the time of the largest deformation (the paper's eq. 6, its arctan clamped as SPlisHSPlasH clamps it) and that deformation (eq. 7)
        val = min(max(math.sqrt(td * td * omega2 + 1.0) + td * omega, -0.5 * math.pi), 0.5 * math.pi)
        t_max = -2.0 * (math.atan(val) - math.pi) / omega
        c_def = 1.0 - math.exp(-t_max / td) * (math.cos(omega * t_max) + math.sin(omega * t_max) / (omega * td))
        weber = RHO_AIR * L / SIGMA  # the Weber number over |v_rel|²
        return GisslerConstants(L, C_F * weber * c_def / (C_K * C_B), N_FULL * 2.0 / 3.0, d * d)


@cache
def gissler_kernel(k: KernelSpec):
    b = basis(k)
    T, vec3, xvec, vvec, S = b.dtype, b.vec3, b.xvec, b.vvec, b.S
    mass_of, pos, vel, with_vel = b.mass_of, b.pos, b.vel, b.with_vel
    has_boundary, n_maps = k.has_boundary, k.n_maps

    @wp.struct
    class Exposure:
        count: T  # neighbours: fluid, boundary particles, and per volume map ⌊V_b/d³⌋ + 1
        upstream: T  # max over fluid neighbours of v̂_rel·x̂_ij (≥ 0): 1 where one lies straight upstream

    @wp.struct
    class Ctx:
        ahead: vec3  # v̂_rel, the direction the air comes from relative to the particle
        bpsi: wp.array(dtype=T)
        mass: T

    @wp.func
    def fluid_term(acc: Exposure, ctx: Ctx, i: int, j: int, xj: xvec, d: vec3):
        out = acc
        out.count = acc.count + T(1.0)
        l = wp.length(d)
        if l > T(0.0):
            out.upstream = wp.max(acc.upstream, wp.dot(ctx.ahead, d) / l)
        return out

    @wp.func
    def boundary_term(acc: Exposure, ctx: Ctx, i: int, bi: int, d: vec3):
        out = acc
        out.count = acc.count + T(1.0)
        return out

    @wp.func
    def map_term(acc: Exposure, ctx: Ctx, i: int, bi: int, d: vec3):
        # a map's virtual particle counts as the fluid particles its volume holds, plus one (SPlisHSPlasH's Bender 2019 branch)
        out = acc
        out.count = acc.count + wp.floor(ctx.bpsi[bi] / ctx.mass) + T(1.0)
        return out

    over_fluid = fluid_sum(b, fluid_term)
    over_boundary = boundary_sum(b, boundary_term)
    over_maps = map_sum(b, map_term, n_maps)

    @k.codegen.kernel
    def gissler2017(
        # Model:
        mass: T,
        coef: T,  # k ρ_a / 2
        air: vec3,
        L: T,
        y_coeff: T,
        re_scale: T,  # 2 ρ_a L / μ_a
        n23: T,
        face: T,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=T),
        # State in:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        nb: S,
        # In:
        dt: T,
        # Out:
        v_out: wp.array(dtype=vvec),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        rel = air - vel(v[i])
        s2 = wp.dot(rel, rel)
        s = wp.sqrt(s2)
        if s <= T(STILL):
            return
        xi = x[i]
        p = pos(xi)
        ctx = Ctx()
        ctx.ahead = rel / s
        ctx.bpsi = bpsi
        ctx.mass = mass
        acc = Exposure()
        acc.count = T(0.0)
        acc.upstream = T(0.0)
        ci = b.query_cell(p, nb)
        acc = over_fluid(i, p, ci, nb, x, ctx, acc)
        if wp.static(has_boundary):
            acc = over_boundary(i, p, ci, nb, bx, ctx, acc)
        if wp.static(n_maps > 0):
            acc = over_maps(i, p, bx, bpsi, x.shape[0], ctx, acc)
        y = wp.min(s2 * y_coeff, T(1.0))
        re = wp.max(re_scale * s, T(2.0 * RE_FLOOR))
        cd_sphere = T(CD_NEWTON)
        if re <= T(RE_NEWTON):
            cd_sphere = T(24.0) / re * (T(1.0) + wp.pow(re, T(2.0 / 3.0)) / T(6.0))
        # the droplet's coefficient and cross-section (deformed by y), blended to 1 and d² as the neighbours fill in (eqs. 9–13)
        f = wp.min(n23, acc.count) / n23
        cd = (T(1.0) - f) * cd_sphere * (T(1.0) + T(LIU) * y) + f
        r1 = L * (T(1.0) + T(C_B) * y)
        area = (T(1.0) - f) * T(math.pi) * r1 * r1 + f * face
        exposed = wp.clamp(T(1.0) - acc.upstream, T(0.0), T(1.0))  # eq. 15: hidden behind an upstream neighbour
        a = rel * (coef / mass_of(xi, mass) * s * cd * area * exposed)
        vo = v_out[i]
        v_out[i] = with_vel(vo, vel(vo) + a * dt)

    return gissler2017


@cache
def macklin_kernel(k: KernelSpec):
    b = basis(k)
    T, vec3, xvec, vvec = b.dtype, b.vec3, b.xvec, b.vvec
    mass_of, vel, with_vel, density_of = b.mass_of, b.vel, b.with_vel, b.density_of

    @k.codegen.kernel
    def macklin2014(
        # Model:
        mass: T,
        rho0: T,
        coef: T,  # k
        air: vec3,
        # State in:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        rho: wp.array(dtype=T),
        # In:
        dt: T,
        # Out:
        v_out: wp.array(dtype=vvec),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        vi = v[i]
        # (1 − ρ_i/ρ0) as SPlisHSPlasH has it, unclamped: a compressed particle is pushed along its relative velocity
        a = (vel(vi) - air) * (-coef / mass_of(x[i], mass) * (T(1.0) - density_of(vi, rho, i) / rho0))
        vo = v_out[i]
        v_out[i] = with_vel(vo, vel(vo) + a * dt)

    return macklin2014


KERNELS = {"gissler2017": gissler_kernel, "macklin2014": macklin_kernel}


class Drag:
    """The drag pass of one simulation: reads the velocities the non-pressure pass started from (`State.v`) and adds
    Δt a_i into what it wrote (`Data.v2`), before that is copied back."""

    def __init__(self, model, spec: KernelSpec, settings, bx, bpsi, launch):
        self.model, self.settings, self.bx, self.bpsi, self.launch = model, settings, bx, bpsi, launch
        self.kernel = KERNELS[settings.method](spec)
        self.gissler = GisslerConstants.of(model.spacing, model.rho0) if settings.method == "gissler2017" else None

    @staticmethod
    def of(model, spec: KernelSpec, bx, bpsi, launch) -> "Drag | None":
        """The pass, or None where the scene has none (method none, or k = 0)."""
        settings = getattr(model, "drag", None)
        if settings is None or not settings.enabled:
            return None
        return Drag(model, spec, settings, bx, bpsi, launch)

    def apply(self, state, data, dt: float) -> None:
        m, s, d, T = self.model, state, data, self.model.dtype
        air = m.vec3(*self.settings.air_velocity)
        k = self.settings.coefficient
        if self.gissler is not None:
            g = self.gissler
            self.launch(self.kernel, s, mass=T(m.mass), coef=T(0.5 * k * RHO_AIR), air=air, L=T(g.L), y_coeff=T(g.y_coeff),
                        re_scale=T(2.0 * RHO_AIR * g.L / MU_AIR), n23=T(g.n23), face=T(g.face), bx=self.bx, bpsi=self.bpsi,
                        x=s.x, v=s.v, n_active=s.n_active, nb=d.nb, dt=T(dt), v_out=d.v2)
        else:
            self.launch(self.kernel, s, mass=T(m.mass), rho0=T(m.rho0), coef=T(k), air=air, x=s.x, v=s.v, n_active=s.n_active,
                        rho=d.rho, dt=T(dt), v_out=d.v2)
