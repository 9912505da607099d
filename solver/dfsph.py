"""`DFSPHSolver`: one DFSPH time step over a `Model` and a `State` (the algorithm: docs/algorithm.md).

`enqueue_step` launches, in order and with no host read (what a CUDA graph captures):

    (place the moving solids' boundary →) find_neighbors → density_and_alpha → solve_divergence → non_pressure_forces → solve_density → integrate
    → contain → gather_stats

Each solve is `warm start → loop { apply pressure, source and error, stop test on the device }` (`_solve`).
"""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from .config import JobSpec, SolverParams
from .containment import Containment
from .dfsph_kernels import FORCE_SLOTS, PARTIALS, SKIP_NEVER, BoundaryPressure, make_dfsph_kernels
from .launch import launch, launch_tiled
from .moving_boundary import MovingBoundary
from .neighbors import make_nb_struct, make_neighbor_kernels
from .stats import make_stats_struct
from .storage import storage_for
from .surface_tension import SurfaceTension
from .warm_start import WARM_CLAMP_DENSITY, WARM_CLAMP_DIVERGENCE, WarmStart, warm_start_for

# threads of the one-block reductions (the solver's stop test, the step's stats)
REDUCE_BLOCK = 256
# the start of the front's maximum: below every coordinate (float32's lowest); a step with no fluid reports it as none
FRONT_START = -3.0e38


@dataclass(frozen=True)
class SolveSpec:
    """What differs between the two pressure solves."""

    name: str  # "density" or "divergence"
    store: str  # the State array of its warm-start store
    kappa: str  # the State array it sums its κ/ρ in
    clamp: float  # SPlisHSPlasH's warm-start clamp, in the store's units
    threshold: str  # the SolverParams fields of its stop test
    min_iterations: str
    max_iterations: str


DENSITY = SolveSpec("density", "ks", "kappa", WARM_CLAMP_DENSITY, "density_threshold", "min_density_iterations", "max_density_iterations")
DIVERGENCE = SolveSpec("divergence", "kvs", "kappa_divergence", WARM_CLAMP_DIVERGENCE, "divergence_threshold", "min_divergence_iterations",
                       "max_divergence_iterations")


class Timer:
    """Marks between the step's phases (no-op here; `Simulation` passes a timing one)."""

    def start(self):
        pass

    def mark(self, k: int):
        pass


class DFSPHSolver:
    def __init__(self, spec: JobSpec, model, state, setup):
        self.spec, self.model, self.state, self.setup = spec, model, state, setup
        self.stepped = False  # whether a step has been enqueued: the pressure read-out needs one
        self.backend = b = spec.backend
        self.device = dev = model.device
        self.block_dim = b.codegen.block_dim
        self.storage = storage_for(b)
        n = state.capacity
        self.storage.allocate(n, dev)
        self.kernels = make_dfsph_kernels(model.dtype, model.has_boundary, model.n_probed, model.viscosity > 0.0, model.features,
                                          b.codegen, BoundaryPressure.of(spec.physics), moving=model.n_moving > 0)
        self.nk = make_neighbor_kernels(model.dtype, b.curve, b.curve_table, model.features.perm, b.layout,
                                        b.neighbor_order == "sorted", b.codegen)
        # the solvers' scratch: partial sums and maxima, per-solve counters, the measured forces and the step's stats
        self.speed_front = wp.zeros(2 * PARTIALS, dtype=wp.float32, device=dev)
        # the front's partial maxima start below any coordinate (a scene may lie at negative x)
        self.front_partials = self.speed_front[PARTIALS:]
        # the moving solids' placement, built only when one moves (the scene then places its boundary every step)
        self.moving = MovingBoundary(model, b) if model.n_moving else None
        self.containment = Containment(model.barriers, model.dtype, b.layout, model.features, b.codegen, dev, self.moving)
        self.err_sum = wp.zeros(PARTIALS, dtype=wp.float64, device=dev)
        self.iterations = {k: wp.zeros(1, dtype=wp.int32, device=dev) for k in ("density", "divergence")}
        self.go_on = {k: wp.zeros(1, dtype=wp.int32, device=dev) for k in ("density", "divergence")}
        self.error = {k: wp.zeros(1, dtype=wp.float64, device=dev) for k in ("density", "divergence")}
        self.overflow = wp.zeros(2, dtype=wp.int32, device=dev)  # largest list count beyond its slots: [0] fluid, [1] boundary
        # per probed solid s: FORCE_SLOTS partial sums of its force [N], then as many of its torque about the origin [N·m]
        self.force = wp.zeros(2 * max(1, model.n_probed) * FORCE_SLOTS, dtype=wp.vec3d, device=dev)
        self.Stats = make_stats_struct(model.n_probed)
        self.stats = wp.zeros(1, dtype=self.Stats, device=dev)
        self.nb = self._neighborhood()
        # extra non-pressure terms a scene asks for, resolved here: none for the paper's scenes (no pass, no branch)
        self.extra_forces = [t for t in (SurfaceTension.of(spec, model, state, self._launch_kernel),) if t is not None]

    def _neighborhood(self):
        """The struct every neighbour loop reads: lists, cell ranges, permutation, grid, kernel table."""
        m, s, st, g = self.model, self.state, self.storage, self.model.grid
        nb = make_nb_struct(m.dtype)()
        nb.capacity = s.capacity
        nb.nbr, nb.nbr_count, nb.bnbr, nb.bnbr_count = st.nbr, st.nbr_count, st.bnbr, st.bnbr_count
        nb.cell_start, nb.cell_count, nb.perm, nb.keys = s.cell_start, s.cell_count, s.perm, s.keys
        nb.b_start, nb.b_count, nb.key_table, nb.ktab = m.b_start, m.b_count, m.key_table, m.ktab
        nb.origin = m.vec3(*g.origin)
        nb.inv_cell = m.dtype(1.0 / g.cell)
        nb.dims = wp.vec3i(*g.dims)
        nb.cp = wp.vec4i(*g.cp)
        nb.n_keys = g.n_keys
        nb.h2 = m.dtype(m.h * m.h)
        return nb

    def _launch(self, name: str, **args):
        self._launch_kernel(self.kernels[name], **args)

    def _launch_kernel(self, kernel, **args):
        launch(kernel, self.state.capacity, self.device, self.block_dim, **args)

    def fused_divergence_mask(self, p: SolverParams) -> bool:
        """Whether the density/α pass also computes the splishsplash divergence warm start's mask."""
        return (self.backend.codegen.fuse_divergence_mask and p.divergence_solver and p.warm_start == "splishsplash"
                and warm_start_for(p).only_compressed)

    # ---------------------------------------------------------------- the step
    def enqueue_step(self, p: SolverParams, dt: float, settling: bool, timer: Timer = Timer()) -> None:
        """Every launch of one step, in order, with no host read: what a CUDA graph captures."""
        if settling and p.settle_warm_start == "off":
            p = p.model_copy(update={"warm_start": "off"})
        ws = warm_start_for(p)
        self.stepped = True
        self.force.zero_()
        self.speed_front.zero_()
        self.front_partials.fill_(FRONT_START)
        self.containment.reset()
        timer.start()
        if self.moving is not None:
            self.moving.place(self.nb)
        self.find_neighbors()
        timer.mark(0)
        self.density_and_alpha(p)
        timer.mark(1)
        self.solve_divergence(p, ws, dt)
        timer.mark(2)
        self.non_pressure_forces(dt, settling)
        timer.mark(3)
        self.solve_density(p, ws, dt)
        timer.mark(4)
        self.integrate(dt)
        self.contain(dt)
        timer.mark(5)
        self.gather_stats()

    def find_neighbors(self) -> None:
        """Index pass, sort (every `sort_every` steps, or a shuffle for the random curve), then the lists."""
        g, nk, dev, n, nb, s = self.model.grid, self.nk, self.device, self.state.capacity, self.nb, self.state
        b = self.backend
        random = b.curve == "random"
        if random or b.sort_every > 1:
            launch(nk["sort_tick"], 1, dev, every=b.sort_every, state=s.sort_state, cond=s.sort_cond)

        def index_pass(kernel):
            s.cell_count.zero_()
            launch(nk[kernel], n, dev, self.block_dim, x=s.x, n_active=s.n_active, nb=nb, state=s.sort_state,
                   keys=s.keys, rank=s.rank, cell_count=s.cell_count, flags=s.flags)
            wp.utils.array_scan(s.cell_count, s.cell_start, inclusive=False)
            launch(nk["scatter_perm"], n, dev, self.block_dim, keys=s.keys, rank=s.rank, cell_start=s.cell_start, n_keys=g.n_keys,
                   perm=s.perm, n_active=s.n_active)

        def gather():
            s.reorder(self.kernels, g.n_keys, dev, self.block_dim)

        if random:
            index_pass("assign_random")  # random buckets: the gather shuffles the data (and compacts the lost)
            gather()
            index_pass("assign_cells")  # the grid over the shuffled slots, through the permutation
        elif b.sort_every == 1:
            index_pass("assign_cells")
            gather()
        else:
            index_pass("assign_cells")
            # no scan or allocation inside: a conditional node of the step's graph on CUDA
            wp.capture_if(s.sort_cond, on_true=gather)
        self.storage.build(nk, self.model, s, nb, self.overflow, dev, self.block_dim)

    def density_and_alpha(self, p: SolverParams) -> None:
        """ρ and α/ρ of every particle (and, fused, the divergence warm start's mask)."""
        m, s = self.model, self.state
        T = m.dtype
        self._launch("density_alpha_mask" if self.fused_divergence_mask(p) else "density_alpha",
                     mass=T(m.mass), h=T(m.h), bx=m.bx, bpsi=m.bpsi, x=s.x, n_active=s.n_active, nb=self.nb,
                     rho=s.rho, a=s.a, v=s.v, src=s.src, bv=m.bv)

    def solve_divergence(self, p: SolverParams, ws: WarmStart, dt: float) -> None:
        """Make the velocity field divergence-free (Dρ/Dt = 0), or only zero its report when switched off."""
        if p.divergence_solver:
            self._solve(DIVERGENCE, dt, p, ws)
        else:
            self.iterations["divergence"].zero_()
            self.error["divergence"].zero_()
            self.state.kappa_divergence.zero_()  # the sort wrote its buffer; the read-out adds it

    def non_pressure_forces(self, dt: float, settling: bool) -> None:
        """Gravity and XSPH viscosity (and the settling phase's damping) into the velocities."""
        m, s = self.model, self.state
        T = m.dtype
        v_out = s.sorted["v"]
        self._launch("non_pressure", mass=T(m.mass), h=T(m.h), x=s.x, v=s.v, rho=s.rho, n_active=s.n_active, nb=self.nb,
                     gravity=m.vec3(*m.gravity), visc=T(m.viscosity), dt=T(dt),
                     damping=T(self.setup.settle_damping if settling else 0.0), rho0=T(m.rho0), bx=m.bx, bpsi=m.bpsi,
                     bsolid=m.bsolid, v_out=v_out, force=self.force)
        wp.copy(s.v, v_out)
        for term in self.extra_forces:
            term.apply(self.nb, dt)

    def solve_density(self, p: SolverParams, ws: WarmStart, dt: float) -> None:
        """Correct the predicted density ρ* = ρ + Δt Dρ/Dt to ρ0."""
        self._solve(DENSITY, dt, p, ws)

    def integrate(self, dt: float) -> None:
        """x += Δt v; a particle faster than the failure policy's max_speed is taken out when max_ejected allows."""
        m, s, f = self.model, self.state, self.spec.failure
        T = m.dtype
        eject = f.max_speed if f.max_ejected > 0 else 1e30  # with no ejection allowed, the host check fails the run instead
        self._launch("integrate", v=s.v, n_active=s.n_active, nb=self.nb, dt=T(dt), eject_speed=T(eject),
                     x=s.x, speed_front=self.speed_front, flags=s.flags)

    def contain(self, dt: float) -> None:
        """Put fluid found beyond a declared surface back (solver/containment.py): inside the container, out of every solid."""
        s, c = self.state, self.containment
        self._launch_kernel(c.kernel, n_active=s.n_active, nb=self.nb, dt=self.model.dtype(dt), x=s.x, v=s.v,
                            speed_front=self.speed_front, flags=s.flags, **c.args())


    def gather_stats(self) -> None:
        s = self.state
        launch_tiled(self.kernels["gather_stats"], [1], self.device, REDUCE_BLOCK,
                     n_active=s.n_active, flags=s.flags, overflow=self.overflow, speed_front=self.speed_front,
                     it_density=self.iterations["density"], it_divergence=self.iterations["divergence"],
                     err_density=self.error["density"], err_divergence=self.error["divergence"],
                     force=self.force, n_force=self.model.n_probed, contained=self.containment.counts,
                     penetration=self.containment.penetration, stats=self.stats)

    def pressure_field(self):
        """p [Pa] of every slot after the step (zero before the first), from both solves' Σ κ/ρ = p/ρ² (Shepard-averaged over the fluid
        neighbours of the step's lists or cells; docs/algorithm.md, "Pressure")."""
        m, s = self.model, self.state
        if getattr(self, "_pressure", None) is None:  # allocated on the first read: the step does not need it
            self._pressure = wp.zeros(s.capacity, dtype=m.dtype, device=self.device)
        if not self.stepped:  # no solve has run since the build (or the resume): no density, no pressure yet
            self._pressure.zero_()
            return self._pressure
        T = m.dtype
        self._launch("pressure_of", mass=T(m.mass), h=T(m.h), x=s.x, rho=s.rho, kappa=s.kappa,
                     kappa_divergence=s.kappa_divergence, n_active=s.n_active, nb=self.nb,
                     p=self._pressure)
        return self._pressure

    # ---------------------------------------------------------------- one pressure solve
    def _solve(self, which: SolveSpec, dt: float, p: SolverParams, ws: WarmStart) -> None:
        m, s, dev = self.model, self.state, self.device
        T = m.dtype
        rho0 = m.rho0
        density = which is DENSITY
        store = getattr(s, which.store)
        kappa = getattr(s, which.kappa)
        # the store is Δt-independent: κ/ρ · ρ0Δt² (density) resp. κ/ρ · ρ0Δt (divergence)
        scale = rho0 * dt * dt if density else rho0 * dt
        conv = 1.0 / rho0 if density else dt / rho0  # the mean source in the threshold's units
        thr, lo, hi = getattr(p, which.threshold), getattr(p, which.min_iterations), getattr(p, which.max_iterations)
        it, cond, err = self.iterations[which.name], self.go_on[which.name], self.error[which.name]
        # the source pass of an iteration that ends at the cap computes an error only the report reads and an
        # increment nobody applies: unless verify_at_cap, the loop's source skips it (reads `it` on the device)
        stale_at_cap = 0 if self.backend.verify_at_cap else 1
        two_sided = int(ws.two_sided)
        common = dict(mass=T(m.mass), h=T(m.h), bx=m.bx, bpsi=m.bpsi, x=s.x, v=s.v, a=s.a, n_active=s.n_active, nb=self.nb,
                      dt=T(dt), kappa=kappa, two_sided=two_sided, it=it, src=s.src, kr=s.kr, err_sum=self.err_sum, bv=m.bv)
        if density:
            src_kernel, src_args = "density_source", dict(common, rho0=T(rho0), rho=s.rho)
        else:
            src_kernel, src_args = "divergence_source", common

        def source(skip_from: int = SKIP_NEVER):
            self._launch(src_kernel, skip_from=skip_from, **src_args)

        def pressure():
            self._launch("apply_pressure", mass=T(m.mass), h=T(m.h), bx=m.bx, bpsi=m.bpsi, bsolid=m.bsolid, x=s.x, kr=s.kr,
                         n_active=s.n_active, nb=self.nb, dt=T(dt), v=s.v, kappa=kappa, force=self.force)

        def condition(advance: int):
            launch_tiled(self.kernels["solver_condition"], [1], dev, REDUCE_BLOCK,
                         err_sum=self.err_sum, n_active=s.n_active, scale=float(conv), threshold=float(thr), min_iter=int(lo),
                         max_iter=int(hi), advance=advance, prev_stats=self.stats,
                         adapt_speed=float(p.adaptive_speed if p.adaptive_thresholds else 0.0),
                         adapt_lo=float(p.adaptive_range[0]), adapt_hi=float(p.adaptive_range[1]), stale_at_cap=stale_at_cap,
                         it=it, cond=cond, err=err)

        self.err_sum.zero_()
        if not ws.enabled or (ws.only_compressed and not (not density and self.fused_divergence_mask(p))):
            # a pass that a warm start applied everywhere does not need: its source is recomputed after the warm
            # start, and only the compressed-only mask reads this one (which density_alpha_mask has already written
            # for the divergence solve when fused)
            source()
        if ws.enabled:
            self._launch("warm_start_kr", src=s.src, store=store, n_active=s.n_active, clamp=T(ws.cap(which.clamp)),
                         scale=T(1.0 / scale), factor=T(ws.factor), only_compressed=int(ws.only_compressed), rho=s.rho,
                         rho_min=T(p.warm_start_min_density * rho0), kr=s.kr, kappa=kappa, x=s.x)
            pressure()
            self.err_sum.zero_()
            source()
        else:
            self._launch("zero_kappa", n_active=s.n_active, kappa=kappa)
        it.zero_()
        condition(0)

        def body():
            pressure()
            source(hi - 1 if stale_at_cap else SKIP_NEVER)
            condition(1)

        wp.capture_while(cond, body)
        self._launch("store_kappa", n_active=s.n_active, kappa=kappa, scale=T(scale), blend=T(ws.blend), store=store)
