"""Open domains (`open_domain: true`): the container is only the domain's bounds, without walls; fluid that leaves it
is removed and counted, fluid inside it moves as it would in a tank."""

from __future__ import annotations

import numpy as np
import pytest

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
