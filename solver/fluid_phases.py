"""Several fluid phases in one simulation: fluids of different rest densities (`Physics.phases`), as SPlisHSPlasH's
several fluid models (its TimeStepDFSPH.cpp, FluidModel.cpp; docs/algorithm.md, "Several phases").

Every particle keeps the reference mass m = ρ0 d³ of the scene's own ρ0 (`Physics.rest_density`), so the density sum,
α and both solves' sources are those of one fluid (the volume-based density of SPlisHSPlasH, times ρ0). What the phase
k(i) of particle i changes, with s_k = ρ0,k/ρ0:

- κ/ρ of particle i is s_i times the single-phase one (`scale_alpha` multiplies α/ρ by s_i, so every source pass gives
  the scaled κ/ρ), and its pressure velocity change is divided by s_i (`apply_pressure` reads 1/s_i): that is
  SPlisHSPlasH's a_i = −Σ_j V (p̂_i + ρ0,j/ρ0,i p̂_j) ∇W_ij − Σ_b V_b p̂_i ∇W_ib; the force on a solid, m_i times its
  pair term, is the single-phase m·Ψ_b·(κ/ρ)_i ∇W_ib with the scaled κ/ρ (the same code);
- the XSPH viscosity is each phase's own coefficient, summed over neighbours of the same phase only (`phase_viscosity`),
  as SPlisHSPlasH's viscosity sums `forall_fluid_neighbors_in_same_phase`; the micropolar model likewise
  (solver/micropolar.py).

The phase index of every slot (`State.phase`) travels with the sort (`carry`, `carry_back`), set by each fluid block
and emitter. A scene without phases builds none of this (`Phases.of` is None) and its kernels are the single-phase ones.
"""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure
from functools import cache

import numpy as np
import warp as wp

from .phases.basis import KernelSpec, basis
from .phases.neighbor_sum import fluid_sum


@cache
def phase_kernels(k: KernelSpec):
    b = basis(k)
    T, vec3, xvec, vvec = b.dtype, b.vec3, b.xvec, b.vvec
    W, mass_of, pos, vel, with_vel, load, density_of = b.W, b.mass_of, b.pos, b.vel, b.with_vel, b.load, b.density_of

    @k.codegen.kernel
    def scale_alpha(
        # Model:
        scale: wp.array(dtype=T),  # s_k = ρ0,k/ρ0 of each phase
        # State in:
        phase: wp.array(dtype=wp.int32),
        n_active: wp.array(dtype=wp.int32),
        # Out:
        a: wp.array(dtype=T),  # α/ρ, made s_i α/ρ: the sources then give the scaled κ/ρ
        inv_s: wp.array(dtype=T),  # 1/s_i, read by the pressure apply
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        s = scale[phase[i]]
        a[i] = a[i] * s
        inv_s[i] = T(1.0) / s

    @wp.struct
    class ViscosityCtx:
        mass: T
        h: T
        ktab: wp.array(dtype=T)
        v: wp.array(dtype=vvec)
        rho: wp.array(dtype=T)
        phase: wp.array(dtype=wp.int32)
        pi: int
        vi: vec3

    @wp.func
    def viscosity_term(acc: vec3, ctx: ViscosityCtx, i: int, j: int, xj: xvec, d: vec3):
        out = acc
        if ctx.phase[j] == ctx.pi:
            vj = load(ctx.v, j)
            out = acc + (vel(vj) - ctx.vi) * (mass_of(xj, ctx.mass) / density_of(vj, ctx.rho, j) * W(wp.length(d), ctx.h, ctx.ktab))
        return out

    over_fluid = fluid_sum(b, viscosity_term)

    @k.codegen.kernel
    def phase_viscosity(
        # Model:
        mass: T,
        h: T,
        visc: wp.array(dtype=T),  # the XSPH coefficient c of each phase
        # State in:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        phase: wp.array(dtype=wp.int32),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        rho: wp.array(dtype=T),
        nb: b.S,
        # Out:
        v_out: wp.array(dtype=vvec),
    ):
        # v_i += c_k(i) Σ_{j of phase k(i)} (m/ρ_j)(v_j − v_i) W_ij: the single-phase XSPH term within each phase
        i = wp.tid()
        if i >= n_active[0]:
            return
        vo = v[i]
        pi = phase[i]
        c = visc[pi]
        if c == T(0.0):
            v_out[i] = vo
            return
        p = pos(x[i])
        ctx = ViscosityCtx()
        ctx.mass = mass
        ctx.h = h
        ctx.ktab = nb.ktab
        ctx.v = v
        ctx.rho = rho
        ctx.phase = phase
        ctx.pi = pi
        ctx.vi = vel(vo)
        dv = over_fluid(i, p, b.query_cell(p, nb), nb, x, ctx, vec3())
        v_out[i] = with_vel(vo, vel(vo) + dv * c)

    @k.codegen.kernel
    def carry(
        # State in:
        phase: wp.array(dtype=wp.int32),
        # Data in:
        perm: wp.array(dtype=wp.int32),
        # Out:
        phase2: wp.array(dtype=wp.int32),
    ):
        # the sort's gather of the phases along the permutation (launched before the sort's own reorder, which resets
        # perm), then copied back by `carry_back` (a kernel: legal inside the sort's conditional node)
        t = wp.tid()
        phase2[t] = phase[perm[t]]

    @k.codegen.kernel
    def carry_back(
        # Data in:
        phase2: wp.array(dtype=wp.int32),
        # Out:
        phase: wp.array(dtype=wp.int32),
    ):
        t = wp.tid()
        phase[t] = phase2[t]

    return {"scale_alpha": scale_alpha, "phase_viscosity": phase_viscosity, "carry": carry, "carry_back": carry_back}


class Phases:
    """The phases of one simulation: their tables on the device (s_k, c_k, the micropolar coefficients), 1/s of every slot,
    and the passes above. `of` gives None for a scene of one fluid: nothing is built, nothing launched."""

    def __init__(self, model, spec: KernelSpec, capacity: int, launch):
        self.model, self.launch = model, launch
        self.kernels = phase_kernels(spec)
        dev, T = model.device, model.dtype
        self.scale = wp.array(np.asarray(model.phase_scale, dtype=np.float64), dtype=T, device=dev)
        self.visc = wp.array(np.asarray(model.phase_viscosity, dtype=np.float64), dtype=T, device=dev)
        self.viscous = bool(np.any(np.asarray(model.phase_viscosity) > 0.0))
        self.inv_s = wp.ones(capacity, dtype=T, device=dev)
        self.phase2 = wp.zeros(capacity, dtype=wp.int32, device=dev)

    @staticmethod
    def of(model, spec: KernelSpec, capacity: int, launch) -> "Phases | None":
        return Phases(model, spec, capacity, launch) if spec.phased else None

    def gather(self, state, data) -> None:
        """Carry the phases along the sort's permutation (before the sort's reorder resets it)."""
        self.launch(self.kernels["carry"], state, phase=state.phase, perm=data.perm, phase2=self.phase2)
        self.launch(self.kernels["carry_back"], state, phase2=self.phase2, phase=state.phase)

    def scale_alpha(self, state, data) -> None:
        """After the density pass: α/ρ times s_i, and 1/s_i for the pressure apply."""
        self.launch(self.kernels["scale_alpha"], state, scale=self.scale, phase=state.phase, n_active=state.n_active, a=data.a,
                    inv_s=self.inv_s)

    def viscosity(self, state, data) -> None:
        """Each phase's XSPH viscosity among its own particles (after gravity: the same differences of velocity)."""
        if not self.viscous:
            return
        m, s, d, T = self.model, state, data, self.model.dtype
        self.launch(self.kernels["phase_viscosity"], s, mass=T(m.mass), h=T(m.h), visc=self.visc, x=s.x, v=s.v, phase=s.phase,
                    n_active=s.n_active, rho=d.rho, nb=d.nb, v_out=d.v2)
        wp.copy(s.v, d.v2)

    def arrays(self) -> list:
        return [self.inv_s, self.phase2, self.scale, self.visc]


def counts(phase: np.ndarray, names: list[str]) -> dict[str, int]:
    """Particles of each phase, by name (the first: "fluid", the fluid of physics.rest_density)."""
    n = np.bincount(np.asarray(phase, dtype=np.int64), minlength=len(names)) if len(phase) else np.zeros(len(names), dtype=np.int64)
    return {name: int(c) for name, c in zip(names, n)}
