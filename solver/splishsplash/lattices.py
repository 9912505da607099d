"""The particles SPlisHSPlasH 2.19 puts in a fluid block (`SimulatorBase::createFluidBlocks`), for each `denseMode`.

Every lattice holds one particle per d³ (SPlisHSPlasH gives each the volume d³, mass ρ0 d³, as the lab does):
  0: cubic, spacing d;
  1: hexagonal layers in (x, y) (rows a apart in x, √3/2·a apart in y, odd rows shifted a/2 in x), the layers d apart
     in z, even rows shifted a/2 in z; a = d / (√3/2)^½;
  2: hexagonal close packing (ABAB…), layers √(2/3)·a apart in z, each a triangular lattice in (x, y) as mode 1's,
     odd layers shifted (a/2, a/(2√3)); a = 2^⅙·d (nearest neighbours a apart).
The lattice starts one spacing d in from the block's lower corner on every axis; the counts per axis, as SPlisHSPlasH
2.19 computes them (measured with its wheel on 60 blocks: benchmarks/peer_splishsplash_count.py --positions), are
round((L − a)/a) − 1 in x, round(L/(√3/2·a)) − 1 in y, and in z round((L − a)/d) − 1 (mode 1) or
round((L − s)/s) − 1 with s = √(2/3)·a (mode 2). Single precision throughout, as the pip wheel computes (its Real is
float); C++'s round takes halves away from zero. Its 2.16 source placed modes 1 and 2 differently (denser, with the
axes of mode 2 turned); docs/splishsplash.md.
"""

from __future__ import annotations

import numpy as np

F = np.float32


def _round(q) -> int:
    return int(np.floor(np.float64(q) + 0.5))  # C++ round: halves away from zero (q > 0 here)


def counts_and_shifts(mode: int, lo: np.ndarray, hi: np.ndarray, d: float) -> tuple[list[int], np.ndarray, F]:
    """(points per axis, the lattice's spacing per axis, a) of a block lo–hi (float32 arrays) at spacing d."""
    d32 = F(2.0) * F(d / 2.0)
    size = (hi - lo).astype(F)
    if mode == 0:
        return [_round(s / d32) - 1 for s in size], np.full(3, d32, dtype=F), d32
    half_root3 = np.sqrt(F(3.0)) / F(2.0)
    if mode == 1:
        a = F(d32 / np.sqrt(half_root3))
        shift = np.array([a, half_root3 * a, d32], dtype=F)
        n = [_round((size[0] - a) / shift[0]) - 1, _round(size[1] / shift[1]) - 1, _round((size[2] - a) / shift[2]) - 1]
    elif mode == 2:
        a = F(d32 * F(2.0 ** (1.0 / 6.0)))
        shift = np.array([a, half_root3 * a, np.sqrt(F(2.0) / F(3.0)) * a], dtype=F)
        n = [_round((size[0] - a) / shift[0]) - 1, _round(size[1] / shift[1]) - 1, _round((size[2] - shift[2]) / shift[2]) - 1]
    else:
        raise ValueError(f"denseMode {mode}: SPlisHSPlasH's modes are 0, 1 and 2")
    return n, shift, a


def dense_block(mode: int, lo: np.ndarray, hi: np.ndarray, d: float) -> np.ndarray:
    """The positions (n, 3) [m] of a block filled in denseMode 1 or 2; empty where SPlisHSPlasH leaves it out
    (fewer than two points on an axis)."""
    lo = np.asarray(lo, dtype=F)
    hi = np.asarray(hi, dtype=F)
    n, shift, a = counts_and_shifts(mode, lo, hi, d)
    if min(n) <= 1:
        return np.zeros((0, 3))
    start = lo + F(2.0) * F(d / 2.0)
    j, k, l = (g.reshape(-1) for g in np.meshgrid(*(np.arange(m) for m in n), indexing="ij"))
    pos = np.stack([j * shift[0], k * shift[1], l * shift[2]], axis=1).astype(F)
    off = np.zeros_like(pos)
    half = F(a / F(2.0))
    if mode == 1:
        off[:, 0] = np.where(k % 2 == 1, half, F(0.0))
        off[:, 2] = np.where(k % 2 == 0, half, F(0.0))
    else:
        off[:, 0] = np.where((k + l) % 2 == 1, half, F(0.0))
        off[:, 1] = np.where(l % 2 == 1, F(a / (F(2.0) * np.sqrt(F(3.0)))), F(0.0))
    return ((pos + start) + off).astype(np.float64)
