"""benchmarks/peer_bodies.py: SPlisHSPlasH's side of the released sphere built from the lab's case (its fluid exactly
the lab's, its body where the lab's boundary is), and, where SPlisHSPlasH 2.19 is installed, its light sphere run."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from benchmarks import peer_bodies as pb
from solver.geometry.particle_files import read_particles

PSS_PYTHON = os.environ.get("DFSPH_SPLISHSPLASH_PYTHON", pb.SPLISHSPLASH_PYTHON)


def splishsplash_installed() -> bool:
    if not Path(PSS_PYTHON).exists():
        return False
    from benchmarks.peer_splishsplash import worker_env

    return subprocess.run([PSS_PYTHON, "-c", "import pysplishsplash"], env=worker_env(1), capture_output=True, timeout=120).returncode == 0


def test_the_scene_has_the_labs_fluid_and_its_body_where_the_labs_boundary_is_with_the_labs_mass(tmp_path):
    spec = pb.case_spec("tiny")
    d = spec["scene"]["spacing"]
    fluid = pb.lab_simulation(spec).snapshot()["x"].astype(np.float64)
    data, density = pb.splishsplash_scene(spec, fluid, 0, tmp_path)
    model = data["FluidModels"][0]
    assert np.array_equal(read_particles(model["particleFile"]), fluid.astype(np.float32).astype(np.float64))
    container, body = data["RigidBodies"]
    assert container["isWall"] and not container["isDynamic"] and body["isDynamic"]
    assert container["scale"] == pytest.approx([0.5 + d, 0.6 + d, 0.5 + d])  # the walls' particles half a spacing out
    import trimesh

    mesh = trimesh.load(body["geometryFile"])
    radius = np.linalg.norm(mesh.vertices, axis=1)
    assert radius == pytest.approx(0.1 - (0.5 - 0.066) * d)  # the lab's sphere's particles' depth
    assert density * mesh.volume == pytest.approx(500.0 * 4 / 3 * np.pi * 0.1**3)  # the lab's mass
    assert data["Configuration"]["timeStepSize"] == 0.002 and data["Configuration"]["particleRadius"] == d / 2
    json.dumps(data)  # a scene file


@pytest.mark.skipif(not splishsplash_installed(), reason="SPlisHSPlasH 2.19 (pysplishsplash) is not installed")
def test_splishsplash_holds_the_light_sphere_then_it_rises_faster_and_faster():
    spec = pb.case_spec("tiny")
    figures, series = pb.splishsplash_figures("tiny", spec, 0, PSS_PYTHON)
    got = {name: value for name, value, *_ in figures}
    hold = spec["scene"]["settle_time"]
    held, free = series[series[:, 0] < hold + 1e-9], series[series[:, 0] > hold + 1e-9]
    y0 = held[-1, 1] - 0.002 * held[-1, 2]  # put back to its pose after each held step
    assert np.all(np.abs(held[:, 1] - y0) < 0.002 * np.abs(held[:, 2]) + 1e-6)
    thirds = np.array_split(free[:, 2], 3)
    assert 0.0 < thirds[0].mean() < thirds[1].mean() < thirds[2].mean()  # up, and faster each third
    assert free[-1, 1] > y0 + 0.005 and got["acceleration"] > 0.0
    assert got["body_mass_over_nominal"] == pytest.approx(1.0, rel=1e-3)
