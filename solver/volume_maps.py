"""Volume maps (after Bender, Kugelstadt, Weiler and Koschier 2019, "Volume Maps: An Implicit Boundary Representation
for SPH"): a still solid or the container as fields on a grid, in place of boundary particles.

Per map, on a regular grid about its surface: φ, the signed distance to the declared surface (positive on the fluid's
side), and K = ∫ W(x − y) dy over the boundary region, the solid's inside from half a spacing behind its surface on
(where its boundary particles would stand). Each step (`VolumeMaps.sample`, after the neighbour search) every fluid
particle reads K and ∇K by trilinear interpolation and meets the map as one virtual boundary particle x_b, Ψ_b placed so
that Ψ_b W(x_i − x_b) = γρ0·K and Ψ_b ∇W(x_i − x_b) = γρ0·∇K: the boundary's density and its gradient, which the
solver's boundary terms (density, α, Dρ/Dt, the pressure force and the solid's reaction) then read as those of any
boundary particle. γ (`integral_scale`) puts the first layer of the fluid's lattice against a flat wall exactly at rest
density, as `boundary.WALL_GAMMA` does for the walls' particles. A box container is six maps, one a face.
The derivation: docs/algorithm.md, "Volume maps".

The virtual particles live in a tail of the boundary arrays (`bx`, `bpsi`, `bsolid`): map s of fluid slot i at
`len(bx) − n_maps·capacity + s·capacity + i`, so the kernels find them from the arrays' lengths alone.
"""

# no `from __future__ import annotations`: Warp evaluates the kernels' annotations from the closure

from dataclasses import dataclass
from functools import cache

import numpy as np
import warp as wp

from .kernels import reference_w
from .neighbors import make_layout_funcs

# the grid's cell, in spacings (the fields vary over h = 2d)
CELL = 0.5
# the quadrature of K: a cubic lattice of step h/QUAD_STEPS inside the ball, the boundary's indicator smoothed over one step
QUAD_STEPS = 8
# below this K (a fraction of the kernel's whole integral, 1) a map has no virtual particle
MIN_INTEGRAL = 1.0e-6
# the virtual particle no farther than this fraction of h (W vanishes at h, and Ψ = γρ0K/W with it)
MAX_REACH = 0.98
# the boundary region starts this many spacings behind the declared surface (where its particles would stand)
DEPTH = 0.5


def ball_quadrature(h: float) -> tuple[np.ndarray, np.ndarray]:
    """(offsets (q, 3), weights (q,)): a cubic lattice of step δ = h/QUAD_STEPS inside the ball of radius h, each point
    weighted δ³·W(|ξ|) (W vanishes smoothly at the ball's edge: no edge correction needed)."""
    step = h / QUAD_STEPS
    k = np.arange(-QUAD_STEPS, QUAD_STEPS + 1) * step
    pts = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3)
    w = step**3 * reference_w(np.linalg.norm(pts, axis=1), h)
    return pts[w > 0.0], w[w > 0.0]


def kernel_integral(phi_at, nodes: np.ndarray, h: float, chunk: int = 4096) -> np.ndarray:
    """K at `nodes`: ∫ W(x − y) over the boundary region (φ(y) < 0), its indicator smoothed over one quadrature step
    (a plane cutting the ball is then integrated to second order); `phi_at(points) -> φ`."""
    q, w = ball_quadrature(h)
    step = h / QUAD_STEPS
    out = np.empty(len(nodes))
    for a in range(0, len(nodes), chunk):
        p = (nodes[a:a + chunk, None, :] + q[None, :, :]).reshape(-1, 3)
        inside = np.clip(0.5 - phi_at(p) / step, 0.0, 1.0).reshape(-1, len(q))
        out[a:a + chunk] = inside @ w
    return out


SPHERE, CYLINDER, POLYHEDRON = 0, 1, 2
# the directions of the ray quadrature: Gauss–Legendre in cos θ times uniform in the azimuth
RAYS_POLAR, RAYS_AZIMUTH = 32, 64


def ray_quadrature() -> tuple[np.ndarray, np.ndarray]:
    """(directions (n, 3), weights (n,)) over the unit sphere, the weights summing to 4π."""
    mu, wm = np.polynomial.legendre.leggauss(RAYS_POLAR)
    az = (np.arange(RAYS_AZIMUTH) + 0.5) * (2.0 * np.pi / RAYS_AZIMUTH)
    M, A = np.meshgrid(mu, az, indexing="ij")
    s = np.sqrt(1.0 - M**2)
    dirs = np.stack([s * np.cos(A), M, s * np.sin(A)], -1).reshape(-1, 3)
    return dirs, np.repeat(wm * (2.0 * np.pi / RAYS_AZIMUTH), RAYS_AZIMUTH)


@wp.func
def _outer_part(t: wp.float64):
    return t * t * t * (wp.float64(2.0) / wp.float64(3.0) - wp.float64(1.5) * t + wp.float64(1.2) * t * t - t * t * t / wp.float64(3.0))


@wp.func
def _cumulative(q: wp.float64):
    # ∫_0^q w(s) s² ds of the cubic spline's shape w (W = σ w(r/h)): 1/32 at q = 1
    q = wp.clamp(q, wp.float64(0.0), wp.float64(1.0))
    third = wp.float64(1.0) / wp.float64(3.0)
    if q <= wp.float64(0.5):
        return q * q * q * (q * q * q - wp.float64(1.2) * q * q + third)
    half = wp.float64(0.5)
    inner = half * half * half * (half * half * half - wp.float64(1.2) * half * half + third)
    return inner + _outer_part(q) - _outer_part(half)


@wp.func
def _quadratic_span(a: wp.float64, b: wp.float64, c: wp.float64):
    # the t with a t² + 2 b t + c ≤ 0 (a > 0): (t1, t2), empty when t1 > t2
    disc = b * b - a * c
    if disc <= wp.float64(0.0) or a <= wp.float64(0.0):
        return wp.float64(1.0), wp.float64(-1.0)
    r = wp.sqrt(disc)
    return (-b - r) / a, (-b + r) / a


@wp.kernel
def _ray_integral(
    # In:
    nodes: wp.array(dtype=wp.vec3d),
    kind: int,
    c: wp.vec3d,
    e: wp.vec3d,  # sphere: (R', ·, ·); cylinder: (R', H'/2, ·), along `axis`
    axis: int,
    planes: wp.array(dtype=wp.vec4d),  # polyhedron: n·y ≤ b as (n, b)
    dirs: wp.array(dtype=wp.vec3d),
    weight: wp.array(dtype=wp.float64),
    h: wp.float64,
    # Out:
    out: wp.array(dtype=wp.float64),
):
    # K at a node: Σ over directions ω of ∫ W(r) r² dr over the part of the ray x + rω (r < h) inside the convex region
    i = wp.tid()
    x = nodes[i]
    sigma = wp.float64(8.0 / 3.141592653589793)  # σ h³
    total = wp.float64(0.0)
    for k in range(dirs.shape[0]):
        w = dirs[k]
        t1 = wp.float64(0.0)
        t2 = h
        if kind == SPHERE:
            r = x - c
            lo, hi = _quadratic_span(wp.float64(1.0), wp.dot(r, w), wp.dot(r, r) - e[0] * e[0])
            t1 = wp.max(t1, lo)
            t2 = wp.min(t2, hi)
        elif kind == CYLINDER:
            r = x - c
            ra = r[axis]
            wa = w[axis]
            if wp.abs(wa) > wp.float64(1.0e-12):
                s1 = (-e[1] - ra) / wa
                s2 = (e[1] - ra) / wa
                t1 = wp.max(t1, wp.min(s1, s2))
                t2 = wp.min(t2, wp.max(s1, s2))
            elif wp.abs(ra) > e[1]:
                t2 = wp.float64(-1.0)
            rr = wp.vec3d(r[0], r[1], r[2])
            rr[axis] = wp.float64(0.0)
            ww = wp.vec3d(w[0], w[1], w[2])
            ww[axis] = wp.float64(0.0)
            aa = wp.dot(ww, ww)
            if aa > wp.float64(1.0e-12):
                lo, hi = _quadratic_span(aa, wp.dot(rr, ww), wp.dot(rr, rr) - e[0] * e[0])
                t1 = wp.max(t1, lo)
                t2 = wp.min(t2, hi)
            elif wp.dot(rr, rr) > e[0] * e[0]:
                t2 = wp.float64(-1.0)
        else:
            for j in range(planes.shape[0]):
                pl = planes[j]
                n = wp.vec3d(pl[0], pl[1], pl[2])
                g0 = wp.dot(n, x) - pl[3]
                gd = wp.dot(n, w)
                if wp.abs(gd) > wp.float64(1.0e-14):
                    tj = -g0 / gd
                    if gd > wp.float64(0.0):
                        t2 = wp.min(t2, tj)
                    else:
                        t1 = wp.max(t1, tj)
                elif g0 > wp.float64(0.0):
                    t2 = wp.float64(-1.0)
        if t2 > t1:
            total += weight[k] * (_cumulative(t2 / h) - _cumulative(t1 / h))
    out[i] = sigma * total


def region_of(shape, depth: float):
    """(kind, centre, extent, axis, planes) of the convex region `depth` behind a sphere's, box's or cylinder's surface;
    None for any other shape (a mesh: `kernel_integral` on the host)."""
    from .geometry import Box, Cylinder, Sphere

    none = np.zeros((1, 4))
    if isinstance(shape, Sphere):
        return SPHERE, shape.center, (shape.radius - depth, 0.0, 0.0), 0, none
    if isinstance(shape, Cylinder):
        return CYLINDER, shape.center, (shape.radius - depth, 0.5 * shape.height - depth, 0.0), shape.k, none
    if isinstance(shape, Box):
        lo, hi = shape.lo + depth, shape.hi - depth
        planes = [np.r_[-np.eye(3)[k], -lo[k]] for k in range(3)] + [np.r_[np.eye(3)[k], hi[k]] for k in range(3)]
        return POLYHEDRON, np.zeros(3), np.zeros(3), 0, np.array(planes)
    return None


def face_region(box, face: int, depth: float):
    """The convex part of a box container's outside behind face `face` (2·axis + side): at least `depth` beyond its plane
    and farther beyond it than beyond any other face's plane (the planes between two faces' parts bisect the edges)."""
    def beyond(f):  # p_f(y) = n_f·y − b_f: how far y lies beyond face f's plane
        a, side = f // 2, (1.0 if f % 2 else -1.0)
        return side * np.eye(3)[a], side * (box.hi[a] if f % 2 else box.lo[a])

    n_f, b_f = beyond(face)
    planes = [np.r_[-n_f, -(b_f + depth)]]  # p_f ≥ depth
    for j in range(6):
        if j != face and j // 2 != face // 2:
            n_j, b_j = beyond(j)
            planes.append(np.r_[n_j - n_f, b_j - b_f])  # p_j − p_f ≤ 0
    return POLYHEDRON, np.zeros(3), np.zeros(3), 0, np.array(planes)


def region_integral(region, nodes: np.ndarray, h: float, device: str) -> np.ndarray:
    """K of a convex primitive region at `nodes`, by rays on the device (exact along each ray, `ray_quadrature` across)."""
    kind, c, e, axis, planes = region
    dirs, w = ray_quadrature()
    out = wp.zeros(len(nodes), dtype=wp.float64, device=device)
    arrays = [wp.array(nodes, dtype=wp.vec3d, device=device), wp.array(planes, dtype=wp.vec4d, device=device),
              wp.array(dirs, dtype=wp.vec3d, device=device), wp.array(w, dtype=wp.float64, device=device)]
    wp.launch(_ray_integral, len(nodes), inputs=[arrays[0], int(kind), wp.vec3d(*c), wp.vec3d(*e), int(axis), arrays[1], arrays[2],
                                                 arrays[3], float(h), out], device=device)
    return out.numpy()


@cache
def integral_scale() -> float:
    """γ: the fluid's lattice (spacing 1, h = 2) on a flat wall, its first layer half a spacing in front of the surface,
    at exactly unit density with the map's K of the half-space (as `boundary.WALL_GAMMA` for the walls' particles)."""
    h = 2.0
    r = np.arange(-3, 4)
    lattice = np.stack(np.meshgrid(r, r, r, indexing="ij"), -1).reshape(-1, 3).astype(np.float64)
    mass = 1.0 / reference_w(np.linalg.norm(lattice, axis=1), h).sum()  # unit-density lattice
    rho_fluid = mass * reference_w(np.linalg.norm(lattice[lattice[:, 1] >= 0], axis=1), h).sum()
    # the surface half a spacing below, its region DEPTH behind it: the half-space y < −(½ + DEPTH), exact along rays
    k = region_integral((POLYHEDRON, np.zeros(3), np.zeros(3), 0, np.array([[0.0, 1.0, 0.0, -(0.5 + DEPTH)]])),
                        np.zeros((1, 3)), h, "cpu")[0]
    return float((1.0 - rho_fluid) / k)





@dataclass
class VolumeMap:
    """One map's grid: nodes origin + (i, j, k)·cell, φ and V at each (float64, C order over (i, j, k))."""

    name: str
    origin: np.ndarray
    cell: float
    dims: tuple[int, int, int]
    phi: np.ndarray
    integral: np.ndarray  # K
    slot: int  # the force slot of its solid, -1: not measured


def fluid_side_distance(solid, container: bool, device: str):
    """φ(points) of a scene solid (the container: positive inside it; any other solid: positive outside it)."""
    from .geometry import MeshShape

    shape = solid.shape
    sign = -1.0 if container else 1.0

    def phi(p):
        s = shape.signed_distance(p, device) if isinstance(shape, MeshShape) else shape.signed_distance(p)
        return sign * np.asarray(s, dtype=np.float64)

    return phi


def build_map(solid, container: bool, slot: int, spacing: float, h: float, device: str) -> VolumeMap:
    """The map of one scene solid: a grid over its bounds grown by h and two cells, K computed where the ball can meet the
    boundary (|φ| ≤ h plus a cell), the whole kernel's (1) deeper inside it, 0 farther out."""
    cell = CELL * spacing
    lo, hi = (np.asarray(b, dtype=np.float64) for b in solid.shape.bounds())
    grow = 2.0 * cell if container else h + 2.0 * cell
    lo, hi = lo - grow, hi + grow
    dims = tuple(int(n) for n in np.ceil((hi - lo) / cell).astype(int) + 1)
    axes = [lo[k] + cell * np.arange(dims[k]) for k in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    phi_at = fluid_side_distance(solid, container, device)
    phi = phi_at(nodes)
    integral = np.where(phi < 0.0, 1.0, 0.0)
    band = np.abs(phi) <= h + cell
    region = None if container else region_of(solid.shape, DEPTH * spacing)
    if region is not None:
        integral[band] = region_integral(region, nodes[band], h, device)
    else:
        integral[band] = kernel_integral(lambda y: phi_at(y) + DEPTH * spacing, nodes[band], h)
    return VolumeMap(solid.name, lo, cell, dims, phi, integral, slot)


def build_face_maps(box, spacing: float, h: float, device: str) -> list[VolumeMap]:
    """A box container as six maps, one a face: each the part of the outside nearer that face's plane than any other's
    (what the walls' lattice continues as particles behind that face), φ the distance to the face's plane. One map for
    the whole outside would place the volume of two walls behind the nearer one at an edge (1.6 % over-dense there)."""
    cell = CELL * spacing
    out = []
    for f in range(6):
        a, side = f // 2, (1.0 if f % 2 else -1.0)
        plane = box.hi[a] if f % 2 else box.lo[a]
        lo, hi = box.lo - 2.0 * cell, box.hi + 2.0 * cell
        # along its normal: from two cells behind the plane to h and two cells in front of it
        lo[a], hi[a] = (plane - h - 2.0 * cell, plane + 2.0 * cell) if f % 2 else (plane - 2.0 * cell, plane + h + 2.0 * cell)
        dims = tuple(int(n) for n in np.ceil((hi - lo) / cell - 1e-9).astype(int) + 1)
        axes = [lo[k] + cell * np.arange(dims[k]) for k in range(3)]
        nodes = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        phi = -side * (nodes[:, a] - plane)
        integral = region_integral(face_region(box, f, DEPTH * spacing), nodes, h, device)
        out.append(VolumeMap(f"container face {f}", lo, cell, dims, phi, integral, -1))
    return out


def mappable(solid) -> bool:
    """A still solid or a closed container: what a volume map stands for (moving solids keep their particles)."""
    return solid.kind != "open" and getattr(solid, "motion", None) is None and getattr(solid, "body", None) is None


_KERNELS: dict = {}


def make_sample_kernel(dtype, layout: str):
    """The per-step pass: each fluid slot's virtual particle of each map, into the boundary arrays' tail."""
    key = (dtype, layout)
    if key in _KERNELS:
        return _KERNELS[key]
    vec3 = wp.types.vector(3, dtype)
    xvec, _vvec, L = make_layout_funcs(dtype, layout)
    pos = L["pos"]
    zero, one = dtype(0.0), dtype(1.0)

    @wp.func
    def interpolate(field: wp.array(dtype=dtype), first: int, o: vec3, cell: dtype, n3: wp.vec3i, p: vec3):
        # trilinear; (value, inside the grid)
        u = (p - o) / cell
        i0 = int(wp.floor(u[0]))
        j0 = int(wp.floor(u[1]))
        k0 = int(wp.floor(u[2]))
        if i0 < 0 or j0 < 0 or k0 < 0 or i0 >= n3[0] - 1 or j0 >= n3[1] - 1 or k0 >= n3[2] - 1:
            return zero, False
        fx = u[0] - dtype(i0)
        fy = u[1] - dtype(j0)
        fz = u[2] - dtype(k0)
        f = zero
        for c in range(8):
            a = c & 1
            b = (c >> 1) & 1
            e = (c >> 2) & 1
            wx = fx if a == 1 else one - fx
            wy = fy if b == 1 else one - fy
            wz = fz if e == 1 else one - fz
            f += wx * wy * wz * field[first + ((i0 + a) * n3[1] + (j0 + b)) * n3[2] + (k0 + e)]
        return f, True

    @wp.func
    def support_fraction(g: dtype, h: dtype):
        # q = r/h at which |W'|/W = g (the cubic spline: |W'|/W rises from 0 at q = 0 through 6/h at q = ½ to ∞ at q = 1)
        big = g * h
        q = dtype(0.5)
        if big >= dtype(6.0):
            q = one - dtype(3.0) / big
        else:
            lo = zero
            hi = dtype(0.5)
            for _it in range(30):
                mid = dtype(0.5) * (lo + hi)
                if dtype(12.0) * mid - dtype(18.0) * mid * mid < big * (dtype(6.0) * mid * mid * mid - dtype(6.0) * mid * mid + one):
                    lo = mid
                else:
                    hi = mid
            q = dtype(0.5) * (lo + hi)
        return wp.min(q, dtype(MAX_REACH))

    @wp.kernel
    def sample_maps(
        # Model:
        n_maps: int,
        origin: wp.array(dtype=vec3),
        cell: wp.array(dtype=dtype),
        dims: wp.array(dtype=wp.vec3i),
        first: wp.array(dtype=wp.int32),  # each map's first node in phi / integral
        phi: wp.array(dtype=dtype),
        integral: wp.array(dtype=dtype),
        scale: dtype,  # γ·ρ0
        h: dtype,
        # State in:
        x: wp.array(dtype=xvec),
        n_active: wp.array(dtype=wp.int32),
        # Out:
        bx: wp.array(dtype=vec3),
        bpsi: wp.array(dtype=dtype),
    ):
        i = wp.tid()
        cap = x.shape[0]
        base = bx.shape[0] - n_maps * cap
        p = pos(x[i])
        sig = dtype(8.0 / 3.141592653589793) / (h * h * h)
        for s in range(n_maps):
            bi = base + s * cap + i
            psi = zero
            xb = p
            if i < n_active[0]:
                o, c, n3, f0 = origin[s], cell[s], dims[s], first[s]
                f, ok = interpolate(phi, f0, o, c, n3, p)
                k, _in = interpolate(integral, f0, o, c, n3, p)
                if ok and f < h and k > dtype(MIN_INTEGRAL):
                    # ∇K by central differences half a cell wide (the trilinear interpolant's own gradient jumps at the nodes)
                    e = c * dtype(0.5)
                    g = vec3()
                    for j in range(3):
                        dp = vec3()
                        dp[j] = e
                        kp, okp = interpolate(integral, f0, o, c, n3, p + dp)
                        km, okm = interpolate(integral, f0, o, c, n3, p - dp)
                        if not okp:
                            kp = k
                        if not okm:
                            km = k
                        g[j] = (kp - km) / (dtype(2.0) * e)
                    gl = wp.length(g)
                    if gl > zero:
                        # the one particle whose W and ∇W are K and ∇K: at r along ∇K (towards the boundary), Ψ = γρ0·K/W(r)
                        q = support_fraction(gl / k, h)
                        w = dtype(2.0) * (one - q) * (one - q) * (one - q)
                        if q <= dtype(0.5):
                            w = dtype(6.0) * q * q * q - dtype(6.0) * q * q + one
                        xb = p + g * (q * h / gl)
                        psi = scale * k / (sig * w)
            bx[bi] = xb
            bpsi[bi] = psi

    _KERNELS[key] = sample_maps
    return sample_maps


class VolumeMaps:
    """The scene's maps on one device and the boundary arrays with their tail (what the solver's kernels read)."""

    def __init__(self, model, maps: list[VolumeMap], capacity: int, layout: str):
        dev, T = model.device, model.dtype
        self.model, self.n_maps, self.capacity = model, len(maps), capacity
        nb = model.n_boundary
        tail = self.n_maps * capacity
        bx = np.concatenate([model.boundary_points[:nb], np.zeros((tail, 3))])
        bpsi = np.concatenate([model.bpsi.numpy()[:nb].astype(np.float64), np.zeros(tail)])
        bsolid = np.concatenate([model.bsolid.numpy()[:nb], np.repeat(np.array([m.slot for m in maps], dtype=np.int32), capacity)])
        self.bx = wp.array(bx, dtype=model.vec3, device=dev)
        self.bpsi = wp.array(bpsi, dtype=T, device=dev)
        self.bsolid = wp.array(bsolid, dtype=wp.int32, device=dev)
        sizes = [int(np.prod(m.dims)) for m in maps]
        self.origin = wp.array(np.array([m.origin for m in maps]), dtype=model.vec3, device=dev)
        self.cell = wp.array(np.array([m.cell for m in maps]), dtype=T, device=dev)
        self.dims = wp.array(np.array([m.dims for m in maps], dtype=np.int32), dtype=wp.vec3i, device=dev)
        self.first = wp.array(np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int32), dtype=wp.int32, device=dev)
        self.phi = wp.array(np.concatenate([m.phi for m in maps]), dtype=T, device=dev)
        self.integral = wp.array(np.concatenate([m.integral for m in maps]), dtype=T, device=dev)
        self.kernel = make_sample_kernel(T, layout)

    def sample(self, state) -> None:
        """Every fluid slot's virtual particle of every map, from the positions the step's solves will see."""
        m, T = self.model, self.model.dtype
        if state.x.shape[0] != self.capacity:
            raise ValueError(f"volume maps were built for {self.capacity} fluid slots, the state has {state.x.shape[0]}")
        wp.launch(self.kernel, self.capacity, inputs=[self.n_maps, self.origin, self.cell, self.dims, self.first, self.phi,
                                                      self.integral, T(integral_scale() * m.rho0), T(m.h), state.x,
                                                      state.n_active, self.bx, self.bpsi], device=m.device)
