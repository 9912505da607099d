"""How often `ImmersedSphere.keep_fluid_out` puts fluid back out of the sphere, what that does to F_y, and which particles.

Settles the scene (as `warmstart.py` does), then runs each row from that state and prints one JSON line per row: the
put-backs during the settling and the run, mean and std of F_y / ρ0gV over the last `steps − discard` steps, and the
three fluid particles nearest the sphere's centre at the end (distance outside the floor in spacings, angle from the top).
`--floor f` moves the floor the particles are put back to from the sphere's particles to R − f·d (an experiment on the
kept-out radius, `SolidInfo.shell_radius`; the sphere's particles stay where they are).

    python benchmarks/sphere_putbacks.py --device cpu --spacing 0.1 --box 1.6 1.6 1.6 --height 1.4 --radius 0.4 --settle 1.5 \
        [--floor 0.25] [--scene '{"keep_fluid_out": false}'] '{"warm_start": "off"}'
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from sphere_setup import GOAL_THRESHOLDS, add_scene_args, continued, scene_from, settled

from solver import JobSpec


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("rows", nargs="+", help="SolverParams JSON per configuration (η = 0.01 %%, η^v = 0.1 %% unless given)")
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--discard", type=int, default=50)
    ap.add_argument("--floor", type=float, default=None, help="put fluid back out to R − floor·d instead of to the sphere's particles")
    add_scene_args(ap)
    a = ap.parse_args()
    spec = JobSpec(scene=scene_from(a), params={"warm_start": "off"})

    def adjust(sim):
        if a.floor is not None:
            sim.solids[1].shell_radius = sim.solids[1].radius - a.floor * a.spacing

    ckpt, prep = settled(spec, a.device, a.settle + a.free_after, adjust)
    for row in a.rows:
        params = GOAL_THRESHOLDS | json.loads(row)
        sim = continued(spec, ckpt, params, a.device)
        adjust(sim)
        recs = [sim.step() for _ in range(a.steps)]
        sphere = sim.solids[1]
        fy = np.array([r.forces["sphere"][1] for r in recs[a.discard:]]) / sphere.buoyancy
        s = sim.snapshot()
        rel = s["x"] - np.asarray(sphere.center)
        dist = np.linalg.norm(rel, axis=1)
        near = np.argsort(dist)[:3]
        print(json.dumps({"params": params, "floor_below_R_d": a.floor, "returned_settling": prep["returned"],
                          "returned_run": recs[-1].returned - prep["returned"], "steps": a.steps,
                          "fy_mean_over_buoyancy": round(float(fy.mean()), 4), "fy_std_over_buoyancy": round(float(fy.std()), 4),
                          "nearest": [{"id": int(s["id"][i]), "outside_floor_d": round(float((dist[i] - sphere.shell_radius) / a.spacing), 3),
                                       "deg_from_top": round(float(np.degrees(np.arccos(rel[i, 1] / dist[i]))), 1)} for i in near]}),
              flush=True)


if __name__ == "__main__":
    main()
