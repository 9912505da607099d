"""A particle snapshot as a mesh file: binary VTK (ParaView) or PLY point cloud, through meshio (`dfsph run` and
the server's exports write the same files)."""

from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np


def _mesh(snap: dict[str, np.ndarray], vector_velocity: bool) -> meshio.Mesh:
    x = snap["x"].astype(np.float32)
    data = {"id": snap["id"].astype(np.int32), "rho": snap["rho"].astype(np.float32)}
    if "p" in snap:  # pressure [Pa] (snapshots written before it was exported have none)
        data["pressure"] = snap["p"].astype(np.float32)
    v = snap["v"].astype(np.float32)
    if vector_velocity:
        data["velocity"] = v
    else:  # PLY properties are scalars
        data |= {"vx": v[:, 0].copy(), "vy": v[:, 1].copy(), "vz": v[:, 2].copy()}
    # VTK needs vertex cells for ParaView to draw the points; a PLY of bare vertices is a point cloud already; a domain
    # the fluid has all left (failure.when_empty) has no point, and meshio writes no block of no cells
    cells = [("vertex", np.arange(len(x), dtype=np.int64).reshape(-1, 1))] if vector_velocity and len(x) else []
    return meshio.Mesh(x, cells, point_data=data)


def write_mesh(snap: dict, path: Path, fmt: str) -> None:
    """One snapshot as a binary VTK (ParaView) or PLY point cloud at `path`."""
    meshio.write(path, _mesh(snap, vector_velocity=(fmt == "vtk")), file_format=fmt, binary=True)
