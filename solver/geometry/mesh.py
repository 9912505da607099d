"""Closed triangle meshes: reading (OBJ, STL, … through trimesh), the checks a boundary needs, volume."""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from .errors import GeometryError
from .intersect import intersecting_pairs


@dataclass(frozen=True, eq=False)
class TriangleMesh:
    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64, counter-clockwise seen from outside once `checked()`
    name: str = "mesh"

    @property
    def triangles(self) -> np.ndarray:
        return self.vertices[self.faces]

    @cached_property
    def face_normals(self) -> np.ndarray:
        t = self.triangles
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)

    @cached_property
    def face_areas(self) -> np.ndarray:
        t = self.triangles
        return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)

    def area(self) -> float:
        return float(self.face_areas.sum())

    def signed_volume(self) -> float:
        """Σ over faces of the signed tetrahedron volume to the origin: positive for outward normals."""
        t = self.triangles - self.vertices.mean(0)  # about the centroid, for fewer cancelling digits
        return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices.min(0), self.vertices.max(0)

    def _edge_uses(self) -> tuple[np.ndarray, np.ndarray]:
        """(count of faces on each undirected edge, count of each directed edge), per undirected edge."""
        e = self.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        und = np.sort(e, axis=1)
        _, inv, cnt = np.unique(und, axis=0, return_inverse=True, return_counts=True)
        forward = (e[:, 0] < e[:, 1]).astype(np.int64)
        fwd = np.bincount(inv.ravel(), weights=forward, minlength=len(cnt)).astype(np.int64)
        return cnt, fwd

    def open_edges(self) -> int:
        """Edges not shared by exactly two faces (boundary or non-manifold edges): 0 for a closed surface."""
        cnt, _ = self._edge_uses()
        return int((cnt != 2).sum())

    def misoriented_edges(self) -> int:
        """Two-face edges both faces traverse the same way: 0 when the faces are consistently oriented."""
        cnt, fwd = self._edge_uses()
        return int(((cnt == 2) & (fwd != 1)).sum())

    def self_intersections(self) -> np.ndarray:
        """(k, 2) pairs of faces sharing no vertex whose triangles cross each other or overlap in one plane."""
        return intersecting_pairs(self.triangles, self.triangles, self.faces, coplanar=True)

    def transformed(self, scale: float = 1.0, translate=(0.0, 0.0, 0.0)) -> TriangleMesh:
        return TriangleMesh(self.vertices * scale + np.asarray(translate, dtype=np.float64), self.faces, self.name)

    def checked(self) -> TriangleMesh:
        """This mesh with outward normals, or a GeometryError saying why it cannot bound a volume."""
        if len(self.faces) < 4:
            raise GeometryError(f"mesh {self.name}: {len(self.faces)} faces cannot enclose a volume")
        if np.any(self.face_areas <= 1e-14 * max(self.area(), 1e-300)):
            raise GeometryError(f"mesh {self.name}: {int((self.face_areas <= 0).sum())} degenerate (zero-area) faces")
        k = self.open_edges()
        if k:
            raise GeometryError(f"mesh {self.name} is not closed: {k} edges are not shared by exactly two faces")
        k = self.misoriented_edges()
        if k:
            raise GeometryError(f"mesh {self.name} is not consistently oriented: {k} edges are traversed the same way by both faces")
        pairs = self.self_intersections()
        if len(pairs):
            f0, f1 = pairs[0]
            raise GeometryError(f"mesh {self.name} intersects itself: {len(pairs)} pairs of faces cross or overlap in one plane"
                                f" (e.g. faces {f0} and {f1})")
        vol = self.signed_volume()
        if vol < 0:  # consistently oriented inward: the same surface with its normals flipped
            return TriangleMesh(self.vertices, self.faces[:, ::-1].copy(), self.name)
        return self


def box_mesh(lo, hi) -> TriangleMesh:
    """The 12 outward-oriented triangles of the box [lo, hi]."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    c = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=np.float64)
    v = lo + c * (hi - lo)
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    f = np.array([t for a, b, c_, d in quads for t in ((a, b, c_), (a, c_, d))], dtype=np.int64)
    return TriangleMesh(v, f, "box")


@lru_cache(maxsize=32)
def _load(path: str, mtime_ns: int, size: int) -> TriangleMesh:
    import trimesh

    try:
        # process=True merges the duplicate vertices of STL's separate triangles, so edges can be matched
        m = trimesh.load(path, force="mesh", process=True)
    except Exception as e:  # trimesh raises many kinds for unreadable files
        raise GeometryError(f"cannot read mesh {path}: {e}") from None
    if not hasattr(m, "faces") or len(m.faces) == 0:
        raise GeometryError(f"mesh {path} holds no triangles")
    return TriangleMesh(np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64), os.path.basename(path)).checked()


def load_mesh(path: str | os.PathLike) -> TriangleMesh:
    """Read and check a closed triangle mesh (cached by path, modification time and size)."""
    p = os.path.abspath(os.fspath(path))
    if not os.path.isfile(p):
        raise GeometryError(f"mesh file not found: {path}")
    st = os.stat(p)
    return _load(p, st.st_mtime_ns, st.st_size)
