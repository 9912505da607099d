"""The scenes: initial fluid particles and solids for each `SceneSpec`.

Every scene is built from a `SceneDescription` (solver/scene_file.py): the built-in kinds give
theirs (`description()`), and `scene_setup.build_scene` makes the particles. Fluid starts on a
regular grid of spacing d with particles at (i + ½)d from the container's walls (so the first
layer is one spacing from the wall particles, which sit d/2 behind the wall).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydantic_core import to_jsonable_python

from . import config
from .boundary import Solid
from .geometry import MeshShape, Sphere
from .lattice import LatticeBlock
from .scene_file import SceneDescription
from .scene_setup import BuiltSolid, build_scene


@dataclass
class Setup:
    fluid: np.ndarray | LatticeBlock  # (n, 3) float64 positions, or a box block's lattice the device fills
    solids: list[Solid]
    box_lo: tuple[float, float, float]
    box_hi: tuple[float, float, float]
    spacing: float
    settle_time: float = 0.0
    settle_damping: float = 0.0
    track_front: bool = False
    info: dict = field(default_factory=dict)
    velocity: np.ndarray | None = None  # (n, 3) initial fluid velocities [m/s]; None: at rest
    phase: np.ndarray | None = None  # (n,) int32 each fluid particle's phase (physics.phases); None: one fluid


def description_of(scene) -> SceneDescription:
    """Every scene is built from a scene description: the built-in kinds give theirs."""
    return scene if isinstance(scene, SceneDescription) else scene.description()


def _solid(b: BuiltSolid, desc_spacing: float) -> Solid:
    sphere = isinstance(b.shape, Sphere)
    return Solid(b.name, b.kind, b.points, probed=b.measured, center=b.center, radius=b.shape.radius if sphere else None,
                 volumes=b.volumes, volume=b.volume if b.name != "container" else None, shape=b.shape, motion=b.motion, body=b.body,
                 depth=b.depth if b.depth is not None else 0.5 * desc_spacing, layers=b.layers)


def build(scene, device: str = "cpu", phases: list[str] = (), support_ratio: float = 2.0) -> Setup:
    """`phases`: the names of physics.phases, which the blocks name (none: one fluid); `support_ratio`: physics.support_ratio."""
    desc = description_of(scene)
    # a box block in a box tank: no per-particle array on the host (one fluid only)
    b = build_scene(desc, device, lattice_on_device=True, phases=list(phases), support_ratio=support_ratio)
    return Setup(b.fluid, [_solid(b.container, desc.spacing)] + [_solid(s, desc.spacing) for s in b.solids], b.box_lo, b.box_hi, desc.spacing,
                 settle_time=desc.settle_time, settle_damping=desc.settle_damping, track_front=desc.track_front,
                 info={"setup": b.counts}, velocity=b.velocity, phase=b.phase)


def domain(scene) -> tuple[tuple, tuple]:
    """The container's bounds (lo, hi) [m]."""
    if isinstance(scene, SceneDescription):
        lo, hi = scene.container.shape().bounds()
        return tuple(float(v) for v in lo), tuple(float(v) for v in hi)
    return (0.0, 0.0, 0.0), tuple(float(v) for v in scene.box)


def estimate_counts(scene) -> tuple[int, int]:
    """(fluid, boundary) particle counts without building the scene, for the memory check.

    Plain floats, so an absurd spacing gives an absurd (refusable) count, not an overflow."""
    if isinstance(scene, SceneDescription):
        return _estimate_description(scene)
    d = float(scene.spacing)
    box = [float(v) for v in scene.box]
    n = [round((b + d) / d) + 1.0 for b in box]
    boundary = math.prod(n) - math.prod(max(k - 2.0, 0.0) for k in n)
    if isinstance(scene, config.DamBreak):
        fluid = math.prod(math.floor(f / d + 1e-4) for f in scene.fluid)
    else:
        fluid = math.floor(box[0] / d + 1e-4) * math.floor(scene.fluid_height / d + 1e-4) * math.floor(box[2] / d + 1e-4)
        if isinstance(scene, config.ImmersedSphere):
            fluid -= 4 / 3 * math.pi * (scene.radius + SceneDescription.model_fields['clearance'].default * d) ** 3 / d**3
            boundary += 4 * math.pi * scene.radius**2 / d**2
    cap = 1e18
    return int(min(max(fluid, 0), cap)), int(min(boundary, cap))


# boundary particles per d² of surface: boxes, cylinders and spheres are sampled as lattices and rings a spacing apart
# (0.90–1.01 measured), meshes by Poisson-disc thinning (1.18 at R = 14 d); docs/estimates.md
LATTICE_PER_AREA, MESH_PER_AREA = 1.0, 1.2


def _estimate_description(desc: SceneDescription) -> tuple[int, int]:
    # the blocks' volumes over d³ (solids not taken out: an upper bound), the surfaces' areas over d² times their density
    d = float(desc.spacing)
    # an absurd spacing's d³ underflows to 0: its count is then infinite, and refused as such
    shapes = [f.shape.shape() for f in desc.fluids]
    fluid = sum(s.volume() for s in shapes) / d**3 if d**3 > 0 else math.inf
    fluid += sum(getattr(s, "count", 0) for s in shapes)  # particles given one by one
    surfaces = [desc.container.shape()] + [s.shape.shape() for s in desc.solids]
    area = sum(x.to_mesh().area() * (MESH_PER_AREA if isinstance(x, MeshShape) else LATTICE_PER_AREA) for x in surfaces)
    boundary = area / d**2 if d**2 > 0 else math.inf
    cap = 1e18
    return int(min(max(fluid, 0), cap)), int(min(boundary, cap))


def describe() -> dict:
    """Every scene kind and preset with its parameters, defaults and descriptions."""
    out = {}
    for kind, model in config.SCENE_MODELS.items():
        out[kind] = {
            "doc": (model.__doc__ or "").strip(),
            "fields": {
                name: {"default": to_jsonable_python(f.get_default(call_default_factory=True)), "description": f.description or ""}
                for name, f in model.model_fields.items()
                if name != "kind"
            },
        }
    return {"kinds": out, "presets": config.PRESETS}
