"""Small meshes the scene-file tests write to disk: good ones and each kind of bad one."""

from __future__ import annotations

import numpy as np
import trimesh


def icosphere(radius=0.5, center=(0.0, 0.0, 0.0), subdivisions=3) -> trimesh.Trimesh:
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    m.apply_translation(center)
    return m


def write(mesh: trimesh.Trimesh, path) -> str:
    mesh.export(str(path))
    return str(path)


def open_sphere(**kw) -> trimesh.Trimesh:
    """An icosphere with one face taken out: three edges on a hole."""
    m = icosphere(**kw)
    return trimesh.Trimesh(m.vertices, m.faces[1:], process=False)


def flipped_face(**kw) -> trimesh.Trimesh:
    m = icosphere(**kw)
    f = m.faces.copy()
    f[0] = f[0, ::-1]
    return trimesh.Trimesh(m.vertices, f, process=False)


def shells(*meshes: trimesh.Trimesh) -> trimesh.Trimesh:
    """One mesh of several closed shells, their vertices kept apart (no vertex shared between shells)."""
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return trimesh.Trimesh(np.concatenate([m.vertices for m in meshes]),
                           np.concatenate([m.faces + o for m, o in zip(meshes, offsets)]), process=False)


def two_overlapping_spheres() -> trimesh.Trimesh:
    """Closed and consistently oriented, but the two shells cross each other."""
    return shells(icosphere(0.5), icosphere(0.5, center=(0.4, 0.07, 0.03)))  # not a mirror image: crossings inside faces


def mirrored_spheres() -> trimesh.Trimesh:
    """Two icospheres, mirror images across the plane x = 0.15: the shells cross only at their triangles' edges."""
    return shells(icosphere(0.25), icosphere(0.25, center=(0.3, 0.0, 0.0)))


def stacked_cubes(size=0.2) -> trimesh.Trimesh:
    """Two cubes, the upper one's bottom lying on the lower one's top shifted by half a face: the shells share no
    volume, but their faces overlap in one plane (half a face)."""
    return shells(box((-size, 0, 0), (0, size, size)), box((-0.5 * size, size, 0), (0.5 * size, 2 * size, size)))


def overlapping_cubes(size=0.2) -> trimesh.Trimesh:
    """Two cubes, one shifted by half a face: four faces of each overlap the other's in a plane, the rest cross."""
    return shells(box((0, 0, 0), (size, size, size)), box((0.5 * size, 0, 0), (1.5 * size, size, size)))


def box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    m = trimesh.creation.box(extents=hi - lo)
    m.apply_translation(0.5 * (lo + hi))
    return m


def tilted_slab(center, size: float, thickness: float) -> trimesh.Trimesh:
    """A square slab turned 45° about z and then about x: thin everywhere, though its bounds are thick on every axis."""
    m = trimesh.creation.box(extents=(size, thickness, size))
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 4, (0, 0, 1)))
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 4, (1, 0, 0)))
    m.apply_translation(center)
    return m


def grid_box(lo, hi, n: int) -> trimesh.Trimesh:
    """The box [lo, hi] with each face an n x n grid of squares split in two: 12 n² coplanar-in-sixes triangles."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    s = np.linspace(0.0, 1.0, n + 1)
    u, v = (a.ravel() for a in np.meshgrid(s, s, indexing="ij"))
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    k = (i * (n + 1) + j).ravel()
    quads = np.stack([k, k + n + 1, k + n + 2, k + 1], axis=1)  # counter-clockwise in (u, v)
    grid = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    verts, faces = [], []
    for axis in range(3):
        a, b = (axis + 1) % 3, (axis + 2) % 3  # (a, b, axis) is right-handed: (u, v) faces look along +axis
        for side in (0.0, 1.0):
            p = np.zeros((len(u), 3))
            p[:, a], p[:, b], p[:, axis] = u, v, side
            f = grid if side else grid[:, ::-1]
            faces.append(f + sum(len(x) for x in verts))
            verts.append(lo + p * (hi - lo))
    # process=True merges the faces' shared border vertices, so the grids join into one closed surface
    return trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=True)


# A 1 × 2 × 3 box written as a modeller writes it: 8 positions, texture coordinates and a normal per face, quads
# whose corners index all three (`f v/vt/vn`). A reader pairing (v, vt, vn) splits it into 24 vertices.
BOX_OBJ = """\
# box (0, 0, 0)-(1, 2, 3)
v 0 0 0
v 1 0 0
v 1 2 0
v 0 2 0
v 0 0 3
v 1 0 3
v 1 2 3
v 0 2 3
vt 0 0
vt 1 0
vt 1 1
vt 0 1
vn 0 0 -1
vn 0 0 1
vn 0 -1 0
vn 0 1 0
vn -1 0 0
vn 1 0 0
f 1/1/1 4/2/1 3/3/1 2/4/1
f 5/1/2 6/2/2 7/3/2 8/4/2
f 1/1/3 2/2/3 6/3/3 5/4/3
f 4/1/4 8/2/4 7/3/4 3/4/4
f 1/1/5 5/2/5 8/3/5 4/4/5
f 2/1/6 3/2/6 7/3/6 6/4/6
"""

# The octahedron of the unit points on the axes (volume 4/3), triangles in the forms `f v/vt/vn` and `f v//vn`.
OCTAHEDRON_OBJ = """\
v 1 0 0
v -1 0 0
v 0 1 0
v 0 -1 0
v 0 0 1
v 0 0 -1
vt 0 0
vt 1 0
vt 0 1
vn 0.57735 0.57735 0.57735
vn -0.57735 0.57735 0.57735
vn 0.57735 -0.57735 0.57735
vn 0.57735 0.57735 -0.57735
vn -0.57735 -0.57735 0.57735
vn -0.57735 0.57735 -0.57735
vn 0.57735 -0.57735 -0.57735
vn -0.57735 -0.57735 -0.57735
f 1/1/1 3/2/1 5/3/1
f 2/1/2 5/2/2 3/3/2
f 1/1/3 5/2/3 4/3/3
f 1/1/4 6/2/4 3/3/4
f 2//5 4//5 5//5
f 2//6 3//6 6//6
f 1//7 4//7 6//7
f 2//8 6//8 4//8
"""


def obj_text(vertices, faces) -> str:
    """An OBJ file of `v` and `f` lines (1-based), as a hand-written one: vertices that share a position stay two lines."""
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in np.asarray(vertices, dtype=float).tolist()]
    return "\n".join(lines + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(faces)]) + "\n"


def _box_corners(lo, hi):
    from solver.geometry import box_mesh

    m = box_mesh(lo, hi)
    return m.vertices, m.faces


def cubes_sharing_an_edge() -> str:
    """Two unit cubes, [0, 1]³ and [1, 2] × [1, 2] × [0, 1], meeting along the edge x = y = 1: once the positions
    are merged, that edge has four faces (non-manifold); nothing else is wrong."""
    va, fa = _box_corners((0, 0, 0), (1, 1, 1))
    vb, fb = _box_corners((1, 1, 0), (2, 2, 1))
    return obj_text(np.concatenate([va, vb]), np.concatenate([fa, fb + len(va)]))


def box_without_its_top() -> str:
    """The unit cube with its two faces at y = 1 left out: a hole whose four edges lie in the plane y = 1."""
    v, f = _box_corners((0, 0, 0), (1, 1, 1))
    top = np.all(v[f][:, :, 1] == 1.0, axis=1)
    return obj_text(v, f[~top])


def cone(base=(0.0, 0.0, 0.0), apex=(1.0, 1.0, 1.0), radius=0.1, rim=10) -> trimesh.Trimesh:
    """A closed cone from `base` (a flat disc of `rim` points round a centre vertex) to `apex`: long thin faces."""
    base, apex = np.asarray(base, float), np.asarray(apex, float)
    axis = (apex - base) / np.linalg.norm(apex - base)
    u = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    t = np.linspace(0.0, 2 * np.pi, rim, endpoint=False)
    ring = base + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * w)
    vertices = np.concatenate([ring, [base, apex]])
    c, a = rim, rim + 1
    faces = [[i, (i + 1) % rim, a] for i in range(rim)] + [[(i + 1) % rim, i, c] for i in range(rim)]
    m = trimesh.Trimesh(vertices, faces, process=False)
    if m.volume < 0:
        m.invert()
    return m


def cone_and_icosphere(rim=10) -> trimesh.Trimesh:
    """Issue 33's mesh that held the event loop 100 s: a long cone's faces among an 80-face icosphere's small ones."""
    return shells(cone(radius=0.5, rim=rim), icosphere(0.002, center=(1.2, 1.2, 1.2), subdivisions=1))
