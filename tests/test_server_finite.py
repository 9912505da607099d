"""NaN and ±Infinity are refused at the door with a 422 naming the field: in the scene, physics, params, backend, failure,
experiments' sweeps and live changes (they were stored as null and failed the job later, or broke GET /jobs).

The NaN and Infinity literals are written into the JSON text by hand (Python's json module writes them too,
and the server's parser reads them), as is a number too large for a double (1e400 parses as inf).
"""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.specs import build_spec
from solver.errors import ConfigError
from tests.server_util import TINY, tiny, wait_for, wait_status

SCENE = json.dumps(TINY["scene"])


@pytest.fixture
def client(tmp_path):
    app = create_app(tmp_path / "data", device="cpu", start_worker=False)
    with TestClient(app) as c:  # raises any exception that reaches the ASGI server: a 5xx fails the test there
        yield c


def post_text(client, path: str, text: str, method: str = "post"):
    return client.request(method.upper(), path, content=text, headers={"content-type": "application/json"})


@pytest.mark.parametrize("where, body", [
    ("scene.spacing", f'{{"scene": {SCENE[:-1]}, "spacing": NaN}}}}'),
    ("scene.box.1", '{"scene": {"kind": "hydrostatic", "box": [0.5, Infinity, 0.5]}}'),
    ("params.dt", f'{{"scene": {SCENE}, "params": {{"dt": NaN}}}}'),
    ("params.adaptive_range.0", f'{{"scene": {SCENE}, "params": {{"adaptive_range": [NaN, 10]}}}}'),
    ("params.adaptive_speed", f'{{"scene": {SCENE}, "params": {{"adaptive_speed": 1e400}}}}'),
    ("physics.gravity.1", f'{{"scene": {SCENE}, "physics": {{"gravity": [0, -Infinity, 0]}}}}'),
    ("physics.rest_density", f'{{"scene": {SCENE}, "physics": {{"rest_density": Infinity}}}}'),
    ("failure.max_speed", f'{{"scene": {SCENE}, "failure": {{"max_speed": Infinity}}}}'),
])
def test_non_finite_numbers_are_refused_naming_the_field(client, where, body):
    r = post_text(client, "/jobs", body)
    assert r.status_code == 422, r.text
    assert where in r.json()["detail"] and "finite" in r.json()["detail"]
    assert client.get("/jobs").json() == []


def test_non_finite_sweep_values_and_base_are_refused(client):
    base = f'{{"scene": {SCENE}, "steps": 5}}'
    r = post_text(client, "/experiments", f'{{"base": {base}, "sweep": {{"params.density_threshold": [1e-3, NaN]}}}}')
    assert r.status_code == 422 and "sweep.params.density_threshold.1" in r.json()["detail"], r.text
    r = post_text(client, "/experiments", f'{{"base": {{"scene": {SCENE}, "physics": {{"gravity": [0, NaN, 0]}}}}}}')
    assert r.status_code == 422 and "base.physics.gravity.1" in r.json()["detail"], r.text
    assert client.get("/jobs").json() == []


def test_the_solver_models_refuse_non_finite_numbers_too():
    """The CLI's `--set` goes through JobSpec alone: `Infinity` parses as JSON and must still be refused."""
    for setting, field in (("params.dt=NaN", "params.dt"), ("physics.gravity=[0,-Infinity,0]", "physics.gravity.1"),
                           ("scene.spacing=Infinity", "scene.spacing")):
        with pytest.raises(ConfigError, match=field.replace(".", r"\.") + ".*finite"):
            build_spec("hydrostatic", [setting])


def test_a_live_change_to_infinity_is_refused_and_the_job_stays_readable(tmp_path):
    """It answered 200, and from then on GET /jobs and GET /jobs/{id} answered 500 until the job ended."""
    app = create_app(tmp_path / "data", device="cpu")
    with TestClient(app) as c:
        jid = c.post("/jobs", json=tiny(100_000)).json()["id"]
        wait_for(lambda: c.get(f"/jobs/{jid}").json(), lambda j: j["status"] == "running" and j["step"] >= 2)
        for text, field in (('{"adaptive_speed": Infinity}', "adaptive_speed"), ('{"adaptive_range": [0.1, NaN]}', "adaptive_range.1"),
                            ('{"cfl": -Infinity}', "cfl"), ('{"dt_min": 1e999}', "dt_min")):
            r = post_text(c, f"/jobs/{jid}/params", text, method="patch")
            assert r.status_code == 422 and field in r.json()["detail"], (text, r.text)
        assert c.get("/jobs").status_code == 200 and c.get(f"/jobs/{jid}").status_code == 200
        assert c.get(f"/jobs/{jid}").json()["pending_params"] is None
        c.delete(f"/jobs/{jid}")
        wait_status(c, jid, "cancelled")
    assert not any(r.get("params_changed") for r in app.state.store.series(jid))


