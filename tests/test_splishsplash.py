"""SPlisHSPlasH scene files translated into the lab's job: particle counts as SPlisHSPlasH's own, units and
conventions, refusals and substitutions, and `dfsph run` / `POST /jobs` taking the file as it is."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from server.specs import build_spec
from solver.config import JobSpec
from solver.errors import ConfigError
from solver.scene_setup import build_scene
from solver.simulation import Simulation
from solver.splishsplash import Refused, job_with_translated_scene, translate

DATA = Path(__file__).parent / "splishsplash"
SCENES = DATA / "Scenes"


def scene(name: str, radius: float | None = None) -> dict:
    data = json.loads((SCENES / f"{name}.json").read_text())
    if radius is not None:
        data["Configuration"]["particleRadius"] = radius
    return data


def spec_of(data: dict) -> JobSpec:
    return JobSpec.model_validate(job_with_translated_scene(data, str(SCENES)))


# SPlisHSPlasH 2.19's own count and initial bounds, measured with its pip wheel (pysplishsplash 2.19.0):
#   LD_PRELOAD=/lib/x86_64-linux-gnu/libGLdispatch.so.0 OMP_NUM_THREADS=1 VENV/bin/python \
#       benchmarks/peer_splishsplash_count.py VENV/bin/data/Scenes/DamBreakModel.json [--radius 0.04]
# r = 0.04 puts L/d = 12.5 exactly on the 1 m block: single precision and C++'s round give 12 per axis (double
# precision and Python's round would give 11)
MEASURED = [
    ("DamBreakModel", None, 6859, (-1.9, 0.1, -0.45), (-1.0, 1.0, 0.45)),
    ("DamBreakModel", 0.04, 1728, (-1.87, 0.13, -0.42), (-0.99, 1.01, 0.46)),
    ("DoubleDamBreak", None, 4732, (-1.45, 0.05, -1.45), (1.45, 0.7, 1.45)),
    ("DoubleDamBreak", 0.04, 1024, (-1.42, 0.08, -1.42), (1.44, 0.64, 1.44)),
]


@pytest.mark.parametrize("name,radius,count,lo,hi", MEASURED)
def test_fluid_blocks_hold_the_particles_splishsplash_puts_there(name, radius, count, lo, hi):
    built = build_scene(spec_of(scene(name, radius)).scene)
    assert len(built.fluid) == count
    assert np.allclose(built.fluid.min(0), lo, atol=1e-6) and np.allclose(built.fluid.max(0), hi, atol=1e-6)
    assert built.counts["inside"] == 0 and built.counts["too_close"] == 0


def test_units_and_conventions_of_dambreakmodel():
    s = spec_of(scene("DamBreakModel"))
    assert s.scene.spacing == pytest.approx(0.05)  # particleRadius 0.025 → d = 2r
    assert s.scene.container.lo == pytest.approx((-2.0, 0.0, -0.75))  # UnitBox scaled (4, 3, 1.5), moved (0, 1.5, 0)
    assert s.scene.container.hi == pytest.approx((2.0, 3.0, 0.75))
    p = s.params
    assert p.density_threshold == pytest.approx(5e-4) and p.divergence_threshold == pytest.approx(1e-3)  # 0.05 %, 0.1 %
    assert (p.min_density_iterations, p.max_density_iterations, p.min_divergence_iterations) == (2, 100, 1)
    assert p.adaptive_dt and p.cfl == pytest.approx(0.8) and p.dt == pytest.approx(0.005)  # cflFactor 1, cflMax 5 ms
    assert p.warm_start == "splishsplash"
    assert s.physics.viscosity == pytest.approx(0.01) and s.physics.rest_density == 1000.0
    joined = " ".join(s.scene.source.warnings)
    assert "boundaryHandlingMethod: 2" in joined and "viscosityMethod: 1" in joined and "cflMethod: 1" in joined


def test_a_fixed_step_and_stop_at_set_dt_and_the_length():
    data = scene("DamBreakModel", 0.05)
    data["Configuration"].update(cflMethod=0, timeStepSize=0.002, stopAt=0.5)
    s = spec_of(data)
    assert not s.params.adaptive_dt and s.params.dt == 0.002 and s.time == 0.5 and s.n_steps() == 250
    assert not any("cflMethod" in w for w in s.scene.source.warnings)


def test_the_jobs_own_settings_win_over_the_files():
    s = JobSpec.model_validate({"scene": scene("DamBreakModel", 0.05), "params": {"dt": 0.001, "adaptive_dt": False},
                                "steps": 7})
    assert s.params.dt == 0.001 and not s.params.adaptive_dt and s.steps == 7
    assert s.params.density_threshold == pytest.approx(5e-4)  # the rest still from the file


def test_another_pressure_solver_runs_as_dfsph_with_a_warning():
    s = spec_of(scene("CompressibleSPH_WCSPH", 0.05))
    assert any("simulationMethod: 0 (WCSPH) run with DFSPH" in w for w in s.scene.source.warnings)
    assert s.params.density_threshold == pytest.approx(1e-4)  # SPlisHSPlasH's DFSPH default, 0.01 %


@pytest.mark.parametrize("name,needle", [
    ("Emitter", None),  # (runs: its emitters, tests/test_emitters.py)
])
def test_what_the_lab_lacks_is_refused_naming_the_setting(name, needle):
    if needle is None:
        translate(scene(name), str(SCENES))
        return
    with pytest.raises(Refused, match=needle):
        translate(scene(name), str(SCENES))


def test_every_reason_is_given_at_once():
    data = scene("DamBreakModel")
    data["Configuration"]["sim2D"] = True
    data["Materials"][0]["vorticityMethod"] = 2
    data["RigidBodies"][0]["isDynamic"] = True
    with pytest.raises(Refused) as e:
        translate(data, str(SCENES))
    joined = "; ".join(e.value.reasons)
    assert "Configuration.sim2D" in joined and "Materials.0.vorticityMethod: 2 (Vorticity confinement" in joined
    assert "RigidBodies.0.isDynamic" in joined


def test_rotated_and_unevenly_scaled_bodies_become_meshes_with_their_vertices_moved(tmp_path):
    shutil.copytree(DATA, tmp_path / "pss")
    data = scene("DamBreakModel", 0.05)
    data["RigidBodies"].append({"geometryFile": "../models/UnitBox.obj", "translation": [0.5, 0.5, 0], "scale": [0.4, 0.2, 0.4],
                                "rotationAxis": [0, 0, 1], "rotationAngle": math.pi / 4})
    data["RigidBodies"].append({"geometryFile": "../models/sphere.obj", "translation": [1.4, 0.6, 0], "scale": [0.1, 0.2, 0.1]})
    s = JobSpec.model_validate(job_with_translated_scene(data, str(tmp_path / "pss" / "Scenes")))
    box, sphere = s.scene.solids
    v = np.asarray(box.shape.vertices)
    # the 0.4 × 0.2 box turned 45° about z: its corners at ±(0.2, 0.1) rotated, about (0.5, 0.5)
    assert v[:, 0].max() - 0.5 == pytest.approx((0.2 + 0.1) / math.sqrt(2))
    assert v[:, 2].max() == pytest.approx(0.2)
    lo, hi = sphere.shape.shape().bounds()
    # sphere.obj has radius 1: scaled (0.1, 0.2, 0.1)
    assert hi - lo == pytest.approx([0.2, 0.4, 0.2], rel=2e-2)
    assert np.allclose((lo + hi) / 2, (1.4, 0.6, 0.0), atol=5e-3)


def test_a_body_turned_by_a_right_angle_stays_a_box():
    data = scene("DamBreakModel", 0.05)
    data["RigidBodies"].append({"geometryFile": "../models/UnitBox.obj", "translation": [0.5, 0.5, 0], "scale": [0.4, 0.2, 0.3],
                                "rotationAxis": [0, 1, 0], "rotationAngle": math.pi / 2})
    solid = spec_of(data).scene.solids[0]
    assert solid.shape.type == "box"
    assert np.asarray(solid.shape.hi) - np.asarray(solid.shape.lo) == pytest.approx([0.3, 0.2, 0.4])


def test_build_spec_reads_a_file_and_names_it(tmp_path):
    s = build_spec(str(SCENES / "DamBreakModel.json"))
    assert s.scene.source.file.endswith("DamBreakModel.json")
    data = scene("Obstacle")
    data["Materials"][0]["vorticityMethod"] = 2  # vorticity confinement
    (tmp_path / "Confined.json").write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="Confined.json: SPlisHSPlasH scene refused: Materials.0.vorticityMethod: 2"):
        build_spec(str(tmp_path / "Confined.json"))


@pytest.mark.slow
def test_dfsph_run_takes_the_file_and_stores_the_translation(tmp_path):
    f = tmp_path / "Scenes" / "DamBreakCoarse.json"
    f.parent.mkdir()
    f.write_text(json.dumps(scene("DamBreakModel", 0.05)))
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-m", "server.cli", "run", str(f), "--steps", "3", "--device", "cpu", "--out", str(out),
                        "--quiet"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert "dfsph: warning: scene.source: Configuration.boundaryHandlingMethod" in p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["particles"]["fluid"] == 9**3  # round(1/0.1) − 1 per axis
    assert s["spec"]["scene"]["source"]["format"] == "splishsplash"
    assert s["spec"]["scene"]["container"]["hi"] == [2.0, 3.0, 0.75]
    assert any("viscosityMethod: 1" in w for w in s["setup"]["warnings"])


def test_post_jobs_takes_the_scene_as_it_is(tmp_path):
    from fastapi.testclient import TestClient

    from server.app import create_app

    with TestClient(create_app(tmp_path / "data", device="cpu", max_particles=20_000)) as client:
        r = client.post("/jobs", json={"scene": scene("DamBreakModel", 0.05), "steps": 2})
        assert r.status_code == 201, r.text
        spec = client.get(f"/jobs/{r.json()['id']}").json()["spec"]
        assert spec["scene"]["kind"] == "custom" and spec["scene"]["source"]["file"] is None
        assert spec["params"]["density_threshold"] == pytest.approx(5e-4)
        confined = scene("Obstacle", 0.05)
        confined["Materials"][0]["vorticityMethod"] = 2
        r = client.post("/jobs", json={"scene": confined, "steps": 2})
        assert r.status_code == 422 and "vorticityMethod" in r.text


def test_the_compatibility_table_runs_a_scene_coarsened_and_names_refusals(tmp_path):
    import argparse

    from benchmarks import harness
    from benchmarks.splishsplash_scenes import run_scene, table

    args = argparse.Namespace(full=False, max_fluid=800, steps=2, device="cpu")
    machine = harness.Machine.of("cpu")
    rows = run_scene(SCENES / "DamBreakModel.json", args, machine, "test", "test")
    confined = scene("Obstacle")
    confined["Materials"][0]["vorticityMethod"] = 2  # vorticity confinement: refused
    (tmp_path / "Obstacle.json").write_text(json.dumps(confined))
    rows += run_scene(tmp_path / "Obstacle.json", args, machine, "test", "test")
    by = {r.metric: r for r in rows}
    assert by["splishsplash.DamBreakModel.runs"].value == 1.0
    assert by["splishsplash.DamBreakModel.runs"].extra["status"] == "substituted"
    assert 400 < by["splishsplash.DamBreakModel.fluid_particles"].value <= 800  # the 1 m³ block at a coarser radius
    assert by["splishsplash.Obstacle.runs"].extra["reasons"] == ["vorticity"]
    assert table(rows).startswith("2 scenes: 1 run (0 as they are, 1 with substitutions), 1 refused")


def test_a_material_that_names_no_viscosity_method_has_splishsplashs_standard_viscosity():
    # SPlisHSPlasH 2.19 (FluidModel::init) selects the Standard model with 0.01 where a material names none
    data = scene("DamBreakModel")
    for m in data.get("Materials", []):
        m.pop("viscosityMethod", None)
        m.pop("Standard viscosity", None)
    s = spec_of(data)
    assert s.physics.viscosity == pytest.approx(0.01)
    assert any("viscosityMethod: 1 (not given: SPlisHSPlasH's default) (Standard, viscosity 0.01)" in w for w in s.scene.source.warnings)
    data["Materials"] = [{"id": "Fluid", "viscosityMethod": 0}]
    assert spec_of(data).physics.viscosity == 0.0  # a material that turns it off keeps it off


def test_the_full_table_ends_an_open_scene_without_stop_at_when_its_fluid_has_all_fallen_out(tmp_path):
    import argparse

    from benchmarks import harness
    from benchmarks.splishsplash_scenes import run_scene, table

    blob = {"Configuration": {"particleRadius": 0.05, "timeStepSize": 0.005, "cflMethod": 0},
            "FluidBlocks": [{"start": [0, 0, 0], "end": [0.3, 0.3, 0.3], "translation": [0, 3, 0]}]}
    (tmp_path / "Blob.json").write_text(json.dumps(blob))
    args = argparse.Namespace(full=True, max_fluid=800, steps=2, device="cpu", time_without_stop=3.0)
    rows = run_scene(tmp_path / "Blob.json", args, harness.Machine.of("cpu"), "test", "test")
    by = {r.metric: r for r in rows}
    run = by["splishsplash.Blob.runs"]
    assert run.value == 1.0 and run.extra["ended"].startswith("its fluid left the open domain at")
    assert 0.1 < by["splishsplash.Blob.simulated_time"].value < 1.0  # a fall through the domain's margin, not 3 s
    assert "ended: its fluid left the open domain" in table(rows)


def test_a_table_of_several_runs_takes_each_scene_from_the_last_run_that_has_it(tmp_path):
    from benchmarks.rows import Row, write
    from benchmarks.splishsplash_scenes import merged_rows, table

    def run(name, scenes):
        rows = [Row(metric=f"splishsplash.{scene}.{metric}", value=v, unit="1", card="c", driver="d", commit="x", command="c",
                    date="2026", device="cpu", run=name, extra=extra)
                for scene, status, fluid in scenes
                for metric, v, extra in [("runs", float(status != "refused"), {"status": status, "radius": 0.1, "reasons":
                                          ["drag"] if status == "refused" else [], "warnings": []}),
                                         ("fluid_particles", fluid, {})] if metric == "runs" or status != "refused"]
        write(rows, tmp_path / f"{name}.jsonl")
        return tmp_path / f"{name}.jsonl"

    old = run("old", [("A", "runs", 10.0), ("B", "refused", 0.0)])
    new = run("new", [("B", "runs", 30.0)])
    text = table(merged_rows([old, new]))
    assert text.startswith("2 scenes: 2 run (2 as they are, 0 with substitutions), 0 refused")
    assert "| B | runs | 0.1 | 30 |" in text and "drag" not in text


def test_a_scene_without_a_container_runs_in_an_open_domain_around_it():
    s = spec_of(scene("BucklingModel_Weiler2018"))
    assert s.scene.open_domain
    lo, hi = np.asarray(s.scene.container.lo), np.asarray(s.scene.container.hi)
    floor = s.scene.solids[0].shape  # UnitBox scaled (3, 0.5, 3), moved (0, −0.25, 0)
    assert floor.lo == pytest.approx((-1.5, -0.5, -1.5)) and floor.hi == pytest.approx((1.5, 0.0, 1.5))
    assert np.all(lo < floor.lo) and np.all(hi > np.asarray(s.scene.fluids[0].shape.hi))
    assert any("open domain" in w for w in s.scene.source.warnings)


def test_initial_velocities_of_blocks_are_kept():
    s = spec_of(scene("CompressibleSPH_WCSPH", 0.05))
    assert [tuple(f.velocity) for f in s.scene.fluids] == [(5.0, 0.0, 0.0), (-5.0, 0.0, 0.0)]
    built = build_scene(s.scene)
    assert sorted(set(built.velocity[:, 0])) == [-5.0, 5.0]
    assert np.all(built.velocity[built.fluid[:, 0] < 0, 0] == 5.0)


# SPlisHSPlasH's own (benchmarks/peer_splishsplash_count.py on Bunny_vs_Dragon.json and GridModel_Bender2019.json):
# the bunny's particle file turned half a turn about y and moved; the grid's scaled by 0.125 and moved
@pytest.mark.parametrize("name,count,lo,hi", [
    ("Bunny_in_tank", 7348, (-2.794811, 0.125, -0.631256), (-1.194811, 1.725, 0.618744)),
    ("GridModel_Bender2019", 400, (-0.89375, 0.440625, -0.89375), (0.8875, 0.440625, 0.8875)),
])
def test_fluid_models_read_from_particle_files_as_splishsplash_places_them(name, count, lo, hi):
    s = spec_of(scene(name))
    assert s.scene.fluids[0].shape.type == "particles"
    built = build_scene(s.scene)
    assert len(built.fluid) == count
    assert np.allclose(built.fluid.min(0), lo, atol=2e-6) and np.allclose(built.fluid.max(0), hi, atol=2e-6)


def test_a_particle_file_that_is_not_one_is_refused_naming_it(tmp_path):
    (tmp_path / "bad.bgeo").write_bytes(b"not a bgeo file at all")
    data = scene("Bunny_in_tank")
    data["FluidModels"][0]["particleFile"] = str(tmp_path / "bad.bgeo")
    with pytest.raises(Exception, match="cannot read particle file bad.bgeo: not a BGEO file"):
        spec_of(data)


def test_zorilla_surface_tension_runs_as_akincis_with_its_coefficient():
    s = spec_of(scene("SurfaceTension_NoGravCube_ZR2020"))
    assert s.physics.surface_tension == pytest.approx(0.1)
    assert any("surfaceTensionMethod: 5 (Zorilla, Ritter, et al. 2020, surfaceTension 0.1) run as" in w
               for w in s.scene.source.warnings)
    data = scene("SurfaceTension_NoGravCube_ZR2020")
    data["Materials"][0]["surfaceTensionMethod"] = 4  # Jeske 2023: Akinci's with SPlisHSPlasH's default γ (tests/test_emitters.py)
    assert translate(data, str(SCENES))["physics"]["surface_tension"] == pytest.approx(0.05)


def test_dynamic_bodies_take_splishsplash_pbd_keys_and_defaults():
    s = spec_of(scene("DoubleDamBreakWithSphere", 0.05))
    body = s.scene.solids[0].body
    assert body.density == 20.0 and tuple(body.velocity) == (1.0, 0.0, 0.0) and body.restitution == 0.6
    joined = " ".join(s.scene.source.warnings)
    assert "RigidBodies.1.particleFile: sphere.bgeo run as the lab's own sampling" in joined
    assert "friction 0.2 left out" in joined
    # PBD's loader: density 1, restitution 0.6 by default, and a body that does not say isDynamic is dynamic once
    # another one is (SPlisHSPlasH's own reader alone would keep it still)
    data = scene("DoubleDamBreakWithSphere", 0.05)
    extra = {"geometryFile": "../models/sphere.obj", "translation": [-1.0, 2.0, 0.0], "scale": [0.2, 0.2, 0.2]}
    data["RigidBodies"].append(extra)
    for b in data["RigidBodies"][1:]:
        b.pop("density", None)
    s = spec_of(data)
    assert [(x.name, x.body.density) for x in s.scene.solids] == [("body1", 1.0), ("body2", 1.0)]
    data["RigidBodies"][1]["isDynamic"] = False
    assert all(x.body is None for x in spec_of(data).scene.solids)
    data["RigidBodies"][2]["isDynamic"] = True
    data["RigidBodies"][2]["density"] = -5
    with pytest.raises(Refused, match="RigidBodies.2.density: must be positive"):
        translate(data, str(SCENES))


def test_a_translated_dynamic_body_moves_under_gravity_and_the_fluid_and_a_static_one_stays():
    def sphere(x, y, **over):
        return {"geometryFile": "../models/sphere.obj", "translation": [x, y, 0.15], "scale": [0.06] * 3, **over}

    data = {"Configuration": {"particleRadius": 0.02, "cflMethod": 0, "timeStepSize": 0.002},
            "RigidBodies": [{"geometryFile": "../models/UnitBox.obj", "translation": [0.3, 0.25, 0.15],
                             "scale": [0.6, 0.5, 0.3], "isWall": True, "isDynamic": False},
                            sphere(0.12, 0.42, isDynamic=True, density=2500),  # in the air: falls
                            sphere(0.3, 0.13, isDynamic=True, density=300),  # under water: rises
                            sphere(0.48, 0.13, isDynamic=False)],  # held
            "FluidBlocks": [{"start": [0, 0, 0], "end": [0.6, 0.3, 0.3]}]}
    sim = Simulation(job_with_translated_scene(data, str(SCENES)), device="cpu")
    mass = sim.bodies.solids[0].body.mass  # from the mesh at 2500 kg/m³: sphere.obj's volume 4.09487 × 0.06³
    assert mass == pytest.approx(2500 * 4.09487 * 0.06**3, rel=1e-4)
    recs = [sim.step() for _ in range(150)]
    falling, rising = (np.array([r.bodies[k]["x"][1] for r in recs]) for k in ("body1", "body2"))
    t = recs[40].time  # before it reaches the water (0.11 s)
    assert falling[0] - falling[40] == pytest.approx(0.5 * 9.81 * (t - 0.002) ** 2, rel=0.05)  # free fall in the air
    # under water it first sinks as the fluid settles round it (0.1 s), then buoyancy beats its 300 kg/m³
    assert rising[-1] > rising[0] + 0.02 and recs[-1].bodies["body2"]["v"][1] > 0.3
    assert "body3" not in recs[-1].bodies  # still: no pose, not moved
    assert np.mean([r.forces["body3"][1] for r in recs[-20:]]) > 0  # and its force measured, up


def test_the_micropolar_model_runs_with_the_scenes_coefficients_and_splishsplash_defaults():
    s = spec_of(scene("Obstacle", 0.05))
    p = s.physics
    assert (p.vorticity, p.vorticity_viscosity, p.vorticity_inverse_inertia) == (0.15, 0.2, 0.5)  # "Bender et al. 2017"
    assert not any("vorticity" in w for w in s.scene.source.warnings)  # as it is: nothing substituted
    data = scene("Obstacle", 0.05)
    del data["Materials"][0]["Bender et al. 2017"]
    p = spec_of(data).physics  # MicropolarModel_Bender2017's defaults
    assert (p.vorticity, p.vorticity_viscosity, p.vorticity_inverse_inertia) == (0.01, 0.1, 0.5)
    data["Materials"][0]["vorticityMethod"] = 3
    with pytest.raises(Refused, match="vorticityMethod: 3 .Liu et al. 2021.: only the micropolar model"):
        translate(data, str(SCENES))


def test_weiler_2018_runs_as_the_implicit_viscosity_with_its_own_settings():
    s = spec_of(scene("BucklingModel_Weiler2018"))
    iv = s.physics.implicit_viscosity
    assert (iv.kinematic, iv.boundary, iv.max_iterations, iv.tolerance) == (5.0, 5.0, 200, pytest.approx(0.05))
    assert s.physics.viscosity == 0.0  # XSPH off: the implicit model alone
    assert not any("viscosity" in w for w in s.scene.source.warnings)


def test_the_other_implicit_models_run_as_weilers_with_a_warning():
    s = spec_of(scene("CoilingModel_Bender2017"))
    iv = s.physics.implicit_viscosity
    assert (iv.kinematic, iv.boundary, iv.max_iterations, iv.tolerance) == (0.5, 0.0, 100, pytest.approx(0.05))
    assert any("viscosityMethod: 2 (Bender and Koschier 2017, viscosity 0.5) run as the lab's implicit viscosity" in w
               for w in s.scene.source.warnings)
    data = scene("CoilingModel_Bender2017")
    data["Materials"][0]["Bender and Koschier 2017"]["viscoMaxError"] = 2.0
    with pytest.raises(Refused, match="viscoMaxError: 2 is outside"):
        translate(data, str(SCENES))


def test_a_coarse_coiling_scene_runs_with_its_viscosity_solve():
    spec = spec_of(scene("CoilingModel_Weiler2018")).model_copy(update={"steps": 3, "time": None})
    sim = Simulation(spec, device="cpu")
    recs = [sim.step() for _ in range(3)]
    assert sim.solver.viscosity is not None
    # a column in free fall moves as one: the solve starts converged (a uniform velocity is A's own), 0 iterations
    assert all(r.viscosity_iterations == 0 and r.viscosity_error < 0.05 for r in recs)
