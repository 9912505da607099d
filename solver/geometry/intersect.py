"""Which triangles of two sets cross each other: a uniform-grid broad phase, then sign-based narrow tests.

Two triangles in different planes cross iff each has vertices strictly on both sides of the other's plane and
the two cuts (each triangle's chord on the planes' common line) overlap along a stretch of positive length;
that also sees crossings that pass exactly through an edge or a vertex. Touching (a vertex or an edge on the
other triangle) is not crossing: surfaces that only touch pass. Coplanar pairs are projected onto their plane
and, when asked for, count when their interiors overlap with positive area (six separating-edge tests).
"""

from __future__ import annotations

import numpy as np

from .errors import GeometryError

CHUNK = 200_000  # candidate pairs tested at once (memory: ~100 floats each)
# the bounds that keep a check's time and memory linear in its triangles whatever their shapes (docs/server.md)
MAX_TRIANGLES = 2_000_000  # in one check (a mesh against itself, or two solids' meshes together)
CELL_ENTRIES_PER_TRIANGLE, MIN_CELL_ENTRIES = 8, 1_000_000  # (triangle, cell) entries of the broad phase
CANDIDATES_PER_TRIANGLE, MIN_CANDIDATES = 64, 20_000_000  # (triangle, triangle) entries joined in shared cells


def _cells(lo: np.ndarray, hi: np.ndarray, origin: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """(triangle index, cell key) for every grid cell each triangle's box overlaps."""
    a = np.floor((lo - origin) / cell).astype(np.int64)
    b = np.floor((hi - origin) / cell).astype(np.int64)
    n = b - a + 1
    counts = n.prod(1)
    tri = np.repeat(np.arange(len(lo)), counts)
    # the k-th cell of a triangle's box, unravelled over its (nx, ny, nz)
    k = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    nt = n[tri]
    ix = a[tri, 0] + k % nt[:, 0]
    iy = a[tri, 1] + (k // nt[:, 0]) % nt[:, 1]
    iz = a[tri, 2] + k // (nt[:, 0] * nt[:, 1])
    return tri, _key(ix, iy, iz)


def _cell_count(lo: np.ndarray, hi: np.ndarray, origin: np.ndarray, cell: float) -> float:
    """How many entries `_cells` would list (a float: a huge count does not overflow)."""
    n = np.floor((hi - origin) / cell) - np.floor((lo - origin) / cell) + 1.0
    return float(n.prod(1).sum())


def _key(ix, iy, iz):
    return (ix * (1 << 21) + iy) * (1 << 21) + iz


JOIN_CHUNK = 2_000_000  # (triangle, triangle) entries joined at once


def candidate_pairs(A: np.ndarray, B: np.ndarray, same: bool = False, pad: float = 0.0) -> np.ndarray:
    """(k, 2) unique pairs (i in A, j in B) whose bounding boxes, grown by `pad`, overlap (with `same`, A is B:
    pairs i < j). The pad keeps faces that lie in one plane up to rounding (flat boxes) from missing each other."""
    alo, ahi, blo, bhi = A.min(1) - pad, A.max(1) + pad, B.min(1) - pad, B.max(1) + pad
    lo = np.minimum(alo.min(0), blo.min(0))
    hi = np.maximum(ahi.max(0), bhi.max(0))
    n_tri = len(A) + len(B)
    ext = np.concatenate([ahi - alo, bhi - blo]).max(1)
    # about a triangle per cell, but no finer than 1/128 of the scene so big triangles stay few cells
    cell = max(float(np.percentile(ext, 75)), float((hi - lo).max()) / 128.0, 1e-12)
    # long triangles among short ones would each list many cells: coarser cells until the entries are bounded
    budget = max(CELL_ENTRIES_PER_TRIANGLE * n_tri, MIN_CELL_ENTRIES)
    while _cell_count(alo, ahi, lo, cell) + _cell_count(blo, bhi, lo, cell) > budget:
        cell *= 2.0
    ta, ka = _cells(alo, ahi, lo, cell)
    tb, kb = _cells(blo, bhi, lo, cell)
    ob = np.argsort(kb, kind="stable")
    tb, kb = tb[ob], kb[ob]
    start = np.searchsorted(kb, ka, "left")
    cnt = np.searchsorted(kb, ka, "right") - start
    out = []
    csum = np.cumsum(cnt)
    joined = int(csum[-1]) if len(csum) else 0
    if joined > max(CANDIDATES_PER_TRIANGLE * n_tri, MIN_CANDIDATES):
        raise GeometryError(f"{n_tri:,} triangles lie too close together to check for crossings in bounded time "
                            f"({joined:,} candidate pairs): simplify the mesh or spread its faces out")
    first = 0
    while first < len(ta):  # entries of A in chunks whose joins stay near JOIN_CHUNK pairs
        done = int(csum[first - 1]) if first else 0
        last = max(int(np.searchsorted(csum, done + JOIN_CHUNK, "right")), first + 1)
        sl = slice(first, min(last, len(ta)))
        first = sl.stop
        c = cnt[sl]
        i = np.repeat(ta[sl], c)
        cell_key = np.repeat(ka[sl], c)
        j = tb[np.repeat(start[sl], c) + np.arange(c.sum()) - np.repeat(np.cumsum(c) - c, c)]
        keep = i < j if same else np.ones(len(i), dtype=bool)
        i, j, cell_key = i[keep], j[keep], cell_key[keep]
        # a pair is kept in one cell only: the one holding the lower corner of the two boxes' overlap
        corner = np.floor((np.maximum(alo[i], blo[j]) - lo) / cell).astype(np.int64)
        home = _key(corner[:, 0], corner[:, 1], corner[:, 2]) == cell_key
        i, j = i[home], j[home]
        overlap = np.all((alo[i] <= bhi[j]) & (blo[j] <= ahi[i]), axis=1)
        out.append(np.stack([i[overlap], j[overlap]], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 2), dtype=np.int64)


def _normals(T: np.ndarray) -> np.ndarray:
    """Unnormalised normals (twice the area): orientation volumes against them are _orient's."""
    return np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])


def _sides(T: np.ndarray, n: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(k, 3) orientation volumes of P's vertices against the planes of T (normals n)."""
    return np.einsum("pkj,pj->pk", P - T[:, :1], n)


def _straddles(s: np.ndarray) -> np.ndarray:
    return (s > 0).any(1) & (s < 0).any(1)


def _cut(T: np.ndarray, d: np.ndarray, s: np.ndarray, D: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) along D of the chord the other plane cuts from T (T straddles it): its vertices on the plane
    and its edges' crossing points, interpolated in the vertices' projections (projection is linear)."""
    q = np.einsum("pkj,pj->pk", T - ref[:, None], D)
    lo = np.where(s == 0, q, np.inf).min(1)
    hi = np.where(s == 0, q, -np.inf).max(1)
    for i in range(3):
        j = (i + 1) % 3
        cuts = s[:, i] * s[:, j] < 0
        w = d[:, i] / np.where(cuts, d[:, i] - d[:, j], 1.0)
        x = q[:, i] + (q[:, j] - q[:, i]) * w
        lo = np.minimum(lo, np.where(cuts, x, np.inf))
        hi = np.maximum(hi, np.where(cuts, x, -np.inf))
    return lo, hi


def _orient2(a, b, c):
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


def _coplanar_overlap(T1: np.ndarray, T2: np.ndarray, n: np.ndarray, eps2: float) -> np.ndarray:
    """Do coplanar triangles' interiors overlap with positive area? Projected on the plane's dominant axis; two
    convex polygons' interiors are disjoint iff an edge line of one has the other wholly on its outer side."""
    axis = np.argmax(np.abs(n), axis=1)
    keep = np.stack([(axis + 1) % 3, (axis + 2) % 3], axis=1)[:, None, :]
    ref = T1[:, :1]
    P1 = np.take_along_axis(T1 - ref, keep, axis=2)
    P2 = np.take_along_axis(T2 - ref, keep, axis=2)
    separated = np.zeros(len(T1), dtype=bool)
    for S, O in ((P1, P2), (P2, P1)):
        for e in range(3):
            a, b = S[:, e], S[:, (e + 1) % 3]
            inner = np.sign(_orient2(a, b, S[:, (e + 2) % 3]))
            out = np.ones(len(T1), dtype=bool)
            for k in range(3):
                out &= _orient2(a, b, O[:, k]) * inner <= eps2
            separated |= out
    return ~separated


def crossing(T1: np.ndarray, T2: np.ndarray, n1: np.ndarray, n2: np.ndarray, eps: float, tol: float,
             coplanar: bool = False) -> np.ndarray:
    """Which pairs (T1[k], T2[k]) cross (n1, n2 their _normals; eps for volumes, tol for lengths); with
    `coplanar`, coplanar pairs whose interiors overlap count too."""
    d1, d2 = _sides(T2, n2, T1), _sides(T1, n1, T2)  # T1's vertices against T2's plane, and T2's against T1's
    s1 = np.sign(d1) * (np.abs(d1) > eps)
    s2 = np.sign(d2) * (np.abs(d2) > eps)
    out = np.zeros(len(T1), dtype=bool)
    k = np.flatnonzero(_straddles(s1) & _straddles(s2))
    if len(k):
        D = np.cross(n1[k], n2[k])  # the direction of the planes' common line
        ref = T1[k, 0]
        lo1, hi1 = _cut(T1[k], d1[k], s1[k], D, ref)
        lo2, hi2 = _cut(T2[k], d2[k], s2[k], D, ref)
        out[k] = np.minimum(hi1, hi2) - np.maximum(lo1, lo2) > tol * np.linalg.norm(D, axis=1)
    if coplanar:
        k = np.flatnonzero(~s1.any(1) | ~s2.any(1))
        if len(k):
            n = np.where((~s2[k].any(1))[:, None], n1[k], n2[k])  # the plane the other triangle lies in
            out[k] = _coplanar_overlap(T1[k], T2[k], n, tol * tol)
    return out


def intersecting_pairs(A: np.ndarray, B: np.ndarray, faces: np.ndarray | None = None,
                       coplanar: bool = False) -> np.ndarray:
    """Pairs (i, j) of triangles A[i], B[j] that cross. With `faces` (A and B the same mesh), pairs
    i < j that share no vertex, so neighbours meeting at an edge or a corner are not reported. With
    `coplanar`, also pairs lying in one plane whose interiors overlap (between two solids that is touching)."""
    if len(A) + len(B) > MAX_TRIANGLES:
        raise GeometryError(f"{len(A) + len(B):,} triangles to check against each other, more than the {MAX_TRIANGLES:,} "
                            "this lab checks: simplify the mesh (fewer faces)")
    A, B = np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64)
    if len(A) == 0 or len(B) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    size = float(np.median(np.concatenate([A.max(1) - A.min(1), B.max(1) - B.min(1)]).max(1))) + 1e-300
    eps = 1e-9 * size**3  # orientation volumes below this are treated as zero (touching, not crossing)
    tol = 1e-9 * size  # the same for lengths; tol² for the projected areas of coplanar tests
    pairs = candidate_pairs(A, B, same=faces is not None, pad=tol)
    if faces is not None:
        fa, fb = faces[pairs[:, 0]], faces[pairs[:, 1]]
        shared = (fa[:, :, None] == fb[:, None, :]).any(axis=(1, 2))
        pairs = pairs[~shared]
    nA, nB = _normals(A), _normals(B)
    hits = []
    for k in range(0, len(pairs), CHUNK):
        i, j = pairs[k: k + CHUNK, 0], pairs[k: k + CHUNK, 1]
        hits.append(pairs[k: k + CHUNK][crossing(A[i], B[j], nA[i], nB[j], eps, tol, coplanar)])
    return np.concatenate(hits) if hits else np.zeros((0, 2), dtype=np.int64)
