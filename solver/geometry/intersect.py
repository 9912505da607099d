"""Which triangles of two sets cross each other: a uniform-grid broad phase, then exact-sign narrow tests.

Two triangles in general position intersect iff an edge of one passes through the other, so the
narrow phase is six segment–triangle tests on orientation signs. Contacts (a vertex or an edge on
the other triangle, coplanar overlap) are not crossings: surfaces that only touch pass.
"""

from __future__ import annotations

import numpy as np

CHUNK = 200_000  # candidate pairs tested at once (memory: ~100 floats each)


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


def _key(ix, iy, iz):
    return (ix * (1 << 21) + iy) * (1 << 21) + iz


JOIN_CHUNK = 2_000_000  # (triangle, triangle) entries joined at once


def candidate_pairs(A: np.ndarray, B: np.ndarray, same: bool = False) -> np.ndarray:
    """(k, 2) unique pairs (i in A, j in B) whose bounding boxes overlap (with `same`, A is B: pairs i < j)."""
    alo, ahi, blo, bhi = A.min(1), A.max(1), B.min(1), B.max(1)
    lo = np.minimum(alo.min(0), blo.min(0))
    hi = np.maximum(ahi.max(0), bhi.max(0))
    ext = np.concatenate([ahi - alo, bhi - blo]).max(1)
    # about a triangle per cell, but no finer than 1/128 of the scene so big triangles stay few cells
    cell = max(float(np.percentile(ext, 75)), float((hi - lo).max()) / 128.0, 1e-12)
    ta, ka = _cells(alo, ahi, lo, cell)
    tb, kb = _cells(blo, bhi, lo, cell)
    ob = np.argsort(kb, kind="stable")
    tb, kb = tb[ob], kb[ob]
    start = np.searchsorted(kb, ka, "left")
    cnt = np.searchsorted(kb, ka, "right") - start
    out = []
    csum = np.cumsum(cnt)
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


def _orient(a, b, c, d):
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a))


def _segment_crosses(p, q, t, eps):
    """Does segment pq pass through the interior of triangle t (strictly, beyond eps)?"""
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    sp, sq = _orient(a, b, c, p), _orient(a, b, c, q)
    straddle = ((sp > eps) & (sq < -eps)) | ((sp < -eps) & (sq > eps))
    o1, o2, o3 = _orient(p, q, a, b), _orient(p, q, b, c), _orient(p, q, c, a)
    inside = ((o1 > eps) & (o2 > eps) & (o3 > eps)) | ((o1 < -eps) & (o2 < -eps) & (o3 < -eps))
    return straddle & inside


def crossing(T1: np.ndarray, T2: np.ndarray, eps: float) -> np.ndarray:
    out = np.zeros(len(T1), dtype=bool)
    for s, t in ((T1, T2), (T2, T1)):
        for e in range(3):
            out |= _segment_crosses(s[:, e], s[:, (e + 1) % 3], t, eps)
    return out


def intersecting_pairs(A: np.ndarray, B: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
    """Pairs (i, j) of triangles A[i], B[j] that cross. With `faces` (A and B the same mesh), pairs
    i < j that share no vertex, so neighbours meeting at an edge or a corner are not reported."""
    A, B = np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64)
    if len(A) == 0 or len(B) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    pairs = candidate_pairs(A, B, same=faces is not None)
    if faces is not None:
        fa, fb = faces[pairs[:, 0]], faces[pairs[:, 1]]
        shared = (fa[:, :, None] == fb[:, None, :]).any(axis=(1, 2))
        pairs = pairs[~shared]
    size = float(np.median(np.concatenate([A.max(1) - A.min(1), B.max(1) - B.min(1)]).max(1))) + 1e-300
    eps = 1e-9 * size**3  # orientation volumes below this are treated as zero (touching, not crossing)
    hits = [pairs[k: k + CHUNK][crossing(A[pairs[k: k + CHUNK, 0]], B[pairs[k: k + CHUNK, 1]], eps)]
            for k in range(0, len(pairs), CHUNK)]
    return np.concatenate(hits) if hits else np.zeros((0, 2), dtype=np.int64)
