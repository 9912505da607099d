"""Open domains (`open_domain: true`): the container is only the domain's bounds, without walls; fluid that leaves it
is removed and counted, fluid inside it moves as it would in a tank."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from solver.config import JobSpec
from solver.simulation import Simulation

FLOOR = {"name": "floor", "shape": {"type": "box", "lo": [-0.3, -0.2, -0.3], "hi": [0.3, 0.0, 0.3]}}


def job(open_domain: bool, steps: int) -> JobSpec:
    # a 0.4 m cube of water dropped from 0.3 m onto a 0.6 m floor, in a 2 m domain reaching 0.5 m below the floor
    return JobSpec.model_validate({
        "scene": {"kind": "custom", "spacing": 0.1, "open_domain": open_domain,
                  "container": {"type": "box", "lo": [-1.0, -0.7, -1.0], "hi": [1.0, 1.3, 1.0]},
                  "fluids": [{"shape": {"type": "box", "lo": [-0.2, 0.3, -0.2], "hi": [0.2, 0.7, 0.2]}}],
                  "solids": [FLOOR]},
        "params": {"dt": 0.005}, "steps": steps})


def test_fluid_spilling_off_a_floor_leaves_an_open_domain_and_is_counted():
    sim = Simulation(job(True, 200), device="cpu")
    assert sim.model.n_boundary == len(sim.setup.solids[1].points)  # the domain itself has no particle
    records = [sim.step() for _ in range(200)]
    last = records[-1]
    assert last.lost > 0 and last.fluid + last.lost == 64
    assert last.past_walls == 0 and all(r.past_walls == 0 for r in records)  # nothing is put back at the domain's bounds
    x = sim.snapshot()["x"]
    assert len(x) == last.fluid
    assert np.all(x[:, 1] > -0.7 - 2 * 0.2)  # what remains is within the domain and its grid's margin
    lost = [r.lost for r in records]
    assert lost == sorted(lost)  # removed for good


def test_the_same_scene_in_a_closed_tank_keeps_every_particle():
    sim = Simulation(job(False, 200), device="cpu")
    records = [sim.step() for _ in range(200)]
    assert records[-1].lost == 0 and records[-1].fluid == 64
    assert sim.model.n_boundary > len(sim.setup.solids[1].points)  # the tank's walls


def test_an_open_domain_is_a_box():
    with pytest.raises(ValueError, match="open_domain: the domain of an open scene is a box"):
        JobSpec.model_validate({"scene": {"kind": "custom", "open_domain": True, "container": {
            "type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "faces": [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]},
            "fluids": [{"shape": {"type": "box", "lo": [0.1, 0.1, 0.1], "hi": [0.2, 0.2, 0.2]}}]}})


def test_blocks_start_with_their_own_velocity():
    # two blocks thrown at each other in a closed tank without gravity: each keeps its velocity until they meet
    spec = JobSpec.model_validate({
        "scene": {"kind": "custom", "spacing": 0.1, "container": {"type": "box", "lo": [0, 0, 0], "hi": [3, 1, 1]},
                  "fluids": [{"name": "left", "velocity": [1.5, 0, 0], "shape": {"type": "box", "lo": [0.2, 0.2, 0.2], "hi": [0.6, 0.6, 0.6]}},
                             {"name": "right", "velocity": [-1.0, 0, 0], "shape": {"type": "box", "lo": [2.2, 0.2, 0.2], "hi": [2.6, 0.6, 0.6]}}]},
        "physics": {"gravity": [0, 0, 0], "viscosity": 0.0}, "params": {"dt": 0.002}, "steps": 5})
    sim = Simulation(spec, device="cpu")
    for _ in range(5):
        sim.step()
    s = sim.snapshot()
    left = s["x"][:, 0] < 1.5
    assert left.sum() == 64 and (~left).sum() == 64
    assert s["v"][left, 0].mean() == pytest.approx(1.5, rel=0.02)
    assert s["v"][~left, 0].mean() == pytest.approx(-1.0, rel=0.02)
    # moved 5 steps × 2 ms at that speed
    assert s["x"][left, 0].mean() == pytest.approx(0.4 + 1.5 * 0.01, abs=2e-3)


def test_id_order_sorts_distinct_ids_with_gaps_like_argsort():
    from solver.simulation import id_order

    rng = np.random.default_rng(7)
    for n, top in ((0, 1), (1, 1), (500, 500), (500, 5000)):  # a permutation, and ids left after removals
        pid = rng.permutation(top)[:n].astype(np.int32)
        np.testing.assert_array_equal(id_order(pid), np.argsort(pid))


def falling_blob(steps: int, when_empty: str | None = None) -> dict:
    # a 0.3 × 0.2 × 0.3 m blob (144 particles) low in a 1 m open domain without a floor: it falls out within ~0.3 s
    spec = {"scene": {"kind": "custom", "spacing": 0.05, "open_domain": True,
                      "container": {"type": "box", "lo": [-0.5, -0.5, -0.5], "hi": [0.5, 0.5, 0.5]},
                      "fluids": [{"shape": {"type": "box", "lo": [-0.15, -0.45, -0.15], "hi": [0.15, -0.25, 0.15]}}]},
            "params": {"dt": 0.005}, "steps": steps}
    if when_empty is not None:
        spec["failure"] = {"when_empty": when_empty}
    return spec


def test_a_run_whose_fluid_has_all_left_an_open_domain_ends_there_by_default():
    from solver.simulation import EMPTIED

    sim = Simulation(falling_blob(200), device="cpu")
    records = []
    while sim.ended is None and len(records) < 200:
        records.extend(sim.advance(20))
    last = records[-1]
    assert last.fluid == 0 and last.lost == sim.initial_fluid == 144
    assert all(r.fluid > 0 for r in records[:-1])  # the batch stops at the step that emptied the domain
    assert sim.ended == {"reason": EMPTIED, "step": last.step, "time": pytest.approx(last.time)}
    assert 0.2 < last.time < 0.5 and len(records) < 200  # the fall past the grid's margin, not the 200 steps' 1 s
    assert sim.summary(records)["ended_early"] == sim.ended
    sim.step()  # a caller that steps on steps nothing: the end stays where it was
    assert sim.ended["step"] == last.step and len(sim.snapshot()["x"]) == 0


def test_a_run_that_fails_when_empty_fails_at_the_step_its_fluid_has_all_left():
    from solver.errors import SimulationFailed
    from solver.simulation import EMPTIED

    sim = Simulation(falling_blob(200, "fail"), device="cpu")
    with pytest.raises(SimulationFailed) as e:
        sim.advance(200)
    assert e.value.reason == EMPTIED and 40 < e.value.step < 100 and sim.ended is None
    assert all(r.fluid > 0 for r in e.value.records) and len(e.value.records) == e.value.step - 1


@pytest.mark.parametrize("when_empty", [None, "fail"])
def test_dfsph_runs_job_runner_honours_when_empty(tmp_path, when_empty):
    import csv
    import json

    from server.runner import run_job

    summary = run_job(JobSpec.model_validate(falling_blob(200, when_empty)), "cpu", tmp_path / "run", progress=False)
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["status"] == summary["status"]
    rows = list(csv.DictReader(open(tmp_path / "run" / "series.csv")))
    if when_empty is None:
        assert summary["status"] == "done" and summary["failure"]["when_empty"] == "end"  # the policy, no failure
        end = summary["ended_early"]
        assert end["step"] == summary["steps"] == len(rows) < 200 and int(rows[-1]["fluid"]) == 0
        assert end["time"] == pytest.approx(float(rows[-1]["time"]))
        assert summary["snapshots"]["steps"] == [end["step"]]  # the last state: an empty domain
    else:
        assert summary["status"] == "failed" and "ended_early" not in summary
        assert summary["failure"]["reason"] == "every fluid particle left the domain"
        assert len(rows) == summary["failure"]["step"] - 1  # the failing step leaves no row


@pytest.mark.parametrize("when_empty", [None, "fail"])
def test_a_server_job_honours_when_empty(tmp_path, when_empty):
    import io
    import zipfile

    from fastapi.testclient import TestClient

    from server.app import create_app
    from tests.server_util import wait_status

    with TestClient(create_app(tmp_path / "data", device="cpu", max_particles=20_000)) as c:
        jid = c.post("/jobs", json=falling_blob(200, when_empty)).json()["id"]
        j = wait_status(c, jid, ("done", "failed"))
        rows = c.get(f"/jobs/{jid}/series").json()
        if when_empty is None:
            assert j["status"] == "done" and j["summary"]["status"] == "done"
            end = j["summary"]["ended_early"]
            assert end["step"] == j["step"] == rows[-1]["step"] < 200 and rows[-1]["fluid"] == 0
            assert end["time"] == pytest.approx(rows[-1]["time"])
            z = zipfile.ZipFile(io.BytesIO(c.get(f"/jobs/{jid}/export", params={"format": "zip"}).content))
            assert f"snapshots/step_{end['step']:09d}.vtk" in z.namelist()  # the last state, an empty domain
        else:
            assert j["status"] == "failed" and "ended_early" not in j["summary"]
            assert "every fluid particle left the domain" in j["failure"]["reason"]
            assert rows[-1]["step"] == j["failure"]["step"] - 1 and rows[-1]["fluid"] > 0


@pytest.mark.gpu
@pytest.mark.skipif(wp.get_cuda_device_count() == 0, reason="needs a CUDA device")
def test_a_batch_on_the_cuda_graph_stops_at_the_step_that_emptied_the_domain():
    # the pipelined path of `advance` (each step's stats read behind the next): the same end as step by step
    one, batched = Simulation(falling_blob(200), device="cuda:0"), Simulation(falling_blob(200), device="cuda:0")
    ran = []
    while one.ended is None:
        ran.append(one.step())
    records = []
    while batched.ended is None and len(records) < 200:
        records.extend(batched.advance(25))
    assert [r.step for r in records] == [r.step for r in ran] == list(range(1, one.ended["step"] + 1))
    assert batched.ended == one.ended and records[-1].fluid == 0
    assert batched.summary(records)["ended_early"]["step"] == len(records) < 200
