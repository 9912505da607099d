"""Scenes of one's own, run: forces and torques on every measured solid, mesh containers, files through the CLI and REST."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from fastapi.testclient import TestClient

from server.app import create_app
from solver import JobSpec, Simulation
from tests import mesh_files
from tests.server_util import wait_status

TANK = {"type": "box", "lo": [0, 0, 0], "hi": [0.8, 0.8, 0.4]}
WATER = {"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.8, 0.6, 0.4]}}
POST = {"name": "post", "shape": {"type": "box", "lo": [0.1, 0.0, 0.1], "hi": [0.3, 0.4, 0.3]}}
CAN = {"name": "can", "shape": {"type": "cylinder", "center": [0.6, 0.3, 0.2], "radius": 0.1, "height": 0.2}}


def custom(**over) -> dict:
    return {"kind": "custom", "spacing": 0.05, "container": TANK, "fluids": [WATER]} | over


def test_two_solids_each_report_force_and_torque():
    spec = JobSpec(scene=custom(solids=[POST, CAN, {"name": "rock", "measure": False,
                                                       "shape": {"type": "sphere", "center": [0.4, 0.7, 0.2], "radius": 0.08}}]), steps=20)
    sim = Simulation(spec, device="cpu")
    recs = [sim.step() for _ in range(20)]
    assert set(recs[-1].forces) == {"post", "can"} == set(recs[-1].torques)  # the unmeasured rock has none
    assert sim.model.n_probed == 2
    row = recs[-1].to_row()
    assert {"force_post_y", "force_can_y", "torque_post_z", "torque_can_x"} <= set(row)
    # both feel the fluid from the first steps: the post is pushed down and sideways by the water around it, the can up
    # once the fluid that fell onto its top at the start has been met by the pressure from below (about 6 steps)
    summary = {s["name"]: s for s in sim.summary(recs)["solids"]}
    assert summary["can"]["buoyancy"] == pytest.approx(1000 * 9.81 * np.pi * 0.01 * 0.2)
    assert np.mean([r.forces["can"][1] for r in recs[10:]]) > 0 and np.linalg.norm(recs[-1].forces["post"]) > 0
    info = {s["name"]: s for s in sim.solids_info()}
    assert info["rock"]["measured"] is False and info["rock"]["volume"] == pytest.approx(4 / 3 * np.pi * 0.08**3)


@pytest.mark.slow
def test_a_plate_holding_back_water_feels_the_hydrostatic_thrust_at_a_third_of_the_depth():
    # water 0.6 deep on the left of a plate standing on the floor: thrust ρ g H² W / 2 in +x, acting H/3 above the
    # floor, so about the plate's centre (0.4 m up) the torque is τ_z = −(H/3 − 0.4)·F_x
    plate = {"name": "plate", "shape": {"type": "box", "lo": [0.3, 0.0, 0.0], "hi": [0.4, 0.8, 0.4]}}
    water = {"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.3, 0.6, 0.4]}}
    spec = JobSpec(scene=custom(fluids=[water], solids=[plate]), params={"dt": 0.004})
    sim = Simulation(spec, device="cpu")
    recs = [sim.step() for _ in range(120)][40:]
    fx = np.mean([r.forces["plate"][0] for r in recs])
    tz = np.mean([r.torques["plate"][2] for r in recs])
    thrust = 1000 * 9.81 * 0.6**2 * 0.4 / 2
    assert fx == pytest.approx(thrust, rel=0.1)
    height = 0.4 - tz / fx  # where the thrust acts, above the floor
    assert height == pytest.approx(0.2, abs=0.03)
    assert abs(np.mean([r.torques["plate"][0] for r in recs])) < 0.05 * abs(tz)  # nothing about x: the water is even in z


def test_no_solid_no_force_slot():
    sim = Simulation(JobSpec(scene=custom(), steps=1), device="cpu")
    rec = sim.step()
    assert sim.model.n_probed == 0 and rec.forces == {} and rec.torques == {}
    assert not any(k.startswith(("force_", "torque_")) for k in rec.to_row())


@pytest.mark.slow
def test_mesh_box_container_holds_the_same_column_as_the_built_in_box(tmp_path):
    stl = mesh_files.write(mesh_files.box((0, 0, 0), (0.5, 1.0, 0.5)), tmp_path / "tank.stl")
    water = {"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.5, 0.5, 0.5]}}
    runs = {}
    for name, tank in (("box", {"type": "box", "lo": [0, 0, 0], "hi": [0.5, 1.0, 0.5]}), ("mesh", {"type": "mesh", "path": stl})):
        sim = Simulation(JobSpec(scene=custom(container=tank, fluids=[water]), params={"dt": 0.004}), device="cpu")
        recs = [sim.step() for _ in range(60)]
        snap = sim.snapshot()
        runs[name] = (recs, snap)
    (rb, sb), (rm, sm) = runs["box"], runs["mesh"]
    assert len(sb["x"]) == len(sm["x"]) == 1000 and rm[-1].lost == 0
    # the column's centre of mass and its mean density agree to a small part of a spacing / a permille
    assert abs(sm["x"][:, 1].mean() - sb["x"][:, 1].mean()) < 0.05 * 0.05
    assert abs(sm["rho"].mean() / sb["rho"].mean() - 1) < 2e-3
    # the density at the floor (bottom layer) is the hydrostatic one in both
    for s in (sb, sm):
        floor = s["rho"][s["x"][:, 1] < 0.05]
        assert abs(floor.mean() / 1000.0 - 1.0) < 0.01
    # the free surface settles as fast (its top particles fall at up to ~0.8 m/s in both)
    assert max(r.max_speed for r in rm[30:]) < 1.25 * max(r.max_speed for r in rb[30:])


def dfsph(*args):
    return subprocess.run([sys.executable, "-m", "server.cli", *args], capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_cli_runs_a_scene_file_and_refuses_a_bad_one(tmp_path):
    mesh_files.write(mesh_files.icosphere(0.1, center=(0.6, 0.3, 0.2)), tmp_path / "ball.obj")
    scene = custom(solids=[POST, {"name": "ball", "shape": {"type": "mesh", "path": "ball.obj"}}])
    (tmp_path / "scene.yaml").write_text(yaml.safe_dump(scene))
    out = tmp_path / "run"
    p = dfsph("run", str(tmp_path / "scene.yaml"), "--steps", "3", "--device", "cpu", "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert [x["name"] for x in s["solids"]] == ["post", "ball"] and all(len(x["torque_mean"]) == 3 for x in s["solids"])
    assert s["setup"]["inside"] > 0
    rows = list(csv.DictReader(open(out / "series.csv")))
    assert {"force_ball_y", "torque_post_z"} <= set(rows[0])
    # a whole job in a JSON file, with --set on top
    (tmp_path / "job.json").write_text(json.dumps({"scene": scene, "params": {"dt": 0.002}, "steps": 2}))
    p = dfsph("run", str(tmp_path / "job.json"), "--set", "params.viscosity=0.02", "--device", "cpu", "--out", str(tmp_path / "j"), "--quiet")
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "j" / "summary.json").read_text())
    assert s["steps"] == 2 and s["params"]["dt"] == 0.002
    # refused before anything runs: no output directory
    bad = custom(fluids=[{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.9, 0.5, 0.4]}}])
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(bad))
    p = dfsph("run", str(tmp_path / "bad.yaml"), "--steps", "3", "--device", "cpu", "--out", str(tmp_path / "b"), "--quiet")
    assert p.returncode == 2 and "reaches outside the container" in p.stderr and not (tmp_path / "b").exists()
    mesh_files.write(mesh_files.open_sphere(radius=0.1, center=(0.6, 0.3, 0.2)), tmp_path / "open.obj")
    (tmp_path / "open.yaml").write_text(yaml.safe_dump(custom(solids=[{"name": "o", "shape": {"type": "mesh", "path": "open.obj"}}])))
    p = dfsph("run", str(tmp_path / "open.yaml"), "--steps", "3", "--device", "cpu", "--out", str(tmp_path / "o"), "--quiet")
    assert p.returncode == 2 and "dfsph: scene.solids.0.shape.path: mesh open.obj is not closed: 3 edges" in p.stderr
    assert "Traceback" not in p.stderr and not (tmp_path / "o").exists()


@pytest.mark.slow
def test_cli_runs_a_mesh_with_repair_warn_saying_so_and_a_slab_thinner_than_its_particles_depth(tmp_path):
    (tmp_path / "cup.obj").write_text(mesh_files.box_without_its_top())
    cup = {"name": "cup", "shape": {"type": "mesh", "path": "cup.obj", "scale": 0.2, "translate": [0.3, 0.1, 0.1],
                                    "repair": "warn"}}
    (tmp_path / "cup.yaml").write_text(yaml.safe_dump(custom(solids=[cup])))
    out = tmp_path / "run"
    p = dfsph("run", str(tmp_path / "cup.yaml"), "--steps", "2", "--device", "cpu", "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    assert "dfsph: warning: scene.solids.0.shape: mesh cup.obj is not closed: 4 edges with one face only" in p.stderr
    warnings = json.loads((out / "summary.json").read_text())["setup"]["warnings"]
    assert len(warnings) == 1 and "cup.obj is not closed" in warnings[0]
    # a slab 0.4 d thick, tilted so its bounds are thick: no place 0.43 d inside it, its particles on its mid-surface
    mesh_files.write(mesh_files.tilted_slab((0.4, 0.3, 0.2), 0.15, 0.02), tmp_path / "slab.stl")
    (tmp_path / "slab.yaml").write_text(yaml.safe_dump(custom(solids=[{"name": "slab", "shape": {"type": "mesh", "path": "slab.stl"}}])))
    p = dfsph("run", str(tmp_path / "slab.yaml"), "--steps", "2", "--device", "cpu", "--out", str(tmp_path / "s"), "--quiet")
    assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr
    solids = json.loads((tmp_path / "s" / "summary.json").read_text())["solids"]
    assert [x["name"] for x in solids] == ["slab"], solids


def test_rest_accepts_a_scene_description_and_refuses_a_bad_one(tmp_path):
    app = create_app(tmp_path / "data", device="cpu", max_particles=20_000)
    with TestClient(app) as client:
        small = {"kind": "custom", "spacing": 0.1, "container": {"type": "box", "lo": [0, 0, 0], "hi": [0.6, 0.6, 0.4]},
                 "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.6, 0.4, 0.4]}}],
                 "solids": [{"name": "cube", "shape": {"type": "box", "lo": [0.2, 0.1, 0.1], "hi": [0.4, 0.3, 0.3]}}]}
        r = client.post("/jobs", json={"scene": small, "steps": 3})
        assert r.status_code in (200, 201), r.text
        done = wait_status(client, r.json()["id"], "done")
        assert [s["name"] for s in done["summary"]["solids"]] == ["cube"]
        # an inline mesh that is not closed: refused with the reason
        hole = mesh_files.open_sphere(radius=0.08, center=(0.3, 0.2, 0.2))
        inline = {"type": "mesh", "vertices": hole.vertices.tolist(), "faces": hole.faces.tolist()}
        r = client.post("/jobs", json={"scene": small | {"solids": [{"name": "t", "shape": inline}]}, "steps": 3})
        assert r.status_code == 422 and "not closed" in r.text


@pytest.mark.slow
def test_buoyancy_of_an_immersed_box_cylinder_and_mesh_sphere(tmp_path):
    # three closed solids in one tank at rest (d = 0.08: the cube is 6 d wide, the can's radius 3.1 d, the icosphere's
    # 3.75 d); free settling for 1 s, then the mean vertical force over 1 s against ρ0·g·V of each, and no fluid inside
    # any of them (fluid that got through the can's former sunflower caps weighed on it: −9 % by 4 s)
    ball = mesh_files.write(mesh_files.icosphere(0.3, center=(2.0, 0.6, 0.52), subdivisions=3), tmp_path / "ball.obj")
    solids = [{"name": "cube", "shape": {"type": "box", "lo": [0.16, 0.36, 0.28], "hi": [0.64, 0.84, 0.76]}},
              {"name": "can", "shape": {"type": "cylinder", "center": [1.2, 0.6, 0.52], "radius": 0.25, "height": 0.5}},
              {"name": "ball", "shape": {"type": "mesh", "path": ball}}]
    scene = {"kind": "custom", "spacing": 0.08, "container": {"type": "box", "lo": [0, 0, 0], "hi": [2.4, 1.5, 1.04]},
             "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [2.4, 1.28, 1.04]}}], "solids": solids, "settle_time": 1.0}
    sim = Simulation(JobSpec(scene=scene, params={"dt": 0.004}), device="cpu")
    recs = []
    while sim.time < 2.0 - 1e-9:
        recs.append(sim.step())
    out = {s["name"]: s for s in sim.summary(recs)["solids"]}
    volumes = {"cube": 0.48**3, "can": np.pi * 0.25**2 * 0.5, "ball": sim.setup.solids[3].volume}
    x = sim.snapshot()["x"].astype(np.float64)
    for solid in sim.setup.solids[1:]:
        inside, depth = solid.shape.inside_distance(x)
        assert not np.any(inside & (depth > 0.08)), (solid.name, int(np.sum(inside & (depth > 0.08))))
    assert volumes["ball"] == pytest.approx(4 / 3 * np.pi * 0.3**3, rel=0.02)  # the icosphere's own volume, a little less
    for name, v in volumes.items():
        assert out[name]["buoyancy"] == pytest.approx(1000 * 9.81 * v, rel=1e-9)
        assert abs(out[name]["force_y_over_buoyancy"] - 1.0) < 0.02, (name, out[name]["force_y_over_buoyancy"])
    assert all(r.lost == 0 for r in recs)


def test_the_column_example_is_a_valid_job_whose_column_is_measured():
    from server.specs import build_spec

    spec = build_spec("examples/dam_break_column.yaml", ["scene.spacing=0.05"], steps=2)
    sim = Simulation(spec, device="cpu")
    rec = [sim.step() for _ in range(2)][-1]
    assert set(rec.forces) == {"column"} and rec.front_x is not None
    assert sim.summary([rec])["setup"]["inside"] == 0  # the water starts clear of the column


def test_an_experiment_sweeps_a_scene_description_and_tabulates_each_solid(tmp_path):
    from server.experiments import expand
    from server.jobs import Invalid

    base = {"scene": custom(solids=[POST, CAN]), "steps": 2}
    specs = expand(base, {"scene.spacing": [0.1, 0.05]}, 1, 8)
    assert [s.scene.spacing for _, s in specs] == [0.1, 0.05] and all(len(s.scene.solids) == 2 for _, s in specs)
    with pytest.raises(Invalid, match="reaches outside the container"):
        expand(base, {"scene.container": [{"type": "box", "lo": [0, 0, 0], "hi": [0.25, 0.8, 0.4]}]}, 1, 8)
    app = create_app(tmp_path / "data", device="cpu", max_particles=20_000)
    with TestClient(app) as client:
        small = custom(spacing=0.1, solids=[POST, CAN])
        r = client.post("/experiments", json={"base": {"scene": small, "steps": 2}, "sweep": {"params.dt": [0.002, 0.003]}})
        assert r.status_code in (200, 201), r.text
        exp = r.json()["id"]
        from tests.server_util import wait_for

        rows = wait_for(lambda: client.get(f"/experiments/{exp}").json(), lambda e: e["done"], timeout=120)["rows"]
        assert all({"force_post_y_mean", "force_can_y_over_buoyancy"} <= set(row) for row in rows)


def test_fluid_does_not_leak_through_a_thin_mesh_shelf(tmp_path):
    # a shelf 1.2 spacings thick (an STL box, sampled as a mesh) across the whole tank; water dropped onto it stays above
    shelf = mesh_files.write(mesh_files.box((0, 0.3, 0), (0.6, 0.36, 0.3)), tmp_path / "shelf.stl")
    scene = custom(container={"type": "box", "lo": [0, 0, 0], "hi": [0.6, 0.8, 0.3]},
                   fluids=[{"shape": {"type": "box", "lo": [0, 0.4, 0], "hi": [0.6, 0.65, 0.3]}}],
                   solids=[{"name": "shelf", "shape": {"type": "mesh", "path": shelf}}])
    sim = Simulation(JobSpec(scene=scene, params={"dt": 0.003}), device="cpu")
    recs = [sim.step() for _ in range(120)]
    y = sim.snapshot()["x"][:, 1]
    assert recs[-1].lost == 0 and len(y) == sim.initial_fluid
    assert y.min() > 0.33  # nobody under the shelf, nor past its middle (its top layer sits at 0.36 − 0.475 d)
    # the shelf carries the water's weight once it has landed
    weight = sim.initial_fluid * sim.model.mass * 9.81
    assert np.mean([r.forces["shelf"][1] for r in recs[-30:]]) == pytest.approx(-weight, rel=0.1)
