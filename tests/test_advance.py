"""`Simulation.advance(n)` is `n` steps: same records, same state (on the CPU it is the fallback path)."""

import numpy as np
import pytest
from small_scenes import tiny_hydrostatic

from solver import JobSpec, Simulation, SimulationFailed


def test_advance_gives_the_records_and_state_of_step():
    spec = JobSpec(scene=tiny_hydrostatic(settle_time=0.009))  # the settling phase ends inside the batch
    a, b = Simulation(spec, device="cpu"), Simulation(spec, device="cpu")
    ra = [a.step() for _ in range(6)]
    rb = b.advance(6)
    assert [r.step for r in rb] == [1, 2, 3, 4, 5, 6] and b.step_index == a.step_index == 6
    assert [r.settling for r in rb] == [r.settling for r in ra] == [True] * 3 + [False] * 3
    assert [r.density_iterations for r in rb] == [r.density_iterations for r in ra]
    assert np.array_equal(a.snapshot()["x"], b.snapshot()["x"])


def _falling(max_speed: float) -> JobSpec:
    # a dam break whose fluid falls faster than `max_speed` within a few steps: the run fails there
    return JobSpec(scene={"kind": "dam_break", "box": [0.6, 0.6, 0.3], "fluid": [0.3, 0.3, 0.3], "spacing": 0.05},
                   failure={"max_speed": max_speed, "max_ejected": 0}, steps=40)


def test_a_failure_inside_a_batch_carries_the_records_before_it():
    step_by_step = Simulation(_falling(0.1), device="cpu")
    ran = []
    with pytest.raises(SimulationFailed) as one:
        while True:
            ran.append(step_by_step.step())
    with pytest.raises(SimulationFailed) as batch:
        Simulation(_falling(0.1), device="cpu").advance(40)
    assert batch.value.step == one.value.step > 1
    assert [r.step for r in batch.value.records] == [r.step for r in ran] == list(range(1, one.value.step))


def test_dfsph_runs_batches_keep_every_record_of_a_run_that_fails(tmp_path):
    from server.runner import BATCH, run_job

    summary = run_job(_falling(0.1), "cpu", tmp_path / "run", progress=False)
    failed_at = summary["failure"]["step"]
    rows = (tmp_path / "run" / "series.csv").read_text().splitlines()[1:]
    assert summary["status"] == "failed" and 1 < failed_at < BATCH
    assert [int(r.split(",", 1)[0]) for r in rows] == list(range(1, failed_at))  # every step before it, none after
    assert set(summary["wall_s"]) >= {"setup", "first_step", "steps", "write"}


def test_the_summary_states_the_device_memory_its_arrays_take():
    from solver.simulation import bytes_per_particle

    spec = JobSpec(scene=tiny_hydrostatic())
    sim = Simulation(spec, device="cpu")
    memory = sim.summary([sim.step()])["memory"]
    assert memory["device_bytes"] == sim.device_bytes()
    # every fluid slot's own arrays, plus the boundary's and the grid's shared among them
    assert memory["bytes_per_fluid_slot"] > bytes_per_particle(spec)[0]
    assert memory["bytes_per_fluid_slot"] * sim.capacity == pytest.approx(memory["device_bytes"])


def test_steps_read_their_stats_without_parsing_python(monkeypatch):
    # CPython 3.11's ast is not thread-safe (gh-106905): the server's stepping thread must not build numpy
    # dtypes from strings while its request threads parse .npy headers, or a job fails with a SystemError
    import ast

    sim = Simulation(JobSpec(scene=tiny_hydrostatic()), device="cpu")
    sim.step()
    calls = []
    real = ast.literal_eval
    monkeypatch.setattr(ast, "literal_eval", lambda text: calls.append(text) or real(text))
    sim.step()
    sim.advance(3)
    assert sim.step_index == 5 and calls == []
