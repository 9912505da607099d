"""The scenes: initial fluid particles and solids for each `SceneSpec`.

Fluid starts on a regular grid of spacing d with particles at (i + ½)d from the container's
walls (so the first layer is one spacing from the wall particles, which sit d/2 behind the wall).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import config
from .boundary import Solid, box_cell_volume, sample_box_container, sample_sphere


@dataclass
class Setup:
    fluid: np.ndarray  # (n, 3) float64 positions
    solids: list[Solid]
    box_lo: tuple[float, float, float]
    box_hi: tuple[float, float, float]
    spacing: float
    settle_time: float = 0.0
    settle_damping: float = 0.0
    track_front: bool = False
    keep_out_of_spheres: bool = False  # put back fluid particles that cross a sphere's shell, every step
    info: dict = field(default_factory=dict)


# Fluid lattice points closer than this many spacings to the sphere surface are left out: at 0.5 (one
# spacing from its particles) the lattice leaves gaps up to a spacing wide that the fluid falls into
# at 1–2 m/s; at 0.25 the start is tighter and calmer.
SPHERE_GAP = 0.25


def lattice(lo, hi, spacing: float) -> np.ndarray:
    """Points (i + ½)·d inside the block [lo, hi]."""
    lo = np.asarray(lo, dtype=np.float64)
    n = np.floor((np.asarray(hi, dtype=np.float64) - lo) / spacing + 1e-4).astype(int)
    axes = [lo[k] + (np.arange(n[k]) + 0.5) * spacing for k in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)


def lattice_count(lo, hi, spacing: float) -> int:
    n = np.floor((np.asarray(hi, dtype=np.float64) - np.asarray(lo, dtype=np.float64)) / spacing + 1e-4)
    return int(np.prod(np.maximum(n, 0)))


def container(box, spacing) -> Solid:
    # The walls continue the fluid's lattice half a spacing outside the box, so each wall particle
    # stands for one lattice cell: with that volume, fluid on the lattice is at exactly the interior
    # density next to faces, edges and corners alike (Akinci's 1/ΣW under-weights the particles
    # next to an edge, leaving edge fluid 0.6 % and corner fluid 1.4 % under-dense).
    pts = sample_box_container((0, 0, 0), box, spacing)
    return Solid("container", "box", pts, probed=False, volumes=np.full(len(pts), box_cell_volume((0, 0, 0), box, spacing)))


def build(scene) -> Setup:
    d = scene.spacing
    if isinstance(scene, config.DamBreak):
        fluid = lattice((0, 0, 0), scene.fluid, d)
        return Setup(fluid, [container(scene.box, d)], (0, 0, 0), tuple(scene.box), d, track_front=True)
    if isinstance(scene, config.Hydrostatic):
        fluid = lattice((0, 0, 0), (scene.box[0], scene.fluid_height, scene.box[2]), d)
        return Setup(fluid, [container(scene.box, d)], (0, 0, 0), tuple(scene.box), d,
                     settle_time=scene.settle_time, settle_damping=scene.settle_damping)
    if isinstance(scene, config.ImmersedSphere):
        c = np.asarray(scene.center or (scene.box[0] / 2, scene.fluid_height / 2, scene.box[2] / 2))
        fluid = lattice((0, 0, 0), (scene.box[0], scene.fluid_height, scene.box[2]), d)
        # lattice points inside the sphere, or within SPHERE_GAP spacings of its surface, are left out
        fluid = fluid[np.linalg.norm(fluid - c, axis=1) >= scene.radius + SPHERE_GAP * d]
        sphere = Solid("sphere", "sphere", sample_sphere(c, scene.radius, d, scene.shell_offset), probed=True, center=tuple(c), radius=scene.radius)
        return Setup(fluid, [container(scene.box, d), sphere], (0, 0, 0), tuple(scene.box), d,
                     settle_time=scene.settle_time, settle_damping=scene.settle_damping, keep_out_of_spheres=scene.keep_fluid_out)
    raise TypeError(f"unknown scene {type(scene).__name__}")


def estimate_counts(scene) -> tuple[int, int]:
    """(fluid, boundary) particle counts without building the scene, for the memory check.

    Plain floats, so an absurd spacing gives an absurd (refusable) count, not an overflow."""
    d = float(scene.spacing)
    box = [float(v) for v in scene.box]
    n = [round((b + d) / d) + 1.0 for b in box]
    boundary = math.prod(n) - math.prod(max(k - 2.0, 0.0) for k in n)
    if isinstance(scene, config.DamBreak):
        fluid = math.prod(math.floor(f / d + 1e-4) for f in scene.fluid)
    else:
        fluid = math.floor(box[0] / d + 1e-4) * math.floor(scene.fluid_height / d + 1e-4) * math.floor(box[2] / d + 1e-4)
        if isinstance(scene, config.ImmersedSphere):
            fluid -= 4 / 3 * math.pi * (scene.radius + SPHERE_GAP * d) ** 3 / d**3
            boundary += 4 * math.pi * scene.radius**2 / d**2
    cap = 1e18
    return int(min(max(fluid, 0), cap)), int(min(boundary, cap))


def describe() -> dict:
    """Every scene kind and preset with its parameters, defaults and descriptions."""
    out = {}
    for kind, model in config.SCENE_MODELS.items():
        out[kind] = {
            "doc": (model.__doc__ or "").strip(),
            "fields": {
                name: {"default": f.default, "description": f.description or ""}
                for name, f in model.model_fields.items()
                if name != "kind"
            },
        }
    return {"kinds": out, "presets": config.PRESETS}


def derived_params(scene, setup: Setup) -> dict:
    """`SolverParams` values a scene derives from its own geometry (depth H, spacing d, ...), keyed by field name.

    The hook for scene-dependent defaults (docs/solver.md, "Scene-derived defaults"): they apply only to fields
    the job leaves unset, so an explicit setting always wins. No scene derives any today.
    """
    return {}


def with_derived_params(spec, setup: Setup):
    """The job's live parameters with the scene's derived values filled into the fields the job left unset."""
    derived = {k: v for k, v in derived_params(spec.scene, setup).items() if k not in spec.params.model_fields_set}
    if not derived:
        return spec.params.model_copy()
    return type(spec.params).model_validate(spec.params.model_dump() | derived)
