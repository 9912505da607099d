"""The kernel's support radius h = s·d (`physics.support_ratio` s; the lab's and SPlisHSPlasH's s = 2) and what follows
from it at set-up: the fluid particle's mass, and the neighbour slots a particle needs (docs/algorithm.md, "Kernel support").
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .kernels import reference_w

DEFAULT_RATIO = 2.0
# the lattice mass ρ0 d³ is kept where the cubic lattice's kernel sum d³ Σ_k W is this close to 1: the density solve's
# default tolerance (params.density_threshold = 1e-4), so such a lattice starts at rest to what the solve resolves
LATTICE_SUM_TOLERANCE = 1e-4


@functools.cache
def lattice_kernel_sum(ratio: float) -> float:
    """d³ Σ_k W(x_k) over the cubic lattice of spacing d about one of its sites (itself included), at h = ratio·d."""
    n = max(3, math.ceil(ratio))  # at s = 2 the range the boundary's γ has always been computed on
    r = np.arange(-n, n + 1)
    X, Y, Z = np.meshgrid(r, r, r, indexing="ij")
    lattice = np.stack([X, Y, Z], -1).reshape(-1, 3).astype(np.float64)
    return float(reference_w(np.linalg.norm(lattice, axis=1), ratio).sum())


def lattice_mass_factor(ratio: float) -> float:
    """m / (ρ0 d³): 1 where the lattice sums to 1/d³ within LATTICE_SUM_TOLERANCE (s = 2: 1 − 2.8·10⁻⁵), else the
    factor that puts the lattice at exactly ρ0 (s = 2.5: d³ΣW = 0.99852, so m = 1.00148 ρ0 d³)."""
    s = lattice_kernel_sum(ratio)
    return 1.0 if abs(s - 1.0) < LATTICE_SUM_TOLERANCE else 1.0 / s


def boundary_layers(ratio: float) -> int:
    """The boundary's layers of particles, a spacing apart behind the first (half a spacing behind the surface): a fluid
    particle half a spacing in front of a flat wall sees layer k at (k + 1)·d, so L = ⌈s⌉ − 1 layers cover its support
    (s = 2: one, as the lab has always had; 2.5 and 3: two; 4: three)."""
    return max(1, math.ceil(ratio - 1e-9) - 1)


def min_divergence_neighbors(ratio: float) -> int:
    """SPlisHSPlasH's free-surface rule (a particle with fewer than 20 neighbours gets no divergence correction, at h = 2d)
    scaled with the support's volume, so that it keeps telling the same fraction of a full neighbourhood (20 of ~33)."""
    return 20 if ratio == DEFAULT_RATIO else int(round(20 * (ratio / DEFAULT_RATIO) ** 3))


def neighbour_slots(slots_at_default: int, ratio: float) -> int:
    """A list's slots at support ratio s, from its default at s = 2: scaled with the support's volume (s/2)³, up to a
    multiple of 8 (s = 2.5: 64 → 128, s = 3: 64 → 216)."""
    if ratio == DEFAULT_RATIO:
        return slots_at_default
    return int(8 * math.ceil(slots_at_default * (ratio / DEFAULT_RATIO) ** 3 / 8 - 1e-9))
