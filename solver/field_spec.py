"""Animation fields as a scene declares them: in a region (a box, sphere or cylinder, turned and placed) and a time
window, a particle quantity is set from math expressions at the end of every step, as SPlisHSPlasH 2.19's
`AnimationField` sets it (docs/scenes.md, "Animation fields"). The run: solver/animation_fields.py.
"""

from __future__ import annotations

import ast
from typing import Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from . import field_expr
from .emitter_spec import rotation
from .strict import Strict

Vec3 = tuple[float, float, float]
QUANTITIES = ("velocity", "position", "angular_velocity")


class AnimationFieldSpec(Strict):
    """Between `start` and `end`, every fluid particle inside the region gets its `quantity` from `expression_x/y/z`
    (an empty expression leaves that component as it is)."""

    name: str = Field("field", pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,39}$", description="its name in the summary")
    quantity: Literal["velocity", "position", "angular_velocity"] = Field(
        "velocity", description="what is set: the velocity [m/s], the position [m], or the micropolar angular velocity "
        "[rad/s] (physics.vorticity > 0)")
    shape: Literal["box", "sphere", "cylinder"] = Field("box", description="the region: a box of `size`, a sphere of "
                                                         "`radius`, a cylinder of `radius` and `height` along its turned x axis")
    position: Vec3 = Field((0.0, 0.0, 0.0), description="the region's centre [m]")
    axis: Vec3 = Field((1.0, 0.0, 0.0), description="rotation axis of the region")
    angle: float = Field(0.0, description="rotation about `axis` [rad]")
    size: Vec3 = Field((1.0, 1.0, 1.0), description="a box's edge lengths along its turned axes [m]")
    radius: float = Field(0.5, gt=0.0, description="a sphere's or cylinder's radius [m]")
    height: float = Field(1.0, gt=0.0, description="a cylinder's length along its turned x axis [m]")
    expression_x: str = Field("", max_length=field_expr.MAX_LENGTH, description="the x component's expression (docs/scenes.md, "
                              "'Animation fields': the variables t, dt, x, y, z, vx, vy, vz, valuex, valuey, valuez)")
    expression_y: str = Field("", max_length=field_expr.MAX_LENGTH, description="the y component's expression")
    expression_z: str = Field("", max_length=field_expr.MAX_LENGTH, description="the z component's expression")
    start: float = Field(0.0, description="the first step it acts at starts at or after this time [s]")
    end: float | None = Field(None, description="no step that starts after this time is touched [s] (None: to the run's end)")

    @field_validator("size")
    @classmethod
    def _positive(cls, v: Vec3) -> Vec3:
        if any(c <= 0 for c in v):
            raise ValueError("a box's edge lengths must be positive")
        return v

    @field_validator("expression_x", "expression_y", "expression_z")
    @classmethod
    def _expression(cls, v: str) -> str:
        if v.strip():
            try:
                field_expr.parse(v)
            except field_expr.ExpressionError as e:
                raise ValueError(f"{v!r}: {e}") from None
        return v

    @model_validator(mode="after")
    def _window(self) -> AnimationFieldSpec:
        if self.end is not None and self.end < self.start:
            raise ValueError("an animation field's end must not precede its start")
        if not any(e.strip() for e in self.expressions()):
            raise ValueError("an animation field needs at least one expression (expression_x, expression_y, expression_z)")
        return self

    def expressions(self) -> tuple[str, str, str]:
        return self.expression_x, self.expression_y, self.expression_z

    def trees(self) -> list[ast.expr | None]:
        """Each component's checked tree, None where its expression is empty."""
        return [field_expr.parse(e) if e.strip() else None for e in self.expressions()]

    def frame(self) -> np.ndarray:
        """The region's rotation: its columns are the region's axes in world coordinates."""
        return rotation(self.axis, self.angle)

    def active(self, t: float) -> bool:
        """Does the step that starts at t set the quantity (SPlisHSPlasH: startTime ≤ t ≤ endTime)?"""
        return self.start <= t and (self.end is None or t <= self.end)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Which points lie inside the region (strictly, as SPlisHSPlasH's inBox, inSphere, inCylinder)."""
        local = (np.asarray(points, dtype=np.float64) - np.asarray(self.position)) @ self.frame()
        if self.shape == "box":
            return np.all(np.abs(local) < 0.5 * np.asarray(self.size), axis=1)
        if self.shape == "sphere":
            return np.linalg.norm(local, axis=1) < self.radius
        return (np.abs(local[:, 0]) < 0.5 * self.height) & (local[:, 1] ** 2 + local[:, 2] ** 2 < self.radius**2)
