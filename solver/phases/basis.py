"""What every kernel of one feature set is built from: `KernelSpec` (the cache key) and `Basis` (its Warp types
and functions: vectors, particle layout, neighbour access, W and ∇W)."""

from dataclasses import dataclass
from functools import cache

import warp as wp

from ..config import CodeGen
from ..kernels import make_kernel_eval
from ..neighbors import make_layout_funcs, make_nb_funcs
from ..storage import storage_for
from ..support import min_divergence_neighbors

# Sums and maxima over all particles go to PARTIALS slots (thread i → slot i % PARTIALS) instead of
# one address: a million same-address atomics serialise (~1 ms a pass on an H100), spread ones don't.
PARTIALS = 2048
# A solid's force and torque go to FORCE_SLOTS partial sums each (fluid particle i → slot i % FORCE_SLOTS), for the same
# reason: every particle touching the solid adds to them in every solver iteration.
FORCE_SLOTS = 64


@dataclass(frozen=True)
class BoundaryPressure:
    """How a boundary particle's pressure enters the fluid's pressure force (`Physics.boundary_*`)."""

    weight: float = 1.0  # w: Ψ_b·w·(κ_i/ρ_i)·∇W_ib
    hydrostatic: bool = False  # the mirrored part carries ρ0·g·(x_b − x_i) on top of p_i (mls: in the directions not fitted)
    mls: bool = False  # p_b of each boundary particle from an MLS fit of its fluid neighbours' (solver/mls_pressure.py)

    @staticmethod
    def of(physics) -> "BoundaryPressure":
        return BoundaryPressure(float(physics.boundary_pressure_weight), bool(physics.boundary_hydrostatic),
                                physics.boundary_pressure == "mls")


@dataclass(frozen=True)
class Features:
    """The compile-time switches of `Backend` the kernels depend on."""

    curve: str = "xyz"
    table: bool = False  # curve_table
    perm: bool = False  # cell ranges index a permutation (random curve, or sort_every > 1)
    cells: bool = False  # neighbor_storage == "cells"
    layout: str = "vec3"
    kernel_eval: str = "direct"
    bcells: bool = False  # boundary neighbours by walking the boundary cells (boundary_storage == "cells")
    bshared: bool = False  # boundary neighbours after the fluid ones in the fluid list (boundary_storage == "shared")
    per_h: int = 1  # grid cells per support radius (cells_per_support)
    kernel: str = "cubic_spline"  # physics.kernel (Model sets it: a physics field the kernels compile in)

    @staticmethod
    def of(backend) -> "Features":
        cells = backend.neighbor_storage == "cells"
        bcells = cells or backend.boundary_storage == "cells"
        # with stored lists only the DFSPH kernels never compute a cell key: one build serves every curve
        curve, table = (backend.curve, backend.curve_table) if bcells else ("xyz", False)
        return Features(curve, table, backend.curve == "random" or backend.sort_every > 1, cells, backend.layout,
                        backend.kernel_eval, bcells, not bcells and backend.boundary_storage == "shared", backend.cells_per_support)


@dataclass(frozen=True)
class KernelSpec:
    """Everything a kernel's code depends on: the key of every kernel cache in `solver.phases`."""

    dtype: type = wp.float32
    features: Features = Features()
    codegen: CodeGen = CodeGen()
    has_boundary: bool = False
    n_probed: int = 0  # solids whose force is measured (0: that code compiled out)
    viscous: bool = True
    boundary: BoundaryPressure = BoundaryPressure()
    moving: bool = False  # the boundary particles have velocities (`Model.bv`, solver/moving_boundary.py), which enter Dρ/Dt
    flat_lists: bool = False  # the stored lists come as one row, indexed in 32 bits (`storage.NeighborStorage.flat`)
    n_maps: int = 0  # volume maps (solver/volume_maps.py): their virtual particles in the boundary arrays' tail
    phased: bool = False  # several fluid phases (solver/fluid_phases.py): the pressure apply divides by s_i
    min_divergence_neighbors: int = 20  # the divergence solve's free-surface rule (phases/density.py), scaled with h/d

    @staticmethod
    def of(model, backend, capacity: int) -> "KernelSpec":
        """The spec of `model`'s kernels for a fluid of `capacity` slots (whether its lists fit one 32-bit row)."""
        phased = model.phased
        # with phases the XSPH term is each phase's own (`fluid_phases.Phases.viscosity`), not the one-fluid pass's
        return KernelSpec(model.dtype, model.features, backend.codegen, model.has_boundary, model.n_probed,
                          model.viscosity > 0.0 and not phased, model.boundary_pressure, model.n_moving > 0,
                          storage_for(backend).flat(capacity), len(model.volume_maps), phased,
                          min_divergence_neighbors(model.support_ratio))

    @property
    def probe(self) -> bool:
        return self.n_probed > 0

    @property
    def mirrored(self) -> bool:
        # the Akinci term (w = 1) compiles exactly as it always did
        return self.boundary.weight != 1.0

    @property
    def hydrostatic(self) -> bool:
        return self.has_boundary and self.boundary.hydrostatic and self.mirrored

    @property
    def mls(self) -> bool:
        return self.has_boundary and self.boundary.mls

    @property
    def kr_in_x(self) -> bool:
        return self.features.layout == "vec4_kappa"  # κ/ρ in x.w, written with kr

    @property
    def rho_in_v(self) -> bool:
        return self.features.layout != "vec3"  # ρ in v.w


class Basis:
    """The Warp types and functions of one precision, layout and neighbour access (attributes named as used)."""

    def __init__(self, dtype, f: Features, row_ranges: bool, flat_lists: bool, list_unroll: int = 1, masked_walk: bool = False,
                 streaming_lists: bool = False):
        self.dtype = dtype
        self.list_unroll = 1 if f.cells else list_unroll  # (the cell walk's candidates are tested before the term)
        # the cell walks in two phases (neighbor_sum.py): the fluid's where it has no permutation, the static boundary's
        self.masked_walk = f.cells and not f.perm and masked_walk
        self.masked_boundary_walk = f.bcells and masked_walk
        self.vec3 = wp.types.vector(3, dtype)
        self.zero = dtype(0.0)
        self.W, self.gradW = make_kernel_eval(dtype, f.kernel_eval, f.kernel)
        self.xvec, self.vvec, L = make_layout_funcs(dtype, f.layout)
        for name, fn in L.items():  # pos, mass_of, with_pos, vel, with_vel, density_of, with_density, load
            setattr(self, name, fn)
        N = make_nb_funcs(dtype, f.curve, f.table, f.perm, f.cells, row_ranges, f.bcells, f.bshared, flat_lists, per_h=f.per_h,
                          streaming=streaming_lists)
        for name, fn in N.items():  # S, NR, NRB, query_cell, lost, fluid_range/index/ok, boundary_range/index/ok
            setattr(self, name, fn)


@cache
def basis_of(dtype, features: Features, row_ranges: bool, flat_lists: bool, list_unroll: int = 1, masked_walk: bool = False,
             streaming_lists: bool = False) -> Basis:
    return Basis(dtype, features, row_ranges, flat_lists, list_unroll, masked_walk, streaming_lists)


def basis(k: KernelSpec) -> Basis:
    return basis_of(k.dtype, k.features, k.codegen.row_ranges, k.flat_lists, k.codegen.list_unroll, k.codegen.masked_cell_walk,
                    k.codegen.streaming_list_loads)
