"""Inline meshes stored once (issue 33, finding 5): a sweep of 64 jobs over one inline mesh grew the store by 89 MB
and `GET /jobs?limit=1000` returned the mesh in every job's spec (43.8 MB)."""

from __future__ import annotations

import json
import os

from fastapi.testclient import TestClient

from server.app import create_app
from tests import mesh_files


def _store_bytes(data) -> int:
    return sum(os.path.getsize(p) for p in data.glob("lab.sqlite3*"))


def test_a_sweep_over_an_inline_mesh_stores_it_once_and_lists_it_by_reference(tmp_path):
    ball = mesh_files.icosphere(0.25, center=(0.5, 0.45, 0.5), subdivisions=3)
    mesh = {"type": "mesh", "vertices": ball.vertices.tolist(), "faces": ball.faces.tolist()}
    base = {"scene": {"kind": "custom", "spacing": 0.1, "container": {"type": "box", "lo": [0, 0, 0], "hi": [1, 1, 1]},
                      "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [1, 0.8, 1]}}],
                      "solids": [{"name": "ball", "shape": mesh}]}, "steps": 5}
    body = {"base": base, "sweep": {"params.dt": [1e-3 + 1e-5 * k for k in range(64)]}}
    mesh_bytes = len(json.dumps(mesh))
    data = tmp_path / "data"
    with TestClient(create_app(data, device="cpu", start_worker=False)) as c:
        before = _store_bytes(data)
        r = c.post("/experiments", json=body)
        assert r.status_code == 201, r.text
        grown = _store_bytes(data) - before
        # the mesh once (the WAL may hold a page image of it as well) and a few kB of spec per job, not 64 meshes
        assert grown < 2 * mesh_bytes + 64 * 4096, f"the store grew {grown:,} B for a {mesh_bytes:,} B mesh"
        listing = c.get("/jobs", params={"limit": 1000})
        assert listing.status_code == 200 and len(listing.json()) == 64
        assert len(listing.content) < 64 * 4096 < 64 * mesh_bytes, f"{len(listing.content):,} B listed"
        shape = listing.json()[0]["spec"]["scene"]["solids"][0]["shape"]
        assert "vertices" not in shape and len(shape["inline_mesh"]) == 64
        # asked for, the meshes are there; one job's spec is whole, and it still validates as the job it was
        full = c.get("/jobs", params={"limit": 2, "inline_meshes": True}).json()
        assert full[0]["spec"]["scene"]["solids"][0]["shape"]["vertices"] == mesh["vertices"]
        job = c.get(f"/jobs/{r.json()['jobs'][0]}").json()
        assert job["spec"]["scene"]["solids"][0]["shape"]["faces"] == mesh["faces"]
        assert c.post("/jobs/estimate", json={"scene": job["spec"]["scene"], "steps": 5}).status_code == 200
