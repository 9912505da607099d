"""`Simulation`: a scene's particles on a Warp device and the DFSPH time step over them.

Static *model* (boundary particles, their volumes, the grid) is built once; the dynamic *state*
(positions, velocities, densities, κ stores) is reordered along the cell curve at every sort; the
step launches the kernels of `dfsph_kernels` and reads back one small stats array per step.
"""

from __future__ import annotations

import math
import os
import time as _time
from dataclasses import dataclass

import numpy as np
import warp as wp

from . import codegen, scenes
from .boundary import boundary_volumes
from .config import JobSpec, SolverParams
from .dfsph_kernels import PARTIALS, SKIP_NEVER, Features, make_dfsph_kernels
from .errors import ConfigError, DeviceMemoryError, SimulationFailed
from .kernels import reference_tables
from .metrics import PHASES, StepRecord, summarize
from .neighbors import Grid, make_nb_struct, make_neighbor_kernels, static_cells

# Warm-start clamps of SPlisHSPlasH 2.x, in its units (κ·ρ0·Δt² resp. κ·ρ0·Δt, see DFSPH.md)
WARM_CLAMP_DENSITY = 0.00025
WARM_CLAMP_DIVERGENCE = 0.5
# The `filtered` warm start: the store is an exponential average of κ over steps (weight filter_blend
# for the newest) and the solve starts from filter_scale (β, 0.9) of it. Warm start gives the pressure field a
# memory that, with few iterations a step, rings like a sound wave (period ≈ 4H/(n·d) steps, see
# benchmarks/results/warmstart.md); the average passes the steady pressure and not the ringing, and
# β < 1 leaves the one-sided solver a deficit to fill, so excess pressure cannot ratchet up.
DEFAULT_MAX_PARTICLES = 50_000_000
# threads of the one-block reductions (the solver's stop test, the step's stats)
REDUCE_BLOCK = 256


def resolve_device(device: str | None) -> str:
    if device in (None, "", "auto"):
        return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"
    if device.startswith("cuda") and wp.get_cuda_device_count() == 0:
        raise ConfigError(f"device {device!r} requested but no CUDA device is available")
    if device != "cpu" and not device.startswith("cuda"):
        raise ConfigError(f"unknown device {device!r}: use cpu, cuda or cuda:N")
    return "cuda:0" if device == "cuda" else device


def bytes_per_particle(spec: JobSpec) -> tuple[int, int]:
    """(bytes per fluid particle, bytes per boundary particle) of device memory."""
    s = 4 if spec.numerics.precision == "fp32" else 8
    n = spec.numerics
    comps = 3 if n.layout == "vec3" else 4
    lists = 0
    if n.neighbor_storage == "lists":
        lists = (n.max_fluid_neighbors + 1) * 4 + {"lists": (n.max_boundary_neighbors + 1) * 4, "shared": 4, "cells": 0}[n.boundary_storage]
    # x, v (and their sort buffers), rho, a, src, kr, kappa, ks, kvs (+2 buffers); pid ×2, keys, rank, perm
    fluid = 4 * comps * s + 9 * s + 5 * 4 + lists
    boundary = 3 * s + s + 4
    return fluid, boundary


def estimate_memory(spec: JobSpec) -> dict:
    fluid, boundary = scenes.estimate_counts(spec.scene)
    bf, bb = bytes_per_particle(spec)
    num = spec.numerics
    try:
        grid = Grid.around(*scenes.domain(spec.scene), 2 * spec.scene.spacing, num.curve, table=num.curve_table)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    # fluid and boundary cell ranges by key (4 arrays), and the key table
    cells = grid.dims[0] * grid.dims[1] * grid.dims[2]
    total = fluid * bf + boundary * bb + 16 * grid.n_keys + (4 * cells if num.curve_table else 0) + (1 << 20)
    return {"fluid": fluid, "boundary": boundary, "bytes": int(total), "cells": grid.n_keys}


def list_index_limit(spec: JobSpec, fluid: int) -> str | None:
    """Why `fluid` particles cannot have these neighbour lists, or None. List entry k of particle i sits at k·n + i in
    one Warp array, whose length (and the kernels' int32 index) must stay below 2^31: a limit on the particle count
    that no amount of memory lifts."""
    num = spec.numerics
    if num.neighbor_storage != "lists":
        return None
    slots = max(num.max_fluid_neighbors, num.max_boundary_neighbors if num.boundary_storage == "lists" else 0)
    if fluid * slots < 2**31:
        return None
    return (f"{fluid:,} fluid particles × {slots} neighbour slots exceed the 2^31 entries one list can index: at most "
            f"{(2**31 - 1) // slots:,} particles with these slots; lower max_fluid_neighbors (the dam break's fullest list holds "
            f"32) or use neighbor_storage='cells'")


def free_memory(device: str) -> int:
    if device.startswith("cuda"):
        return int(wp.get_device(device).free_memory)
    return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))


@dataclass
class SolidInfo:
    name: str
    kind: str
    index: int  # force slot, -1 if not probed
    center: tuple | None
    radius: float | None
    buoyancy: float | None  # ρ0 g V of a closed solid [N]: the force on it when fully immersed at rest
    shell_radius: float | None = None  # a sphere's: the distance of its particles from its centre [m]
    volume: float | None = None  # its closed volume [m³]

    def as_dict(self) -> dict:
        return {"name": self.name, "kind": self.kind, "buoyancy": self.buoyancy, "center": self.center, "radius": self.radius,
                "shell_radius": self.shell_radius, "volume": self.volume}


class _PhaseTimer:
    """GPU events on CUDA (read after the step's one sync), host clock on the CPU."""

    def __init__(self, device: str):
        self.cuda = device.startswith("cuda")
        self.device = device
        if self.cuda:
            self.events = [wp.Event(device, enable_timing=True) for _ in range(len(PHASES) + 1)]

    def start(self):
        if self.cuda:
            wp.record_event(self.events[0])
        else:
            self.t = [_time.perf_counter()]

    def mark(self, k: int):
        if self.cuda:
            wp.record_event(self.events[k + 1])
        else:
            self.t.append(_time.perf_counter())

    def mark_total(self):
        if self.cuda:
            wp.record_event(self.events[-1])
        else:
            self.t.append(_time.perf_counter())

    def read_total(self) -> float:
        if self.cuda:
            return wp.get_event_elapsed_time(self.events[0], self.events[-1])
        return 1000.0 * (self.t[-1] - self.t[0])

    def read(self) -> dict[str, float]:
        if self.cuda:
            return {p: wp.get_event_elapsed_time(self.events[k], self.events[k + 1]) for k, p in enumerate(PHASES)}
        return {p: 1000.0 * (self.t[k + 1] - self.t[k]) for k, p in enumerate(PHASES)}


class _NoTimer:
    def start(self):
        pass

    def mark(self, k: int):
        pass


class Simulation:
    """One scene on one device. `step()` advances one time step and returns its `StepRecord`."""

    def __init__(self, spec: JobSpec | dict, device: str | None = None, checkpoint: dict | None = None,
                 max_particles: int = DEFAULT_MAX_PARTICLES):
        self.spec = JobSpec.model_validate(spec)
        self.device = resolve_device(device)
        est = estimate_memory(self.spec)
        if est["fluid"] <= 0:
            raise ConfigError("the scene holds no fluid particle")
        if est["fluid"] > max_particles:
            raise ConfigError(f"scene has {est['fluid']:,} fluid particles, more than the limit of {max_particles:,}")
        too_long = list_index_limit(self.spec, est["fluid"])
        if too_long:
            raise ConfigError(too_long)
        num = self.spec.numerics
        free = free_memory(self.device)
        if est["bytes"] > 0.9 * free:
            raise DeviceMemoryError(
                f"scene needs about {est['bytes'] / 2**30:.2f} GiB on {self.device} "
                f"({est['fluid']:,} fluid particles) but only {free / 2**30:.2f} GiB is free"
            )
        self.codegen = codegen.current()  # the compile options of this simulation's kernels
        self.bd = self.codegen.block_dim
        self.dtype = wp.float32 if num.precision == "fp32" else wp.float64
        self.vec3 = wp.types.vector(3, self.dtype)
        self.setup = scenes.build(self.spec.scene, self.device)
        d = self.setup.spacing
        self.radius = 0.5 * d
        self.h = 2.0 * d
        self.rho0 = num.rest_density
        # the regular lattice sums to 1/d³ (within 3e-5 for h = 2d), so m = ρ0 d³ starts it at rest
        self.mass = self.rho0 * d**3
        self._params = self.spec.params.model_copy()
        self._pending: dict = {}
        self.step_index = 0
        self.time = 0.0
        self.initial_fluid = len(self.setup.fluid)
        self.trapped = 0  # fluid particles taken out of closed solids at the end of the settling phase
        self._build_model()
        self._build_state(checkpoint)
        self._timer = _PhaseTimer(self.device)
        self._last_max_speed = 0.0

    # ---------------------------------------------------------------- set-up
    def _build_model(self):
        dev, s = self.device, self.setup
        num = self.spec.numerics
        self.grid = Grid.around(s.box_lo, s.box_hi, self.h, num.curve, table=num.curve_table)
        self.features = Features.of(num)
        self.key_table = wp.array(self.grid.key_table(), dtype=wp.int32, device=dev)
        ktab = reference_tables() if num.kernel_eval == "table" else np.zeros(1)
        self.ktab = wp.array(ktab, dtype=self.dtype, device=dev)
        pts, sid, self.solids = [], [], []
        slot = 0
        for k, solid in enumerate(s.solids):
            pts.append(solid.points)
            index = -1
            if solid.probed:
                index, slot = slot, slot + 1
            sid.append(np.full(len(solid.points), index, dtype=np.int32))
            vol = solid.displaced_volume()
            g = float(np.linalg.norm(self.spec.numerics.gravity))
            shell = float(np.linalg.norm(solid.points - np.asarray(solid.center), axis=1).mean()) if solid.kind == "sphere" else None
            self.solids.append(SolidInfo(solid.name, solid.kind, index, solid.center, solid.radius,
                                         self.rho0 * g * vol if vol else None, shell, vol))
        self.n_probed = slot
        self.has_boundary = bool(pts)
        if self.has_boundary:
            bpts = np.concatenate(pts)
            bpsi = self.rho0 * boundary_volumes(s.solids, self.h, dev)
            bsid = np.concatenate(sid)
            order, start, count = static_cells(self.grid, bpts)
            bpts, bpsi, bsid = bpts[order], bpsi[order], bsid[order]
        else:
            bpts = np.zeros((1, 3))
            bpsi = np.zeros(1)
            bsid = np.full(1, -1, dtype=np.int32)
            start = np.zeros(self.grid.n_keys, dtype=np.int32)
            count = np.zeros(self.grid.n_keys, dtype=np.int32)
        self.n_boundary = len(bpts) if self.has_boundary else 0
        self.bx = wp.array(bpts, dtype=self.vec3, device=dev)
        self.bpsi = wp.array(bpsi, dtype=self.dtype, device=dev)
        self.bsolid = wp.array(bsid, dtype=wp.int32, device=dev)
        self.b_start = wp.array(start, dtype=wp.int32, device=dev)
        self.b_count = wp.array(count, dtype=wp.int32, device=dev)
        self.boundary_points = bpts if self.has_boundary else np.zeros((0, 3))
        self.force = wp.zeros(2 * max(1, self.n_probed), dtype=wp.vec3d, device=dev)  # force and torque per probed solid

    def _build_state(self, checkpoint):
        dev, dt, v3 = self.device, self.dtype, self.vec3
        if checkpoint is not None:
            x0 = np.asarray(checkpoint["x"], dtype=np.float64)
            v0 = np.asarray(checkpoint["v"], dtype=np.float64)
            ks0 = np.asarray(checkpoint["ks"])
            kvs0 = np.asarray(checkpoint["kvs"])
            pid0 = np.asarray(checkpoint["pid"], dtype=np.int32)
            self.step_index = int(checkpoint["step"])
            self.time = float(checkpoint["time"])
            self._params = SolverParams.model_validate(checkpoint["params"])
            self.initial_fluid = int(checkpoint["initial_fluid"])
            self.trapped = int(checkpoint.get("trapped", 0))
            ejected0 = int(checkpoint.get("ejected", 0))
            returned0 = int(checkpoint.get("returned", 0))
        else:
            ejected0 = returned0 = 0
            x0 = self.setup.fluid
            v0 = np.zeros_like(x0)
            ks0 = np.zeros(len(x0))
            kvs0 = np.zeros(len(x0))
            pid0 = np.arange(len(x0), dtype=np.int32)
        n = self.capacity = len(x0)
        num = self.spec.numerics
        if num.layout != "vec3":  # x.w: the mass (vec4) or κ/ρ (vec4_kappa); v.w: the density, written by density_alpha
            self.xvec = self.vvec = wp.types.vector(4, dt)
            x0 = np.concatenate([x0, np.full((n, 1), self.mass if num.layout == "vec4" else 0.0)], axis=1)
            v0 = np.concatenate([v0, np.zeros((n, 1))], axis=1)
        else:
            self.xvec = self.vvec = v3
        self.x = wp.array(x0, dtype=self.xvec, device=dev)
        self.v = wp.array(v0, dtype=self.vvec, device=dev)
        self.ks = wp.array(ks0, dtype=dt, device=dev)
        self.kvs = wp.array(kvs0, dtype=dt, device=dev)
        self.pid = wp.array(pid0, dtype=wp.int32, device=dev)
        self.x2 = wp.empty_like(self.x)
        self.v2 = wp.empty_like(self.v)
        self.ks2 = wp.empty_like(self.ks)
        self.kvs2 = wp.empty_like(self.kvs)
        self.pid2 = wp.empty_like(self.pid)
        for name in ("rho", "a", "src", "kr", "kappa"):
            setattr(self, name, wp.zeros(n, dtype=dt, device=dev))
        for name in ("keys", "rank", "perm"):
            setattr(self, name, wp.zeros(n, dtype=wp.int32, device=dev))
        # neighbor_storage=cells: no lists at all (length-1 placeholders keep the kernels' signature)
        lists = num.neighbor_storage == "lists"
        self.nbr = wp.zeros(n * num.max_fluid_neighbors if lists else 1, dtype=wp.int32, device=dev)
        self.nbr_count = wp.zeros(n if lists else 1, dtype=wp.int32, device=dev)
        blists = lists and num.boundary_storage == "lists"  # "shared": the boundary entries follow the fluid ones in nbr
        self.bnbr = wp.zeros(n * num.max_boundary_neighbors if blists else 1, dtype=wp.int32, device=dev)
        self.bnbr_count = wp.zeros(n if lists and num.boundary_storage != "cells" else 1, dtype=wp.int32, device=dev)
        self.cell_count = wp.zeros(self.grid.n_keys + 1, dtype=wp.int32, device=dev)
        self.cell_start = wp.zeros(self.grid.n_keys + 1, dtype=wp.int32, device=dev)
        # [0]: slots the kernels run over; [1]: particles inside the domain (they differ between sorts)
        self.n_active = wp.array([n, n], dtype=wp.int32, device=dev)
        self.sort_state = wp.array([self.step_index], dtype=wp.int32, device=dev)  # step counter of the sort schedule
        self.sort_cond = wp.zeros(1, dtype=wp.int32, device=dev)
        # [0]: non-finite position, [1]: non-finite velocity, [2]: particles ejected so far (carried over by a checkpoint, so
        # max_ejected bounds the whole run), [3]: fluid particles put back out of a sphere so far
        self.flags = wp.array([0, 0, ejected0, returned0], dtype=wp.int32, device=dev)
        self.speed_front = wp.zeros(2 * PARTIALS, dtype=wp.float32, device=dev)
        self.err_sum = wp.zeros(PARTIALS, dtype=wp.float64, device=dev)
        self.solver_it = {k: wp.zeros(1, dtype=wp.int32, device=dev) for k in ("density", "divergence")}
        self.solver_cond = {k: wp.zeros(1, dtype=wp.int32, device=dev) for k in ("density", "divergence")}
        self.solver_err = {k: wp.zeros(1, dtype=wp.float64, device=dev) for k in ("density", "divergence")}
        self.overflow = wp.zeros(2, dtype=wp.int32, device=dev)
        self._ejected_slot = 10 + 6 * max(1, self.n_probed)  # the run's counts, after the force slots (written by gather_stats)
        self._returned_slot = self._ejected_slot + 1
        self.stats = wp.zeros(self._returned_slot + 1, dtype=wp.float64, device=dev)
        self._graph, self._graph_key = None, None
        f = self.features
        self.nk = make_neighbor_kernels(self.dtype, num.curve, num.curve_table, f.perm, num.layout, num.neighbor_order == "sorted", self.codegen)
        g = self.grid
        nb = self.nb = make_nb_struct(self.dtype)()
        nb.capacity = n
        nb.nbr, nb.nbr_count, nb.bnbr, nb.bnbr_count = self.nbr, self.nbr_count, self.bnbr, self.bnbr_count
        nb.cell_start, nb.cell_count, nb.perm, nb.keys = self.cell_start, self.cell_count, self.perm, self.keys
        nb.b_start, nb.b_count, nb.key_table, nb.ktab = self.b_start, self.b_count, self.key_table, self.ktab
        nb.origin = v3(*g.origin)
        nb.inv_cell = dt(1.0 / g.cell)
        nb.dims = wp.vec3i(*g.dims)
        nb.cp = wp.vec4i(*g.cp)
        nb.n_keys = g.n_keys
        nb.h2 = dt(self.h * self.h)

    def _kernels(self, viscous: bool):
        return make_dfsph_kernels(self.dtype, self.has_boundary, self.n_probed > 0, viscous, self.features, self.codegen)

    # ---------------------------------------------------------------- live parameters
    @property
    def params(self) -> SolverParams:
        """The parameters in effect (a copy); changes go through `set_params`."""
        merged = self._params.model_dump() | self._pending
        return SolverParams.model_validate(merged) if self._pending else self._params.model_copy()

    def set_params(self, changes: dict | None = None, **kw) -> SolverParams:
        """Validate a partial change; it takes effect at the start of the next step."""
        changes = dict(changes or {}) | kw
        unknown = set(changes) - set(SolverParams.model_fields)
        if unknown:
            raise ConfigError(f"unknown parameter(s): {', '.join(sorted(unknown))}")
        merged = SolverParams.model_validate(self._params.model_dump() | self._pending | changes)
        self._pending |= changes
        return merged

    # ---------------------------------------------------------------- the step
    def _sort_and_lists(self):
        """Index pass, sort (every `sort_every` steps, or a shuffle for the random curve), then the lists."""
        g, nk, dev, n, nb = self.grid, self.nk, self.device, self.capacity, self.nb
        num = self.spec.numerics
        random = num.curve == "random"
        if random or num.sort_every > 1:
            wp.launch(nk["sort_tick"], 1, inputs=[num.sort_every], outputs=[self.sort_state, self.sort_cond], device=dev)

        def index_pass(kernel):
            self.cell_count.zero_()
            wp.launch(nk[kernel], n, block_dim=self.bd, inputs=[self.x, self.n_active, nb, self.sort_state],
                      outputs=[self.keys, self.rank, self.cell_count, self.flags], device=dev)
            wp.utils.array_scan(self.cell_count, self.cell_start, inclusive=False)
            wp.launch(nk["scatter_perm"], n, block_dim=self.bd, inputs=[self.keys, self.rank, self.cell_start, g.n_keys],
                      outputs=[self.perm, self.n_active], device=dev)

        def gather():
            wp.launch(self._kernels(False)["reorder"], n, block_dim=self.bd,
                      inputs=[self.perm, self.cell_start, g.n_keys, self.x, self.v, self.ks, self.kvs, self.pid, self.keys],
                      outputs=[self.x2, self.v2, self.ks2, self.kvs2, self.pid2, self.rank, self.n_active], device=dev)
            wp.launch(self._kernels(False)["reorder_back"], n, block_dim=self.bd,
                      inputs=[self.x2, self.v2, self.ks2, self.kvs2, self.pid2, self.rank],
                      outputs=[self.x, self.v, self.ks, self.kvs, self.pid, self.keys], device=dev)

        if random:
            index_pass("assign_random")  # random buckets: the gather shuffles the data (and compacts the lost)
            gather()
            index_pass("assign_cells")  # the grid over the shuffled slots, through the permutation
        elif num.sort_every == 1:
            index_pass("assign_cells")
            gather()
        else:
            index_pass("assign_cells")
            # no scan or allocation inside: a conditional node of the step's graph on CUDA
            wp.capture_if(self.sort_cond, on_true=gather)
        if num.neighbor_storage == "lists":
            wp.launch(nk["build_fluid"], n, block_dim=self.bd,
                      inputs=[self.x, self.n_active, nb, self.x, self.cell_start, self.cell_count, 1, num.max_fluid_neighbors, self.nbr_count, 0],
                      outputs=[self.nbr, self.nbr_count, self.overflow[0:1]], device=dev)
            if self.has_boundary and num.boundary_storage != "cells":
                shared = num.boundary_storage == "shared"
                wp.launch(nk["build_boundary"], n, block_dim=self.bd,
                          inputs=[self.x, self.n_active, nb, self.bx, self.b_start, self.b_count, 0,
                                  num.max_fluid_neighbors if shared else num.max_boundary_neighbors, self.nbr_count, int(shared)],
                          outputs=[self.nbr if shared else self.bnbr, self.bnbr_count, self.overflow[1:2]], device=dev)

    def _lists(self):
        # what every neighbour kernel takes: the slot count and the neighbourhood struct (lists or cells)
        return [self.n_active, self.nb]

    def _fused_divergence_mask(self, p: SolverParams) -> bool:
        return self.codegen.fuse_divergence_mask and p.divergence_solver and p.warm_start == "splishsplash"

    def _solve(self, which: str, dt: float, p: SolverParams):
        K, dev, n = self._kernels(False), self.device, self.capacity
        T = self.dtype
        model = [T(self.mass), T(self.h)]
        two_sided = int(p.warm_start == "projected")
        b = [self.bx, self.bpsi]
        if which == "density":
            src_kernel = K["density_source"]
            src_inputs = [T(self.mass), T(self.h), T(self.rho0), *b, self.x, self.v, self.rho, self.a, *self._lists(), T(dt), self.kappa, two_sided]
            store, clamp, scale = self.ks, WARM_CLAMP_DENSITY, self.rho0 * dt * dt
            conv = 1.0 / self.rho0
            thr, lo, hi = p.density_threshold, p.min_density_iterations, p.max_density_iterations
        else:
            src_kernel = K["divergence_source"]
            src_inputs = [*model, *b, self.x, self.v, self.a, *self._lists(), T(dt), self.kappa, two_sided]
            store, clamp, scale = self.kvs, WARM_CLAMP_DIVERGENCE, self.rho0 * dt
            conv = dt / self.rho0
            thr, lo, hi = p.divergence_threshold, p.min_divergence_iterations, p.max_divergence_iterations
        it, cond, err = self.solver_it[which], self.solver_cond[which], self.solver_err[which]
        # the source pass of an iteration that ends at the cap computes an error only the report reads and an
        # increment nobody applies: unless verify_at_cap, the loop's source skips it (reads `it` on the device)
        stale_at_cap = 0 if self.spec.numerics.verify_at_cap else 1
        never = SKIP_NEVER

        def source(skip_from: int = never):
            wp.launch(src_kernel, n, block_dim=self.bd, inputs=[*src_inputs, it, skip_from], outputs=[self.src, self.kr, self.err_sum], device=dev)

        def pressure():
            wp.launch(K["apply_pressure"], n, block_dim=self.bd,
                      inputs=[*model, *b, self.bsolid, self.x, self.kr, *self._lists(), T(dt)],
                      outputs=[self.v, self.kappa, self.force], device=dev)

        def condition(advance: int):
            wp.launch_tiled(K["solver_condition"], dim=[1], block_dim=REDUCE_BLOCK,
                      inputs=[self.err_sum, self.n_active, float(conv), float(thr), int(lo), int(hi), advance, self.stats,
                              float(p.adaptive_speed if p.adaptive_thresholds else 0.0), float(p.adaptive_range[0]), float(p.adaptive_range[1]),
                              stale_at_cap],
                      outputs=[it, cond, err], device=dev)

        # splishsplash: half the clamped store where compressed; filtered: filter_scale of the averaged
        # store; paper and projected: the whole store everywhere (the paper's code also clamps κ below
        # at -0.5: ours is never negative, so that clamp never acts); projected's two-sided solve can
        # take back what is too much
        modes = {"splishsplash": (0.5, clamp, 1), "filtered": (p.filter_scale, 1e30, 0)}
        factor, cap, only_compressed = modes.get(p.warm_start, (1.0, 1e30, 0))
        if p.warm_start_clamp > 0.0:
            cap = p.warm_start_clamp * clamp
        self.err_sum.zero_()
        if p.warm_start == "off" or (only_compressed and not (which == "divergence" and self._fused_divergence_mask(p))):
            # a pass over the particles that a warm start applied everywhere does not need: its source
            # is recomputed after the warm start, and only the compressed-only mask reads this one (which
            # density_alpha_mask has already written for the divergence solve when fused)
            source()
        if p.warm_start != "off":
            wp.launch(K["warm_start_kr"], n, block_dim=self.bd,
                      inputs=[self.src, store, self.n_active, T(cap), T(1.0 / scale), T(factor), only_compressed, self.rho,
                              T(p.warm_start_min_density * self.rho0)],
                      outputs=[self.kr, self.kappa, self.x], device=dev)
            pressure()
            self.err_sum.zero_()
            source()
        else:
            wp.launch(K["zero_kappa"], n, block_dim=self.bd, inputs=[self.n_active, self.kappa], device=dev)
        it.zero_()
        condition(0)

        def body():
            pressure()
            source(hi - 1 if stale_at_cap else never)
            condition(1)

        wp.capture_while(cond, body)
        blend = p.filter_blend if p.warm_start == "filtered" else 1.0
        wp.launch(K["store_kappa"], n, block_dim=self.bd, inputs=[self.n_active, self.kappa, T(scale), T(blend), store], device=dev)

    def _enqueue_step(self, p: SolverParams, dt: float, settling: bool, timer) -> None:
        """Every launch of one step, in order, with no host read: what a CUDA graph captures."""
        dev, n, T = self.device, self.capacity, self.dtype
        K = self._kernels(p.viscosity > 0.0)
        self.force.zero_()
        self.speed_front.zero_()
        timer.start()
        self._sort_and_lists()
        timer.mark(0)
        fused_mask = self._fused_divergence_mask(p)
        wp.launch(K["density_alpha_mask" if fused_mask else "density_alpha"], n, block_dim=self.bd,
                  inputs=[T(self.mass), T(self.h), self.bx, self.bpsi, self.x, *self._lists()],
                  outputs=[self.rho, self.a, self.v, self.src], device=dev)
        timer.mark(1)
        if p.divergence_solver:
            self._solve("divergence", dt, p)
        else:
            self.solver_it["divergence"].zero_()
            self.solver_err["divergence"].zero_()
        timer.mark(2)
        g = self.vec3(*self.spec.numerics.gravity)
        wp.launch(K["non_pressure"], n, block_dim=self.bd,
                  inputs=[T(self.mass), T(self.h), self.x, self.v, self.rho, *self._lists(),
                          g, T(p.viscosity), T(dt), T(self.setup.settle_damping if settling else 0.0)],
                  outputs=[self.v2], device=dev)
        wp.copy(self.v, self.v2)
        timer.mark(3)
        self._solve("density", dt, p)
        timer.mark(4)
        num = self.spec.numerics
        eject = num.max_speed if num.max_ejected > 0 else 1e30  # with no ejection allowed, _check fails the run on the fastest
        wp.launch(K["integrate"], n, block_dim=self.bd, inputs=[self.v, *self._lists(), T(dt), T(eject)],
                  outputs=[self.x, self.speed_front, self.flags], device=dev)
        if self.setup.keep_out_of_spheres:
            for s in self.solids:
                if s.kind == "sphere":
                    wp.launch(K["keep_out_of_sphere"], n, block_dim=self.bd,
                              inputs=[*self._lists(), self.vec3(*s.center), T(s.shell_radius), T(0.5 * self.setup.spacing)],
                              outputs=[self.x, self.v, self.flags], device=dev)
        timer.mark(5)
        wp.launch_tiled(K["gather_stats"], dim=[1], block_dim=REDUCE_BLOCK,
                  inputs=[self.n_active, self.flags, self.overflow, self.speed_front, self.solver_it["density"],
                          self.solver_it["divergence"], self.solver_err["density"], self.solver_err["divergence"],
                          self.force, self.n_probed, self._ejected_slot],
                  outputs=[self.stats], device=dev)

    def _use_graph(self, p: SolverParams) -> bool:
        return self.device.startswith("cuda") and self.spec.numerics.cuda_graph and not p.adaptive_dt

    def _next_step_settings(self):
        if self._pending:
            new = SolverParams.model_validate(self._params.model_dump() | self._pending)
            if new != self._params:  # a change to the same values keeps the object, and so the graph
                self._params = new
            self._pending = {}
        p = self._params
        dt = p.dt
        if p.adaptive_dt and self._last_max_speed > 0:
            dt = min(p.dt, max(p.dt_min, p.cfl * self.radius / self._last_max_speed))
        return p, dt, self.time < self.setup.settle_time

    def _graph_is_for(self, p: SolverParams, dt: float, settling: bool) -> bool:
        # `_params` is replaced, never mutated, when a live parameter changes: identity is the test
        k = self._graph_key
        return k is not None and k[0] is p and k[1:] == (dt, settling)

    def _graph_for(self, p: SolverParams, dt: float, settling: bool):
        # the whole step, solver loops included (conditional nodes), replayed as one graph; it is
        # captured again only when a live parameter or the settling phase changes
        if not self._graph_is_for(p, dt, settling):
            with wp.ScopedCapture(device=self.device) as cap:
                self._enqueue_step(p, dt, settling, _NoTimer())
            self._graph, self._graph_key = cap.graph, (p, dt, settling)
        return self._graph

    def step(self) -> StepRecord:
        p, dt, settling = self._next_step_settings()
        if self._use_graph(p):
            graph = self._graph_for(p, dt, settling)
            self._timer.start()
            wp.capture_launch(graph)
            self._timer.mark_total()
        else:
            self._enqueue_step(p, dt, settling, self._timer)
        st = self.stats.numpy()  # the step's one host round trip: a few scalars (events are read after it)
        if self._use_graph(p):
            by_phase, total = {}, self._timer.read_total()  # a graph is timed whole
        else:
            by_phase = self._timer.read()
            total = float(sum(by_phase.values()))
        return self._record(st, dt, settling, total, by_phase)

    def advance(self, n: int) -> list[StepRecord]:
        """`n` steps; with the CUDA graph, each step's stats are read while the next step runs.

        `step()` waits for every step's few scalars before launching the next, which leaves the GPU
        idle for the host's turn (~0.1 ms a step on the 288 k dam break, H100: this gains ~1 %). Here the
        stats of step k are copied to pinned host memory behind step k and read after step k + 1 is
        launched. Records and failures are the same as `step()`'s, in order, except that a failure
        of step k is raised with step k + 1 already run (its record is dropped). Live parameter
        changes take effect at the next batch. Without the graph it is `n` calls of `step()`.
        """
        p, dt, settling = self._next_step_settings()
        if not self._use_graph(p) or p.adaptive_dt or n < 2:
            return [self.step() for _ in range(n)]
        dev = self.device
        host = self._host_stats = getattr(self, "_host_stats", None) or [
            wp.empty(self.stats.shape, dtype=wp.float64, device="cpu", pinned=True) for _ in range(2)]
        ev = self._pipe_events = getattr(self, "_pipe_events", None) or [
            [wp.Event(dev, enable_timing=True) for _ in range(3)] for _ in range(2)]
        recs, pending, t = [], None, self.time

        def finish(launched):
            buf, pdt, pset, e = launched
            wp.synchronize_event(e[2])
            recs.append(self._record(buf.numpy().copy(), pdt, pset, wp.get_event_elapsed_time(e[0], e[1]), {}))

        for k in range(n):
            settling = t < self.setup.settle_time
            if pending is not None and not self._graph_is_for(p, dt, settling):
                finish(pending)  # the settling phase ends inside the batch: drain before capturing
                pending = None
            graph = self._graph_for(p, dt, settling)
            e, buf = ev[k % 2], host[k % 2]
            wp.record_event(e[0])
            wp.capture_launch(graph)
            wp.record_event(e[1])
            wp.copy(buf, self.stats)
            wp.record_event(e[2])
            if pending is not None:
                finish(pending)
            pending = (buf, dt, settling, e)
            t += dt
        if pending is not None:
            finish(pending)
        return recs

    def _record(self, st, dt: float, settling: bool, total: float, by_phase: dict) -> StepRecord:
        self.step_index += 1
        self.time += dt
        vmax = float(st[4])
        self._last_max_speed = vmax
        n_active = int(st[0])
        rec = StepRecord(
            step=self.step_index, time=self.time, dt=dt, ms_total=total, ms_phase=by_phase,
            density_iterations=int(st[6]), divergence_iterations=int(st[7]),
            density_error=float(st[8]), divergence_error=float(st[9]),
            fluid=n_active, lost=self.initial_fluid - n_active, max_speed=vmax,
            front_x=float(st[5]) if self.setup.track_front else None,
            forces={s.name: tuple(float(c) for c in st[10 + 6 * s.index: 13 + 6 * s.index]) for s in self.solids if s.index >= 0},
            torques={s.name: self._torque(st, s) for s in self.solids if s.index >= 0},
            settling=settling, ejected=int(st[self._ejected_slot]), returned=int(st[self._returned_slot]),
        )
        self._check(rec, st[1], (int(st[2]), int(st[3])))
        if settling and self.setup.remove_trapped and self.time >= self.setup.settle_time - 1e-9:
            self._remove_trapped()
        return rec

    @staticmethod
    def _torque(st, s: SolidInfo) -> tuple[float, float, float]:
        # the kernels sum moments about the origin; about the solid's centre c: τ_c = τ_0 − c × F
        f = np.asarray(st[10 + 6 * s.index: 13 + 6 * s.index])
        t0 = np.asarray(st[13 + 6 * s.index: 16 + 6 * s.index])
        return tuple(float(v) for v in t0 - np.cross(np.asarray(s.center, dtype=np.float64), f))

    def _remove_trapped(self) -> None:
        """Take out the fluid particles inside a sphere's shell (closer to its centre than the shell's points).

        They got there through the one-layer shell while the lattice relaxed and rattle inside with only boundary
        neighbours, pushing on the sphere from within. Placed one cell outside the grid (where `integrate` puts an ejected
        particle), they leave the fluid at the next index pass, and the fluid the experiment starts from is counted without them."""
        spheres = [s for s in self.solids if s.kind == "sphere"]
        if not spheres:
            return
        n = int(self.n_active.numpy()[0])
        x = self.x.numpy()
        p = x[:n, :3].astype(np.float64)
        inside = np.zeros(n, dtype=bool)
        for s in spheres:
            inside |= np.linalg.norm(p - np.asarray(s.center), axis=1) < s.shell_radius
        inside &= self._inside(x[:n, :3])  # a slot already outside the domain is not counted twice
        k = int(inside.sum())
        if k:
            x[:n][inside, :3] = np.asarray(self.grid.origin) - self.grid.cell
            self.x.assign(x)
            self.trapped += k
            self.initial_fluid -= k

    def _check(self, rec: StepRecord, nonfinite, overflow):
        num = self.spec.numerics
        if overflow[0] > 0:
            raise SimulationFailed(f"{overflow[0]} fluid neighbours exceed max_fluid_neighbors={num.max_fluid_neighbors}", rec.step)
        if overflow[1] > 0 and num.boundary_storage == "shared":
            raise SimulationFailed(
                f"{overflow[1]} fluid and boundary neighbours together exceed max_fluid_neighbors={num.max_fluid_neighbors} "
                "(boundary_storage=shared)", rec.step)
        if overflow[1] > 0:
            raise SimulationFailed(
                f"{overflow[1]} boundary neighbours exceed max_boundary_neighbors={num.max_boundary_neighbors}", rec.step)
        if nonfinite or not math.isfinite(rec.max_speed) or not all(
            math.isfinite(c) for f in rec.forces.values() for c in f
        ):
            raise SimulationFailed("non-finite position, velocity or force", rec.step)
        if rec.max_speed > num.max_speed:
            raise SimulationFailed(f"exploded: a particle reached {rec.max_speed:.3g} m/s (limit {num.max_speed:g})", rec.step)
        if rec.ejected > num.max_ejected:
            raise SimulationFailed(f"exploded: {rec.ejected} particles thrown faster than {num.max_speed:g} m/s "
                                   f"(max_ejected={num.max_ejected})", rec.step)
        if rec.fluid == 0:
            raise SimulationFailed("every fluid particle left the domain", rec.step)

    # ---------------------------------------------------------------- reading the state
    def _inside(self, x: np.ndarray) -> np.ndarray:
        """Which positions the next index pass keeps (the device's arithmetic, in the precision)."""
        g, T = self.grid, (np.float32 if self.dtype == wp.float32 else np.float64)
        q = np.floor((x.astype(T) - np.asarray(g.origin, dtype=T)) * T(1.0 / g.cell))
        return np.all((q >= 0) & (q < np.asarray(g.dims)), axis=1) & np.all(np.isfinite(x), axis=1)

    def _slots(self):
        """(x, v, mask of the slots in use that lie inside the domain) on the host."""
        n = int(self.n_active.numpy()[0])
        x, v = self.x.numpy()[:n, :3], self.v.numpy()[:n, :3]
        return x, v, self._inside(x)

    def snapshot(self) -> dict[str, np.ndarray]:
        """Host copy of the fluid's state, ordered by particle id (particles outside the domain omitted)."""
        x, v, keep = self._slots()
        pid = self.pid.numpy()[: len(keep)][keep]
        order = np.argsort(pid)
        return {
            "id": pid[order],
            "x": x[keep][order].astype(np.float32),
            "v": v[keep][order].astype(np.float32),
            "rho": self.rho.numpy()[: len(keep)][keep][order].astype(np.float32),
        }

    def checkpoint(self) -> dict:
        """Everything needed to continue the run exactly: pass it back as `checkpoint=`."""
        x, v, keep = self._slots()
        n = len(keep)
        return {
            "x": x[keep].astype(np.float64), "v": v[keep].astype(np.float64),
            "ks": self.ks.numpy()[:n][keep], "kvs": self.kvs.numpy()[:n][keep], "pid": self.pid.numpy()[:n][keep],
            "step": self.step_index, "time": self.time, "params": self.params.model_dump(),
            "initial_fluid": self.initial_fluid, "trapped": self.trapped, "ejected": int(self.flags.numpy()[2]),
            "returned": int(self.flags.numpy()[3]),
        }

    def solids_info(self) -> list[dict]:
        return [s.as_dict() for s in self.solids]

    def summary(self, records: list[StepRecord]) -> dict:
        s = summarize(records, [x.as_dict() for x in self.solids if x.index >= 0])
        last = records[-1] if records else None
        s.update({
            "scene": self.spec.scene.model_dump(),
            "device": self.device,
            "precision": self.spec.numerics.precision,
            "dt": self._params.dt,
            "params": self._params.model_dump(),
            "particles": {"fluid": last.fluid if last else self.capacity, "boundary": self.n_boundary,
                          "lost": last.lost if last else 0, "ejected": last.ejected if last else 0, "trapped": self.trapped,
                          "returned": last.returned if last else 0},
            "setup": self.setup.info.get("setup", {}),
        })
        return s
