"""Uniform grid by counting sort, particle reordering along the cell curve, neighbour access.

The grid's cell size is the support radius h, so every neighbour of a particle lies in the 27
cells around its own. Each step (`dfsph.DFSPHSolver.find_neighbors`):

1. *index pass*: every particle gets its cell's key (`curves`; sentinel ``n_keys`` outside the
   grid), a counting sort (atomic rank, scan) gives the cell ranges ``cell_start/cell_count`` over a
   permutation ``perm``: cell k holds particles ``perm[start[k] : start[k] + count[k]]``;
   ``n_active[1]`` is then the number of particles inside the domain.
2. *sort* (every ``sort_every`` steps; every step for the ``random`` curve, whose keys are random
   buckets): the data are gathered along ``perm``, which compacts the lost particles to the tail
   (``n_active[0]``, the slots every kernel runs over, drops to ``n_active[1]``) and makes ``perm`` the
   identity. Between sorts ``perm`` is a real permutation; a particle that left the domain is in no
   cell (nobody finds it), has no neighbours itself, is skipped by the integration and is not
   counted; it is compacted away at the next sort.
3. neighbour access, ``Backend.neighbor_storage`` (`storage.py`): ``lists`` stores them *interleaved* (the k-th
   neighbour of particle i at ``nbr[k, i]`` of a 2-D array, consecutive threads read consecutive
   words: the paper's layout; the kernels get it as one row, ``[0, k·n + i]``, while it has fewer than 2^31
   entries), in traversal order or sorted by index; ``cells`` stores nothing and
   every pass walks the 27 cells (no list memory at all).

Everything a kernel needs to find neighbours travels in one `wp.struct` (`make_nb_struct`), and the
access is a pair of Warp functions per kind (`make_nb_funcs`: ``*_range`` over ``NR`` ranges, 1 list
or 27 cells, and ``*_index``), so the DFSPH kernels write each neighbour loop once for both storages.
"""

import math
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from .config import CodeGen
from .curves import KEY_FUNCS, curve_params, key_table, keys_numpy
from .launch import BuiltOnUse
from .stats import Counters


@dataclass(frozen=True)
class Grid:
    origin: tuple[float, float, float]
    cell: float
    dims: tuple[int, int, int]
    n_keys: int
    curve: str
    table: bool = False
    cp: tuple[int, int, int, int] = field(default=(0, 0, 0, 0))

    @staticmethod
    def around(lo, hi, h: float, curve: str = "xyz", margin: float | None = None, table: bool = False,
               per_h: int = 1) -> "Grid":
        """The grid over [lo, hi] grown by `margin` (default h), of cells h / per_h wide."""
        margin = h if margin is None else margin
        cell = h / per_h
        origin = tuple(float(v) - margin for v in lo)
        dims = tuple(int(math.ceil((float(b) - float(a) + 2 * margin) / cell)) for a, b in zip(lo, hi))
        cp, raw = curve_params(curve, dims)
        n_keys = dims[0] * dims[1] * dims[2] if table else raw
        return Grid(origin, float(cell), dims, n_keys, curve, table, cp)

    def cell_of(self, x: np.ndarray) -> np.ndarray:
        c = np.floor((np.asarray(x, dtype=np.float64) - np.asarray(self.origin)) / self.cell).astype(np.int64)
        return c

    def key_table(self) -> np.ndarray:
        """The per-cell key table (cell ranks along the curve), or a length-1 dummy without curve_table."""
        return key_table(self.curve, self.dims) if self.table else np.zeros(1, dtype=np.int32)

    def cell_keys(self, c: np.ndarray) -> np.ndarray:
        """Keys of integer cells inside the grid, as the device computes them (raw, or the table's rank)."""
        if self.table:
            nx, ny, _ = self.dims
            return self.key_table()[c[:, 0] + nx * (c[:, 1] + ny * c[:, 2])].astype(np.int64)
        return keys_numpy(self.curve, c, self.dims)

    def keys_numpy(self, x: np.ndarray) -> np.ndarray:
        """Host version of the key assignment (used for the static boundary); every curve."""
        c = self.cell_of(x)
        inside = np.all((c >= 0) & (c < np.array(self.dims)), axis=1)
        key = np.full(len(c), self.n_keys, dtype=np.int64)
        key[inside] = self.cell_keys(c[inside])
        return key


def static_cells(grid: Grid, x: np.ndarray):
    """Sort static points (the boundary) by cell once, on the host: (order, cell_start, cell_count)."""
    keys = grid.keys_numpy(x)
    if np.any(keys == grid.n_keys):
        raise ValueError("boundary particles lie outside the grid")
    order = np.argsort(keys, kind="stable")
    count = np.bincount(keys, minlength=grid.n_keys).astype(np.int32)
    start = np.zeros(grid.n_keys, dtype=np.int32)
    np.cumsum(count[:-1], out=start[1:])
    return order, start, count


def boundary_reach(grid: Grid, x: np.ndarray, per_h: int = 1) -> np.ndarray:
    """By key, 1 where a cell within `per_h` cells along each axis (the walk's reach) holds a point of `x`, else 0: a
    particle whose cell reads 0 has no boundary neighbour, and its boundary walk is skipped (static points only)."""
    near = np.zeros(grid.n_keys, dtype=np.uint8)
    if len(x) == 0:
        return near
    occupied = np.unique(grid.cell_of(x), axis=0)
    dims = np.array(grid.dims)
    r = range(-per_h, per_h + 1)
    for off in np.array([(a, b, c) for a in r for b in r for c in r]):
        c = occupied + off
        c = c[np.all((c >= 0) & (c < dims), axis=1)]
        near[grid.cell_keys(c)] = 1
    return near


_STRUCTS: dict = {}


def make_nb_struct(dtype):
    """The neighbourhood struct of one precision: lists, cell ranges, permutation, grid, kernel table."""
    if dtype in _STRUCTS:
        return _STRUCTS[dtype]
    vec3 = wp.types.vector(3, dtype)

    @wp.struct
    class Neighborhood:
        capacity: int  # the slots' capacity
        nbr: wp.array2d(dtype=wp.int32)  # fluid lists, [slot k, particle i] (interleaved; one row where flat); 1 × 1 with cells
        nbr_count: wp.array(dtype=wp.int32)
        bnbr: wp.array2d(dtype=wp.int32)  # boundary lists, [slot k, particle i] (one row where flat)
        bnbr_count: wp.array(dtype=wp.int32)
        cell_start: wp.array(dtype=wp.int32)  # fluid grid, by key (+ sentinel)
        cell_count: wp.array(dtype=wp.int32)
        perm: wp.array(dtype=wp.int32)  # cell ranges index this permutation of the slots
        keys: wp.array(dtype=wp.int32)  # this step's key of each slot (n_keys: outside the domain)
        b_start: wp.array(dtype=wp.int32)  # static boundary grid
        b_count: wp.array(dtype=wp.int32)
        b_near: wp.array(dtype=wp.uint8)  # by key: 1 where a boundary cell lies within the walk's reach (`boundary_reach`)
        key_table: wp.array(dtype=wp.int32)  # curve_table: key of each cell (xyz cell index)
        origin: vec3
        inv_cell: dtype
        dims: wp.vec3i
        cp: wp.vec4i  # curve parameters
        n_keys: int
        h2: dtype
        ktab: wp.array(dtype=dtype)  # kernel_eval=table: the W / ∇W samples

    _STRUCTS[dtype] = Neighborhood
    return Neighborhood


_LAYOUTS: dict = {}


def make_layout_funcs(dtype, layout: str):
    """Loads and stores of positions and velocities for Backend.layout.

    ``vec4``: x = (position, mass), v = (velocity, density), so one 16-byte load of x_j brings
    m_j and one of v_j brings ρ_j (the paper's padding). Returns (xvec, vvec, funcs).
    """
    key = (dtype, layout)
    if key in _LAYOUTS:
        return _LAYOUTS[key]
    vec3 = wp.types.vector(3, dtype)
    if layout == "vec3":
        xvec = vvec = vec3

        @wp.func
        def pos(e: xvec):
            return e

        @wp.func
        def mass_of(e: xvec, mass: dtype):
            return mass

        @wp.func
        def with_pos(old: xvec, p: vec3):
            return p

        @wp.func
        def vel(e: vvec):
            return e

        @wp.func
        def with_vel(old: vvec, nv: vec3):
            return nv

        @wp.func
        def density_of(vj: vvec, rho: wp.array(dtype=dtype), j: int):
            return rho[j]

        @wp.func
        def with_density(old: vvec, r: dtype):
            return old

    elif layout in ("vec4", "vec4_kappa"):
        xvec = vvec = wp.types.vector(4, dtype)

        @wp.func
        def pos(e: xvec):
            return vec3(e[0], e[1], e[2])

        if layout == "vec4":

            @wp.func
            def mass_of(e: xvec, mass: dtype):
                return e[3]
        else:  # x.w holds κ/ρ: the fluid's (uniform) mass is the constant

            @wp.func
            def mass_of(e: xvec, mass: dtype):
                return mass

        @wp.func
        def with_pos(old: xvec, p: vec3):
            return xvec(p[0], p[1], p[2], old[3])

        @wp.func
        def vel(e: vvec):
            return vec3(e[0], e[1], e[2])

        @wp.func
        def with_vel(old: vvec, nv: vec3):
            return vvec(nv[0], nv[1], nv[2], old[3])

        @wp.func
        def density_of(vj: vvec, rho: wp.array(dtype=dtype), j: int):
            return vj[3]

        @wp.func
        def with_density(old: vvec, r: dtype):
            return vvec(old[0], old[1], old[2], r)

    else:
        raise ValueError(f"unknown layout {layout!r}")
    if layout != "vec3":
        # Warp's vec4 has the scalar's alignment, so `a[j]` compiles to four 4-byte loads; the
        # allocations are 256-byte aligned, so on the GPU one 16-byte load (two for fp64) is legal:
        # the gather the padded layout exists for (benchmarks/NOTES.md).
        if dtype == wp.float32:
            snippet = ("#if defined(__CUDA_ARCH__)\nconst float4 t = reinterpret_cast<const float4*>(a.data)[j];\n"
                       "return wp::vec_t<4, wp::float32>(t.x, t.y, t.z, t.w);\n#else\nreturn a.data[j];\n#endif\n")
        else:
            snippet = ("#if defined(__CUDA_ARCH__)\nconst double2* p = reinterpret_cast<const double2*>(a.data) + 2 * j;\n"
                       "const double2 t0 = p[0];\nconst double2 t1 = p[1];\n"
                       "return wp::vec_t<4, wp::float64>(t0.x, t0.y, t1.x, t1.y);\n#else\nreturn a.data[j];\n#endif\n")

        @wp.func_native(snippet)
        def load(a: wp.array(dtype=xvec), j: int) -> xvec: ...
    else:

        @wp.func
        def load(a: wp.array(dtype=xvec), j: int):
            return a[j]

    at, at_vec3 = raw_gathers(dtype)
    funcs = dict(pos=pos, mass_of=mass_of, with_pos=with_pos, vel=vel, with_vel=with_vel, density_of=density_of, with_density=with_density,
                 load=load, at=at, at_vec3=at_vec3)
    _LAYOUTS[key] = (xvec, vvec, funcs)
    return _LAYOUTS[key]


_GATHERS: dict = {}


def raw_gathers(dtype):
    """`at(a, j)` and `at_vec3(a, j)`: a[j] of a contiguous 1-D array by its pointer, for the gathers of the neighbour
    loops. Warp's a[j] also wraps a negative j and multiplies by the runtime stride in 64 bits: about seven
    instructions of each neighbour's ~50 per gathered array (the pressure apply's SASS, docs/solver.md)."""
    if dtype in _GATHERS:
        return _GATHERS[dtype]
    vec3 = wp.types.vector(3, dtype)

    @wp.func_native("return a.data[j];")
    def at(a: wp.array(dtype=dtype), j: int) -> dtype: ...

    @wp.func_native("return a.data[j];")
    def at_vec3(a: wp.array(dtype=vec3), j: int) -> vec3: ...

    _GATHERS[dtype] = (at, at_vec3)
    return _GATHERS[dtype]


@wp.func_native("return lists.data[k];")
def flat_entry(lists: wp.array2d(dtype=wp.int32), k: int) -> int: ...


# the same entry loaded evict-first (CUDA's ld.global.cs): the lists stream through the caches once a pass, and so
# leave the positions and velocities the pass gathers in L2 (`CodeGen.streaming_list_loads`)
@wp.func_native("#if defined(__CUDA_ARCH__)\nreturn __ldcs(lists.data + k);\n#else\nreturn lists.data[k];\n#endif\n")
def flat_entry_streaming(lists: wp.array2d(dtype=wp.int32), k: int) -> int: ...


@wp.func_native("lists.data[(int64_t)k * lists.shape[1] + i] = j;")
def set_entry(lists: wp.array2d(dtype=wp.int32), k: int, i: int, j: int): ...


_FUNCS: dict = {}


def make_nb_funcs(dtype, curve: str, table: bool, perm: bool, cells: bool, rows: bool = True, bcells: bool = False,
                  bshared: bool = False, flat: bool = False, per_h: int = 1, streaming: bool = False):
    """Neighbour access functions for one configuration (see the module docstring).

    `cells`: no lists, fluid and boundary neighbours found by walking the cells; `bcells`: fluid
    neighbours from lists, boundary neighbours by walking the (static) boundary cells; `bshared`:
    boundary neighbours stored after the fluid ones in the fluid list (slots nf … nf + nb − 1); `flat`: the lists
    hold fewer than 2^31 entries and come as one row (`storage.NeighborStorage.kernel_view`), read at [0, k·n + i];
    `per_h`: grid cells per h (`Backend.cells_per_support`; 2 only with the xyz curve's rows); `streaming`: a flat
    list's entries loaded evict-first.
    """
    bcells = bcells or cells  # (walking the cells wins over `bshared`: Features.of never passes both)
    key = (dtype, curve, table, perm, cells, rows, bcells, bshared, flat, per_h, streaming)
    if key in _FUNCS:
        return _FUNCS[key]
    vec3 = wp.types.vector(3, dtype)
    S = make_nb_struct(dtype)
    curve_key = KEY_FUNCS[curve]

    @wp.func
    def list_entry(lists: wp.array2d(dtype=wp.int32), nb: S, i: int, k: int):
        # slot k of particle i; one row and a 32-bit index where the lists fit one (`flat`): with the 2-D [k, i]
        # offset nvcc issues a neighbour's gather late in the pressure loops (docs/solver.md, "Stored lists")
        if wp.static(flat and streaming):
            return flat_entry_streaming(lists, k * nb.capacity + i)
        if wp.static(flat):
            return flat_entry(lists, k * nb.capacity + i)
        return lists[k, i]

    @wp.func
    def cell_coords(p: vec3, nb: S):
        q = (p - nb.origin) * nb.inv_cell
        return wp.vec3i(int(wp.floor(q[0])), int(wp.floor(q[1])), int(wp.floor(q[2])))

    @wp.func
    def in_grid(c: wp.vec3i, nb: S):
        return c[0] >= 0 and c[0] < nb.dims[0] and c[1] >= 0 and c[1] < nb.dims[1] and c[2] >= 0 and c[2] < nb.dims[2]

    if table:

        @wp.func
        def cell_key(c: wp.vec3i, nb: S):
            return nb.key_table[c[0] + nb.dims[0] * (c[1] + nb.dims[1] * c[2])]
    else:

        @wp.func
        def cell_key(c: wp.vec3i, nb: S):
            return curve_key(c, nb.cp)

    @wp.func
    def cell_range(c: int, ci: wp.vec3i, start: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), nb: S):
        # c = 0 … 26: dx fastest, then dy, then dz (the traversal order of the lists)
        cc = wp.vec3i(ci[0] + c % 3 - 1, ci[1] + (c // 3) % 3 - 1, ci[2] + c // 9 - 1)
        r = wp.vec2i(0, 0)
        if in_grid(cc, nb):
            k = cell_key(cc, nb)
            s = start[k]
            r = wp.vec2i(s, s + count[k])
        return r

    M = per_h  # cells per h: the walk reaches M cells each way
    WIDE = 2 * M + 1
    if (curve != "xyz" or not rows) and M != 1:
        raise ValueError("cells_per_support = 2 walks the xyz curve's rows (curve xyz, row_ranges)")

    if curve == "xyz" and rows:
        # keys run along x first, so the cells (cx−M … cx+M, cy, cz) hold one contiguous run of slots:
        # (2M + 1)² row ranges instead of (2M + 1)³ cell ranges, in the same traversal order
        NC = WIDE * WIDE

        @wp.func
        def cell_span(r: int, ci: wp.vec3i, start: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), nb: S):
            cy = ci[1] + r % WIDE - M
            cz = ci[2] + r // WIDE - M
            out = wp.vec2i(0, 0)
            if cy >= 0 and cy < nb.dims[1] and cz >= 0 and cz < nb.dims[2]:
                x0 = wp.max(ci[0] - M, 0)
                x1 = wp.min(ci[0] + M, nb.dims[0] - 1)
                if x0 <= x1:
                    k1 = cell_key(wp.vec3i(x1, cy, cz), nb)
                    out = wp.vec2i(start[cell_key(wp.vec3i(x0, cy, cz), nb)], start[k1] + count[k1])
            return out
    else:
        NC = 27

        @wp.func
        def cell_span(r: int, ci: wp.vec3i, start: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), nb: S):
            return cell_range(r, ci, start, count, nb)

    @wp.func
    def lost(nb: S, i: int):
        # between sorts a slot may hold a particle that left the domain
        if wp.static(perm):
            return nb.keys[i] >= nb.n_keys
        return False

    if cells or bcells:

        @wp.func
        def query_cell(p: vec3, nb: S):
            return cell_coords(p, nb)
    else:

        @wp.func
        def query_cell(p: vec3, nb: S):
            return wp.vec3i(0, 0, 0)

    if cells:
        NR = NC

        @wp.func
        def fluid_range(nb: S, i: int, ci: wp.vec3i, c: int):
            if lost(nb, i):
                return wp.vec2i(0, 0)
            return cell_span(c, ci, nb.cell_start, nb.cell_count, nb)

        @wp.func
        def fluid_index(nb: S, i: int, k: int):
            if wp.static(perm):
                return nb.perm[k]
            return k

        @wp.func
        def fluid_ok(nb: S, i: int, j: int, l2: dtype):
            return l2 < nb.h2 and j != i
    else:
        NR = 1

        @wp.func
        def fluid_range(nb: S, i: int, ci: wp.vec3i, c: int):
            return wp.vec2i(0, nb.nbr_count[i])

        @wp.func
        def fluid_index(nb: S, i: int, k: int):
            return list_entry(nb.nbr, nb, i, k)

        @wp.func
        def fluid_ok(nb: S, i: int, j: int, l2: dtype):
            return True

    if bcells:
        NRB = NC

        @wp.func
        def boundary_range(nb: S, i: int, ci: wp.vec3i, c: int):
            if lost(nb, i):
                return wp.vec2i(0, 0)
            return cell_span(c, ci, nb.b_start, nb.b_count, nb)

        @wp.func
        def boundary_index(nb: S, i: int, k: int):
            return k

        @wp.func
        def boundary_ok(nb: S, l2: dtype):
            return l2 < nb.h2
    elif bshared:
        NRB = 1

        @wp.func
        def boundary_range(nb: S, i: int, ci: wp.vec3i, c: int):
            nf = nb.nbr_count[i]
            return wp.vec2i(nf, nf + nb.bnbr_count[i])

        @wp.func
        def boundary_index(nb: S, i: int, k: int):
            return list_entry(nb.nbr, nb, i, k)

        @wp.func
        def boundary_ok(nb: S, l2: dtype):
            return True
    else:
        NRB = 1

        @wp.func
        def boundary_range(nb: S, i: int, ci: wp.vec3i, c: int):
            return wp.vec2i(0, nb.bnbr_count[i])

        @wp.func
        def boundary_index(nb: S, i: int, k: int):
            return list_entry(nb.bnbr, nb, i, k)

        @wp.func
        def boundary_ok(nb: S, l2: dtype):
            return True

    if bcells:

        @wp.func
        def boundary_near(nb: S, ci: wp.vec3i):
            near = False
            if in_grid(ci, nb):
                near = nb.b_near[cell_key(ci, nb)] != wp.uint8(0)
            return near
    else:

        @wp.func
        def boundary_near(nb: S, ci: wp.vec3i):
            return True

    funcs = dict(S=S, NR=NR, NRB=NRB, boundary_near=boundary_near, NC=NC, cell_span=cell_span, cell_coords=cell_coords, in_grid=in_grid,
                 cell_key=cell_key, cell_range=cell_range,
                 lost=lost,
                 query_cell=query_cell, fluid_range=fluid_range, fluid_index=fluid_index, fluid_ok=fluid_ok,
                 boundary_range=boundary_range, boundary_index=boundary_index, boundary_ok=boundary_ok)
    _FUNCS[key] = funcs
    return funcs


_CACHE: dict = {}


def make_neighbor_kernels(dtype, curve: str, table: bool = False, perm: bool = False, layout: str = "vec3",
                          sorted_lists: bool = False, cg: CodeGen | None = None, per_h: int = 1):
    """Kernels of the index pass, the step counter of the sort schedule, and the list builders."""
    cg = cg or CodeGen()
    key = (dtype, curve, table, perm, layout, sorted_lists, cg, per_h)
    if key in _CACHE:
        return _CACHE[key]
    vec3 = wp.types.vector(3, dtype)
    xvec, _, L = make_layout_funcs(dtype, layout)
    pos, load = L["pos"], L["load"]
    # the cell walk, whatever the storage
    F = make_nb_funcs(dtype, curve, table, perm, cells=True, rows=cg.row_ranges, per_h=per_h)
    S, cell_coords, in_grid, cell_key = F["S"], F["cell_coords"], F["in_grid"], F["cell_key"]
    lost, NC, cell_span = F["lost"], F["NC"], F["cell_span"]
    NONFINITE_X = Counters.NONFINITE_X

    def make_sort_tick():
        @cg.kernel
        def sort_tick(
            # In:
            every: int,
            # Out:
            state: wp.array(dtype=wp.int32),  # [0]: the step counter (the random curve's seed), advanced
            cond: wp.array(dtype=wp.int32),  # [0]: sort the data this step
        ):
            s = state[0]
            go = int(0)
            if s % every == 0:
                go = 1
            cond[0] = go
            state[0] = s + 1

        return sort_tick

    def make_assign(shuffle: bool):
        @cg.kernel
        def assign_cells(
            # State in:
            x: wp.array(dtype=xvec),
            n_active: wp.array(dtype=wp.int32),
            state: wp.array(dtype=wp.int32),  # [0]: the step counter (the random curve's seed)
            # Data in:
            nb: S,
            # Out:
            keys: wp.array(dtype=wp.int32),
            rank: wp.array(dtype=wp.int32),
            cell_count: wp.array(dtype=wp.int32),
            flags: wp.array(dtype=wp.int32),  # Counters.NONFINITE_X: a non-finite position seen
        ):
            i = wp.tid()
            k = nb.n_keys
            if i < n_active[0]:
                p = pos(x[i])
                if wp.isfinite(p):
                    c = cell_coords(p, nb)
                    if in_grid(c, nb):
                        if wp.static(shuffle):
                            # the random curve: a random bucket, so the gather shuffles the data
                            rs = wp.rand_init(state[0], i)
                            k = wp.randi(rs, 0, nb.n_keys)
                        else:
                            k = cell_key(c, nb)
                else:
                    flags[NONFINITE_X] = 1
            keys[i] = k
            rank[i] = wp.atomic_add(cell_count, k, 1)

        return assign_cells

    def make_scatter_perm():
        @cg.kernel
        def scatter_perm(
            # Data in:
            keys: wp.array(dtype=wp.int32),
            rank: wp.array(dtype=wp.int32),
            cell_start: wp.array(dtype=wp.int32),
            # In:
            n_keys: int,
            # Out:
            perm: wp.array(dtype=wp.int32),
            n_active: wp.array(dtype=wp.int32),
        ):
            i = wp.tid()
            perm[cell_start[keys[i]] + rank[i]] = i
            if i == 0:
                n_active[1] = cell_start[n_keys]  # particles inside the domain

        return scatter_perm

    def make_build(fluid: bool):
        src_t = xvec if fluid else vec3
        use_perm = perm and fluid

        if fluid:

            @wp.func
            def src_at(a: wp.array(dtype=src_t), j: int):
                return pos(load(a, j))
        else:

            @wp.func
            def src_at(a: wp.array(dtype=src_t), j: int):
                return a[j]

        @cg.kernel
        def build_lists(
            # State in: the query points
            x: wp.array(dtype=xvec),
            n_active: wp.array(dtype=wp.int32),
            # Data in: the points searched (cell c holds src[(perm)[start[c] : start[c] + count[c]]])
            nb: S,
            src: wp.array(dtype=src_t),
            cell_start: wp.array(dtype=wp.int32),
            cell_count: wp.array(dtype=wp.int32),
            after: wp.array(dtype=wp.int32),  # shared: write after this many entries (the fluid count); else unused
            # In:
            exclude_self: int,
            max_nbr: int,  # slots of the list (the fluid and boundary neighbours together when shared)
            shared: int,
            # Out:
            nbr: wp.array2d(dtype=wp.int32),
            nbr_count: wp.array(dtype=wp.int32),
            overflow: wp.array(dtype=wp.int32),  # largest count seen beyond capacity
        ):
            i = wp.tid()
            if i >= n_active[0]:
                return
            n0 = int(0)
            if shared != 0:
                n0 = after[i]
            n = int(n0)
            if not lost(nb, i):
                p = pos(x[i])
                ci = cell_coords(p, nb)
                for c in range(NC):
                    r = cell_span(c, ci, cell_start, cell_count, nb)
                    for k in range(r[0], r[1]):
                        j = k
                        if wp.static(use_perm):
                            j = nb.perm[k]
                        if exclude_self == 0 or j != i:
                            d = p - src_at(src, j)
                            if wp.dot(d, d) < nb.h2:
                                if n < max_nbr:
                                    set_entry(nbr, n, i, j)  # (nbr[n, i] = j: see raw_gathers)
                                n += 1
            if n > max_nbr:
                wp.atomic_max(overflow, 0, n)
                n = max_nbr
            if wp.static(sorted_lists):
                # insertion sort by neighbour index (lists are short: ~30–60 entries)
                for a in range(n0 + 1, n):
                    val = nbr[a, i]
                    b = int(a - 1)
                    moving = int(1)
                    while moving == 1:
                        if b < n0:
                            moving = 0
                        else:
                            u = nbr[b, i]
                            if u > val:
                                nbr[b + 1, i] = u
                                b -= 1
                            else:
                                moving = 0
                    nbr[b + 1, i] = val
            nbr_count[i] = n - n0

        return build_lists

    # each built at its first lookup: no sort schedule's tick without sort_every > 1, no shuffle without the random curve
    kernels = BuiltOnUse(sort_tick=make_sort_tick, assign_cells=lambda: make_assign(False), assign_random=lambda: make_assign(True),
                         scatter_perm=make_scatter_perm, build_fluid=lambda: make_build(True), build_boundary=lambda: make_build(False))
    _CACHE[key] = kernels
    return kernels
