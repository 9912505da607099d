"""`Data`: every scratch array of the step, in one place (what a checkpoint does not save; recomputed each step).

Per-particle arrays have the State's capacity; the grid's have n_keys + 1; the rest are a few partial sums.
`bytes_per_particle` is measured from these allocations, not counted by hand.
"""

from __future__ import annotations

import warp as wp

from .mls_pressure import MLSArrays
from .neighbors import make_nb_struct
from .phases.basis import FORCE_SLOTS, PARTIALS
from .phases.report import FRONT_START
from .stats import make_stats_struct
from .storage import storage_for

SOLVES = ("density", "divergence", "viscosity")


class Data:
    """The step's scratch for `capacity` slots of a fluid in `dtype` (see each attribute's comment: unit, shape)."""

    def __init__(self, capacity: int, xvec, vvec, dtype, n_keys: int, n_probed: int, backend, device: str):
        n, dev = self.capacity, self.device = capacity, device
        self.dtype = dtype
        self.rho = wp.zeros(n, dtype=dtype, device=dev)  # density ρ [kg/m³]
        self.a = wp.zeros(n, dtype=dtype, device=dev)  # α/ρ = 1/(|Σ m∇W|² + Σ |m∇W|²) [m⁸/kg²]
        self.src = wp.zeros(n, dtype=dtype, device=dev)  # solver source: max(ρ* − ρ0, 0) [kg/m³] or max(Dρ/Dt, 0) [kg/(m³ s)]
        self.kr = wp.zeros(n, dtype=dtype, device=dev)  # this iteration's κ/ρ = p/ρ² increment [m⁵/(kg s²)]
        self.kappa = wp.zeros(n, dtype=dtype, device=dev)  # Σ κ/ρ over the density solve [m⁵/(kg s²)]
        self.keys = wp.zeros(n, dtype=wp.int32, device=dev)  # cell key of the slot this step (n_keys: outside the grid)
        self.rank = wp.zeros(n, dtype=wp.int32, device=dev)  # rank within its cell (counting sort); the sort's buffer of `keys`
        self.perm = wp.zeros(n, dtype=wp.int32, device=dev)  # cell ranges index this permutation of the slots
        # the sort's gather buffers, one per travelling State array
        self.x2 = wp.empty(n, dtype=xvec, device=dev)
        self.v2 = wp.empty(n, dtype=vvec, device=dev)  # also the non-pressure pass's output (the sort is done by then)
        self.ks2 = wp.empty(n, dtype=dtype, device=dev)
        self.kvs2 = wp.empty(n, dtype=dtype, device=dev)
        self.pid2 = wp.empty(n, dtype=wp.int32, device=dev)
        # Σ κ/ρ of this step's divergence solve [m⁵/(kg s²)], kept for the pressure read-out: the gather buffer of
        # `kvs`, which the sort uses only before the divergence solve of the same step (one array fewer per particle)
        self.kappa_divergence = self.kvs2
        self.cell_count = wp.zeros(n_keys + 1, dtype=wp.int32, device=dev)  # (n_keys + 1,) particles per key
        self.cell_start = wp.zeros(n_keys + 1, dtype=wp.int32, device=dev)  # (n_keys + 1,) exclusive scan
        self.sort_cond = wp.zeros(1, dtype=wp.int32, device=dev)  # 1: the data are sorted this step
        # the neighbour storage's lists (`storage.NeighborStorage.allocate`): nbr, nbr_count, bnbr, bnbr_count
        for name, a in storage_for(backend).allocate(n, dev).items():
            setattr(self, name, a)
        # the solvers' partial sums and maxima, per-solve counters, the measured forces and the step's stats
        self.speed_front = wp.zeros(2 * PARTIALS, dtype=wp.float32, device=dev)  # [slot]: |v|, [PARTIALS + slot]: x
        self.speed_front[PARTIALS:].fill_(FRONT_START)  # the front starts below any coordinate (a scene may lie at negative x)
        self.err_sum = wp.zeros(PARTIALS, dtype=wp.float64, device=dev)
        # "viscosity": the implicit viscosity's CG (solver/viscosity_implicit.py), zero where the scene has none
        self.iterations = {k: wp.zeros(1, dtype=wp.int32, device=dev) for k in SOLVES}
        self.go_on = {k: wp.zeros(1, dtype=wp.int32, device=dev) for k in SOLVES}
        self.error = {k: wp.zeros(1, dtype=wp.float64, device=dev) for k in SOLVES}
        self.overflow = wp.zeros(2, dtype=wp.int32, device=dev)  # largest list count beyond its slots: [0] fluid, [1] boundary
        # per probed solid s: FORCE_SLOTS partial sums of its force [N], then as many of its torque about the origin [N·m]
        self.force = wp.zeros(2 * max(1, n_probed) * FORCE_SLOTS, dtype=wp.vec3d, device=dev)
        self.contained = wp.zeros(2, dtype=wp.int32, device=dev)  # put-backs this step (containment.PAST_WALLS, INSIDE_SOLIDS)
        self.penetration = wp.zeros(PARTIALS, dtype=wp.float32, device=dev)  # their partial maximum depths [m]
        self.stats = wp.zeros(1, dtype=make_stats_struct(n_probed), device=dev)
        self.pressure = None  # p [Pa], allocated on the first read-out (the step does not need it)
        self.stepped = False  # whether a step has run on these arrays: the pressure read-out needs one
        self.nb = None  # the neighbourhood struct (`for_model` fills it)
        self.mls = None  # the MLS boundary pressure's scratch (`for_model`, with boundary_pressure = mls)

    @classmethod
    def for_model(cls, model, backend, state) -> Data:
        """The scratch of `state`'s fluid in `model`'s scene, with the neighbourhood struct every neighbour loop reads."""
        d = cls(state.capacity, state.xvec, state.vvec, model.dtype, model.grid.n_keys, model.n_probed, backend, model.device)
        g = model.grid
        nb = d.nb = make_nb_struct(model.dtype)()
        nb.capacity = state.capacity
        lists = storage_for(backend)
        nb.nbr, nb.bnbr = lists.kernel_view(d.nbr, state.capacity), lists.kernel_view(d.bnbr, state.capacity)
        nb.nbr_count, nb.bnbr_count = d.nbr_count, d.bnbr_count
        nb.cell_start, nb.cell_count, nb.perm, nb.keys = d.cell_start, d.cell_count, d.perm, d.keys
        nb.b_start, nb.b_count, nb.b_near, nb.key_table, nb.ktab = model.b_start, model.b_count, model.b_near, model.key_table, model.ktab
        nb.origin = model.vec3(*g.origin)
        nb.inv_cell = model.dtype(1.0 / g.cell)
        nb.dims = wp.vec3i(*g.dims)
        nb.cp = wp.vec4i(*g.cp)
        nb.n_keys = g.n_keys
        nb.h2 = model.dtype(model.h * model.h)
        # the MLS boundary pressure's scratch per boundary particle (solver/mls_pressure.py), with boundary_pressure = mls
        d.mls = MLSArrays.allocate(model.n_boundary, model.dtype, model.device) if model.boundary_pressure.mls and model.has_boundary else None
        if model.n_moving:  # the moving solids' placement (solver/moving_boundary.py), per boundary particle in body order
            nbd, dev = model.n_boundary, model.device
            d.bwx = wp.zeros(nbd, dtype=wp.vec3d, device=dev)  # world position [m]
            d.bwv = wp.zeros(nbd, dtype=wp.vec3d, device=dev)  # velocity [m/s]
            d.bkeys = wp.zeros(nbd, dtype=wp.int32, device=dev)  # cell key
            d.brank = wp.zeros(nbd, dtype=wp.int32, device=dev)  # rank within its cell
        return d

    def pressure_buffer(self):
        if self.pressure is None:
            self.pressure = wp.zeros(self.capacity, dtype=self.dtype, device=self.device)
        return self.pressure

    def arrays(self) -> list:
        """Every array allocated here, once each (views and aliases of another own no memory: left out)."""
        out, seen = [], set()
        for v in vars(self).values():
            for a in (v.values() if isinstance(v, dict) else (v,)):
                if isinstance(a, wp.array) and a.deleter is not None and a.ptr not in seen:
                    seen.add(a.ptr)
                    out.append(a)
        return out
