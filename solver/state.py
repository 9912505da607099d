"""`State`: what a checkpoint saves of the fluid, on the device, in slot order (the sort reorders it).

Shapes are (capacity,) unless noted; slots [0, n_active[0]) are in use. `xvec`/`vvec` are vec3 or vec4
(`Backend.layout`: vec4 puts the mass in x.w and the density in v.w; vec4_kappa puts κ/ρ in x.w). Everything
else the step computes lives in `data.Data`.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .lattice import LatticeBlock
from .stats import Counters


def with_w(xyz: np.ndarray, w: float, dtype) -> np.ndarray:
    """(n, 4) rows (x, y, z, w) already in the arrays' precision, so that the upload converts nothing."""
    out = np.empty((len(xyz), 4), dtype=wp.dtype_to_numpy(dtype))
    out[:, :3] = xyz
    out[:, 3] = w
    return out


def _padded(a: np.ndarray, n: int) -> np.ndarray:
    """`a` with zero rows appended up to n (itself when it has n)."""
    if len(a) >= n:
        return a
    return np.concatenate([a, np.zeros((n - len(a),) + a.shape[1:], dtype=a.dtype)])


class State:
    """The fluid's particles: positions, velocities, both solves' warm-start stores, ids, and the run's counters."""

    def __init__(self, dtype, layout: str, mass: float, device: str, x0: np.ndarray, v0: np.ndarray, ks0: np.ndarray,
                 kvs0: np.ndarray, pid0: np.ndarray, step: int, ejected: int, returned: int, active: int | None = None):
        n = self.capacity = len(x0)
        if layout != "vec3":  # x.w: the mass (vec4) or κ/ρ (vec4_kappa); v.w: the density, written by density_alpha
            self.xvec = self.vvec = wp.types.vector(4, dtype)
            x0 = with_w(x0, mass if layout == "vec4" else 0.0, dtype)
            v0 = with_w(v0, 0.0, dtype)
        else:
            self.xvec = self.vvec = wp.types.vector(3, dtype)
        self.x = wp.array(x0, dtype=self.xvec, device=device)  # position [m] (.w: see the module docstring)
        self.v = wp.array(v0, dtype=self.vvec, device=device)  # velocity [m/s] (.w: density [kg/m³] with vec4)
        self.ks = wp.array(ks0, dtype=dtype, device=device)  # density solve's warm-start store, κ·ρ0·Δt² units [kg/m³ · m⁵/(kg s²)·s²]
        self.kvs = wp.array(kvs0, dtype=dtype, device=device)  # divergence solve's warm-start store, κ·ρ0·Δt units
        self.pid = wp.array(pid0, dtype=wp.int32, device=device)  # particle id (its index in the initial lattice)
        self.phase = None  # (capacity,) int32 each slot's fluid phase (solver/fluid_phases.py); None: one fluid
        self._counters(device, n if active is None else int(active), step, ejected, returned)

    def with_phases(self, phase0: np.ndarray | None, device: str) -> State:
        """Give the slots their phases (`phase0`, as long as the slots or shorter: the rest phase 0); None: phase 0 all."""
        out = np.zeros(self.capacity, dtype=np.int32)
        if phase0 is not None:
            out[: len(phase0)] = phase0
        self.phase = wp.array(out, dtype=wp.int32, device=device)
        return self

    def _counters(self, device: str, active: int, step: int, ejected: int, returned: int) -> None:
        # [0]: slots the kernels run over; [1]: particles inside the domain (they differ between sorts)
        # (slots past `active` are reserved: an emitter's, free until it fills them)
        self.n_active = wp.array([active, active], dtype=wp.int32, device=device)
        self.step_count = wp.array([step], dtype=wp.int32, device=device)  # steps so far: the sort schedule's clock
        counters = np.zeros(Counters.SIZE, dtype=np.int32)
        counters[Counters.EJECTED], counters[Counters.RETURNED] = ejected, returned
        self.flags = wp.array(counters, dtype=wp.int32, device=device)  # `stats.Counters` slots

    @classmethod
    def initial(cls, model, layout: str, fluid: np.ndarray, velocity: np.ndarray | None = None, reserve: int = 0) -> State:
        """The fluid's particles, and `reserve` free slots after them (for emitters); a `LatticeBlock` is filled on
        the device (no per-particle array on the host)."""
        if isinstance(fluid, LatticeBlock):
            return cls.from_lattice(model, layout, fluid, reserve)
        n = len(fluid)
        v0 = np.zeros_like(fluid) if velocity is None else np.asarray(velocity, dtype=np.float64)
        x0, v0 = _padded(np.asarray(fluid, dtype=np.float64), n + reserve), _padded(v0, n + reserve)
        return cls(model.dtype, layout, model.mass, model.device, x0, v0, np.zeros(n + reserve), np.zeros(n + reserve),
                   np.arange(n + reserve, dtype=np.int32), 0, 0, 0, active=n)

    @classmethod
    def from_lattice(cls, model, layout: str, lattice: LatticeBlock, reserve: int = 0) -> State:
        """`initial` of a box block's lattice: the same arrays, each allocated and filled on the device."""
        n, dev, dtype = len(lattice), model.device, model.dtype
        s = cls.__new__(cls)
        s.capacity = n + reserve
        s.xvec = s.vvec = wp.types.vector(3 if layout == "vec3" else 4, dtype)
        s.x, s.v = wp.empty(s.capacity, dtype=s.xvec, device=dev), wp.empty(s.capacity, dtype=s.vvec, device=dev)
        s.ks, s.kvs = wp.zeros(s.capacity, dtype=dtype, device=dev), wp.zeros(s.capacity, dtype=dtype, device=dev)
        s.pid = wp.empty(s.capacity, dtype=wp.int32, device=dev)
        s.phase = None  # a lattice on the device is one fluid's (scene_setup.build_scene)
        lattice.fill(s.x, s.v, s.pid, model.mass if layout == "vec4" else 0.0)
        s._counters(dev, n, 0, 0, 0)
        return s

    @classmethod
    def from_checkpoint(cls, model, layout: str, ck: dict, capacity: int | None = None) -> State:
        """The checkpoint's particles, in `capacity` slots (None: as many as it holds)."""
        n = len(ck["x"])
        c = n if capacity is None else max(n, int(capacity))
        return cls(model.dtype, layout, model.mass, model.device, _padded(np.asarray(ck["x"], dtype=np.float64), c),
                   _padded(np.asarray(ck["v"], dtype=np.float64), c), _padded(np.asarray(ck["ks"]), c),
                   _padded(np.asarray(ck["kvs"]), c), _padded(np.asarray(ck["pid"], dtype=np.int32), c), int(ck["step"]),
                   int(ck.get("ejected", 0)), int(ck.get("returned", 0)), active=n)

    def arrays(self) -> list:
        out = [self.x, self.v, self.ks, self.kvs, self.pid, self.n_active, self.step_count, self.flags]
        return out if self.phase is None else out + [self.phase]

    def counters(self) -> np.ndarray:
        return self.flags.numpy()

    def slots(self):
        """(x, v, n) on the host: positions and velocities [m, m/s] of the slots in use, float as stored."""
        n = int(self.n_active.numpy()[0])
        return self.x.numpy()[:n, :3], self.v.numpy()[:n, :3], n
