"""Scenes of one's own: a container, fluid blocks and solids, described in a file (JSON or YAML).

A `SceneDescription` is a pydantic model like every other setting. Everything that can be checked
before a run is checked when it is validated: mesh files found, readable, closed, consistently
oriented and not self-intersecting (or let through with their defects by `repair: warn`); every
fluid block and solid inside the container; no two solids overlapping. Meshes are read once per
file version (cached), so validating a spec again is cheap.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from functools import lru_cache
from pathlib import Path
from typing import Annotated, ClassVar, Literal, Union

import numpy as np
from pydantic import Field, PrivateAttr, ValidationInfo, field_validator, model_validator

from .body_spec import BodySpec, Motion
from .emitter_spec import EmitterSpec
from .errors import ConfigError
from .field_spec import AnimationFieldSpec
from .geometry import Box, Cylinder, MeshShape, Shape, Sphere, TriangleMesh, load_mesh
from .geometry.intersect import intersecting_pairs
from .geometry.mesh import checked_once
from .strict import Strict

Vec3 = tuple[float, float, float]
VertexIndex = Annotated[int, Field(ge=0, lt=2**31)]  # the solver indexes vertices as int32
# the mean deficit of a sphere's effective radius over 13 CPU runs, R = 3–8 d (0.0664 d): docs/solver.md
CURVED_SHELL_OFFSET = 0.066
# boxes and cylinders are sampled as lattices (rows, rings a spacing apart); interpolated on one cube: docs/scenes.md
LATTICE_SHELL_OFFSET = 0.025


_Strict = Strict


Name = Annotated[str, Field(pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,39}$", description="a name: letters, digits, _ . - (at most 40)")]


class BoxShape(_Strict):
    type: Literal["box"] = "box"
    default_shell_offset: ClassVar[float] = LATTICE_SHELL_OFFSET
    lo: Vec3 = Field(description="lower corner [m]")
    hi: Vec3 = Field(description="upper corner [m]")

    @model_validator(mode="after")
    def _ordered(self) -> BoxShape:
        if any(h <= l for l, h in zip(self.lo, self.hi)):
            raise ValueError("a box's hi must exceed its lo on every axis")
        return self

    def shape(self) -> Shape:
        return Box(self.lo, self.hi)


class SphereShape(_Strict):
    type: Literal["sphere"] = "sphere"
    default_shell_offset: ClassVar[float] = CURVED_SHELL_OFFSET
    center: Vec3 = Field(description="centre [m]")
    radius: float = Field(gt=0.0, description="radius [m]")

    def shape(self) -> Shape:
        return Sphere(self.center, self.radius)


class CylinderShape(_Strict):
    type: Literal["cylinder"] = "cylinder"
    default_shell_offset: ClassVar[float] = LATTICE_SHELL_OFFSET
    center: Vec3 = Field(description="centre [m]")
    radius: float = Field(gt=0.0, description="radius [m]")
    height: float = Field(gt=0.0, description="length along its axis [m]")
    axis: Literal["x", "y", "z"] = Field("y", description="the coordinate axis it stands along")

    def shape(self) -> Shape:
        return Cylinder(self.center, self.radius, self.height, self.axis)


# a rule every mesh `path` goes through before it is opened (None: any path, as for `dfsph run`); a server sets one
# around the validation of a client's spec so that a path cannot name a file outside its mesh folder
_mesh_path_rule: ContextVar[Callable[[str], str] | None] = ContextVar("mesh_path_rule", default=None)


@contextmanager
def mesh_path_rule(rule: Callable[[str], str]) -> Iterator[None]:
    """While inside, every `MeshFile.path` validated is replaced by `rule(path)`, which raises (a ValueError or
    a pydantic error) to refuse it; the file is opened only after."""
    token = _mesh_path_rule.set(rule)
    try:
        yield
    finally:
        _mesh_path_rule.reset(token)


Repair = Literal["none", "warn"]


class MeshFile(_Strict):
    """A closed triangle mesh (or, with `repair: warn`, one with defects): read from an OBJ/STL/PLY/OFF file, or
    given inline as vertices and faces."""

    type: Literal["mesh"] = "mesh"
    default_shell_offset: ClassVar[float] = CURVED_SHELL_OFFSET
    # before path and faces: their validators read the mesh, and need it (pydantic validates fields in order)
    repair: Repair = Field(
        "none", description="a mesh with defects (holes, edges of more than two faces, inconsistent orientation, "
        "self-intersections, zero-area faces): 'none' refuses it, the message naming where each defect is and how to "
        "repair it; 'warn' uses it as it is, each defect listed in the job summary's setup.warnings (fluid can pass "
        "through a hole, and the volume, from the faces, is approximate where the surface is open)")
    path: str | None = Field(None, description="mesh file (OBJ, STL, PLY, OFF); relative paths are relative to the scene file "
                             "(on a server: to its mesh folder)")
    vertices: list[Vec3] | None = Field(None, description="inline mesh: vertex positions [m] (instead of path)")
    faces: list[tuple[VertexIndex, VertexIndex, VertexIndex]] | None = Field(None, description="inline mesh: triangles as vertex indices")
    scale: float = Field(1.0, gt=0.0, description="factor applied to the mesh's coordinates")
    translate: Vec3 = Field((0.0, 0.0, 0.0), description="offset added after scaling [m]")
    _inline: InlineMesh | None = PrivateAttr(None)

    @field_validator("path")
    @classmethod
    def _allowed_and_readable(cls, path: str | None, info: ValidationInfo) -> str | None:
        if path is None:
            return None
        rule = _mesh_path_rule.get()
        path = path if rule is None else rule(path)
        if "repair" in info.data:  # read and check now: a bad mesh is refused before anything runs, naming `path`
            load_mesh(path, info.data["repair"])
        return path

    @field_validator("faces")
    @classmethod
    def _inline_readable(cls, faces, info: ValidationInfo):
        if faces is not None and info.data.get("vertices") is not None and "repair" in info.data:
            _inline_mesh(_inline_key(info.data["vertices"], faces), info.data["repair"])
        return faces

    @model_validator(mode="after")
    def _complete(self) -> MeshFile:
        if (self.path is None) == (self.vertices is None):
            raise ValueError("a mesh needs either path or vertices and faces")
        if (self.vertices is None) != (self.faces is None):
            raise ValueError("an inline mesh needs both vertices and faces")
        self._inline = None  # after an assignment of vertices or faces: made again from them
        self.shape()  # read already by the validators above, but not after an assignment of `repair` alone
        return self

    def inline(self) -> InlineMesh | None:
        """The inline mesh as arrays with its content hash (made once per model), or None for a file."""
        if self.vertices is None:
            return None
        if self._inline is None:
            self._inline = InlineMesh(self.vertices, self.faces)
        return self._inline

    def shape(self) -> Shape:
        return _mesh_shape(self.path, self.inline(), self.scale, self.translate, self.repair)


class InlineMesh:
    """An inline mesh's vertices and faces as arrays, equal and hashed by their content (its SHA-256): the caches of
    checked meshes and shapes key on it, and a server stores the mesh once under `digest` (docs/server.md)."""

    __slots__ = ("vertices", "faces", "digest")

    def __init__(self, vertices, faces):
        self.vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        self.faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        h = hashlib.sha256(self.vertices.tobytes())
        h.update(b"|")
        h.update(self.faces.tobytes())
        self.digest = h.hexdigest()

    def __hash__(self):
        return hash(self.digest)

    def __eq__(self, other):
        return isinstance(other, InlineMesh) and other.digest == self.digest


def _inline_key(vertices, faces) -> InlineMesh:
    return InlineMesh(vertices, faces)


@lru_cache(maxsize=64)
def _inline_read(data: InlineMesh) -> TriangleMesh:
    return TriangleMesh.welded(data.vertices, data.faces, "given inline")


def _inline_mesh(data: InlineMesh, repair: str) -> TriangleMesh:
    return checked_once(_inline_read(data), repair)


@lru_cache(maxsize=64)
def _mesh_shape_cached(mesh: TriangleMesh, scale: float, translate: tuple) -> MeshShape:
    return MeshShape(mesh.transformed(scale, translate))


def _mesh_shape(path, inline, scale, translate, repair) -> MeshShape:
    mesh = load_mesh(path, repair) if path is not None else _inline_mesh(inline, repair)
    return _mesh_shape_cached(mesh, float(scale), tuple(translate))


class ParticleFile(_Strict):
    """Fluid particles given one by one: a particle file's positions (.bgeo, .ply, .vtk) or inline ones, each moved
    as x' = R·(scale·x) + translate, R the rotation by `angle` about `axis` (a fluid block's shape only)."""

    type: Literal["particles"] = "particles"
    path: str | None = Field(None, description="particle file (.bgeo as partio writes it, .ply, .vtk); relative paths are "
                             "relative to the scene file (on a server: to its mesh folder)")
    positions: list[Vec3] | None = Field(None, description="inline particle positions [m] (instead of path)")
    scale: float = Field(1.0, gt=0.0, description="factor applied to the positions")
    axis: Vec3 = Field((1.0, 0.0, 0.0), description="rotation axis (normalised)")
    angle: float = Field(0.0, description="rotation about `axis` [rad], after scaling")
    translate: Vec3 = Field((0.0, 0.0, 0.0), description="offset added last [m]")

    @field_validator("path")
    @classmethod
    def _allowed_and_readable(cls, path: str | None) -> str | None:
        if path is None:
            return None
        rule = _mesh_path_rule.get()
        path = path if rule is None else rule(path)
        _particles_read(path, _mtime(path))  # refused now, naming `path`, when it cannot be read
        return path

    @model_validator(mode="after")
    def _complete(self) -> ParticleFile:
        if (self.path is None) == (self.positions is None):
            raise ValueError("particles need either path or positions")
        if len(self.raw()) == 0:
            raise ValueError("particles: the set is empty")
        return self

    def raw(self) -> np.ndarray:
        if self.path is not None:
            return _particles_read(self.path, _mtime(self.path))
        return np.asarray(self.positions, dtype=np.float64).reshape(-1, 3)

    def shape(self) -> Shape:
        from .geometry.shapes import PointSet
        from .splishsplash.reader import Transform

        tf = Transform(np.asarray(self.translate, dtype=np.float64), np.full(3, self.scale),
                       np.asarray(self.axis, dtype=np.float64), float(self.angle))
        return PointSet(tf.apply(self.raw()))


def _mtime(path: str) -> float:
    try:
        return os.stat(path).st_mtime
    except OSError:
        return -1.0


@lru_cache(maxsize=16)
def _particles_read(path: str, mtime: float) -> np.ndarray:
    from .geometry.particle_files import read_particles

    return read_particles(path)


SHAPE_TYPES = frozenset(m.model_fields["type"].default for m in (BoxShape, SphereShape, CylinderShape, MeshFile, ParticleFile))
AnyShape = Annotated[Union[BoxShape, SphereShape, CylinderShape, MeshFile], Field(discriminator="type")]
VolumeShape = Annotated[Union[BoxShape, MeshFile], Field(discriminator="type")]
FluidShape = Annotated[Union[BoxShape, MeshFile, ParticleFile], Field(discriminator="type")]


class FluidBlock(_Strict):
    name: Name = "fluid"
    shape: FluidShape = Field(description="the region filled with fluid particles on the lattice (a box, or a closed mesh's "
                              "volume), or the particles themselves (`particles`: from a file, or inline)")
    origin: Vec3 | None = Field(
        None, description="this block's own lattice: points at origin + (i + ½)·d [m] (default: the container's lower corner, "
        "one lattice shared by every block)")
    velocity: Vec3 = Field((0.0, 0.0, 0.0), description="initial velocity of its particles [m/s] (where blocks overlap, "
                           "the first block's)")
    phase: Name | None = Field(None, description="the fluid it holds: a name of physics.phases (None: the fluid of "
                               "physics.rest_density; where blocks overlap, the first block's)")


class SolidSpec(_Strict):
    name: Name
    shape: AnyShape
    measure: bool = Field(True, description="measure the force and torque the fluid exerts on it, every step")
    shell_offset: float | None = Field(
        None, ge=-0.5, lt=0.5, description="its boundary particles sit (½ − shell_offset)·d inside its surface [spacings]; "
        f"default {LATTICE_SHELL_OFFSET} for a box or cylinder, {CURVED_SHELL_OFFSET} for a sphere or mesh (docs/scenes.md)"
    )

    motion: Motion | None = Field(None, description="a prescribed path it moves on (docs/scenes.md, 'Moving solids')")
    body: BodySpec | None = Field(None, description="a rigid body the fluid and gravity move (docs/scenes.md, 'Dynamic solids')")

    @model_validator(mode="after")
    def _one_way_to_move(self) -> SolidSpec:
        if self.motion is not None and self.body is not None:
            raise ValueError("a solid moves either on a prescribed motion or as a body, not both")
        if self.body is not None and not self.measure:
            raise ValueError("a body needs measure: true (it moves under the force measured on it)")
        return self

    @property
    def moves(self) -> bool:
        return self.motion is not None or self.body is not None

    def offset(self) -> float:
        # with the walls' placement (offset 0) solids act a little small: by their edges for a box or cylinder, by their
        # curved, scattered sampling for a sphere or mesh (the immersed sphere's finding); measured in docs/scenes.md
        return self.shape.default_shell_offset if self.shell_offset is None else self.shell_offset


class SceneSource(_Strict):
    """Where a scene was translated from (a SPlisHSPlasH scene file: solver/splishsplash), and what was substituted."""

    format: Literal["splishsplash"] = "splishsplash"
    file: str | None = Field(None, description="the file it was read from (None: sent in a request)")
    warnings: list[str] = Field(default_factory=list, description="each setting run with a substitute, and what it was")


class SceneDescription(_Strict):
    """A scene of one's own: a container, fluid blocks and solids (boxes, spheres, cylinders, meshes)."""

    kind: Literal["custom"] = "custom"
    source: SceneSource | None = Field(None, description="the file this scene was translated from, with its substitutions")
    spacing: float = Field(0.05, gt=0.0, description="particle spacing d = 2r [m]")
    container: VolumeShape = Field(BoxShape(lo=(0.0, 0.0, 0.0), hi=(1.0, 1.0, 1.0)),
                                   description="the closed tank the fluid stays in (a box, or a closed mesh)")
    fluids: list[FluidBlock] = Field(
        [FluidBlock(shape=BoxShape(lo=(0.0, 0.0, 0.0), hi=(1.0, 0.5, 1.0)))], max_length=64,
        description="fluid blocks; where they overlap, the lattice is filled once (none: the emitters bring all the fluid)")
    solids: list[SolidSpec] = Field(default_factory=list, max_length=64, description="solids in the fluid: still, on a path, or bodies")
    open_domain: bool = Field(
        False, description="the container has no walls: it is only the domain's bounds (a box); fluid that leaves it is "
        "removed and counted (the summary's particles.lost)")
    emitters: list[EmitterSpec] = Field(default_factory=list, max_length=64, description="inflow: fluid emitted layer by "
                                        "layer through a rectangle or a disc (docs/scenes.md, Emitters)")
    emitter_slots: int | None = Field(
        None, ge=1, le=2**31 - 1, description="particle slots for emitted fluid, all emitters together (SPlisHSPlasH's "
        "maxEmitterParticles): emission stops, with a warning, when every one is in use; slots of removed particles are used "
        "again. None: what the emitters emit until their end or the run's; reserved up front, at most that")
    emitter_recycle: BoxShape | None = Field(
        None, description="fluid outside this box is removed (counted in lost) and its slot used again by the emitters "
        "(SPlisHSPlasH's emitterReuseParticles, emitterBoxMin/Max)")
    animation_fields: list[AnimationFieldSpec] = Field(
        default_factory=list, max_length=64, description="prescribed quantities: in a region and a time window, the fluid's "
        "velocity, position or angular velocity set from math expressions after every step (docs/scenes.md, Animation fields)")
    clearance: float = Field(
        0.25, ge=0.0, le=2.0, description="fluid lattice points nearer than this to a wall or solid surface are left out [spacings]"
    )
    settle_time: float = Field(0.0, ge=0.0, description="settling phase [s] before force statistics start")
    settle_damping: float = Field(0.0, ge=0.0, lt=1.0, description="fraction of the velocity removed each step of the settling phase")
    track_front: bool = Field(False, description="record the fluid's largest x each step (the dam break's front)")
    measure_container: bool = Field(False, description="measure the force and torque the fluid exerts on the container too "
                                    "(force_container_*: the walls' share of a momentum budget)")
    overlapping_solids: Literal["refuse", "allow"] = Field(
        "refuse", description="allow: still solids may overlap (a SPlisHSPlasH scene's bodies may); their boundary particles' "
        "volumes are then summed over all still solids together (docs/scenes.md, 'Overlapping solids')")

    @model_validator(mode="before")
    @classmethod
    def _former_fields(cls, data):
        # keep_fluid_out (mirroring fluid back out of a sphere's shell) was dropped: every solid keeps fluid out now
        if isinstance(data, dict) and "keep_fluid_out" in data:
            data = {k: v for k, v in data.items() if k != "keep_fluid_out"}
        return data

    @model_validator(mode="after")
    def _consistent(self) -> SceneDescription:
        names = [s.name for s in self.solids]
        dup = sorted({n for n in names if names.count(n) > 1} | ({"container"} & set(names)))
        if dup:
            raise ValueError(f"solid names must be unique and not 'container': {', '.join(dup)}")
        if not self.fluids and not self.emitters:
            raise ValueError("fluids: a scene needs a fluid block or an emitter")
        if self.open_domain and self.container.type != "box":
            raise ValueError("open_domain: the domain of an open scene is a box (container: {type: box, ...})")
        check_layout(self)
        lo, hi = self.container.shape().bounds()
        for i, e in enumerate(self.emitters):
            if np.any(np.asarray(e.position) < lo) or np.any(np.asarray(e.position) > hi):
                raise ValueError(f"emitters.{i} ('{e.name}'): its position {list(e.position)} is outside the container")
        return self


# ---------------------------------------------------------------- layout checks

def contains(outer: Shape, inner: Shape, tol: float) -> bool:
    """Is `inner` inside `outer` (touching allowed)? Boxes exactly; else the vertices of inner's mesh all
    inside outer and no face of one crossing the other's."""
    if isinstance(outer, Box):  # convex: the bounds decide
        lo, hi = inner.bounds()
        return bool(np.all(lo >= outer.lo - tol) and np.all(hi <= outer.hi + tol))
    m_in, m_out = inner.to_mesh(), outer.to_mesh()
    ins, dist = outer.inside_distance(m_in.vertices)
    if not np.all(ins | (dist <= tol)):
        return False
    return len(intersecting_pairs(m_in.triangles, m_out.triangles)) == 0


def _inner_points(m: TriangleMesh, limit: int = 64) -> np.ndarray:
    """Points just inside a closed mesh: the centroids of up to `limit` of its faces moved a thousandth of its size
    inward. Inside another solid only if the two share volume near that face (coincident solids included)."""
    faces = np.linspace(0, len(m.faces) - 1, min(limit, len(m.faces))).astype(np.int64)
    lo, hi = m.bounds()
    eps = 1e-3 * float(np.max(hi - lo))
    return m.triangles[faces].mean(1) - m.face_normals[faces] * eps


def overlap(a: Shape, b: Shape, tol: float, meshes: dict | None = None) -> bool:
    """Do two solids share volume (touching allowed)? `meshes`: each shape's mesh by id, made once per layout check."""
    la, ha = a.bounds()
    lb, hb = b.bounds()
    if np.any(la > hb - tol) or np.any(lb > ha - tol):
        return False
    if isinstance(a, Sphere) and isinstance(b, Sphere):  # exact, no mesh
        return float(np.linalg.norm(a.center - b.center)) < a.radius + b.radius - tol
    if isinstance(a, Box) and isinstance(b, Box):  # the bounds overlap by more than tol on every axis
        return True
    meshes = {} if meshes is None else meshes
    ma = meshes.setdefault(id(a), a.to_mesh())
    mb = meshes.setdefault(id(b), b.to_mesh())
    for m, other in ((ma, b), (mb, a)):
        for pts in (m.vertices, _inner_points(m)):
            ins, dist = other.inside_distance(pts)
            if np.any(ins & (dist > tol)):
                return True
    return len(intersecting_pairs(ma.triangles, mb.triangles)) > 0


def _find_layout_problem(desc) -> str | None:
    tol = desc.spacing * 1e-6  # touching (a block filling the tank, a column on the floor) is not overlapping
    tank = desc.container.shape()
    for f in desc.fluids:
        if not contains(tank, f.shape.shape(), tol):
            return f"fluid block '{f.name}' reaches outside the container"
    shapes = [(s.name, s.shape.shape()) for s in desc.solids]
    for i, (s, (name, sh)) in enumerate(zip(desc.solids, shapes)):
        small = _too_small(sh, (0.5 - s.offset()) * desc.spacing, desc.spacing)
        if small:
            return f"solids.{i} ('{name}'): {small}"
    for name, sh in shapes:
        if not contains(tank, sh, tol):
            return f"solid '{name}' reaches outside the container"
    meshes: dict = {}
    still = [not s.moves for s in desc.solids]
    allowed = desc.overlapping_solids == "allow"
    for i, (na, a) in enumerate(shapes):
        for j, (nb, b) in enumerate(shapes[i + 1:], i + 1):
            if allowed and still[i] and still[j]:
                continue  # two still solids' boundaries sum together (scene_setup.joint_volumes)
            if overlap(a, b, tol, meshes):
                return f"solids '{na}' and '{nb}' overlap"
    return None


def _too_small(shape: Shape, depth: float, spacing: float) -> str | None:
    """What of a solid is too thin to hold boundary particles `depth` inside its surface (None: nothing). A mesh's
    thin parts get their particles on their mid-surface (`MeshShape.sample_surface`): only one too small all over is."""
    if isinstance(shape, Sphere):
        what, size = "radius", shape.radius
    elif isinstance(shape, Cylinder):
        what, size = "radius or half height", min(shape.radius, 0.5 * shape.height)
    else:
        lo, hi = shape.bounds()
        extent = np.asarray(hi, dtype=np.float64) - np.asarray(lo, dtype=np.float64)
        if not np.all(np.isfinite(extent)) or extent.min() <= 0.0:
            return "its size is zero or not finite (check its scale)"
        if isinstance(shape, MeshShape):
            # thin parts are sampled on their mid-surface; a mesh no larger than one spacing is not resolved at all
            largest = float(extent.max())
            return None if largest > spacing else (
                f"its largest extent {largest:.4g} m is not more than the particle spacing {spacing:.4g} m: "
                "make it larger or the spacing smaller")
        what, size = "half thickness", 0.5 * float(extent.min())
    if size > depth:
        return None
    return (f"its {what} {size:.4g} m is not more than the depth of its boundary particles, (½ − shell_offset)·d = {depth:.4g} m: "
            "make it larger, the spacing smaller or shell_offset larger (up to 0.5)")


def check_layout(desc: SceneDescription) -> None:
    key = json.dumps({"spacing": desc.spacing, "container": _shape_key(desc.container), "overlap": desc.overlapping_solids,
                      "fluids": [[f.name, _shape_key(f.shape)] for f in desc.fluids],
                      "solids": [s.model_dump(exclude={"shape"}) | {"shape": _shape_key(s.shape)} for s in desc.solids]},
                     sort_keys=True)
    problem = _layout_problem_for(key, desc)
    if problem:
        raise ValueError(problem)


def _shape_key(shape) -> dict:
    """A shape's settings, an inline mesh by its content hash (its vertices and faces are not written out again)."""
    if isinstance(shape, MeshFile) and shape.vertices is not None:
        return shape.model_dump(exclude={"vertices", "faces"}) | {"inline": shape.inline().digest}
    return shape.model_dump()


_layout_cache: dict[str, str | None] = {}


def _layout_problem_for(key: str, desc) -> str | None:
    if key not in _layout_cache:
        if len(_layout_cache) > 256:
            _layout_cache.clear()
        _layout_cache[key] = _find_layout_problem(desc)
    return _layout_cache[key]


# ---------------------------------------------------------------- files

def _resolve_paths(node, base: Path):
    """Mesh paths relative to the scene file's folder, made absolute."""
    if isinstance(node, dict):
        out = {k: _resolve_paths(v, base) for k, v in node.items()}
        if out.get("type") in ("mesh", "particles") and isinstance(out.get("path"), str) and not os.path.isabs(out["path"]):
            out["path"] = str((base / out["path"]).resolve())
        return out
    if isinstance(node, list):
        return [_resolve_paths(v, base) for v in node]
    return node


# what a scene file may hold: its size on disk, and the values it expands to once YAML's aliases are followed (a
# 1 KB file of nested aliases expands to billions); both far above any real scene, inline meshes included
MAX_SCENE_FILE_BYTES = 64 * 2**20
MAX_SCENE_VALUES = 5_000_000


def _decoded(raw: bytes, path) -> str:
    """The file's text: UTF-8 (with or without a byte-order mark), or UTF-16/32 with one."""
    import codecs

    for bom, codec in ((codecs.BOM_UTF32_LE, "utf-32"), (codecs.BOM_UTF32_BE, "utf-32"), (codecs.BOM_UTF8, "utf-8-sig"),
                       (codecs.BOM_UTF16_LE, "utf-16"), (codecs.BOM_UTF16_BE, "utf-16")):
        if raw.startswith(bom):
            break
    else:
        codec = "utf-8"
    try:
        return raw.decode(codec)
    except UnicodeDecodeError as e:
        raise ConfigError(f"cannot read {path}: not UTF-8 text (nor UTF-16/32 with a byte-order mark): byte {e.start}") from None


def _expanded_values(root) -> int:
    """How many values a composed YAML document holds with every alias followed (an alias shares its node, so
    the count is memoised per node and never expands anything)."""
    import yaml

    sizes: dict[int, int] = {}
    order, stack = [], [root]
    while stack:  # nodes in an order where each comes before its children; sizes computed children first
        n = stack.pop()
        if id(n) in sizes:
            continue
        sizes[id(n)] = 0
        order.append(n)
        if isinstance(n, yaml.SequenceNode):
            stack.extend(n.value)
        elif isinstance(n, yaml.MappingNode):
            stack.extend(v for kv in n.value for v in kv)
    for n in reversed(order):
        if isinstance(n, yaml.SequenceNode):
            sizes[id(n)] = 1 + sum(sizes[id(c)] for c in n.value)
        elif isinstance(n, yaml.MappingNode):
            sizes[id(n)] = 1 + sum(sizes[id(k)] + sizes[id(v)] for k, v in n.value)
        else:
            sizes[id(n)] = 1
        if sizes[id(n)] > MAX_SCENE_VALUES:
            return sizes[id(n)]
    return sizes[id(root)] if order else 0


def read_scene_file(path: str | os.PathLike) -> dict:
    """The data of a JSON or YAML scene file, mesh paths made absolute: a scene description, or a whole job
    (a mapping with a `scene`)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"scene file not found: {path}")
    if p.stat().st_size > MAX_SCENE_FILE_BYTES:
        raise ConfigError(f"{path}: {p.stat().st_size:,} bytes, more than a scene file may hold ({MAX_SCENE_FILE_BYTES:,})")
    text = _decoded(p.read_bytes(), path)
    try:
        if p.suffix.lower() in (".yaml", ".yml"):
            import yaml

            root = yaml.compose(text, Loader=yaml.SafeLoader)
            if root is not None and _expanded_values(root) > MAX_SCENE_VALUES:
                raise ConfigError(f"{path}: expands to more than {MAX_SCENE_VALUES:,} values (YAML aliases nested in aliases)")
            data = yaml.safe_load(text)
        else:
            data = json.loads(text)
    except ConfigError:
        raise
    except RecursionError:
        raise ConfigError(f"cannot parse {path}: nested too deeply") from None
    except Exception as e:  # both parsers' errors name the line
        raise ConfigError(f"cannot parse {path}: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a scene file holds a mapping (a scene, or a job with a scene)")
    return _resolve_paths(data, p.resolve().parent)
