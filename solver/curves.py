"""Cell index curves: how a grid cell (cx, cy, cz) maps to the key particles are sorted by.

Every curve has a Warp key function ``key(c: vec3i, cp: vec4i) -> int`` (``cp``: the curve's
parameters for the grid, from `curve_params`) and a NumPy twin (`keys_numpy`), so the static
boundary and the tests use exactly the device's keys.

- ``xyz``: row-major, x fastest; ``nx·ny·nz`` keys. ``random`` uses the xyz keys for its cells
  (what is random there is the order of the particle data, shuffled every step).
- ``morton``: bit interleaving (x, y, z at each level) on the grid padded to a power of two *per
  axis*; an axis whose bits are used up drops out of the interleave, so the keys fill
  ``2^(bx+by+bz)`` (at most 8× the cell count, in practice ~4×).
- ``hilbert``: Skilling's algorithm ("Programming the Hilbert curve", AIP Conf. Proc. 707, 2004:
  AxesToTranspose, then the transposed bits read out x-major), on the grid padded to a cube of
  side ``2^b``: ``8^b`` keys, consecutive keys are face-adjacent cells.
- ``curve_table=True`` (the paper's "Hilbert-storage"): the key is read from a per-cell table
  instead of computed; the table stores each cell's *rank* along the curve, which keeps the
  curve's order but compacts the keys to ``nx·ny·nz`` (no padding, so the cell arrays stay small).
"""


import numpy as np
import warp as wp

CURVE_NAMES = ("random", "xyz", "morton", "hilbert")
MAX_KEY_BITS = 30  # keys are int32; the sentinel is n_keys


def _bits(n: int) -> int:
    """Smallest b with 2^b ≥ n (at least 1)."""
    return max(1, int(n - 1).bit_length())


@wp.func
def xyz_key(c: wp.vec3i, cp: wp.vec4i):
    return c[0] + cp[0] * (c[1] + cp[1] * c[2])


@wp.func
def morton_key(c: wp.vec3i, cp: wp.vec4i):
    # cp = (bits x, bits y, bits z, max bits)
    key = int(0)
    pos = int(0)
    for level in range(cp[3]):
        if level < cp[0]:
            key = key | (((c[0] >> level) & 1) << pos)
            pos += 1
        if level < cp[1]:
            key = key | (((c[1] >> level) & 1) << pos)
            pos += 1
        if level < cp[2]:
            key = key | (((c[2] >> level) & 1) << pos)
            pos += 1
    return key


@wp.func
def hilbert_key(c: wp.vec3i, cp: wp.vec4i):
    # Skilling's AxesToTranspose for n = 3, b = cp[0] bits, then the transpose read out MSB first
    b = cp[0]
    x0 = int(c[0])
    x1 = int(c[1])
    x2 = int(c[2])
    m = int(1) << (b - 1)
    q = int(m)
    while q > 1:  # inverse undo
        p = q - 1
        if (x0 & q) != 0:
            x0 = x0 ^ p
        if (x1 & q) != 0:
            x0 = x0 ^ p
        else:
            t = (x0 ^ x1) & p
            x0 = x0 ^ t
            x1 = x1 ^ t
        if (x2 & q) != 0:
            x0 = x0 ^ p
        else:
            t = (x0 ^ x2) & p
            x0 = x0 ^ t
            x2 = x2 ^ t
        q = q >> 1
    x1 = x1 ^ x0  # Gray encode
    x2 = x2 ^ x1
    t2 = int(0)
    q = m
    while q > 1:
        if (x2 & q) != 0:
            t2 = t2 ^ (q - 1)
        q = q >> 1
    x0 = x0 ^ t2
    x1 = x1 ^ t2
    x2 = x2 ^ t2
    key = int(0)
    for k in range(b):
        s = b - 1 - k
        key = (key << 3) | (((x0 >> s) & 1) << 2) | (((x1 >> s) & 1) << 1) | ((x2 >> s) & 1)
    return key


KEY_FUNCS = {"random": xyz_key, "xyz": xyz_key, "morton": morton_key, "hilbert": hilbert_key}


def curve_params(curve: str, dims) -> tuple[tuple[int, int, int, int], int]:
    """(cp, number of raw keys) of a curve on a grid of `dims` cells."""
    nx, ny, nz = (int(d) for d in dims)
    if curve in ("xyz", "random"):
        return (nx, ny, nz, 0), nx * ny * nz
    if curve == "morton":
        b = (_bits(nx), _bits(ny), _bits(nz))
        total = sum(b)
        if total > MAX_KEY_BITS:
            raise ValueError(f"morton keys of a {nx}×{ny}×{nz} grid need {total} bits (> {MAX_KEY_BITS}): use curve_table")
        return (*b, max(b)), 1 << total
    if curve == "hilbert":
        b = _bits(max(nx, ny, nz))
        if 3 * b > MAX_KEY_BITS:
            raise ValueError(f"hilbert keys of a {nx}×{ny}×{nz} grid need {3 * b} bits (> {MAX_KEY_BITS}): use curve_table")
        return (b, 0, 0, 0), 1 << (3 * b)
    raise ValueError(f"unknown curve {curve!r}; known: {', '.join(CURVE_NAMES)}")


def keys_numpy(curve: str, c: np.ndarray, dims) -> np.ndarray:
    """Raw keys of integer cells ``c`` (…, 3) inside the grid: the NumPy twin of the Warp key functions."""
    c = np.asarray(c, dtype=np.int64)
    cp, _ = curve_params(curve, dims)
    x, y, z = c[..., 0], c[..., 1], c[..., 2]
    if curve in ("xyz", "random"):
        return x + cp[0] * (y + cp[1] * z)
    if curve == "morton":
        key = np.zeros_like(x)
        pos = 0
        for level in range(cp[3]):
            for axis, v in enumerate((x, y, z)):
                if level < cp[axis]:
                    key |= ((v >> level) & 1) << pos
                    pos += 1
        return key
    # hilbert (Skilling)
    b = cp[0]
    X = [x.copy(), y.copy(), z.copy()]
    m = 1 << (b - 1)
    q = m
    while q > 1:
        p = q - 1
        for i in range(3):
            hit = (X[i] & q) != 0
            t = (X[0] ^ X[i]) & p
            X[0] = np.where(hit, X[0] ^ p, X[0] ^ t)
            if i:
                X[i] = np.where(hit, X[i], X[i] ^ t)
        q >>= 1
    X[1] ^= X[0]
    X[2] ^= X[1]
    t = np.zeros_like(x)
    q = m
    while q > 1:
        t = np.where((X[2] & q) != 0, t ^ (q - 1), t)
        q >>= 1
    for i in range(3):
        X[i] ^= t
    key = np.zeros_like(x)
    for s in range(b - 1, -1, -1):
        key = (key << 3) | (((X[0] >> s) & 1) << 2) | (((X[1] >> s) & 1) << 1) | ((X[2] >> s) & 1)
    return key


def key_table(curve: str, dims) -> np.ndarray:
    """Per-cell table (indexed by the xyz cell index) of each cell's rank along the curve: int32, nx·ny·nz."""
    nx, ny, nz = (int(d) for d in dims)
    z, y, x = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    cells = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)  # xyz order: x fastest
    raw = keys_numpy(curve, cells, dims)
    rank = np.empty(len(raw), dtype=np.int32)
    rank[np.argsort(raw, kind="stable")] = np.arange(len(raw), dtype=np.int32)
    return rank
