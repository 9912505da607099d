"""Inside and distance queries against a triangle mesh, through Warp's BVH (CPU or CUDA)."""

from __future__ import annotations

import numpy as np
import warp as wp

FAR = 1.0e7  # the query radius: every point of a scene is nearer the mesh than this [m]


@wp.kernel
def _inside_distance(mesh: wp.uint64, x: wp.array(dtype=wp.vec3), inside: wp.array(dtype=wp.int32), dist: wp.array(dtype=float)):
    i = wp.tid()
    # the winding number, not the nearest face's normal: robust where a point is equally near two faces
    q = wp.mesh_query_point_sign_winding_number(mesh, x[i], FAR, 2.0, 0.5)
    if q.result:
        dist[i] = wp.length(wp.mesh_eval_position(mesh, q.face, q.u, q.v) - x[i])
        if q.sign < 0.0:
            inside[i] = 1


class MeshQuery:
    """A mesh on one device; coordinates go to float32 about the mesh's centre, so far-off scenes keep their digits."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, device: str = "cpu"):
        self.device = device
        self.origin = 0.5 * (vertices.min(0) + vertices.max(0))
        self.points = wp.array((vertices - self.origin).astype(np.float32), dtype=wp.vec3, device=device)
        self.indices = wp.array(np.ascontiguousarray(faces, dtype=np.int32).ravel(), dtype=wp.int32, device=device)
        self.mesh = wp.Mesh(points=self.points, indices=self.indices)

    def inside_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(points)
        if n == 0:
            return np.zeros(0, dtype=bool), np.zeros(0)
        x = wp.array((np.asarray(points, dtype=np.float64) - self.origin).astype(np.float32), dtype=wp.vec3, device=self.device)
        inside = wp.zeros(n, dtype=wp.int32, device=self.device)
        dist = wp.full(n, FAR, dtype=float, device=self.device)
        wp.launch(_inside_distance, n, inputs=[self.mesh.id, x, inside, dist], device=self.device)
        return inside.numpy().astype(bool), dist.numpy().astype(np.float64)
