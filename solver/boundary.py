"""Akinci et al. (2012) boundary particles: sampling of boxes and spheres, and their volumes.

Placement: one layer of particles half a spacing *behind* the nominal surface (outside a
container's walls, inside a sphere's surface), so the fluid's effective surface is the nominal
one and a sphere of radius R displaces the volume of radius R (the paper places the sphere's
particles "tangent to the surface on the inside"; SPlisHSPlasH's on-surface sampling makes a
0.5 m sphere feel the buoyancy of one about half a spacing larger). On a sphere, half a spacing
leaves the fluid acting on one ~0.066 d smaller, so scenes place its particles `offset` spacings
further out (`ImmersedSphere.shell_offset`, derived in docs/solver.md).

Volumes: V_b = γ / Σ_k W_bk over the particles k of the same solid. Akinci's form has γ = 1; with
one layer that over-counts the wall: fluid on a regular grid one spacing from a flat wall starts
6.4 % over-dense (SPlisHSPlasH measured 5.6 %) and the first step throws particles. γ is set so
that the first fluid layer against a flat wall is exactly at rest density (`WALL_GAMMA`, computed
from lattice sums below; it does not depend on the spacing, only on h/d: `wall_gamma`).
"""


import functools
import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .kernels import reference_w


@functools.cache
def wall_gamma(ratio: float = 2.0, layers: int = 1) -> float:
    """γ at support radius h = ratio·d for a wall of `layers` layers a spacing apart (the lattice in units of d; each
    layer's V_b from the kernel sum over all of them, as `boundary_volumes` takes it; `solver.support`)."""
    d, h = 1.0, float(ratio)
    r = np.arange(-max(3, math.ceil(h)), max(3, math.ceil(h)) + 1)
    X, Y, Z = np.meshgrid(r, r, r, indexing="ij")
    lattice = np.stack([X, Y, Z], -1).reshape(-1, 3).astype(np.float64)
    mass = 1.0 / reference_w(np.linalg.norm(lattice, axis=1), h).sum()  # unit density lattice
    half = lattice[lattice[:, 1] >= 0]
    rho_fluid = mass * reference_w(np.linalg.norm(half, axis=1), h).sum()
    plane = lattice[lattice[:, 1] == 0]
    if layers == 1:
        volume = 1.0 / reference_w(np.linalg.norm(plane, axis=1), h).sum()
        rho_wall = volume * reference_w(np.linalg.norm(plane - np.array([0.0, d, 0.0]), axis=1), h).sum()
    else:  # layer k at y = −k (the fluid's first layer at y = 1)
        wall = np.concatenate([plane - np.array([0.0, k * d, 0.0]) for k in range(layers)])
        rho_wall = 0.0
        for k in range(layers):
            at = np.array([0.0, -k * d, 0.0])
            volume = 1.0 / reference_w(np.linalg.norm(wall - at, axis=1), h).sum()
            rho_wall += volume * reference_w(np.linalg.norm(plane - np.array([0.0, (k + 1) * d, 0.0]), axis=1), h).sum()
    return float((1.0 - rho_fluid) / rho_wall)


WALL_GAMMA = wall_gamma(2.0)


@dataclass
class Solid:
    name: str
    kind: str  # the container's "box" or "mesh"; a solid's "box", "sphere", "cylinder" or "mesh"
    points: np.ndarray  # (n, 3) float64
    probed: bool  # force and torque on it are measured
    center: tuple[float, float, float] | None = None  # a sphere's centre; any solid's: the point torques are taken about
    radius: float | None = None
    volumes: np.ndarray | None = None  # known per-particle volumes (lattice walls); else Akinci's
    volume: float | None = None  # the closed volume of a solid [m³]
    shape: object | None = None  # its `solver.geometry` shape (the viewer draws its mesh)
    motion: object | None = None  # its prescribed path (`body_spec.Motion`), if it moves on one
    body: object | None = None  # its `body_spec.BodySpec`, if the fluid moves it
    depth: float | None = None  # how far its (first layer of) particles stand behind its surface [m]
    layers: int = 1  # layers of particles a spacing apart (more than one where the support is wider than 2d: solver/support.py)

    def displaced_volume(self) -> float | None:
        if self.volume is not None:
            return self.volume
        return 4.0 / 3.0 * math.pi * self.radius**3 if self.kind == "sphere" else None


def sample_box_container(lo, hi, spacing: float) -> np.ndarray:
    """Surface lattice of the box grown by half a spacing on every side (no duplicate points)."""
    lo = np.asarray(lo, dtype=np.float64) - 0.5 * spacing
    hi = np.asarray(hi, dtype=np.float64) + 0.5 * spacing
    n = np.maximum(1, np.round((hi - lo) / spacing).astype(int))
    axes = [np.linspace(lo[k], hi[k], n[k] + 1) for k in range(3)]
    pts = []
    for k in range(3):
        a, b = [j for j in range(3) if j != k]
        # the two faces normal to k; faces normal to a lower axis already hold the shared edges
        ua = axes[a] if a > k else axes[a][1:-1]
        ub = axes[b] if b > k else axes[b][1:-1]
        A, B = np.meshgrid(ua, ub, indexing="ij")
        for v in (lo[k], hi[k]):
            p = np.empty((A.size, 3))
            p[:, k] = v
            p[:, a] = A.ravel()
            p[:, b] = B.ravel()
            pts.append(p)
    return np.concatenate(pts)


def box_cell_volume(lo, hi, spacing: float) -> float:
    """Volume of one cell of the container's surface lattice (the spacing adjusted to fit the box)."""
    size = np.asarray(hi, dtype=np.float64) - np.asarray(lo, dtype=np.float64) + spacing
    n = np.maximum(1, np.round(size / spacing))
    return float(np.prod(size / n))


def sample_sphere(center, radius: float, spacing: float, offset: float = 0.0) -> np.ndarray:
    """Fibonacci lattice on the sphere of radius R − (½ − offset)·d, about one point per d² of area."""
    rb = radius - (0.5 - offset) * spacing
    if rb <= 0:
        raise ValueError("sphere radius must exceed half the particle spacing")
    n = max(12, int(round(4.0 * math.pi * rb * rb / (spacing * spacing))))
    k = np.arange(n) + 0.5
    phi = np.arccos(1.0 - 2.0 * k / n)
    theta = math.pi * (1.0 + 5.0**0.5) * k
    pts = np.stack([np.cos(theta) * np.sin(phi), np.cos(phi), np.sin(theta) * np.sin(phi)], axis=1)
    return np.asarray(center, dtype=np.float64) + rb * pts


@wp.kernel
def _kernel_sum(
    # In:
    x: wp.array(dtype=wp.vec3d),
    grid: wp.uint64,
    h: float,
    # Out:
    out: wp.array(dtype=wp.float64),
):
    i = wp.tid()
    p = x[i]
    pf = wp.vec3(float(p[0]), float(p[1]), float(p[2]))
    s = wp.float64(0.0)
    hd = wp.float64(h)
    sig = wp.float64(8.0) / (wp.float64(3.141592653589793) * hd * hd * hd)
    for j in wp.hash_grid_query(grid, pf, h):
        q = wp.length(p - x[j]) / hd
        if q <= wp.float64(0.5):
            s += sig * (wp.float64(6.0) * q * q * q - wp.float64(6.0) * q * q + wp.float64(1.0))
        elif q <= wp.float64(1.0):
            f = wp.float64(1.0) - q
            s += sig * wp.float64(2.0) * f * f * f
    out[i] = s


def kernel_sums(points: np.ndarray, h: float, device) -> np.ndarray:
    """Σ_k W(x_i − x_k) over the same point set (self included), in float64."""
    n = len(points)
    x = wp.array(points, dtype=wp.vec3d, device=device)
    xf = wp.array(points.astype(np.float32), dtype=wp.vec3, device=device)
    dims = np.clip(np.ceil((points.max(0) - points.min(0)) / h).astype(int) + 1, 1, 256)
    grid = wp.HashGrid(int(dims[0]), int(dims[1]), int(dims[2]), device=device)
    grid.build(xf, h)
    out = wp.zeros(n, dtype=wp.float64, device=device)
    wp.launch(_kernel_sum, n, inputs=[x, grid.id, float(h) * (1.0 + 1e-6), out], device=device)
    return out.numpy()


def boundary_volumes(solids: list[Solid], h: float, device, ratio: float = 2.0) -> np.ndarray:
    """Per-point V_b, concatenated in the order of `solids`: the solid's own volumes where known,
    else the γ-corrected Akinci volume (γ: `wall_gamma` of the run's h/d and the solid's layers)."""
    return np.concatenate([s.volumes if s.volumes is not None else wall_gamma(ratio, s.layers) / kernel_sums(s.points, h, device)
                           for s in solids])
