"""Candidate defaults measured the way a user runs a job: from scratch, the scene's settling phase included.

    python benchmarks/studies/defaults_probe.py --device cuda:0 --out $OUT/defaults
Each row: a fresh Simulation of the scene's preset; `settle_ws` (if given) is the warm start used while settling, the row's
params after. Prints one line per row and writes rows.jsonl as it goes.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from solver import JobSpec, Simulation, SimulationFailed

RECIPE = {"warm_start": "filtered", "filter_blend": 0.01, "min_density_iterations": 20, "min_divergence_iterations": 8,
          "warm_start_clamp": 1.0}


def sphere_rows():
    return [
        ("sphere.default_splishsplash", {}, None, 2.0),
        ("sphere.off", {"warm_start": "off"}, None, 2.0),
        ("sphere.recipe_selfsettled", RECIPE, None, 2.0),
        ("sphere.recipe_selfsettled_4s", RECIPE, None, 4.0),
        ("sphere.recipe_offsettled", RECIPE, "off", 2.0),
        ("sphere.recipe_offsettled_4s", RECIPE, "off", 4.0),
        ("sphere.recipe_blend005_offsettled", RECIPE | {"filter_blend": 0.005}, "off", 2.0),
        ("sphere.recipe_blend02_offsettled", RECIPE | {"filter_blend": 0.02}, "off", 2.0),
        ("sphere.recipe_16x6_offsettled", RECIPE | {"min_density_iterations": 16, "min_divergence_iterations": 6}, "off", 2.0),
        ("sphere.recipe_12x4_offsettled", RECIPE | {"min_density_iterations": 12, "min_divergence_iterations": 4}, "off", 2.0),
        ("sphere.splishsplash_offsettled", {"warm_start": "splishsplash"}, "off", 2.0),
    ]


SCENE_EXTRA: dict = {}


def run_sphere(name, params, settle_ws, settle, device, measured=850):
    scene = {"kind": "immersed_sphere", "settle_time": settle} | SCENE_EXTRA
    first = dict(params) | ({"warm_start": settle_ws} if settle_ws else {})
    spec = JobSpec.model_validate({"scene": scene, "params": first, "steps": 10})
    t0 = time.perf_counter()
    sim = Simulation(spec, device=device)
    recs, switched = [], settle_ws is None
    try:
        while len([r for r in recs if not r.settling]) < measured:
            if not switched and sim.time >= settle - 1e-9:
                sim.set_params(dict(params) | {"warm_start": params.get("warm_start", "splishsplash")})
                switched = True
            recs.append(sim.step())
    except SimulationFailed as e:
        return {"name": name, "failed": str(e)}
    wall = time.perf_counter() - t0
    s = sim.summary(recs)
    solid = s["solids"][0]
    after = [r for r in recs if not r.settling]
    return {"name": name, "settle": settle, "settle_ws": settle_ws, "params": params,
            "mean_fy": solid["force_y_over_buoyancy"], "std_fy_pct": 100 * solid["force_y_std_over_buoyancy"],
            "ms_after": float(np.median([r.ms_total for r in after])),
            "it_density_after": float(np.mean([r.density_iterations for r in after])),
            "it_div_after": float(np.mean([r.divergence_iterations for r in after])),
            "wall_s": wall, "returned": s["particles"]["returned"]}


def dam_rows():
    base = {"warm_start": "filtered", "warm_start_clamp": 1.0}
    return [
        ("dam288k.filtered_clamp_ej10", base, {"max_ejected": 10}),
        ("dam288k.filtered_clamp_ej10_rep", base, {"max_ejected": 10}),
        ("dam288k.filtered_ej10", {"warm_start": "filtered"}, {"max_ejected": 10}),
        ("dam288k.filtered_clamp_div2_ej10", base | {"min_divergence_iterations": 2}, {"max_ejected": 10}),
        ("dam288k.splishsplash_ej10", {}, {"max_ejected": 10}),
    ]


def run_dam(name, params, numerics, device):
    spec = JobSpec.model_validate({"scene": {"kind": "dam_break", "spacing": 0.0794}, "params": params, "numerics": numerics, "time": 5.0})
    t0 = time.perf_counter()
    sim = Simulation(spec, device=device)
    n = spec.n_steps()
    t1 = time.perf_counter()
    try:
        recs = sim.advance(n) if hasattr(sim, "advance") else [sim.step() for _ in range(n)]
    except SimulationFailed as e:
        return {"name": name, "failed": str(e), "wall_s": time.perf_counter() - t0}
    t2 = time.perf_counter()
    s = sim.summary(recs)
    return {"name": name, "wall_s": t2 - t0, "run_s": t2 - t1, "setup_s": t1 - t0, "steps": len(recs),
            "it_density": s["iterations"]["density_mean"], "it_div": s["iterations"]["divergence_mean"],
            "density_error_mean": s["density_error_mean"], "ejected": s["particles"]["ejected"], "lost": s["particles"]["lost"]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--out", default="defaults_probe")
    ap.add_argument("--only", default="", help="comma-separated name prefixes")
    ap.add_argument("--scene", default="{}", help="sphere scene fields as JSON (small CPU checks)")
    ap.add_argument("--measured", type=int, default=850)
    a = ap.parse_args()
    SCENE_EXTRA.update(json.loads(a.scene))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    only = [p for p in a.only.split(",") if p]
    jobs = [("s", r) for r in sphere_rows()] + [("d", r) for r in dam_rows()]
    for kind, r in jobs:
        if only and not any(r[0].startswith(p) for p in only):
            continue
        row = run_sphere(*r, a.device, a.measured) if kind == "s" else run_dam(*r, a.device)
        print(json.dumps(row), flush=True)
        with open(out / "rows.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
