"""The boundary particles of moving solids, placed each step: positions, velocities, and the boundary grid again.

Built only for a scene with a solid that moves (`Model.moving`); a scene without one keeps its boundary sorted once
on the host (`neighbors.static_cells`) and never launches any of this.

The boundary is kept twice: in *body order* (as the solids were sampled; a moving solid's particles as offsets from
its reference point in its declared orientation, a still one's as world positions) and *sorted* (the Model's `bx`,
`bpsi`, `bsolid`, `bv`, `b_start`, `b_count`, which every neighbour loop reads). `place` launches, with no host read
(a CUDA graph captures it): each particle's world position x_b = c + R r_b and velocity v_b = v + ω × (x_b − c) from
its solid's pose, its cell key, a counting sort (atomic rank, scan) and the scatter into the sorted arrays, whose
addresses never change. The poses are written from the host before each step (`set_poses`).
"""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure

import numpy as np
import warp as wp

from .launch import launch
from .neighbors import make_nb_funcs

_KERNELS: dict = {}


def make_place_kernels(dtype, curve: str, table: bool, cg):
    key = (dtype, curve, table, cg)
    if key in _KERNELS:
        return _KERNELS[key]
    vec3 = wp.types.vector(3, dtype)
    F = make_nb_funcs(dtype, curve, table, False, cells=True, rows=cg.row_ranges)
    S, cell_coords, cell_key = F["S"], F["cell_coords"], F["cell_key"]

    @cg.kernel
    def place_keys(
        # Model:
        ref: wp.array(dtype=wp.vec3d),  # body order: offset from the solid's reference point (moving) or world position (still)
        body: wp.array(dtype=wp.int32),  # its moving solid, -1: still
        pos: wp.array(dtype=wp.vec3d),  # per moving solid: its reference point now [m]
        rot: wp.array(dtype=wp.mat33d),  # its rotation from the declared orientation
        vel: wp.array(dtype=wp.vec3d),  # its reference point's velocity [m/s]
        omega: wp.array(dtype=wp.vec3d),  # its angular velocity [rad/s]
        # Data in:
        nb: S,
        # Out:
        wx: wp.array(dtype=wp.vec3d),
        wv: wp.array(dtype=wp.vec3d),
        keys: wp.array(dtype=wp.int32),
        rank: wp.array(dtype=wp.int32),
        count: wp.array(dtype=wp.int32),
    ):
        k = wp.tid()
        s = body[k]
        p = ref[k]
        u = wp.vec3d()
        if s >= 0:
            r = rot[s] * p
            p = pos[s] + r
            u = vel[s] + wp.cross(omega[s], r)
        wx[k] = p
        wv[k] = u
        c = cell_coords(vec3(dtype(p[0]), dtype(p[1]), dtype(p[2])), nb)
        # a solid driven beyond the grid keeps its particles in the edge cells (they then act from there)
        c = wp.vec3i(wp.clamp(c[0], 0, nb.dims[0] - 1), wp.clamp(c[1], 0, nb.dims[1] - 1), wp.clamp(c[2], 0, nb.dims[2] - 1))
        key = cell_key(c, nb)
        keys[k] = key
        rank[k] = wp.atomic_add(count, key, 1)

    @cg.kernel
    def place_scatter(
        # Model:
        psi0: wp.array(dtype=dtype),
        sid0: wp.array(dtype=wp.int32),
        # Data in:
        wx: wp.array(dtype=wp.vec3d),
        wv: wp.array(dtype=wp.vec3d),
        keys: wp.array(dtype=wp.int32),
        rank: wp.array(dtype=wp.int32),
        start: wp.array(dtype=wp.int32),
        # Out: the Model's sorted boundary
        bx: wp.array(dtype=vec3),
        bv: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=dtype),
        bsolid: wp.array(dtype=wp.int32),
    ):
        k = wp.tid()
        slot = start[keys[k]] + rank[k]
        p = wx[k]
        u = wv[k]
        bx[slot] = vec3(dtype(p[0]), dtype(p[1]), dtype(p[2]))
        bv[slot] = vec3(dtype(u[0]), dtype(u[1]), dtype(u[2]))
        bpsi[slot] = psi0[k]
        bsolid[slot] = sid0[k]

    _KERNELS[key] = (place_keys, place_scatter)
    return _KERNELS[key]


class MovingBoundary:
    """The device side of a scene's moving solids: their poses and the placement of every boundary particle."""

    def __init__(self, model, backend):
        dev = self.device = model.device
        self.model = model
        self.n = model.n_boundary
        self.block_dim = backend.codegen.block_dim
        order, n_moving = model.body_order, model.n_moving
        self.kernels = make_place_kernels(model.dtype, model.grid.curve, model.grid.table, backend.codegen)
        self.ref = wp.array(order["ref"], dtype=wp.vec3d, device=dev)
        self.body = wp.array(order["body"], dtype=wp.int32, device=dev)
        self.psi0 = wp.array(order["psi"], dtype=model.dtype, device=dev)
        self.sid0 = wp.array(order["sid"], dtype=wp.int32, device=dev)
        m = max(1, n_moving)
        self.pos = wp.zeros(m, dtype=wp.vec3d, device=dev)
        self.rot = wp.array(np.tile(np.eye(3), (m, 1, 1)), dtype=wp.mat33d, device=dev)
        self.vel = wp.zeros(m, dtype=wp.vec3d, device=dev)
        self.omega = wp.zeros(m, dtype=wp.vec3d, device=dev)
        self.c0 = wp.array(np.asarray(model.moving_c0, dtype=np.float64).reshape(-1, 3) if n_moving else np.zeros((1, 3)), dtype=wp.vec3d,
                           device=dev)  # each one's reference point where declared [m]
        self.pos.assign(self.c0.numpy())

    def set_poses(self, pos: np.ndarray, rot: np.ndarray, vel: np.ndarray, omega: np.ndarray) -> None:
        """Each moving solid's reference point, rotation, velocity and angular velocity for the next step (host → device)."""
        self.pos.assign(np.asarray(pos, dtype=np.float64))
        self.rot.assign(np.asarray(rot, dtype=np.float64))
        self.vel.assign(np.asarray(vel, dtype=np.float64))
        self.omega.assign(np.asarray(omega, dtype=np.float64))

    def place(self, data) -> None:
        """Every boundary particle placed and sorted again, its scratch in `data` (`Data.bwx`, `bwv`, `bkeys`, `brank`)."""
        m, n, dev, d = self.model, self.n, self.device, data
        keys_k, scatter_k = self.kernels
        m.b_count.zero_()
        launch(keys_k, n, dev, self.block_dim, ref=self.ref, body=self.body, pos=self.pos, rot=self.rot, vel=self.vel, omega=self.omega,
               nb=d.nb, wx=d.bwx, wv=d.bwv, keys=d.bkeys, rank=d.brank, count=m.b_count)
        wp.utils.array_scan(m.b_count, m.b_start, inclusive=False)
        launch(scatter_k, n, dev, self.block_dim, wx=d.bwx, wv=d.bwv, keys=d.bkeys, rank=d.brank, start=m.b_start,
               psi0=self.psi0, sid0=self.sid0, bx=m.bx, bv=m.bv, bpsi=m.bpsi, bsolid=m.bsolid)
