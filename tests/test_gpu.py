"""What only a CUDA device runs: the step as one captured graph with conditional nodes, `advance()`'s pipelined stats,
the constant-memory kernel table, the padded vec4 loads, fp64 on the GPU against the CPU, the viewer's float16 frames.

    pytest -m gpu        (skipped where no CUDA device is present)

Each compares the CUDA path with a reference on the same scene: the CPU run, or the launch-by-launch step. Warp's
neighbour search counts particles per cell with atomics, so two runs need not sum in the same order, and the order's
rounding grows with the steps (docs/findings.md, "Reproducibility"): a step or two are compared to rounding, longer
runs by bounds a fraction of a spacing wide and by what the flow as a whole does.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import warp as wp

from server.viewer_frames import FrameGatherer, choose_ids
from solver import JobSpec, Simulation

pytestmark = [pytest.mark.gpu, pytest.mark.skipif(wp.get_cuda_device_count() == 0, reason="needs a CUDA device")]

DAM = {"kind": "dam_break", "box": [1.6, 0.8, 0.4], "fluid": [0.6, 0.6, 0.4], "spacing": 0.04}  # 2 250 fluid particles
TANK = {"kind": "hydrostatic", "box": [0.5, 1.0, 0.5], "fluid_height": 0.5, "spacing": 0.025, "settle_time": 0.0}  # 8 000
PINNED = {"min_density_iterations": 12, "max_density_iterations": 12, "min_divergence_iterations": 2, "max_divergence_iterations": 2}


def _spec(scene, numerics=None, params=None, steps=40):
    return JobSpec.model_validate({"scene": scene, "numerics": numerics or {}, "params": params or {}, "steps": steps})


def _run(spec, device, n, batch=False):
    sim = Simulation(spec, device=device)
    recs = sim.advance(n) if batch else [sim.step() for _ in range(n)]
    return sim, recs


def _max_dx(a, b) -> float:
    sa, sb = a.snapshot(), b.snapshot()
    assert np.array_equal(sa["id"], sb["id"])  # the same particles survive in both
    return float(np.abs(sa["x"] - sb["x"]).max())


def test_captured_graph_with_conditional_nodes_steps_like_launch_by_launch():
    n = 30
    g, rg = _run(_spec(DAM, {"cuda_graph": True}), "cuda:0", n)
    f, rf = _run(_spec(DAM, {"cuda_graph": False}), "cuda:0", n)
    assert all(r.ms_phase == {} for r in rg) and all(r.ms_phase for r in rf)  # the graph is timed whole: it did run as one
    # two runs of the splashing dam break drift apart by the atomics' summation order (H100 25, H200 19 of 30 steps with
    # equal counts), so over the whole run: the first steps equal, the mean close
    assert [r.density_iterations for r in rg[:3]] == [r.density_iterations for r in rf[:3]]
    assert abs(np.mean([r.density_iterations for r in rg]) / np.mean([r.density_iterations for r in rf]) - 1.0) < 0.1
    assert all(r.density_iterations >= 2 for r in rg)  # the minimum iterations are honoured inside the graph
    assert _max_dx(g, f) < 0.2 * DAM["spacing"]  # H100: 2.0 mm of 40 after 30 steps


def test_graph_stops_its_solver_loops_where_the_host_loop_stops_from_the_same_state():
    # one step each way from the same checkpoint, at six points of the dam break: the conditional nodes' stop test and
    # the host's must agree on the counts; only an error that sits at the threshold may tip by one iteration
    spec = _spec(DAM)
    f = Simulation(spec, device="cuda:0")
    pairs = []
    for _ in range(6):
        ckpt = f.checkpoint()
        g = Simulation(spec, device="cuda:0", checkpoint=ckpt)
        h = Simulation(JobSpec.model_validate(spec.model_dump() | {"backend": spec.backend.model_dump() | {"cuda_graph": False}}),
                       device="cuda:0", checkpoint=ckpt)
        rg, rh = g.step(), h.step()
        assert rg.ms_phase == {} and rh.ms_phase  # the first ran as one graph, the second launch by launch
        pairs.append(((rg.density_iterations, rg.divergence_iterations), (rh.density_iterations, rh.divergence_iterations)))
        for _ in range(5):
            f.step()
    assert sum(a == b for a, b in pairs) >= 5, pairs
    assert all(abs(a[0] - b[0]) <= 1 and abs(a[1] - b[1]) <= 1 for a, b in pairs), pairs


def test_graph_runs_exactly_the_pinned_iterations():
    _, recs = _run(_spec(DAM, params=PINNED), "cuda:0", 10)
    assert {(r.density_iterations, r.divergence_iterations) for r in recs} == {(12, 2)}


def test_advance_gives_the_records_and_state_of_step_on_cuda():
    spec = _spec({**TANK, "settle_time": 0.009})  # the settling phase ends inside the batch: advance drains and recaptures
    a, ra = _run(spec, "cuda:0", 8)
    b, rb = _run(spec, "cuda:0", 8, batch=True)
    assert [r.step for r in rb] == list(range(1, 9)) and b.step_index == a.step_index == 8
    assert [r.settling for r in rb] == [r.settling for r in ra] == [True] * 3 + [False] * 5
    # the same graph either way; the counts may differ by one where a step's error sits at the threshold (H100: 66 against 67
    # at step 8) because the neighbour search's atomics sum in another order
    assert all(abs(x.density_iterations - y.density_iterations) <= 1 for x, y in zip(ra, rb))
    assert all(r.ms_total > 0 for r in rb)  # each pipelined step is timed by its own events
    assert _max_dx(a, b) < 1e-2 * TANK["spacing"]  # H100: 0.028 mm of 25


@pytest.mark.parametrize("precision", ["fp32", "fp64"])
def test_table_const_kernel_matches_the_global_table_and_direct_evaluation(precision):
    # after one step, before the atomics' summation order has been amplified: the same 1000-sample table read from constant
    # instead of global memory gives the same densities
    first = {ke: _run(_spec(TANK, {"kernel_eval": ke, "precision": precision}, PINNED), "cuda:0", 1)[0].snapshot()["rho"]
             for ke in ("table", "table_const")}
    np.testing.assert_allclose(first["table_const"], first["table"], rtol=1e-6)
    n = 10
    runs = {ke: _run(_spec(TANK, {"kernel_eval": ke, "precision": precision}, PINNED), "cuda:0", n)[0]
            for ke in ("direct", "table", "table_const")}
    # 10 steps of the lattice compacting: fp32 runs drift apart by the summation order (H100: 0.24 mm of 25), fp64 do not
    assert _max_dx(runs["table"], runs["table_const"]) < (1e-5 if precision == "fp64" else 0.05 * TANK["spacing"])
    rho = {k: s.snapshot()["rho"] for k, s in runs.items()}
    # interpolated against evaluated W: densities within the table's interpolation error (CPU, this scene: median 5e-4-8e-4,
    # positions 0.3-0.4 mm apart after 10 steps)
    assert np.median(np.abs(rho["table_const"] / rho["direct"] - 1.0)) < 2e-3
    assert _max_dx(runs["table_const"], runs["direct"]) < 0.05 * TANK["spacing"]


@pytest.mark.parametrize("layout", ["vec4", "vec4_kappa"])
def test_vec4_native_loads_give_the_vec3_results(layout):
    # two steps: the padded loads read the same numbers, so the states agree to rounding
    a, _ = _run(_spec(DAM, {"layout": "vec3"}), "cuda:0", 2)
    b, _ = _run(_spec(DAM, {"layout": layout}), "cuda:0", 2)
    assert _max_dx(a, b) < 1e-4 * DAM["spacing"]
    np.testing.assert_allclose(b.snapshot()["rho"], a.snapshot()["rho"], rtol=1e-5)
    # twenty steps of the splashing dam break: apart by the summation order's drift (H100: 1.3 mm of 40), the flow the same
    n = 20
    v3, r3 = _run(_spec(DAM, {"layout": "vec3"}), "cuda:0", n)
    v4, r4 = _run(_spec(DAM, {"layout": layout}), "cuda:0", n)
    assert [r.density_iterations for r in r4[:3]] == [r.density_iterations for r in r3[:3]]
    assert _max_dx(v3, v4) < 0.1 * DAM["spacing"]
    s3, s4 = v3.snapshot(), v4.snapshot()
    assert np.abs(s4["x"].mean(axis=0) - s3["x"].mean(axis=0)).max() < 1e-3 * DAM["spacing"]
    # the mean density apart by no more than two runs of one layout are (the atomics' order; 1e-4 failed once in three)
    again = _run(_spec(DAM, {"layout": "vec3"}), "cuda:0", n)[0].snapshot()
    same = abs(again["rho"].mean() / s3["rho"].mean() - 1.0)
    assert abs(s4["rho"].mean() / s3["rho"].mean() - 1.0) < max(2e-4, 4 * same)


def test_fp64_on_the_gpu_is_the_cpu_run():
    # the settling column's iteration counts agree for 14 steps (H100, 2026-12-21) before a step's error near the threshold
    # tips one count: compare the first 10
    n = 10
    spec = _spec(TANK, {"precision": "fp64"})
    g, rg = _run(spec, "cuda:0", n)
    c, rc = _run(spec, "cpu", n)
    assert [r.density_iterations for r in rg] == [r.density_iterations for r in rc]
    assert [r.divergence_iterations for r in rg] == [r.divergence_iterations for r in rc]
    assert _max_dx(g, c) < 1e-3 * TANK["spacing"]  # H100: 1.9e-6 m (the orders of the sums differ; not bit for bit)
    np.testing.assert_allclose([r.density_error for r in rg], [r.density_error for r in rc], rtol=1e-3)  # H100: 6e-5 by step 10


@pytest.mark.parametrize("precision,layout", [("fp32", "vec4"), ("fp32", "vec3"), ("fp64", "vec4")])
def test_viewer_frames_are_the_chosen_particles_in_float16_on_cuda(precision, layout):
    sim, _ = _run(_spec(DAM, {"precision": precision, "layout": layout}), "cuda:0", 5)
    g = FrameGatherer(sim, 500)
    f = g.gather("speed")
    snap = sim.snapshot()
    ids = choose_ids(len(snap["id"]), 500)
    assert f.points.dtype == np.float16 and f.points.shape == (500, 3)
    # float16 keeps 11 bits: positions up to 1.6 m within 1e-3 m
    np.testing.assert_allclose(f.points.astype(np.float32), snap["x"][ids], atol=1e-3)
    np.testing.assert_allclose(f.scalar, np.linalg.norm(snap["v"][ids], axis=1), rtol=1e-4, atol=1e-6)
    f = g.gather("density error")
    np.testing.assert_allclose(f.scalar, snap["rho"][ids] / 1000.0 - 1.0, atol=1e-5)



@pytest.mark.parametrize("scene", ["wide_tank", "dam_break"])
def test_device_memory_estimate_covers_the_measured_peak(scene):
    """`estimate_memory`'s device bytes are what admission refuses by: never below a run's peak, and close to it."""
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "benchmarks.device_estimate", scene], capture_output=True, text=True,
                         timeout=300, check=True).stdout
    measured = json.loads(out.strip().splitlines()[-1])
    assert measured["peak_bytes"] <= measured["estimate_bytes"] <= 1.15 * measured["peak_bytes"], measured


def test_the_implicit_viscosity_in_the_graph_steps_like_the_cpu_run():
    # the viscous column of benchmarks/peer_viscous_column.py, in fp64 so that the CG's counts can be compared: its solve is a
    # while node inside the step's graph; its iterations and residual reach the series through the step's one stats read
    from server.specs import build_spec

    scene = Path(__file__).parent / "splishsplash" / "Scenes" / "ViscousColumn_Weiler2018.json"
    spec = build_spec(str(scene), steps=150, sets=["backend.precision=fp64"])
    g, rg = _run(spec, "cuda:0", 150, batch=True)
    c, rc = _run(spec, "cpu", 150)
    assert g.solver.viscosity is not None and all(r.viscosity_iterations is not None for r in rg)
    assert sum(a.viscosity_iterations == b.viscosity_iterations for a, b in zip(rg, rc)) >= 140
    assert _max_dx(g, c) < 1e-3 * spec.scene.spacing


@pytest.mark.parametrize("backend", [{"codegen": {"streaming_list_loads": True}},
                                     {"neighbor_storage": "cells", "codegen": {"masked_cell_walk": True}}])
def test_streaming_list_loads_and_the_masked_cell_walk_give_the_plain_results_on_cuda(backend):
    # the evict-first loads read the same entries, the masked walk sums the same neighbours in the same order (on the
    # CPU bit for bit: tests/test_switches.py); two steps here, apart only by the atomics' order
    plain = {"neighbor_storage": backend.get("neighbor_storage", "lists")}
    a, ra = _run(JobSpec.model_validate({"scene": DAM, "backend": plain}), "cuda:0", 2)
    b, rb = _run(JobSpec.model_validate({"scene": DAM, "backend": backend}), "cuda:0", 2)
    assert [r.density_iterations for r in rb] == [r.density_iterations for r in ra]
    assert _max_dx(a, b) < 1e-4 * DAM["spacing"]
    np.testing.assert_allclose(b.snapshot()["rho"], a.snapshot()["rho"], rtol=1e-5)
