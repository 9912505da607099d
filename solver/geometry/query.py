"""Inside and distance queries against a triangle mesh, through Warp's BVH (CPU or CUDA)."""

from __future__ import annotations

import numpy as np
import warp as wp

FAR = 1.0e7  # the query radius: every point of a scene is nearer the mesh than this [m]


@wp.kernel
def _inside_distance(
    # In:
    mesh: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    # Out:
    inside: wp.array(dtype=wp.int32),
    dist: wp.array(dtype=float),
):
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


@wp.kernel
def _to_offset(
    # In:
    mesh: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    shift: float,
    # Out:
    out: wp.array(dtype=wp.vec3),
    ok: wp.array(dtype=wp.int32),
):
    # onto the offset surface: from the nearest point q of the mesh, |shift| along q → x, on shift's side. Moved
    # inward near a convex edge, the point can land nearer the other face: a few rounds settle it
    i = wp.tid()
    p = x[i]
    good = int(1)
    for _round in range(4):
        q = wp.mesh_query_point_sign_winding_number(mesh, p, FAR, 2.0, 0.5)
        if q.result:
            c = wp.mesh_eval_position(mesh, q.face, q.u, q.v)
            d = p - c
            n = wp.length(d)
            side = q.sign * shift  # > 0: x lies on the side the offset goes to
            if n > 0.05 * wp.abs(shift) and side > 0.0:
                p = c + d * (wp.abs(shift) / n)
            else:
                good = 0
        else:
            good = 0
    if good == 1:
        out[i] = p
        ok[i] = 1


@wp.kernel
def _repel(
    # In:
    grid: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    radius: float,
    step: float,
    # Out:
    out: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    p = x[i]
    push = wp.vec3()
    for j in wp.hash_grid_query(grid, p, radius):
        if j != i:
            d = p - x[j]
            n = wp.length(d)
            if n < radius and n > 0.0:
                push += d * ((radius - n) / n)
    out[i] = p + push * step


def offset_points(q: MeshQuery, points: np.ndarray, shift: float) -> tuple[np.ndarray, np.ndarray]:
    """Points moved onto the surface offset by `shift` along the outward normal (rounded at edges and corners):
    (moved points, which of the input could be moved)."""
    n = len(points)
    x = wp.array((np.asarray(points) - q.origin).astype(np.float32), dtype=wp.vec3, device=q.device)
    out = wp.zeros(n, dtype=wp.vec3, device=q.device)
    ok = wp.zeros(n, dtype=wp.int32, device=q.device)
    wp.launch(_to_offset, n, inputs=[q.mesh.id, x, float(shift), out, ok], device=q.device)
    good = ok.numpy().astype(bool)
    return out.numpy().astype(np.float64)[good] + q.origin, good


def relax_on_offset(q: MeshQuery, points: np.ndarray, shift: float, radius: float, iterations: int = 8) -> np.ndarray:
    """Points pushed apart by neighbours nearer than `radius` and put back on the offset surface, a few times:
    evens out the holes of a Poisson-disk set."""
    dev = q.device
    n = len(points)
    x = wp.array((np.asarray(points) - q.origin).astype(np.float32), dtype=wp.vec3, device=dev)
    tmp = wp.empty_like(x)
    ok = wp.zeros(n, dtype=wp.int32, device=dev)
    span = np.ptp(points, axis=0) if n else np.ones(3)
    dims = np.clip(np.ceil(span / radius).astype(int) + 1, 1, 128)
    grid = wp.HashGrid(int(dims[0]), int(dims[1]), int(dims[2]), device=dev)
    for _ in range(iterations):
        grid.build(x, radius)
        wp.launch(_repel, n, inputs=[grid.id, x, float(radius), 0.25, tmp], device=dev)
        ok.zero_()
        wp.launch(_to_offset, n, inputs=[q.mesh.id, tmp, float(shift), x, ok], device=dev)
    return x.numpy().astype(np.float64) + q.origin


@wp.kernel
def _inward_depth(
    # In:
    mesh: wp.uint64,
    x: wp.array(dtype=wp.vec3),
    normal: wp.array(dtype=wp.vec3),
    depth: float,
    # Out:
    out: wp.array(dtype=wp.vec3),
):
    # a surface point moved inward by `depth`, or by half the solid's thickness there where that is less
    i = wp.tid()
    n = normal[i]
    start = x[i] - n * (1.0e-4 * depth)
    t = 2.0 * depth
    ray = wp.mesh_query_ray(mesh, start, -n, 2.0 * depth)
    if ray.result:
        t = ray.t
    out[i] = start - n * wp.min(depth, 0.5 * t)


@wp.kernel
def _nearest(
    # In:
    grid: wp.uint64,
    points: wp.array(dtype=wp.vec3),
    x: wp.array(dtype=wp.vec3),
    radius: float,
    # Out:
    out: wp.array(dtype=float),
):
    i = wp.tid()
    p = x[i]
    best = radius
    for j in wp.hash_grid_query(grid, p, radius):
        best = wp.min(best, wp.length(p - points[j]))
    out[i] = best


def nearest_within(points: np.ndarray, queries: np.ndarray, radius: float, device: str) -> np.ndarray:
    """Distance from each query to the nearest of `points`, capped at `radius`."""
    if len(points) == 0 or len(queries) == 0:
        return np.full(len(queries), radius)
    o = points.min(0)
    pts = wp.array((points - o).astype(np.float32), dtype=wp.vec3, device=device)
    x = wp.array((queries - o).astype(np.float32), dtype=wp.vec3, device=device)
    dims = np.clip(np.ceil(np.ptp(points, axis=0) / radius).astype(int) + 1, 1, 128)
    grid = wp.HashGrid(int(dims[0]), int(dims[1]), int(dims[2]), device=device)
    grid.build(pts, radius)
    out = wp.zeros(len(queries), dtype=float, device=device)
    wp.launch(_nearest, len(queries), inputs=[grid.id, pts, x, float(radius), out], device=device)
    return out.numpy().astype(np.float64)


def inward_points(q: MeshQuery, points: np.ndarray, normals: np.ndarray, depth: float) -> np.ndarray:
    """Surface points moved inward along their outward normals by `depth`, or by half the local thickness (the
    distance to the opposite face along the normal) where that is smaller: the mid-surface of a thin part."""
    n = len(points)
    x = wp.array((np.asarray(points) - q.origin).astype(np.float32), dtype=wp.vec3, device=q.device)
    nm = wp.array(np.asarray(normals).astype(np.float32), dtype=wp.vec3, device=q.device)
    out = wp.zeros(n, dtype=wp.vec3, device=q.device)
    wp.launch(_inward_depth, n, inputs=[q.mesh.id, x, nm, float(depth), out], device=q.device)
    return out.numpy().astype(np.float64) + q.origin
