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


def two_overlapping_spheres() -> trimesh.Trimesh:
    """Closed and consistently oriented, but the two shells cross each other."""
    a, b = icosphere(0.5), icosphere(0.5, center=(0.4, 0.07, 0.03))  # not a mirror image: crossings inside faces
    return trimesh.Trimesh(np.concatenate([a.vertices, b.vertices]), np.concatenate([a.faces, b.faces + len(a.vertices)]), process=False)


def box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    m = trimesh.creation.box(extents=hi - lo)
    m.apply_translation(0.5 * (lo + hi))
    return m
