"""Every export format of a finished job reads back with the library that reads it (meshio for VTK/PLY)."""

from __future__ import annotations

import csv
import io
import json
import zipfile

import meshio
import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from tests.server_util import tiny, wait_status


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    app = create_app(tmp_path_factory.mktemp("exports") / "data", device="cpu")
    with TestClient(app) as c:
        jid = c.post("/jobs", json=tiny(25, snapshot_interval=10)).json()["id"]
        wait_status(c, jid, "done")
        yield c, jid


def test_json_and_csv(finished):
    c, jid = finished
    doc = json.loads(c.get(f"/jobs/{jid}/export", params={"format": "json"}).content)
    assert doc["job"]["status"] == "done" and doc["job"]["summary"]["steps"] == 25
    assert [r["step"] for r in doc["series"]] == list(range(1, 26))
    rows = list(csv.DictReader(io.StringIO(c.get(f"/jobs/{jid}/export", params={"format": "csv"}).text)))
    assert len(rows) == 25 and float(rows[-1]["time"]) == pytest.approx(25 * 0.003)


def test_npz_snapshots(finished, tmp_path):
    c, jid = finished
    last = np.load(io.BytesIO(c.get(f"/jobs/{jid}/export", params={"format": "npz"}).content), allow_pickle=False)
    assert json.loads(str(last["meta"]))["step"] == 25  # the final state is always kept
    assert last["x"].shape == (125, 3) and last["v"].shape == (125, 3) and np.all(np.isfinite(last["x"]))
    assert np.array_equal(last["id"], np.arange(125))
    at10 = np.load(io.BytesIO(c.get(f"/jobs/{jid}/export", params={"format": "npz", "step": 10}).content))
    assert json.loads(str(at10["meta"]))["step"] == 10
    assert not np.array_equal(at10["x"], last["x"])
    r = c.get(f"/jobs/{jid}/export", params={"format": "npz", "step": 11})
    assert r.status_code == 404 and "step 11" in r.json()["detail"]


@pytest.mark.parametrize("fmt", ["vtk", "ply"])
def test_vtk_and_ply_read_back_with_meshio(finished, tmp_path, fmt):
    c, jid = finished
    r = c.get(f"/jobs/{jid}/export", params={"format": fmt, "step": 20})
    assert r.status_code == 200, r.text
    path = tmp_path / f"p.{fmt}"
    path.write_bytes(r.content)
    mesh = meshio.read(path)
    snap = np.load(io.BytesIO(c.get(f"/jobs/{jid}/export", params={"format": "npz", "step": 20}).content))
    np.testing.assert_allclose(mesh.points, snap["x"], rtol=1e-6)
    np.testing.assert_allclose(np.ravel(mesh.point_data["rho"]), snap["rho"], rtol=1e-6)
    np.testing.assert_allclose(np.ravel(mesh.point_data["pressure"]), snap["p"], rtol=1e-6)  # [Pa], Simulation.pressure
    assert snap["p"].max() > 0
    if fmt == "vtk":
        np.testing.assert_allclose(mesh.point_data["velocity"], snap["v"], rtol=1e-6)
    else:
        np.testing.assert_allclose(np.ravel(mesh.point_data["vy"]), snap["v"][:, 1], rtol=1e-6)


def test_zip_holds_everything(finished, tmp_path):
    c, jid = finished
    z = zipfile.ZipFile(io.BytesIO(c.get(f"/jobs/{jid}/export", params={"format": "zip"}).content))
    names = set(z.namelist())
    assert {"series.csv", "job.json", "snapshots/step_000000010.npz", "snapshots/step_000000025.vtk"} <= names
    z.extract("snapshots/step_000000020.vtk", tmp_path)
    assert len(meshio.read(tmp_path / "snapshots/step_000000020.vtk").points) == 125
    assert json.loads(z.read("job.json"))["job"]["id"] == jid


def test_export_errors_are_4xx(finished):
    c, jid = finished
    assert c.get(f"/jobs/{jid}/export", params={"format": "exe"}).status_code == 422
    assert c.get("/jobs/999/export").status_code == 404
    assert c.get("/jobs/..%2F..%2Fetc/export").status_code in (404, 422)



def test_a_job_without_snapshot_has_no_particle_export(tmp_path):
    with TestClient(create_app(tmp_path / "d", device="cpu", start_worker=False)) as c:
        queued = c.post("/jobs", json=tiny(5)).json()["id"]
        for fmt in ("npz", "vtk", "ply"):
            r = c.get(f"/jobs/{queued}/export", params={"format": fmt})
            assert r.status_code == 404 and "snapshot" in r.json()["detail"]
        assert c.get(f"/jobs/{queued}/export", params={"format": "zip"}).status_code == 200


def test_concurrent_zip_exports_of_a_running_job_all_answer_200(tmp_path, monkeypatch):
    """Issue 33, finding 7: one in twelve answered 500 ("SystemError: AST constructor recursion depth mismatch": numpy
    parses each array's header with ast.literal_eval, not thread-safe on CPython 3.11). That bug shows only now and
    then, so the test also watches the parse itself: one reader path, never two header parses at once."""
    import threading
    import time
    from concurrent.futures import ThreadPoolExecutor

    from numpy.lib import _format_impl

    from server import export as export_module
    from tests.server_util import job, wait_for

    real, inside, overlapped, lock = _format_impl._read_array_header, [0], [], threading.Lock()

    def watched(*a, **k):
        with lock:
            inside[0] += 1
            overlapped.append(inside[0] > 1)
        try:
            time.sleep(0.002)  # a parse slow enough that another thread would get in, were the reads not one path
            return real(*a, **k)
        finally:
            with lock:
                inside[0] -= 1

    monkeypatch.setattr(_format_impl, "_read_array_header", watched)
    with TestClient(create_app(tmp_path / "data", device="cpu")) as c:
        # a snapshot every 100 steps (a few a second): each export reads a handful, while more are written
        jid = c.post("/jobs", json=tiny(100_000, snapshot_interval=100, checkpoint_interval=0)).json()["id"]
        wait_for(lambda: job(c, jid), lambda j: j["step"] >= 200)

        store = c.app.state.store

        def export(_):  # the route's own reader, from many threads at once (the test client serves one request at a time)
            try:
                names = zipfile.ZipFile(io.BytesIO(export_module.job_zip(store, store.get_job(jid)))).namelist()
                return 200, len(names)
            except Exception as e:  # what the route would have answered 500 with
                return 500, f"{type(e).__name__}: {e}"

        with ThreadPoolExecutor(12) as pool:
            answers = list(pool.map(export, range(48)))
        assert c.get(f"/jobs/{jid}/export", params={"format": "zip"}).status_code == 200
        assert job(c, jid)["status"] == "running"  # the job kept writing snapshots throughout
        c.delete(f"/jobs/{jid}")
        wait_status(c, jid, "cancelled")
    assert [a for a in answers if a[0] != 200] == []
    assert len(overlapped) > 48 * 2 * 4 and not any(overlapped), f"{sum(overlapped)} of {len(overlapped)} header parses overlapped"


@pytest.mark.parametrize("fmt", ["vtk", "zip"])
def test_a_full_disk_answers_503_for_exports_that_write(finished, monkeypatch, fmt):
    """Issue 33, finding 8: the VTK conversion's temporary file on a full disk answered 500 "OSError"."""
    import errno

    from server import export

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(export, "write_mesh", full)
    c, jid = finished
    r = c.get(f"/jobs/{jid}/export", params={"format": fmt})
    assert r.status_code == 503 and "No space left on device" in r.json()["detail"], r.text


def test_a_job_without_its_final_snapshot_keeps_series_and_summary_but_no_particles(tmp_path):
    # a huge job's last particles may be more than the store should hold: final_snapshot off writes none of them
    with TestClient(create_app(tmp_path / "d", device="cpu")) as c:
        kept = c.post("/jobs", json=tiny(12, snapshot_interval=5)).json()["id"]
        skipped = c.post("/jobs", json=tiny(12, snapshot_interval=5, final_snapshot=False)).json()["id"]
        done = {jid: wait_status(c, jid, "done") for jid in (kept, skipped)}
        steps = {jid: sorted(p.name for p in (tmp_path / "d" / "jobs" / str(jid) / "snapshots").iterdir()) for jid in (kept, skipped)}
        assert steps[kept] == ["step_000000005.npz", "step_000000010.npz", "step_000000012.npz"]
        assert steps[skipped] == ["step_000000005.npz", "step_000000010.npz"]
        assert done[skipped]["final_snapshot"] is False and done[kept]["final_snapshot"] is True
        assert done[skipped]["summary"]["steps"] == done[kept]["summary"]["steps"] == 12
        assert len(c.get(f"/jobs/{skipped}/series", params={"format": "json"}).json()) == 12
        r = c.get(f"/jobs/{skipped}/export", params={"format": "npz", "step": 12})
        assert r.status_code == 404 and "steps 5…10" in r.json()["detail"]
