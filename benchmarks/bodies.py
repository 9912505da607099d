"""Measures of moving solids against theory: a floating box's draft, a released sphere's first acceleration, a towed
sphere's drag coefficient, a floating box's roll period, and the momentum budget of a dam break hitting a loose box.
The cases are in suites.BODIES; what they found: docs/scenes.md, "Dynamic solids"."""

from __future__ import annotations

import math

import numpy as np

from solver import Simulation, SimulationFailed

from .cases import merged
from .harness import time_steps
from .measures import Context, Metric, job, run_until

G = 9.81
# the standard drag curve's plateau for a sphere, 10³ < Re < 2·10⁵ (Schiller–Naumann's correlation caps it at 0.44; the
# measured curve, e.g. White, Fluid Mechanics, Fig. 7.16, reads 0.47 for a smooth sphere in the Newton regime)
CD_NEWTON = 0.47


def _solid(spec: dict, name: str) -> dict:
    return next(s for s in spec["scene"]["solids"] if s["name"] == name)


def _run(spec, ctx, t_end):
    sim = Simulation(job(spec), device=ctx.device)
    return sim, run_until(sim, t_end)


def _failed(e: SimulationFailed) -> list[Metric]:
    return [("failed", 1, "", "lower"), ("failed_at_step", e.step, "", "")]


def floating_draft(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    """A box floating level: its draft (the depth of its bottom below the free surface) over its height after its
    heave decays, mean over the last `window` seconds, against ρ_b/ρ0 (draft_figures)."""
    name = s["body"]
    try:
        sim, recs = _run(spec, ctx, s["t_end"])
    except SimulationFailed as e:
        return _failed(e)
    window = [r for r in recs if r.time > s["t_end"] - s["window"]]
    y = np.array([r.bodies[name]["x"][1] for r in window])
    fluid = np.array([r.fluid for r in window])
    snapshot = sim.snapshot()
    out = draft_figures(spec, name, y, fluid, snapshot["x"], snapshot["p"], sim.rho0)
    solid = _solid(spec, name)
    H = solid["shape"]["hi"][1] - solid["shape"]["lo"][1]
    area_box = (solid["shape"]["hi"][0] - solid["shape"]["lo"][0]) * (solid["shape"]["hi"][2] - solid["shape"]["lo"][2])
    fy = np.array([r.forces[name][1] for r in window])
    weight = solid["body"]["density"] * H * area_box * G
    return out + [("fy_mean_over_weight", float(fy.mean() / weight), "", ""), ("failed", 0, "", "lower")]


def draft_figures(spec: dict, name: str, y: np.ndarray, fluid: np.ndarray, snap: np.ndarray, pressure: np.ndarray,
                  rho0: float) -> list[Metric]:
    """The floating box `name`'s draft over its height from its centre heights `y` over the window, the fluid particle
    counts there and the fluid's final positions and pressures (benchmarks/peer_bodies.py reads SPlisHSPlasH's the
    same way). The free surface three ways: where the fluid's pressure extrapolates to zero (y + p/(ρ0 g) over the
    particles 3 d or more from the box, the walls and the surface, at the run's end: the surface the pressure on the
    box is hydrostatic from), from the fluid's volume (N d³ spread over the tank's floor, less the box's submerged
    part), and from the top layer of particles."""
    solid = _solid(spec, name)
    lo, hi = np.asarray(solid["shape"]["lo"]), np.asarray(solid["shape"]["hi"])
    H = hi[1] - lo[1]
    area_box = (hi[0] - lo[0]) * (hi[2] - lo[2])
    tank_lo, tank_hi = np.asarray(spec["scene"]["container"]["lo"]), np.asarray(spec["scene"]["container"]["hi"])
    area = (tank_hi[0] - tank_lo[0]) * (tank_hi[2] - tank_lo[2])
    d = spec["scene"]["spacing"]
    bottom = y - 0.5 * H
    volume = fluid * d**3
    draft_volume = (volume - (bottom - tank_lo[1]) * area) / (area - area_box)
    centre = y[-1]
    level = np.max(snap[:, 1])
    inner = ((np.abs(snap[:, 0] - 0.5 * (lo[0] + hi[0])) > 0.5 * (hi[0] - lo[0]) + 3 * d)
             & np.all(snap[:, [0, 2]] > tank_lo[[0, 2]] + 3 * d, axis=1) & np.all(snap[:, [0, 2]] < tank_hi[[0, 2]] - 3 * d, axis=1)
             & (snap[:, 1] > tank_lo[1] + 3 * d) & (snap[:, 1] < level - 3 * d))
    surface_p = float(np.mean(snap[inner, 1] + pressure[inner] / (rho0 * G))) if inner.any() else None
    far = (np.abs(snap[:, 0] - 0.5 * (lo[0] + hi[0])) > 0.5 * (hi[0] - lo[0]) + 3 * d)
    cols = np.round((snap[far][:, [0, 2]] - tank_lo[[0, 2]]) / d).astype(int)
    tops = {}
    for (i, k), h in zip(map(tuple, cols), snap[far][:, 1]):
        tops[(i, k)] = max(tops.get((i, k), -1e9), h)
    draft_layer = float(np.mean(list(tops.values()))) + 0.5 * d - (centre - 0.5 * H) if tops else None
    expected = solid["body"]["density"] / rho0
    out = [("draft_over_height_expected", expected, "", ""), ("draft_over_height_from_volume", float(draft_volume.mean() / H), "", ""),
           ("heave_std_over_height", float(y.std() / H), "", "lower")]
    if surface_p is not None:  # fluid 3 d or more from the box, the walls and the surface
        ratio = (surface_p - (centre - 0.5 * H)) / H
        out += [("draft_over_height", ratio, "", ""), ("draft_error", ratio / expected - 1.0, "", "lower")]
    if draft_layer is not None:
        out.append(("draft_over_height_from_top_layer", float(draft_layer / H), "", ""))
    return out


def released_sphere(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    """A sphere released from rest when the settling ends: its mean vertical acceleration over the first `span` seconds
    (the slope of its velocity) against (ρ_s − ρ0) g V / (m + ½ ρ0 V), the inviscid start with the added mass of a
    sphere. Beside it the same slope over the first `early` seconds after the first step (the first step has no
    reaction of the fluid yet: the force comes a step late), where the sphere is still slow, and the added-mass
    coefficient each implies; and the share of the net force F = (ρs − ρ0) g V that a resistance D must take for the
    span's slope with the early coefficient, a = (F − D) / (m + C_early ρ0 V)."""
    name = s["body"]
    solid = _solid(spec, name)
    settle = spec["scene"]["settle_time"]
    try:
        sim, recs = _run(spec, ctx, settle + s["span"] + 1e-9)
    except SimulationFailed as e:
        return _failed(e)
    after = [r for r in recs if r.time > settle + 1e-9]
    t = np.array([r.time - r.dt for r in after])  # the pose is the step's start
    v = np.array([r.bodies[name]["v"][1] for r in after])
    return release_figures(t, v, after[0].dt, solid["body"]["density"], sim.rho0, s.get("early", 0.02)) + [("failed", 0, "", "lower")]


def release_figures(t: np.ndarray, v: np.ndarray, dt: float, rho_s: float, rho0: float, early_span: float) -> list[Metric]:
    """The released sphere's figures from its vertical velocities `v` at the steps' start times `t` (the first at the
    release, at rest), over the span they cover: released_sphere's (benchmarks/peer_bodies.py reads SPlisHSPlasH's the
    same way)."""
    slope = float(np.polyfit(t, v, 1)[0])
    early = (t > t[0] + 0.5 * dt) & (t < t[0] + early_span - 1e-9)
    slope_early = float(np.polyfit(t[early], v[early], 1)[0])
    expected = (rho_s - rho0) * (-G) / (rho_s + 0.5 * rho0)

    def implied(a):  # the added-mass coefficient an acceleration implies: a = (ρs − ρ0)(−g) / (ρs + C ρ0)
        return ((rho_s - rho0) * (-G) / a - rho_s) / rho0

    c_early = implied(slope_early)
    resistance = 1.0 - slope * (rho_s + c_early * rho0) / ((rho_s - rho0) * (-G))
    return [("acceleration", slope, "m/s²", ""), ("acceleration_expected", expected, "m/s²", ""),
            ("acceleration_error", slope / expected - 1.0, "", "lower"), ("added_mass_coefficient_implied", implied(slope), "", ""),
            ("acceleration_early", slope_early, "m/s²", ""), ("acceleration_early_error", slope_early / expected - 1.0, "", "lower"),
            ("added_mass_coefficient_early", c_early, "", ""), ("resistance_over_net_force", resistance, "", "lower"),
            ("speed_at_span_end", float(abs(v[-1])), "m/s", "")]


def towed_drag(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    """A sphere towed at a constant speed U: its drag coefficient C_d = −F_x / (½ ρ0 U² π R²), the mean over the last
    `window` seconds, against the standard curve's plateau (CD_NEWTON)."""
    name = s["body"]
    solid = _solid(spec, name)
    U = solid["motion"]["velocity"][0]
    R = solid["shape"]["radius"]
    try:
        sim, recs = _run(spec, ctx, s["t_end"])
    except SimulationFailed as e:
        return _failed(e)
    window = [r for r in recs if r.time > s["t_end"] - s["window"]]
    fx = np.array([r.forces[name][0] for r in window])
    cd = float(-fx.mean() / (0.5 * sim.rho0 * U * U * math.pi * R * R))
    return [("drag_coefficient", cd, "", ""), ("drag_coefficient_reference", CD_NEWTON, "", ""),
            ("drag_over_reference", cd / CD_NEWTON, "", ""), ("drag_std_over_mean", float(fx.std() / abs(fx.mean())), "", "lower"),
            ("failed", 0, "", "lower")]


def roll_period(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    """A floating box set rolling about z when the settling ends (its initial roll rate): the period of its roll angle
    (between up-crossings of zero) against the linear metacentric estimate 2π √(I_zz / (m g GM)), GM = B²/(12 T) − (H − T)/2
    for a box of beam B, height H and draft T, and whether it comes back upright. The estimate without the fluid's
    added inertia, and with an estimate of it: strip theory over the length L, each section the half of an ellipse of
    half-beam B/2 and depth T turning under a rigid lid (the low-frequency limit), whose added moment of inertia is half
    the whole ellipse's π ρ0 ((B/2)² − T²)² / 8 per unit length (Newman, Marine Hydrodynamics, Table 4.2); and the added
    inertia the measured period implies, (m g GM (T_roll/2π)² − I_zz) / I_zz."""
    name = s["body"]
    solid = _solid(spec, name)
    lo, hi = np.asarray(solid["shape"]["lo"]), np.asarray(solid["shape"]["hi"])
    B, H, L = hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]
    settle = spec["scene"]["settle_time"]
    try:
        sim, recs = _run(spec, ctx, s["t_end"])
    except SimulationFailed as e:
        return _failed(e)
    rho = solid["body"]["density"] / sim.rho0
    T = rho * H
    gm = B * B / (12 * T) - 0.5 * (H - T)
    estimate = 2 * math.pi * math.sqrt((B * B + H * H) / 12 / (G * gm))
    mass = solid["body"]["density"] * B * H * L
    inertia = mass * (B * B + H * H) / 12
    added = math.pi * sim.rho0 * ((0.5 * B) ** 2 - T * T) ** 2 / 16 * L
    estimate_added = 2 * math.pi * math.sqrt((inertia + added) / (mass * G * gm))
    after = [r for r in recs if r.time > settle + 1e-9]
    t = np.array([r.time - r.dt for r in after])
    q = np.array([r.bodies[name]["q"] for r in after])
    angle = 2 * np.arctan2(q[:, 3], q[:, 0])
    up = np.nonzero((angle[:-1] < 0) & (angle[1:] >= 0))[0]
    crossings = t[up] - angle[up] * (t[up + 1] - t[up]) / (angle[up + 1] - angle[up])
    late = angle[t > t[-1] - s.get("tail", 0.5)]
    out = [("roll_period_linear_estimate", estimate, "s", ""), ("roll_period_estimate_with_added_inertia", estimate_added, "s", ""),
           ("added_inertia_estimate_over_inertia", added / inertia, "", ""), ("roll_amplitude_deg", float(np.degrees(np.abs(angle).max())), "deg", ""),
           ("roll_late_amplitude_deg", float(np.degrees(np.abs(late).max())), "deg", ""),
           ("roll_periods_seen", max(0, len(crossings) - 1), "", ""), ("failed", 0, "", "lower")]
    if len(crossings) >= 2:  # a whole period seen
        period = float(np.mean(np.diff(crossings)))
        out += [("roll_period", period, "s", ""), ("roll_period_over_estimate", period / estimate, "", ""),
                ("roll_period_over_estimate_with_added_inertia", period / estimate_added, "", ""),
                ("added_inertia_implied_over_inertia", mass * G * gm * (period / (2 * math.pi)) ** 2 / inertia - 1.0, "", "")]
    return out


def momentum_budget(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    """Fluid and bodies together against the impulses from outside: gravity, the container's (the reaction of the force
    measured on it, `measure_container`: its pressure push and its put-backs of fluid, solver/containment.py), the
    contacts of bodies with still solids, their moorings, and what a body's step gives beyond its force (the added-mass
    term, `RigidBody.unforced_impulse`). The residual P(t) − P(0) − I(t), checked every `every` steps, as its largest
    share of the largest momentum reached per axis; each impulse's own share beside it."""
    name = s["body"]
    sim = Simulation(job(spec), device=ctx.device)
    g = np.asarray(sim.model.gravity)
    m = sim.model.mass
    bodies = sim.bodies
    body = next(b for b in bodies.solids if b.name == name).body

    def momentum():
        return m * sim.snapshot()["v"].astype(np.float64).sum(0) + sum(b.body.mass * b.body.v for b in bodies.solids if b.body is not None)

    p0, walls, weight = momentum(), np.zeros(3), np.zeros(3)
    mass_bodies = sum(b.body.mass for b in bodies.solids if b.body is not None)
    residual, reached, put_back = [], [], 0
    try:
        while sim.time < s["t_end"] - 1e-9:
            r = sim.step()
            weight += r.dt * (r.fluid * m + mass_bodies) * g
            walls -= r.dt * np.asarray(r.forces["container"])
            put_back += r.past_walls + r.inside_solids
            if r.step % s["every"] == 0:
                p = momentum() - p0
                other = bodies.contact_impulse + bodies.mooring_impulse + bodies.unforced_impulse
                residual.append(p - weight - walls - other)
                reached.append(np.abs(p))
    except SimulationFailed as e:
        return _failed(e)
    residual, reached = np.abs(np.array(residual)), np.maximum(np.array(reached).max(0), 1e-30)
    worst = residual.max(0) / reached
    share = {"contacts": bodies.contact_impulse, "unforced": bodies.unforced_impulse, "walls": walls}
    out = [("residual_x_over_max_momentum", float(worst[0]), "", "lower"), ("residual_y_over_max_momentum", float(worst[1]), "", "lower"),
           ("max_momentum_x", float(reached[0]), "N s", ""), ("max_momentum_y", float(reached[1]), "N s", "")]
    for label, j in share.items():
        out += [(f"{label}_impulse_x_over_max_momentum", float(abs(j[0]) / reached[0]), "", ""),
                (f"{label}_impulse_y_over_max_momentum", float(abs(j[1]) / reached[1]), "", "")]
    return out + [("body_travel_x", float(body.x[0] - bodies.solids[0].c0[0]), "m", ""), ("put_backs", put_back, "", ""),
                  ("lost", r.lost, "particles", ""), ("failed", 0, "", "lower")]


def moving_cost(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    """What moving solids cost a step: the scene as it is (its solids still) against the same scene with every solid on
    a motion that stays put (the same physics bit for bit on the CPU: only the placement, the re-sort, the velocity
    reads and the host's pose update differ). Device time per step (median over repeats), wall time per step, and on
    the CPU the neighbour phase (where the placement runs)."""
    still, moved = merged(spec, {}), merged(spec, {})
    bare = [{k: v for k, v in x.items() if k not in ("motion", "body")} for x in spec["scene"]["solids"]]
    still["scene"]["solids"] = bare
    moved["scene"]["solids"] = [x | {"motion": {"type": "velocity"}} for x in bare]
    out = []
    timing = {}
    for label, sp in (("still", still), ("moving", moved)):
        sim = Simulation(job(sp), device=ctx.device)
        t = time_steps(sim, ctx.device, s["steps"], s["warmup"], s["repeats"])
        timing[label] = t
        out += [(f"ms_per_step_{label}", t.ms_per_step, "ms", "lower"), (f"wall_ms_per_step_{label}", t.batch_ms_per_step, "ms", "lower")]
        if not ctx.device.startswith("cuda"):
            out.append((f"ms_neighbors_{label}", float(np.median([r.ms_phase.get("neighbors", 0.0) for r in t.records])), "ms", "lower"))
        out.append((f"boundary_particles_{label}", sim.n_boundary, "", ""))
    out += [("moving_over_still", timing["moving"].ms_per_step.value / timing["still"].ms_per_step.value, "", "lower"),
            ("moving_solids", len(moved["scene"]["solids"]), "", "")]
    return out


MEASURES = {"moving_cost": moving_cost, "momentum_budget": momentum_budget, "floating_draft": floating_draft, "released_sphere": released_sphere, "towed_drag": towed_drag, "roll_period": roll_period}
