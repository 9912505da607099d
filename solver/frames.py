"""Frames for viewers: a fixed subset of the fluid, gathered by particle id and quantised on the device.

At 1.1 M particles the host copy and the float32 → float16 cast dominate the cost of a frame, so one Warp
kernel gathers the chosen particles *by particle id* (the sort reorders the slots every step), casts their
positions to float16 and computes the colour scalar in the same pass. Only ``n × 6`` bytes of positions,
``n × 4`` of scalars and, when particles were lost, ``n`` bytes of an alive mask cross to the host.
"""

# no `from __future__ import annotations`: Warp evaluates the kernel's annotations from the closure
from dataclasses import dataclass

import numpy as np
import warp as wp

from .launch import launch

# colour scalars: index passed to the kernel, and its unit
SCALARS = {"speed": 0, "density error": 1, "pressure": 2}
UNITS = {"speed": "m/s", "density error": "(ρ/ρ0 − 1)", "pressure": "Pa"}

_CACHE: dict = {}


def _gather_kernel(dtype, xvec):
    """One kernel per precision and layout (fp32 / fp64, vec3 / padded vec4 particle data)."""
    if (dtype, xvec) in _CACHE:
        return _CACHE[(dtype, xvec)]
    vec = xvec  # the first three components are position resp. velocity (vec4: mass / density in w)

    @wp.kernel(module="unique")
    def gather(
        # State in (slot order):
        x: wp.array(dtype=vec),
        v: wp.array(dtype=vec),
        pid: wp.array(dtype=wp.int32),
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        rho: wp.array(dtype=dtype),
        pressure: wp.array(dtype=dtype),  # [Pa]
        slot_of_id: wp.array(dtype=wp.int32),  # the selection: particle id -> frame slot, -1 when not shown
        # In:
        mode: int,
        rho0: float,
        # Out (frame order):
        out_x: wp.array(dtype=wp.vec3h),
        out_s: wp.array(dtype=wp.float32),
        out_alive: wp.array(dtype=wp.uint8),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        k = slot_of_id[pid[i]]
        if k < 0:
            return
        p = x[i]
        out_x[k] = wp.vec3h(wp.float16(float(p[0])), wp.float16(float(p[1])), wp.float16(float(p[2])))
        s = float(0.0)  # noqa: UP018 (Warp: a dynamic variable, assigned in the branches)
        if mode == 0:
            vi = v[i]
            s = float(wp.sqrt(vi[0] * vi[0] + vi[1] * vi[1] + vi[2] * vi[2]))
        elif mode == 1:
            s = float(rho[i]) / rho0 - 1.0
        else:
            s = float(pressure[i])
        out_s[k] = s
        out_alive[k] = wp.uint8(1)

    _CACHE[(dtype, xvec)] = gather
    return gather


def choose_ids(n_ids: int, max_points: int, seed: int = 0) -> np.ndarray:
    """A fixed subset of particle ids: all of them, or a seeded random sample (sorted).

    Random rather than every k-th id, because ids follow the initial lattice and a stride
    would show as stripes; fixed, so the same particles are drawn every frame (no flicker).
    """
    if n_ids <= max_points:
        return np.arange(n_ids, dtype=np.int32)
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n_ids, size=max_points, replace=False)).astype(np.int32)


@dataclass
class Frame:
    points: np.ndarray  # (n, 3) float16 [m]
    scalar: np.ndarray  # (n,) float32, in UNITS[mode]
    step: int
    full: bool  # every particle (not the decimated subset)


class FrameSource:
    """Device buffers for one simulation and one subset size (`Simulation.frames`). Call `gather` between steps."""

    def __init__(self, sim, max_points: int):
        self.sim = sim
        n_ids = max(int(sim.initial_fluid), int(sim.capacity))
        ids = choose_ids(n_ids, max_points)
        self.ids = ids  # the particle ids shown, in frame order
        self.n = len(ids)
        self.full = self.n == n_ids
        slot = np.full(n_ids, -1, dtype=np.int32)
        slot[ids] = np.arange(self.n, dtype=np.int32)
        dev = sim.device
        self.slot_of_id = wp.array(slot, dtype=wp.int32, device=dev)
        self.out_x = wp.zeros(self.n, dtype=wp.vec3h, device=dev)
        self.out_s = wp.zeros(self.n, dtype=wp.float32, device=dev)
        self.out_alive = wp.zeros(self.n, dtype=wp.uint8, device=dev)
        self.kernel = _gather_kernel(sim.model.dtype, sim.state.xvec)

    def gather(self, mode: str = "speed") -> Frame:
        sim, s = self.sim, self.sim.state
        self.out_alive.zero_()
        pressure = sim.pressure_field() if mode == "pressure" else sim.data.rho
        launch(self.kernel, s.capacity, sim.device, 256, x=s.x, v=s.v, rho=sim.data.rho, pressure=pressure, pid=s.pid,
               n_active=s.n_active, slot_of_id=self.slot_of_id, mode=SCALARS[mode], rho0=float(sim.model.rho0),
               out_x=self.out_x, out_s=self.out_s, out_alive=self.out_alive)
        points = self.out_x.numpy()
        scalar = self.out_s.numpy()
        n_active = int(s.n_active.numpy()[0])
        if n_active < s.capacity:
            # some particles left the domain: drop their stale slots (rare, so the mask is copied only then)
            alive = self.out_alive.numpy().astype(bool)
            points, scalar = points[alive], scalar[alive]
        return Frame(points=points, scalar=scalar, step=int(sim.step_index), full=self.full)
