"""Several fluid phases (physics.phases, solver/fluid_phases.py): rest densities of their own in one simulation."""

import json
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from solver import JobSpec, Simulation
from solver.phases.basis import KernelSpec
from solver.splishsplash import job_with_translated_scene, translate

D, G = 0.05, 9.81


def _tank(fluids, phases, size=(0.6, 0.6, 0.3), **scene):
    return {"scene": {"kind": "custom", "spacing": D, "container": {"type": "box", "lo": [0, 0, 0], "hi": list(size)},
                      "fluids": fluids, **scene},
            "physics": {"rest_density": 1000.0, "phases": phases}, "params": {"dt": 0.002}, "steps": 10}


def _box(lo, hi, phase=None):
    return {"shape": {"type": "box", "lo": list(lo), "hi": list(hi)}, **({"phase": phase} if phase else {})}


def _phases(sim):
    """(positions, phase) of the particles in the domain, in slot order."""
    x, _, keep = sim._slots()
    return x[keep].astype(np.float64), sim.state.phase.numpy()[: len(keep)][keep]


@pytest.mark.slow
def test_the_light_fluid_ends_above_the_heavy_one_and_the_tank_carries_both_weights():
    # a lock exchange: water (1000 kg/m³) beside a fluid of 500 kg/m³, side by side at one height; the heavy one runs
    # under the light one, and at rest the container carries Σ m g, each particle's mass ρ0,k d³
    spec = _tank([_box((0, 0, 0), (0.3, 0.4, 0.3)), _box((0.3, 0, 0), (0.6, 0.4, 0.3), "light")],
                 [{"name": "light", "rest_density": 500.0, "viscosity": 0.05}], measure_container=True)
    spec["physics"]["viscosity"] = 0.05
    sim = Simulation(spec, device="cpu")
    x, phase = _phases(sim)
    assert abs(x[phase == 0, 1].mean() - x[phase == 1, 1].mean()) < 1e-6  # they start at the same mean height
    forces = []
    for k in range(900):
        rec = sim.step()
        if k >= 600:
            forces.append(rec.forces["container"][1])
    x, phase = _phases(sim)
    heavy, light = x[phase == 0, 1].mean(), x[phase == 1, 1].mean()
    # layered: the heavy layer's mean at a quarter of the depth, the light one's at three quarters (0.1 and 0.3 m)
    assert light - heavy > 0.15, (heavy, light)
    counts = sim.phase_counts()
    weight = (counts["fluid"] * 1000.0 + counts["light"] * 500.0) * D**3 * G
    assert abs(-np.mean(forces) / weight - 1.0) < 0.02, (np.mean(forces), weight)
    assert sim.summary([rec])["particles"]["phases"] == counts == {"fluid": 288, "light": 288}


@pytest.mark.slow
def test_a_layered_column_at_rest_stays_layered_with_each_layers_hydrostatic_pressure():
    # 0.3 m of 1000 kg/m³ under 0.3 m of 500 kg/m³: dp/dy is −ρ_k g in each layer, p at the floor ρ1 g h1 + ρ2 g h2
    L, h = 0.6, 0.3
    spec = _tank([_box((0, 0, 0), (L, h, L)), _box((0, h, 0), (L, 2 * h, L), "oil")],
                 [{"name": "oil", "rest_density": 500.0, "viscosity": 0.01}], size=(L, 0.9, L), settle_time=0.3,
                 settle_damping=0.05)
    sim = Simulation(spec, device="cpu")
    walls = sim.model.boundary_points
    xs, ps, phs = [], [], []
    for k in range(350):
        sim.step()
        if k >= 250 and k % 5 == 0:
            x, phase = _phases(sim)
            _, _, keep = sim._slots()
            xs.append(x)
            ps.append(sim.pressure_field().numpy()[: len(keep)][keep].astype(np.float64))  # [Pa], in slot order
            phs.append(phase)
    x, p, phase = np.concatenate(xs), np.concatenate(ps), np.concatenate(phs)
    counts = sim.phase_counts()
    h1, h2 = counts["fluid"] * D**3 / L**2, counts["oil"] * D**3 / L**2
    bulk = np.linalg.norm(x[:, None] - walls[None], axis=2).min(1) >= 2 * D  # no boundary neighbour
    fits = {}
    for k, rho in ((0, 1000.0), (1, 500.0)):
        m = bulk & (phase == k) & (x[:, 1] < np.quantile(x[:, 1], 0.99) - D)  # below the top layer
        slope, floor = np.polyfit(x[m, 1], p[m], 1)
        assert abs(-slope / (rho * G) - 1.0) < 0.03, (k, slope)
        fits[k] = floor
    assert abs(fits[0] / (1000.0 * G * h1 + 500.0 * G * h2) - 1.0) < 0.05, fits[0]
    x_last, ph_last = _phases(sim)
    assert x_last[ph_last == 0, 1].max() < h + D and x_last[ph_last == 1, 1].min() > h - D  # no mixing beyond a spacing


@pytest.mark.slow
def test_phases_of_one_rest_density_run_bit_for_bit_as_one_fluid():
    # s = 1 everywhere: α·1, Δv·1 are exact, and without viscosity nothing else differs from the one-fluid step
    fluids = [_box((0, 0, 0), (0.3, 0.4, 0.3)), _box((0.3, 0, 0), (0.45, 0.2, 0.3))]
    one = _tank(fluids, [])
    one["physics"]["viscosity"] = 0.0
    two = _tank([fluids[0], {**fluids[1], "phase": "same"}], [{"name": "same", "rest_density": 1000.0}])
    two["physics"]["viscosity"] = 0.0
    runs = []
    for spec in (one, two):
        sim = Simulation(spec, device="cpu")
        recs = [sim.step() for _ in range(30)]
        runs.append((sim.snapshot(), [r.density_iterations for r in recs]))
    assert runs[0][1] == runs[1][1]
    for key in ("id", "x", "v", "rho", "p"):
        assert np.array_equal(runs[0][0][key], runs[1][0][key]), key


@pytest.mark.slow
def test_a_fluid_of_half_the_density_moves_alike_and_pushes_a_solid_half_as_hard():
    # incompressible flow of one density: the motion does not depend on ρ0, the pressure and the force on a solid scale with
    # it. All the fluid a phase of 500 kg/m³ (s = ½: α·½, Δv·2, exact in binary) against the same scene of 1000 kg/m³
    fluids = [_box((0, 0, 0), (0.3, 0.4, 0.3))]
    sphere = [{"name": "ball", "shape": {"type": "sphere", "center": [0.43, 0.1, 0.15], "radius": 0.08}}]
    one = _tank(fluids, [], solids=sphere)
    two = _tank([{**fluids[0], "phase": "light"}], [{"name": "light", "rest_density": 500.0}], solids=sphere)
    runs = []
    for spec in (one, two):
        spec["physics"]["viscosity"] = 0.0
        spec["params"]["warm_start"] = "off"  # a warm start's clamp is in κ's units, which the phase scales
        sim = Simulation(spec, device="cpu")
        recs = [sim.step() for _ in range(60)]
        runs.append((sim.snapshot(), np.array([r.forces["ball"] for r in recs])))
    (a, fa), (b, fb) = runs
    for key in ("id", "x", "v", "rho"):
        assert np.array_equal(a[key], b[key]), key
    assert np.abs(fa).max() > 1.0 and np.array_equal(fb, 0.5 * fa)  # the fluid reached the ball, and pushes it half as hard
    assert np.array_equal(b["p"], 0.5 * a["p"])


def test_a_scene_of_one_fluid_builds_nothing_of_the_phases():
    sim = Simulation(_tank([_box((0, 0, 0), (0.2, 0.2, 0.2))], []), device="cpu")
    assert sim.solver.phases is None and sim.state.phase is None and not sim.solver.spec.phased
    assert sim.solver.spec == KernelSpec.of(sim.model, sim.spec.backend, sim.state.capacity)
    assert sim.phase_counts() is None and "phases" not in sim.summary([])["particles"]


def test_a_phase_not_declared_or_a_setting_not_built_with_phases_is_refused_naming_the_field():
    with pytest.raises(ValidationError, match=r"scene\.fluids\.0\.phase: phase 'oil' is not declared"):
        JobSpec.model_validate(_tank([_box((0, 0, 0), (0.2, 0.2, 0.2), "oil")], []))
    with pytest.raises(ValidationError, match="surface_tension: not built for several phases"):
        spec = _tank([_box((0, 0, 0), (0.2, 0.2, 0.2), "oil")], [{"name": "oil", "rest_density": 800.0}])
        spec["physics"]["surface_tension"] = 0.1
        JobSpec.model_validate(spec)


@pytest.mark.slow
def test_emitted_particles_carry_their_emitters_phase_through_sorts_and_a_resume():
    spec = _tank([_box((0, 0, 0), (0.6, 0.1, 0.3))], [{"name": "inflow", "rest_density": 500.0}],
                 emitters=[{"position": [0.1, 0.35, 0.15], "width": 3, "height": 3, "speed": 1.0, "phase": "inflow"}])
    spec["steps"] = 60
    sim = Simulation(spec, device="cpu")
    for _ in range(30):
        sim.step()
    x, phase = _phases(sim)
    pid = sim.state.pid.numpy()[: len(phase)]
    emitted = pid >= sim.initial_fluid
    assert emitted.any() and np.all(phase[emitted] == 1) and np.all(phase[~emitted] == 0)
    resumed = Simulation(spec, device="cpu", checkpoint=sim.checkpoint())
    a, b = sim.step(), resumed.step()
    assert a.density_iterations == b.density_iterations
    assert sim.phase_counts() == resumed.phase_counts() and sim.phase_counts()["inflow"] > 0


# ---------------------------------------------------------------- SPlisHSPlasH's multi-phase scenes

SCENES = Path(__file__).parent / "splishsplash" / "Scenes"


def _shipped(name: str, radius: float = 0.05) -> dict:
    data = json.loads((SCENES / f"{name}.json").read_text())
    data["Configuration"]["particleRadius"] = radius
    return data


def test_several_materials_become_phases_each_with_its_rest_density_viscosity_and_vorticity():
    job = translate(_shipped("MultiPhaseColoring"), str(SCENES))
    ph = job["physics"]
    assert (ph["rest_density"], ph["viscosity"]) == (1000.0, 0.02)  # first_fluid: the reference fluid
    assert [(p["name"], p["rest_density"], p["viscosity"], p.get("vorticity", 0.0)) for p in ph["phases"]] == [
        ("second_fluid", 500.0, 0.01, 0.1), ("third_fluid", 250.0, 0.015, 0.0)]  # no viscosityMethod: Standard, its block read
    assert [f.get("phase") for f in job["scene"]["fluids"]] == [None, "second_fluid"]
    assert [e.get("phase") for e in job["scene"]["emitters"]] == ["third_fluid"]
    assert job["scene"]["emitter_slots"] == 1000  # the emitting fluid's maxEmitterParticles
    assert any("3 fluid phases" in w for w in job["scene"]["source"]["warnings"])
    # a phase's setting the lab does not build with several phases is run without, and named
    data = _shipped("DoubleDamBreakMultiPhase")
    data["Materials"][1]["surfaceTensionMethod"] = 2
    warnings = translate(data, str(SCENES))["scene"]["source"]["warnings"]
    assert any(w.startswith("Materials.1.surfaceTensionMethod: 2: the lab's surface tension is not built") for w in warnings)


@pytest.mark.slow
def test_multi_phase_coloring_steps_with_vorticity_in_its_second_fluid_only():
    spec = JobSpec.model_validate(job_with_translated_scene(_shipped("MultiPhaseColoring"), str(SCENES)) | {"steps": 60})
    sim = Simulation(spec, device="cpu")
    for _ in range(60):
        sim.step()
    counts = sim.phase_counts()
    assert counts["fluid"] > 0 and counts["second_fluid"] > 0 and counts["third_fluid"] > 0  # the emitter's fluid too
    micropolar = next(t for t in sim.solver.extra_forces if hasattr(t, "angular_velocity"))
    n = int(sim.state.n_active.numpy()[0])
    omega = np.linalg.norm(micropolar.angular_velocity(sim.state), axis=1)
    phase = sim.state.phase.numpy()[:n]
    assert np.all(omega[phase != 1] == 0.0) and omega[phase == 1].max() > 0.0
