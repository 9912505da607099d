"""Fluid particles read from a file: Houdini's binary geometry (.bgeo, as partio writes it, gzipped or not), and the
points of a .ply or .vtk file (meshio). Positions only: a block's velocity is its own setting."""

from __future__ import annotations

import gzip
import struct
from pathlib import Path

import numpy as np

from .errors import GeometryError

PARTICLE_SUFFIXES = (".bgeo", ".ply", ".vtk")
# Houdini attribute types (partio's BGEO reader): 0 float, 1 int, 4 index (a string table), 5 vector
_FLOAT, _INT, _INDEX, _VECTOR = 0, 1, 4, 5


def read_particles(path: str) -> np.ndarray:
    """(n, 3) float64 positions of the particles in the file."""
    p = Path(path)
    if not p.is_file():
        raise GeometryError(f"particle file not found: {path}")
    suffix = p.suffix.lower()
    if suffix == ".bgeo":
        return read_bgeo(p.read_bytes(), p.name)
    if suffix in (".ply", ".vtk"):
        import meshio

        try:
            return np.asarray(meshio.read(str(p)).points, dtype=np.float64)[:, :3]
        except Exception as e:  # meshio's errors vary by format
            raise GeometryError(f"cannot read particle file {p.name}: {e}") from None
    raise GeometryError(f"particle file {p.name}: unknown format (known: {', '.join(PARTICLE_SUFFIXES)})")


def read_bgeo(raw: bytes, name: str = "bgeo") -> np.ndarray:
    """The points of a version-5 BGEO file: big-endian; a header of counts, the point attributes' definitions, then
    per point x, y, z, w (float32) and its attributes' values."""
    data = gzip.decompress(raw) if raw[:2] == b"\x1f\x8b" else raw
    try:
        if data[:5] != b"BgeoV":
            raise ValueError("not a BGEO file (no 'BgeoV' header)")
        version, n_points, n_prims, _, _, n_point_attr, _, _, _ = struct.unpack(">9i", data[5:41])
        if version != 5:
            raise ValueError(f"BGEO version {version} (only 5, partio's, is read)")
        at = 41
        width = 4  # x, y, z, w
        for _ in range(n_point_attr):
            (length,) = struct.unpack(">H", data[at:at + 2])
            at += 2 + length
            size, kind = struct.unpack(">Hi", data[at:at + 6])
            at += 6
            if kind == _INDEX:
                (count,) = struct.unpack(">i", data[at:at + 4])
                at += 4
                for _ in range(count):
                    (length,) = struct.unpack(">H", data[at:at + 2])
                    at += 2 + length
            elif kind not in (_FLOAT, _INT, _VECTOR):
                raise ValueError(f"unknown attribute type {kind}")
            else:
                at += 4 * size  # the default value
            width += size
        need = at + 4 * width * n_points
        if len(data) < need:
            raise ValueError(f"truncated: {len(data)} bytes, {need} needed for {n_points} points")
        rows = np.frombuffer(data, dtype=">f4", count=width * n_points, offset=at).reshape(n_points, width)
    except (ValueError, struct.error) as e:
        raise GeometryError(f"cannot read particle file {name}: {e}") from None
    x = rows[:, :3].astype(np.float64)
    if not np.all(np.isfinite(x)):
        raise GeometryError(f"particle file {name}: a position is not a finite number")
    return x
