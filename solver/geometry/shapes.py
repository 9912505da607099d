"""Shapes a scene is made of: a box, a sphere, a cylinder, or a closed triangle mesh, with one interface."""

from __future__ import annotations

import math

import numpy as np

from .mesh import TriangleMesh, box_mesh
from .query import MeshQuery, inward_points, nearest_within, offset_points, relax_on_offset
from .sampling import OVERSAMPLE, SEED, poisson_surface, poisson_thin, random_surface_points

# A mesh's boundary sampling: a Poisson-disk set of this radius [spacings] (about 1.3 particles per d²), relaxed
# with neighbours nearer than RELAX_RADIUS pushing each other apart, RELAX_ITERATIONS times. On an R = 3.75 d
# icosphere the density the boundary lends the first fluid layer then varies by ±6 % (the Fibonacci sphere's
# by ±15 %, an unrelaxed Poisson set's by -40 %, holes the fluid leaks through): docs/scenes.md.
MESH_SAMPLE_RADIUS = 0.65
RELAX_RADIUS = 1.1
RELAX_ITERATIONS = 20


def lattice_axes(lo, hi, spacing: float, origin, whole_cells: bool = False) -> list[np.ndarray]:
    """The coordinates origin + (i + ½)·d in [lo, hi] of each axis: their centre inside, or (whole_cells) their whole
    cell; all three empty when one is."""
    lo, hi, o = (np.asarray(a, dtype=np.float64) for a in (lo, hi, origin))
    if whole_cells:
        a = np.ceil((lo - o) / spacing - 1e-4).astype(np.int64)
        b = np.floor((hi - o) / spacing + 1e-4).astype(np.int64) - 1
    else:
        a = np.ceil((lo - o) / spacing - 0.5).astype(np.int64)
        b = np.floor((hi - o) / spacing - 0.5).astype(np.int64)
    if np.any(b < a):
        return [np.zeros(0)] * 3
    return [o[k] + (np.arange(a[k], b[k] + 1) + 0.5) * spacing for k in range(3)]


def lattice_points(lo, hi, spacing: float, origin, whole_cells: bool = False) -> np.ndarray:
    """Points origin + (i + ½)·d in [lo, hi] (`lattice_axes`), x slowest and z fastest."""
    axes = lattice_axes(lo, hi, spacing, origin, whole_cells)
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)


def fibonacci_sphere(center, radius: float, spacing: float) -> np.ndarray:
    """About one point per d² on the sphere (the golden-angle spiral)."""
    n = max(12, int(round(4.0 * math.pi * radius * radius / (spacing * spacing))))
    k = np.arange(n) + 0.5
    phi = np.arccos(1.0 - 2.0 * k / n)
    theta = math.pi * (1.0 + 5.0**0.5) * k
    pts = np.stack([np.cos(theta) * np.sin(phi), np.cos(phi), np.sin(theta) * np.sin(phi)], axis=1)
    return np.asarray(center, dtype=np.float64) + radius * pts


def ring_disk(rim: float, spacing: float) -> np.ndarray:
    """The disk inside a rim ring of this radius as concentric rings about a spacing apart, each staggered by half a
    step against the one outside it, down to one point at the centre; (n, 2). The rim ring itself is not included.
    Its widest gap is about a square lattice's, narrower than a sunflower disk's (docs/scenes.md, cylinder caps)."""
    rings = max(1, int(round(rim / spacing)))
    step = rim / rings
    out = []
    for j in range(1, rings + 1):
        r = rim - j * step
        n = max(1, int(round(2.0 * math.pi * r / spacing))) if j < rings else 1
        t = 2.0 * math.pi * (np.arange(n) + 0.5 * (j % 2)) / n
        out.append(np.stack([r * np.cos(t), r * np.sin(t)], axis=1))
    return np.concatenate(out)


class Shape:
    """Base: shapes answer volume, inside, surface distance, bounds, surface sampling, fill and a mesh."""

    analytic = True
    warnings: tuple[str, ...] = ()  # defects it was accepted with (a mesh's repair: warn)

    def volume(self) -> float:
        raise NotImplementedError

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def inside(self, points: np.ndarray, device: str = "cpu") -> np.ndarray:
        return self.signed_distance(points) < 0.0

    def surface_distance(self, points: np.ndarray, device: str = "cpu") -> np.ndarray:
        return np.abs(self.signed_distance(points))

    def inside_distance(self, points: np.ndarray, device: str = "cpu") -> tuple[np.ndarray, np.ndarray]:
        s = self.signed_distance(np.asarray(points, dtype=np.float64))
        return s < 0.0, np.abs(s)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def sample_surface(self, spacing: float, shift: float, device: str = "cpu") -> np.ndarray:
        """Boundary particles about `spacing` apart on the surface moved `shift` along the outward normal."""
        raise NotImplementedError

    def fill(self, spacing: float, origin, device: str = "cpu") -> np.ndarray:
        """The lattice points origin + (i + ½)·d inside the shape."""
        lo, hi = self.bounds()
        pts = lattice_points(lo, hi, spacing, origin)
        return pts[self.inside(pts, device)]

    def to_mesh(self) -> TriangleMesh:
        raise NotImplementedError


class Box(Shape):
    def __init__(self, lo, hi):
        self.lo, self.hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)

    def volume(self) -> float:
        return float(np.prod(self.hi - self.lo))

    def bounds(self):
        return self.lo.copy(), self.hi.copy()

    def inside_distance(self, points, device="cpu"):
        # the nearest face's distance, exact inside; the general formula only for the few points outside (the
        # lattice of a tank lies inside it, and this runs on every fluid particle at set-up)
        p = np.asarray(points, dtype=np.float64)
        # column by column: numpy reduces a 3-wide axis slowly
        x, y, z = (np.minimum(column - lo, hi - column) for column, lo, hi in zip(p.T, self.lo, self.hi))
        depth = np.minimum(np.minimum(x, y), z)
        inside = depth > 0.0
        outside = ~inside
        if outside.any():
            depth[outside] = np.abs(self.signed_distance(p[outside]))
        return inside, depth

    def signed_distance(self, points):
        c, half = 0.5 * (self.lo + self.hi), 0.5 * (self.hi - self.lo)
        q = np.abs(np.asarray(points, dtype=np.float64) - c) - half
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(1), 0.0)

    def sample_surface(self, spacing, shift, device="cpu"):
        # a surface lattice on the box grown by `shift` (the walls' sampling, spacing adjusted to fit each side)
        from ..boundary import sample_box_container

        return sample_box_container(self.lo - shift + 0.5 * spacing, self.hi + shift - 0.5 * spacing, spacing)

    def fill(self, spacing, origin, device="cpu"):
        # whole lattice cells inside the block, as the built-in scenes fill theirs
        return lattice_points(self.lo, self.hi, spacing, origin, whole_cells=True)

    def to_mesh(self):
        return box_mesh(self.lo, self.hi)


class Sphere(Shape):
    def __init__(self, center, radius: float):
        self.center, self.radius = np.asarray(center, dtype=np.float64), float(radius)

    def volume(self):
        return 4.0 / 3.0 * math.pi * self.radius**3

    def bounds(self):
        return self.center - self.radius, self.center + self.radius

    def signed_distance(self, points):
        return np.linalg.norm(np.asarray(points, dtype=np.float64) - self.center, axis=1) - self.radius

    def sample_surface(self, spacing, shift, device="cpu"):
        rb = self.radius + shift
        if rb <= 0:
            raise ValueError("sphere radius must exceed the boundary's inward shift (about half a spacing)")
        return fibonacci_sphere(self.center, rb, spacing)

    def to_mesh(self, subdivisions: int = 4):
        import trimesh

        m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=self.radius)
        return TriangleMesh(np.asarray(m.vertices) + self.center, np.asarray(m.faces, dtype=np.int64), "sphere")


AXES = {"x": 0, "y": 1, "z": 2}


class Cylinder(Shape):
    """A closed circular cylinder: centre, radius, height along one coordinate axis."""

    def __init__(self, center, radius: float, height: float, axis: str = "y"):
        self.center, self.radius, self.height = np.asarray(center, dtype=np.float64), float(radius), float(height)
        self.k = AXES[axis]
        self.others = [j for j in range(3) if j != self.k]

    def volume(self):
        return math.pi * self.radius**2 * self.height

    def bounds(self):
        ext = np.full(3, self.radius)
        ext[self.k] = 0.5 * self.height
        return self.center - ext, self.center + ext

    def signed_distance(self, points):
        p = np.asarray(points, dtype=np.float64) - self.center
        q = np.stack([np.linalg.norm(p[:, self.others], axis=1) - self.radius, np.abs(p[:, self.k]) - 0.5 * self.height], axis=1)
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(1), 0.0)

    def _frame(self, radial: np.ndarray, axial: np.ndarray) -> np.ndarray:
        out = np.empty((len(axial), 3))
        out[:, self.others[0]], out[:, self.others[1]] = radial[:, 0], radial[:, 1]
        out[:, self.k] = axial
        return self.center + out

    def sample_surface(self, spacing, shift, device="cpu"):
        rb, hb = self.radius + shift, self.height + 2.0 * shift
        if rb <= 0 or hb <= 0:
            raise ValueError("cylinder radius and half height must exceed the boundary's inward shift")
        # the side: rings about a spacing apart, the end rings on the rims; the caps: concentric rings inside the rims
        nt = max(6, int(round(2.0 * math.pi * rb / spacing)))
        nh = max(1, int(round(hb / spacing)))
        t = 2.0 * math.pi * (np.arange(nt) + 0.5 * (np.arange(nh + 1)[:, None] % 2)) / nt  # rings staggered by half a step
        z = np.broadcast_to(np.linspace(-0.5 * hb, 0.5 * hb, nh + 1)[:, None], t.shape)
        side = self._frame(rb * np.stack([np.cos(t.ravel()), np.sin(t.ravel())], 1), z.ravel())
        disk = ring_disk(rb, spacing)
        caps = [self._frame(disk, np.full(len(disk), s * 0.5 * hb)) for s in (-1.0, 1.0)]
        return np.concatenate([side, *caps])

    def to_mesh(self, sections: int = 96):
        import trimesh

        m = trimesh.creation.cylinder(radius=self.radius, height=self.height, sections=sections)
        v = np.asarray(m.vertices)[:, [0, 1, 2]]
        # trimesh's cylinder runs along z: rotate onto the axis, keeping the orientation (a cyclic permutation)
        perm = {2: [0, 1, 2], 0: [2, 0, 1], 1: [1, 2, 0]}[self.k]
        return TriangleMesh(v[:, perm] + self.center, np.asarray(m.faces, dtype=np.int64), "cylinder")


class MeshShape(Shape):
    """A closed, consistently oriented, non-self-intersecting triangle mesh (`TriangleMesh.checked()`), or one let
    through with its defects (`checked(repair="warn")`): the winding number's inside test and the offset-surface
    sampling need no closed surface (a hole lowers the winding number by the solid angle it is seen under over 4π),
    so a defect disturbs them near it."""

    analytic = False

    def __init__(self, mesh: TriangleMesh):
        self.mesh = mesh
        self._queries: dict[str, MeshQuery] = {}

    @property
    def warnings(self) -> tuple[str, ...]:
        return self.mesh.warnings

    def query(self, device: str) -> MeshQuery:
        if device not in self._queries:
            self._queries[device] = MeshQuery(self.mesh.vertices, self.mesh.faces, device)
        return self._queries[device]

    def volume(self):
        return self.mesh.signed_volume()

    def bounds(self):
        return self.mesh.bounds()

    def inside_distance(self, points, device="cpu"):
        return self.query(device).inside_distance(points)

    def inside(self, points, device="cpu"):
        return self.inside_distance(points, device)[0]

    def surface_distance(self, points, device="cpu"):
        return self.inside_distance(points, device)[1]

    def signed_distance(self, points, device="cpu"):
        inside, dist = self.inside_distance(points, device)
        return np.where(inside, -dist, dist)

    def sample_surface(self, spacing, shift, device="cpu"):
        r = MESH_SAMPLE_RADIUS * spacing
        if shift == 0.0:
            return poisson_surface(self.mesh.triangles, r)[0]
        # candidates spread about the surface and moved onto the offset surface (which is rounded at the edges
        # it moves away from), then thinned to a Poisson-disk set of it, then relaxed so no hole is much wider
        # than the spacing (a Poisson-disk set alone leaves holes the fluid leaks through)
        q = self.query(device)
        rng = np.random.default_rng(SEED)
        pts, _ = random_surface_points(self.mesh.triangles, OVERSAMPLE / (r * r), rng)
        spread = rng.normal(size=pts.shape)
        spread *= (1.5 * abs(shift) * rng.random(len(pts)) ** (1 / 3) / np.linalg.norm(spread, axis=1))[:, None]
        moved, _ = offset_points(q, pts + spread, shift)
        kept = moved[poisson_thin(moved, r)]
        kept = relax_on_offset(q, kept, shift, RELAX_RADIUS * spacing, RELAX_ITERATIONS)
        return np.concatenate([kept, self._thin_parts(q, kept, -shift, r)]) if shift < 0.0 else kept

    def _thin_parts(self, q: MeshQuery, kept: np.ndarray, depth: float, r: float) -> np.ndarray:
        """Particles for the parts thinner than twice `depth`, which the offset surface misses: on the mid-surface,
        where a Poisson-disk set of the surface has no particle within reach (the depth and one sample radius)."""
        pts, face = poisson_surface(self.mesh.triangles, r)
        reach = math.hypot(depth, r)
        bare = nearest_within(kept, pts, 2.0 * reach, q.device) >= reach
        if not bare.any():
            return np.zeros((0, 3))
        mid = inward_points(q, pts[bare], self.mesh.face_normals[face[bare]], depth)
        mid = mid[nearest_within(kept, mid, r, q.device) >= r]
        return mid[poisson_thin(mid, r)]

    def to_mesh(self):
        return self.mesh


class PointSet(Shape):
    """Fluid given particle by particle (a particle file's positions, moved): no lattice, no surface."""

    def __init__(self, points):
        self.points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        self.count = len(self.points)

    def volume(self) -> float:
        return 0.0  # not a volume: `count` is the particles it holds

    def bounds(self):
        return self.points.min(0), self.points.max(0)

    def inside(self, points, device="cpu"):
        """Which of `points` are points of this set (exactly)."""
        mine = {tuple(p) for p in self.points}
        return np.array([tuple(p) in mine for p in np.asarray(points, dtype=np.float64)], dtype=bool)

    def fill(self, spacing, origin, device="cpu"):
        return self.points.copy()

    def to_mesh(self):
        lo, hi = self.bounds()
        return box_mesh(lo, hi)
