"""What the step reports: its statistics (one struct, the step's one host read) and the pressure read-out."""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure
from functools import cache

import warp as wp

from ..stats import Counters, make_stats_struct
from .basis import FORCE_SLOTS, PARTIALS, KernelSpec, basis
from .neighbor_sum import fluid_sum

# the start of the front's partial maxima: below every coordinate (float32's lowest); a step with no fluid reports it as none
FRONT_START = -3.0e38

NONFINITE_X, NONFINITE_V, EJECTED, RETURNED = Counters.NONFINITE_X, Counters.NONFINITE_V, Counters.EJECTED, Counters.RETURNED


@cache
def gather_stats(k: KernelSpec):
    Stats = make_stats_struct(k.n_probed)

    @k.codegen.kernel
    def gather_stats(
        # State in:
        n_active: wp.array(dtype=wp.int32),
        flags: wp.array(dtype=wp.int32),
        # Data in:
        overflow: wp.array(dtype=wp.int32),
        it_density: wp.array(dtype=wp.int32),
        it_divergence: wp.array(dtype=wp.int32),
        err_density: wp.array(dtype=wp.float64),
        err_divergence: wp.array(dtype=wp.float64),
        it_viscosity: wp.array(dtype=wp.int32),
        err_viscosity: wp.array(dtype=wp.float64),
        # In:
        n_force: int,
        # Out:
        stats: wp.array(dtype=Stats),  # the step's one host read
        # the step's partial sums and maxima, read and cleared for the next step (every step starts with them cleared):
        speed_front: wp.array(dtype=wp.float32),  # [slot]: |v|, [PARTIALS + slot]: x (cleared to FRONT_START)
        force: wp.array(dtype=wp.vec3d),  # per probed solid: partial forces and torques about the origin (apply_pressure)
        contained: wp.array(dtype=wp.int32),  # the put-backs of this step (containment.PAST_WALLS, INSIDE_SOLIDS)
        penetration: wp.array(dtype=wp.float32),  # their partial maximum depths [m] (PARTIALS slots)
    ):
        # one block (`wp.launch_tiled`, dim 1), the maxima reduced by the block
        _blk, lane = wp.tid()
        vmax = wp.tile_max(wp.tile_load(speed_front, shape=PARTIALS))[0]
        front = wp.tile_max(wp.tile_load(speed_front, shape=PARTIALS, offset=PARTIALS))[0]
        deepest = wp.tile_max(wp.tile_load(penetration, shape=PARTIALS))[0]
        # every load is done once the maxima are known: the slots start the next step here (no memsets in the step)
        for slot in range(lane, PARTIALS, wp.block_dim()):
            speed_front[slot] = wp.float32(0.0)
            speed_front[PARTIALS + slot] = wp.float32(FRONT_START)
            penetration[slot] = wp.float32(0.0)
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
            s.viscosity_iterations = it_viscosity[0]
            s.viscosity_error = err_viscosity[0]
            s.ejected = flags[EJECTED]
            s.returned = flags[RETURNED]
            s.past_walls = contained[0]
            s.inside_solids = contained[1]
            contained[0] = 0
            contained[1] = 0
            s.penetration = wp.float64(deepest)
            f = s.forces
            t = s.torques
            for q in range(n_force):
                fk = wp.vec3d()
                tk = wp.vec3d()
                for slot in range(FORCE_SLOTS):
                    fk += force[2 * q * FORCE_SLOTS + slot]
                    tk += force[(2 * q + 1) * FORCE_SLOTS + slot]
                    force[2 * q * FORCE_SLOTS + slot] = wp.vec3d()
                    force[(2 * q + 1) * FORCE_SLOTS + slot] = wp.vec3d()
                for c in range(3):
                    f[q, c] = fk[c]
                    t[q, c] = tk[c]
            s.forces = f
            s.torques = t
            stats[0] = s

    return gather_stats


@cache
def pressure_of(k: KernelSpec):
    """p_i [Pa] from both solves' Σ κ/ρ = p/ρ², as its Shepard average over the fluid neighbours,
    Σ V_j p_j W_ij / Σ V_j W_ij, which removes the odd–even layering of h = 2d (docs/algorithm.md, "Pressure")."""
    b = basis(k)
    T, vec3, xvec, S = b.dtype, b.vec3, b.xvec, b.S
    W, mass_of, pos = b.W, b.mass_of, b.pos
    zero = b.zero

    @wp.struct
    class ShepardCtx:
        mass: T
        h: T
        ktab: wp.array(dtype=T)
        rho: wp.array(dtype=T)
        kappa: wp.array(dtype=T)
        kappa_divergence: wp.array(dtype=T)

    @wp.struct
    class ShepardSum:
        num: T  # Σ V_j p_j W_ij
        den: T  # Σ V_j W_ij

    @wp.func
    def shepard_term(acc: ShepardSum, ctx: ShepardCtx, i: int, j: int, xj: xvec, d: vec3):
        rj = ctx.rho[j]
        wj = mass_of(xj, ctx.mass) / rj * W(wp.length(d), ctx.h, ctx.ktab)
        out = acc
        out.num = acc.num + wj * (ctx.kappa[j] + ctx.kappa_divergence[j]) * rj * rj
        out.den = acc.den + wj
        return out

    over_fluid = fluid_sum(b, shepard_term)

    @k.codegen.kernel
    def pressure_of(
        # Model:
        mass: T,
        h: T,
        # State in:
        x: wp.array(dtype=xvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        rho: wp.array(dtype=T),
        kappa: wp.array(dtype=T),  # Σ κ/ρ of the last density solve
        kappa_divergence: wp.array(dtype=T),  # Σ κ/ρ of the last divergence solve (zero when it did not run)
        nb: S,
        # Out:
        p: wp.array(dtype=T),  # [Pa]
    ):
        # both solves apply their κ/ρ = p/ρ² over the same Δt, so p_i = (κ_i + κ^v_i)/ρ_i · ρ_i²
        i = wp.tid()
        if i >= n_active[0]:
            return
        xi = x[i]
        q = pos(xi)
        ri = rho[i]
        w = mass_of(xi, mass) / ri * W(zero, h, nb.ktab)
        ctx = ShepardCtx()
        ctx.mass = mass
        ctx.h = h
        ctx.ktab = nb.ktab
        ctx.rho = rho
        ctx.kappa = kappa
        ctx.kappa_divergence = kappa_divergence
        acc = ShepardSum()
        acc.num = w * (kappa[i] + kappa_divergence[i]) * ri * ri
        acc.den = w
        acc = over_fluid(i, q, b.query_cell(q, nb), nb, x, ctx, acc)
        p[i] = acc.num / acc.den

    return pressure_of
