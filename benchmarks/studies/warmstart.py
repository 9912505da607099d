"""The paper's Tables 5–7 on the immersed sphere, our warm-start modes and adaptive thresholds.

The sphere scene (R = 0.5 m, d = 0.05 m, the paper's resolution) is settled once (warm start off, free
settling), checkpointed, and every configuration continues from that same state for `--steps` steps,
so rows differ only in their solver settings. Per row: ms per step (CUDA events, whole step), mean
iterations, and the mean and standard deviation of F_y against the buoyancy ρ0·g·V. For a few
configurations the per-step series (F_y, iterations, mean stored κ) is kept for the mechanism plots.

    python benchmarks/warmstart.py --device cuda:0 --steps 300 --out $OUT/warmstart
(about 2–3 minutes on an H100)
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from sphere_setup import GOAL_THRESHOLDS, P, add_scene_args, continued, scene_from, settled  # noqa: E402

from solver import JobSpec, SimulationFailed  # noqa: E402


def paper_configs():
    rows = []
    # Table 5 (and the warm-start row of Table 6 at η^v = 0.1 %)
    rows += [("T5", {"warm_start": "off", "density_threshold": 0.1 * P, "divergence_threshold": 0.1 * P}),
             ("T5", {"warm_start": "off", "density_threshold": 0.01 * P, "divergence_threshold": 0.1 * P})]
    for dens in (0.1, 0.01, 0.001, 0.0001):
        for div in (0.1, 0.01, 0.001, 0.0001):
            rows.append(("T5/T6", {"warm_start": "splishsplash", "density_threshold": dens * P, "divergence_threshold": div * P}))
    # Table 7: minimum divergence iterations
    for ws, dens, mins in (("off", 0.1, (1, 2, 3)), ("splishsplash", 0.1, (1, 2, 3, 5)), ("splishsplash", 0.01, (1, 2, 3, 5))):
        for m in mins:
            rows.append(("T7", {"warm_start": ws, "density_threshold": dens * P, "divergence_threshold": 0.1 * P, "min_divergence_iterations": m}))
    return rows


def ours_configs():
    base = GOAL_THRESHOLDS
    return [("ours", base | {"warm_start": "off"}),
            ("ours", base | {"warm_start": "splishsplash"}),
            ("ours", base | {"warm_start": "paper"}),
            ("ours", base | {"warm_start": "projected"}),
            ("ours", base | {"warm_start": "filtered"}),
            ("ours", base | {"warm_start": "filtered", "min_divergence_iterations": 2}),
            ("ours", base | {"warm_start": "filtered", "adaptive_thresholds": True}),
            ("ours", base | {"warm_start": "splishsplash", "adaptive_thresholds": True})]


def filtered_min_configs():
    base = GOAL_THRESHOLDS | {"warm_start": "filtered"}
    return [("filt", base | {"min_density_iterations": m}) for m in (4, 6, 8, 12, 20, 30)]


def divergence_min_configs():
    """Minimum divergence iterations on top of the converged density solves: without warm start, 5 took std F_y
    from 0.68 % to 0.25 % through the experiments API (paper_experiments_h100); does the same hold for `filtered`?"""
    base = GOAL_THRESHOLDS
    rows = [("div", base | {"warm_start": "off", "min_divergence_iterations": 5}),
            ("div", base | {"warm_start": "splishsplash"})]
    for md, mv in ((12, 2), (12, 5), (12, 8), (20, 5)):
        rows.append(("div", base | {"warm_start": "filtered", "min_density_iterations": md, "min_divergence_iterations": mv}))
    rows.append(("div", base | {"warm_start": "filtered", "min_density_iterations": 12, "divergence_threshold": 0.01 * P}))
    # the clamp that keeps filtered stable on the dam break, at rest
    rows += [("div", base | {"warm_start": "filtered", "warm_start_clamp": 1.0} | more) for more in ({}, {"min_density_iterations": 12},
                                                                                                     {"min_density_iterations": 12, "min_divergence_iterations": 5})]
    return rows


def last_configs():
    """The fewest sphere rows that say whether filtered with minimum divergence iterations reaches std F_y ≤ 0.5 %."""
    base = GOAL_THRESHOLDS
    return [("last", base | {"warm_start": "off", "min_divergence_iterations": 5}),
            ("last", base | {"warm_start": "splishsplash"}),
            ("last", base | {"warm_start": "filtered", "min_density_iterations": 12, "min_divergence_iterations": 5}),
            ("last", base | {"warm_start": "filtered", "min_density_iterations": 12, "min_divergence_iterations": 8}),
            ("last", base | {"warm_start": "filtered", "min_density_iterations": 12, "min_divergence_iterations": 5, "warm_start_clamp": 1.0}),
            # a longer average for the deep tank's slower ringing (CPU middle sphere: 3.2 → 2.0 % at 0.025)
            ("last", base | {"warm_start": "filtered", "min_density_iterations": 12, "filter_blend": 0.025}),
            ("last", base | {"warm_start": "filtered", "min_density_iterations": 12, "min_divergence_iterations": 5, "filter_blend": 0.025}),
            # longer still (CPU middle sphere: 1.2 % at 0.01 with 12 + 5; 0.004 and β = 0.8 or 0.97 no better)
            ("last", base | {"warm_start": "filtered", "min_density_iterations": 12, "min_divergence_iterations": 5, "filter_blend": 0.01}),
            ("last", base | {"warm_start": "filtered", "min_density_iterations": 12, "min_divergence_iterations": 5, "filter_blend": 0.01,
                             "warm_start_clamp": 1.0}),
            ("last", base | {"warm_start": "filtered", "min_density_iterations": 20, "min_divergence_iterations": 8, "filter_blend": 0.01}),
            ("last", base | {"warm_start": "filtered", "min_density_iterations": 40, "min_divergence_iterations": 5, "filter_blend": 0.01})]


SERIES = {"off", "splishsplash", "paper", "projected", "filtered"}


def run_config(spec: JobSpec, ckpt: dict, params: dict, steps: int, device: str, keep_series: bool, discard: int = 0):
    sim = continued(spec, ckpt, params, device)
    recs, series, failure = [], [], None
    for _ in range(steps):
        try:
            r = sim.step()
        except SimulationFailed as e:  # a configuration that blows up is a result, not a crash
            failure = {"reason": e.reason, "steps_done": len(recs)}
            break
        recs.append(r)
        if keep_series:
            series.append({"step": r.step, "fy": r.forces["sphere"][1], "density_iterations": r.density_iterations,
                           "divergence_iterations": r.divergence_iterations, "kappa_density_mean": float(sim.state.ks.numpy()[: sim.capacity].mean()),
                           "kappa_divergence_mean": float(sim.state.kvs.numpy()[: sim.capacity].mean()), "density_error": r.density_error,
                           "max_speed": r.max_speed})
    returned = recs[-1].returned - int(ckpt.get("returned", 0)) if recs else 0  # fluid put back out of the sphere in this row
    recs = recs[discard:] if len(recs) > discard else recs  # the fluid re-settles to new thresholds first
    fy = np.array([r.forces["sphere"][1] for r in recs])
    buoy = sim.solids[1].buoyancy
    return {"failure": failure, "returned": returned, "ms_per_step": statistics.median(r.ms_total for r in recs), "density_iterations": float(np.mean([r.density_iterations for r in recs])),
            "divergence_iterations": float(np.mean([r.divergence_iterations for r in recs])),
            "fy_mean": float(fy.mean()), "fy_std": float(fy.std()), "buoyancy": buoy,
            "fy_mean_over_buoyancy": float(fy.mean() / buoy), "fy_std_over_buoyancy": float(fy.std() / buoy),
            "density_error": float(np.mean([r.density_error for r in recs]))}, series


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--steps", type=int, default=300)
    add_scene_args(ap)
    ap.add_argument("--discard", type=int, default=50, help="steps after the switch left out of the statistics")
    ap.add_argument("--only", default="", help="comma-separated groups to run (T5,T7,ours,filt,div); default all")
    ap.add_argument("--rows", nargs="*", default=[], help="extra configurations as JSON SolverParams (η = 0.01 %%, η^v = 0.1 %% unless given), "
                    "run as group 'rows' (e.g. --only rows --rows '{\"warm_start\": \"filtered\"}')")
    ap.add_argument("--series-all", action="store_true", help="keep every row's per-step series (series_<row>_<mode>.csv)")
    ap.add_argument("--out", default="benchmarks/results/warmstart")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    scene = scene_from(a)
    spec = JobSpec(scene=scene, params={"warm_start": "off"})
    ckpt, prep = settled(spec, a.device, a.settle + a.free_after)
    rows = []
    extra = [("rows", GOAL_THRESHOLDS | json.loads(r)) for r in a.rows]
    groups = set(filter(None, a.only.split(",")))
    seen_series = set()
    for group, params in paper_configs() + ours_configs() + filtered_min_configs() + divergence_min_configs() + last_configs() + extra:
        if groups and not any(group.startswith(g) for g in groups):
            continue
        tag = params["warm_start"]
        keep = a.series_all or (tag in SERIES and tag not in seen_series and len(params) == 3)
        res, series = run_config(spec, ckpt, params, a.steps, a.device, keep, a.discard)
        if keep:
            seen_series.add(tag)
            with open(out / (f"series_{len(rows)}_{tag}.csv" if a.series_all else f"series_{tag}.csv"), "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(series[0]))
                w.writeheader()
                w.writerows(series)
        row = {"group": group, "params": params} | res
        rows.append(row)
        print(json.dumps(row), flush=True)
    (out / "rows.json").write_text(json.dumps({"scene": scene, "steps": a.steps, "discard": a.discard, "trapped": prep["trapped"], "returned_settling": prep["returned"], "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
