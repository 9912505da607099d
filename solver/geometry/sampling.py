"""Even sampling of triangle surfaces: random candidates thinned to a Poisson-disk set.

The thinning is the parallel scheme of Bowers et al. (2010), vectorised over grid cells: cells of
side r/√3 hold at most one accepted sample; in each of 27 phases the cells (ix, iy, iz) ≡ phase
(mod 3) are ≥ 2 cells apart, so they accept candidates at once without conflict.
"""

from __future__ import annotations

import numpy as np

OVERSAMPLE = 8.0  # candidates per r² of area: enough for a maximal set (every spot within r of a sample)
SEED = 12345  # sampling is reproducible: a scene's boundary is the same every run


def random_surface_points(tris: np.ndarray, density: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """About `density` points per unit area, uniform over the triangles; (points, face index)."""
    a = tris[:, 1] - tris[:, 0]
    b = tris[:, 2] - tris[:, 0]
    area = 0.5 * np.linalg.norm(np.cross(a, b), axis=1)
    n = max(1, int(np.ceil(area.sum() * density)))
    face = rng.choice(len(tris), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1.0  # fold the unit square onto the triangle
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    return tris[face, 0] + u[:, None] * a[face] + v[:, None] * b[face], face


def _offsets() -> np.ndarray:
    r = np.arange(-2, 3)
    o = np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3)
    # cells whose nearest points are farther apart than r = √3 cells cannot conflict (the 8 far corners)
    return o[(np.abs(o) == 2).sum(1) < 3]


OFFSETS = _offsets()


def poisson_thin(points: np.ndarray, r: float, priority: np.ndarray | None = None) -> np.ndarray:
    """Indices of a subset with no two points closer than r, every dropped point within r of a kept one.

    Within a cell, candidates are tried in order of `priority` (lowest first), else in the given order."""
    n = len(points)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    c = r / np.sqrt(3.0)
    lo = points.min(0)
    ijk = np.floor((points - lo) / c).astype(np.int64) + 2  # two empty cells of margin on every side
    dims = ijk.max(0) + 3
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]
    order = np.lexsort((priority if priority is not None else np.arange(n), key))
    skey = key[order]
    ukey, start, count = np.unique(skey, return_index=True, return_counts=True)
    m = len(ukey)
    cijk = ijk[order[start]]
    phase = (cijk[:, 0] % 3) * 9 + (cijk[:, 1] % 3) * 3 + cijk[:, 2] % 3
    okey = (OFFSETS[:, 0] * dims[1] + OFFSETS[:, 1]) * dims[2] + OFFSETS[:, 2]
    accepted = np.full(m, -1, dtype=np.int64)
    by_phase = [np.flatnonzero(phase == p) for p in range(27)]
    for t in range(int(count.max())):
        for cells in by_phase:
            cells = cells[(accepted[cells] < 0) & (count[cells] > t)]
            if len(cells) == 0:
                continue
            cand = order[start[cells] + t]
            p = points[cand]
            ok = np.ones(len(cells), dtype=bool)
            for dk in okey:
                nk = ukey[cells] + dk
                idx = np.minimum(np.searchsorted(ukey, nk), m - 1)
                a = np.where(ukey[idx] == nk, accepted[idx], -1)
                near = a >= 0
                if near.any():
                    d2 = ((points[a[near]] - p[near]) ** 2).sum(1)
                    ok[np.flatnonzero(near)[d2 < r * r]] = False
            accepted[cells[ok]] = cand[ok]
    return np.sort(accepted[accepted >= 0])


def poisson_surface(tris: np.ndarray, r: float, seed: int = SEED) -> tuple[np.ndarray, np.ndarray]:
    """A Poisson-disk sampling of radius r of the triangles: (points, face index)."""
    pts, face = random_surface_points(tris, OVERSAMPLE / (r * r), np.random.default_rng(seed))
    keep = poisson_thin(pts, r)
    return pts[keep], face[keep]
