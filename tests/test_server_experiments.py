"""An experiment: a 2 × 2 sweep expands into 4 queued jobs and gives a table with a row per configuration."""

from __future__ import annotations

import csv
import io

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from tests.server_util import SPHERE, wait_for


def test_sweep_of_four_configurations_gives_its_table(tmp_path):
    app = create_app(tmp_path / "data", device="cpu", max_sweep_jobs=8)
    with TestClient(app) as c:
        body = {"base": SPHERE | {"steps": 8},
                "sweep": {"params.density_threshold": [1e-3, 1e-5], "params.warm_start": ["off", "splishsplash"]},
                "repeats": 1}
        r = c.post("/experiments", json=body)
        assert r.status_code == 201, r.text
        exp = r.json()
        assert exp["configurations"] == 4 and len(exp["jobs"]) == 4
        specs = [c.get(f"/jobs/{j}").json()["spec"]["params"] for j in exp["jobs"]]
        assert {(p["density_threshold"], p["warm_start"]) for p in specs} == {
            (1e-3, "off"), (1e-3, "splishsplash"), (1e-5, "off"), (1e-5, "splishsplash")}
        doc = wait_for(lambda: c.get(f"/experiments/{exp['id']}").json(), lambda d: d["done"], timeout=120)
        rows = doc["rows"]
        assert len(rows) == 4
        for row in rows:
            assert row["done"] == 1 and row["ms_per_step"] > 0 and row["density_iterations"] >= 2
            assert row["density_error"] is not None and "force_sphere_y_mean" in row and row["force_sphere_y_std"] >= 0
        # a tighter threshold takes at least as many density iterations
        by = {(r["params.density_threshold"], r["params.warm_start"]): r for r in rows}
        assert by[(1e-5, "off")]["density_iterations"] >= by[(1e-3, "off")]["density_iterations"]
        table = list(csv.DictReader(io.StringIO(c.get(f"/experiments/{exp['id']}", params={"format": "csv"}).text)))
        assert len(table) == 4 and float(table[0]["ms_per_step"]) == pytest.approx(rows[0]["ms_per_step"])
        md = c.get(f"/experiments/{exp['id']}", params={"format": "md"}).text.splitlines()
        assert md[0].startswith("| params.density_threshold | params.warm_start |") and len(md) == 2 + 4


def test_sweep_bounds_and_validation(tmp_path):
    app = create_app(tmp_path / "data", device="cpu", max_sweep_jobs=8, start_worker=False)
    with TestClient(app) as c:
        base = SPHERE | {"steps": 8}
        r = c.post("/experiments", json={"base": base, "sweep": {"params.dt": [0.001, 0.002, 0.003]}, "repeats": 3})
        assert r.status_code == 413 and "9 jobs" in r.json()["detail"]
        r = c.post("/experiments", json={"base": base, "sweep": {"params.dt": [0.001, -1.0]}})
        assert r.status_code == 422 and "params.dt" in r.json()["detail"]
        r = c.post("/experiments", json={"base": base, "sweep": {"params.colour": [1]}})
        assert r.status_code == 422
        r = c.post("/experiments", json={"base": base, "sweep": {"scene.spacing": [0.05, 1e-5]}})
        assert r.status_code == 413  # the second configuration is too large: nothing is queued
        assert c.get("/jobs").json() == []
