"""`Simulation`: a scene on a Warp device, composed of a `Model` (built once), a `State` (what a checkpoint saves),
a `Data` (the step's scratch) and a `DFSPHSolver` (the step); this facade owns the run: live parameters, the CUDA graph, records, failure checks,
checkpoints, and the read-outs outside code uses (snapshot, frames, energy, pressure).
"""

from __future__ import annotations

import math
import os
import time as _time
from collections.abc import Callable

import numpy as np
import warp as wp

from . import emitters, scenes
from .animation_fields import AnimationFields
from .bodies import Bodies
from .config import JobSpec, SolverParams
from .data import Data
from .dfsph import DFSPHSolver
from .errors import ConfigError, DeviceMemoryError, SimulationFailed
from .metrics import PHASES, StepRecord, summarize
from .model import Model, SolidInfo
from .neighbors import Grid
from .scene_setup import fills_on_device
from .state import State
from .stats import Counters, HostStats
from .storage import storage_for
from .support import Support

__all__ = ["Simulation", "SolidInfo", "estimate_memory", "list_index_limit", "resolve_device", "bytes_per_particle", "particle_cap"]

# fluid: None, the most this device's free memory holds (`particle_cap`); a number caps it (--max-particles)
DEFAULT_MAX_PARTICLES = None
# the share of the free memory the fluid's per-particle arrays may fill (`particle_cap`): the rest is for what is not
# allocated per fluid particle (the grid's ranges, 16 B a cell; the boundary; the scan's temporary; loaded modules and
# captured graphs) and the allocator's rounding. The memory check (`memory_exceeded`) takes the same share for the whole
# estimate, so a scene at the cap is refused by that check, with its reason, only when its grid and boundary do not fit.
FREE_MEMORY_FRACTION = 0.9
# the walls' and solids' particles: a wide, shallow tank holds far more of them than of fluid (docs/server.md, "Bounds")
DEFAULT_MAX_BOUNDARY_PARTICLES = 50_000_000
# host memory of a job at its peak (set-up and first step), over the process before it: per fluid and boundary particle
# and per grid cell, measured as the peak RSS (VmHWM) on the CPU, where the device arrays are host memory too (docs/estimates.md)
HOST_BYTES_PER_FLUID, HOST_BYTES_PER_BOUNDARY, HOST_BYTES_PER_CELL = 475, 128, 16
# a fluid the device fills (one box block in a box tank, solver/lattice.py) on a CUDA device: the set-up's host memory
# beyond the arrays is 8.5–13 B per fluid particle at 1–2 M on the CPU, most of it the boundary's (docs/estimates.md)
HOST_BYTES_PER_FLUID_ON_DEVICE = 16


def resolve_device(device: str | None) -> str:
    if device in (None, "", "auto"):
        return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"
    if device.startswith("cuda") and wp.get_cuda_device_count() == 0:
        raise ConfigError(f"device {device!r} requested but no CUDA device is available")
    if device != "cpu" and not device.startswith("cuda"):
        raise ConfigError(f"unknown device {device!r}: use cpu, cuda or cuda:N")
    return "cuda:0" if device == "cuda" else device


_MEASURED: dict = {}


def bytes_per_particle(spec: JobSpec) -> tuple[int, int]:
    """(bytes per fluid particle, bytes per boundary particle) of device memory.

    The fluid's figure is measured: a `State` and a `Data` allocated (on the host) for two small capacities, the
    difference of their bytes over the difference of the capacities, so it follows every array they hold.
    """
    b = spec.backend
    key = b.model_dump_json()
    if key not in _MEASURED:
        dtype = wp.float32 if b.precision == "fp32" else wp.float64
        sizes = []
        for n in (64, 128):
            x = np.zeros((n, 3))
            state = State(dtype, b.layout, 1.0, "cpu", x, x, np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int32), 0, 0, 0)
            data = Data(n, state.xvec, state.vvec, dtype, 1, 1, b, "cpu")
            sizes.append(sum(a.capacity for a in state.arrays() + data.arrays()))
        _MEASURED[key] = (sizes[1] - sizes[0]) // 64
    s = 4 if b.precision == "fp32" else 8
    boundary = 3 * s + s + 4  # x_b, Ψ_b, its solid (Model)
    # the implicit viscosity's arrays (solver/viscosity_implicit.py): eight vectors and a 3×3 block per particle
    viscosity = (8 * 3 + 9) * s if spec.physics.implicit_viscosity.enabled else 0
    # several phases (solver/fluid_phases.py): the phase, its sort buffer and 1/s of every slot
    phases = (4 + 4 + s) if spec.physics.phases else 0
    return _MEASURED[key] + viscosity + phases, boundary


def estimate_memory(spec: JobSpec, device: str = "cpu") -> dict:
    """Particles, device bytes (`bytes`) and host bytes at the peak (`host_bytes`) of `spec` on `device`."""
    fluid, boundary = scenes.estimate_counts(spec.scene)
    try:
        fluid += emitters.slots(spec)  # reserved for the emitters, allocated up front
    except ValueError as e:
        raise ConfigError(str(e)) from None
    bf, bb = bytes_per_particle(spec)
    b = spec.backend
    try:
        grid = Grid.around(*scenes.domain(spec.scene), spec.physics.support_ratio * spec.scene.spacing, b.curve, table=b.curve_table,
                           per_h=b.cells_per_support)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    # fluid and boundary cell ranges by key (4 arrays), and the key table
    cells = grid.dims[0] * grid.dims[1] * grid.dims[2]
    table = 4 * cells if b.curve_table else 0
    total = fluid * bf + boundary * bb + 16 * grid.n_keys + table + (1 << 20)
    per_fluid = HOST_BYTES_PER_FLUID
    if fills_on_device(scenes.description_of(spec.scene)):  # on the CPU the arrays are host memory too
        per_fluid = HOST_BYTES_PER_FLUID_ON_DEVICE + (0 if device.startswith("cuda") else bf)
    host = (fluid * per_fluid + boundary * HOST_BYTES_PER_BOUNDARY + HOST_BYTES_PER_CELL * grid.n_keys + table
            + (1 << 20))
    if not device.startswith("cuda"):  # the device arrays are host memory: counted in the host figure, not twice
        total = host
    return {"fluid": fluid, "boundary": boundary, "bytes": int(total), "host_bytes": int(host), "cells": grid.n_keys}


def particle_cap(spec: JobSpec, device: str) -> tuple[int, str]:
    """(the most fluid particles whose arrays fit FREE_MEMORY_FRACTION of the device's free memory now, what it is
    derived from, in words). On the CPU the device is the host, and a particle takes at least its set-up peak there
    (HOST_BYTES_PER_FLUID)."""
    per = bytes_per_particle(spec)[0]
    if not device.startswith("cuda"):
        per = max(per, HOST_BYTES_PER_FLUID)
    free = free_memory(device)
    return int(FREE_MEMORY_FRACTION * free) // per, f"{FREE_MEMORY_FRACTION:.0%} of {free / 2**30:.2f} GiB free on {device}, {per} B each"


def particle_cap_exceeded(est: dict, max_fluid: int, max_boundary: int, server: bool = False, derived: str | None = None) -> str | None:
    """Why a scene of `est` (estimate_memory) has too many particles, or None (`server`: the caps are a server's flags;
    `derived`: the fluid's cap is `particle_cap`, what the free memory holds, and this is its basis in words)."""
    for what, cap, flag in (("fluid", max_fluid, "--max-particles"), ("boundary", max_boundary, "--max-boundary-particles")):
        if est[what] > cap:
            where = " (its walls' and solids' surfaces, area over spacing²)" if what == "boundary" else ""
            if what == "fluid" and derived:
                whose = f"the {cap:,} the device's free memory holds ({derived}; {flag} sets a cap instead)"
            else:
                whose = f"this server's limit of {cap:,} ({flag})" if server else f"the limit of {cap:,}"
            return f"scene has {est[what]:,} {what} particles{where}, more than {whose}"
    return None


def memory_exceeded(est: dict, device: str, free_device: int | None, free_host: int | None) -> str | None:
    """Why a scene of `est` does not fit FREE_MEMORY_FRACTION of this device's or this host's free memory, or None."""
    what, share = f"{est['fluid']:,} fluid and {est['boundary']:,} boundary particles", FREE_MEMORY_FRACTION
    if free_device is not None and est["bytes"] > share * free_device:
        return (f"scene needs about {est['bytes'] / 2**30:.2f} GiB on {device} ({what}), more than the {share:.0%} of its "
                f"{free_device / 2**30:.2f} GiB free that a run may take ({share * free_device / 2**30:.2f} GiB)")
    if free_host is not None and est["host_bytes"] > share * free_host:
        return (f"scene needs about {est['host_bytes'] / 2**30:.2f} GiB of host memory to set up ({what}), more than the "
                f"{share:.0%} of the {free_host / 2**30:.2f} GiB free that a run may take ({share * free_host / 2**30:.2f} GiB)")
    return None


def list_index_limit(spec: JobSpec, fluid: int) -> str | None:
    """Why `fluid` particles cannot have these neighbour lists, or None (`storage.StoredLists.index_limit`)."""
    return storage_for(spec.backend).index_limit(fluid)


EMPTIED = "every fluid particle left the domain"  # why a run ended early, or failed (failure.when_empty)


def id_order(pid: np.ndarray) -> np.ndarray:
    """The permutation that puts distinct particle ids in increasing order (`np.argsort(pid)`): a scatter into a table
    indexed by id, one pass where a sort takes log n of them (the snapshot of a billion particles waits on it)."""
    if len(pid) == 0:
        return np.zeros(0, dtype=np.int64)
    slot = np.full(int(pid.max()) + 1, -1, dtype=np.int64)
    slot[pid] = np.arange(len(pid), dtype=np.int64)
    return slot[slot >= 0]


def free_memory(device: str) -> int:
    if device.startswith("cuda"):
        return int(wp.get_device(device).free_memory)
    return free_host_memory()


def free_host_memory() -> int:
    """Host memory free now: the physical pages free, or less where this process's cgroup has a limit nearer."""
    free = int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    try:
        with open("/sys/fs/cgroup/memory.max") as f:
            limit = f.read().strip()
        with open("/sys/fs/cgroup/memory.current") as f:
            used = int(f.read().strip())
        if limit != "max":
            free = min(free, int(limit) - used)
    except (OSError, ValueError):
        pass
    return free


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


class Simulation:
    """One scene on one device. `step()` advances one time step and returns its `StepRecord`.

    `ended` is set (reason, step, time) at the step after which nothing is left to simulate (every fluid particle has
    left an open domain, `failure.when_empty = "end"`): the run is over there, and its summary says so (`ended_early`).

    `model` (constants, grid, boundary), `state` (the fluid's arrays) and `solver` (the step) are its parts;
    outside code uses the methods below, not the parts' arrays.
    """

    def __init__(self, spec: JobSpec | dict, device: str | None = None, checkpoint: dict | None = None,
                 max_particles: int | None = DEFAULT_MAX_PARTICLES, max_boundary_particles: int = DEFAULT_MAX_BOUNDARY_PARTICLES):
        self.spec = JobSpec.model_validate(spec)
        self.device = resolve_device(device)
        est = estimate_memory(self.spec, self.device)
        if est["fluid"] <= 0:
            raise ConfigError("the scene holds no fluid particle" + (" and its emitters emit none before the run ends"
                                                                      if emitters.emitters_of(self.spec.scene) else ""))
        cap, derived = particle_cap(self.spec, self.device) if max_particles is None else (max_particles, None)
        too_many = particle_cap_exceeded(est, cap, max_boundary_particles, derived=derived)
        if too_many:
            raise ConfigError(too_many)
        too_long = list_index_limit(self.spec, est["fluid"])
        if too_long:
            raise ConfigError(too_long)
        cuda = self.device.startswith("cuda")
        too_big = memory_exceeded(est, self.device, free_memory(self.device), free_host_memory() if cuda else None)
        if too_big:
            raise DeviceMemoryError(too_big)
        self.setup = scenes.build(self.spec.scene, self.device, [p.name for p in self.spec.physics.phases], Support.of(self.spec.physics))
        self._params = self.spec.params.model_copy()
        self._pending: dict = {}
        self.step_index = 0
        self.time = 0.0
        self.initial_fluid = len(self.setup.fluid)
        self.model = Model(self.spec, self.setup, self.device)
        layout = self.spec.backend.layout
        reserve = emitters.slots(self.spec)  # slots after the fluid for emitted particles (none without emitters)
        if checkpoint is not None:
            self.initial_fluid = int(checkpoint["initial_fluid"])
            self.state = State.from_checkpoint(self.model, layout, checkpoint, self.initial_fluid + reserve if reserve else None)
            self.step_index = int(checkpoint["step"])
            self.time = float(checkpoint["time"])
            self._params = SolverParams.model_validate(checkpoint["params"])
            self.initial_fluid = int(checkpoint["initial_fluid"])
        else:
            self.state = State.initial(self.model, layout, self.setup.fluid, self.setup.velocity, reserve)
        if self.model.phased:  # each slot's phase: the blocks' (or the checkpoint's); emitted slots get their emitter's
            self.state.with_phases(checkpoint.get("phase") if checkpoint is not None else self.setup.phase, self.device)
        self.solver = DFSPHSolver(self.model, self.spec.backend, self.state.capacity)
        self.data = Data.for_model(self.model, self.spec.backend, self.state)
        for term in self.solver.extra_forces:  # their scratch, before any step is captured
            term.allocate(self.state.capacity)
        if self.solver.viscosity is not None:
            self.solver.viscosity.allocate(self.state.capacity)
            if checkpoint is not None and "viscosity_warm_start" in checkpoint:  # the implicit viscosity's warm start, by slot
                self.solver.viscosity.restore(checkpoint["viscosity_warm_start"])
        # the moving solids' paths and bodies (host); None when nothing moves, and then no step does anything for them
        self.bodies = Bodies(self.setup, self.model) if self.model.n_moving else None
        if self.bodies is not None and checkpoint is not None:
            self.bodies.restore(checkpoint.get("bodies", {}))
        # the emitters' schedule (host) and kernels; None without emitters, and then nothing of them runs
        self.emitters = emitters.Emitters.of(self.spec, self.model, self.state, self.initial_fluid, reserve,
                                             (checkpoint or {}).get("emitters"))
        # the animation fields' kernels; None without fields, and then nothing of them is built or launched
        self.fields = AnimationFields.of(self.spec, self.model, self.solver, (checkpoint or {}).get("animation_fields"))
        self._graph, self._graph_key = None, None
        self._host_stats: HostStats | None = None  # made at the first step, again only if the stats array changes
        self._timer = _PhaseTimer(self.device)
        self._last_max_speed = 0.0
        self.ended: dict | None = None  # {"reason", "step", "time"} once the run has nothing left to simulate (`_check`)

    # ---------------------------------------------------------------- what the scene is
    @property
    def capacity(self) -> int:
        """Particle slots (the fluid particles the run started with, or the checkpoint held)."""
        return self.state.capacity

    @property
    def rho0(self) -> float:
        return self.model.rho0

    @property
    def solids(self) -> list[SolidInfo]:
        return self.model.solids

    @property
    def n_boundary(self) -> int:
        return self.model.n_boundary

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

    # ---------------------------------------------------------------- stepping
    def _use_graph(self, p: SolverParams) -> bool:
        return self.device.startswith("cuda") and self.spec.backend.cuda_graph and not p.adaptive_dt

    def _next_step_settings(self):
        if self._pending:
            new = SolverParams.model_validate(self._params.model_dump() | self._pending)
            if new != self._params:  # a change to the same values keeps the object, and so the graph
                self._params = new
            self._pending = {}
        p = self._params
        dt = p.dt
        if p.adaptive_dt and self._last_max_speed > 0:
            dt = min(p.dt, max(p.dt_min, p.cfl * self.model.radius / self._last_max_speed))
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
                self.solver.step(self.state, self.data, p, dt, settling)
            self._graph, self._graph_key = cap.graph, (p, dt, settling)
        return self._graph

    def step(self) -> StepRecord:
        p, dt, settling = self._next_step_settings()
        if self.bodies is not None:  # where the moving solids stand for this step (read by the step's first launches)
            self.solver.moving.set_poses(*self.bodies.poses(self.time, dt, settling))
        if self._use_graph(p):
            graph = self._graph_for(p, dt, settling)
            self._timer.start()
            wp.capture_launch(graph)
            self._timer.mark_total()
        else:
            self.solver.step(self.state, self.data, p, dt, settling, self._timer)
        st = self._host_stats_for(2).read(self.data.stats)  # the step's one host round trip: a few scalars, events after it
        if self._use_graph(p):
            by_phase, total = {}, self._timer.read_total()  # a graph is timed whole
        else:
            by_phase = self._timer.read()
            total = float(sum(by_phase.values()))
        rec = self._record(st, dt, settling, total, by_phase)
        if self.emitters is not None:  # at the step's end, as SPlisHSPlasH emits: counted from the next step's record on
            self.emitters.after_step(self.state, rec.time - dt, dt)
        if self.fields is not None:  # then the fields, as SPlisHSPlasH animates after emitting
            self.fields.after_step(self.state, rec.time - dt, dt)
        return rec

    def advance(self, n: int) -> list[StepRecord]:
        """`n` steps; with the CUDA graph, each step's stats are read while the next step runs.

        `step()` waits for every step's few scalars before launching the next, which leaves the GPU
        idle for the host's turn (~0.1 ms a step on the 288 k dam break, H100: this gains ~1 %). Here the
        stats of step k are copied to pinned host memory behind step k and read after step k + 1 is
        launched. Records and failures are the same as `step()`'s, in order, except that a failure
        of step k is raised with step k + 1 already run (its record is dropped); the failure carries
        the batch's records before step k (`SimulationFailed.records`). A run that ends inside the batch
        (`ended`) returns the records through its last step (with the graph, one more step of nothing has run).
        Live parameter changes take effect at the next batch. Without the graph it is `n` calls of `step()`.
        """
        recs: list[StepRecord] = []
        try:
            self._advance(n, recs, stop_at_end=self.ended is None)
        except SimulationFailed as e:
            e.records = recs
            raise
        return recs

    def _advance(self, n: int, recs: list, stop_at_end: bool) -> None:
        p, dt, settling = self._next_step_settings()
        if not self._use_graph(p) or p.adaptive_dt or n < 2 or self.bodies is not None or self.emitters is not None:
            # moving solids: each step's poses follow the step before (a body's from its force), so no step runs ahead;
            # emitters: each step's end reads the slots in use when a layer is due
            for _ in range(n):
                recs.append(self.step())
                if stop_at_end and self.ended is not None:
                    return
            return
        dev, stats = self.device, self.data.stats
        host = self._host_stats_for(2)
        ev = self._pipe_events = getattr(self, "_pipe_events", None) or [
            [wp.Event(dev, enable_timing=True) for _ in range(3)] for _ in range(2)]
        pending, t = None, self.time

        def finish(launched):
            buf, pdt, pset, e = launched
            wp.synchronize_event(e[2])
            recs.append(self._record(host.views[buf][0].copy(), pdt, pset, wp.get_event_elapsed_time(e[0], e[1]), {}))

        for k in range(n):
            settling = t < self.setup.settle_time
            if pending is not None and not self._graph_is_for(p, dt, settling):
                finish(pending)  # the settling phase ends inside the batch: drain before capturing
                pending = None
                if stop_at_end and self.ended is not None:
                    return
            graph = self._graph_for(p, dt, settling)
            e, buf = ev[k % 2], k % 2
            wp.record_event(e[0])
            wp.capture_launch(graph)
            wp.record_event(e[1])
            if self.fields is not None:  # after the graph, as in step(): they read only the step's start time
                self.fields.after_step(self.state, t, dt)
            wp.copy(host.buffers[buf], stats)
            wp.record_event(e[2])
            if pending is not None:
                finish(pending)
                if stop_at_end and self.ended is not None:  # the step launched behind it has nothing to move: no record
                    return
            pending = (buf, dt, settling, e)
            t += dt
        if pending is not None:
            finish(pending)

    def _host_stats_for(self, count: int) -> HostStats:
        host = self._host_stats
        if host is None or not host.fits(self.data.stats, count):
            host = self._host_stats = HostStats(self.data.stats, count)
        return host

    def _record(self, st, dt: float, settling: bool, total: float, by_phase: dict) -> StepRecord:
        self.step_index += 1
        self.time += dt
        vmax = float(st["max_speed"])
        self._last_max_speed = vmax
        n_active = int(st["inside"])
        emitted = self.emitters.total if self.emitters is not None else 0  # before this step's end: in its count
        forces = st["forces"]
        centers = self.bodies.centers() if self.bodies is not None else {}
        rec = StepRecord(
            step=self.step_index, time=self.time, dt=dt, ms_total=total, ms_phase=by_phase,
            density_iterations=int(st["density_iterations"]), divergence_iterations=int(st["divergence_iterations"]),
            density_error=float(st["density_error"]), divergence_error=float(st["divergence_error"]),
            fluid=n_active, lost=self.initial_fluid + emitted - n_active, emitted=emitted, max_speed=vmax,
            front_x=float(st["front_x"]) if self.setup.track_front and n_active > 0 else None,
            forces={s.name: tuple(float(c) for c in forces[s.index]) for s in self.model.solids if s.index >= 0},
            torques={s.name: self._torque(st, s, centers.get(s.name)) for s in self.model.solids if s.index >= 0},
            settling=settling, ejected=int(st["ejected"]), returned=int(st["returned"]),
            past_walls=int(st["past_walls"]), inside_solids=int(st["inside_solids"]), penetration=float(st["penetration"]),
            bodies=self.bodies.record() if self.bodies is not None else {},
            **self._viscosity_record(st),
        )
        self._check(rec, int(st["nonfinite"]), int(st["fluid_overflow"]), int(st["boundary_overflow"]))
        if self.bodies is not None:  # the bodies move under this step's force: where the next step finds them
            torques0 = {s.name: tuple(float(c) for c in st["torques"][s.index]) for s in self.model.solids if s.index >= 0}
            self.bodies.advance(rec.forces, torques0, dt, settling)
        return rec

    def _viscosity_record(self, st) -> dict:
        if self.solver.viscosity is None:
            return {}
        return {"viscosity_iterations": int(st["viscosity_iterations"]), "viscosity_error": float(st["viscosity_error"])}

    @staticmethod
    def _torque(st, s: SolidInfo, center=None) -> tuple[float, float, float]:
        # the kernels sum moments about the origin; about the solid's centre c: τ_c = τ_0 − c × F (a moving solid's:
        # its reference point where the step found it)
        f, t0 = np.asarray(st["forces"][s.index], dtype=np.float64), np.asarray(st["torques"][s.index], dtype=np.float64)
        c = np.asarray(s.center if center is None else center, dtype=np.float64)
        return tuple(float(v) for v in t0 - np.cross(c, f))

    def _check(self, rec: StepRecord, nonfinite: int, fluid_overflow: int, boundary_overflow: int):
        f = self.spec.failure
        overflow = self.solver.storage.overflow_message(fluid_overflow, boundary_overflow)
        if overflow:
            raise SimulationFailed(overflow, rec.step)
        if nonfinite or not math.isfinite(rec.max_speed) or not all(
            math.isfinite(c) for fr in rec.forces.values() for c in fr
        ):
            raise SimulationFailed("non-finite position, velocity or force", rec.step)
        if rec.max_speed > f.max_speed:
            raise SimulationFailed(f"exploded: a particle reached {rec.max_speed:.3g} m/s (limit {f.max_speed:g})", rec.step)
        if rec.ejected > f.max_ejected:
            raise SimulationFailed(f"exploded: {rec.ejected} particles thrown faster than {f.max_speed:g} m/s "
                                   f"(max_ejected={f.max_ejected})", rec.step)
        if rec.fluid == 0 and not (self.emitters is not None and self.emitters.still_to_come(self.time)):
            if f.when_empty == "fail":
                raise SimulationFailed(EMPTIED, rec.step)
            if self.ended is None:  # nothing left to simulate: the run is over; callers stop at `ended`
                self.ended = {"reason": EMPTIED, "step": rec.step, "time": rec.time}

    # ---------------------------------------------------------------- reading the state
    def _slots(self):
        """(x, v, mask of the slots in use that lie inside the domain) on the host."""
        x, v, _ = self.state.slots()
        return x, v, self.model.inside(x)

    def snapshot(self) -> dict[str, np.ndarray]:
        """Host copy of the fluid's state, ordered by particle id (particles outside the domain omitted):
        id, x [m], v [m/s], rho [kg/m³], p [Pa] (`pressure`)."""
        x, v, keep = self._slots()
        s, n = self.state, len(keep)
        slots = np.flatnonzero(keep)
        pids = s.pid.numpy()[:n]  # one copy off the device
        at = slots[id_order(pids[slots])]  # the slots in id order: each array gathered once (not masked, then ordered)

        def gather(a):
            return a[at].astype(np.float32, copy=False)

        return {"id": pids[at], "x": gather(x), "v": gather(v), "rho": gather(self.data.rho.numpy()[:n]),
                "p": gather(self.pressure_field().numpy()[:n])}

    def frames(self, max_points: int):
        """A `frames.FrameSource` of at most `max_points` particles (chosen once, gathered by id on the device)."""
        from .frames import FrameSource

        return FrameSource(self, max_points)

    def pressure(self) -> dict[str, np.ndarray]:
        """Per-particle pressure p [Pa] after the last step, ordered by particle id like `snapshot` ("id", "p")."""
        p = self.pressure_field().numpy()
        _, _, keep = self._slots()
        n = len(keep)
        pid = self.state.pid.numpy()[:n][keep]
        order = id_order(pid)
        return {"id": pid[order], "p": p[:n][keep][order].astype(np.float64)}

    def energy(self) -> dict[str, float]:
        """Mechanical energy of the fluid per unit mass [J/kg], mean over the particles in the domain:
        kinetic ½|v|², potential −g·x, and their sum (host copy of x and v; for probes, not every step)."""
        x, v, keep = self._slots()
        x, v = x[keep].astype(np.float64), v[keep].astype(np.float64)
        kinetic = float(np.mean(0.5 * (v**2).sum(1))) if len(x) else 0.0
        potential = float(np.mean(-(x @ np.asarray(self.model.gravity)))) if len(x) else 0.0
        return {"kinetic": kinetic, "potential": potential, "total": kinetic + potential, "fluid": int(len(x))}

    def checkpoint(self) -> dict:
        """Everything needed to continue the run exactly: pass it back as `checkpoint=`."""
        return self.checkpoint_copy()()

    def checkpoint_copy(self) -> Callable[[], dict]:
        """The state copied off the device now; the function returned builds `checkpoint()`'s dict from that copy, on
        any thread, while later steps run (the server writes its checkpoint files so, server/run_loop.py)."""
        s = self.state
        n = int(s.n_active.numpy()[0])
        # on the CPU `numpy()` is a view of the state's own array, which the next step moves: copied here
        own = (lambda a: a[:n].copy()) if s.x.device.is_cpu else (lambda a: a[:n])
        x, v = own(s.x.numpy())[:, :3], own(s.v.numpy())[:, :3]
        slots = {"ks": own(s.ks.numpy()), "kvs": own(s.kvs.numpy()), "pid": own(s.pid.numpy())}
        if s.phase is not None:
            slots["phase"] = own(s.phase.numpy())
        if self.solver.viscosity is not None:
            slots["viscosity_warm_start"] = own(self.solver.viscosity.warm_start())
        counters = s.counters()
        scalars = {
            "step": self.step_index, "time": self.time, "params": self.params.model_dump(),
            "initial_fluid": self.initial_fluid, "ejected": int(counters[Counters.EJECTED]),
            "returned": int(counters[Counters.RETURNED]),
            "bodies": self.bodies.state() if self.bodies is not None else {},
            "emitters": self.emitters.state() if self.emitters is not None else {},
            "animation_fields": self.fields.state() if self.fields is not None else {},
        }
        inside = self.model.inside

        def build() -> dict:
            keep = inside(x)
            arrays = {k: a[keep] for k, a in slots.items()}
            ckpt = {"x": x[keep].astype(np.float64), "v": v[keep].astype(np.float64),
                    "ks": arrays.pop("ks"), "kvs": arrays.pop("kvs"), "pid": arrays.pop("pid")}
            return ckpt | scalars | arrays  # the keys in checkpoint()'s order: arrays, scalars, the optional arrays

        return build

    def pressure_field(self):
        """p [Pa] of every slot after the last step, on the device (`DFSPHSolver.pressure_field`)."""
        return self.solver.pressure_field(self.state, self.data)

    def device_bytes(self) -> int:
        """Bytes of every Warp array the simulation holds on its device, as allocated."""
        total = sum(a.capacity for a in self.state.arrays() + self.data.arrays())
        for part in (self.model, self.solver.containment):
            for v in vars(part).values():
                if isinstance(v, wp.array) and not v.pinned:
                    total += v.capacity
        if self.solver.viscosity is not None:
            total += sum(a.capacity for a in self.solver.viscosity.arrays())
        if self.solver.phases is not None:
            total += sum(a.capacity for a in self.solver.phases.arrays())
        return total

    def phase_counts(self) -> dict[str, int] | None:
        """Fluid particles of each phase in the domain, by name ("fluid": phase 0); None for a scene of one fluid."""
        if self.state.phase is None:
            return None
        from .fluid_phases import counts

        _, _, keep = self._slots()
        return counts(self.state.phase.numpy()[: len(keep)][keep], self.model.phase_names)

    def memory(self) -> dict:
        """The device memory the simulation's arrays take, in all and per fluid slot (emitters' reserved slots included)."""
        total = self.device_bytes()
        return {"device_bytes": total, "bytes_per_fluid_slot": total / max(self.capacity, 1)}

    def solids_info(self) -> list[dict]:
        return [s.as_dict() for s in self.model.solids]

    def solid_meshes(self) -> list[dict]:
        """The triangles of every solid that is not a sphere (boxes, cylinders, meshes), for drawing: name, vertices, faces."""
        out = []
        for solid in self.setup.solids[1:]:  # [0] is the container
            if solid.kind != "sphere" and getattr(solid, "shape", None) is not None:
                m = solid.shape.to_mesh()
                out.append({"name": solid.name, "vertices": np.asarray(m.vertices, np.float32), "faces": np.asarray(m.faces, np.uint32)})
        return out

    def summary(self, records: list[StepRecord]) -> dict:
        s = summarize(records, [x.as_dict() for x in self.model.solids if x.index >= 0])
        last = records[-1] if records else None
        s.update({
            "scene": self.spec.scene.model_dump(),
            "device": self.device,
            "precision": self.spec.backend.precision,
            "dt": self._params.dt,
            "params": self._params.model_dump(),
            "physics": self.spec.physics.model_dump(),
            "backend": self.spec.backend.model_dump(),
            "failure": self.spec.failure.model_dump(),
            "particles": {"fluid": last.fluid if last else self.capacity, "boundary": self.model.n_boundary,
                          "lost": last.lost if last else 0, "ejected": last.ejected if last else 0,
                          "returned": last.returned if last else 0,
                          "emitted": self.emitters.total if self.emitters is not None else 0},
            "setup": self.setup.info.get("setup", {}),
            "memory": self.memory(),
        })
        if self.bodies is not None:
            s["bodies"] = self.bodies.summary(records)
        if self.emitters is not None:
            s["emitters"] = self.emitters.summary()
        if self.fields is not None:
            s["animation_fields"] = self.fields.summary()
        if self.ended is not None:
            s["ended_early"] = dict(self.ended)
        phases = self.phase_counts()
        if phases is not None:
            s["particles"]["phases"] = phases
        return s
