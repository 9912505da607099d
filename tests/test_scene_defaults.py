"""Scene-derived defaults (solver/scene_defaults.py): a job that asks for the filtered warm start gets its settings
from its scene, filled into its spec (so the store and a resume hold them), and an explicit value wins."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fastapi.testclient import TestClient

from benchmarks.suites import sphere_in_tank
from server.app import create_app
from solver import JobSpec, Simulation
from solver.config import PRESETS
from solver.scene_defaults import fluid_depth, settles

SPHERE_SMALL = {"kind": "immersed_sphere", "spacing": 0.1, "box": [1.0, 1.0, 1.0], "fluid_height": 0.9, "radius": 0.25,
                "settle_time": 0.03}


def params(scene: dict, **set_params):
    return JobSpec.model_validate({"scene": scene, "params": set_params, "steps": 3}).params


def test_filtered_in_a_tank_at_rest_gets_iterations_across_its_depth_and_a_filter_of_ten_ringing_periods():
    for scene in (PRESETS["immersed_sphere"], PRESETS["hydrostatic"], SPHERE_SMALL):
        spec = JobSpec.model_validate({"scene": scene, "params": {"warm_start": "filtered"}})
        depth, d = fluid_depth(spec.scene), spec.scene.spacing
        p = spec.params
        assert p.warm_start_clamp == 1.0
        assert p.min_density_iterations == math.ceil(depth / (2 * d) - 1e-9)
        period = 4 * depth / (p.min_density_iterations * d)  # steps
        assert 1 / p.filter_blend == pytest.approx(10 * period)
    assert params(PRESETS["immersed_sphere"], warm_start="filtered").min_density_iterations == 25  # H = 2.5 m, h = 0.1 m


def test_a_job_that_names_no_warm_start_gets_filtered_with_what_its_scene_derives():
    for scene in (PRESETS["immersed_sphere"], PRESETS["hydrostatic"], SPHERE_SMALL, PRESETS["dam_break"]):
        p = params(scene)
        assert p == params(scene, warm_start="filtered")
        at_rest = settles(JobSpec.model_validate({"scene": scene}).scene)  # tanks: all but the free surface start
        assert (p.warm_start, p.warm_start_where, p.warm_start_clamp, p.warm_start_min_density) == (
            ("filtered", "everywhere", 1.0, 0.99) if at_rest else ("filtered", "compressed", 1.0, 0.0))
    assert params(PRESETS["immersed_sphere"]).min_density_iterations == 25
    # a place the job names wins
    assert params(PRESETS["dam_break"], warm_start_where="everywhere").warm_start_where == "everywhere"
    assert params(PRESETS["dam_break"], warm_start="splishsplash").warm_start_where == "mode"


def test_filtered_in_a_moving_scene_keeps_the_fields_own_minimum_and_blend_and_gets_the_clamp():
    for name in ("dam_break", "dam_break_288k", "dam_break_small"):
        p = params(PRESETS[name], warm_start="filtered")
        assert (p.min_density_iterations, p.min_divergence_iterations, p.filter_blend, p.warm_start_clamp) == (2, 1, 0.1, 1.0)
        assert params(PRESETS[name]).warm_start == "filtered"


def test_a_value_the_job_sets_wins_and_the_rest_follow_from_it():
    p = params(PRESETS["immersed_sphere"], warm_start="filtered", min_density_iterations=5)
    assert p.min_density_iterations == 5 and p.filter_blend == pytest.approx(5 * 0.05 / (40 * 2.5))
    p = params(PRESETS["immersed_sphere"], warm_start="filtered", filter_blend=0.2, warm_start_clamp=0.0)
    assert (p.filter_blend, p.warm_start_clamp, p.min_density_iterations) == (0.2, 0.0, 25)
    for mode in ("off", "splishsplash", "paper", "projected"):  # the paper's tables' modes: nothing derived
        p = params(PRESETS["immersed_sphere"], warm_start=mode)
        assert (p.min_density_iterations, p.filter_blend, p.warm_start_clamp) == (2, 0.1, 0.0)


def test_the_derived_values_survive_the_store_and_a_deeper_tank_derives_more_iterations():
    spec = JobSpec.model_validate({"scene": PRESETS["immersed_sphere"], "params": {"warm_start": "filtered"}})
    again = JobSpec.model_validate(spec.model_dump(mode="json"))  # as the store and a resume read it
    assert again.params == spec.params
    # the stored spec of a shallower tank does not change when read back, even though its own scene would derive less
    shallow = spec.model_dump(mode="json")
    shallow["scene"]["fluid_height"] = 1.0
    assert JobSpec.model_validate(shallow).params.min_density_iterations == 25
    shallow["params"] = {"warm_start": "filtered"}
    assert JobSpec.model_validate(shallow).params.min_density_iterations == 10


def test_an_experiment_derives_each_jobs_defaults_from_its_own_configuration(tmp_path):
    app = create_app(tmp_path / "data", device="cpu", start_worker=False)
    base = {"scene": SPHERE_SMALL, "steps": 3}
    sweep = {"params.warm_start": ["off", "filtered"], "scene.fluid_height": [0.5, 0.9]}
    with TestClient(app) as client:
        r = client.post("/experiments", json={"base": base, "sweep": sweep})
        assert r.status_code == 201, r.text
        specs = [client.get(f"/jobs/{i}").json()["spec"] for i in r.json()["jobs"]]
    got = {(s["params"]["warm_start"], s["scene"]["fluid_height"]): s["params"]["min_density_iterations"] for s in specs}
    assert got == {("off", 0.5): 2, ("off", 0.9): 2, ("filtered", 0.5): 3, ("filtered", 0.9): 5}


def _settling_records(warm_start: str, settle_warm_start: str, steps: int = 12):
    spec = {"scene": SPHERE_SMALL, "steps": steps,
            "params": {"warm_start": warm_start, "settle_warm_start": settle_warm_start, "min_density_iterations": 2,
                       "filter_blend": 0.1}}
    sim = Simulation(spec, device="cpu")
    return [sim.step() for _ in range(steps)]


def test_the_settling_phase_runs_without_warm_start_when_asked():
    settle_steps = round(SPHERE_SMALL["settle_time"] / 0.003)  # 10 steps settle, then the job's own warm start
    off = _settling_records("off", "off")
    default = _settling_records("filtered", "off")
    same = _settling_records("filtered", "same")
    its = lambda recs: [(r.density_iterations, r.divergence_iterations, r.density_error) for r in recs]  # noqa: E731
    assert its(default[:settle_steps]) == its(off[:settle_steps])  # the same solves, iteration for iteration
    assert its(same[:settle_steps]) != its(off[:settle_steps])  # the warm start acts from the second step on
    assert sum(r.density_iterations for r in same[:settle_steps]) < sum(r.density_iterations for r in off[:settle_steps])
    # after the settling the job's warm start starts from the store the unwarmed solves left: fewer iterations
    after = slice(settle_steps + 1, None)
    assert np.mean([r.density_iterations for r in default[after]]) < np.mean([r.density_iterations for r in off[after]])


def _column_rise(params) -> float:
    """The tests' 0.5 m column at rest: relative change of its mean height from 0.3 s to 0.9 s."""
    from tests.small_scenes import tiny_hydrostatic

    sim = Simulation(JobSpec(scene=tiny_hydrostatic(settle_time=0.3), params=params), device="cpu")
    heights = []
    for k in range(300):
        sim.step()
        if k in (99, 299):
            heights.append(sim.snapshot()["x"][:, 1].mean())
    return heights[1] / heights[0] - 1.0


@pytest.mark.slow
def test_filtered_left_off_the_free_surface_holds_a_column_at_rest_where_everywhere_lifts_it():
    """Warm-starting particles that are not compressed over-pressures a small tank at rest (docs/solver.md): with the
    filter's store applied to every particle the column rises; the default job leaves the free surface's particles
    out (and any other short of neighbours), and started only where compressed it also holds: both settle like without
    warm start."""
    everywhere = _column_rise({"warm_start": "filtered", "warm_start_where": "everywhere", "warm_start_min_density": 0.0})
    default = _column_rise({})  # filtered, every particle at least SURFACE_DENSITY · ρ0 dense
    compressed = _column_rise({"warm_start_where": "compressed", "warm_start_min_density": 0.0})
    off = _column_rise({"warm_start": "off"})
    assert everywhere > 0.01  # risen by over 1 %
    for rise in (default, compressed):
        assert rise < 0 and abs(rise - off) < 0.005  # still compacting, as without warm start


def test_a_tank_deeper_than_the_iteration_cap_derives_the_cap_and_a_positive_blend():
    """A depth of 10²⁹⁹ spacings asks more iterations than the job allows: the derivation stops at its maximum
    instead of overflowing, and the blend stays a valid weight."""
    p = params(PRESETS["hydrostatic"] | {"spacing": 1e-300})
    assert p.min_density_iterations == p.max_density_iterations == 100
    assert 0.0 < p.filter_blend <= 1.0
    assert params(PRESETS["hydrostatic"] | {"spacing": 1e-300}, max_density_iterations=7).min_density_iterations == 7


def _sphere_force(params) -> tuple[float, float]:
    """The CPU sphere (R = 5 d at d = 0.1 m, 4 d of fluid around it) settled 1.2 s with the job's own settings: mean and
    per-step std of F_y over the next 0.45 s, over ρ0gV."""
    sim = Simulation(JobSpec(scene=sphere_in_tank(5), params=params), device="cpu")
    fy = []
    while sim.time < 1.65 - 1e-9:
        r = sim.step()
        if not r.settling:
            fy.append(r.forces["sphere"][1])
    buoyancy = next(x["buoyancy"] for x in sim.solids_info() if x.get("buoyancy"))
    return float(np.mean(fy)) / buoyancy, float(np.std(fy)) / buoyancy


@pytest.mark.slow
def test_at_rest_the_default_start_holds_the_force_on_a_sphere_steadier_than_the_compressed_one():
    """Masking the filter's average with the compressed set, which changes from step to step at rest, makes the force
    ring (docs/solver.md, "The at-rest warm start"); the default starts every particle but those short of neighbours."""
    mean, std = _sphere_force({})
    mean_c, std_c = _sphere_force({"warm_start_where": "compressed", "warm_start_min_density": 0.0})
    assert std < 0.5 * std_c, (std, std_c)
    assert abs(mean - 1.0) < 0.015 and abs(mean_c - 1.0) < 0.03, (mean, mean_c)
