"""Rigid-body mechanics of the lab's moving solids, on the host in float64: mass properties, quaternions, one step.

Mass properties come from the solid's shape at uniform density (analytic for a sphere, box and cylinder; a closed
mesh's by the divergence theorem over its faces' tetrahedra to the origin). The step is symplectic Euler on the
momenta: p += Δt F, L += Δt τ, then x += Δt p/m and q turns by the new ω = R I⁻¹ Rᵀ L over Δt (the exact rotation by
|ω|Δt, normalised), which keeps L exactly without torque and the energy bounded (tests/test_rigid_body.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .geometry import Box, Cylinder, MeshShape, Sphere

# ---------------------------------------------------------------- quaternions (w, x, y, z)

def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def quat_from_rotvec(r) -> np.ndarray:
    """The rotation by |r| radians about r."""
    r = np.asarray(r, dtype=np.float64)
    a = float(np.linalg.norm(r))
    if a < 1e-300:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return np.concatenate([[math.cos(0.5 * a)], math.sin(0.5 * a) * r / a])


def quat_from_euler_deg(angles) -> np.ndarray:
    """Rotations about x, then y, then z (fixed axes), in degrees."""
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for k, a in enumerate(angles):
        axis = np.zeros(3)
        axis[k] = math.radians(float(a))
        q = quat_mul(quat_from_rotvec(axis), q)
    return q


def quat_to_matrix(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def quat_slerp(a, b, t: float) -> np.ndarray:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    d = float(a @ b)
    if d < 0.0:
        b, d = -b, -d
    if d > 0.9995:
        q = a + t * (b - a)
        return q / np.linalg.norm(q)
    th = math.acos(min(1.0, d))
    return (math.sin((1 - t) * th) * a + math.sin(t * th) * b) / math.sin(th)


def quat_rotvec_between(a, b) -> np.ndarray:
    """The rotation vector r with quat_from_rotvec(r) · a = b (the shorter way)."""
    d = quat_mul(np.asarray(b, dtype=np.float64), np.array([a[0], -a[1], -a[2], -a[3]]))
    if d[0] < 0.0:
        d = -d
    s = float(np.linalg.norm(d[1:]))
    if s < 1e-300:
        return np.zeros(3)
    return 2.0 * math.atan2(s, d[0]) * d[1:] / s


# ---------------------------------------------------------------- mass properties

@dataclass(frozen=True)
class MassProperties:
    mass: float  # [kg]
    center: np.ndarray  # centre of mass [m]
    inertia: np.ndarray  # (3, 3) about the centre of mass, in the world axes of the declared shape [kg m²]


def mesh_mass_properties(vertices: np.ndarray, faces: np.ndarray, density: float) -> MassProperties:
    """A closed, outward-oriented triangle mesh's: Σ over faces of the tetrahedron (origin, a, b, c), whose second
    moments ∫ x_i x_j dV = V/20 (Σ_k a_i a_j over the four corners + (Σ a_i)(Σ a_j)) follow from the divergence theorem."""
    v = np.asarray(vertices, dtype=np.float64)
    o = v.mean(0)  # about the centroid of the vertices: fewer cancelling digits
    t = v[np.asarray(faces)] - o
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    volume = float(vol.sum())
    if volume <= 0.0:
        raise ValueError("the mesh encloses no volume (not closed, or its faces point inward)")
    com = (vol[:, None] * (a + b + c) / 4.0).sum(0) / volume
    s = a + b + c
    second = (vol[:, None, None] / 20.0 * (np.einsum("ni,nj->nij", a, a) + np.einsum("ni,nj->nij", b, b)
                                           + np.einsum("ni,nj->nij", c, c) + np.einsum("ni,nj->nij", s, s))).sum(0)
    second = second - volume * np.outer(com, com)  # about the centre of mass
    inertia = density * (np.trace(second) * np.eye(3) - second)
    return MassProperties(density * volume, com + o, inertia)


def mass_properties(shape, density: float) -> MassProperties:
    """Mass, centre of mass and inertia of a solid of uniform `density` [kg/m³]."""
    if isinstance(shape, Sphere):
        m = density * shape.volume()
        return MassProperties(m, shape.center.copy(), np.eye(3) * 0.4 * m * shape.radius**2)
    if isinstance(shape, Box):
        size = shape.hi - shape.lo
        m = density * shape.volume()
        sq = size**2
        return MassProperties(m, 0.5 * (shape.lo + shape.hi), np.diag([sq[1] + sq[2], sq[0] + sq[2], sq[0] + sq[1]]) * m / 12.0)
    if isinstance(shape, Cylinder):
        m = density * shape.volume()
        side = m * (3.0 * shape.radius**2 + shape.height**2) / 12.0
        d = np.full(3, side)
        d[shape.k] = 0.5 * m * shape.radius**2
        return MassProperties(m, shape.center.copy(), np.diag(d))
    if isinstance(shape, MeshShape):
        return mesh_mass_properties(shape.mesh.vertices, shape.mesh.faces, density)
    raise TypeError(f"no mass properties for {type(shape).__name__}")


# ---------------------------------------------------------------- the body

@dataclass
class RigidBody:
    """A rigid body's state: position of its centre of mass, orientation (from the declared pose), momenta.

    `locked`: translation axes held still (1: locked); `rotation`: "free", "fixed", or an axis "x"/"y"/"z" it may
    turn about alone. `added_mass` [kg]: the stabilising mass of `step` (docs/scenes.md, "Dynamic solids")."""

    mass: float
    inertia: np.ndarray  # body-frame inertia about the centre of mass (the declared orientation's axes)
    x: np.ndarray
    q: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    omega: np.ndarray = field(default_factory=lambda: np.zeros(3))
    locked: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=bool))
    rotation: str = "free"
    added_mass: float = 0.0
    a_prev: np.ndarray | None = None  # last step's acceleration (the added-mass term); None before the first step

    def __post_init__(self):
        self.inv_inertia = np.linalg.inv(self.inertia)
        # Σ over the steps of m Δv − Δt F: the momentum the step gave beyond the force, the added-mass term's
        # m_a (a_{n−1} − a_n) Δt and a locked axis's hold [N s] (a momentum budget counts it)
        self.unforced_impulse = np.zeros(3)

    @property
    def R(self) -> np.ndarray:
        return quat_to_matrix(self.q)

    def world_inertia(self) -> np.ndarray:
        R = self.R
        return R @ self.inertia @ R.T

    def angular_momentum(self) -> np.ndarray:
        return self.world_inertia() @ self.omega

    def kinetic_energy(self) -> float:
        return 0.5 * self.mass * float(self.v @ self.v) + 0.5 * float(self.omega @ self.angular_momentum())

    def point_velocity(self, p: np.ndarray) -> np.ndarray:
        return self.v + np.cross(self.omega, np.asarray(p) - self.x)

    def step(self, force, torque, dt: float) -> None:
        """Advance by dt under the total force [N] and the torque about the centre of mass [N m].

        The linear update solves (m + m_a) a = F + m_a a_prev: with the fluid's own added-mass reaction lagging a step
        behind the body's acceleration, a light body (m < m_a) would otherwise feed that reaction back amplified each
        step; at a steady acceleration it is m a = F exactly."""
        f = np.asarray(force, dtype=np.float64)
        if self.a_prev is None:  # the first step: no acceleration to lag behind yet
            self.a_prev = f / self.mass
        a = (f + self.added_mass * self.a_prev) / (self.mass + self.added_mass)
        a = np.where(self.locked, 0.0, a)
        self.a_prev = a
        v_new = np.where(self.locked, 0.0, self.v + dt * a)
        self.unforced_impulse = self.unforced_impulse + self.mass * (v_new - self.v) - dt * f
        self.v = v_new
        self.x = self.x + dt * self.v
        tau = np.asarray(torque, dtype=np.float64)
        if self.rotation == "fixed":
            self.omega = np.zeros(3)
            return
        if self.rotation in ("x", "y", "z"):
            axis = self.R[:, "xyz".index(self.rotation)]  # the body's own axis, declared along that coordinate
            iw = float(axis @ self.world_inertia() @ axis)
            w = float(self.omega @ axis) + dt * float(tau @ axis) / iw
            self.omega = w * axis
        else:
            L = self.angular_momentum() + dt * tau
            self.omega = self.world_inv_inertia() @ L
            self.turn(self.omega * dt)
            self.omega = self.world_inv_inertia() @ L  # the same L in the new pose: kept exactly without torque
            return
        self.turn(self.omega * dt)

    def turn(self, rotvec) -> None:
        self.q = quat_mul(quat_from_rotvec(rotvec), self.q)
        self.q /= np.linalg.norm(self.q)

    def apply_impulse(self, j, at) -> None:
        """An impulse j [N s] at the world point `at` (a contact's)."""
        j = np.asarray(j, dtype=np.float64)
        self.v = np.where(self.locked, 0.0, self.v + j / self.mass)
        if self.rotation == "fixed":
            return
        dw = self.world_inv_inertia() @ np.cross(np.asarray(at) - self.x, j)
        if self.rotation in ("x", "y", "z"):
            axis = self.R[:, "xyz".index(self.rotation)]
            dw = float(dw @ axis) * axis
        self.omega = self.omega + dw

    def world_inv_inertia(self) -> np.ndarray:
        R = self.R
        return R @ self.inv_inertia @ R.T

    def inverse_mass_along(self, n, at) -> float:
        """1 / the effective mass of the body for an impulse along n at the world point `at`."""
        n = np.asarray(n, dtype=np.float64)
        free = np.where(self.locked, 0.0, n)
        k = float(free @ n) / self.mass
        if self.rotation != "fixed":
            r = np.asarray(at) - self.x
            rn = np.cross(r, n)
            dw = self.world_inv_inertia() @ rn
            if self.rotation in ("x", "y", "z"):
                axis = self.R[:, "xyz".index(self.rotation)]
                dw = float(dw @ axis) * axis
            k += float(np.cross(dw, r) @ n)
        return k

    def state(self) -> dict:
        return {"x": self.x.tolist(), "q": self.q.tolist(), "v": self.v.tolist(), "omega": self.omega.tolist(),
                "a_prev": None if self.a_prev is None else self.a_prev.tolist()}

    def restore(self, s: dict) -> None:
        self.x, self.q, self.v, self.omega = (np.asarray(s[k], dtype=np.float64) for k in ("x", "q", "v", "omega"))
        self.a_prev = None if s.get("a_prev") is None else np.asarray(s["a_prev"], dtype=np.float64)
