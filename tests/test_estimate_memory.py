"""The estimate counts every particle and byte a job allocates, boundary included (issue 33, finding 2): its host
figure within 25 % of the peak a job really reaches (ru_maxrss of a fresh process on the CPU), and a wide, shallow tank
refused at submission for its boundary particles."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from server.app import create_app

ROOT = Path(__file__).resolve().parents[1]

# the job is set up and stepped once after a tiny job (with a solid) has loaded the kernels (compiling them may have
# taken more memory than the job: the peak, VmHWM, is reset by writing 5 to clear_refs), so the peak over the process
# before it is the job's own memory
MEASURE = """
import json, sys
def status(key):
    return next(int(l.split()[1]) * 1024 for l in open("/proc/self/status") if l.startswith(key))
from server.warp_log import init_warp
init_warp(False)
from solver import JobSpec, estimate_memory
from solver.simulation import Simulation
tiny = {"scene": {"kind": "custom", "spacing": 0.1, "container": {"type": "box", "lo": [0, 0, 0], "hi": [1, 1, 1]},
                  "solids": [{"name": "b", "shape": {"type": "sphere", "center": [0.5, 0.7, 0.5], "radius": 0.2}}]}, "steps": 1}
Simulation(tiny, device="cpu").step()
spec = JobSpec.model_validate(json.loads(sys.argv[1]))
open("/proc/self/clear_refs", "w").write("5")
before = status("VmRSS")
sim = Simulation(spec, device="cpu")
sim.step()
peak = status("VmHWM") - before
print(json.dumps({"estimate": estimate_memory(spec, "cpu"), "peak": peak, "boundary": sim.n_boundary, "fluid": sim.capacity}))
"""


def _tank(x: float, z: float, fluid=(0.5, 0.5, 0.5)) -> dict:
    return {"kind": "custom", "spacing": 0.1, "container": {"type": "box", "lo": [0, 0, 0], "hi": [x, 1, z]},
            "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": list(fluid)}}]}


@pytest.mark.parametrize("scene", [_tank(40, 40), _tank(5, 5, (5, 1, 5)),
                                   _tank(20, 4) | {"solids": [{"name": "ball", "shape": {"type": "sphere", "center": [10, 0.5, 2],
                                                                                          "radius": 0.4}}]}],
                         ids=["walls", "fluid", "sphere"])
def test_host_estimate_is_within_a_quarter_of_the_measured_peak(scene):
    out = subprocess.run([sys.executable, "-c", MEASURE, json.dumps({"scene": scene, "steps": 1})], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    est = r["estimate"]
    assert abs(est["boundary"] - r["boundary"]) <= 0.25 * r["boundary"]
    assert abs(est["fluid"] - r["fluid"]) <= 0.25 * r["fluid"] + 1
    assert r["peak"] > 0.5 * 2**20  # the job's own memory was seen at all
    assert 0.75 * r["peak"] <= est["host_bytes"] <= 1.25 * r["peak"], r


def test_a_kilometre_wide_tank_of_124_fluid_particles_is_refused_for_its_boundary_particles(tmp_path):
    """The issue's tank: 2·10⁸ boundary particles were accepted and killed for memory while being set up."""
    body = {"scene": _tank(1000, 1000), "steps": 10}
    with TestClient(create_app(tmp_path / "data", device="cpu", start_worker=False)) as c:
        r = c.post("/jobs", json=body)
        assert r.status_code == 413, r.text
        assert "boundary particles" in r.json()["detail"] and "--max-boundary-particles" in r.json()["detail"]
        est = c.post("/jobs/estimate", json=body).json()
        assert est["boundary"] > 1.9e8 and est["host_bytes"] > 128 * 1.9e8 and "boundary particles" in est["refused"]
        assert c.get("/jobs").json() == []
    # a smaller cap covers them too
    with TestClient(create_app(tmp_path / "data2", device="cpu", start_worker=False, max_boundary_particles=10_000)) as c:
        r = c.post("/jobs", json={"scene": _tank(20, 20), "steps": 10})
        assert r.status_code == 413 and "limit of 10,000" in r.json()["detail"], r.text
