"""Closed triangle meshes: reading (OBJ, STL, PLY, OFF through trimesh), vertices merged by position, the checks a
boundary needs (solver/geometry/defects.py), volume."""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from .defects import Defect, find_defects
from .errors import GeometryError
from .intersect import intersecting_pairs


@dataclass(frozen=True, eq=False)
class TriangleMesh:
    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64, counter-clockwise seen from outside once `checked()`
    name: str = "mesh"
    warnings: tuple[str, ...] = ()  # the defects `checked(repair="warn")` let through, one line each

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

    @cached_property
    def defects(self) -> list[Defect]:
        """Zero-area faces, holes, non-manifold edges, inconsistent orientation, self-intersections: with where."""
        return find_defects(self.vertices, self.faces, self.face_areas)

    def self_intersections(self) -> np.ndarray:
        """(k, 2) pairs of faces sharing no vertex whose triangles cross each other or overlap in one plane."""
        return intersecting_pairs(self.triangles, self.triangles, self.faces, coplanar=True)

    def transformed(self, scale: float = 1.0, translate=(0.0, 0.0, 0.0)) -> TriangleMesh:
        return TriangleMesh(self.vertices * scale + np.asarray(translate, dtype=np.float64), self.faces, self.name, self.warnings)

    def checked(self, repair: str = "none") -> TriangleMesh:
        """This mesh with outward normals, or a GeometryError saying why it cannot bound a volume. With
        repair="warn" a mesh with defects is used as it is, each defect kept as one line of `warnings`."""
        if len(self.faces) < 4:
            raise GeometryError(f"mesh {self.name}: {len(self.faces)} faces cannot enclose a volume")
        found = self.defects
        if found and repair != "warn":
            raise MeshDefectError(self.name, found)
        warnings = tuple(f"mesh {self.name} {d.what}, e.g. {d.where} (used as it is: repair: warn)" for d in found)
        # consistently oriented inward: the same surface with its normals flipped (the face sum decides where the
        # orientation is mixed, which only repair="warn" lets through)
        faces = self.faces[:, ::-1].copy() if self.signed_volume() < 0 else self.faces
        return TriangleMesh(self.vertices, faces, self.name, warnings)

    @classmethod
    def welded(cls, vertices, faces, name: str = "mesh") -> TriangleMesh:
        """The mesh with vertices at exactly the same position made one (each at its first occurrence, in order) and
        those no face uses dropped: the faces of an STL file, or of an OBJ file whose faces also index texture
        coordinates or normals, share their edges again. Exact equality: near but distinct points stay apart."""
        v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if len(f) == 0:
            raise GeometryError(f"mesh {name} holds no triangles")
        if f.min() < 0 or f.max() >= len(v):
            raise GeometryError(f"mesh {name}: a face refers to a vertex that does not exist")
        used = np.unique(f)
        if not np.isfinite(v[used]).all():
            raise GeometryError(f"mesh {name}: {int((~np.isfinite(v[used])).any(1).sum())} vertices are not finite numbers")
        # + 0.0 makes -0.0 and 0.0 one position
        _, first, which = np.unique(v[used] + 0.0, axis=0, return_index=True, return_inverse=True)
        order = np.argsort(first)
        new_index = np.empty(len(order), dtype=np.int64)
        new_index[order] = np.arange(len(order))
        return cls(v[used][first[order]], new_index[which.ravel()][np.searchsorted(used, f)], name)


class MeshDefectError(GeometryError):
    """A mesh refused for its defects: the message names each, where it is and how to repair it."""

    def __init__(self, name: str, defects: list[Defect], hint: str = "or give the mesh repair: warn to run it as it is"):
        self.name, self.defects = name, defects
        super().__init__(self.message(hint))

    def message(self, hint: str) -> str:
        return ". ".join(f"mesh {self.name} {d}" for d in self.defects) + f". Repair it, {hint}"

    def __reduce__(self):  # pickled (to another process) as the plain error it reads as
        return GeometryError, (str(self),)


def box_mesh(lo, hi) -> TriangleMesh:
    """The 12 outward-oriented triangles of the box [lo, hi]."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    c = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=np.float64)
    v = lo + c * (hi - lo)
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    f = np.array([t for a, b, c_, d in quads for t in ((a, b, c_), (a, c_, d))], dtype=np.int64)
    return TriangleMesh(v, f, "box")


def read_mesh_file(path: str) -> TriangleMesh:
    """The file's triangles, vertices merged by position (`TriangleMesh.welded`), not yet checked."""
    import trimesh

    try:
        # process=False: trimesh's own merge keeps vertices apart that differ in texture coordinate or normal
        m = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many kinds for unreadable files
        raise GeometryError(f"cannot read mesh {path}: {e}") from None
    if not hasattr(m, "faces") or len(m.faces) == 0:
        raise GeometryError(f"mesh {path} holds no triangles")
    return TriangleMesh.welded(m.vertices, m.faces, os.path.basename(path))


@lru_cache(maxsize=32)
def _read(path: str, mtime_ns: int, size: int) -> TriangleMesh:
    return read_mesh_file(path)


@lru_cache(maxsize=64)
def checked_once(mesh: TriangleMesh, repair: str) -> TriangleMesh:
    """`mesh.checked(repair)`, kept per mesh object: the same file gives the same checked mesh, so caches keyed by
    it (the shapes built from it) hold."""
    return mesh.checked(repair)


def load_mesh(path: str | os.PathLike, repair: str = "none") -> TriangleMesh:
    """Read and check a closed triangle mesh (read once per path, modification time and size)."""
    p = os.path.abspath(os.fspath(path))
    if not os.path.isfile(p):
        raise GeometryError(f"mesh file not found: {path}")
    st = os.stat(p)
    return checked_once(_read(p, st.st_mtime_ns, st.st_size), repair)
