"""benchmarks/peer_obstacle.py without SPlisHSPlasH: its lab half on a tiny column case, the scene files it writes, and
the neighbour search its SPlisHSPlasH worker rebuilds the obstacle's force with."""

import numpy as np

from benchmarks import peer_obstacle as po
from benchmarks.peer_splishsplash_worker import grad_cubic, pairs_within


def test_the_lab_half_of_a_tiny_column_case_pushes_the_column_downstream_and_passes_it():
    case = po.CASES["column"]
    args = po.parse(["column", "--peer", "lab", "--radius", "0.05", "--dt", "0.002", "--time", "0.4",
                     "--front-times", "0.1,0.4"])
    counts, first = po.splishsplash_block(case, args.radius)
    assert counts.tolist() == [4, 14, 9]  # SPlisHSPlasH's round(L/d) − 1 per axis of the 0.5 × 1.5 × 0.96 m block
    s = po.run_lab(case, args, None, progress=False)
    f = {k: v for k, (v, _) in po.metrics(case, s, args, None).items()}
    assert f["fluid_particles"] == 504
    centroid = first + (counts - 1) * 0.1 / 2  # SPlisHSPlasH's block's
    assert all(abs(f[f"initial_centroid_{a}"] - centroid[k]) <= 0.05 + 1e-9 for k, a in enumerate("xyz"))  # within d/2
    # the water starts 1.5 d clear of the column: nothing on it at first; then it hits it and pushes it downstream
    assert np.abs(s.force[s.time < 0.05]).max() < 1.0  # N, against a weight of 4.9 kN
    assert 0.05 < f["impact_onset"] < 0.3
    assert f["fx_mean"] > 0.2 * f["fluid_weight"]
    assert f["fx_peak"] >= f["fx_mean"]
    # the front runs through the gap beside the column, past its downstream face (x = −0.95)
    assert f["front_at_100ms"] < -1.15 and f["front_at_400ms"] > -0.95
    assert np.all(np.diff(s.front[s.time > 0.15]) > -0.05)  # it does not fall back
    # the lab's particles sit (½ − 0.025)·d inside a box and half a spacing behind the walls
    assert abs(f["obstacle_particles_behind_surface"] - 0.475) < 0.01
    assert f["boundary_particles_obstacle"] > 0 and f["beyond_walls_at_100ms"] == 0


def test_the_scenes_match_in_step_solver_and_counts():
    case = po.CASES["column"]
    scene = po.splishsplash_scene(case, 0.03, 0.001, 1.0, "volume-maps", 0.01, 0.1)
    c = scene["Configuration"]
    assert (c["timeStepSize"], c["cflMethod"], c["simulationMethod"], c["boundaryHandlingMethod"]) == (0.001, 0, 4, 2)
    assert c["DFSPH"]["maxError"] == 0.01 and c["DFSPH"]["maxErrorV"] == 0.1
    assert po.splishsplash_scene(case, 0.03, 0.001, 1.0, "particles", 0.01, 0.1)["Configuration"]["boundaryHandlingMethod"] == 0
    spec = po.lab_spec(case, 0.03, 0.001, 1.0, 0.01, 0.1)
    assert spec["params"]["density_threshold"] == 1e-4 and spec["params"]["divergence_threshold"] == 1e-3
    lo, hi = (np.asarray(spec["scene"]["fluids"][0]["shape"][k]) for k in ("lo", "hi"))
    counts, _ = po.splishsplash_block(case, 0.03)
    assert np.allclose((hi - lo) / 0.06, counts) and counts.tolist() == [7, 24, 15]
    surface = po.lab_spec(case, 0.03, 0.001, 1.0, 0.01, 0.1, placement="surface")["scene"]
    assert np.allclose(surface["container"]["lo"], np.asarray(spec["scene"]["container"]["lo"]) + 0.03)
    assert surface["solids"][0]["shell_offset"] == po.SURFACE_SHELL_OFFSET


def test_the_workers_neighbour_search_finds_every_pair_and_the_kernel_gradient_points_inward():
    rng = np.random.default_rng(3)
    a, b = rng.uniform(0, 1, (300, 3)), rng.uniform(0, 1, (400, 3))
    i, j = pairs_within(a, b, 0.15)
    d = np.linalg.norm(a[:, None] - b[None], axis=2)
    assert sorted(zip(i.tolist(), j.tolist())) == sorted(zip(*np.nonzero(d < 0.15)))
    g = grad_cubic(np.array([[0.05, 0.0, 0.0], [0.0, -0.12, 0.0], [0.2, 0.0, 0.0]]), 0.16)
    assert g[0, 0] < 0 and g[1, 1] > 0 and np.all(g[2] == 0)  # ∇W(r) points back along −r inside the support
