"""The kernel's support radius h = s·d (`physics.support_ratio` s; the lab's and SPlisHSPlasH's s = 2), its shape
(`physics.kernel`), and what follows from them at set-up: the fluid particle's mass, the boundary's layers, and the
neighbour slots a particle needs (docs/algorithm.md, "Kernel support").
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .kernels import CUBIC, reference_w

DEFAULT_RATIO = 2.0
# the lattice mass ρ0 d³ is kept where the cubic lattice's kernel sum d³ Σ_k W is this close to 1: the density solve's
# default tolerance (params.density_threshold = 1e-4), so such a lattice starts at rest to what the solve resolves
LATTICE_SUM_TOLERANCE = 1e-4


@functools.cache
def lattice_kernel_sum(ratio: float, kernel: str = CUBIC) -> float:
    """d³ Σ_k W(x_k) over the cubic lattice of spacing d about one of its sites (itself included), at h = ratio·d."""
    n = max(3, math.ceil(ratio))  # at s = 2 the range the boundary's γ has always been computed on
    r = np.arange(-n, n + 1)
    X, Y, Z = np.meshgrid(r, r, r, indexing="ij")
    lattice = np.stack([X, Y, Z], -1).reshape(-1, 3).astype(np.float64)
    return float(reference_w(np.linalg.norm(lattice, axis=1), ratio, kernel).sum())


def lattice_mass_factor(ratio: float, kernel: str = CUBIC) -> float:
    """m / (ρ0 d³): 1 where the lattice sums to 1/d³ within LATTICE_SUM_TOLERANCE (s = 2: 1 − 2.8·10⁻⁵), else the
    factor that puts the lattice at exactly ρ0 (s = 2.5: d³ΣW = 0.99852, so m = 1.00148 ρ0 d³)."""
    s = lattice_kernel_sum(ratio, kernel)
    return 1.0 if abs(s - 1.0) < LATTICE_SUM_TOLERANCE else 1.0 / s


def boundary_layers(ratio: float) -> int:
    """The boundary's layers of particles, a spacing apart behind the first (half a spacing behind the surface): a fluid
    particle half a spacing in front of a flat wall sees layer k at (k + 1)·d, so L = ⌈s⌉ − 1 layers cover its support
    (s = 2: one, as the lab has always had; 2.5 and 3: two; 4: three)."""
    return max(1, math.ceil(ratio - 1e-9) - 1)


def min_divergence_neighbors(ratio: float) -> int:
    """SPlisHSPlasH's free-surface rule (a particle with fewer than 20 neighbours gets no divergence correction, at h = 2d)
    scaled with the support's volume, so that it keeps telling the same fraction of a full neighbourhood (20 of ~33)."""
    return int(round(20 * (ratio / DEFAULT_RATIO) ** 3))


def neighbour_slots(slots_at_default: int, ratio: float) -> int:
    """A list's slots at support ratio s, from its default at s = 2: scaled with the support's volume (s/2)³, up to a
    multiple of 8 (s = 2: the defaults 64 and 48 themselves; 2.5: 64 → 128; 3: 64 → 216)."""
    return int(8 * math.ceil(slots_at_default * (ratio / DEFAULT_RATIO) ** 3 / 8 - 1e-9))


@dataclass(frozen=True)
class Support:
    """The kernel a scene's boundary is built for: `physics.support_ratio` and `physics.kernel`."""

    ratio: float = DEFAULT_RATIO
    kernel: str = CUBIC

    @staticmethod
    def of(physics) -> Support:
        return Support(float(physics.support_ratio), physics.kernel)

    def mass_factor(self) -> float:
        return lattice_mass_factor(self.ratio, self.kernel)

    def layers(self) -> int:
        return boundary_layers(self.ratio)

    def gamma(self, layers: int) -> float:
        from .boundary import wall_gamma

        return wall_gamma(self.ratio, layers, self.kernel)
