"""The run loop's host work, made cheaper without changing what it keeps: checkpoint files written on the job's files
thread while the next batch runs (durable before the store names them, in their order), the checkpoint built from a
copy taken at its step, the series rows and the domain mask as before (CPU, tiny scenes)."""

from __future__ import annotations

import math
import threading
import time
from dataclasses import asdict

import numpy as np
import pytest
from test_run_loop import Script, assert_same_series, direct_rows, new_job, run_job

from server import results
from server.store import StorageError, Store
from solver import Simulation
from solver.metrics import PHASES, StepRecord, body_columns
from tests.server_util import TINY


def former_row(rec: StepRecord) -> dict:
    """`StepRecord.to_row` as it was written with `dataclasses.asdict`: the reference the faster one must equal."""
    row = {k: v for k, v in asdict(rec).items() if k not in ("ms_phase", "forces", "torques", "bodies")}
    for k in ("viscosity_iterations", "viscosity_error"):
        if row[k] is None:
            del row[k]
    for k in PHASES:
        row[f"ms_{k}"] = rec.ms_phase.get(k, 0.0)
    for name, f in rec.forces.items():
        for axis, value in zip("xyz", f):
            row[f"force_{name}_{axis}"] = value
    for name, t in rec.torques.items():
        for axis, value in zip("xyz", t):
            row[f"torque_{name}_{axis}"] = value
    for name, b in rec.bodies.items():
        row.update(body_columns(name, b))
    row["settling"] = int(rec.settling)
    if row["front_x"] is None:
        row["front_x"] = math.nan
    return row


def test_a_rows_columns_are_those_of_every_field_in_the_same_order():
    body = {"x": (0.1, 0.2, 0.3), "v": (0.0, -1.0, 0.5), "q": (1.0, 0.0, 0.0, 0.0), "omega": (0.0, 0.1, 0.0)}
    full = StepRecord(step=7, time=0.021, dt=0.003, ms_total=1.5, ms_phase={"density": 0.4, "pressure": 0.2},
                      density_iterations=5, divergence_iterations=2, density_error=1e-4, divergence_error=2e-5, fluid=900,
                      lost=3, max_speed=1.25, front_x=None, forces={"ball": (1.0, -2.0, 3.0)}, torques={"ball": (0.5, 0.0, -0.5)},
                      settling=True, ejected=1, emitted=40, returned=2, past_walls=4, inside_solids=1, penetration=0.002,
                      bodies={"box": body}, viscosity_iterations=9, viscosity_error=3e-4)
    bare = StepRecord(step=8, time=0.024, dt=0.003, ms_total=1.0, ms_phase={}, density_iterations=2, divergence_iterations=1,
                      density_error=0.0, divergence_error=0.0, fluid=900, lost=0, max_speed=0.5, front_x=0.75)
    for rec in (full, bare):
        new, old = rec.to_row(), former_row(rec)
        assert list(new) == list(old)  # the same columns in the same order (series.csv's header is the first row's keys)
        assert all(new[k] == old[k] or (math.isnan(new[k]) and math.isnan(old[k])) for k in old)
        assert all(type(new[k]) is type(old[k]) for k in old)
    assert full.to_row()["settling"] == 1 and "viscosity_error" not in bare.to_row()


def test_the_domain_mask_keeps_what_the_formula_keeps_and_drops_non_finite_positions():
    sim = Simulation(TINY | {"steps": 1}, device="cpu")
    g = sim.model.grid
    rng = np.random.default_rng(3)
    lo, hi = np.asarray(g.origin), np.asarray(g.origin) + g.cell * np.asarray(g.dims)
    x = rng.uniform(lo - 0.2, hi + 0.2, size=(4000, 3)).astype(np.float32)
    x[:6] = [[np.nan, 0, 0], [np.inf, 0, 0], [0, -np.inf, 0], [0, 0, 1e30], lo, hi]  # x[4]: on the origin; x[5]: past the last cell
    q = np.floor((x - lo.astype(np.float32)) * np.float32(1.0 / g.cell))
    expected = np.all((q >= 0) & (q < np.asarray(g.dims)), axis=1) & np.all(np.isfinite(x), axis=1)
    got = sim.model.inside(x)
    assert np.array_equal(got, expected) and 0 < got.sum() < len(x)
    assert not got[:4].any() and got[4] and not got[5]


def test_a_checkpoint_built_after_more_steps_is_the_one_of_the_step_it_was_copied_at():
    sim = Simulation(TINY | {"steps": 20}, device="cpu")
    sim.advance(5)
    build = sim.checkpoint_copy()
    now = sim.checkpoint()
    sim.advance(4)  # the state moves on: on the CPU the arrays are the state's own, so the copy must not
    later = build()
    assert list(later) == list(now) and later["step"] == 5 == now["step"]
    for k, v in now.items():
        assert np.array_equal(later[k], v) if isinstance(v, np.ndarray) else later[k] == v, k
    assert not np.array_equal(sim.checkpoint()["x"], later["x"])  # it did move


class Recording(Store):
    """A store that logs its checkpoint writes, commits and prunes, checking at each commit of a checkpoint that its
    file is durable and loadable; the first write waits until the loop has run past its step (`overlap`)."""

    def __init__(self, path):
        super().__init__(path)
        self.events: list[tuple] = []
        self.past: dict[int, threading.Event] = {}
        self.fail_at: int | None = None
        self.slow = 0.0

    def save_checkpoint(self, job_id, ckpt):
        step = int(ckpt["step"])
        if step == self.fail_at:
            raise StorageError("no space left on device (test)")
        if not self.events:  # the loop must go on stepping while this file is written
            assert self.past.setdefault(step, threading.Event()).wait(30), "the loop waited for the checkpoint file"
            time.sleep(self.slow)  # still being written when the loop reaches the next checkpoint's step
        out = super().save_checkpoint(job_id, ckpt)
        self.events.append(("file", step, threading.current_thread().name))
        return out

    def add_series(self, job_id, rows, **fields):
        if "checkpoint_step" in fields:
            s = fields["checkpoint_step"]
            ckpt = self.load_checkpoint(job_id, s)
            assert ckpt is not None and int(ckpt["step"]) == s and len(ckpt["x"]) > 0
            # its rows reach its step: in this transaction, or committed before (the flush that waited for the one before)
            assert max([r["step"] for r in rows], default=self.last_series_step(job_id)) >= s
            self.events.append(("commit", s))
        super().add_series(job_id, rows, **fields)

    def prune_checkpoints(self, job_id, keep):
        self.events.append(("prune", tuple(sorted(keep))))
        super().prune_checkpoints(job_id, keep)


def recording(tmp_path, spec) -> Recording:
    new_job(tmp_path, spec, checkpoint_interval=20).close()
    return Recording(tmp_path / "data")


class Watch(Script):
    def step_done(self, sim, record):
        super().step_done(sim, record)
        for s, ev in list(self.sink.past.items()):
            if record.step > s:
                ev.set()


@pytest.mark.parametrize("slow", [0.0, 1.0])
def test_checkpoint_files_are_written_beside_the_next_batch_and_committed_once_durable_in_order(tmp_path, slow):
    spec = TINY | {"steps": 60}
    store = recording(tmp_path, spec)
    store.slow = slow  # 1 s: the first file is not durable yet when the loop reaches the second's step, which waits for it
    out = run_job(store, Watch())
    assert out["status"] == "done"
    ev = store.events
    files = [e for e in ev if e[0] == "file"]
    assert [e[1] for e in files] == [20, 40, 60] and all(e[2] != threading.current_thread().name for e in files)
    # each commit after its file, and the older files pruned only after the commit that replaces them
    assert [e for e in ev if e[0] != "file"] == [("commit", 20), ("prune", (0, 20)), ("commit", 40), ("prune", (20, 40)),
                                                ("commit", 60), ("prune", (40, 60))]
    assert all(ev.index(("file", s, files[0][2])) < ev.index(("commit", s)) for s in (20, 40, 60))
    job = store.get_job(1)
    assert job["checkpoint_step"] == 60 and results.checkpoint_steps(store.job_dir(1)) == [40, 60]
    assert_same_series(store.series(1), direct_rows(spec)[0])  # the rows are a step-at-a-time run's


def test_a_checkpoint_file_that_cannot_be_written_leaves_the_job_interrupted_at_the_one_before(tmp_path):
    store = recording(tmp_path, TINY | {"steps": 60})
    store.events, store.fail_at = [("no wait",)], 40
    out = run_job(store, Script())
    assert out["status"] == "interrupted" and "could not write" in out["failure_reason"]
    job = store.get_job(1)
    assert job["checkpoint_step"] == 20 and results.checkpoint_steps(store.job_dir(1)) == [20]
    assert store.last_series_step(1) >= 20
    assert ("commit", 40) not in store.events


def test_a_jobs_poll_is_answered_on_the_event_loop_and_one_with_an_inline_mesh_off_it(tmp_path, monkeypatch):
    # a poll of a running job costs the job's thread less there: no hand-off to a worker thread, no second encoding
    from fastapi.testclient import TestClient

    import server.app as app_module
    from tests import mesh_files

    threads, view = [], app_module._job_view
    monkeypatch.setattr(app_module, "_job_view", lambda m, job: threads.append(threading.current_thread()) or view(m, job))
    ball = mesh_files.icosphere(0.2, center=(0.5, 0.45, 0.5), subdivisions=1)
    mesh = {"type": "mesh", "vertices": ball.vertices.tolist(), "faces": ball.faces.tolist()}
    meshed = {"scene": {"kind": "custom", "spacing": 0.1, "container": {"type": "box", "lo": [0, 0, 0], "hi": [1, 1, 1]},
                        "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [1, 0.8, 1]}}],
                        "solids": [{"name": "ball", "shape": mesh}]}, "steps": 5}
    with TestClient(app_module.create_app(tmp_path / "data", device="cpu", start_worker=False)) as c:
        plain_id = c.post("/jobs", json=TINY | {"steps": 5}).json()["id"]
        mesh_id = c.post("/jobs", json=meshed).json()["id"]
        plain, with_mesh = c.get(f"/jobs/{plain_id}").json(), c.get(f"/jobs/{mesh_id}").json()
        loop_thread = c.portal.call(threading.current_thread)  # the thread the app's event loop runs on
        assert c.get("/jobs/999").status_code == 404
    assert threads[0] is loop_thread and threads[1] is not loop_thread
    assert plain["status"] == "queued" and plain["spec"]["steps"] == 5 and plain["progress"] == 0
    assert with_mesh["spec"]["scene"]["solids"][0]["shape"]["vertices"] == mesh["vertices"]


def test_a_snapshot_is_the_particles_inside_the_domain_in_id_order_each_gathered_once():
    from test_open_domain import falling_blob

    sim = Simulation(falling_blob(60), device="cpu")
    while sim.ended is None and sim.step_index < 60:
        sim.advance(1)
        x, v, n = sim.state.slots()
        keep = sim.model.inside(x)
        if 0 < keep.sum() < n:  # some of the blob has left the domain, some has not
            break
    assert 0 < keep.sum() < n
    snap = sim.snapshot()
    pid = sim.state.pid.numpy()[:n][keep]
    order = np.argsort(pid)
    assert np.array_equal(snap["id"], pid[order]) and np.all(np.diff(snap["id"]) > 0)
    assert np.array_equal(snap["x"], x[keep][order].astype(np.float32)) and snap["x"].dtype == np.float32
    assert np.array_equal(snap["v"], v[keep][order].astype(np.float32))
    assert np.array_equal(snap["rho"], sim.data.rho.numpy()[:n][keep][order].astype(np.float32))
    assert np.array_equal(snap["p"], sim.pressure_field().numpy()[:n][keep][order].astype(np.float32))
