"""What keeps a triangle mesh from bounding a volume cleanly: each defect with its count, a few places where it
is (edge end points or face indices, in the mesh's own coordinates), and how to repair it.

Faces are numbered from 0 in the order they were read (a polygon of the file split into triangles in order).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .intersect import intersecting_pairs

EXAMPLES = 3  # places named per defect: enough to find it, short enough to read


@dataclass(frozen=True)
class Defect:
    kind: str  # holes, non-manifold, orientation, self-intersection, zero-area
    count: int
    what: str  # the defect and its count, as a verb phrase: "is not closed: 3 edges …"
    where: str  # a few places
    fix: str  # the repair, in common tools

    def __str__(self) -> str:
        return f"{self.what}, e.g. {self.where}; to repair: {self.fix}"


def count(n: int, thing: str) -> str:
    return f"{n} {thing}{'s' if n != 1 else ''}"


def point(p) -> str:
    return "(" + ", ".join(f"{float(c):.6g}" for c in p) + ")"


def _edges_at(vertices: np.ndarray, edges: np.ndarray) -> str:
    return ", ".join(f"{point(vertices[a])}–{point(vertices[b])}" for a, b in edges[:EXAMPLES])


@dataclass(frozen=True)
class EdgeUses:
    """Every undirected edge of the faces: its end points, how many faces use it, how many run it a < b."""

    edges: np.ndarray  # (E, 2) vertex indices, a < b
    faces: np.ndarray  # (E,) the count of faces using it
    forward: np.ndarray  # (E,) of which run it from a to b
    edge_of: np.ndarray  # (3F,) the undirected edge of each face's k-th side (face = index // 3)

    @classmethod
    def of(cls, faces: np.ndarray, n_vertices: int) -> EdgeUses:
        e = faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
        lo, hi = e.min(1), e.max(1)
        keys, edge_of, used = np.unique(lo * np.int64(n_vertices) + hi, return_inverse=True, return_counts=True)
        forward = np.bincount(edge_of, weights=(e[:, 0] < e[:, 1]).astype(np.float64), minlength=len(keys)).astype(np.int64)
        edges = np.stack([keys // n_vertices, keys % n_vertices], axis=1)
        return cls(edges, used, forward, edge_of)

    def faces_on(self, edge: int) -> np.ndarray:
        return np.flatnonzero(self.edge_of == edge) // 3


def zero_area(areas: np.ndarray) -> Defect | None:
    bad = np.flatnonzero(areas <= 1e-14 * max(float(areas.sum()), 1e-300))
    if not len(bad):
        return None
    return Defect("zero-area", len(bad), f"has {count(len(bad), 'face')} of zero area", "faces " + ", ".join(map(str, bad[:EXAMPLES])),
                  "remove them (MeshLab: Remove Zero Area Faces; Blender: Mesh > Clean Up > Degenerate Dissolve)")


def holes(vertices: np.ndarray, uses: EdgeUses) -> Defect | None:
    bad = np.flatnonzero(uses.faces == 1)
    if not len(bad):
        return None
    return Defect("holes", len(bad), f"is not closed: {count(len(bad), 'edge')} with one face only (holes)", _edges_at(vertices, uses.edges[bad]),
                  "close the holes (MeshLab: Close Holes; Blender: select the open edges, Face > Fill), or weld the "
                  "vertices meant to be one (MeshLab: Merge Close Vertices; Blender: Merge by Distance)")


def non_manifold(vertices: np.ndarray, uses: EdgeUses) -> Defect | None:
    bad = np.flatnonzero(uses.faces > 2)
    if not len(bad):
        return None
    return Defect("non-manifold", len(bad), f"is not manifold: {count(len(bad), 'edge')} with more than two faces "
                  f"(up to {int(uses.faces[bad].max())})", _edges_at(vertices, uses.edges[bad]),
                  "remove duplicate faces and split shells that meet along an edge (MeshLab: Remove Duplicate Faces, "
                  "then Repair non Manifold Edges; Blender: Select > All by Trait > Non Manifold shows them)")


def misoriented(vertices: np.ndarray, uses: EdgeUses) -> Defect | None:
    bad = np.flatnonzero((uses.faces == 2) & (uses.forward != 1))
    if not len(bad):
        return None
    where = ", ".join(f"faces {' and '.join(map(str, uses.faces_on(k)))} at {_edges_at(vertices, uses.edges[[k]])}"
                      for k in bad[:EXAMPLES])
    return Defect("orientation", len(bad), f"is not consistently oriented: {count(len(bad), 'edge')} run the same way by both "
                  "their faces", where, "orient the faces coherently (MeshLab: Re-Orient all faces coherently; "
                  "Blender: Mesh > Normals > Recalculate Outside; trimesh: mesh.fix_normals())")


def self_crossing(vertices: np.ndarray, faces: np.ndarray) -> Defect | None:
    tris = vertices[faces]
    pairs = intersecting_pairs(tris, tris, faces, coplanar=True)
    if not len(pairs):
        return None
    where = ", ".join(f"faces {a} and {b} near {point(tris[a].mean(0))}" for a, b in pairs[:EXAMPLES])
    return Defect("self-intersection", len(pairs), f"intersects itself: {count(len(pairs), 'pair')} of faces that cross or "
                  "overlap in one plane", where, "separate the shells or join them by a boolean union (MeshLab: Select Self "
                  "Intersecting Faces shows them; Blender: 3D-Print Toolbox > Intersections)")


def find_defects(vertices: np.ndarray, faces: np.ndarray, areas: np.ndarray) -> list[Defect]:
    """Every defect of the mesh, in the order a repair would take them."""
    uses = EdgeUses.of(faces, len(vertices))
    found = [zero_area(areas), holes(vertices, uses), non_manifold(vertices, uses), misoriented(vertices, uses),
             self_crossing(vertices, faces)]
    return [d for d in found if d is not None]
