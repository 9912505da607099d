"""The paper's Tables 5–7 through the lab's own experiments API (POST /experiments), as a user would.

Starts the FastAPI app in-process (its worker runs the jobs on `--device`), posts three sweeps over
the immersed sphere — Table 5/6 (warm start × density threshold × divergence threshold), the two
no-warm-start rows of Table 5, Table 7 (minimum divergence iterations) — waits for them, and writes
each experiment's table as the API returns it (`?format=md`), plus one table with the paper's values
beside ours. Every job runs from scratch: settling with its own settings, then `--measure` seconds
over which the API's summary takes the force statistics.

    python benchmarks/paper_experiments.py --device cuda:0 --out archive/results/paper_experiments_h100
    python benchmarks/paper_experiments.py --device cpu --scale tiny --out /tmp/pe     # a smoke run (~3 min)

(`benchmarks/warmstart.py` gives the same tables from one shared settled state, faster; this one
exercises the path a user takes.)
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from fastapi.testclient import TestClient  # noqa: E402
from warmstart_report import PAPER  # noqa: E402  (the paper's Tables 5–7)

from server.app import create_app  # noqa: E402

P = 0.01  # the paper's thresholds are percentages
SCALES = {
    "paper": {"kind": "immersed_sphere", "spacing": 0.05, "box": [2.5, 3.0, 2.5], "fluid_height": 2.5, "radius": 0.5, "settle_time": 2.0},
    "small": {"kind": "immersed_sphere", "spacing": 0.1, "box": [1.6, 1.6, 1.6], "fluid_height": 1.4, "radius": 0.4, "settle_time": 1.5},
    "tiny": {"kind": "immersed_sphere", "spacing": 0.1, "box": [1.0, 1.0, 1.0], "fluid_height": 0.9, "radius": 0.25, "settle_time": 0.3},
}
LEVELS = [0.1, 0.01, 0.001, 0.0001]


def experiments(levels):
    return {
        "table5_6": {"params.warm_start": ["splishsplash"], "params.density_threshold": [v * P for v in levels],
                     "params.divergence_threshold": [v * P for v in levels]},
        "table5_off": {"params.warm_start": ["off"], "params.density_threshold": [0.1 * P, 0.01 * P], "params.divergence_threshold": [0.1 * P]},
        "table7": {"params.warm_start": ["off", "splishsplash"], "params.density_threshold": [0.1 * P, 0.01 * P],
                   "params.divergence_threshold": [0.1 * P], "params.min_divergence_iterations": [1, 2, 3, 5]},
        # not in the paper: our filtered warm start at the goal's thresholds, its default and issue #6's recipe (blend 0.01,
        # minimums 20 + 8) and the combinations between, all with the clamp
        "filtered": {"params.warm_start": ["filtered"], "params.density_threshold": [0.01 * P], "params.divergence_threshold": [0.1 * P],
                     "params.filter_blend": [0.1, 0.01], "params.min_density_iterations": [2, 20],
                     "params.min_divergence_iterations": [1, 8], "params.warm_start_clamp": [1.0]},
    }


def side_by_side(rows: list[dict]) -> list[str]:
    L = ["| warm start | η [%] | η^v [%] | min div it | ms/step | density it | divergence it | F_y / ρ0gV | std F_y / ρ0gV | "
         "paper std F_y [N] | paper density it | paper divergence it |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        key = (r["params.warm_start"], round(r["params.density_threshold"] / P, 6), round(r["params.divergence_threshold"] / P, 6),
               r.get("params.min_divergence_iterations", 1))
        paper = PAPER.get(key)
        over = r.get("force_sphere_y_over_buoyancy")
        mean, std = r.get("force_sphere_y_mean"), r.get("force_sphere_y_std")
        std_over = std * over / mean if (over and mean and std is not None) else None

        def f(v, fmt):
            return "–" if v is None else fmt.format(v)

        label = key[0]
        if key[0] == "filtered":
            label = (f"filtered, blend {r.get('params.filter_blend', 0.1):g}, min density {r.get('params.min_density_iterations', 2)}, "
                     f"clamp {r.get('params.warm_start_clamp', 0):g}")
        L.append(f"| {label} | {key[1]:g} | {key[2]:g} | {key[3]} | {f(r.get('ms_per_step'), '{:.2f}')} | {f(r.get('density_iterations'), '{:.1f}')} | "
                 f"{f(r.get('divergence_iterations'), '{:.1f}')} | {f(over, '{:.3f}')} | {f(std_over and 100 * std_over, '{:.2f} %')} | "
                 + (" | ".join(str(v) for v in (paper[1], paper[2], paper[3])) if paper else "– | – | –") + " |")
    return L


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--scale", choices=sorted(SCALES), default="paper")
    ap.add_argument("--measure", type=float, default=1.0, help="simulated seconds after settling")
    ap.add_argument("--only", default="", help="comma-separated experiment names (table5_6, table5_off, table7, filtered)")
    ap.add_argument("--timeout", type=float, default=3000.0)
    ap.add_argument("--out", default="benchmarks/results/paper_experiments")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    scene = SCALES[a.scale]
    base = {"scene": scene, "time": scene["settle_time"] + a.measure}
    todo = {k: v for k, v in experiments(LEVELS).items() if not a.only or k in a.only.split(",")}
    t0 = time.perf_counter()
    all_rows = []
    with tempfile.TemporaryDirectory() as data, TestClient(create_app(data, device=a.device, max_sweep_jobs=64)) as c:
        ids = {}
        for name, sweep in todo.items():
            r = c.post("/experiments", json={"base": base, "sweep": sweep, "repeats": 1})
            r.raise_for_status()
            ids[name] = r.json()["id"]
            print(f"queued {name}: {r.json()['configurations']} jobs", flush=True)
        for name, exp_id in ids.items():
            deadline = time.monotonic() + a.timeout
            while not (doc := c.get(f"/experiments/{exp_id}").json())["done"]:
                if time.monotonic() > deadline:
                    raise SystemExit(f"{name}: not done after {a.timeout:.0f} s")
                time.sleep(1.0)
            (out / f"{name}.md").write_text(c.get(f"/experiments/{exp_id}", params={"format": "md"}).text)
            (out / f"{name}.json").write_text(json.dumps(doc, indent=1))
            all_rows += doc["rows"]
            print(f"{name} done after {time.perf_counter() - t0:.0f} s", flush=True)
    lines = [f"# The paper's Tables 5–7 through the experiments API — {a.device}, scale {a.scale}", "",
             f"Command: `python benchmarks/paper_experiments.py {' '.join(sys.argv[1:])}` ({time.perf_counter() - t0:.0f} s). "
             f"Scene: {json.dumps(scene)}; every job settles with its own settings for {scene['settle_time']} s, then "
             f"{a.measure} s measured. The API's own tables: `<experiment>.md`. The paper's std F_y is in "
             "newtons; its sphere (R = 0.5 m) has the buoyancy of ours at the paper scale, ρ0gV = 5 137 N.", ""] + side_by_side(all_rows)
    (out / "paper_experiments.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
