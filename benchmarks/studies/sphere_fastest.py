"""Where the fastest particles of the immersed sphere's tank "at rest" are, and what they are, per warm start.

The per-step series of `warmstart.py` show the largest speed in the paper's tank at 4.4–5.7 m/s (median over 850 steps)
with `filtered`, against 0.6–1.8 m/s without warm start. This settles the scene once (as `warmstart.py` does), then
runs each configuration from that checkpoint and, every step, records the fastest particles: speed, height under the
free surface, distance from the sphere's surface and from the nearest wall, density, stored κ, and how many particles
move faster than 1 m/s.

    python benchmarks/sphere_fastest.py --device cuda:0 --settle 4 --steps 300 --json $OUT/fastest.json \
        '{"warm_start": "off", "min_divergence_iterations": 5}' '{"warm_start": "filtered", "filter_blend": 0.01, ...}'
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from sphere_setup import GOAL_THRESHOLDS, add_scene_args, continued, scene_from, settled  # noqa: E402

from solver import JobSpec, Simulation  # noqa: E402


def fastest(sim: Simulation, box, top: int) -> dict:
    n = int(sim.state.n_active.numpy()[0])
    x, v = sim.state.x.numpy()[:n, :3].astype(np.float64), sim.state.v.numpy()[:n, :3].astype(np.float64)
    keep = sim.model.inside(x)
    x, v = x[keep], v[keep]
    rho, ks = sim.state.rho.numpy()[:n][keep], sim.state.ks.numpy()[:n][keep]
    speed = np.linalg.norm(v, axis=1)
    sphere = sim.solids[1]
    surface = np.quantile(x[:, 1], 0.999)  # the free surface, robust to a few splashes
    idx = np.argsort(speed)[::-1][:top]
    wall = np.minimum(np.minimum(x[idx], np.asarray(box) - x[idx]).min(axis=1), x[idx, 1])
    inside = int((np.linalg.norm(x - np.asarray(sphere.center), axis=1) < sphere.shell_radius).sum())
    return {"inside_shell": inside, "n_over_1": int((speed > 1.0).sum()), "n_over_0.5": int((speed > 0.5).sum()), "mean_speed": float(speed.mean()),
            "fast": [{"speed": float(speed[i]), "depth": float(surface - x[i, 1]), "from_sphere": float(np.linalg.norm(x[i] - sphere.center) - sphere.radius),
                      "from_wall": float(w), "rho": float(rho[i]), "ks": float(ks[i]), "vy": float(v[i, 1])} for i, w in zip(idx, wall)]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("rows", nargs="+", help="SolverParams JSON per configuration (η = 0.01 %%, η^v = 0.1 %% unless given)")
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--top", type=int, default=5)
    add_scene_args(ap, settle=4.0)
    ap.add_argument("--json", required=True)
    a = ap.parse_args()
    scene = scene_from(a)
    spec = JobSpec(scene=scene, params={"warm_start": "off"})
    ckpt, _ = settled(spec, a.device, a.settle + a.free_after)
    out = {"scene": scene, "rows": []}
    for row in a.rows:
        params = GOAL_THRESHOLDS | json.loads(row)
        sim = continued(spec, ckpt, params, a.device)
        steps = []
        for _ in range(a.steps):
            r = sim.step()
            steps.append({"step": r.step, "fy": r.forces["sphere"][1] / sim.solids[1].buoyancy, "max_speed": r.max_speed} | fastest(sim, a.box, a.top))
        late = steps[50:]
        depth = np.array([s["fast"][0]["depth"] for s in late])
        fs = np.array([s["fast"][0]["from_sphere"] for s in late])
        summary = {"params": params, "fy_std": float(np.std([s["fy"] for s in late])),
                   "max_speed_median": float(np.median([s["max_speed"] for s in late])),
                   "inside_shell_max": max(s["inside_shell"] for s in steps), "inside_shell_first": steps[0]["inside_shell"],
                   "n_over_1_median": float(np.median([s["n_over_1"] for s in late])),
                   "n_over_0.5_median": float(np.median([s["n_over_0.5"] for s in late])),
                   "mean_speed_median": float(np.median([s["mean_speed"] for s in late])),
                   "fastest_depth_quartiles": np.quantile(depth, [0.25, 0.5, 0.75]).tolist(),
                   "fastest_from_sphere_quartiles": np.quantile(fs, [0.25, 0.5, 0.75]).tolist(),
                   "fastest_rho_median": float(np.median([s["fast"][0]["rho"] for s in late])),
                   "fastest_share_within_2d_of_surface": float(np.mean(depth < 2 * a.spacing))}
        print(json.dumps(summary), flush=True)
        out["rows"].append({"summary": summary, "steps": steps})
        del sim
    Path(a.json).write_text(json.dumps(out))


if __name__ == "__main__":
    main()
