"""Uniform grid by counting sort, particle reordering along the cell curve, neighbour lists.

The grid's cell size is the support radius h, so every neighbour of a particle lies in the 27
cells around its own. Lists are stored *interleaved*: the k-th neighbour of particle i is at
``nbr[k * capacity + i]``, so that consecutive threads read consecutive words (the paper's layout).
Particles that leave the grid get the sentinel key ``n_keys`` and are moved to the end of the
arrays by the sort: ``n_active`` (a one-element device array) counts those still in the domain,
and every kernel ignores the tail.
"""


import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .curves import get_curve


@dataclass(frozen=True)
class Grid:
    origin: tuple[float, float, float]
    cell: float
    dims: tuple[int, int, int]
    n_keys: int
    curve: str

    @staticmethod
    def around(lo, hi, h: float, curve: str = "xyz", margin: float | None = None) -> "Grid":
        margin = h if margin is None else margin
        origin = tuple(float(v) - margin for v in lo)
        dims = tuple(int(math.ceil((float(b) - float(a) + 2 * margin) / h)) for a, b in zip(lo, hi))
        _, count = get_curve(curve)
        return Grid(origin, float(h), dims, count(*dims), curve)

    def cell_of(self, x: np.ndarray) -> np.ndarray:
        c = np.floor((np.asarray(x, dtype=np.float64) - np.asarray(self.origin)) / self.cell).astype(np.int64)
        return c

    def keys_numpy(self, x: np.ndarray) -> np.ndarray:
        """Host version of the key assignment (used for the static boundary); XYZ curve only."""
        if self.curve != "xyz":
            raise NotImplementedError("host keys exist for the xyz curve only")
        c = self.cell_of(x)
        nx, ny, nz = self.dims
        inside = np.all((c >= 0) & (c < np.array(self.dims)), axis=1)
        key = c[:, 0] + nx * (c[:, 1] + ny * c[:, 2])
        return np.where(inside, key, self.n_keys)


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


_CACHE: dict = {}


def make_neighbor_kernels(dtype, curve: str):
    key = (dtype, curve)
    if key in _CACHE:
        return _CACHE[key]
    vec3 = wp.types.vector(3, dtype)
    cell_key, _ = get_curve(curve)

    @wp.func
    def cell_coords(p: vec3, origin: vec3, inv_cell: dtype):
        q = (p - origin) * inv_cell
        return wp.vec3i(int(wp.floor(q[0])), int(wp.floor(q[1])), int(wp.floor(q[2])))

    @wp.kernel(module="unique")
    def assign_cells(
        # Data in:
        x: wp.array(dtype=vec3),
        n_active: wp.array(dtype=wp.int32),
        origin: vec3,
        inv_cell: dtype,
        nx: int,
        ny: int,
        nz: int,
        n_keys: int,
        # Data out:
        keys: wp.array(dtype=wp.int32),
        rank: wp.array(dtype=wp.int32),
        cell_count: wp.array(dtype=wp.int32),
        flags: wp.array(dtype=wp.int32),  # [0]: non-finite position seen
    ):
        i = wp.tid()
        k = n_keys
        if i < n_active[0]:
            p = x[i]
            if wp.isfinite(p):
                c = cell_coords(p, origin, inv_cell)
                if c[0] >= 0 and c[0] < nx and c[1] >= 0 and c[1] < ny and c[2] >= 0 and c[2] < nz:
                    k = cell_key(c[0], c[1], c[2], nx, ny, nz)
            else:
                flags[0] = 1
        keys[i] = k
        rank[i] = wp.atomic_add(cell_count, k, 1)

    @wp.kernel(module="unique")
    def scatter_index(
        keys: wp.array(dtype=wp.int32),
        rank: wp.array(dtype=wp.int32),
        cell_start: wp.array(dtype=wp.int32),
        n_keys: int,
        # Data out:
        dest: wp.array(dtype=wp.int32),
        n_active: wp.array(dtype=wp.int32),
    ):
        i = wp.tid()
        dest[i] = cell_start[keys[i]] + rank[i]
        if i == 0:
            n_active[0] = cell_start[n_keys]

    @wp.kernel(module="unique")
    def build_lists(
        # Query points:
        x: wp.array(dtype=vec3),
        n_active: wp.array(dtype=wp.int32),
        capacity: int,
        # Points searched (sorted by cell: cell c holds src[start[c] : start[c] + count[c]]):
        src: wp.array(dtype=vec3),
        cell_start: wp.array(dtype=wp.int32),
        cell_count: wp.array(dtype=wp.int32),
        origin: vec3,
        inv_cell: dtype,
        nx: int,
        ny: int,
        nz: int,
        h2: dtype,
        exclude_self: int,
        max_nbr: int,
        # Data out:
        nbr: wp.array(dtype=wp.int32),
        nbr_count: wp.array(dtype=wp.int32),
        overflow: wp.array(dtype=wp.int32),  # largest count seen beyond capacity
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        p = x[i]
        c = cell_coords(p, origin, inv_cell)
        n = int(0)
        for dz in range(-1, 2):
            z = c[2] + dz
            if z >= 0 and z < nz:
                for dy in range(-1, 2):
                    y = c[1] + dy
                    if y >= 0 and y < ny:
                        for dx in range(-1, 2):
                            xx = c[0] + dx
                            if xx >= 0 and xx < nx:
                                k = cell_key(xx, y, z, nx, ny, nz)
                                s = cell_start[k]
                                e = s + cell_count[k]
                                for j in range(s, e):
                                    if exclude_self == 0 or j != i:
                                        d = p - src[j]
                                        if wp.dot(d, d) < h2:
                                            if n < max_nbr:
                                                nbr[n * capacity + i] = j
                                            n += 1
        if n > max_nbr:
            wp.atomic_max(overflow, 0, n)
            n = max_nbr
        nbr_count[i] = n

    kernels = dict(assign_cells=assign_cells, scatter_index=scatter_index, build_lists=build_lists)
    _CACHE[key] = kernels
    return kernels
