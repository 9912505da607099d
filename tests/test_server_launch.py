"""Before a launch: presets suited to the device and a cost estimate (particles, memory, steps, run time)
that uses this server's own measurements once it has some."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.estimates import DEFAULT_NS_PER_PARTICLE_STEP
from solver import JobSpec, estimate_memory
from tests.server_util import TINY, tiny, wait_status

CONFIRM_SECONDS = 180  # the dashboard asks before queueing anything estimated longer


@pytest.fixture()
def client(tmp_path):
    with TestClient(create_app(tmp_path / "data", device="cpu")) as c:
        yield c


def test_presets_are_valid_and_the_default_suits_the_cpu(client):
    doc = client.get("/presets").json()
    assert doc["device"] == "cpu" and doc["default"] == "small dam break"
    by = {}
    for p in doc["presets"]:
        r = client.post("/jobs/estimate", json=p["request"])
        assert r.status_code == 200, (p["name"], r.text)
        by[p["name"]] = r.json()
    # the form's starting point is quick on the CPU; the paper's scene is not, and the estimate says so
    assert by["small dam break"]["seconds"] < CONFIRM_SECONDS and by["small dam break"]["fluid"] == 2250
    paper = by["paper's dam break 1.1 M"]
    assert paper["fluid"] == 1_152_000 and paper["seconds"] > 10 * CONFIRM_SECONDS
    spec = JobSpec.model_validate({k: v for k, v in doc["presets"][-1]["request"].items() if not k.endswith("_interval")})
    assert paper["bytes"] == estimate_memory(spec)["bytes"] and paper["steps"] == 1000
    # no job measured yet: the documented constant
    assert paper["ms_per_step"] == pytest.approx(1_152_000 * DEFAULT_NS_PER_PARTICLE_STEP["cpu"] * 1e-6)


def test_the_estimate_uses_this_servers_measured_step_time(client):
    job_id = client.post("/jobs", json=tiny(20)).json()["id"]
    done = wait_status(client, job_id, ("done", "failed"))
    assert done["status"] == "done"
    measured = done["summary"]["ms_per_step_median"]
    e = client.post("/jobs/estimate", json=tiny(1000)).json()
    assert f"job {job_id}" in e["basis"]
    assert e["ms_per_step"] == pytest.approx(max(2.0, measured)) and e["seconds"] == pytest.approx(e["ms_per_step"])
    # twice the particles, about twice the time (linear scaling from the measured job); 10× too far: the constant
    double = TINY["scene"] | {"box": [1.0, 1.0, 0.5], "fluid_height": 0.5}
    e2 = client.post("/jobs/estimate", json={"scene": double, "steps": 1000}).json()
    assert e2["fluid"] == 2 * e["fluid"] and e2["ms_per_step"] == pytest.approx(max(2.0, 2 * measured))
    far = client.post("/jobs/estimate", json={"scene": TINY["scene"] | {"spacing": 0.02}, "steps": 10}).json()
    assert "default" in far["basis"]


def test_an_experiment_estimate_adds_up_its_jobs(client):
    single = client.post("/jobs/estimate", json=tiny(50)).json()
    body = {"base": tiny(50), "sweep": {"params.density_threshold": [1e-3, 1e-4, 1e-5]}, "repeats": 2}
    e = client.post("/experiments/estimate", json=body).json()
    assert e["jobs"] == 6 and e["steps"] == 300 and e["seconds"] == pytest.approx(6 * single["seconds"])
    assert client.get("/jobs").json() == []  # nothing queued


def test_what_the_server_would_refuse_is_said_before_submitting(tmp_path):
    with TestClient(create_app(tmp_path / "data", device="cpu", max_particles=100)) as c:
        e = c.post("/jobs/estimate", json=tiny(10)).json()
        assert e["fluid"] == 125 and "limit of 100" in e["refused"]
        assert c.post("/jobs", json=tiny(10)).status_code == 413
    bad = TestClient(create_app(tmp_path / "d2", device="cpu", start_worker=False))
    assert bad.post("/jobs/estimate", json=tiny(10) | {"steps": 0}).status_code == 422
