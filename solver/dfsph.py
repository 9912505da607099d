"""`DFSPHSolver`: one DFSPH time step of a `State` over a `Model`, with its scratch in a `Data` (the algorithm:
docs/algorithm.md; the kernel layer: docs/solver.md).

`step` launches, in order and with no host read (what a CUDA graph captures):

    (place the moving solids' boundary →) find_neighbors → density_and_alpha → solve_divergence → non_pressure_forces
    → solve_density → (shift →) integrate → contain → gather_stats

Each solve is `warm start → loop { apply pressure, source and error, stop test on the device }` (`_solve`).
The solver holds only what its backend and model fix (kernels, the put-back pass): one solver steps any State of
its model, each with a Data of its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import warp as wp

from .config import SolverParams
from .containment import Containment
from .drag import Drag
from .fluid_phases import Phases
from .launch import launch, launch_tiled
from .micropolar import Micropolar
from .mls_pressure import MLSPressure
from .moving_boundary import MovingBoundary
from .neighbors import make_neighbor_kernels
from .phases import density, forces, motion, pressure, report, sort
from .phases.basis import KernelSpec
from .phases.pressure import SKIP_NEVER
from .phases.shifting import ParticleShift
from .storage import storage_for
from .surface_tension import SurfaceTension
from .viscosity_implicit import ImplicitViscosity
from .volume_maps import VolumeMaps
from .warm_start import WARM_CLAMP_DENSITY, WARM_CLAMP_DIVERGENCE, WarmStart, warm_start_for

# threads of the one-block reductions (the solver's stop test, the step's stats)
REDUCE_BLOCK = 256


@dataclass(frozen=True)
class SolveSpec:
    """What differs between the two pressure solves."""

    name: str  # "density" or "divergence"
    store: str  # the State array of its warm-start store
    kappa: str  # the Data array it sums its κ/ρ in
    clamp: float  # SPlisHSPlasH's warm-start clamp, in the store's units
    threshold: str  # the SolverParams fields of its stop test
    min_iterations: str
    max_iterations: str
    relaxation: str


DENSITY = SolveSpec("density", "ks", "kappa", WARM_CLAMP_DENSITY, "density_threshold", "min_density_iterations", "max_density_iterations",
                    "density_relaxation")
DIVERGENCE = SolveSpec("divergence", "kvs", "kappa_divergence", WARM_CLAMP_DIVERGENCE, "divergence_threshold", "min_divergence_iterations",
                       "max_divergence_iterations", "divergence_relaxation")


class Timer:
    """Marks between the step's phases (no-op here; `Simulation` passes a timing one)."""

    def start(self):
        pass

    def mark(self, k: int):
        pass


# Each kernel of a step by its name in `Kernels`, made from the `KernelSpec` (cached in its phase's module)
KERNEL_BUILDERS = {
    "density_alpha": lambda k: density.density_alpha(k, False),
    "density_alpha_mask": lambda k: density.density_alpha(k, True),
    "divergence_source": lambda k: pressure.source(k, False),
    "density_source": lambda k: pressure.source(k, True),
    "apply_pressure": pressure.apply_pressure,
    "warm_start_kr": pressure.warm_start_kr,
    "zero_kappa": pressure.zero_kappa,
    "store_kappa": pressure.store_kappa,
    "solver_condition": pressure.solver_condition,
    "non_pressure": forces.non_pressure,
    "integrate": motion.integrate,
    "reorder": sort.reorder,
    "reorder_back": sort.reorder_back,
    "gather_stats": report.gather_stats,
    "pressure_of": report.pressure_of,
}


class Kernels:
    """Every kernel of one `KernelSpec`, by phase, each built at its first use: a run builds (and Warp hashes and
    loads) only the kernels its settings launch, e.g. no fused mask pass without the splishsplash warm start."""

    def __init__(self, k: KernelSpec):
        self.spec = k

    def __getattr__(self, name: str):
        build = KERNEL_BUILDERS.get(name)
        if build is None:
            raise AttributeError(name)
        kernel = build(self.spec)
        setattr(self, name, kernel)  # found as an attribute from now on
        return kernel

    def build_all(self) -> list:
        return [getattr(self, name) for name in KERNEL_BUILDERS]


class DFSPHSolver:
    def __init__(self, model, backend, capacity: int):
        self.model, self.backend = model, backend
        self.device = model.device
        self.block_dim = backend.codegen.block_dim
        self.storage = storage_for(backend)
        self.spec = KernelSpec.of(model, backend, capacity)  # for States of `capacity` slots
        self.kernels = Kernels(self.spec)
        self.nk = make_neighbor_kernels(model.dtype, backend.curve, backend.curve_table, model.features.perm, backend.layout,
                                        backend.neighbor_order == "sorted", backend.codegen, backend.cells_per_support)
        # volume maps (boundary_model = volume_maps): the boundary arrays the pressure kernels read gain their virtual particles
        self.maps = VolumeMaps(model, model.volume_maps, capacity, backend.layout) if model.volume_maps else None
        self.bx, self.bpsi, self.bsolid = ((self.maps.bx, self.maps.bpsi, self.maps.bsolid) if self.maps is not None
                                           else (model.bx, model.bpsi, model.bsolid))
        # the moving solids' placement, built only when one moves (the scene then places its boundary every step)
        self.moving = MovingBoundary(model, backend) if model.n_moving else None
        self.containment = Containment(model.barriers, model.dtype, backend.layout, model.features, backend.codegen, self.device,
                                       self.moving)
        # extra non-pressure terms a scene asks for, resolved here: none for the paper's scenes (no pass, no branch)
        self.extra_forces = [t for t in (SurfaceTension.of(model, self.spec, self._launch),
                                         Micropolar.of(model, self.spec, self._launch)) if t is not None]
        # air drag, evaluated on the same velocities as gravity and viscosity and added beside them; None: not built
        self.drag = Drag.of(model, self.spec, self.bx, self.bpsi, self._launch)
        # particle shifting, once a step before x += Δt v on the step's lists; None: not built
        self.shift = ParticleShift.of(model, self.spec, self.bx, self.bpsi, self._launch)
        # the implicit viscosity (Weiler et al. 2018): its solve replaces the velocities before gravity; None: not built
        self.viscosity = ImplicitViscosity.of(model, self.spec, self._launch)
        # several fluid phases (solver/fluid_phases.py); None for one fluid: no pass, and apply_pressure's 1/s_i compiled out
        self.phases = Phases.of(model, self.spec, capacity, self._launch)
        self.inv_s = self.phases.inv_s if self.phases is not None else wp.zeros(1, dtype=model.dtype, device=self.device)
        # the MLS boundary pressure (boundary_pressure = mls); None: apply_pressure's boundary term is the fluid particle's alone
        self.mls = MLSPressure.of(model, self.spec, self._launch)
        self._no_bkr = wp.zeros(1, dtype=model.dtype, device=self.device)  # apply_pressure's placeholders without it

    def build_kernels(self) -> list:
        """Every kernel this solver may launch, built now (a step builds each at its first launch): for compiling them
        all at once, in parallel (`wp.force_load`), before a first step."""
        return self.kernels.build_all() + self.nk.build_all() + ([self.shift.kernel] if self.shift is not None else [])

    def _launch(self, kernel, state, **args):
        launch(kernel, state.capacity, self.device, self.block_dim, **args)

    def fused_divergence_mask(self, p: SolverParams) -> bool:
        """Whether the density/α pass also computes the splishsplash divergence warm start's mask."""
        return (self.backend.codegen.fuse_divergence_mask and p.divergence_solver and p.warm_start == "splishsplash"
                and warm_start_for(p).only_compressed)

    # ---------------------------------------------------------------- the step
    def step(self, state, data, p: SolverParams, dt: float, settling: bool = False, timer: Timer = Timer()) -> None:
        """Every launch of one step, in order, with no host read: what a CUDA graph captures."""
        if settling and p.settle_warm_start == "off":
            p = p.model_copy(update={"warm_start": "off"})
        ws = warm_start_for(p)
        data.stepped = True  # (the step's partial sums and maxima start cleared: Data, then each step's gather_stats)
        timer.start()
        if self.moving is not None:
            self.moving.place(data)
        self.find_neighbors(state, data)
        if self.maps is not None:
            self.maps.sample(state)
        timer.mark(0)
        self.density_and_alpha(state, data, p)
        if self.mls is not None:
            self.mls.fit(state, data)
        timer.mark(1)
        self.solve_divergence(state, data, p, ws, dt)
        timer.mark(2)
        self.non_pressure_forces(state, data, dt, settling)
        if self.mls is not None:
            self.mls.push(state, data, dt)
        timer.mark(3)
        self._solve(DENSITY, state, data, dt, p, ws)
        timer.mark(4)
        if self.shift is not None:
            self.shift.apply(state, data, dt)
        self.integrate(state, data, dt)
        self.contain(state, data, dt)
        timer.mark(5)
        self.gather_stats(state, data)

    def find_neighbors(self, state, data) -> None:
        """Index pass, sort (every `sort_every` steps, or a shuffle for the random curve), then the lists."""
        g, nk, dev, n, s, d = self.model.grid, self.nk, self.device, state.capacity, state, data
        b = self.backend
        random = b.curve == "random"
        if random or b.sort_every > 1:
            launch(nk["sort_tick"], 1, dev, every=b.sort_every, state=s.step_count, cond=d.sort_cond)

        def index_pass(kernel):
            d.cell_count.zero_()
            launch(nk[kernel], n, dev, self.block_dim, x=s.x, n_active=s.n_active, nb=d.nb, state=s.step_count,
                   keys=d.keys, rank=d.rank, cell_count=d.cell_count, flags=s.flags)
            wp.utils.array_scan(d.cell_count, d.cell_start, inclusive=False)
            launch(nk["scatter_perm"], n, dev, self.block_dim, keys=d.keys, rank=d.rank, cell_start=d.cell_start, n_keys=g.n_keys,
                   perm=d.perm, n_active=s.n_active)

        def gather():
            self.gather(state, data)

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
            wp.capture_if(d.sort_cond, on_true=gather)
        self.storage.build(self.nk, self.model, state, data, dev, self.block_dim)

    def gather(self, state, data) -> None:
        """Gather every travelling array along `perm` (which becomes the identity) and compact the lost to the tail."""
        s, d, k = state, data, self.kernels
        if self.viscosity is not None:  # its warm start travels too (before the reorder resets the permutation)
            self.viscosity.gather(s, d)
        if self.phases is not None:  # the phases travel too
            self.phases.gather(s, d)
        self._launch(k.reorder, s, x=s.x, v=s.v, ks=s.ks, kvs=s.kvs, pid=s.pid, keys=d.keys, cell_start=d.cell_start,
                     n_keys=self.model.grid.n_keys, perm=d.perm, x2=d.x2, v2=d.v2, ks2=d.ks2, kvs2=d.kvs2, pid2=d.pid2,
                     keys2=d.rank, n_active=s.n_active)
        # copied back rather than swapped, so the buffers keep their addresses (a captured graph stays valid)
        self._launch(k.reorder_back, s, x2=d.x2, v2=d.v2, ks2=d.ks2, kvs2=d.kvs2, pid2=d.pid2, keys2=d.rank,
                     x=s.x, v=s.v, ks=s.ks, kvs=s.kvs, pid=s.pid, keys=d.keys)

    def density_and_alpha(self, state, data, p: SolverParams) -> None:
        """ρ and α/ρ of every particle (and, fused, the divergence warm start's mask)."""
        m, s, d, T = self.model, state, data, self.model.dtype
        kernel = self.kernels.density_alpha_mask if self.fused_divergence_mask(p) else self.kernels.density_alpha
        self._launch(kernel, s, mass=T(m.mass), h=T(m.h), bx=self.bx, bpsi=self.bpsi, bv=m.bv, x=s.x, n_active=s.n_active,
                     nb=d.nb, rho=d.rho, a=d.a, v=s.v, src=d.src)
        if self.phases is not None:
            self.phases.scale_alpha(s, d)

    def solve_divergence(self, state, data, p: SolverParams, ws: WarmStart, dt: float) -> None:
        """Make the velocity field divergence-free (Dρ/Dt = 0), or only zero its report when switched off."""
        if p.divergence_solver:
            self._solve(DIVERGENCE, state, data, dt, p, ws)
        else:
            data.iterations["divergence"].zero_()
            data.error["divergence"].zero_()
            data.kappa_divergence.zero_()  # the sort wrote its buffer; the read-out adds it

    def non_pressure_forces(self, state, data, dt: float, settling: bool) -> None:
        """The implicit viscosity's solve where the scene has one, then gravity and XSPH viscosity (and the settling phase's
        damping) and air drag into the velocities, then the extra terms."""
        m, s, d, T = self.model, state, data, self.model.dtype
        if self.viscosity is not None:
            self.viscosity.apply(s, d, dt)
        self._launch(self.kernels.non_pressure, s, mass=T(m.mass), h=T(m.h), rho0=T(m.rho0), gravity=m.vec3(*m.gravity),
                     visc=T(m.viscosity), bx=m.bx, bpsi=m.bpsi, bsolid=m.bsolid, x=s.x, v=s.v, n_active=s.n_active, rho=d.rho,
                     nb=d.nb, dt=T(dt), damping=T(m.settle_damping if settling else 0.0), v_out=d.v2, force=d.force)
        if self.drag is not None:
            self.drag.apply(s, d, dt)
        wp.copy(s.v, d.v2)
        if self.phases is not None:
            self.phases.viscosity(s, d)
        for term in self.extra_forces:
            term.apply(s, d, dt)

    def integrate(self, state, data, dt: float) -> None:
        """x += Δt v; a particle faster than the failure policy's max_speed is taken out when max_ejected allows."""
        s, d, T = state, data, self.model.dtype
        self._launch(self.kernels.integrate, s, v=s.v, n_active=s.n_active, nb=d.nb, dt=T(dt), eject_speed=T(self.model.eject_speed),
                     x=s.x, speed_front=d.speed_front, flags=s.flags)

    def contain(self, state, data, dt: float) -> None:
        """Put fluid found beyond a declared surface back (solver/containment.py): inside the container, out of every solid."""
        s, d, c = state, data, self.containment
        self._launch(c.kernel, s, n_active=s.n_active, nb=d.nb, dt=self.model.dtype(dt), x=s.x, v=s.v, counts=d.contained,
                     penetration=d.penetration, speed_front=d.speed_front, flags=s.flags, mass=self.model.dtype(self.model.mass),
                     force=d.force, **c.args())

    def gather_stats(self, state, data) -> None:
        s, d = state, data
        launch_tiled(self.kernels.gather_stats, [1], self.device, REDUCE_BLOCK,
                     n_active=s.n_active, flags=s.flags, overflow=d.overflow, speed_front=d.speed_front,
                     it_density=d.iterations["density"], it_divergence=d.iterations["divergence"],
                     err_density=d.error["density"], err_divergence=d.error["divergence"],
                     it_viscosity=d.iterations["viscosity"], err_viscosity=d.error["viscosity"],
                     force=d.force, n_force=self.model.n_probed, contained=d.contained,
                     penetration=d.penetration, stats=d.stats)

    def pressure_field(self, state, data):
        """p [Pa] of every slot after the step (zero before the first), from both solves' Σ κ/ρ = p/ρ² (Shepard-averaged over the fluid
        neighbours of the step's lists or cells; docs/algorithm.md, "Pressure")."""
        m, s, d, T = self.model, state, data, self.model.dtype
        out = d.pressure_buffer()
        if not d.stepped:  # no solve has run since the build (or the resume): no density, no pressure yet
            out.zero_()
            return out
        self._launch(self.kernels.pressure_of, s, mass=T(m.mass), h=T(m.h), x=s.x, n_active=s.n_active, rho=d.rho, kappa=d.kappa,
                     kappa_divergence=d.kappa_divergence, nb=d.nb, p=out)
        return out

    # ---------------------------------------------------------------- one pressure solve
    def _solve(self, which: SolveSpec, state, data, dt: float, p: SolverParams, ws: WarmStart) -> None:
        m, s, d, dev, k = self.model, state, data, self.device, self.kernels
        T = m.dtype
        rho0 = m.rho0
        is_density = which is DENSITY
        store = getattr(s, which.store)
        kappa = getattr(d, which.kappa)
        # the store is Δt-independent: κ/ρ · ρ0Δt² (density) resp. κ/ρ · ρ0Δt (divergence)
        scale = rho0 * dt * dt if is_density else rho0 * dt
        conv = 1.0 / rho0 if is_density else dt / rho0  # the mean source in the threshold's units
        thr, lo, hi = getattr(p, which.threshold), getattr(p, which.min_iterations), getattr(p, which.max_iterations)
        it, cond, err = d.iterations[which.name], d.go_on[which.name], d.error[which.name]
        # the source pass of an iteration that ends at the cap computes an error only the report reads and an
        # increment nobody applies: unless verify_at_cap, the loop's source skips it (reads `it` on the device)
        stale_at_cap = 0 if self.backend.verify_at_cap else 1
        src_kernel = k.density_source if is_density else k.divergence_source
        src_args = dict(mass=T(m.mass), h=T(m.h), rho0=T(rho0), bx=self.bx, bpsi=self.bpsi, bv=m.bv, v=s.v, n_active=s.n_active, rho=d.rho, a=d.a,
                        nb=d.nb, kappa=kappa, it=it, dt=T(dt), two_sided=int(ws.two_sided),
                        relax=T(getattr(p, which.relaxation)), x=s.x, src=d.src, kr=d.kr,
                        err_sum=d.err_sum)

        def source(skip_from: int = SKIP_NEVER, summed: int = 1):
            self._launch(src_kernel, s, skip_from=skip_from, summed=summed, **src_args)

        bkr, bmirror = (d.mls.bkr, d.mls.mirror) if self.mls is not None else (self._no_bkr, self._no_bkr)

        def apply():
            if self.mls is not None:
                self.mls.extrapolate(s, d)
            self._launch(k.apply_pressure, s, mass=T(m.mass), h=T(m.h), bx=self.bx, bpsi=self.bpsi, bsolid=self.bsolid, x=s.x,
                         n_active=s.n_active, kr=d.kr, nb=d.nb, inv_s=self.inv_s, bkr=bkr, bmirror=bmirror, dt=T(dt), v=s.v,
                         kappa=kappa, force=d.force)

        def condition(advance: int):
            launch_tiled(k.solver_condition, [1], dev, REDUCE_BLOCK,
                         n_active=s.n_active, prev_stats=d.stats, scale=float(conv), threshold=float(thr), min_iter=int(lo),
                         max_iter=int(hi), advance=advance, adapt_speed=float(p.adaptive_speed if p.adaptive_thresholds else 0.0),
                         adapt_lo=float(p.adaptive_range[0]), adapt_hi=float(p.adaptive_range[1]), stale_at_cap=stale_at_cap,
                         err_sum=d.err_sum, it=it, cond=cond, err=err)

        # err_sum is all zeros between passes (Data starts it so, and every stop test clears what it read)
        if not ws.enabled or (ws.only_compressed and not (not is_density and self.fused_divergence_mask(p))):
            # a pass that a warm start applied everywhere does not need: its source is recomputed after the warm
            # start, and only the compressed-only mask reads this one (which density_alpha_mask has already written
            # for the divergence solve when fused); before a warm start its error is nobody's, so it is not summed
            source(summed=0 if ws.enabled else 1)
        if ws.enabled:
            self._launch(k.warm_start_kr, s, store=store, n_active=s.n_active, src=d.src, rho=d.rho, clamp=T(ws.cap(which.clamp)),
                         scale=T(1.0 / scale), factor=T(ws.factor), only_compressed=int(ws.only_compressed),
                         rho_min=T(p.warm_start_min_density * rho0), kr=d.kr, kappa=kappa, x=s.x)
            apply()
            source()
        else:
            self._launch(k.zero_kappa, s, n_active=s.n_active, kappa=kappa)
        condition(0)  # also starts the iteration count from 0

        def body():
            apply()
            source(hi - 1 if stale_at_cap else SKIP_NEVER)
            condition(1)

        wp.capture_while(cond, body)
        self._launch(k.store_kappa, s, n_active=s.n_active, kappa=kappa, scale=T(scale), blend=T(ws.blend), store=store)
