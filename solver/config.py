"""Every setting of a run, as pydantic models: the single source of truth.

The CLI (`--set a.b=v`), the REST API and the viewer's GUI are all generated from, or validated
by, these models. Units are SI; Y is up. Thresholds are *fractions* of the rest density: the
paper's "0.01 %" is ``1e-4`` here.
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import ConfigDict, Field, model_validator

from . import scene_defaults
from .scene_file import CURVED_SHELL_OFFSET, Name, SceneDescription
from .strict import Strict
from .support import neighbour_slots

Vec3 = tuple[float, float, float]


_Strict = Strict


class ImplicitViscosity(_Strict):
    """Weiler et al. 2018's implicit viscosity (solver/viscosity_implicit.py; docs/scenes.md, "Implicit viscosity"),
    beside the XSPH coefficient `Physics.viscosity`; ν = ν_b = 0 builds none of it."""

    method: Literal["weiler2018"] = Field("weiler2018", description="the model (Weiler et al. 2018, SPlisHSPlasH's viscosityMethod 6)")
    kinematic: float = Field(0.0, ge=0.0, le=1e4, description="kinematic viscosity ν of the fluid [m²/s] (SPlisHSPlasH's viscosity); "
                             "0 with boundary 0: none")
    boundary: float = Field(0.0, ge=0.0, le=1e4, description="ν_b of the fluid–boundary term [m²/s] (viscosityBoundary; 0: free slip)")
    max_iterations: int = Field(100, ge=1, le=10000, description="the CG's cap on iterations (viscoMaxIter)")
    tolerance: float = Field(0.01, gt=0.0, lt=1.0, description="the CG stops when ‖b − Av‖ < tolerance·‖b‖ (viscoMaxError)")

    @property
    def enabled(self) -> bool:
        return self.kinematic > 0.0 or self.boundary > 0.0


class Drag(_Strict):
    """Air drag on the fluid's particles (solver/drag.py; docs/scenes.md, "Air drag"; the models: docs/algorithm.md, "Air drag");
    method none (the default) builds none of it."""

    method: Literal["none", "gissler2017", "macklin2014"] = Field(
        "none", description="gissler2017: Gissler et al. 2017's droplet drag with its neighbour-count occlusion (SPlisHSPlasH's "
        "dragMethod 2); macklin2014: Macklin et al. 2014's, −k (v − v_air)(1 − ρ/ρ0) (dragMethod 1); none: no drag")
    coefficient: float = Field(0.01, ge=0.0, le=1e6, description="the model's scale k (SPlisHSPlasH's 'drag', default 0.01): "
                               "gissler2017 dimensionless, macklin2014 in kg/s; 0: none")
    air_velocity: Vec3 = Field((0.0, 0.0, 0.0), description="velocity of the air the fluid moves through [m/s] (SPlisHSPlasH's is at rest)")

    @property
    def enabled(self) -> bool:
        return self.method != "none" and self.coefficient > 0.0


FIXED_SHIFT_LIMIT = 0.1  # A of the fixed shift: a lattice's stiffest mode is unstable from 2/17.0 = 0.118 (docs/algorithm.md)


class Shifting(_Strict):
    """Particle shifting (solver/phases/shifting.py; the derivation: docs/algorithm.md, "Particle shifting"): once a step every
    fluid particle moves down its concentration gradient, δr = −D ∇C (Lind et al. 2012), boundary particles counted in C,
    near the free surface only along it; method none (the default) builds none of it."""

    method: Literal["none", "lind2012"] = Field(
        "none", description="lind2012: Lind et al. 2012's Fickian shift with its anti-clumping term; none: no shift")
    diffusion: Literal["fixed", "speed"] = Field(
        "fixed", description="D of δr = −D∇C: fixed, A·h² a step; speed, A·h·|v_i|·Δt (Skillen et al. 2013's form: none at rest)")
    coefficient: float = Field(0.02, ge=0.0, le=100.0, description="A in D (dimensionless; h the support radius 2d); fixed: at most "
                               "0.1 (its stable range: docs/algorithm.md)")
    repulsion: float = Field(0.2, ge=0.0, le=1.0, description="R of the anti-clumping factor 1 + R (W_ij/W(d))⁴ in ∇C (Lind et al. 2012)")
    surface_concentration: float = Field(
        0.95, ge=0.0, le=1.0, description="a particle whose C = Σ V_j W_ij (boundary included) is below this shifts only "
        "tangentially to the surface (the part along ∇C removed)")
    near_walls: Literal["counted", "along"] = Field(
        "counted", description="counted: the boundary in C and ∇C, a particle nearer a wall than the lattice's d/2 is pushed off "
        "it; along: the boundary in C, the part of δr along its share of ∇C removed (slides along walls and solids)")
    max_shift: float = Field(0.1, gt=0.0, le=0.5, description="the largest |δr| a step, a fraction of the spacing d")

    @model_validator(mode="after")
    def _stable(self) -> Shifting:
        if self.diffusion == "fixed" and self.coefficient > FIXED_SHIFT_LIMIT:
            raise ValueError(f"coefficient: with diffusion fixed at most {FIXED_SHIFT_LIMIT:g} (a lattice's stiffest mode grows "
                             f"from 0.118, docs/algorithm.md); {self.coefficient:g} given")
        return self

    @property
    def enabled(self) -> bool:
        return self.method != "none" and self.coefficient > 0.0


class FluidPhase(_Strict):
    """A second (third, …) fluid of the scene: its own rest density, XSPH viscosity and micropolar coefficients
    (docs/scenes.md, "Several phases"). Fluid blocks and emitters name it by `name` (scene.fluids.*.phase)."""

    name: Name = Field(description="the name fluid blocks and emitters give as their `phase`")
    rest_density: float = Field(description="its ρ0 [kg/m³]", gt=0.0)
    viscosity: float = Field(0.0, ge=0.0, le=1.0, description="its XSPH viscosity coefficient c (dimensionless), among its own particles")
    vorticity: float = Field(0.0, ge=0.0, le=1e3, description="its micropolar ν_t (0: its particles carry no angular velocity)")
    vorticity_viscosity: float = Field(0.1, ge=0.0, le=1.0, description="its micropolar ζ")
    vorticity_inverse_inertia: float = Field(0.5, ge=0.0, le=1e3, description="its micropolar I⁻¹")


class Physics(_Strict):
    """The fluid's physical constants (fixed when a simulation is built)."""

    rest_density: float = Field(1000.0, gt=0.0, description="ρ0 [kg/m³]")
    gravity: Vec3 = Field((0.0, -9.81, 0.0), description="gravitational acceleration [m/s²]")
    viscosity: float = Field(0.01, ge=0.0, le=1.0, description="XSPH viscosity coefficient c (dimensionless)")
    implicit_viscosity: ImplicitViscosity = Field(
        default_factory=ImplicitViscosity, description="Weiler et al. 2018's implicit viscosity, beside the XSPH one (off unless ν or ν_b > 0)")
    surface_tension: float = Field(
        0.0, ge=0.0, le=1e6, description="γ of the surface tension (Akinci et al. 2013: cohesion and curvature, "
        "solver/surface_tension.py); 0: none, and nothing of it is built")
    vorticity: float = Field(
        0.0, ge=0.0, le=1e3, description="ν_t of the micropolar model (Bender et al. 2017; SPlisHSPlasH's 'vorticity'): each "
        "particle's angular velocity, coupled to the flow's curl (solver/micropolar.py); 0: none, and nothing of it is built")
    vorticity_viscosity: float = Field(
        0.1, ge=0.0, le=1.0, description="ζ of the micropolar model: the angular velocities' XSPH smoothing per step "
        "(SPlisHSPlasH's 'viscosityOmega')")
    vorticity_inverse_inertia: float = Field(
        0.5, ge=0.0, le=1e3, description="I⁻¹ of the micropolar model: the inverse micro-inertia (SPlisHSPlasH's 'inertiaInverse')")
    drag: Drag = Field(default_factory=Drag, description="air drag on the fluid (Gissler et al. 2017 or Macklin et al. 2014; off "
                       "unless a method is named)")
    shifting: Shifting = Field(default_factory=Shifting, description="particle shifting, δr = −D∇C once a step (Lind et al. "
                               "2012; off unless a method is named)")
    boundary_pressure_weight: float = Field(
        1.0, ge=1.0, le=2.0, description="w in the boundary's pressure term Ψ_b·w·(p_i/ρ_i²)·∇W_ib: 1 = the fluid particle's own "
        "pressure once (Akinci 2012, SPlisHSPlasH), 2 = mirrored (the boundary particle carries p_i too); docs/algorithm.md")
    boundary_hydrostatic: bool = Field(
        False, description="the mirrored part of the boundary's pressure extrapolated from the fluid particle to the boundary "
        "particle along gravity, p_b = p_i + ρ0·g·(x_b − x_i); with boundary_pressure = mls, ρ0·g along the directions its fit does not "
        "see (docs/algorithm.md)")
    boundary_pressure: Literal["fluid", "mls"] = Field(
        "fluid", description="the boundary particle's own pressure p_b in Ψ_b·(w·p_i/ρ_i² + p_b/ρ0²)·∇W_ib: fluid = none beyond the fluid "
        "particle's (w: boundary_pressure_weight), mls = a moving-least-squares linear fit of its fluid neighbours' pressures at "
        "it (Band et al. 2018; with boundary_hydrostatic, the hydrostatic gradient where the neighbours span no direction); "
        "docs/algorithm.md")
    boundary_model: Literal["particles", "volume_maps"] = Field(
        "particles", description="how the container and the still solids enter the fluid's sums: one layer of boundary "
        "particles (Akinci et al. 2012), or volume maps (Bender et al. 2019: a signed distance and a boundary volume on a grid, "
        "one virtual particle per fluid particle and map; moving solids keep their particles); docs/algorithm.md")
    support_ratio: float = Field(
        2.0, ge=1.5, le=4.0, description="h/d: the kernel's support radius h in particle spacings d (2: SPlisHSPlasH's h = 4r); "
        "the particle mass, the boundary volumes, the grid's cell and the neighbour slots follow it (docs/algorithm.md, "
        "'Kernel support'); the solids' default shell offsets were fitted at 2")
    kernel: Literal["cubic_spline", "wendland_c2"] = Field(
        "cubic_spline", description="the smoothing kernel W: the cubic spline (SPlisHSPlasH's), or Wendland's C2 (free of the "
        "pairing the cubic spline shows at wider supports; docs/algorithm.md, 'Kernel support')")
    phases: list[FluidPhase] = Field(
        default_factory=list, max_length=15, description="further fluids with rest densities of their own, beside the one "
        "above (phase 0: rest_density, viscosity, vorticity*), named by fluid blocks and emitters (their `phase`); none: "
        "one fluid, and nothing of the phases is built (docs/scenes.md, 'Several phases')")

    @model_validator(mode="after")
    def _phases_buildable(self) -> Physics:
        names = [p.name for p in self.phases]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"phases: names must be unique: {', '.join(dup)}")
        if self.boundary_pressure == "mls":
            for field, bad in (("boundary_pressure_weight", self.boundary_pressure_weight != 1.0),
                               ("boundary_model", self.boundary_model != "particles")):
                if bad:
                    raise ValueError(f"{field}: the MLS boundary pressure is built for boundary particles with w = 1 "
                                     "(boundary_pressure = mls); leave it at its default")
        if self.kernel != "cubic_spline" and self.boundary_model == "volume_maps":
            raise ValueError("kernel: volume maps integrate the cubic spline; with boundary_model = volume_maps leave kernel at "
                             "cubic_spline")
        if self.support_ratio != 2.0:
            for field, bad, why in (("boundary_model", self.boundary_model == "volume_maps", "volume maps (their grid and γ)"),
                                    ("drag", self.drag.enabled, "the air drag's neighbour counts")):
                if bad:
                    raise ValueError(f"support_ratio: {why} are built for h = 2d; with {field} set, leave support_ratio at 2")
        if self.phases:
            for field, on in (("surface_tension", self.surface_tension > 0.0),
                              ("boundary_pressure", self.boundary_pressure == "mls"),
                              ("implicit_viscosity", self.implicit_viscosity.enabled),
                              ("boundary_hydrostatic", self.boundary_hydrostatic), ("drag", self.drag.enabled)):
                if on:
                    raise ValueError(f"{field}: not built for several phases (physics.phases); leave it off or the phases out")
        return self

    def phase_index(self, name: str | None) -> int:
        """0 for the fluid of `rest_density` (None), k for phases[k − 1]; a ValueError for a name not declared."""
        if name is None:
            return 0
        for k, p in enumerate(self.phases, 1):
            if p.name == name:
                return k
        declared = ", ".join(p.name for p in self.phases) or "none"
        raise ValueError(f"phase '{name}' is not declared in physics.phases (declared: {declared})")


class SolverParams(_Strict):
    """Live parameters: they may change between any two steps of a running simulation.

    A job's scene may fill in fields the job leaves unset (solver/scene_defaults.py; docs/solver.md).
    """

    dt: float = Field(0.003, gt=0.0, le=0.1, description="time step Δt [s] (the initial one when adaptive_dt is on)")
    density_threshold: float = Field(
        1e-4, gt=0.0, lt=1.0, description="η: mean compression the density solver accepts, fraction of ρ0 (1e-4 = 0.01 %)")
    divergence_threshold: float = Field(
        1e-3, gt=0.0, lt=1.0, description="η^v: mean density change rate × Δt the divergence solver accepts, fraction of ρ0")
    min_density_iterations: int = Field(
        2, ge=0, le=10000, description="density solver: minimum iterations (filtered warm start in a tank at rest: from its depth)")
    max_density_iterations: int = Field(100, ge=1, le=10000, description="density solver: maximum iterations")
    min_divergence_iterations: int = Field(1, ge=0, le=10000, description="divergence solver: minimum iterations")
    max_divergence_iterations: int = Field(100, ge=1, le=10000, description="divergence solver: maximum iterations")
    density_relaxation: float = Field(
        1.0, gt=0.0, le=2.0, description="ω: the density solver's Jacobi update of κ scaled by ω (1: DFSPH's plain Jacobi; "
        "filtered warm start in a moving scene: 1.5 when unset)")
    divergence_relaxation: float = Field(
        1.0, gt=0.0, le=2.0, description="ω of the divergence solver's Jacobi update (1: DFSPH's plain Jacobi)")
    warm_start: Literal["off", "splishsplash", "paper", "projected", "filtered"] = Field(
        "filtered", description="initial κ of both solvers, from the previous steps' (modes: docs/solver.md)")
    settle_warm_start: Literal["same", "off"] = Field(
        "same", description="warm start during the scene's settling phase: the same as after it, or none")
    warm_start_where: Literal["mode", "compressed", "everywhere"] = Field(
        "mode", description="which particles start from the store: the mode's own rule, only compressed (resp. diverging) ones, all "
        "(filtered: compressed when unset, everywhere in a tank at rest)")
    warm_start_min_density: float = Field(
        0.0, ge=0.0, le=10.0, description="warm-start only particles at least this dense (fraction of ρ0; 0: all; filtered at rest: 0.99 when unset)")
    filter_blend: float = Field(
        0.1, gt=0.0, le=1.0, description="filtered warm start: weight of the newest step's κ in the stored average "
        "(a tank at rest: derived from its depth)")
    filter_scale: float = Field(
        0.9, gt=0.0, le=1.0, description="filtered warm start: fraction of the stored average a solve starts from")
    warm_start_clamp: float = Field(
        0.0, ge=0.0, le=1e6, description="cap on the stored κ, × SPlisHSPlasH 2.x's clamps (0: the mode's own; filtered: 1 when unset)")
    divergence_solver: bool = Field(True, description="run the divergence-free solver each step")
    adaptive_thresholds: bool = Field(
        False, description="scale both thresholds by clip(v_max / adaptive_speed, *adaptive_range)")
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


class CodeGen(_Strict):
    """How the Warp kernels are compiled (CUDA code-generation options; speed only, never physics)."""

    model_config = ConfigDict(extra="forbid", frozen=True)  # hashable: part of the kernel caches' keys

    fast_math: bool = Field(True, description="approximate division and square root (nvcc --use_fast_math)")
    grid_stride: bool = Field(False, description="grid-stride loops instead of one thread per launched index")
    max_registers: int = Field(0, ge=0, le=255, description="> 0: __maxnreg__, trading registers for occupancy")
    block_dim: int = Field(128, ge=32, le=1024, description="threads per block of every particle launch")
    apply_skip_zero: bool = Field(False, description="pressure apply: skip pairs where both κ/ρ are zero")
    row_ranges: bool = Field(True, description="xyz curve: walk the 27 neighbour cells as 9 contiguous rows of three")
    fuse_divergence_mask: bool = Field(
        True, description="the splishsplash divergence warm start's mask computed in the density/α pass")
    list_unroll: Literal[1, 2] = Field(
        2, description="stored lists: the fluid-neighbour loops take this many neighbours at a time, their loads first")
    streaming_list_loads: bool = Field(False, description="stored lists: load the entries evict-first (CUDA's ld.global.cs)")
    masked_cell_walk: bool = Field(
        False, description="neighbor_storage = cells: test a run of candidates into a bit mask first, then sum over its set bits")

    def kernel(self, f):
        """`@wp.kernel` with these options, in a module of its own (module options need one)."""
        import warp as wp

        kw = {}
        if self.max_registers > 0:
            kw["cuda_max_registers"] = self.max_registers
        return wp.kernel(f, module="unique", enable_backward=False, grid_stride=self.grid_stride,
                         module_options={"fast_math": self.fast_math}, **kw)


class Backend(_Strict):
    """How the simulation is computed (fixed when it is built): precision, data layout, neighbour machinery.

    None of these changes the physics beyond rounding (tests/test_switches.py); each changes speed or memory.
    """

    precision: Literal["fp32", "fp64"] = Field("fp32", description="floating-point precision of particle data and kernels")
    layout: Literal["vec3", "vec4", "vec4_kappa"] = Field(
        "vec4", description="particle data layout: vec3, vec4 (mass in x.w, density in v.w), or vec4_kappa (κ/ρ in x.w)")
    curve: Literal["random", "xyz", "morton", "hilbert"] = Field(
        "xyz", description="cell index curve particles are sorted along (random: shuffled every step)")
    curve_table: bool = Field(False, description="read each cell's key from a precomputed per-cell table")
    sort_every: int = Field(1, ge=1, le=500, description="reorder the particle data along the curve every k steps")
    neighbor_order: Literal["traversal", "sorted"] = Field(
        "traversal", description="order of each stored neighbour list: 27-cell traversal, or by neighbour index")
    kernel_eval: Literal["direct", "table", "table_const"] = Field(
        "direct", description="W and ∇W: direct, or a 1000-sample table (global / CUDA constant memory)")
    neighbor_storage: Literal["lists", "cells"] = Field(
        "lists", description="stored interleaved neighbour lists, or none: every pass walks the 27 cells")
    boundary_storage: Literal["lists", "shared", "cells"] = Field(
        "shared", description="boundary neighbours: after the fluid ones (shared), a list of their own, or by walking cells")
    max_fluid_neighbors: int = Field(64, ge=8, le=1024, description="slots of each fluid particle's list (fluid + boundary when "
                                     "shared); unset: 64 at physics.support_ratio 2, scaled with (ratio/2)³")
    max_boundary_neighbors: int = Field(48, ge=4, le=1024, description="slots of each boundary list (boundary_storage=lists); "
                                        "unset: 48 at physics.support_ratio 2, scaled with (ratio/2)³")
    cuda_graph: bool = Field(True, description="on CUDA, replay each step as one captured graph (phase times then not split)")
    verify_at_cap: bool = Field(
        False, description="a solve stopped at its cap measures the error its last correction left (one more pass)")
    cells_per_support: Literal[1, 2] = Field(
        1, description="grid cells per support radius h along each axis: 2 walks 25 rows of five h/2 cells (xyz curve only)")
    codegen: CodeGen = Field(default_factory=CodeGen, description="compile options of the kernels")

    @model_validator(mode="after")
    def _finer_grid_walks_rows(self) -> Backend:
        if self.cells_per_support == 2 and (self.curve != "xyz" or not self.codegen.row_ranges):
            raise ValueError("cells_per_support = 2 needs curve = xyz with codegen.row_ranges (the walk in rows)")
        return self


class FailurePolicy(_Strict):
    """When a run stops as failed, or ends before its steps or time."""

    max_speed: float = Field(100.0, gt=0.0, description="a particle faster than this [m/s] means the run exploded (but see max_ejected)")
    max_ejected: int = Field(
        10, ge=0, le=10**9, description="particles faster than max_speed taken out and counted before the run fails (0: the first fails it)")
    when_empty: Literal["end", "fail"] = Field(
        "end", description="when every fluid particle has left an open domain and no emitter has more to come: end the run "
        "there as done (the summary's ended_early says when), or fail it")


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


FORMER_SPHERE_FIELDS = {"remove_trapped", "keep_fluid_out"}


class ImmersedSphere(_Strict):
    """A static sphere fully immersed in fluid at rest; the force on it should be the buoyancy."""

    kind: Literal["immersed_sphere"] = "immersed_sphere"
    box: Vec3 = Field((2.5, 3.0, 2.5), description="container size [m], filled with fluid up to fluid_height")
    fluid_height: float = Field(2.5, gt=0.0, description="fluid depth [m]")
    radius: float = Field(0.5, gt=0.0, description="sphere radius [m]")
    center: Vec3 | None = Field(None, description="sphere centre [m]; default: centred in x, z, half depth")
    spacing: float = Field(0.05, gt=0.0, description="particle spacing d = 2r [m]")
    settle_time: float = Field(2.0, ge=0.0, description="settling phase [s] before the force statistics start")
    settle_damping: float = Field(
        0.0, ge=0.0, lt=1.0, description="fraction of the velocity removed each step of the settling phase (0: free settling)")
    shell_offset: float = Field(
        CURVED_SHELL_OFFSET, ge=-0.5, lt=0.5,
        description="the sphere's particles sit at R − (½ − shell_offset)·d (derivation: docs/solver.md)")

    @model_validator(mode="before")
    @classmethod
    def _former_fields(cls, data):
        # dropped switches, accepted so stored specs still load: remove_trapped (taking out fluid inside the shell when
        # settling ends) and keep_fluid_out (mirroring fluid back out of the shell): every solid now keeps fluid out of
        # its declared surface (solver/containment.py)
        if isinstance(data, dict) and FORMER_SPHERE_FIELDS & set(data):
            data = {k: v for k, v in data.items() if k not in FORMER_SPHERE_FIELDS}
        return data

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
            solids=[sphere], settle_time=self.settle_time, settle_damping=self.settle_damping)


class Hydrostatic(_Strict):
    """A column of fluid at rest filling the floor of a box."""

    kind: Literal["hydrostatic"] = "hydrostatic"
    box: Vec3 = Field((1.0, 2.0, 1.0), description="container size [m]")
    fluid_height: float = Field(1.0, gt=0.0, description="column height [m]")
    spacing: float = Field(0.05, gt=0.0, description="particle spacing d = 2r [m]")
    settle_time: float = Field(0.3, ge=0.0, description="settling phase [s] while the lattice's free surface compacts")
    settle_damping: float = Field(
        0.0, ge=0.0, lt=1.0, description="fraction of the velocity removed each step of the settling phase (0: free settling)")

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


# Where each field of the former `numerics` group (and params.viscosity) lives now: old JSON stays accepted.
RENAMED = {
    **{f"numerics.{k}": f"backend.{k}" for k in Backend.model_fields if k != "codegen"},
    "numerics.rest_density": "physics.rest_density",
    "numerics.gravity": "physics.gravity",
    "numerics.max_speed": "failure.max_speed",
    "numerics.max_ejected": "failure.max_ejected",
    "params.viscosity": "physics.viscosity",
}


def upgrade_spec(data: dict) -> dict:
    """A spec dict in the former layout (a `numerics` group, params.viscosity) moved to the new groups."""
    if not isinstance(data, dict) or ("numerics" not in data and "viscosity" not in (data.get("params") or {})):
        return data
    data = dict(data)
    old = {f"numerics.{k}": v for k, v in (data.pop("numerics", None) or {}).items()}
    params = dict(data.get("params") or {})
    if "viscosity" in params:
        old["params.viscosity"] = params.pop("viscosity")
        data["params"] = params
    for path, value in old.items():
        if path not in RENAMED:
            group, name = path.split(".")  # unknown: left where it was, so validation names it
            data.setdefault(group, {})[name] = value
            continue
        group, name = RENAMED[path].split(".")
        data[group] = dict(data.get(group) or {})
        data[group].setdefault(name, value)
    return data


class JobSpec(_Strict):
    """One run: a scene, its physics, its live parameters, its backend, its failure rule, and its length."""

    scene: SceneSpec
    physics: Physics = Field(default_factory=Physics)
    params: SolverParams = Field(default_factory=SolverParams)
    backend: Backend = Field(default_factory=Backend)
    failure: FailurePolicy = Field(default_factory=FailurePolicy)
    steps: int | None = Field(None, ge=1, le=10_000_000, description="number of steps")
    time: float | None = Field(None, gt=0.0, description="simulated time [s] (used when steps is not given)")

    @model_validator(mode="before")
    @classmethod
    def _former_layout(cls, data):
        from .splishsplash import job_with_translated_scene  # a SPlisHSPlasH scene (`scene`, or the whole body) translated

        return upgrade_spec(job_with_translated_scene(data))

    @model_validator(mode="after")
    def _phases_declared(self) -> JobSpec:
        # every phase a block or emitter names is one of physics.phases
        scene = self.scene
        named = [(f"scene.fluids.{i}.phase", f.phase) for i, f in enumerate(getattr(scene, "fluids", []))]
        named += [(f"scene.emitters.{i}.phase", e.phase) for i, e in enumerate(getattr(scene, "emitters", []))]
        for field, name in named:
            try:
                self.physics.phase_index(name)
            except ValueError as e:
                raise ValueError(f"{field}: {e}") from None
        return self

    @model_validator(mode="after")
    def _length(self) -> JobSpec:
        if self.steps is None and self.time is None:
            self.steps = 100
        return self

    @model_validator(mode="after")
    def _kernel_evaluated(self) -> JobSpec:
        if self.physics.kernel != "cubic_spline" and self.backend.kernel_eval != "direct":
            raise ValueError("backend.kernel_eval: the tables hold the cubic spline; with physics.kernel = "
                             f"{self.physics.kernel} use kernel_eval = direct")
        return self

    @model_validator(mode="after")
    def _support_slots(self) -> JobSpec:
        # a wider support holds more neighbours: the slots the job left unset scale with it (solver/support.py), kept out
        # of `model_fields_set` as the scene's defaults below are
        ratio, b = self.physics.support_ratio, self.backend
        scaled = {k: neighbour_slots(Backend.model_fields[k].default, ratio)
                  for k in ("max_fluid_neighbors", "max_boundary_neighbors") if k not in b.model_fields_set}
        if any(getattr(b, k) != v for k, v in scaled.items()):
            checked = Backend.model_validate(b.model_dump() | scaled)
            self.backend = Backend.model_construct(_fields_set=b.model_fields_set, **dict(checked))
        return self

    @model_validator(mode="after")
    def _scene_defaults(self) -> JobSpec:
        # filled in here, not when the run starts, so the stored spec holds them and a resume reads the same;
        # they stay out of `model_fields_set`, so a sweep over this spec derives them again for each job
        unset = set(SolverParams.model_fields) - self.params.model_fields_set
        derived = scene_defaults.derived_params(self, unset) if unset else {}
        # only when something changes: the assignment below validates this model again (validate_assignment)
        if any(getattr(self.params, k) != v for k, v in derived.items()):
            checked = SolverParams.model_validate(self.params.model_dump() | derived)
            self.params = SolverParams.model_construct(_fields_set=self.params.model_fields_set, **dict(checked))
        return self

    def n_steps(self) -> int | None:
        """Number of steps for a fixed Δt, None when the length is a time under adaptive Δt."""
        if self.steps is not None:
            return self.steps
        if self.params.adaptive_dt:
            return None
        return max(1, round(self.time / self.params.dt))
