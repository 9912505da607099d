"""CPU timing of a closed mesh's self-intersection check (TriangleMesh.self_intersections) on ~100 k triangles.

Prints `name value unit` lines: the median of --repeats runs on a torus (curved, few coplanar pairs) and on a
box whose faces are 91 x 91 grids (flat: every candidate pair coplanar or touching). docs/scenes.md quotes them.

    python -m benchmarks.self_intersection_time
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import trimesh

from solver.geometry import TriangleMesh
from tests import mesh_files


def torus() -> TriangleMesh:
    m = trimesh.creation.torus(major_radius=0.3, minor_radius=0.1, major_sections=250, minor_sections=200)
    return TriangleMesh(np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64))


def flat_box() -> TriangleMesh:
    m = mesh_files.grid_box((0.0, 0.0, 0.0), (1.0, 2.0, 3.0), 91)  # 99 372 triangles in six planes
    return TriangleMesh(np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64))


def median_s(mesh: TriangleMesh, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        mesh.self_intersections()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    for name, mesh in (("torus", torus()), ("flat_box", flat_box())):
        print(f"self_intersections_{name}_{len(mesh.faces)}_triangles {median_s(mesh, args.repeats):.3f} s")


if __name__ == "__main__":
    main()
