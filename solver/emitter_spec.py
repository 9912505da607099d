"""Emitters as a scene file declares them: inflow of fluid through a rectangle or a disc, layer by layer.

The geometry and the schedule follow SPlisHSPlasH 2.19's `Emitter` (its Emitter.cpp), so a translated scene emits the
same particles at the same times: docs/scenes.md, "Emitters". `layer_offsets` and `emitted_until` are the emitter's own
arithmetic, shared by the run (solver/emitters.py) and the reserve of particle slots a run needs.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from .strict import Strict

Vec3 = tuple[float, float, float]
# SPlisHSPlasH clears the space in front of an emitter from this long before it starts [s] (Emitter.cpp)
CLEAR_AHEAD = 0.25


def rotation(axis, angle: float) -> np.ndarray:
    """The rotation by `angle` [rad] about `axis` (normalised; a zero axis: none)."""
    a = np.asarray(axis, dtype=np.float64)
    n = float(np.linalg.norm(a))
    if angle == 0.0 or n == 0.0:
        return np.eye(3)
    a = a / n
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


class EmitterSpec(Strict):
    """Fluid enters through a rectangle (`box`) or a disc (`circle`) of particles one spacing apart, a layer every d/speed
    seconds, moving at `speed` along the emitter's direction: its local x axis turned by `angle` about `axis`."""

    name: str = Field("emitter", pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,39}$", description="its name in the summary")
    shape: Literal["box", "circle"] = Field("box", description="box: width × height particles; circle: the lattice points "
                                            "of a width × width square within a disc of diameter width·d")
    position: Vec3 = Field(description="the centre of the emitting face [m]")
    axis: Vec3 = Field((0.0, 0.0, 1.0), description="rotation axis of the emitter")
    angle: float = Field(0.0, description="rotation about `axis` [rad]: the direction is the turned x axis, the width runs along "
                         "the turned z axis, the height along the turned y axis")
    width: int = Field(5, ge=1, le=10_000, description="particles across (a circle's diameter in spacings)")
    height: int = Field(5, ge=1, le=10_000, description="particles up (box only)")
    speed: float = Field(1.0, gt=0.0, le=1000.0, description="speed of the emitted fluid [m/s]")
    start: float = Field(0.0, ge=0.0, description="the first layer's time [s]")
    end: float | None = Field(None, ge=0.0, description="no layer after this time [s] (None: until the run ends)")
    phase: str | None = Field(None, pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,39}$",
                              description="the fluid it emits: a name of physics.phases (None: the fluid of physics.rest_density)")

    @model_validator(mode="after")
    def _window(self) -> EmitterSpec:
        if self.end is not None and self.end < self.start:
            raise ValueError("an emitter's end must not precede its start")
        return self

    def frame(self) -> np.ndarray:
        """Columns: the direction, the height axis, the width axis."""
        return rotation(self.axis, self.angle)

    def direction(self) -> np.ndarray:
        return self.frame()[:, 0]

    def layer_offsets(self, spacing: float) -> np.ndarray:
        """(k, 3): one layer's particles about `position` in world axes (SPlisHSPlasH's lattice, centred on the face)."""
        d, w = spacing, self.width
        h = self.height if self.shape == "box" else self.width
        a = (np.arange(w) * d - 0.5 * (w - 1) * d)  # along the width axis
        b = (np.arange(h) * d - 0.5 * (h - 1) * d)  # along the height axis
        aa, bb = np.meshgrid(a, b, indexing="ij")
        aa, bb = aa.ravel(), bb.ravel()
        if self.shape == "circle":
            r = 0.5 * w * d
            keep = aa * aa + bb * bb <= r * r * (1 + 1e-12)
            aa, bb = aa[keep], bb[keep]
        R = self.frame()
        return np.outer(aa, R[:, 2]) + np.outer(bb, R[:, 1])

    def per_layer(self, spacing: float) -> int:
        return len(self.layer_offsets(spacing))

    def layer_interval(self, spacing: float) -> float:
        return spacing / self.speed

    def layers_until(self, t: float, spacing: float) -> int:
        """Layers emitted at times start + k·d/speed ≤ min(t, end), k = 0, 1, … (an upper bound: a layer is emitted at the
        first step whose start reaches its time)."""
        stop = t if self.end is None else min(t, self.end)
        if stop < self.start:
            return 0
        return int(math.floor((stop - self.start) / self.layer_interval(spacing) + 1e-9)) + 1

    def region(self, spacing: float, h: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(centre, half sizes along the frame's columns: direction, height, width) of the space in front of the emitter whose
        particles are moved out at its speed: SPlisHSPlasH's animation box for Akinci boundaries (Emitter::getSize), from
        half a support radius h (2d unless given) behind the face to 1.5 h ahead, one spacing wider than the layer on each side. A
        circle's is a cylinder of radius ½·width·d + d (its height and width half sizes)."""
        h = 2.0 * spacing if h is None else h
        centre = np.asarray(self.position, dtype=np.float64) + 0.5 * h * self.direction()
        if self.shape == "box":
            half = np.array([h, 0.5 * self.height * spacing + spacing, 0.5 * self.width * spacing + spacing])
        else:
            r = 0.5 * self.width * spacing + spacing
            half = np.array([h, r, r])
        return centre, half
