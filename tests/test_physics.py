"""Physical checks on small CPU scenes: rest density, mass, precision, warm start."""

import numpy as np
import pytest
from small_scenes import tiny_hydrostatic

from solver import JobSpec, Simulation
from solver.errors import SimulationFailed


def _run(spec, steps):
    sim = Simulation(spec, device="cpu")
    return sim, [sim.step() for _ in range(steps)]


@pytest.mark.slow
def test_hydrostatic_column_keeps_density_error_under_threshold_and_every_particle():
    spec = JobSpec(scene=tiny_hydrostatic(settle_time=0.06), params={"warm_start": "off"})
    sim, recs = _run(spec, 60)
    eta = spec.params.density_threshold
    for r in recs:
        if r.density_iterations < spec.params.max_density_iterations:
            assert r.density_error <= eta
        assert r.lost == 0 and r.fluid == sim.capacity
    snap = sim.snapshot()
    assert len(snap["id"]) == sim.capacity == len(np.unique(snap["id"]))  # mass m·N is conserved
    # the bulk sits at rest density: median density within the threshold band of ρ0
    interior = snap["x"][:, 1] < 0.3
    assert abs(np.median(snap["rho"][interior]) / 1000.0 - 1.0) < 2e-3
    # and the column stays in its box
    assert snap["x"][:, 1].max() < 0.6 and snap["x"].min() > -0.01


@pytest.mark.slow
def test_fp32_and_fp64_agree():
    base = {"scene": {"kind": "dam_break", "box": [1.2, 0.8, 0.4], "fluid": [0.4, 0.4, 0.4], "spacing": 0.05}}
    out = {}
    for prec in ("fp32", "fp64"):
        sim, recs = _run(JobSpec.model_validate(base | {"backend": {"precision": prec}}), 15)
        out[prec] = (sim.snapshot(), recs)
    (s32, r32), (s64, r64) = out["fp32"], out["fp64"]
    assert np.array_equal(s32["id"], s64["id"])
    dx = np.abs(s32["x"] - s64["x"]).max()
    assert dx < 0.01 * 0.05, dx  # positions agree to 1 % of a spacing after 15 steps of a dam break
    assert abs(np.mean([r.density_iterations for r in r32]) - np.mean([r.density_iterations for r in r64])) <= 1.0
    assert abs(r32[-1].front_x - r64[-1].front_x) < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["splishsplash", "filtered", "projected"])
def test_warm_start_changes_iterations_not_the_physics(mode):
    res = {}
    for ws in ("off", mode):
        spec = JobSpec(scene={"kind": "dam_break", "box": [1.2, 0.8, 0.4], "fluid": [0.4, 0.4, 0.4], "spacing": 0.05},
                       params={"warm_start": ws})
        sim, recs = _run(spec, 40)
        res[ws] = (sim.snapshot(), recs)
    (s_off, r_off), (s_on, r_on) = res["off"], res[mode]
    it_off = sum(r.density_iterations for r in r_off)
    it_on = sum(r.density_iterations for r in r_on)
    assert it_on < 0.9 * it_off, (it_on, it_off)  # warm start saves iterations
    # same flow: the surge front and the particle cloud agree to a fraction of a spacing
    assert abs(r_off[-1].front_x - r_on[-1].front_x) < 0.5 * 0.05
    rms = np.sqrt(np.mean(np.sum((s_off["x"] - s_on["x"]) ** 2, axis=1)))
    assert rms < 0.2 * 0.05, rms
    for recs in (r_off, r_on):
        assert all(r.density_error <= 1e-4 or r.density_iterations == 100 for r in recs)


def test_explosion_is_reported_as_a_failure_not_garbage():
    spec = JobSpec(scene=tiny_hydrostatic(settle_time=0.0), failure={"max_speed": 0.05})
    sim = Simulation(spec, device="cpu")
    with pytest.raises(SimulationFailed) as e:
        for _ in range(50):
            sim.step()
    assert "m/s" in e.value.reason and e.value.step >= 1


@pytest.mark.slow
def test_immersed_sphere_mean_vertical_force_is_the_buoyancy():
    # coarse: R = 6 spacings (the paper's sphere is 10); free settling, then the mean over 0.4 s. With the sphere's particles
    # at the paper's R − d/2 (shell_offset 0) the mean at R = 6 d is ~3 % low, 0.066 d further out (the default) within 1.5 %
    # (archive/results/sphere_putbacks_cpu: 0.967 with offset 0 and 0.993 with 0.06, at d = 0.1)
    scene = {"kind": "immersed_sphere", "box": [1.6, 1.6, 1.6], "fluid_height": 1.4, "radius": 0.4, "spacing": 1.6 / 24, "settle_time": 1.2}
    spec = JobSpec(scene=scene, params={"dt": 0.004, "warm_start": "splishsplash"})
    sim = Simulation(spec, device="cpu")
    recs = []
    while sim.time < 1.6 - 1e-9:
        recs.append(sim.step())
    sphere = sim.summary(recs)["solids"][0]
    assert sphere["buoyancy"] == pytest.approx(1000 * 9.81 * 4 / 3 * np.pi * 0.4**3)
    assert abs(sphere["force_y_over_buoyancy"] - 1.0) < 0.015, sphere
    # sideways the force averages out
    assert abs(sphere["force_mean"][0]) < 0.03 * sphere["buoyancy"] and abs(sphere["force_mean"][2]) < 0.03 * sphere["buoyancy"]
    assert all(r.lost == 0 for r in recs)


@pytest.mark.slow
def test_adaptive_thresholds_tighten_when_calm_and_loosen_when_violent():
    def mean_iterations(scene, adaptive, steps):
        sim = Simulation(JobSpec(scene=scene, params={"warm_start": "off", "adaptive_thresholds": adaptive}), device="cpu")
        recs = [sim.step() for _ in range(steps)]
        return np.mean([r.density_iterations for r in recs[5:]]), recs

    calm = tiny_hydrostatic(settle_time=0.0)
    it_fixed, _ = mean_iterations(calm, False, 25)
    it_adapt, recs = mean_iterations(calm, True, 25)
    assert max(r.max_speed for r in recs) < 1.0  # calm: v_max below the 1 m/s reference → tighter η
    assert it_adapt > it_fixed
    violent = {"kind": "dam_break", "box": [1.2, 0.8, 0.4], "fluid": [0.4, 0.6, 0.4], "spacing": 0.05}
    sim = Simulation(JobSpec(scene=violent, params={"warm_start": "off"}), device="cpu")
    for _ in range(60):  # let the column collapse until it is fast
        r = sim.step()
    assert r.max_speed > 2.0
    ckpt = sim.checkpoint()
    its = {}
    for adaptive in (False, True):
        s = Simulation(JobSpec(scene=violent), device="cpu", checkpoint=ckpt)
        s.set_params({"warm_start": "off", "adaptive_thresholds": adaptive})
        its[adaptive] = np.mean([s.step().density_iterations for _ in range(10)])
    assert its[True] < its[False]  # violent: looser η, fewer iterations


def test_a_warm_start_masked_everywhere_is_no_warm_start_bit_for_bit():
    """warm_start_min_density above every density: filtered starts each solve from zero, exactly like off."""
    scene = {"kind": "dam_break", "box": [1.2, 0.8, 0.4], "fluid": [0.4, 0.4, 0.4], "spacing": 0.05}
    out = {}
    masked = {"warm_start": "filtered", "warm_start_min_density": 2.0, "density_relaxation": 1.0}
    for name, params in (("off", {"warm_start": "off"}), ("masked", masked)):
        sim, recs = _run(JobSpec(scene=scene, params=params), 10)
        out[name] = (sim.snapshot()["x"], [(r.density_iterations, r.divergence_iterations) for r in recs], sim)
    assert out["off"][1] == out["masked"][1]
    assert np.array_equal(out["off"][0], out["masked"][0])
    assert out["masked"][2].state.ks.numpy().max() > 0  # the store was kept all along, only not used


def _violent_tank(params, steps):
    tank = {"kind": "hydrostatic", "box": [0.8, 1.0, 0.8], "fluid_height": 0.5, "spacing": 0.04, "settle_time": 0.0}
    # the strict failure rule (no thrown particle taken out): an explosion shows as a failure, not as ejected particles
    sim = Simulation(JobSpec(scene=tank, params=params, failure={"max_ejected": 0}), device="cpu")
    v = sim.state.v.numpy()
    v[:, :3] = np.random.default_rng(7).normal(0.0, 10.0, (sim.capacity, 3))  # σ = 10 m/s, the stress test's violent kick
    sim.state.v.assign(v)
    for _ in range(steps):
        sim.step()
    return sim


@pytest.mark.slow
def test_clamping_the_filtered_store_survives_a_violent_kick():
    """Unclamped and started everywhere, filtered carries impact pressure into torn-apart particles and explodes;
    SPlisHSPlasH's clamp prevents it, and so does its scene-derived default (the clamp, started only where compressed)."""
    everywhere = {"warm_start": "filtered", "warm_start_where": "everywhere"}
    with pytest.raises(SimulationFailed, match="exploded"):
        _violent_tank(everywhere | {"warm_start_clamp": 0.0}, 30)
    for params in (everywhere, {"warm_start": "filtered"}):
        sim = _violent_tank(params, 30)
        assert np.isfinite(sim.snapshot()["x"]).all()


def test_filtered_with_no_average_and_no_deficit_is_the_papers_warm_start_bit_for_bit():
    """filter_blend = 1 keeps only the newest κ and filter_scale = 1 starts from all of it (everywhere, unclamped): the seed
    paper's warm start.
    The default filter (an average, started at 0.9 of it) must then differ from it."""
    scene = {"kind": "dam_break", "box": [1.2, 0.8, 0.4], "fluid": [0.4, 0.4, 0.4], "spacing": 0.05}
    runs = {}
    for name, params in (("paper", {"warm_start": "paper"}), ("unfiltered", {"warm_start": "filtered", "filter_blend": 1.0, "filter_scale": 1.0,
                                                                            "warm_start_clamp": 0.0, "warm_start_where": "everywhere",
                                                                            "density_relaxation": 1.0}),
                         ("filtered", {"warm_start": "filtered"})):
        sim, recs = _run(JobSpec(scene=scene, params=params), 12)
        runs[name] = (sim.snapshot()["x"], [r.density_iterations for r in recs])
    assert runs["paper"][1] == runs["unfiltered"][1]
    assert np.array_equal(runs["paper"][0], runs["unfiltered"][0])
    assert not np.array_equal(runs["paper"][0], runs["filtered"][0])


@pytest.mark.slow
def test_sphere_offset_gives_the_buoyancy_with_another_warm_start_and_window():
    """The default shell_offset (0.066: docs/solver.md, "The sphere's surface") gives the buoyancy within 1.5 % at
    R = 5 d with the SPlisHSPlasH warm start over a 0.4 s window, a job unlike the default-job rows the constant was taken
    from (the accuracy suite's sphere_cpu_R* cases; 3–15 d at the paper's spacing: its sphere_R* cases)."""
    d, R = 0.1, 0.5  # 5 spacings, 4 spacings of fluid around it: 5 208 fluid particles
    side = 2 * R + 8 * d
    scene = {"kind": "immersed_sphere", "box": [side, side + 2 * d, side], "fluid_height": side, "radius": R, "spacing": d,
             "settle_time": 1.2}
    sim = Simulation(JobSpec(scene=scene, params={"dt": 0.004, "warm_start": "splishsplash"}), device="cpu")
    recs = []
    while sim.time < 1.6 - 1e-9:  # free settling, then the mean over 0.4 s
        recs.append(sim.step())
    sphere = sim.summary(recs)["solids"][0]
    # 0.988 since fluid is kept out of the declared radius (solver/containment.py; docs/scenes.md, "Forces on solids")
    assert abs(sphere["force_y_over_buoyancy"] - 1.0) < 0.015, sphere


def _sphere_with_a_particle_falling_in(backend=None, scene_over=None):
    scene = {"kind": "immersed_sphere", "box": [0.6, 0.6, 0.6], "fluid_height": 0.5, "radius": 0.12, "spacing": 0.05,
             "settle_time": 0.0} | (scene_over or {})
    sim = Simulation(JobSpec(scene=scene, params={"dt": 0.003}, backend=backend or {}), device="cpu")
    c, radius = np.asarray(sim.solids[1].center), sim.solids[1].radius
    x, v = sim.state.x.numpy(), sim.state.v.numpy()
    x[0, :3] = c + (0.0, radius - 0.2 * 0.05, 0.0)  # just crossed the declared surface from above, still moving in
    v[0, :3] = (0.3, -1.0, 0.0)
    sim.state.x.assign(x)
    sim.state.v.assign(v)
    return sim, int(sim.state.pid.numpy()[0]), c, radius


@pytest.mark.parametrize("backend", [{}, {"precision": "fp64", "layout": "vec3"}])  # the default vec4 fp32, and the other branch
def test_a_fluid_particle_that_crosses_the_spheres_surface_is_put_back_out_and_counted(backend):
    sim, pid, c, radius = _sphere_with_a_particle_falling_in(backend)
    rec = sim.step()
    s = sim.snapshot()
    r = s["x"] - c
    dist = np.linalg.norm(r, axis=1)
    assert dist.min() >= radius * (1 - 1e-6)  # nobody inside after the step
    k = np.flatnonzero(s["id"] == pid)[0]
    assert dist[k] <= radius + 0.01 * 0.05  # put onto the surface, not flung away
    assert np.dot(s["v"][k], r[k] / dist[k]) >= -1e-6  # its inward velocity is gone
    assert rec.returned >= 1 and rec.inside_solids >= 1 and sim.summary([rec])["particles"]["returned"] == rec.returned
    resumed = Simulation(sim.spec, device="cpu", checkpoint=sim.checkpoint())
    assert resumed.step().returned >= rec.returned  # the count is the run's, across a resume


def test_the_former_keep_fluid_out_switch_is_accepted_and_the_fluid_is_kept_out_all_the_same():
    sim, pid, c, radius = _sphere_with_a_particle_falling_in(scene_over={"keep_fluid_out": False})
    sim.step()
    s = sim.snapshot()
    assert np.linalg.norm(s["x"][s["id"] == pid][0] - c) >= radius


@pytest.mark.slow
def test_exported_pressure_is_in_pascal_and_hydrostatic():
    """`Simulation.pressure` (the viewer's and the exports' pressure) grows with depth at ρ0·g within 3 % in a column at rest,
    away from the walls, whose first fluid layer reads ~2× under the one-layer boundary model (docs/algorithm.md, "Pressure")."""
    sim = Simulation(JobSpec(scene=tiny_hydrostatic(settle_time=0.3)), device="cpu")  # the default job
    d, h = 0.05, 0.1
    walls = sim.model.boundary_points
    xs, ps = [], []
    for k in range(300):  # 0.3 s settling, 0.3 s more to relax, then 0.3 s of samples
        sim.step()
        if k >= 200 and k % 4 == 0:
            s, p = sim.snapshot(), sim.pressure()
            assert np.array_equal(s["id"], p["id"])
            xs.append(s["x"].astype(np.float64))
            ps.append(p["p"])
    x, p = np.concatenate(xs), np.concatenate(ps)
    depth = np.quantile(x[:, 1], 0.995) - x[:, 1]
    wall_distance = np.linalg.norm(x[:, None] - walls[None], axis=2).min(1)
    bulk = (wall_distance >= h) & (depth > d)  # no boundary neighbour, below the top layer
    slope, _ = np.polyfit(depth[bulk], p[bulk], 1)
    assert abs(slope / (1000.0 * 9.81) - 1.0) < 0.03, slope
    assert 0.5 * 1000 * 9.81 * 0.5 < p[bulk].max() < 1.5 * 1000 * 9.81 * 0.5  # pascal, not κ's units


def test_pressure_before_the_first_step_is_zero_not_nan_and_a_resume_reads_it_again_after_one_step():
    sim = Simulation(JobSpec(scene=tiny_hydrostatic(settle_time=0.0)), device="cpu")
    assert np.array_equal(sim.pressure()["p"], np.zeros(sim.initial_fluid))
    for _ in range(5):
        sim.step()
    p = sim.pressure()["p"]
    assert np.isfinite(p).all() and p.max() > 0
    resumed = Simulation(sim.spec, device="cpu", checkpoint=sim.checkpoint())
    assert not resumed.pressure()["p"].any()
    resumed.step()
    assert np.isfinite(resumed.pressure()["p"]).all()


def test_an_over_relaxed_density_solve_needs_fewer_iterations_and_meets_the_same_threshold():
    # ω > 1 scales each Jacobi update of κ (params.density_relaxation): in a splashing dam break the one-sided solve
    # reaches the threshold in fewer iterations; a moving scene takes ω = 1.5 when the job leaves it unset
    base = {"scene": {"kind": "dam_break", "box": [1.6, 0.8, 0.4], "fluid": [0.6, 0.6, 0.4], "spacing": 0.04}}
    runs = {}
    assert JobSpec.model_validate(base).params.density_relaxation == 1.5
    assert JobSpec.model_validate({"scene": tiny_hydrostatic(settle_time=0.06)}).params.density_relaxation == 1.0  # at rest
    for omega in (None, 1.0, 1.5):
        params = {} if omega is None else {"density_relaxation": omega}
        spec = JobSpec.model_validate(base | {"params": params})
        sim, recs = _run(spec, 120)
        runs[omega] = (sim.snapshot(), recs)
        eta = spec.params.density_threshold
        assert all(r.density_error <= eta for r in recs if r.density_iterations < spec.params.max_density_iterations)
    assert np.array_equal(runs[None][0]["x"], runs[1.5][0]["x"])
    above_min = {om: np.mean([r.density_iterations - 2 for r in recs]) for om, (_, recs) in runs.items()}
    assert above_min[1.5] < 0.8 * above_min[1.0], above_min
    assert runs[1.5][1][-1].lost == 0
