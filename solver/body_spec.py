"""How a solid moves, as a scene file says it: a prescribed path (`motion`) or a rigid body pushed by the fluid (`body`).

A path gives, at each time t, the solid's displacement from its declared placement and its rotation about its
declared centre; `pose(t)` evaluates it. Field meanings, and their SPlisHSPlasH counterparts: docs/scenes.md.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import Field, model_validator

from .rigid_body import quat_from_euler_deg, quat_from_rotvec, quat_slerp
from .strict import Strict

Vec3 = tuple[float, float, float]
ZERO = (0.0, 0.0, 0.0)


class _Path(Strict):
    start: float = Field(0.0, ge=0.0, description="the time [s] the motion starts at; the solid stands at its declared place before")

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(displacement [m], rotation quaternion w, x, y, z) at time t, relative to the declared placement."""
        return self._pose(max(0.0, t - self.start))

    def _pose(self, tau: float):
        raise NotImplementedError


class ConstantVelocity(_Path):
    """Moves at a constant velocity (and turns at a constant angular velocity about its centre) from `start` on."""

    type: Literal["velocity"] = "velocity"
    velocity: Vec3 = Field(ZERO, description="[m/s]")
    angular_velocity: Vec3 = Field(ZERO, description="about its declared centre [rad/s]")

    def _pose(self, tau):
        return np.asarray(self.velocity, dtype=np.float64) * tau, quat_from_rotvec(np.asarray(self.angular_velocity) * tau)


class Sinusoid(_Path):
    """Oscillates on each axis: displacement A_k (sin(2π f_k τ + φ_k) − sin φ_k), τ = t − start (so it starts in place)."""

    type: Literal["sinusoid"] = "sinusoid"
    amplitude: Vec3 = Field(ZERO, description="A per axis [m]")
    frequency: Vec3 = Field(ZERO, description="f per axis [Hz]")
    phase: Vec3 = Field(ZERO, description="φ per axis [rad]")
    angle_amplitude: Vec3 = Field(ZERO, description="rotation about x, y, z by the same law [degrees]")

    def _pose(self, tau):
        f, ph = np.asarray(self.frequency), np.asarray(self.phase)
        wave = np.sin(2 * math.pi * f * tau + ph) - np.sin(ph)
        return np.asarray(self.amplitude) * wave, quat_from_euler_deg(np.asarray(self.angle_amplitude) * wave)


class PathTable(_Path):
    """A table of times and poses, interpolated (positions linearly, rotations along the great arc); held at the ends."""

    type: Literal["table"] = "table"
    times: list[float] = Field(min_length=1, max_length=100_000, description="increasing times [s], from `start`")
    positions: list[Vec3] = Field(description="displacement from the declared placement at each time [m]")
    rotations: list[Vec3] | None = Field(None, description="rotation about x, then y, then z at each time [degrees]; none: no rotation")

    @model_validator(mode="after")
    def _consistent(self) -> PathTable:
        n = len(self.times)
        if len(self.positions) != n or (self.rotations is not None and len(self.rotations) != n):
            raise ValueError("times, positions and rotations must have the same length")
        if any(b <= a for a, b in zip(self.times, self.times[1:])):
            raise ValueError("times must increase")
        return self

    def _pose(self, tau):
        t = np.asarray(self.times)
        p = np.asarray(self.positions, dtype=np.float64)
        rot = [quat_from_euler_deg(r) for r in self.rotations] if self.rotations is not None else None
        if tau <= t[0] or len(t) == 1:
            k, w = 0, 0.0
        elif tau >= t[-1]:
            k, w = len(t) - 2, 1.0
        else:
            k = int(np.searchsorted(t, tau, side="right") - 1)
            w = (tau - t[k]) / (t[k + 1] - t[k])
        if len(t) == 1:
            return p[0].copy(), rot[0] if rot else np.array([1.0, 0.0, 0.0, 0.0])
        q = quat_slerp(rot[k], rot[k + 1], w) if rot else np.array([1.0, 0.0, 0.0, 0.0])
        return (1 - w) * p[k] + w * p[k + 1], q


Motion = Annotated[Union[ConstantVelocity, Sinusoid, PathTable], Field(discriminator="type")]


class Mooring(Strict):
    """A spring line from a fixed anchor to a point of the body: pulls when longer than its rest length, never pushes."""

    anchor: Vec3 = Field(description="the fixed end [m]")
    attach: Vec3 = Field(description="the point of the body it holds, where the body is declared [m]")
    stiffness: float = Field(gt=0.0, description="k [N/m]")
    rest_length: float = Field(0.0, ge=0.0, description="[m]")
    damping: float = Field(0.0, ge=0.0, description="along the line [N s/m]")


class BodySpec(Strict):
    """A rigid body moved by gravity and the fluid's force and torque (and its constraints, contacts and moorings)."""

    density: float | None = Field(None, gt=0.0, description="uniform density [kg/m³] (or give mass)")
    mass: float | None = Field(None, gt=0.0, description="[kg] (or give density); the inertia follows from the shape at uniform density")
    velocity: Vec3 = Field(ZERO, description="initial velocity of its centre of mass [m/s]")
    angular_velocity: Vec3 = Field(ZERO, description="initial angular velocity [rad/s]")
    fixed_axes: tuple[bool, bool, bool] = Field((False, False, False), description="translation along x, y, z held still")
    rotation: Literal["free", "fixed", "x", "y", "z"] = Field(
        "free", description="free, fixed (never turns), or only about its own axis declared along x, y or z")
    added_mass: float = Field(
        0.5, ge=0.0, le=10.0, description="stabilising added mass, × ρ0 × its volume (docs/scenes.md, 'Dynamic solids'); 0: none")
    restitution: float = Field(0.0, ge=0.0, le=1.0, description="of its contacts with the container and other solids")
    moorings: list[Mooring] = Field(default_factory=list, max_length=16, description="spring lines holding it")

    @model_validator(mode="after")
    def _mass_or_density(self) -> BodySpec:
        if (self.density is None) == (self.mass is None):
            raise ValueError("a body needs either density or mass")
        return self
