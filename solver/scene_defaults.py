"""Defaults a job takes from its scene: the warm start's settings that depend on the tank (docs/solver.md,
"Scene-derived defaults").

They are filled in when a `JobSpec` is validated, into the `params` fields the job left unset, so the
stored spec and the summary hold the values the run used and a value the user sets always wins. A spec
read back from the store has every field set and is left as it is.

The filtered warm start averages κ over steps so that the pressure field's ringing, a sound wave in
the tank with a period of about 4H/(n·d) steps (H the fluid's depth, n the density iterations a step,
d the spacing), does not carry from step to step. A job that asks for it (every job that names no warm
start) gets SPlisHSPlasH's clamps, and

- in a moving scene, the store applied only where the solve itself would press (compressed particles in the
  density solve, particles whose density grows in the divergence solve), and the density solve over-relaxed
  (MOVING_RELAXATION);
- in a tank at rest (a scene with a settling phase), the store applied to every particle at least
  SURFACE_DENSITY · ρ0 dense (all but those short of neighbours: at rest the compressed set changes from step
  to step, and masking the average with it rings), and
- the minimum density iterations n = ⌈H / h⌉ (h the support radius, 2d by default): a Jacobi-like iteration
  moves pressure information about one support radius, so n iterations reach the bottom from the free
  surface within one step, and the hydrostatic load is carried by each solve rather than by the store;
- the blend b = 1 / (FILTER_PERIODS · 4H/(n·d)): the store's time constant 1/b steps spans
  FILTER_PERIODS ringing periods, which the average then attenuates.

A moving scene keeps the fields' own minimum and blend: its pressure changes on the time scale of the flow,
which a long average would follow late.
"""

from __future__ import annotations

import math
import sys

# the store's time constant in ringing periods: an exponential average over k periods passes a
# sinusoid of that period with a gain of about 1/(2πk) (k = 10: 1.6 %)
FILTER_PERIODS = 10
# warm_start_clamp for the filtered warm start: SPlisHSPlasH's own clamps, which keep a thrown
# particle's stored κ from re-injecting energy (docs/solver.md)
FILTERED_CLAMP = 1.0
# the filtered warm start starts only the particles the solve itself would press: both solves' sources are
# one-sided (compression, resp. a density increase), so a start elsewhere is pressure no iteration can take back
FILTERED_WHERE = "compressed"
# a tank at rest starts the store everywhere but on particles less dense than SURFACE_DENSITY · ρ0 (the top layers
# are): 0.95–0.99 measured alike on the paper's sphere, 0.995 and above cut into the bulk and ring, and of 0.95, 0.98
# and 0.99 only the last two hold the three-solid test tank within 2 % (docs/solver.md, "The at-rest warm start")
AT_REST_WHERE = "everywhere"
SURFACE_DENSITY = 0.99
# a moving scene's density solve over-relaxed by ω (params.density_relaxation): the one-sided Jacobi update cancels a
# lone compressed particle's compression at ω = 1 and reflects it at ω = 2, the edge of stability (the 288 k dam break
# explodes at 2); 1.3–1.7 run its 5 s alike (docs/algorithm.md, "Over-relaxation"), 1.5 is that plateau's middle
MOVING_RELAXATION = 1.5


def fluid_depth(scene) -> float:
    """H: from the container's floor to the highest fluid block's top, along y [m]."""
    desc = scene if scene.kind == "custom" else scene.description()
    floor = float(desc.container.shape().bounds()[0][1])
    top = max((float(f.shape.shape().bounds()[1][1]) for f in desc.fluids), default=floor)
    return max(top - floor, desc.spacing)


def settles(scene) -> bool:
    """Whether the scene is a tank at rest: it has a settling phase."""
    return float(getattr(scene, "settle_time", 0.0)) > 0.0


def at_rest_iterations(depth: float, spacing: float, cap: int, support_ratio: float = 2.0) -> int:
    """n = ⌈H / h⌉, h = support_ratio·d, at most `cap` (the job's maximum: a tank too deep for it cannot ask more)."""
    return max(1, min(cap, math.ceil(min(depth / (support_ratio * spacing), cap) - 1e-9)))


def at_rest_blend(depth: float, spacing: float, iterations: int) -> float:
    """b = n·d / (FILTER_PERIODS · 4H), at most 1 and above 0."""
    return max(sys.float_info.min, min(1.0, iterations * spacing / (FILTER_PERIODS * 4.0 * depth)))


def derived_params(spec, unset: set[str]) -> dict:
    """The `params` values the scene of `spec` gives the fields named in `unset`."""
    p = spec.params
    if p.warm_start != "filtered":
        return {}
    out = {}
    if "warm_start_clamp" in unset:
        out["warm_start_clamp"] = FILTERED_CLAMP
    at_rest = settles(spec.scene)
    if "warm_start_where" in unset:
        out["warm_start_where"] = AT_REST_WHERE if at_rest else FILTERED_WHERE
    if not at_rest and "density_relaxation" in unset:
        out["density_relaxation"] = MOVING_RELAXATION
    if at_rest:
        if "warm_start_min_density" in unset:
            out["warm_start_min_density"] = SURFACE_DENSITY
        depth, d = fluid_depth(spec.scene), spec.scene.spacing
        n = p.min_density_iterations
        if "min_density_iterations" in unset:
            n = at_rest_iterations(depth, d, p.max_density_iterations, spec.physics.support_ratio)
            out["min_density_iterations"] = n
        if "filter_blend" in unset:
            out["filter_blend"] = at_rest_blend(depth, d, max(n, 1))
    return out
