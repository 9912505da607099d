"""`Model`: what a simulation builds once and never changes: constants, the grid, the boundary particles.

Names follow docs/algorithm.md: spacing d, particle radius r = d/2, support radius h = s·d (s = physics.support_ratio,
2 by default), fluid particle mass m = ρ0 d³ (solver/support.py for other s); each boundary particle carries Ψ_b = ρ0 V_b (Akinci's boundary "mass").
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import warp as wp

from .bodies import reference_point
from .boundary import boundary_volumes
from .config import JobSpec
from .containment import Barriers
from .errors import ConfigError
from .kernels import reference_tables
from .neighbors import Grid, boundary_reach, static_cells
from .phases.basis import BoundaryPressure, Features
from .scenes import Setup
from .support import lattice_mass_factor
from .volume_maps import build_face_maps, build_map, mappable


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
    moves: str | None = None  # "motion" (a prescribed path) or "body" (moved by the fluid); None: still
    reference_point: tuple | None = None  # a moving one's: the point its pose is given about, where declared [m]

    def as_dict(self) -> dict:
        d = {"name": self.name, "kind": self.kind, "measured": self.index >= 0, "buoyancy": self.buoyancy, "volume": self.volume,
             "center": self.center, "radius": self.radius, "shell_radius": self.shell_radius}
        if self.moves is not None:
            d.update(moves=self.moves, reference_point=self.reference_point)
        return d


def sphere_shell(solid, d: float) -> float:
    """The distance of a sphere's first (outermost) layer of particles from its centre [m]."""
    r = np.linalg.norm(solid.points - np.asarray(solid.center), axis=1)
    return float(r[r >= r.max() - 0.5 * d].mean())


class Model:
    """Constants, grid and boundary of one scene on one device, in the backend's precision (what the step reads and never writes)."""

    def __init__(self, spec: JobSpec, setup: Setup, device: str):
        self.device = device
        backend, physics = spec.backend, spec.physics
        self.codegen = backend.codegen  # the compile options of this simulation's kernels
        self.dtype = wp.float32 if backend.precision == "fp32" else wp.float64
        self.vec3 = wp.types.vector(3, self.dtype)
        d = self.spacing = setup.spacing
        self.radius = 0.5 * d  # particle radius r [m]
        self.support_ratio = physics.support_ratio  # h/d
        self.h = self.support_ratio * d  # support radius [m]
        self.rho0 = physics.rest_density  # [kg/m³]
        # the regular lattice sums to 1/d³ (within 3e-5 for h = 2d), so m = ρ0 d³ starts it at rest; at a support ratio
        # whose lattice sum is further off, m = ρ0 / Σ_k W (solver/support.py)
        self.kernel = physics.kernel  # the kernel's shape (solver/kernels.py)
        self.mass = self.rho0 * d**3 * lattice_mass_factor(self.support_ratio, self.kernel)  # [kg]
        self.gravity = tuple(physics.gravity)  # [m/s²]
        self.viscosity = physics.viscosity  # XSPH coefficient (dimensionless)
        self.implicit_viscosity = physics.implicit_viscosity  # Weiler et al. 2018's settings (ν = ν_b = 0: none built)
        self.surface_tension = physics.surface_tension  # γ of Akinci et al. 2013 (0: none built)
        # the micropolar model's ν_t, ζ, I⁻¹ (Bender et al. 2017; ν_t = 0: none built)
        self.micropolar = (physics.vorticity, physics.vorticity_viscosity, physics.vorticity_inverse_inertia)
        self.drag = physics.drag  # air drag (solver/drag.py; method none: none built)
        self.shifting = physics.shifting  # particle shifting (solver/phases/shifting.py; method none: none built)
        # several phases (solver/fluid_phases.py): phase 0 is the fluid above, phase k physics.phases[k − 1]; each one's
        # s_k = ρ0,k/ρ0, XSPH coefficient and micropolar (ν_t, ζ, I⁻¹). None declared: one fluid, `phased` False
        self.phased = bool(physics.phases)
        self.phase_names = ["fluid"] + [p.name for p in physics.phases]
        self.phase_scale = [1.0] + [p.rest_density / self.rho0 for p in physics.phases]
        self.phase_viscosity = [physics.viscosity] + [p.viscosity for p in physics.phases]
        self.phase_micropolar = [self.micropolar] + [(p.vorticity, p.vorticity_viscosity, p.vorticity_inverse_inertia)
                                                     for p in physics.phases]
        self.boundary_pressure = BoundaryPressure.of(physics)
        self.settle_damping = setup.settle_damping  # fraction of the velocity removed each step of the settling phase
        f = spec.failure
        # a particle faster than this is taken out (with no ejection allowed, the host check fails the run instead)
        self.eject_speed = f.max_speed if f.max_ejected > 0 else 1e30  # [m/s]
        self.grid = Grid.around(setup.box_lo, setup.box_hi, self.h, backend.curve, table=backend.curve_table,
                                per_h=backend.cells_per_support)
        self.features = replace(Features.of(backend), kernel=physics.kernel)
        self.key_table = wp.array(self.grid.key_table(), dtype=wp.int32, device=device)
        ktab = reference_tables() if backend.kernel_eval == "table" else np.zeros(1)
        self.ktab = wp.array(ktab, dtype=self.dtype, device=device)
        if physics.boundary_model == "volume_maps" and physics.boundary_pressure_weight != 1.0:
            raise ConfigError("physics.boundary_pressure_weight: the mirrored boundary pressure is built for boundary particles; "
                              "with boundary_model = volume_maps it must be 1")
        self._build_boundary(setup, physics.boundary_model == "volume_maps")
        # the declared surfaces the fluid is kept behind, each put-back's reaction going to its solid's force slot
        self.barriers = Barriers.of(setup.solids, d, self.h, device, [info.index for info in self.solids])

    def _build_boundary(self, s: Setup, maps: bool) -> None:
        dev = self.device
        self.volume_maps = []  # (solver/volume_maps.py) the container's and the still solids' maps, with boundary_model = volume_maps
        pts, sid, self.solids = [], [], []
        body, refs = [], []  # with moving solids: each particle's moving solid (-1: still) and its offset from that one's reference point
        # the moving solids, in scene order (solver/moving_boundary.py): resolved here, once
        moving = [solid for solid in s.solids if solid.motion is not None or solid.body is not None]
        self.n_moving = len(moving)
        self.moving_c0 = np.array([reference_point(m) for m in moving]).reshape(-1, 3)  # each one's reference point where declared
        self.body_order = None
        slot = 0
        g = float(np.linalg.norm(self.gravity))
        mapped = [maps and mappable(solid) for solid in s.solids]
        if maps and moving:
            raise ConfigError("physics.boundary_model: volume maps are built for still solids only, and this scene has a moving "
                              f"solid ('{moving[0].name}'); use boundary_model = particles")
        kept = []  # the solids as their particles stand for them (a mapped one with none)
        for at, (solid, by_map) in enumerate(zip(s.solids, mapped)):
            if by_map:  # its map stands for its particles
                solid = replace(solid, points=np.zeros((0, 3)), volumes=np.zeros(0))
            kept.append(solid)
            pts.append(solid.points)
            index = -1
            if solid.probed:
                index, slot = slot, slot + 1
            sid.append(np.full(len(solid.points), index, dtype=np.int32))
            k = next((j for j, m in enumerate(moving) if m is solid), -1)  # its place among the moving solids, -1: still
            if moving:
                body.append(np.full(len(solid.points), k, dtype=np.int32))
                refs.append(solid.points - self.moving_c0[k] if k >= 0 else solid.points)
            if by_map and at == 0 and solid.kind == "box":  # the container first
                self.volume_maps += build_face_maps(solid.shape, self.spacing, self.h, dev)
            elif by_map:
                self.volume_maps.append(build_map(solid, at == 0, index, self.spacing, self.h, dev))
            vol = solid.displaced_volume()
            shell = sphere_shell(solid, self.spacing) if solid.kind == "sphere" and len(solid.points) else None
            how = None if k < 0 else ("body" if solid.body is not None else "motion")
            self.solids.append(SolidInfo(solid.name, solid.kind, index, solid.center, solid.radius,
                                         self.rho0 * g * vol if vol else None, shell, vol, how,
                                         tuple(float(c) for c in self.moving_c0[k]) if k >= 0 else None))
        self.n_probed = slot  # solids whose force is measured
        self.has_boundary = sum(len(p) for p in pts) > 0  # an open domain's container has none
        if self.has_boundary:
            bpts = np.concatenate(pts)
            bpsi = self.rho0 * boundary_volumes(kept, self.h, dev, self.support_ratio, self.kernel)
            bsid = np.concatenate(sid)
            # body order, kept for placing the moving solids' particles each step (the sort below is then only the first)
            self.body_order = {"ref": np.concatenate(refs), "body": np.concatenate(body), "psi": bpsi, "sid": bsid} if moving else None
            order, start, count = static_cells(self.grid, bpts)
            bpts, bpsi, bsid = bpts[order], bpsi[order], bsid[order]
        else:  # length-1 placeholders keep the kernels' signature
            bpts = np.zeros((1, 3))
            bpsi = np.zeros(1)
            bsid = np.full(1, -1, dtype=np.int32)
            start = np.zeros(self.grid.n_keys, dtype=np.int32)
            count = np.zeros(self.grid.n_keys, dtype=np.int32)
        self.n_boundary = len(bpts) if self.has_boundary else 0
        self.boundary_points = bpts if self.has_boundary else np.zeros((0, 3))  # (n_boundary, 3) [m], host copy
        self.bx = wp.array(bpts, dtype=self.vec3, device=dev)  # (n_boundary,) positions [m], sorted by cell
        self.bpsi = wp.array(bpsi, dtype=self.dtype, device=dev)  # (n_boundary,) Ψ_b = ρ0 V_b [kg]
        self.bsolid = wp.array(bsid, dtype=wp.int32, device=dev)  # (n_boundary,) force slot of its solid, -1: not probed
        self.b_start = wp.array(start, dtype=wp.int32, device=dev)  # (n_keys,) boundary cell ranges by key
        self.b_count = wp.array(count, dtype=wp.int32, device=dev)
        # where a walk of the boundary cells can find anything (only the walk reads it; moving solids' cells change: all)
        if not self.features.bcells:
            near = np.ones(1, dtype=np.uint8)
        elif moving or not self.has_boundary:
            near = np.full(self.grid.n_keys, 1 if self.has_boundary else 0, dtype=np.uint8)
        else:
            near = boundary_reach(self.grid, bpts, self.features.per_h)
        self.b_near = wp.array(near, dtype=wp.uint8, device=dev)
        # (n_boundary,) velocity [m/s] of each sorted boundary particle, with moving solids; else a placeholder no kernel reads
        self.bv = wp.zeros(self.n_boundary if self.n_moving else 1, dtype=self.vec3, device=dev)

    def inside(self, x: np.ndarray) -> np.ndarray:
        """Which positions the next index pass keeps (the device's arithmetic, in the precision)."""
        g, T = self.grid, (np.float32 if self.dtype == wp.float32 else np.float64)
        q = x.astype(T)  # a copy: the positions may be a view of the state's own array
        q -= np.asarray(g.origin, dtype=T)
        q *= T(1.0 / g.cell)
        np.floor(q, out=q)
        # an axis at a time, in place, without np.all(axis=1)'s temporaries (every checkpoint and snapshot pays it);
        # NaN and ±inf fail a bound, so no separate finiteness test is needed
        ok = np.ones(len(q), dtype=bool)
        for a, n in enumerate(g.dims):
            ok &= q[:, a] >= 0
            ok &= q[:, a] < n
        return ok
