"""The host side of a scene's moving solids: where each is at the start of a step, and, for a body, the step after.

A solid on a prescribed path (`motion`) is placed at its pose at the step's start time t, with the velocity that takes
it to its pose at t + Δt. A body (`body`) is a `RigidBody`: after each fluid step it integrates the force and torque
the fluid exerted on it in that step (the reaction of the boundary's push on the fluid, as measured for every solid),
its weight and its moorings, then resolves its contacts. During the scene's settling phase a body is held still.

Contacts (docs/scenes.md, "Dynamic solids"): a body's boundary particles stand (½ − offset)·d behind its surface,
so its surface meets another solid's where one of them comes nearer than that to the other's declared surface (or
beyond the container's). The body is moved out by the deepest such particle's depth along the other surface's normal
there, and an impulse at the centre of the particles within half a spacing of the deepest removes the approaching relative velocity
(times 1 + restitution) there; no friction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .body_spec import BodySpec
from .geometry import Sphere
from .rigid_body import MassProperties, RigidBody, mass_properties, quat_rotvec_between, quat_to_matrix

IDENTITY_Q = np.array([1.0, 0.0, 0.0, 0.0])


def reference_point(solid) -> np.ndarray:
    """The point a moving solid's pose is given about: a body's centre of mass, a path's declared centre."""
    body = getattr(solid, "body", None)
    if body is not None:
        return mass_properties(solid.shape, 1.0).center
    return np.asarray(solid.center, dtype=np.float64)


def body_mass_properties(spec: BodySpec, shape) -> MassProperties:
    unit = mass_properties(shape, 1.0)
    rho = spec.density if spec.density is not None else spec.mass / (unit.mass)
    return MassProperties(unit.mass * rho, unit.center, unit.inertia * rho)


@dataclass
class MovingSolid:
    name: str
    slot: int  # its force slot (-1: not measured)
    shape: object  # the declared shape
    c0: np.ndarray  # its reference point where declared
    ref: np.ndarray  # its boundary particles as offsets from c0 [m]
    depth: float  # how far its particles stand behind its surface [m]
    volume: float
    motion: object | None = None
    body: RigidBody | None = None
    spec: BodySpec | None = None
    # the pose at the current step's start
    x: np.ndarray | None = None
    q: np.ndarray | None = None
    v: np.ndarray | None = None
    omega: np.ndarray | None = None

    def point_velocity(self, p) -> np.ndarray:
        return self.v + np.cross(self.omega, np.asarray(p) - self.x)

    def to_body(self, p: np.ndarray) -> np.ndarray:
        """World points in the declared frame (where its shape is defined)."""
        return (p - self.x) @ quat_to_matrix(self.q) + self.c0


class Bodies:
    """Every moving solid of one simulation (host, float64)."""

    def __init__(self, setup, model):
        self.setup, self.model = setup, model
        self.spacing = setup.spacing
        self.gravity = np.asarray(model.gravity, dtype=np.float64)
        self.rho0 = model.rho0
        self.solids: list[MovingSolid] = []
        self.still = []  # (shape, depth) of every solid that does not move, the container first
        for solid, info in zip(setup.solids, model.solids):
            motion, body = getattr(solid, "motion", None), getattr(solid, "body", None)
            depth = getattr(solid, "depth", 0.5 * self.spacing)
            if motion is None and body is None:
                if solid.kind != "open":  # an open domain's bounds hold nothing in, bodies neither
                    self.still.append((solid.name, solid.shape, depth))
                continue
            c0 = reference_point(solid)
            ms = MovingSolid(solid.name, info.index, solid.shape, c0, np.asarray(solid.points) - c0, depth, float(solid.volume or 0.0),
                             motion=motion, spec=body)
            if body is not None:
                mp = body_mass_properties(body, solid.shape)
                ms.body = RigidBody(mp.mass, mp.inertia, c0.copy(), v=np.asarray(body.velocity, dtype=np.float64),
                                    omega=np.asarray(body.angular_velocity, dtype=np.float64), locked=np.asarray(body.fixed_axes),
                                    rotation=body.rotation, added_mass=body.added_mass * self.rho0 * ms.volume)
            self.solids.append(ms)
        self.time = 0.0
        self.contact_impulse = np.zeros(3)  # Σ of the impulses the still solids (container included) gave the bodies [N s]
        self.mooring_impulse = np.zeros(3)  # Σ Δt × the moorings' pull on the bodies [N s]

    @property
    def unforced_impulse(self) -> np.ndarray:
        """Σ over the bodies of the momentum their steps gave beyond the force (`RigidBody.unforced_impulse`) [N s]."""
        return sum((s.body.unforced_impulse for s in self.solids if s.body is not None), np.zeros(3))

    @property
    def dynamic(self) -> bool:
        return any(s.body is not None for s in self.solids)

    # ---------------------------------------------------------------- before a step
    def poses(self, t: float, dt: float, settling: bool):
        """(pos, rot, vel, omega) of every moving solid for the step from t to t + Δt."""
        for s in self.solids:
            if s.body is not None:
                b = s.body
                s.x, s.q = b.x.copy(), b.q.copy()
                s.v, s.omega = (np.zeros(3), np.zeros(3)) if settling else (b.v.copy(), b.omega.copy())
            else:
                d0, q0 = s.motion.pose(t)
                d1, q1 = s.motion.pose(t + dt)
                s.x, s.q = s.c0 + d0, q0
                s.v = (d1 - d0) / dt
                s.omega = quat_rotvec_between(q0, q1) / dt
        self.time = t
        pos = np.array([s.x for s in self.solids])
        rot = np.array([quat_to_matrix(s.q) for s in self.solids])
        vel = np.array([s.v for s in self.solids])
        om = np.array([s.omega for s in self.solids])
        return pos, rot, vel, om

    # ---------------------------------------------------------------- after a step
    def advance(self, forces: dict, torques_origin: dict, dt: float, settling: bool) -> None:
        """Integrate every body over the step just taken, under the fluid's force and torque (about the origin) on it."""
        if settling:
            return
        for s in self.solids:
            b = s.body
            if b is None:
                continue
            f_fluid = np.asarray(forces.get(s.name, (0.0, 0.0, 0.0)), dtype=np.float64)
            t_fluid = np.asarray(torques_origin.get(s.name, (0.0, 0.0, 0.0)), dtype=np.float64) - np.cross(b.x, f_fluid)
            f = f_fluid + b.mass * self.gravity
            tau = t_fluid.copy()
            for line in s.spec.moorings:
                fm, at = self._mooring(s, line)
                f += fm
                tau += np.cross(at - b.x, fm)
                self.mooring_impulse += dt * fm
            b.step(f, tau, dt)
        self._contacts()

    def _mooring(self, s: MovingSolid, line):
        b = s.body
        at = b.x + quat_to_matrix(b.q) @ (np.asarray(line.attach) - s.c0)
        r = np.asarray(line.anchor, dtype=np.float64) - at
        length = float(np.linalg.norm(r))
        if length <= line.rest_length or length == 0.0:
            return np.zeros(3), at
        u = r / length
        stretch_rate = -float(b.point_velocity(at) @ u)  # > 0: the line lengthens
        tension = max(0.0, line.stiffness * (length - line.rest_length) + line.damping * stretch_rate)
        return tension * u, at

    def _contacts(self) -> None:
        for a in self.solids:
            if a.body is None:
                continue
            for other in self.still:
                self._contact(a, None, *other)
            for b in self.solids:
                if b is not a:
                    self._contact(a, b, b.name, b.shape, b.depth)

    def _contact(self, a: MovingSolid, b: MovingSolid | None, name: str, shape, depth_b: float) -> None:
        body = a.body
        pts = body.x + a.ref @ quat_to_matrix(body.q).T
        q = pts if b is None else b.to_body(pts)
        container = name == "container"
        sign = -1.0 if container else 1.0  # the side of the other's surface `a` belongs on (+: outside)
        sd = sign * _signed_distance(shape, q)
        depth = a.depth - sd
        k = int(np.argmax(depth))
        if depth[k] <= 0.0:
            return
        n = sign * _normal(shape, q[k], self.spacing)
        if b is not None:
            n = quat_to_matrix(b.q) @ n
        # the contact point: the centre of the particles within half a spacing of the deepest (a face resting flat
        # pushes at its middle, a sphere below its centre, not at whichever scattered particle is deepest)
        p = pts[depth > depth[k] - 0.5 * self.spacing].mean(0)
        if isinstance(a.shape, Sphere):  # its contact normal runs through its centre: no torque from scattered samples
            p = body.x + n * float((p - body.x) @ n)
        other = b.body if b is not None else None
        share = 0.5 if other is not None else 1.0
        body.x = body.x + n * depth[k] * share
        if other is not None:
            other.x = other.x - n * depth[k] * share
        vb = b.point_velocity(p) if b is not None else np.zeros(3)
        vn = float((body.point_velocity(p) - vb) @ n)
        if vn >= 0.0:
            return
        e = a.spec.restitution
        k_sum = body.inverse_mass_along(n, p) + (other.inverse_mass_along(n, p) if other is not None else 0.0)
        if k_sum <= 0.0:
            return
        j = -(1.0 + e) * vn / k_sum * n
        body.apply_impulse(j, p)
        if other is not None:
            other.apply_impulse(-j, p)
        else:
            self.contact_impulse += j

    # ---------------------------------------------------------------- read-outs
    def record(self) -> dict:
        """Each moving solid's pose at the start of the step just taken: position, velocity, orientation, angular velocity."""
        return {s.name: {k: tuple(float(c) for c in getattr(s, k)) for k in ("x", "v", "q", "omega")} for s in self.solids}

    def centers(self) -> dict:
        return {s.name: s.x for s in self.solids}

    def state(self) -> dict:
        return {s.name: s.body.state() for s in self.solids if s.body is not None}

    def restore(self, state: dict) -> None:
        for s in self.solids:
            if s.body is not None and s.name in state:
                s.body.restore(state[s.name])

    def summary(self, records) -> list[dict]:
        """Each moving solid: what it is (a path or a body: mass, inertia), where it started and ended, how far it went."""
        out = []
        for s in self.solids:
            e = {"name": s.name, "moves": "body" if s.body is not None else "motion", "reference_point": s.c0.tolist()}
            if s.body is not None:
                e.update({"mass": s.body.mass, "inertia": s.body.inertia.tolist(), "added_mass": s.body.added_mass})
            poses = [r.bodies[s.name] for r in records if s.name in r.bodies]
            if poses:
                x = np.array([p["x"] for p in poses])
                e.update({"start": x[0].tolist(), "end": x[-1].tolist(), "lowest": x.min(0).tolist(), "highest": x.max(0).tolist(),
                          "end_velocity": list(poses[-1]["v"]), "end_orientation": list(poses[-1]["q"])})
            out.append(e)
        return out


def _signed_distance(shape, q: np.ndarray) -> np.ndarray:
    try:
        return shape.signed_distance(q)
    except TypeError:
        return shape.signed_distance(q, "cpu")


def _normal(shape, p: np.ndarray, spacing: float) -> np.ndarray:
    """The gradient of the shape's signed distance at p (central differences a tenth of a spacing wide)."""
    h = 0.1 * spacing
    probes = np.concatenate([p + h * np.eye(3), p - h * np.eye(3)])
    sd = _signed_distance(shape, probes)
    g = (sd[:3] - sd[3:]) / (2 * h)
    norm = float(np.linalg.norm(g))
    return g / norm if norm > 0 else np.array([0.0, 1.0, 0.0])
