"""The implicit viscosity of Weiler et al. 2018 ("A physically consistent implicit viscosity solver for SPH fluids"):
backward Euler of ν∇²v, solved for the new velocities by a matrix-free conjugate gradient on the device.

    (A u)_i = u_i − Δt/ρ_i · 10 ρ0 [ ν Σ_j (m_j/ρ_j) u_ij·x_ij / (|x_ij|² + 0.01h²) ∇W_ij
                                  + ν_b Σ_b (Ψ_b/ρ_i) u_i·x_ib / (|x_ib|² + 0.01h²) ∇W_ib ]
    A v' = b,   b_i = v_i − Δt/ρ_i · 10 ρ0 ν_b Σ_b (Ψ_b/ρ_i) v_b·x_ib / (|x_ib|² + 0.01h²) ∇W_ib   (v_b = 0 unless a solid moves)

A is symmetric positive definite (equal masses); the CG is preconditioned by the inverse of each particle's 3×3 diagonal
block, starts from v + (the previous step's v' − v), and stops when ‖b − A v'‖ < tolerance·‖b‖ or at max_iterations,
as SPlisHSPlasH 2.19's `Viscosity_Weiler2018` (Eigen's ConjugateGradient with a block-Jacobi preconditioner) does.
Settings: `Physics.implicit_viscosity`; a scene without it builds none of this (`ImplicitViscosity.of` gives None).
docs/algorithm.md, "Implicit viscosity", derives it.
"""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure
from functools import cache

import warp as wp

from .launch import launch_tiled
from .phases.basis import PARTIALS, KernelSpec, basis
from .phases.neighbor_sum import boundary_sum, fluid_sum
from .phases.solid_force import solid_push

# the paper's 2(d + 2) for d = 3 dimensions
LAPLACE_FACTOR = 10.0
# threads of the one-block reductions (as the pressure solves' stop test)
REDUCE_BLOCK = 256
# slots of the scalar array `cg`
RHS2, RES2, RZ, ALPHA, BETA, THRESHOLD = range(6)
# groups of PARTIALS slots in `sums`
G0, G1, G2 = 0, PARTIALS, 2 * PARTIALS


@cache
def implicit_viscosity_kernels(k: KernelSpec, wall: bool):
    """The CG's kernels for one feature set; `wall`: the fluid–boundary term (ν_b > 0 and a boundary) is compiled in."""
    b = basis(k)
    T, vec3, xvec, vvec, S = b.dtype, b.vec3, b.xvec, b.vvec, b.S
    gradW, mass_of, pos, vel, with_vel = b.gradW, b.mass_of, b.pos, b.vel, b.with_vel
    mat33 = wp.types.matrix(shape=(3, 3), dtype=T)
    wall = wall and k.has_boundary
    moving, probe = k.moving, k.probe
    SolidPush, start, push, flush = solid_push(k)

    @wp.struct
    class OpCtx:
        mass: T
        h: T
        eps: T  # 0.01 h²
        ktab: wp.array(dtype=T)
        bpsi: wp.array(dtype=T)
        bv: wp.array(dtype=vec3)
        rho: wp.array(dtype=T)
        u: wp.array(dtype=vec3)  # the vector A acts on
        ui: vec3

    @wp.func
    def fluid_op(acc: vec3, ctx: OpCtx, i: int, j: int, xj: xvec, d: vec3):
        l = wp.length(d)
        w = mass_of(xj, ctx.mass) / ctx.rho[j] * wp.dot(ctx.ui - ctx.u[j], d) / (wp.dot(d, d) + ctx.eps)
        return acc + gradW(d, l, ctx.h, ctx.ktab) * w

    @wp.func
    def wall_op(acc: vec3, ctx: OpCtx, i: int, bi: int, d: vec3):
        # Ψ_b u_i·x_ib/(…) ∇W_ib (the 1/ρ_i is applied once outside)
        return acc + gradW(d, wp.length(d), ctx.h, ctx.ktab) * (ctx.bpsi[bi] * wp.dot(ctx.ui, d) / (wp.dot(d, d) + ctx.eps))

    @wp.func
    def wall_rhs(acc: vec3, ctx: OpCtx, i: int, bi: int, d: vec3):
        return acc + gradW(d, wp.length(d), ctx.h, ctx.ktab) * (ctx.bpsi[bi] * wp.dot(ctx.bv[bi], d) / (wp.dot(d, d) + ctx.eps))

    @wp.func
    def fluid_block(acc: mat33, ctx: OpCtx, i: int, j: int, xj: xvec, d: vec3):
        w = mass_of(xj, ctx.mass) / ctx.rho[j] / (wp.dot(d, d) + ctx.eps)
        return acc + wp.outer(gradW(d, wp.length(d), ctx.h, ctx.ktab), d) * w

    @wp.func
    def wall_block(acc: mat33, ctx: OpCtx, i: int, bi: int, d: vec3):
        w = ctx.bpsi[bi] / (wp.dot(d, d) + ctx.eps)
        return acc + wp.outer(gradW(d, wp.length(d), ctx.h, ctx.ktab), d) * w

    over_fluid_op = fluid_sum(b, fluid_op)
    over_fluid_block = fluid_sum(b, fluid_block)
    over_wall_op = boundary_sum(b, wall_op)
    over_wall_rhs = boundary_sum(b, wall_rhs)
    over_wall_block = boundary_sum(b, wall_block)

    @wp.func
    def context(mass: T, h: T, nb: S, bpsi: wp.array(dtype=T), bv: wp.array(dtype=vec3), rho: wp.array(dtype=T),
                u: wp.array(dtype=vec3), ui: vec3):
        c = OpCtx()
        c.mass = mass
        c.h = h
        c.eps = T(0.01) * h * h
        c.ktab = nb.ktab
        c.bpsi = bpsi
        c.bv = bv
        c.rho = rho
        c.u = u
        c.ui = ui
        return c

    @wp.func
    def apply_A(i: int, p: vec3, ci: wp.vec3i, ctx: OpCtx, nb: S, x: wp.array(dtype=xvec), bx: wp.array(dtype=vec3),
                cf: T, cb: T, dt: T):
        # (A u)_i; cf = 10 ρ0 ν, cb = 10 ρ0 ν_b
        ri = ctx.rho[i]
        s = over_fluid_op(i, p, ci, nb, x, ctx, vec3()) * cf
        if wp.static(wall):
            s = s + over_wall_op(i, p, ci, nb, bx, ctx, vec3()) * (cb / ri)
        return ctx.ui - s * (dt / ri)

    @wp.func
    def add_sum(sums: wp.array(dtype=wp.float64), group: int, i: int, value: T):
        wp.atomic_add(sums, group + i % PARTIALS, wp.float64(value))

    @k.codegen.kernel
    def prepare(
        # Model:
        mass: T,
        h: T,
        cf: T,
        cb: T,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=T),
        bv: wp.array(dtype=vec3),  # moving: the boundary particles' velocities
        # State in:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        rho: wp.array(dtype=T),
        nb: S,
        # In:
        dt: T,
        # Out:
        vdiff: wp.array(dtype=vec3),  # read: the previous solve's v' − v (the warm start)
        rhs: wp.array(dtype=vec3),
        minv: wp.array(dtype=mat33),
        xs: wp.array(dtype=vec3),
        sums: wp.array(dtype=wp.float64),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        p = pos(x[i])
        ci = b.query_cell(p, nb)
        vi = vel(v[i])
        ri = rho[i]
        ctx = context(mass, h, nb, bpsi, bv, rho, xs, vi)
        blk = over_fluid_block(i, p, ci, nb, x, ctx, mat33()) * cf
        bi = vi
        if wp.static(wall):
            blk = blk + over_wall_block(i, p, ci, nb, bx, ctx, mat33()) * (cb / ri)
            if wp.static(moving):
                bi = vi - over_wall_rhs(i, p, ci, nb, bx, ctx, vec3()) * (cb / ri * dt / ri)
        minv[i] = wp.inverse(wp.identity(3, dtype=T) - blk * (dt / ri))
        rhs[i] = bi
        xs[i] = vi + vdiff[i]
        add_sum(sums, G0, i, wp.dot(bi, bi))

    @k.codegen.kernel
    def residual(
        # Model:
        mass: T,
        h: T,
        cf: T,
        cb: T,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=T),
        bv: wp.array(dtype=vec3),
        # State in:
        x: wp.array(dtype=xvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        rho: wp.array(dtype=T),
        nb: S,
        rhs: wp.array(dtype=vec3),
        minv: wp.array(dtype=mat33),
        xs: wp.array(dtype=vec3),
        # In:
        dt: T,
        # Out:
        r: wp.array(dtype=vec3),
        z: wp.array(dtype=vec3),
        pdir: wp.array(dtype=vec3),
        sums: wp.array(dtype=wp.float64),
    ):
        # r = b − A x0, z = M⁻¹ r, p = z
        i = wp.tid()
        if i >= n_active[0]:
            return
        p = pos(x[i])
        ci = b.query_cell(p, nb)
        ctx = context(mass, h, nb, bpsi, bv, rho, xs, xs[i])
        ri = rhs[i] - apply_A(i, p, ci, ctx, nb, x, bx, cf, cb, dt)
        zi = minv[i] * ri
        r[i] = ri
        z[i] = zi
        pdir[i] = zi
        add_sum(sums, G1, i, wp.dot(ri, ri))
        add_sum(sums, G2, i, wp.dot(ri, zi))

    @k.codegen.kernel
    def matvec(
        # Model:
        mass: T,
        h: T,
        cf: T,
        cb: T,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=T),
        bv: wp.array(dtype=vec3),
        # State in:
        x: wp.array(dtype=xvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        rho: wp.array(dtype=T),
        nb: S,
        pdir: wp.array(dtype=vec3),
        # In:
        dt: T,
        # Out:
        ap: wp.array(dtype=vec3),
        sums: wp.array(dtype=wp.float64),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        p = pos(x[i])
        ci = b.query_cell(p, nb)
        pi = pdir[i]
        ctx = context(mass, h, nb, bpsi, bv, rho, pdir, pi)
        a = apply_A(i, p, ci, ctx, nb, x, bx, cf, cb, dt)
        ap[i] = a
        add_sum(sums, G0, i, wp.dot(pi, a))

    @k.codegen.kernel
    def update(
        # State in:
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        minv: wp.array(dtype=mat33),
        pdir: wp.array(dtype=vec3),
        ap: wp.array(dtype=vec3),
        cg: wp.array(dtype=wp.float64),
        # Out:
        xs: wp.array(dtype=vec3),
        r: wp.array(dtype=vec3),
        z: wp.array(dtype=vec3),
        sums: wp.array(dtype=wp.float64),
    ):
        # x += α p, r −= α A p, z = M⁻¹ r
        i = wp.tid()
        if i >= n_active[0]:
            return
        alpha = T(cg[ALPHA])
        xs[i] = xs[i] + pdir[i] * alpha
        ri = r[i] - ap[i] * alpha
        zi = minv[i] * ri
        r[i] = ri
        z[i] = zi
        add_sum(sums, G1, i, wp.dot(ri, ri))
        add_sum(sums, G2, i, wp.dot(ri, zi))

    @k.codegen.kernel
    def direction(
        # State in:
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        z: wp.array(dtype=vec3),
        cg: wp.array(dtype=wp.float64),
        # Out:
        pdir: wp.array(dtype=vec3),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        pdir[i] = z[i] + pdir[i] * T(cg[BETA])

    @wp.struct
    class ForceCtx:
        h: T
        eps: T
        ktab: wp.array(dtype=T)
        bpsi: wp.array(dtype=T)
        bv: wp.array(dtype=vec3)
        bsolid: wp.array(dtype=wp.int32)
        force: wp.array(dtype=wp.vec3d)
        vi: vec3
        coef: T  # 10 ρ0 ν_b / ρ_i²
        p: vec3
        mi: T

    @wp.func
    def wall_force(acc: SolidPush, ctx: ForceCtx, i: int, bi: int, d: vec3):
        u = ctx.vi
        if wp.static(moving):
            u = u - ctx.bv[bi]
        # the fluid's acceleration from this pair is −gb; the solid's force m_i·gb (solid_push)
        gb = gradW(d, wp.length(d), ctx.h, ctx.ktab) * (-ctx.coef * ctx.bpsi[bi] * wp.dot(u, d) / (wp.dot(d, d) + ctx.eps))
        return push(acc, gb, ctx.bsolid, bi, ctx.force, i, ctx.p, ctx.mi)

    over_wall_force = boundary_sum(b, wall_force)

    @k.codegen.kernel
    def finish(
        # Model:
        mass: T,
        h: T,
        cb: T,
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=T),
        bv: wp.array(dtype=vec3),
        bsolid: wp.array(dtype=wp.int32),
        # State in:
        x: wp.array(dtype=xvec),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        rho: wp.array(dtype=T),
        nb: S,
        xs: wp.array(dtype=vec3),
        rhs: wp.array(dtype=vec3),
        cg: wp.array(dtype=wp.float64),
        # Out:
        v: wp.array(dtype=vvec),
        vdiff: wp.array(dtype=vec3),
        force: wp.array(dtype=wp.vec3d),  # per probed solid: the viscous reaction of the boundary term
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        vo = v[i]
        vn = xs[i]
        if cg[RHS2] == wp.float64(0.0):
            vn = rhs[i]  # b = 0: the solution is 0, whatever the warm start held (Eigen's rule)
        vdiff[i] = vn - vel(vo)
        v[i] = with_vel(vo, vn)
        if wp.static(wall and probe):
            xi = x[i]
            p = pos(xi)
            ri = rho[i]
            fc = ForceCtx()
            fc.h = h
            fc.eps = T(0.01) * h * h
            fc.ktab = nb.ktab
            fc.bpsi = bpsi
            fc.bv = bv
            fc.bsolid = bsolid
            fc.force = force
            fc.vi = vn
            fc.coef = cb / (ri * ri)
            fc.p = p
            fc.mi = mass_of(xi, mass)
            acc = over_wall_force(i, p, b.query_cell(p, nb), nb, bx, fc, start(vec3()))
            flush(acc, force, i, p, fc.mi)

    @k.codegen.kernel
    def begin(
        # In:
        tolerance: wp.float64,
        max_iter: int,
        # Out:
        sums: wp.array(dtype=wp.float64),  # the partial sums, read and cleared
        cg: wp.array(dtype=wp.float64),
        it: wp.array(dtype=wp.int32),
        cond: wp.array(dtype=wp.int32),
        err: wp.array(dtype=wp.float64),
    ):
        # one block: ‖b‖², ‖r0‖², r0·z0; whether the CG runs at all (Eigen: not when ‖r0‖ < tol·‖b‖ or b = 0)
        _blk, lane = wp.tid()
        rhs2 = wp.tile_sum(wp.tile_load(sums, shape=PARTIALS, offset=G0))[0]
        res2 = wp.tile_sum(wp.tile_load(sums, shape=PARTIALS, offset=G1))[0]
        rz = wp.tile_sum(wp.tile_load(sums, shape=PARTIALS, offset=G2))[0]
        for s in range(lane, 3 * PARTIALS, wp.block_dim()):
            sums[s] = wp.float64(0.0)
        if lane == 0:
            thr = wp.max(tolerance * tolerance * rhs2, wp.float64(1e-300))
            cg[RHS2] = rhs2
            cg[RES2] = res2
            cg[RZ] = rz
            cg[THRESHOLD] = thr
            it[0] = 0
            e = wp.float64(0.0)
            go = int(0)
            if rhs2 > wp.float64(0.0):
                e = wp.sqrt(res2 / rhs2)
                if res2 >= thr and max_iter > 0:
                    go = 1
            err[0] = e
            cond[0] = go

    @k.codegen.kernel
    def step_size(
        # Out:
        sums: wp.array(dtype=wp.float64),
        cg: wp.array(dtype=wp.float64),
    ):
        # α = r·z / p·Ap
        _blk, lane = wp.tid()
        pap = wp.tile_sum(wp.tile_load(sums, shape=PARTIALS, offset=G0))[0]
        for s in range(lane, PARTIALS, wp.block_dim()):
            sums[s] = wp.float64(0.0)
        if lane == 0:
            a = wp.float64(0.0)
            if pap > wp.float64(0.0):
                a = cg[RZ] / pap
            cg[ALPHA] = a

    @k.codegen.kernel
    def condition(
        # In:
        max_iter: int,
        # Out:
        sums: wp.array(dtype=wp.float64),
        cg: wp.array(dtype=wp.float64),
        it: wp.array(dtype=wp.int32),
        cond: wp.array(dtype=wp.int32),
        err: wp.array(dtype=wp.float64),
    ):
        # after an update: ‖r‖², the new r·z, β = (r·z)new / (r·z)old; stop below the threshold or at the cap
        _blk, lane = wp.tid()
        res2 = wp.tile_sum(wp.tile_load(sums, shape=PARTIALS, offset=G1))[0]
        rz = wp.tile_sum(wp.tile_load(sums, shape=PARTIALS, offset=G2))[0]
        for s in range(lane + PARTIALS, 3 * PARTIALS, wp.block_dim()):
            sums[s] = wp.float64(0.0)
        if lane == 0:
            n = it[0] + 1
            it[0] = n
            cg[RES2] = res2
            err[0] = wp.sqrt(res2 / cg[RHS2])
            beta = wp.float64(0.0)
            if cg[RZ] > wp.float64(0.0):
                beta = rz / cg[RZ]
            cg[BETA] = beta
            cg[RZ] = rz
            go = int(0)
            if n < max_iter and res2 >= cg[THRESHOLD]:
                go = 1
            cond[0] = go

    @k.codegen.kernel
    def carry(
        # Data in:
        perm: wp.array(dtype=wp.int32),
        # In:
        capacity: int,
        # Out:
        vdiff: wp.array(dtype=vec3),
        vdiff2: wp.array(dtype=vec3),
    ):
        # the sort's gather of the warm start along the permutation (launched before the sort's own reorder, which resets
        # perm), then copied back by `carry_back`
        t = wp.tid()
        if t < capacity:
            vdiff2[t] = vdiff[perm[t]]

    @k.codegen.kernel
    def carry_back(
        # Data in:
        vdiff2: wp.array(dtype=vec3),
        # Out:
        vdiff: wp.array(dtype=vec3),
    ):
        t = wp.tid()
        vdiff[t] = vdiff2[t]

    return {"prepare": prepare, "residual": residual, "matvec": matvec, "update": update, "direction": direction,
            "finish": finish, "begin": begin, "step_size": step_size, "condition": condition, "carry": carry,
            "carry_back": carry_back, "mat33": mat33}


class ImplicitViscosity:
    """The solve and its arrays for one simulation (the warm start `vdiff` travels with the sort; the rest is scratch)."""

    def __init__(self, model, spec: KernelSpec, settings, launch):
        self.model, self.settings, self.launch = model, settings, launch
        self.wall = settings.boundary > 0.0 and model.has_boundary
        self.kernels = implicit_viscosity_kernels(spec, self.wall)
        self.vdiff = None
        self.capacity = 0

    @staticmethod
    def of(model, spec: KernelSpec, launch) -> "ImplicitViscosity | None":
        """The solve, or None where the scene has none (ν = ν_b = 0)."""
        s = getattr(model, "implicit_viscosity", None)
        if s is None or (s.kinematic <= 0.0 and s.boundary <= 0.0):
            return None
        return ImplicitViscosity(model, spec, s, launch)

    def allocate(self, capacity: int) -> None:
        dev, vec3, n = self.model.device, self.model.vec3, capacity
        self.capacity = n
        self.vdiff = wp.zeros(n, dtype=vec3, device=dev)  # the last solve's v' − v [m/s], in slot order
        self.vdiff2 = wp.zeros(n, dtype=vec3, device=dev)  # the sort's buffer of it
        self.rhs, self.xs, self.r, self.z, self.p, self.ap = (wp.zeros(n, dtype=vec3, device=dev) for _ in range(6))
        self.minv = wp.zeros(n, dtype=self.kernels["mat33"], device=dev)  # inverse of the diagonal 3×3 block
        self.sums = wp.zeros(3 * PARTIALS, dtype=wp.float64, device=dev)
        self.cg = wp.zeros(8, dtype=wp.float64, device=dev)  # the CG's scalars (RHS2, RES2, … above)

    def arrays(self) -> list:
        return [self.vdiff, self.vdiff2, self.rhs, self.xs, self.r, self.z, self.p, self.ap, self.minv, self.sums, self.cg]

    def warm_start(self):
        """The warm start (the last solve's v' − v) of every slot, on the host."""
        return self.vdiff.numpy()

    def restore(self, vdiff) -> None:
        """A checkpoint's warm start, in the order of its slots."""
        a = self.vdiff.numpy()
        a[: len(vdiff)] = vdiff
        self.vdiff.assign(a)

    def gather(self, state, data) -> None:
        """Carry the warm start along the sort's permutation (before the sort's reorder resets it)."""
        k = self.kernels
        self.launch(k["carry"], state, perm=data.perm, capacity=state.capacity,
                    vdiff=self.vdiff, vdiff2=self.vdiff2)
        self.launch(k["carry_back"], state, vdiff2=self.vdiff2, vdiff=self.vdiff)

    def apply(self, state, data, dt: float) -> None:
        """Replace the velocities by the solution of A v' = b (before gravity, as SPlisHSPlasH computes it)."""
        m, s, d, k, st = self.model, state, data, self.kernels, self.settings
        T = m.dtype
        if self.vdiff is None or self.capacity < s.capacity:
            self.allocate(s.capacity)
        cf, cb = T(LAPLACE_FACTOR * m.rho0 * st.kinematic), T(LAPLACE_FACTOR * m.rho0 * st.boundary)
        common = dict(mass=T(m.mass), h=T(m.h), cf=cf, cb=cb, bx=m.bx, bpsi=m.bpsi, bv=m.bv, x=s.x, n_active=s.n_active, rho=d.rho,
                      nb=d.nb, dt=T(dt))
        dev = m.device
        # the step's report reads the solve's iterations and relative residual from Data, as the pressure solves'
        it, cond, err = d.iterations["viscosity"], d.go_on["viscosity"], d.error["viscosity"]
        self.sums.zero_()
        self.launch(k["prepare"], s, v=s.v, vdiff=self.vdiff, rhs=self.rhs, minv=self.minv, xs=self.xs, sums=self.sums, **common)
        self.launch(k["residual"], s, rhs=self.rhs, minv=self.minv, xs=self.xs, r=self.r, z=self.z, pdir=self.p, sums=self.sums,
                    **common)
        launch_tiled(k["begin"], [1], dev, REDUCE_BLOCK, tolerance=float(st.tolerance), max_iter=int(st.max_iterations),
                     sums=self.sums, cg=self.cg, it=it, cond=cond, err=err)

        def body():
            self.launch(k["matvec"], s, pdir=self.p, ap=self.ap, sums=self.sums, **common)
            launch_tiled(k["step_size"], [1], dev, REDUCE_BLOCK, sums=self.sums, cg=self.cg)
            self.launch(k["update"], s, n_active=s.n_active, minv=self.minv, pdir=self.p, ap=self.ap, cg=self.cg, xs=self.xs, r=self.r,
                        z=self.z, sums=self.sums)
            launch_tiled(k["condition"], [1], dev, REDUCE_BLOCK, max_iter=int(st.max_iterations), sums=self.sums, cg=self.cg, it=it,
                         cond=cond, err=err)
            self.launch(k["direction"], s, n_active=s.n_active, z=self.z, cg=self.cg, pdir=self.p)

        wp.capture_while(cond, body)
        self.launch(k["finish"], s, mass=T(m.mass), h=T(m.h), cb=cb, bx=m.bx, bpsi=m.bpsi, bv=m.bv, bsolid=m.bsolid, x=s.x,
                    n_active=s.n_active, rho=d.rho, nb=d.nb, xs=self.xs, rhs=self.rhs, cg=self.cg, v=s.v, vdiff=self.vdiff,
                    force=d.force)
