"""A `SceneDescription` built into particles: the fluid lattice, each solid's boundary samples.

Fluid fills every block on one lattice, origin + (i + ½)·d from the container's lower corner (so
fluid against a box wall starts one spacing from its particles, as in the built-in scenes). Lattice
points inside a solid or outside the container are left out, and so are those nearer a surface than
`clearance` spacings (a particle overlapping a boundary starts with a spurious pressure): both counted.
The defects a mesh was let through with (`repair: warn`) are listed with the counts, as `warnings`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .boundary import box_cell_volume, kernel_sums, sample_box_container, wall_gamma
from .geometry import Box, Cylinder, GeometryError, Shape, Sphere
from .geometry.shapes import lattice_axes
from .lattice import LatticeBlock
from .scene_file import SceneDescription
from .support import boundary_layers, lattice_mass_factor


@dataclass
class BuiltSolid:
    name: str
    kind: str  # box, sphere, cylinder, mesh
    shape: Shape
    points: np.ndarray  # boundary particles (n, 3)
    measured: bool
    volumes: np.ndarray | None  # known per-particle volumes (a box container's lattice), else Akinci's
    volume: float  # the closed volume [m³]: its buoyancy when fully immersed is ρ0·g·volume
    motion: object | None = None  # its prescribed path, if any (body_spec.Motion)
    body: object | None = None  # its rigid body's settings, if the fluid moves it (body_spec.BodySpec)
    depth: float | None = None  # how far its (first layer of) particles stand behind its surface [m]
    layers: int = 1  # layers of particles a spacing apart (`support.boundary_layers`; a mesh solid keeps one)

    @property
    def center(self) -> tuple[float, float, float]:
        """The point torques are taken about: the centre of a sphere, cylinder or box, the middle of a mesh's bounds."""
        c = getattr(self.shape, "center", None)
        if c is None:
            lo, hi = self.shape.bounds()
            c = 0.5 * (lo + hi)
        return tuple(float(v) for v in c)


@dataclass
class BuiltScene:
    fluid: np.ndarray | LatticeBlock  # (n, 3) positions [m], or a box block's lattice the device fills (`build_scene`)
    container: BuiltSolid
    solids: list[BuiltSolid]
    box_lo: tuple[float, float, float]
    box_hi: tuple[float, float, float]
    counts: dict  # lattice, merged (blocks overlapping), inside (solids or outside the tank), too_close; warnings
    velocity: np.ndarray | None = None  # (n, 3) initial velocities [m/s]; None: all at rest
    phase: np.ndarray | None = None  # (n,) int32 each particle's phase (`fluid_phases`); None: every one of phase 0


def build_container(shape: Shape, spacing: float, device: str, walls: bool = True, measured: bool = False,
                    support_ratio: float = 2.0) -> BuiltSolid:
    if not walls:  # an open domain: its bounds only, no particle and nothing kept in (containment skips it)
        return BuiltSolid("container", "open", shape, np.zeros((0, 3)), False, np.zeros(0), shape.volume())
    if isinstance(shape, Box):
        # the walls continue the fluid's lattice half a spacing outside the box, in as many layers as the support reaches;
        # each particle one lattice cell, as the fluid's mass holds it (m/ρ0: the cell times the lattice's mass factor,
        # 1 at h = 2d; solver/support.py)
        grown = [(shape.lo - k * spacing, shape.hi + k * spacing) for k in range(boundary_layers(support_ratio))]
        layers = [sample_box_container(lo, hi, spacing) for lo, hi in grown]
        vols = [np.full(len(p), box_cell_volume(lo, hi, spacing) * lattice_mass_factor(support_ratio)) for p, (lo, hi) in zip(layers, grown)]
        return BuiltSolid("container", "box", shape, np.concatenate(layers), measured, np.concatenate(vols), shape.volume(),
                          layers=len(layers))
    pts = shape.sample_surface(spacing, 0.5 * spacing, device)
    return BuiltSolid("container", "mesh", shape, pts, measured, None, shape.volume())


def build_solid(spec, spacing: float, device: str, field: str = "solid", support_ratio: float = 2.0) -> BuiltSolid:
    """`field` names the solid's shape in the job (`scene.solids.0.shape`) for the message a refusal gives."""
    shape = spec.shape.shape()
    depth = 0.5 - spec.offset()  # [spacings] behind the surface
    try:
        pts = shape.sample_surface(spacing, -depth * spacing, device)
    except ValueError as e:  # a primitive smaller than the shift
        raise GeometryError(f"{field}: {e}") from None
    if len(pts) == 0:  # the inward offset surface is empty: nowhere is the solid 2·depth thick
        raise GeometryError(
            f"{field}: solid '{spec.name}' gets no boundary particles: they sit {depth:.3g} d = {depth * spacing:.3g} m "
            f"inside its surface, and it is nowhere thicker than twice that ({2 * depth * spacing:.3g} m); make it "
            f"thicker, use a smaller spacing, or a larger shell_offset (up to 0.5: the particles nearer the surface)")
    inner = inner_layers(shape, spacing, depth, boundary_layers(support_ratio), device)
    return BuiltSolid(spec.name, spec.shape.type, shape, np.concatenate([pts, *inner]), spec.measure, None, shape.volume(),
                      spec.motion, spec.body, depth * spacing, 1 + len(inner))


def inner_layers(shape: Shape, spacing: float, depth: float, layers: int, device: str) -> list[np.ndarray]:
    """A primitive's layers behind its first, a spacing apart, as far as it is thick enough for them (a mesh keeps one:
    its thin parts are sampled on their mid-surface)."""
    out = []
    for k in range(1, layers if isinstance(shape, (Box, Sphere, Cylinder)) else 1):
        shift = -(depth + k) * spacing
        if isinstance(shape, Box) and np.any(shape.hi - shape.lo + 2.0 * shift < spacing):
            break
        try:
            pts = shape.sample_surface(spacing, shift, device)
        except ValueError:  # thinner than the shift
            break
        out.append(pts)
    return out


def scene_warnings(desc) -> list[str]:
    """Each defect a mesh of the scene was let through with (repair: warn), prefixed with the field naming the mesh."""
    if not isinstance(desc, SceneDescription):  # a built-in scene's own kind: no mesh
        return []
    shapes = [("scene.container", desc.container)] + [(f"scene.fluids.{i}.shape", f.shape) for i, f in enumerate(desc.fluids)]
    shapes += [(f"scene.solids.{i}.shape", s.shape) for i, s in enumerate(desc.solids)]
    translated = [] if desc.source is None else [f"scene.source: {w}" for w in desc.source.warnings]
    return translated + [f"{field}: {w}" for field, model in shapes for w in model.shape().warnings]


def carve(fluid: np.ndarray, tank: Shape, solids: list[Shape], gap: float, device: str, counts: dict) -> np.ndarray:
    """The lattice points inside the tank and outside every solid, at least `gap` from each surface."""
    keep = np.ones(len(fluid), dtype=bool)
    inside = np.zeros(len(fluid), dtype=bool)
    ins, dist = tank.inside_distance(fluid, device)
    inside |= ~ins
    close = ins & (dist < gap)
    for s in solids:
        ins, dist = s.inside_distance(fluid, device)
        inside |= ins
        close |= ~ins & (dist < gap)
    keep = ~inside & ~close
    counts["inside"] = int(inside.sum())
    counts["too_close"] = int((close & ~inside).sum())
    return fluid if keep.all() else fluid[keep]


def joint_volumes(still: list[BuiltSolid], spacing: float, device: str, support_ratio: float = 2.0) -> None:
    """Akinci's volumes of still solids that may overlap, each particle's kernel sum taken over all of their particles
    together (as SPlisHSPlasH's Akinci boundary sums over every body): where two boundaries overlap or touch, the
    particles of both share the boundary's volume instead of each solid counting its own in full."""
    if len(still) < 2:
        return
    pts = np.concatenate([s.points for s in still])
    # one γ for all: the solids' layers are the same where the support is the same (a mesh's aside, which keeps one)
    vols = wall_gamma(support_ratio, max(s.layers for s in still)) / kernel_sums(pts, support_ratio * spacing, device)
    k = 0
    for s in still:
        s.volumes, k = vols[k:k + len(s.points)], k + len(s.points)


def fills_on_device(desc) -> bool:
    """Whether the scene's fluid is one box block in a box tank with no solid (`box_block_lattice`): what the device
    fills (a moving block whose kept points leave it falls back to the host, `box_block_lattice` says None)."""
    return (isinstance(desc, SceneDescription) and len(desc.fluids) == 1 and not desc.solids
            and type(desc.container.shape()) is Box and type(desc.fluids[0].shape.shape()) is Box)


def box_block_lattice(desc, tank: Shape, gap: float, counts: dict) -> LatticeBlock | None:
    """A scene's one box block in a box tank with no solid, filled and carved axis by axis (solver/lattice.py): the
    points `fill` and `carve` keep, as their axes, with `carve`'s counts; None for any other scene."""
    if not fills_on_device(desc):
        return None
    f = desc.fluids[0]
    block = f.shape.shape()
    lo, _ = tank.bounds()
    axes = lattice_axes(block.lo, block.hi, desc.spacing, lo if f.origin is None else f.origin, whole_cells=True)
    # `Box.inside_distance` of the tank, one column at a time: inside where every column's distance is > 0, kept
    # where every one is also ≥ gap (the nearest face's distance is the least of the three)
    dist = [np.minimum(a - tlo, thi - a) for a, tlo, thi in zip(axes, tank.lo, tank.hi)]
    inside = [x > 0.0 for x in dist]
    kept = [ins & ~(x < gap) for ins, x in zip(inside, dist)]
    n, n_in, n_kept = math.prod(len(a) for a in axes), math.prod(int(m.sum()) for m in inside), math.prod(int(m.sum()) for m in kept)
    counts.update(lattice=n, merged=0, inside=n - n_in, too_close=n_in - n_kept)
    axes = tuple(a[m] for a, m in zip(axes, kept))
    velocity = None
    if tuple(f.velocity) != (0.0, 0.0, 0.0):
        # `initial_velocity`: the block's own velocity where `Box.signed_distance` < 0, i.e. |p − c| − half < 0 on each axis
        c, half = 0.5 * (block.lo + block.hi), 0.5 * (block.hi - block.lo)
        if not all(np.all(np.abs(a - ck) - hk < 0.0) for a, ck, hk in zip(axes, c, half)):
            return None  # some kept point is not inside its block: the host path gives it no velocity
        velocity = tuple(float(u) for u in f.velocity)
    return LatticeBlock(axes, velocity)


def build_scene(desc, device: str = "cpu", lattice_on_device: bool = False, phases: list[str] = (),
                support_ratio: float = 2.0) -> BuiltScene:
    """The scene's particles. With `lattice_on_device` a scene whose fluid is a `box_block_lattice` keeps it as a
    `LatticeBlock` (its axes; the device fills the particles: `State.initial`), else every fluid point is on the host.
    `phases`: the names of physics.phases (each particle's phase: `BuiltScene.phase`); `support_ratio`: physics.support_ratio,
    which the boundary volumes depend on."""
    d = desc.spacing
    tank = desc.container.shape()
    lo, hi = tank.bounds()
    counts: dict = {}
    lattice = box_block_lattice(desc, tank, desc.clearance * d, counts) if lattice_on_device and not phases else None
    if lattice is not None:
        container = build_container(tank, d, device, walls=not desc.open_domain, measured=desc.measure_container,
                                    support_ratio=support_ratio)
        counts["warnings"] = scene_warnings(desc)
        return BuiltScene(lattice, container, [], tuple(float(v) for v in lo), tuple(float(v) for v in hi), counts)
    blocks = [f.shape.shape().fill(d, lo if f.origin is None else f.origin, device) for f in desc.fluids]
    fluid = np.concatenate(blocks) if blocks else np.zeros((0, 3))
    counts = {"lattice": len(fluid)}
    if len(blocks) > 1:
        # overlapping blocks share lattice points (the same integer indices give the same floats): fill once
        fluid = np.unique(fluid, axis=0)
    counts["merged"] = counts["lattice"] - len(fluid)
    solids = [build_solid(s, d, device, f"scene.solids.{i}.shape", support_ratio) for i, s in enumerate(desc.solids)]
    if desc.overlapping_solids == "allow":
        joint_volumes([s for s in solids if s.motion is None and s.body is None], d, device, support_ratio)
    fluid = carve(fluid, tank, [s.shape for s in solids], desc.clearance * d, device, counts)
    container = build_container(tank, d, device, walls=not desc.open_domain, measured=desc.measure_container,
                                support_ratio=support_ratio)
    counts["warnings"] = scene_warnings(desc)
    return BuiltScene(fluid, container, solids, tuple(float(v) for v in lo), tuple(float(v) for v in hi), counts,
                      initial_velocity(desc, fluid, device), fluid_phases(desc, fluid, device, phases))


def fluid_phases(desc, fluid: np.ndarray, device: str, phases: list[str]) -> np.ndarray | None:
    """Each particle's phase, its block's (the first block holding it): 0 for a block naming none, k for `phases[k − 1]`;
    None when the scene declares no phases."""
    if not phases:
        return None
    index = {name: k for k, name in enumerate(phases, 1)}
    out = np.zeros(len(fluid), dtype=np.int32)
    for f in reversed(desc.fluids):  # the first block's wins where blocks overlap, as for the velocity
        out[f.shape.shape().inside(fluid, device)] = index.get(f.phase, 0)
    return out


def initial_velocity(desc, fluid: np.ndarray, device: str) -> np.ndarray | None:
    """Each particle's block's velocity (the first block holding it), or None when every block starts at rest."""
    if all(tuple(f.velocity) == (0.0, 0.0, 0.0) for f in desc.fluids):
        return None
    v = np.zeros_like(fluid)
    for f in reversed(desc.fluids):  # the first block's wins where blocks overlap
        v[f.shape.shape().inside(fluid, device)] = f.velocity
    return v
