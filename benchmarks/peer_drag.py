"""Air drag side by side: SPlisHSPlasH's DragTest.json (a 1 m cube of water dropped in the open, Gissler et al. 2017's drag
with k = 10), run by the lab from the file (`dfsph run` translates it) and by SPlisHSPlasH 2.19 itself, each with the drag
and without it (dragMethod 0), at the file's radius and a fixed Δt:

    python -m benchmarks.peer_drag --pss-python VENV/bin/python [--scenes VENV/bin/data/Scenes] [--steps 500] [--every 50]
        [--dt 0.001] [--radius 0.025]
    python -m benchmarks.peer_drag --pss-python VENV/bin/python --probe

`--probe`: one step of the block (r = 0.05) moving down at 2 m/s in zero gravity, Δt = 10⁻³ s: the drag acceleration
on the particles of its lower face by their neighbour count (7 at its corners, 11 along its edges, 17 inside), in
SPlisHSPlasH (its non-pressure acceleration) and in the lab (Δv/Δt, its pressure solves idle).

SPlisHSPlasH runs it twice with drag: as shipped (the block 3 m above the origin) and moved 6 m down (3 m below it), the
same fall. Its wheel's neighbour loop fills the last group of eight neighbours with positions at the origin, which enter
the model's occlusion as neighbours; above the origin they sit upstream of a falling particle and hide it from the air,
below it they do not (docs/splishsplash.md). Every `--every` steps, from the positions relative to the block's start: how
far the blob's mean and its front (its lowest 1 % of particles, the face that meets the air) have fallen short of the run
without drag [m]; and each step's solver iterations. The lab's open domain is grown downwards to hold the fall
(SPlisHSPlasH's has no bounds). Rows go to benchmarks/results/peer/drag-<commit>.jsonl, the table to stdout.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .peer_splishsplash import PeerRows, marks, parse, parser, run_lab, run_splishsplash, window_iterations, worker_env

SHIFT = -6.0  # the moved run's translation, on top of the file's [m]


def scene_file(scenes: str, radius: float, dt: float, drag: bool, shift: float = 0.0) -> dict:
    data = json.loads((Path(scenes) / "DragTest.json").read_text())
    data["Configuration"].update(particleRadius=radius, timeStepSize=dt, cflMethod=0)
    data["FluidBlocks"][0]["translation"][1] += shift
    if not drag:
        data["Materials"][0]["dragMethod"] = 0
    return data


def measures(x: np.ndarray, shift: float = 0.0) -> dict:
    y = np.sort(x[:, 1] - shift)
    return {"mean": float(y.mean()), "front": float(y[: max(1, len(y) // 100)].mean())}


def lab(data: dict, scenes: str, steps: int, every: int) -> tuple[dict, dict]:
    from solver.config import JobSpec
    from solver.simulation import Simulation
    from solver.splishsplash import job_with_translated_scene

    job = job_with_translated_scene(data, scenes)
    fall = 0.5 * 9.81 * (steps * data["Configuration"]["timeStepSize"]) ** 2
    job["scene"]["container"]["lo"][1] -= fall + 0.5  # room for the whole fall: nothing leaves the domain
    job["steps"] = steps
    return run_lab(Simulation(JobSpec.model_validate(job), device="cpu"), steps, every)


PROBE_RADIUS, PROBE_DT, PROBE_SPEED = 0.05, 1e-3, 2.0


def probe_scene(scenes: str, shift: float) -> dict:
    data = scene_file(scenes, PROBE_RADIUS, PROBE_DT, True, shift)
    data["Configuration"]["gravitation"] = [0.0, 0.0, 0.0]
    data["FluidBlocks"][0]["initialVelocity"] = [0.0, -PROBE_SPEED, 0.0]
    return data


def face_drag(x: np.ndarray, a_y: np.ndarray, counts: np.ndarray | None = None) -> dict[int, float]:
    """The mean drag acceleration [m/s²] on the lower face's particles, by their fluid neighbour count."""
    d = 2.0 * PROBE_RADIUS
    face = np.nonzero(x[:, 1] < x[:, 1].min() + 0.5 * d)[0]
    if counts is None:
        r = np.linalg.norm(x[face][:, None, :] - x[None, :, :], axis=2)
        counts = ((r < 2.0 * d * (1.0 - 1e-6)) & (r > 0.0)).sum(1)
    else:
        counts = counts[face]
    return {int(n): float(a_y[face][counts == n].mean()) for n in sorted(set(counts.tolist()))}


def probe(args) -> int:
    from solver.config import JobSpec
    from solver.simulation import Simulation
    from solver.splishsplash import job_with_translated_scene

    out = {}
    job = job_with_translated_scene(probe_scene(args.scenes, 0.0), args.scenes)
    job["params"].update(divergence_solver=False, warm_start="off", min_density_iterations=0, density_threshold=0.5)
    job["steps"] = 1
    sim = Simulation(JobSpec.model_validate(job), device="cpu")
    before = sim.snapshot()
    sim.step()
    after = sim.snapshot()
    x0, v1 = before["x"][np.argsort(before["id"])], after["v"][np.argsort(after["id"])]
    out["lab"] = face_drag(x0.astype(np.float64), (v1[:, 1] + PROBE_SPEED) / PROBE_DT)
    worker = Path(__file__).with_name("peer_drag_worker.py")
    for name, shift in (("splishsplash_below", SHIFT), ("splishsplash_shipped", 0.0)):
        with tempfile.TemporaryDirectory() as tmp:
            scene, npz = os.path.join(tmp, "DragTest.json"), os.path.join(tmp, "probe.npz")
            Path(scene).write_text(json.dumps(probe_scene(args.scenes, shift)))
            subprocess.run([args.pss_python, str(worker), scene, npz], check=True, env=worker_env(threads=1), capture_output=True,
                           timeout=600)
            z = np.load(npz)
            out[name] = face_drag(z["x"], z["a"][:, 1], z["neighbors"])
    rows = PeerRows("peer_drag", "drag-probe", f"r={PROBE_RADIUS:g}")
    table = ["| neighbours | lab [m/s²] | SPlisHSPlasH, below the origin | SPlisHSPlasH, as shipped (3 m above it) |", "|---|---|---|---|"]
    for n in out["lab"]:
        for name, by_count in out.items():
            if n in by_count:
                rows.add(f"peer.drag_probe_{name}.face_drag_n{n}", by_count[n], "m/s^2")
        table.append(f"| {n} | " + " | ".join(f"{out[k].get(n, float('nan')):.5g}" for k in out) + " |")
    return rows.write(table)


def main(argv=None) -> int:
    ap = parser("peer_drag", __doc__, every=50)
    ap.add_argument("--scenes", default="/work/pssvenv/bin/data/Scenes", help="the folder holding DragTest.json")
    ap.add_argument("--dt", type=float, default=0.001)
    ap.add_argument("--radius", type=float, default=0.025)
    ap.add_argument("--probe", action="store_true", help="one step's drag on the lower face, by neighbour count (above)")
    args = parse(ap, argv)
    if args.probe:
        return probe(args)
    cases = {"lab": ("lab", True, 0.0), "lab_free": ("lab", False, 0.0), "splishsplash_below": ("splishsplash", True, SHIFT),
             "splishsplash_shipped": ("splishsplash", True, 0.0), "splishsplash_free": ("splishsplash", False, 0.0)}
    results = {}
    for name, (peer, drag, shift) in cases.items():
        data = scene_file(args.scenes, args.radius, args.dt, drag, shift)
        results[name] = (lab(data, args.scenes, args.steps, args.every) if peer == "lab"
                         else run_splishsplash(args.pss_python, data, args.steps, args.every))
    rows = PeerRows("peer_drag", "drag", f"r={args.radius:g}")
    table = ["| t [s] | mean fallen short [mm]: lab / SPlisHSPlasH below the origin / as shipped | front fallen short [mm] "
             "| density it. (mean of the window): lab / SPlisHSPlasH below | divergence it. |", "|---|---|---|---|---|"]
    for k in marks(args.steps, args.every):
        t = round(k * args.dt, 4)
        per = {}
        for name in ("lab", "splishsplash_below", "splishsplash_shipped"):
            peer, _, shift = cases[name]
            (snaps, its), (free, _) = results[name], results[f"{peer}_free"]
            a, b = measures(snaps[k], shift), measures(free[k])
            m = {"mean_short": a["mean"] - b["mean"], "front_short": a["front"] - b["front"]} | window_iterations(its, k, args.every)
            per[name] = m
            for key, v in m.items():
                rows.add(f"peer.drag_{name}.{key}_t{t:g}", v, "1" if "iterations" in key else "m")
        three = [per[n] for n in ("lab", "splishsplash_below", "splishsplash_shipped")]
        cells = [" / ".join(f"{1e3 * m[key]:.2f}" for m in three) for key in ("mean_short", "front_short")]
        cells += [" / ".join(f"{m[key]:.1f}" for m in three[:2]) for key in ("density_iterations", "divergence_iterations")]
        table.append(f"| {t:g} | " + " | ".join(cells) + " |")
    return rows.write(table)


if __name__ == "__main__":
    sys.exit(main())
