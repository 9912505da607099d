"""What running the lab's jobs on Ray costs, on one GPU: the same jobs through the embedded worker and
through `RayJobManager` (a local Ray instance with this host's one GPU), in the same run, on the same card.

Part `tables`: the paper's Tables 5–7 (benchmarks/paper_experiments.py: table5_6, table5_off, table7,
34 jobs) posted to POST /experiments, first to the embedded worker, then to Ray with one GPU per job
(so the jobs also run one after another). For each: the wall time from the first POST to the last
job's end, the sum over the jobs of their steps' own time (`wall_ms` of each series row) and the
difference, the overhead: building each Simulation, the queue, the writes, and with Ray the
head's pulls. With Ray the first POST waits for the worker that starts with the head (its start is
reported as "worker ready"), as in a lab that has been up a while. Ray's overhead over the embedded worker's, per job and
relative to the embedded wall time, is the number the goal (≤ 5 %) is about.

Part `sharing`: `--small-jobs` small jobs (the `tiny` sphere of paper_experiments.py, or `--small-scale`)
one after another (embedded; Ray with a whole GPU each) against Ray with `--share` of a GPU each
(1/share of them at once on the card).

    python -m benchmarks.ray_overhead --part tables --device cuda --out archive/results/ray_overhead_h100
    python -m benchmarks.ray_overhead --part sharing --device cuda --out archive/results/ray_overhead_h100
    python -m benchmarks.ray_overhead --part tables --scale tiny --only table5_off --device cpu --out /tmp/ro   # smoke run

Each part writes <part>.json and <part>.md into --out and prints the table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from fastapi.testclient import TestClient

from benchmarks.studies.paper_experiments import LEVELS, SCALES, experiments  # a frozen study's experiment bodies
from server.app import create_app


def table_posts(scene: dict, measure: float, only: str) -> list[tuple[str, dict]]:
    """The paper's Tables 5–7 as POST /experiments bodies: `only` (comma-separated names of paper_experiments.py's
    experiments) over `scene`, each job settled and then `measure` simulated seconds."""
    base = {"scene": scene, "time": scene["settle_time"] + measure}
    return [("experiments", {"base": base, "sweep": sweep, "repeats": 1})
            for name, sweep in experiments(LEVELS).items() if name in only.split(",")]


def wait_finished(client, ids: list[int], timeout: float, what: str = "jobs") -> list[dict]:
    """The jobs `ids` once every one has ended (done, failed or cancelled), polled over REST."""
    deadline = time.monotonic() + timeout
    while True:
        jobs = [client.get(f"/jobs/{i}").json() for i in ids]
        if all(j["status"] in ("done", "failed", "cancelled") for j in jobs):
            return jobs
        if time.monotonic() > deadline:
            raise SystemExit(f"{what}: not done after {timeout:.0f} s: {[j['status'] for j in jobs]}")
        time.sleep(0.2)


def run_mode(mode: str, device: str, posts: list[tuple[str, dict]], timeout: float, ray_options: dict | None = None) -> dict:
    """Post every experiment (or job), wait for all to end; wall time, per-job times, solve time."""
    kw = {} if mode == "embedded" else {"ray_address": "local", "ray_options": ray_options or {}}
    with tempfile.TemporaryDirectory() as data, TestClient(create_app(data, device=device, max_sweep_jobs=64, **kw)) as c:
        # a lab that has been up a while: its worker (started with the head) is ready; how long that took is reported
        ready_s = c.app.state.manager.wait_ready() if mode != "embedded" else 0.0
        t0 = time.time()
        ids = []
        for kind, body in posts:
            r = c.post(f"/{kind}", json=body)
            r.raise_for_status()
            ids += r.json()["jobs"] if kind == "experiments" else [r.json()["id"]]
        jobs = wait_finished(c, ids, timeout, mode)
        t1 = max(j["ended"] for j in jobs)
        per_job = []
        for j in jobs:
            rows = c.get(f"/jobs/{j['id']}/series").json()
            per_job.append({"id": j["id"], "status": j["status"], "steps": len(rows), "started": j["started"] - t0, "ended": j["ended"] - t0, "solve_s": sum(r["wall_ms"] for r in rows) / 1000,
                            "span_s": j["ended"] - j["started"], "ms_per_step_median": (j["summary"] or {}).get("ms_per_step_median")})
    wall = t1 - t0
    solve = sum(p["solve_s"] for p in per_job)
    return {"mode": mode, "worker_ready_s": ready_s, "jobs": len(per_job), "failed": sum(p["status"] != "done" for p in per_job), "wall_s": wall,
            "solve_s": solve, "overhead_s": wall - solve, "overhead_per_job_s": (wall - solve) / len(per_job),
            "steps": sum(p["steps"] for p in per_job), "per_job": per_job}


def _ray_init(gpus: int) -> None:
    import ray

    if ray.is_initialized():
        ray.shutdown()
    ray.init(num_gpus=gpus, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": os.environ.get("PYTHONPATH", "")}})


def _warm_up(device: str, scene: dict) -> None:
    """One short job first, so the Warp kernels are compiled (and cached on disk) before anything is timed."""
    run_mode("embedded", device, [("jobs", {"scene": scene, "steps": 20})], 600)


def table(results: list[dict], base: dict) -> list[str]:
    L = ["| mode | worker ready [s] | jobs | failed | steps | wall [s] | Σ step time [s] | overhead [s] | overhead / job [s] | wall vs embedded |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        rel = (r["wall_s"] - base["wall_s"]) / base["wall_s"]
        L.append(f"| {r['mode']} | {r.get('worker_ready_s', 0.0):.1f} | {r['jobs']} | {r['failed']} | {r['steps']} | {r['wall_s']:.1f} | {r['solve_s']:.1f} | {r['overhead_s']:.1f} | "
                 f"{r['overhead_per_job_s']:.2f} | {100 * rel:+.1f} % |")
    return L


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--part", choices=["tables", "sharing"], required=True)
    ap.add_argument("--device", default="cuda", help="cuda (on Ray each worker takes the GPU Ray assigns it) or cpu")
    ap.add_argument("--scale", choices=sorted(SCALES), default="paper", help="the Tables' scene (paper_experiments.py)")
    ap.add_argument("--measure", type=float, default=1.0, help="simulated seconds after settling")
    ap.add_argument("--only", default="table5_6,table5_off,table7", help="which of paper_experiments.py's experiments")
    ap.add_argument("--small-jobs", type=int, default=8)
    ap.add_argument("--small-scale", choices=sorted(SCALES), default="tiny")
    ap.add_argument("--small-measure", type=float, default=0.5)
    ap.add_argument("--share", type=float, default=0.25, help="the GPU share of a small job on Ray")
    ap.add_argument("--timeout", type=float, default=1500.0)
    ap.add_argument("--out", default="benchmarks/results/ray_overhead")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    gpus = 1 if a.device.startswith("cuda") else 0
    results = []
    if a.part == "tables":
        scene = SCALES[a.scale]
        posts = table_posts(scene, a.measure, a.only)
        _warm_up(a.device, scene)
        results.append(run_mode("embedded", a.device, posts, a.timeout))
        print(json.dumps({k: v for k, v in results[-1].items() if k != "per_job"}), flush=True)
        _ray_init(gpus)
        results.append(run_mode("ray, 1 GPU per job", a.device, posts, a.timeout, {"gpus_per_job": 1.0}))
        print(json.dumps({k: v for k, v in results[-1].items() if k != "per_job"}), flush=True)
        what = f"the paper's Tables 5–7 ({a.only}), scene {json.dumps(scene)}, {a.measure} s measured after settling"
    else:
        scene = SCALES[a.small_scale]
        job = {"scene": scene, "time": scene["settle_time"] + a.small_measure, "checkpoint_interval": 0}
        posts = [("jobs", job)] * a.small_jobs
        _warm_up(a.device, scene)
        results.append(run_mode("embedded, one after another", a.device, posts, a.timeout))
        print(json.dumps({k: v for k, v in results[-1].items() if k != "per_job"}), flush=True)
        _ray_init(gpus)
        results.append(run_mode("ray, 1 GPU each (one after another)", a.device, posts, a.timeout, {"gpus_per_job": 1.0}))
        print(json.dumps({k: v for k, v in results[-1].items() if k != "per_job"}), flush=True)
        results.append(run_mode(f"ray, {a.share:g} GPU each ({int(round(1 / a.share))} at once)", a.device, posts, a.timeout,
                                {"gpus_per_job": 1.0, "small_job_gpus": a.share, "small_job_particles": 10**9}))
        print(json.dumps({k: v for k, v in results[-1].items() if k != "per_job"}), flush=True)
        what = f"{a.small_jobs} jobs of scene {json.dumps(scene)}, {a.small_measure} s measured after settling"
    card = os.popen("nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null").read().strip() or a.device
    lines = [f"# Ray against the embedded worker — {a.part}, {card}", "",
             f"Command: `python -m benchmarks.ray_overhead {' '.join(sys.argv[1:])}`. Jobs: {what}. "
             "Wall: first POST to the last job's end; Σ step time: every series row's `wall_ms`; overhead: the difference "
             "(building the simulations, the queue, the store; with Ray the head's pulls and any worker started for a job). "
             "Worker ready: with Ray, the wait after the head's start until the worker it starts answers (Warp imported, "
             "CUDA initialised), before the first POST, as in a lab that has been up a while. "
             "With several jobs at once Σ step time exceeds the wall time (the steps overlap).", ""] + table(results, results[0])
    (out / f"{a.part}.md").write_text("\n".join(lines) + "\n")
    (out / f"{a.part}.json").write_text(json.dumps(results, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
