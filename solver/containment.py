"""Keeping the fluid where the scene puts it: inside the container's declared surface, outside every solid's.

The declared surface is the one the scene names: a box's faces, a sphere's or cylinder's radius, a mesh's
triangles. Boundary particles sit half a spacing behind it (outside a container, inside a solid: solver/boundary.py),
so the fluid's particle centres at rest stand half a spacing in front of it. The pressure term alone does not hold
every particle there (a one-layer boundary is passed by particles hitting it fast), so after each position update
(`contain`) a particle found beyond the declared surface is put back onto it, `INSET` spacings on the fluid's side
(so the precision's rounding cannot leave it beyond), and loses the velocity component that carried it there.

A mesh can be thinner than a particle moves in a step: there the segment from the particle's previous position to
its new one is traced against the triangles, and a crossing stops it at the face it crossed. Analytic solids (sphere,
box, cylinder) are tested at the end position, with their signed distance.

Each step counts the put-backs (`past_walls`, `inside_solids`) and the deepest position beyond a surface before the
put-back (`penetration`, in metres): docs/algorithm.md, "Declared surfaces". A put-back is a momentum exchange with the
surface: m Δv/Δt of each one goes, reversed, into the force (and torque) of the solid whose surface made it, where that
solid is measured, beside the pressure's push; so a moving body feels it and the container's force is the whole impulse
it gives the fluid.
"""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure

from dataclasses import dataclass

import numpy as np
import warp as wp

from .neighbors import make_layout_funcs, make_nb_funcs
from .phases.basis import FORCE_SLOTS, PARTIALS
from .stats import Counters

# a put-back lands this many spacings inside the fluid's side of the surface: far above fp32 rounding at scene scales
# (1e-6 m at 16 m), far below anything the solver resolves
INSET = 1.0e-3
SPHERE, BOX, CYLINDER = 0, 1, 2
RETURNED = Counters.RETURNED
# slots of the step's put-back counters
PAST_WALLS, INSIDE_SOLIDS = 0, 1
# partial maxima of the penetration depth (thread i → slot i % PENETRATION_SLOTS), as for the step's other maxima
PENETRATION_SLOTS = PARTIALS


@dataclass
class Barriers:
    """The declared surfaces of one scene on one device: what `contain` reads (the Model's part of it)."""

    box_container: bool  # the container is an axis-aligned box (clamped); else a mesh (traced)
    box_lo: tuple
    box_hi: tuple
    analytic: np.ndarray  # (k, 8): kind, centre (3), extent (3), axis; extent: sphere (R, ·, ·), box half sizes, cylinder (R, H/2, ·)
    meshes: list  # (MeshQuery, inside_required) of the mesh container and of every mesh solid
    inset: float  # [m]
    reach: float  # [m]: a mesh's inside test looks this far from its surface (one support radius)
    analytic_body: np.ndarray | None = None  # (k,) each analytic row's moving solid (-1: still); None: nothing moves
    mesh_body: np.ndarray | None = None  # (len(meshes),) likewise for the meshes
    wall_slot: int = -1  # the container's force slot (-1: not measured)
    analytic_slot: np.ndarray | None = None  # (k,) each analytic row's force slot (-1: not measured)
    mesh_slot: np.ndarray | None = None  # (len(meshes),) likewise for the meshes

    @staticmethod
    def of(solids, spacing: float, h: float, device: str, slots=None) -> "Barriers":
        """From the setup's solids (the container first, as `scenes.build` orders them); `slots`: each one's force slot
        (-1: not measured; None: none is)."""
        from .geometry import Box, Cylinder, MeshShape, Sphere

        container, rest = solids[0], solids[1:]
        slots = [-1] * len(solids) if slots is None else list(slots)
        moving = [s for s in solids if getattr(s, "motion", None) is not None or getattr(s, "body", None) is not None]

        def body_of(s):
            return next((k for k, m in enumerate(moving) if m is s), -1)

        shape = container.shape
        rows_body, mesh_body = [], [-1] * (0 if isinstance(shape, Box) else 1)
        rows_slot, mesh_slot = [], [] if isinstance(shape, Box) else [slots[0]]
        box_container = isinstance(shape, Box) and container.kind != "open"  # an open domain keeps nothing in
        meshes = []
        if isinstance(shape, Box):
            lo, hi = shape.lo, shape.hi
        else:
            lo, hi = shape.bounds()
            meshes.append((shape.query(device), True))
        rows = []
        for s, slot in zip(rest, slots[1:]):
            sh = s.shape
            if isinstance(sh, MeshShape):
                mesh_body.append(body_of(s))
                mesh_slot.append(slot)
            else:
                rows_body.append(body_of(s))
                rows_slot.append(slot)
            if isinstance(sh, Sphere):
                rows.append([SPHERE, *sh.center, sh.radius, 0.0, 0.0, 0])
            elif isinstance(sh, Box):
                rows.append([BOX, *(0.5 * (sh.lo + sh.hi)), *(0.5 * (sh.hi - sh.lo)), 0])
            elif isinstance(sh, Cylinder):
                rows.append([CYLINDER, *sh.center, sh.radius, 0.5 * sh.height, 0.0, sh.k])
            elif isinstance(sh, MeshShape):
                meshes.append((sh.query(device), False))
        analytic = np.asarray(rows, dtype=np.float64).reshape(-1, 8)
        return Barriers(box_container, tuple(float(v) for v in lo), tuple(float(v) for v in hi), analytic, meshes,
                        INSET * spacing, h, np.asarray(rows_body, dtype=np.int32) if moving else None,
                        np.asarray(mesh_body, dtype=np.int32) if moving else None, slots[0] if box_container else -1,
                        np.asarray(rows_slot, dtype=np.int32), np.asarray(mesh_slot, dtype=np.int32))


_KERNELS: dict = {}


def make_contain_kernel(dtype, layout: str, features, cg, box_container: bool, n_analytic: int, n_meshes: int, moving: bool = False):
    """The put-back pass for one configuration; what a scene lacks is compiled out. `moving`: a solid may move, and is
    tested in its declared frame (where its row or mesh is given), the velocity taken relative to its surface's."""
    key = (dtype, layout, features, cg, box_container, n_analytic > 0, n_meshes > 0, moving)
    if key in _KERNELS:
        return _KERNELS[key]
    vec3 = wp.types.vector(3, dtype)
    xvec, vvec, L = make_layout_funcs(dtype, layout)
    pos, with_pos, vel, with_vel, mass_of = L["pos"], L["with_pos"], L["vel"], L["with_vel"], L["mass_of"]
    N = make_nb_funcs(dtype, features.curve, features.table, features.perm, features.cells, cg.row_ranges, features.bcells,
                      features.bshared)
    S, lost = N["S"], N["lost"]
    has_analytic, has_meshes = n_analytic > 0, n_meshes > 0
    zero, one = dtype(0.0), dtype(1.0)

    @wp.func
    def without_along(v: vec3, n: vec3, sign: dtype):
        # drop the velocity component along n whose sign is `sign` (+1: along n, −1: against it)
        vn = wp.dot(v, n)
        if vn * sign > zero:
            return v - vn * n
        return v

    @wp.func
    def give_back(force: wp.array(dtype=wp.vec3d), slot: int, i: int, p: vec3, dv: vec3, m_over_dt: dtype):
        # the reaction of a put-back's impulse m Δv on the solid whose surface made it: a force over the step, and its
        # moment about the origin (the impulse acts along the surface's normal through the put-back position)
        if slot >= 0:
            f = wp.vec3d(-dv * m_over_dt)
            k = i % FORCE_SLOTS
            wp.atomic_add(force, 2 * slot * FORCE_SLOTS + k, f)
            wp.atomic_add(force, (2 * slot + 1) * FORCE_SLOTS + k, wp.cross(wp.vec3d(p), f))

    @wp.func
    def out_of_analytic(p: vec3, kind: int, c: vec3, e: vec3, axis: int):
        # (depth inside, the surface's outward normal there); depth ≤ 0: outside
        r = p - c
        if kind == 0:  # sphere
            dist = wp.length(r)
            n = vec3(zero, one, zero)
            if dist > dtype(1e-12):
                n = r / dist
            return e[0] - dist, n
        if kind == 1:  # box: the nearest face
            best = dtype(1e30)
            n = vec3()
            for k in range(3):
                gap = e[k] - wp.abs(r[k])
                if gap < best:
                    best = gap
                    n = vec3()
                    n[k] = wp.sign(r[k]) if r[k] != zero else one
            return best, n
        # cylinder along `axis`: the side or the nearer cap
        a = r[axis]
        radial = r - vec3()
        radial[axis] = zero
        rho = wp.length(radial)
        side = e[0] - rho
        cap = e[1] - wp.abs(a)
        if side < cap:
            n = vec3(zero, one, zero)
            if rho > dtype(1e-12):
                n = radial / rho
            return side, n
        n = vec3()
        n[axis] = wp.sign(a) if a != zero else one
        return cap, n

    @wp.func
    def to_local(p: vec3, v: vec3, k: int, bpos: wp.array(dtype=wp.vec3d), brot: wp.array(dtype=wp.mat33d),
                 bvel: wp.array(dtype=wp.vec3d), bomega: wp.array(dtype=wp.vec3d), bc0: wp.array(dtype=wp.vec3d)):
        # a world point and velocity in moving solid k's declared frame, the velocity relative to its surface there
        r = wp.vec3d(wp.float64(p[0]), wp.float64(p[1]), wp.float64(p[2])) - bpos[k]
        u = bvel[k] + wp.cross(bomega[k], r)
        rt = wp.transpose(brot[k])
        q = rt * r + bc0[k]
        w = rt * (wp.vec3d(wp.float64(v[0]), wp.float64(v[1]), wp.float64(v[2])) - u)
        return vec3(dtype(q[0]), dtype(q[1]), dtype(q[2])), vec3(dtype(w[0]), dtype(w[1]), dtype(w[2]))

    @wp.func
    def to_world(q: vec3, w: vec3, k: int, bpos: wp.array(dtype=wp.vec3d), brot: wp.array(dtype=wp.mat33d),
                 bvel: wp.array(dtype=wp.vec3d), bomega: wp.array(dtype=wp.vec3d), bc0: wp.array(dtype=wp.vec3d)):
        r = brot[k] * (wp.vec3d(wp.float64(q[0]), wp.float64(q[1]), wp.float64(q[2])) - bc0[k])
        p = bpos[k] + r
        v = brot[k] * wp.vec3d(wp.float64(w[0]), wp.float64(w[1]), wp.float64(w[2])) + bvel[k] + wp.cross(bomega[k], r)
        return vec3(dtype(p[0]), dtype(p[1]), dtype(p[2])), vec3(dtype(v[0]), dtype(v[1]), dtype(v[2]))

    @cg.kernel
    def contain(
        # Model:
        box_lo: vec3,
        box_hi: vec3,
        analytic: wp.array2d(dtype=dtype),  # Barriers.analytic
        n_analytic: int,
        meshes: wp.array(dtype=wp.uint64),
        mesh_origin: wp.array(dtype=wp.vec3d),  # each mesh's coordinates are about this point (MeshQuery.origin)
        mesh_inside: wp.array(dtype=wp.int32),  # 1: the fluid must stay inside it (a mesh container), 0: outside
        n_meshes: int,
        inset: dtype,
        reach: float,
        mass: dtype,
        wall_slot: int,  # the container's force slot (-1: not measured)
        analytic_slot: wp.array(dtype=wp.int32),  # each analytic row's force slot (-1: not measured)
        mesh_slot: wp.array(dtype=wp.int32),  # each mesh's
        # moving solids (read only when `moving`): each row's and mesh's solid (-1: still), and the solids' poses
        analytic_body: wp.array(dtype=wp.int32),
        mesh_body: wp.array(dtype=wp.int32),
        bpos: wp.array(dtype=wp.vec3d),
        brot: wp.array(dtype=wp.mat33d),
        bvel: wp.array(dtype=wp.vec3d),
        bomega: wp.array(dtype=wp.vec3d),
        bc0: wp.array(dtype=wp.vec3d),
        # State in:
        n_active: wp.array(dtype=wp.int32),
        # Data in:
        nb: S,
        # In:
        dt: dtype,
        # Out:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        counts: wp.array(dtype=wp.int32),  # [PAST_WALLS], [INSIDE_SOLIDS]: put-backs this step
        penetration: wp.array(dtype=wp.float32),  # partial maxima of the depth beyond a surface before its put-back [m]
        speed_front: wp.array(dtype=wp.float32),  # [PARTIALS + slot]: partial maxima of x after the put-back (the surge front)
        flags: wp.array(dtype=wp.int32),  # Counters.RETURNED: put-backs out of solids so far in the run
        force: wp.array(dtype=wp.vec3d),  # per measured solid: partial forces and torques (phases/solid_force.py's layout)
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        if lost(nb, i):
            return
        xo = x[i]
        vo = v[i]
        p = pos(xo)
        vi = vel(vo)
        below = nb.origin - vec3(dtype(0.5) / nb.inv_cell)
        if p[0] < below[0] and p[1] < below[1] and p[2] < below[2]:
            return  # thrown out by `integrate` (FailurePolicy.max_ejected): it leaves the fluid at the next index pass
        walls = int(0)
        solids = int(0)
        deepest = zero
        m_over_dt = mass_of(xo, mass) / dt
        if wp.static(box_container):
            v_in = vec3(vi[0], vi[1], vi[2])  # a copy: vi changes in place below
            for k in range(3):
                lo = box_lo[k] + inset
                hi = box_hi[k] - inset
                if p[k] < lo:
                    deepest = wp.max(deepest, box_lo[k] - p[k])
                    p[k] = lo
                    vi[k] = wp.max(vi[k], zero)
                    walls = 1
                elif p[k] > hi:
                    deepest = wp.max(deepest, p[k] - box_hi[k])
                    p[k] = hi
                    vi[k] = wp.min(vi[k], zero)
                    walls = 1
            if walls > 0:
                give_back(force, wall_slot, i, p, vi - v_in, m_over_dt)
        if wp.static(has_analytic):
            for s in range(n_analytic):
                c = vec3(analytic[s, 1], analytic[s, 2], analytic[s, 3])
                e = vec3(analytic[s, 4], analytic[s, 5], analytic[s, 6])
                kind = int(analytic[s, 0])
                axis = int(analytic[s, 7])
                pl = p
                vl = vi
                kb = int(-1)
                if wp.static(moving):
                    kb = analytic_body[s]
                    if kb >= 0:
                        pl, vl = to_local(p, vi, kb, bpos, brot, bvel, bomega, bc0)
                depth, n = out_of_analytic(pl, kind, c, e, axis)
                if depth > zero:
                    v_in = vi
                    deepest = wp.max(deepest, depth)
                    pl = pl + n * (depth + inset)
                    vl = without_along(vl, n, -one)
                    solids = 1
                    if wp.static(moving):
                        if kb >= 0:
                            p, vi = to_world(pl, vl, kb, bpos, brot, bvel, bomega, bc0)
                        else:
                            p = pl
                            vi = vl
                    else:
                        p = pl
                        vi = vl
                    give_back(force, analytic_slot[s], i, p, vi - v_in, m_over_dt)
        if wp.static(has_meshes):
            for s in range(n_meshes):
                o = mesh_origin[s]
                keep_inside = mesh_inside[s] == 1
                kb = int(-1)
                pw = p
                vw = vi
                if wp.static(moving):
                    kb = mesh_body[s]
                    if kb >= 0:
                        p, vi = to_local(pw, vw, kb, bpos, brot, bvel, bomega, bc0)
                side = dtype(1.0)  # +1: the fluid belongs outside the mesh
                if keep_inside:
                    side = dtype(-1.0)
                end = wp.vec3(float(p[0] - dtype(o[0])), float(p[1] - dtype(o[1])), float(p[2] - dtype(o[2])))
                step = wp.vec3(float(vi[0] * dt), float(vi[1] * dt), float(vi[2] * dt))
                start = end - step
                hit = False
                span = wp.length(step)
                if span > 0.0:
                    ray = wp.mesh_query_ray(meshes[s], start, step / span, span)
                    # crossed into the forbidden side: the face's normal points to the allowed side as seen from the start
                    if ray.result and wp.dot(step, ray.normal) * float(side) < 0.0:
                        t = wp.max(ray.t - float(inset), 0.0)
                        q = start + step / span * t
                        n = vec3(dtype(ray.normal[0]), dtype(ray.normal[1]), dtype(ray.normal[2])) * side
                        p = vec3(dtype(q[0]) + dtype(o[0]), dtype(q[1]) + dtype(o[1]), dtype(q[2]) + dtype(o[2]))
                        deepest = wp.max(deepest, dtype(span - ray.t) * wp.abs(dtype(wp.dot(step / span, ray.normal))))
                        vi = without_along(vi, n, -one)
                        hit = True
                if not hit:
                    qp = wp.mesh_query_point_sign_winding_number(meshes[s], end, reach, 2.0, 0.5)
                    if qp.result:
                        inside = qp.sign < 0.0
                        if inside != keep_inside:
                            c = wp.mesh_eval_position(meshes[s], qp.face, qp.u, qp.v)
                            gap = c - end
                            g = wp.length(gap)
                            n = vec3(dtype(gap[0]), dtype(gap[1]), dtype(gap[2]))
                            if g > 0.0:
                                n = n / dtype(g)
                            else:
                                fn = wp.mesh_eval_face_normal(meshes[s], qp.face)
                                n = vec3(dtype(fn[0]), dtype(fn[1]), dtype(fn[2])) * side
                            deepest = wp.max(deepest, dtype(g))
                            p = vec3(dtype(c[0]) + dtype(o[0]), dtype(c[1]) + dtype(o[1]), dtype(c[2]) + dtype(o[2])) + n * inset
                            vi = without_along(vi, n, -one)
                            hit = True
                if hit:
                    if keep_inside:
                        walls = 1
                    else:
                        solids = 1
                if wp.static(moving):
                    if kb >= 0:
                        if hit:
                            p, vi = to_world(p, vi, kb, bpos, brot, bvel, bomega, bc0)
                        else:
                            p = pw
                            vi = vw
                if hit:
                    give_back(force, mesh_slot[s], i, p, vi - vw, m_over_dt)
        wp.atomic_max(speed_front, PARTIALS + i % PARTIALS, wp.float32(p[0]))
        if walls + solids == 0:
            return
        x[i] = with_pos(xo, p)
        v[i] = with_vel(vo, vi)
        if walls > 0:
            wp.atomic_add(counts, PAST_WALLS, 1)
        if solids > 0:
            wp.atomic_add(counts, INSIDE_SOLIDS, 1)
            wp.atomic_add(flags, RETURNED, 1)
        wp.atomic_max(penetration, i % PENETRATION_SLOTS, wp.float32(deepest))

    _KERNELS[key] = contain
    return contain


class Containment:
    """The put-back pass of one simulation: its kernel and the declared surfaces on the device (the step's counters
    are `Data.contained` and `Data.penetration`)."""

    def __init__(self, barriers: Barriers, dtype, layout: str, features, cg, device: str, moving=None):
        """`moving`: the scene's `MovingBoundary` (its poses), or None when nothing moves."""
        self.barriers, self.dtype, self.device = barriers, dtype, device
        b = barriers
        self.moving = moving
        self.kernel = make_contain_kernel(dtype, layout, features, cg, b.box_container, len(b.analytic), len(b.meshes), moving is not None)
        one = np.full(1, -1, dtype=np.int32)
        self.analytic_body = wp.array(b.analytic_body if moving is not None and len(b.analytic_body) else one, device=device)
        self.mesh_body = wp.array(b.mesh_body if moving is not None and len(b.mesh_body) else one, device=device)
        if moving is None:
            self.poses = dict(bpos=wp.zeros(1, dtype=wp.vec3d, device=device), brot=wp.zeros(1, dtype=wp.mat33d, device=device),
                              bvel=wp.zeros(1, dtype=wp.vec3d, device=device), bomega=wp.zeros(1, dtype=wp.vec3d, device=device),
                              bc0=wp.zeros(1, dtype=wp.vec3d, device=device))
        else:
            self.poses = dict(bpos=moving.pos, brot=moving.rot, bvel=moving.vel, bomega=moving.omega, bc0=moving.c0)
        vec3 = wp.types.vector(3, dtype)
        self.box_lo, self.box_hi = vec3(*b.box_lo), vec3(*b.box_hi)
        rows = b.analytic if len(b.analytic) else np.zeros((1, 8))
        self.analytic = wp.array(rows, dtype=dtype, device=device)
        self.mesh_ids = wp.array([q.mesh.id for q, _ in b.meshes] or [0], dtype=wp.uint64, device=device)
        self.mesh_origin = wp.array([q.origin for q, _ in b.meshes] or [(0.0, 0.0, 0.0)], dtype=wp.vec3d, device=device)
        self.mesh_inside = wp.array([int(inside) for _, inside in b.meshes] or [0], dtype=wp.int32, device=device)
        self.analytic_slot = wp.array(b.analytic_slot if b.analytic_slot is not None and len(b.analytic_slot) else [-1], dtype=wp.int32,
                                      device=device)
        self.mesh_slot = wp.array(b.mesh_slot if b.mesh_slot is not None and len(b.mesh_slot) else [-1], dtype=wp.int32, device=device)

    def args(self) -> dict:
        b, T = self.barriers, self.dtype
        return dict(box_lo=self.box_lo, box_hi=self.box_hi, analytic=self.analytic, n_analytic=len(b.analytic),
                    meshes=self.mesh_ids, mesh_origin=self.mesh_origin, mesh_inside=self.mesh_inside, n_meshes=len(b.meshes),
                    inset=T(b.inset), reach=float(b.reach), wall_slot=int(b.wall_slot), analytic_slot=self.analytic_slot,
                    mesh_slot=self.mesh_slot, analytic_body=self.analytic_body, mesh_body=self.mesh_body, **self.poses)
