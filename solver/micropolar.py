"""The micropolar model of Bender et al. 2017 ("Turbulent Micropolar SPH Fluids with Foam"): each fluid particle
carries an angular velocity ω, coupled to the flow's curl, explicit, after the other non-pressure forces.

    a_i  = ν_t/ρ_i Σ_j m_j (ω_i − ω_j) × ∇W_ij                                 (the curl of ω pushes the flow)
    α_i  = ν_t I⁻¹/ρ_i Σ_j m_j (v_i − v_j) × ∇W_ij − 2 I⁻¹ ν_t ω_i           (ω relaxes to half the flow's curl)
           − (I⁻¹ ζ/Δt) Σ_j (m_j/ρ_j) (ω_i − ω_j) W_ij                        (XSPH smoothing of ω)
    v_i += Δt a_i,   ω_i += Δt α_i

over fluid neighbours only, as SPlisHSPlasH 2.19's MicropolarModel_Bender2017 sums them (its `vorticity` ν_t,
`viscosityOmega` ζ, `inertiaInverse` I⁻¹: `Physics.vorticity`, `vorticity_viscosity`, `vorticity_inverse_inertia`).
(1/ρ_i) Σ_j m_j (v_i − v_j) × ∇W_ij is the SPH curl ∇×v, so a fluid turning rigidly at Ω is a steady state with
ω = Ω (tests/test_micropolar.py). ω is kept by particle id (`State.pid`), so the sorts that reorder the particles need
not carry it. A scene with ν_t = 0 builds none of this (`Micropolar.of` gives None): the step has no extra pass.
"""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure
from functools import cache

import numpy as np
import warp as wp

from .phases.basis import KernelSpec, basis
from .phases.neighbor_sum import fluid_sum


@cache
def micropolar_kernels(k: KernelSpec):
    b = basis(k)
    T, vec3, xvec, vvec, S = b.dtype, b.vec3, b.xvec, b.vvec, b.S
    W, gradW, mass_of, pos, vel, with_vel, load, density_of = b.W, b.gradW, b.mass_of, b.pos, b.vel, b.with_vel, b.load, b.density_of
    phased = k.phased

    @wp.struct
    class Sums:
        push: vec3  # Σ m_j (ω_i − ω_j) × ∇W_ij
        curl: vec3  # Σ m_j (v_i − v_j) × ∇W_ij
        smooth: vec3  # Σ (m_j/ρ_j) (ω_i − ω_j) W_ij

    @wp.struct
    class Ctx:
        mass: T
        h: T
        ktab: wp.array(dtype=T)
        v: wp.array(dtype=vvec)
        rho: wp.array(dtype=T)
        pid: wp.array(dtype=wp.int32)
        omega: wp.array(dtype=vec3)
        vi: vec3
        wi: vec3
        phase: wp.array(dtype=wp.int32)  # phased: each slot's phase (only neighbours of i's own phase count)
        pi: int

    @wp.func
    def omega_of(omega: wp.array(dtype=vec3), pid: wp.array(dtype=wp.int32), j: int):
        q = pid[j]
        w = vec3()
        if q >= 0 and q < omega.shape[0]:
            w = omega[q]
        return w

    @wp.func
    def term(acc: Sums, ctx: Ctx, i: int, j: int, xj: xvec, d: vec3):
        if wp.static(phased):
            if ctx.phase[j] != ctx.pi:  # SPlisHSPlasH sums the model over its own phase's neighbours
                return acc
        vj = load(ctx.v, j)
        mj = mass_of(xj, ctx.mass)
        l = wp.length(d)
        g = gradW(d, l, ctx.h, ctx.ktab) * mj
        wij = ctx.wi - omega_of(ctx.omega, ctx.pid, j)
        out = acc
        out.push = acc.push + wp.cross(wij, g)
        out.curl = acc.curl + wp.cross(ctx.vi - vel(vj), g)
        out.smooth = acc.smooth + wij * (mj / density_of(vj, ctx.rho, j) * W(l, ctx.h, ctx.ktab))
        return out

    over_fluid = fluid_sum(b, term)

    @k.codegen.kernel
    def micropolar(
        # Model:
        mass: T,
        h: T,
        nu_t: T,
        zeta: T,
        inv_inertia: T,
        # State in:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        pid: wp.array(dtype=wp.int32),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        rho: wp.array(dtype=T),
        nb: S,
        omega: wp.array(dtype=vec3),
        phase: wp.array(dtype=wp.int32),  # phased: each slot's phase; else a placeholder nobody reads
        coef: wp.array(dtype=vec3),  # phased: (ν_t, ζ, I⁻¹) of each phase, in place of the three above
        # In:
        dt: T,
        # Out:
        v_out: wp.array(dtype=vvec),
        omega_out: wp.array(dtype=vec3),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        vo = v[i]
        p = pos(x[i])
        ctx = Ctx()
        ctx.mass = mass
        ctx.h = h
        ctx.ktab = nb.ktab
        ctx.v = v
        ctx.rho = rho
        ctx.pid = pid
        ctx.omega = omega
        ctx.vi = vel(vo)
        wi = omega_of(omega, pid, i)
        ctx.wi = wi
        nt, zt, ii = nu_t, zeta, inv_inertia
        if wp.static(phased):
            pi = phase[i]
            ctx.phase = phase
            ctx.pi = pi
            cp = coef[pi]
            nt, zt, ii = cp[0], cp[1], cp[2]
        acc = Sums()
        acc.push = vec3()
        acc.curl = vec3()
        acc.smooth = vec3()
        acc = over_fluid(i, p, b.query_cell(p, nb), nb, x, ctx, acc)
        rhoi = density_of(vo, rho, i)
        alpha = acc.curl * (nt * ii / rhoi) - wi * (T(2.0) * ii * nt) - acc.smooth * (ii * zt / dt)
        v_out[i] = with_vel(vo, vel(vo) + acc.push * (nt / rhoi * dt))
        q = pid[i]
        if q >= 0 and q < omega_out.shape[0]:
            omega_out[q] = wi + alpha * dt

    return {"apply": micropolar}


class Micropolar:
    """The pass and its angular velocities (by particle id) for one simulation; the pass writes the velocities through
    the non-pressure pass's output buffer (`Data.v2`), free again once that pass has been copied back."""

    def __init__(self, model, spec: KernelSpec, nu_t: float, zeta: float, inv_inertia: float, launch):
        self.model, self.nu_t, self.zeta, self.inv_inertia, self.launch = model, nu_t, zeta, inv_inertia, launch
        self.kernels = micropolar_kernels(spec)
        self.omega = self.omega_next = None
        dev = model.device
        # several phases: each one's coefficients (phase 0 the ones above), read by its particles
        table = np.asarray(getattr(model, "phase_micropolar", [(nu_t, zeta, inv_inertia)]), dtype=np.float64)
        self.coef = wp.array(table if spec.phased else table[:1], dtype=model.vec3, device=dev)
        self.no_phase = wp.zeros(1, dtype=wp.int32, device=dev)

    @staticmethod
    def of(model, spec: KernelSpec, launch) -> "Micropolar | None":
        """The pass, or None where the scene has none (ν_t = 0 in every phase)."""
        nu_t, zeta, inv_inertia = getattr(model, "micropolar", (0.0, 0.0, 0.0))
        phases = getattr(model, "phase_micropolar", [(nu_t, zeta, inv_inertia)]) if spec.phased else [(nu_t, zeta, inv_inertia)]
        if all(p[0] <= 0.0 for p in phases):
            return None
        return Micropolar(model, spec, float(nu_t), float(zeta), float(inv_inertia), launch)

    def allocate(self, capacity: int) -> None:
        old = None if self.omega is None else self.omega.numpy()
        self.omega = wp.zeros(capacity, dtype=self.model.vec3, device=self.model.device)  # ω by particle id [rad/s], from rest
        self.omega_next = wp.zeros(capacity, dtype=self.model.vec3, device=self.model.device)
        if old is not None:  # grown: the ids held so far keep theirs
            self.omega.assign(np.concatenate([old, np.zeros((capacity - len(old), 3), dtype=old.dtype)]))

    def apply(self, state, data, dt: float) -> None:
        m, s, d = self.model, state, data
        T = m.dtype
        if self.omega is None or self.omega.shape[0] < s.capacity:
            self.allocate(s.capacity)
        wp.copy(self.omega_next, self.omega)  # ids without a particle in use keep theirs
        self.launch(self.kernels["apply"], s, mass=T(m.mass), h=T(m.h), nu_t=T(self.nu_t), zeta=T(self.zeta),
                    inv_inertia=T(self.inv_inertia), dt=T(dt), x=s.x, v=s.v, pid=s.pid, n_active=s.n_active, rho=d.rho, nb=d.nb,
                    omega=self.omega, phase=s.phase if s.phase is not None else self.no_phase, coef=self.coef, v_out=d.v2,
                    omega_out=self.omega_next)
        wp.copy(s.v, d.v2)
        wp.copy(self.omega, self.omega_next)

    def angular_velocity(self, state) -> np.ndarray:
        """(n, 3) ω [rad/s] of the slots in use, in slot order (host)."""
        n = int(state.n_active.numpy()[0])
        pid = state.pid.numpy()[:n]
        return self.omega.numpy()[pid]
