"""`State`: the per-particle arrays of the fluid, in slot order; the sort reorders the ones that travel.

Shapes are (capacity,) unless noted; slots [0, n_active[0]) are in use. `xvec`/`vvec` are vec3 or vec4
(`Backend.layout`: vec4 puts the mass in x.w and the density in v.w; vec4_kappa puts κ/ρ in x.w).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .stats import Counters

# the arrays the sort gathers along the permutation (the rest are recomputed every step)
TRAVELLING = ("x", "v", "ks", "kvs", "pid", "keys")


def with_w(xyz: np.ndarray, w: float, dtype) -> np.ndarray:
    """(n, 4) rows (x, y, z, w) already in the arrays' precision, so that the upload converts nothing."""
    out = np.empty((len(xyz), 4), dtype=wp.dtype_to_numpy(dtype))
    out[:, :3] = xyz
    out[:, 3] = w
    return out


class State:
    """Arrays of one fluid (see each attribute's comment: unit, shape)."""

    def __init__(self, model, layout: str, x0: np.ndarray, v0: np.ndarray, ks0: np.ndarray, kvs0: np.ndarray,
                 pid0: np.ndarray, step: int, ejected: int, returned: int):
        dev, dt = model.device, model.dtype
        n = self.capacity = len(x0)
        if layout != "vec3":  # x.w: the mass (vec4) or κ/ρ (vec4_kappa); v.w: the density, written by density_alpha
            self.xvec = self.vvec = wp.types.vector(4, dt)
            x0 = with_w(x0, model.mass if layout == "vec4" else 0.0, dt)
            v0 = with_w(v0, 0.0, dt)
        else:
            self.xvec = self.vvec = model.vec3
        self.x = wp.array(x0, dtype=self.xvec, device=dev)  # position [m] (.w: see the module docstring)
        self.v = wp.array(v0, dtype=self.vvec, device=dev)  # velocity [m/s] (.w: density [kg/m³] with vec4)
        self.ks = wp.array(ks0, dtype=dt, device=dev)  # density solve's warm-start store, κ·ρ0·Δt² units [kg/m³ · m⁵/(kg s²)·s²]
        self.kvs = wp.array(kvs0, dtype=dt, device=dev)  # divergence solve's warm-start store, κ·ρ0·Δt units
        self.pid = wp.array(pid0, dtype=wp.int32, device=dev)  # particle id (its index in the initial lattice)
        self.rho = wp.zeros(n, dtype=dt, device=dev)  # density ρ [kg/m³]
        self.a = wp.zeros(n, dtype=dt, device=dev)  # α/ρ = 1/(|Σ m∇W|² + Σ |m∇W|²) [m⁸/kg²]
        self.src = wp.zeros(n, dtype=dt, device=dev)  # solver source: max(ρ* − ρ0, 0) [kg/m³] or max(Dρ/Dt, 0) [kg/(m³ s)]
        self.kr = wp.zeros(n, dtype=dt, device=dev)  # this iteration's κ/ρ = p/ρ² increment [m⁵/(kg s²)]
        self.kappa = wp.zeros(n, dtype=dt, device=dev)  # Σ κ/ρ over the density solve [m⁵/(kg s²)]
        self.keys = wp.zeros(n, dtype=wp.int32, device=dev)  # cell key of the slot this step (n_keys: outside the grid)
        self.rank = wp.zeros(n, dtype=wp.int32, device=dev)  # rank within its cell (counting sort)
        self.perm = wp.zeros(n, dtype=wp.int32, device=dev)  # cell ranges index this permutation of the slots
        self.cell_count = wp.zeros(model.grid.n_keys + 1, dtype=wp.int32, device=dev)  # (n_keys + 1,) particles per key
        self.cell_start = wp.zeros(model.grid.n_keys + 1, dtype=wp.int32, device=dev)  # (n_keys + 1,) exclusive scan
        # [0]: slots the kernels run over; [1]: particles inside the domain (they differ between sorts)
        self.n_active = wp.array([n, n], dtype=wp.int32, device=dev)
        self.sort_state = wp.array([step], dtype=wp.int32, device=dev)  # step counter of the sort schedule
        self.sort_cond = wp.zeros(1, dtype=wp.int32, device=dev)  # 1: the data are sorted this step
        counters = np.zeros(Counters.SIZE, dtype=np.int32)
        counters[Counters.EJECTED], counters[Counters.RETURNED] = ejected, returned
        self.flags = wp.array(counters, dtype=wp.int32, device=dev)  # `stats.Counters` slots
        # the sort's gather buffers, one per travelling array (`rank` serves the keys; `sorted["v"]` is also the
        # non-pressure pass's output, so no array is allocated twice)
        self.sorted = {name: wp.empty_like(getattr(self, name)) for name in TRAVELLING if name != "keys"}
        # Σ κ/ρ of this step's divergence solve [m⁵/(kg s²)], kept for the pressure read-out: it is the gather
        # buffer of `kvs`, which the sort uses only before the divergence solve of the same step
        self.kappa_divergence = self.sorted["kvs"]

    @classmethod
    def initial(cls, model, layout: str, fluid: np.ndarray, velocity: np.ndarray | None = None) -> State:
        n = len(fluid)
        v0 = np.zeros_like(fluid) if velocity is None else np.asarray(velocity, dtype=np.float64)
        return cls(model, layout, fluid, v0, np.zeros(n), np.zeros(n), np.arange(n, dtype=np.int32), 0, 0, 0)

    @classmethod
    def from_checkpoint(cls, model, layout: str, ck: dict) -> State:
        return cls(model, layout, np.asarray(ck["x"], dtype=np.float64), np.asarray(ck["v"], dtype=np.float64),
                   np.asarray(ck["ks"]), np.asarray(ck["kvs"]), np.asarray(ck["pid"], dtype=np.int32), int(ck["step"]),
                   int(ck.get("ejected", 0)), int(ck.get("returned", 0)))

    def reorder(self, kernels, n_keys: int, device: str, block_dim: int) -> None:
        """Gather every travelling array along `perm` (which becomes the identity) and compact the lost to the tail."""
        from .launch import launch

        b = self.sorted
        launch(kernels["reorder"], self.capacity, device, block_dim,
               perm=self.perm, cell_start=self.cell_start, n_keys=n_keys, x=self.x, v=self.v, ks=self.ks, kvs=self.kvs,
               pid=self.pid, keys=self.keys, x2=b["x"], v2=b["v"], ks2=b["ks"], kvs2=b["kvs"], pid2=b["pid"],
               keys2=self.rank, n_active=self.n_active)
        # copied back rather than swapped, so the buffers keep their addresses (a captured graph stays valid)
        launch(kernels["reorder_back"], self.capacity, device, block_dim,
               x2=b["x"], v2=b["v"], ks2=b["ks"], kvs2=b["kvs"], pid2=b["pid"], keys2=self.rank,
               x=self.x, v=self.v, ks=self.ks, kvs=self.kvs, pid=self.pid, keys=self.keys)

    def counters(self) -> np.ndarray:
        return self.flags.numpy()

    def slots(self):
        """(x, v, n) on the host: positions and velocities [m, m/s] of the slots in use, float as stored."""
        n = int(self.n_active.numpy()[0])
        return self.x.numpy()[:n, :3], self.v.numpy()[:n, :3], n
