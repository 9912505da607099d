"""Every setting of a run, as pydantic models: the single source of truth.

The CLI (`--set a.b=v`), the REST API and the viewer's GUI are all generated from, or validated
by, these models. Units are SI; Y is up. Thresholds are *fractions* of the rest density: the
paper's "0.01 %" is ``1e-4`` here.
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .scene_file import SceneDescription

Vec3 = tuple[float, float, float]


class _Strict(BaseModel):
    # Unknown fields are errors, not silently dropped: a typo in `--set` or a JSON body must fail.
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class SolverParams(_Strict):
    """Live parameters: they may change between any two steps of a running simulation."""

    dt: float = Field(0.003, gt=0.0, le=0.1, description="time step Δt [s] (the initial one when adaptive_dt is on)")
    density_threshold: float = Field(
        1e-4, gt=0.0, lt=1.0, description="η: mean compression the density solver accepts, fraction of ρ0 (1e-4 = the paper's 0.01 %)"
    )
    divergence_threshold: float = Field(
        1e-3, gt=0.0, lt=1.0, description="η^v: mean density change rate × Δt the divergence solver accepts, fraction of ρ0 (1e-3 = 0.1 %)"
    )
    min_density_iterations: int = Field(2, ge=0, le=10000, description="density solver: minimum iterations")
    max_density_iterations: int = Field(100, ge=1, le=10000, description="density solver: maximum iterations")
    min_divergence_iterations: int = Field(1, ge=0, le=10000, description="divergence solver: minimum iterations")
    max_divergence_iterations: int = Field(100, ge=1, le=10000, description="divergence solver: maximum iterations")
    warm_start: Literal["off", "splishsplash", "paper", "projected", "filtered"] = Field(
        "splishsplash",
        description="initial κ of both solvers: off (zero); splishsplash (SPlisHSPlasH 2.x: half the clamped previous κ where compressed); "
        "paper (the seed paper's CUDA code: the whole previous κ everywhere); projected (the whole previous κ, with an under-relaxed "
        "two-sided solve that also lowers pressure that has become too high, κ ≥ 0; experimental); filtered (0.9 of an exponential average "
        "of κ over steps: the steady pressure without its ringing; see benchmarks/results/warmstart.md)",
    )
    warm_start_min_density: float = Field(
        0.0, ge=0.0, le=10.0, description="warm-start only particles whose density (this step's, before the solves) is at least this "
        "fraction of ρ0: 0 everywhere; e.g. 0.95 leaves out the free surface and splashes, whose stored κ is from a past compression"
    )
    filter_blend: float = Field(
        0.1, gt=0.0, le=1.0, description="filtered warm start: weight of the newest step's κ in the stored average (smaller: a "
        "longer memory that passes less of the pressure field's ringing, whose period grows with the fluid's depth)"
    )
    filter_scale: float = Field(
        0.9, gt=0.0, le=1.0, description="filtered warm start: the fraction of the stored average a solve starts from (below 1 the "
        "one-sided solver is left a deficit it can fill, so excess pressure cannot build up)"
    )
    warm_start_clamp: float = Field(
        0.0, ge=0.0, le=1e6, description="cap on the stored κ a warm start starts from, as a multiple of SPlisHSPlasH 2.x's clamps "
        "(0.00025 in κ·ρ0·Δt² for density, 0.5 in κ·ρ0·Δt for divergence); 0: the mode's own (splishsplash 1, the others no cap)"
    )
    viscosity: float = Field(
        0.01, ge=0.0, le=1.0, description="XSPH viscosity coefficient c (dimensionless): each step blends c of the neighbour-averaged velocity"
    )
    divergence_solver: bool = Field(True, description="run the divergence-free solver each step")
    adaptive_thresholds: bool = Field(
        False, description="scale both thresholds by clip(v_max / adaptive_speed, *adaptive_range): tighter when calm, looser when violent"
    )
    adaptive_speed: float = Field(1.0, gt=0.0, description="speed [m/s] at which the adaptive thresholds equal the set ones")
    adaptive_range: tuple[float, float] = Field((0.1, 10.0), description="bounds of the adaptive threshold factor")
    adaptive_dt: bool = Field(False, description="CFL-adaptive Δt (off in every paper experiment)")
    cfl: float = Field(0.4, gt=0.0, le=1.0, description="CFL number for adaptive Δt: Δt ≤ cfl·r/|v|max")
    dt_min: float = Field(1e-5, gt=0.0, description="lower bound of adaptive Δt [s]")

    @model_validator(mode="after")
    def _min_below_max(self) -> SolverParams:
        if self.min_density_iterations > self.max_density_iterations:
            raise ValueError("min_density_iterations must not exceed max_density_iterations")
        if self.min_divergence_iterations > self.max_divergence_iterations:
            raise ValueError("min_divergence_iterations must not exceed max_divergence_iterations")
        return self


LIVE_PARAMS = tuple(SolverParams.model_fields)


class Numerics(_Strict):
    """Fixed when a simulation is built: precision, data layout and neighbour machinery."""

    precision: Literal["fp32", "fp64"] = Field("fp32", description="floating-point precision of particle data and kernels")
    curve: Literal["random", "xyz", "morton", "hilbert"] = Field(
        "xyz", description="cell index curve particles are sorted along (random: the data order is shuffled every step)"
    )
    curve_table: bool = Field(
        False, description="read each cell's key from a precomputed per-cell table (the paper's Hilbert-storage) instead of computing it"
    )
    neighbor_order: Literal["traversal", "sorted"] = Field(
        "traversal", description="order of each stored neighbour list: raw 27-cell traversal, or sorted by neighbour index"
    )
    sort_every: int = Field(
        1, ge=1, le=500, description="reorder the particle data along the curve every k steps; in between, the grid indexes a permutation"
    )
    kernel_eval: Literal["direct", "table", "table_const"] = Field(
        "direct", description="W and ∇W: evaluated directly, or interpolated in a 1000-sample table (global memory / CUDA constant memory)"
    )
    layout: Literal["vec3", "vec4", "vec4_kappa"] = Field(
        "vec4", description="particle data layout: vec3, or vec4 padded with the mass in x.w and the density in v.w (the paper's), "
        "or vec4_kappa: κ/ρ of the pressure solve in x.w (the fluid's mass is uniform), so the pressure apply gets κ_j with x_j"
    )
    neighbor_storage: Literal["lists", "cells"] = Field(
        "lists", description="stored interleaved neighbour lists, or no lists: every pass traverses the 27 cells on the fly"
    )
    boundary_storage: Literal["lists", "shared", "cells"] = Field(
        "shared", description="with neighbour lists: shared (the default): boundary neighbours after the fluid ones in the fluid list "
        "(max_fluid_neighbors then bounds the sum; 395 against 587 B per particle and 2 % faster on the H100), lists: in a list of "
        "their own (max_boundary_neighbors slots), or cells: found by walking the static boundary cells; cells storage always walks them"
    )
    max_fluid_neighbors: int = Field(64, ge=8, le=256, description="capacity of each fluid particle's fluid-neighbour list")
    max_boundary_neighbors: int = Field(48, ge=4, le=256, description="capacity of each fluid particle's boundary-neighbour list")
    rest_density: float = Field(1000.0, gt=0.0, description="ρ0 [kg/m³]")
    gravity: Vec3 = Field((0.0, -9.81, 0.0), description="gravitational acceleration [m/s²]")
    cuda_graph: bool = Field(
        True, description="on CUDA, replay each step as one captured graph (solver loops as conditional nodes); phase times then not split"
    )
    max_speed: float = Field(
        100.0, gt=0.0, description="a particle faster than this [m/s] means the run has exploded: it stops as failed (but see max_ejected)"
    )
    max_ejected: int = Field(
        0, ge=0, le=10**9, description="how many particles faster than max_speed a run may lose: 0, the first one fails the run; "
        "more: each is taken out of the fluid like a particle that crossed a wall and counted (StepRecord.ejected), and the run "
        "fails once more than this many have been (at Δt = 3 ms the paper's 288 k dam break throws single splash particles "
        "past 100 m/s after the far-wall impact in some runs of every warm start, while the rest of the fluid stays calm)"
    )
    verify_at_cap: bool = Field(
        False, description="a solve that stops at its iteration cap: True runs one more source pass to measure the error its last "
        "correction left; False reports the error that correction was computed from and saves the pass (physics identical; the "
        "paper's loop does the same)"
    )


class Box(_Strict):
    lo: Vec3
    hi: Vec3


class DamBreak(_Strict):
    """The paper's dam break: a fluid block in the corner of a closed box at the origin."""

    kind: Literal["dam_break"] = "dam_break"
    box: Vec3 = Field((16.0, 8.0, 4.0), description="container size [m], its corner at the origin")
    fluid: Vec3 = Field((6.0, 6.0, 4.0), description="fluid block size [m], in the corner at the origin")
    spacing: float = Field(0.05, gt=0.0, description="particle spacing d = 2r [m]")

    @model_validator(mode="after")
    def _fits(self) -> DamBreak:
        if any(f > b for f, b in zip(self.fluid, self.box)):
            raise ValueError("fluid block must fit inside the box")
        if any(f < self.spacing for f in self.fluid):
            raise ValueError("fluid block must be at least one spacing thick")
        return self

    def description(self) -> SceneDescription:
        """This scene as a scene description (what it is built from)."""
        return SceneDescription(spacing=self.spacing, container=_box(self.box), fluids=[{"shape": _box(self.fluid)}], track_front=True)


class ImmersedSphere(_Strict):
    """A static sphere fully immersed in fluid at rest; the force on it should be the buoyancy."""

    kind: Literal["immersed_sphere"] = "immersed_sphere"
    box: Vec3 = Field((2.5, 3.0, 2.5), description="container size [m], filled with fluid up to fluid_height")
    fluid_height: float = Field(2.5, gt=0.0, description="fluid depth [m]")
    radius: float = Field(0.5, gt=0.0, description="sphere radius [m]")
    center: Vec3 | None = Field(None, description="sphere centre [m]; default: centred in x, z, half depth")
    spacing: float = Field(0.05, gt=0.0, description="particle spacing d = 2r [m]")
    settle_time: float = Field(
        2.0, ge=0.0, description="settling phase [s]: the lattice relaxes into a packing at rest before force statistics start"
    )
    settle_damping: float = Field(
        0.0, ge=0.0, lt=1.0, description="fraction of the velocity removed each step of the settling phase (0: free settling)"
    )
    shell_offset: float = Field(
        0.06, ge=-0.5, lt=0.5, description="the sphere's particles sit at R − (½ − shell_offset)·d [spacings]. 0 is the paper's 'tangent "
        "inside' placement, with which the fluid acts on a sphere ~0.06 d smaller than R (mean F_y 0.941, 0.967 and 0.98 ρ0gV at "
        "R = 4, 6 and 10 d); 0.06 brings it to 0.993, 0.993 and 0.996–1.005 (benchmarks/NOTES.md, 'Accuracy findings')"
    )
    keep_fluid_out: bool = Field(
        True, description="every step, a fluid particle that crossed the sphere's one-layer shell is mirrored back out (by at most "
        "half a spacing) and loses its inward velocity; counted as `returned`, per event (a particle inside pushes on the sphere from "
        "within; on coarse CPU spheres one particle resting in a gap of the shell is put back about once a step)"
    )
    remove_trapped: bool = Field(
        True, description="without keep_fluid_out (which leaves nobody inside): at the end of the settling phase, take out the fluid "
        "particles that leaked inside the sphere's one-layer shell while the lattice relaxed (counted as `trapped` in the summary): "
        "fluid has no place inside a solid (on the CPU middle sphere one such particle rattled inside at 0.6–0.9 m/s; taking it out "
        "changed std F_y by nothing measurable)"
    )

    @model_validator(mode="after")
    def _fits(self) -> ImmersedSphere:
        c = self.center or (self.box[0] / 2, self.fluid_height / 2, self.box[2] / 2)
        lo = [c[k] - self.radius for k in range(3)]
        hi = [c[k] + self.radius for k in range(3)]
        top = (self.box[0], self.fluid_height, self.box[2])
        if any(v < 0 for v in lo) or any(hi[k] > top[k] for k in range(3)):
            raise ValueError("sphere must lie fully inside the fluid")
        if self.fluid_height > self.box[1]:
            raise ValueError("fluid_height must not exceed the box height")
        return self

    def description(self) -> SceneDescription:
        c = self.center or (self.box[0] / 2, self.fluid_height / 2, self.box[2] / 2)
        sphere = {"name": "sphere", "shape": {"type": "sphere", "center": c, "radius": self.radius}, "shell_offset": self.shell_offset}
        return SceneDescription(
            spacing=self.spacing, container=_box(self.box), fluids=[{"shape": _box((self.box[0], self.fluid_height, self.box[2]))}],
            solids=[sphere], settle_time=self.settle_time, settle_damping=self.settle_damping, keep_fluid_out=self.keep_fluid_out,
            # with the fluid kept out every step, nothing can be inside when settling ends: no host pass over x
            remove_trapped=self.remove_trapped and not self.keep_fluid_out)


class Hydrostatic(_Strict):
    """A column of fluid at rest filling the floor of a box."""

    kind: Literal["hydrostatic"] = "hydrostatic"
    box: Vec3 = Field((1.0, 2.0, 1.0), description="container size [m]")
    fluid_height: float = Field(1.0, gt=0.0, description="column height [m]")
    spacing: float = Field(0.05, gt=0.0, description="particle spacing d = 2r [m]")
    settle_time: float = Field(
        0.3, ge=0.0, description="settling phase [s]: velocities are damped while the lattice's free surface compacts"
    )
    settle_damping: float = Field(
        0.0, ge=0.0, lt=1.0, description="fraction of the velocity removed each step of the settling phase (0: free settling)"
    )

    @model_validator(mode="after")
    def _fits(self) -> Hydrostatic:
        if self.fluid_height > self.box[1]:
            raise ValueError("fluid_height must not exceed the box height")
        return self

    def description(self) -> SceneDescription:
        water = {"shape": _box((self.box[0], self.fluid_height, self.box[2]))}
        return SceneDescription(spacing=self.spacing, container=_box(self.box), fluids=[water],
                                settle_time=self.settle_time, settle_damping=self.settle_damping)


def _box(size) -> dict:
    return {"type": "box", "lo": (0.0, 0.0, 0.0), "hi": tuple(size)}


SceneSpec = Annotated[Union[DamBreak, ImmersedSphere, Hydrostatic, SceneDescription], Field(discriminator="kind")]
SCENE_MODELS = {m.model_fields["kind"].default: m for m in (DamBreak, ImmersedSphere, Hydrostatic, SceneDescription)}

# Named variants of the scenes: the paper's two dam-break sizes and a coarse one for quick runs.
PRESETS: dict[str, dict] = {
    "dam_break": {"kind": "dam_break"},
    "dam_break_288k": {"kind": "dam_break", "spacing": 0.0794},
    "dam_break_small": {"kind": "dam_break", "box": (1.6, 0.8, 0.4), "fluid": (0.6, 0.6, 0.4), "spacing": 0.04},
    "immersed_sphere": {"kind": "immersed_sphere"},
    "hydrostatic": {"kind": "hydrostatic"},
}


class JobSpec(_Strict):
    """One run: a scene, its live parameters, its fixed numerics, and its length."""

    scene: SceneSpec
    params: SolverParams = Field(default_factory=SolverParams)
    numerics: Numerics = Field(default_factory=Numerics)
    steps: int | None = Field(None, ge=1, le=10_000_000, description="number of steps")
    time: float | None = Field(None, gt=0.0, description="simulated time [s] (used when steps is not given)")

    @model_validator(mode="after")
    def _length(self) -> JobSpec:
        if self.steps is None and self.time is None:
            self.steps = 100
        return self

    def n_steps(self) -> int | None:
        """Number of steps for a fixed Δt, None when the length is a time under adaptive Δt."""
        if self.steps is not None:
            return self.steps
        if self.params.adaptive_dt:
            return None
        return max(1, round(self.time / self.params.dt))
