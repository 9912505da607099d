"""The CPU runs that guard the kernel layer's physics (tests/test_kernel_layer_equivalence.py).

Each run covers a different set of compile-time features (storage, layout, boundary storage, probed solids,
mirrored boundary pressure, kernel tables, sort schedule, warm start), so a change to the kernels that alters any
term changes at least one of the recorded arrays. `python -m tests.kernel_layer_runs` writes the reference.
"""

from __future__ import annotations

import numpy as np

from solver import JobSpec, Simulation

REFERENCE = "tests/reference/kernel_layer_reference.npz"
STEPS = 24

TANK = {"type": "box", "lo": [0, 0, 0], "hi": [0.8, 0.6, 0.4]}
WATER = {"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.8, 0.45, 0.4]}}


def _icosahedron(radius: float, center) -> dict:
    """A closed 20-face mesh (inline), so the run needs no file."""
    t = (1.0 + 5**0.5) / 2.0
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                  [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float64)
    v = v / np.linalg.norm(v, axis=1, keepdims=True) * radius + np.asarray(center)
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
         [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    return {"type": "mesh", "vertices": v.tolist(), "faces": f}


def _custom(solids, spacing=0.04) -> dict:
    return {"kind": "custom", "spacing": spacing, "container": TANK, "fluids": [WATER], "solids": solids}


RUNS = {
    # the dam break, stored lists, boundary after the fluid (the defaults)
    "dam_lists": dict(scene={"kind": "dam_break", "box": [1.2, 0.6, 0.3], "fluid": [0.5, 0.5, 0.3], "spacing": 0.04}),
    # the same in cells, vec3, a sort every 3 steps (the permutation between sorts), the projected warm start
    "dam_cells": dict(scene={"kind": "dam_break", "box": [1.2, 0.6, 0.3], "fluid": [0.5, 0.5, 0.3], "spacing": 0.04},
                      backend={"neighbor_storage": "cells", "layout": "vec3", "sort_every": 3}, params={"warm_start": "projected"}),
    # a measured sphere, boundary lists of their own, κ/ρ in x.w, the direct table
    "sphere_force": dict(scene={"kind": "immersed_sphere", "box": [0.6, 0.7, 0.6], "fluid_height": 0.6, "radius": 0.12,
                                "spacing": 0.04, "settle_time": 0.02, "settle_damping": 0.1},
                         backend={"boundary_storage": "lists", "layout": "vec4_kappa", "kernel_eval": "table"}),
    # a measured box with the mirrored, hydrostatic boundary pressure, in cells, the morton curve
    "box_solid": dict(scene=_custom([{"name": "post", "shape": {"type": "box", "lo": [0.3, 0.0, 0.1], "hi": [0.5, 0.3, 0.3]}}]),
                      backend={"neighbor_storage": "cells", "curve": "morton"},
                      physics={"boundary_pressure_weight": 1.5, "boundary_hydrostatic": True}),
    # a measured mesh, lists with the boundary walked in cells, sorted lists, the filtered warm start, no divergence solve
    "mesh_solid": dict(scene=_custom([{"name": "rock", "shape": _icosahedron(0.12, [0.4, 0.2, 0.2])}]),
                       backend={"boundary_storage": "cells", "neighbor_order": "sorted", "precision": "fp64"},
                       params={"warm_start": "filtered", "divergence_solver": False}),
}


def run(name: str, steps: int = STEPS) -> dict[str, np.ndarray]:
    """The run's per-step iterations and forces, and its final state by particle id."""
    over = RUNS[name]
    spec = JobSpec(steps=steps, **over)
    sim = Simulation(spec, device="cpu")
    recs = [sim.step() for _ in range(steps)]
    snap = sim.snapshot()
    forces = [[c for name in sorted(r.forces) for c in (*r.forces[name], *r.torques[name])] for r in recs]
    return {
        "id": snap["id"], "x": snap["x"], "v": snap["v"], "rho": snap["rho"], "p": snap["p"],
        "density_iterations": np.array([r.density_iterations for r in recs]),
        "divergence_iterations": np.array([r.divergence_iterations for r in recs]),
        "density_error": np.array([r.density_error for r in recs]),
        "forces": np.array(forces, dtype=np.float64).reshape(steps, -1),
    }


def run_all() -> dict[str, np.ndarray]:
    out = {}
    for name in RUNS:
        for key, a in run(name).items():
            out[f"{name}/{key}"] = a
    return out


if __name__ == "__main__":
    import time

    t = time.time()
    np.savez_compressed(REFERENCE, **run_all())
    print(f"wrote {REFERENCE} in {time.time() - t:.0f} s")
