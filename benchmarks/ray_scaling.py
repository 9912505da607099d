"""Experiments over 1, 2, 4 and 8 GPUs of one host through `dfsph serve --ray`: wall time, scaling efficiency, each
GPU's utilisation over the run, and the overhead per job.

For each GPU count N a Ray head of the first N GPUs is started (`ray start --head --num-gpus N`, with
CUDA_VISIBLE_DEVICES showing it those) and the lab joined to it as a user joins one (`dfsph serve --ray auto
--no-viewer`, a subprocess), warmed up with N short jobs at
once (so N workers are up and their kernels compiled, as in a lab that has been up a while), and given the jobs over
REST: the paper's Tables 5–7 (34 jobs, `POST /experiments`, benchmarks/studies/paper_experiments.py) and the Pareto
sweep (the `pareto` suite's 32 cases, one `POST /jobs` each). Wall: the first POST to the last job's end.

- efficiency(N) = wall(1) / (N · wall(N)), the goal being ≥ 90 % at 8 GPUs;
- Σ step time: every series row's `wall_ms`; overhead per job: (N · wall − Σ step time) / jobs, the GPU-seconds a
  job holds a worker outside its steps (set-up, the queue, the head's pulls) and any GPU left idle;
- utilisation: `nvidia-smi` sampled every `--sample-ms` over the run, mean per GPU (absent on the CPU).

    python -m benchmarks.ray_scaling --gpus 1,2,4,8 --device cuda --out $OUT/scaling
    python -m benchmarks.ray_scaling --gpus 1,2 --device cpu --scale tiny --parts tables --only table5_off --out /tmp/rs  # smoke run

On the CPU the lab's Ray workers take one CPU each (no GPUs): N is then the number of CPUs the Ray head is given,
which is what the smoke run scales over. `ray stop --force` ends each head, and with it any Ray on the host.
Each run writes scaling.json and scaling.md into --out and prints the table.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

from benchmarks.ray_overhead import table_posts, wait_finished
from benchmarks.studies.paper_experiments import SCALES
from benchmarks.suites import PARETO

SPHERE_MEASURE_S = 0.3  # the pareto sphere cases: simulated seconds after settling (the dam break keeps its t_end)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pareto_jobs(scale: str) -> list[dict]:
    """The pareto suite's cases as job specs: the sphere settled then 0.3 s measured, the dam break to its t_end."""
    size = "small" if scale != "paper" else "paper"
    jobs = []
    for case in PARETO:
        spec = case.at(size)
        settings = spec.pop("settings")
        scene = spec["scene"]
        if case.measure == "sphere_force":
            t = float(scene.get("settle_time", 0.0)) + SPHERE_MEASURE_S
        else:
            t = float(settings.get("t_end", 0.4))
        jobs.append({k: v for k, v in spec.items() if v} | {"scene": scene, "time": t, "checkpoint_interval": 0})
    return jobs


class Lab:
    """A Ray head of `n` GPUs (`ray start`; on the CPU, of `n` CPUs), and `dfsph serve --ray` joined to it."""

    def __init__(self, n: int, device: str, data: str, log: Path):
        root = Path(__file__).resolve().parents[1]
        env = os.environ.copy()
        env["PYTHONPATH"] = os.pathsep.join([str(root)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
        env["RAY_USAGE_STATS_ENABLED"] = "0"
        gpu = device.startswith("cuda")
        if gpu:
            env["CUDA_VISIBLE_DEVICES"] = ",".join(str(i) for i in range(n))
        self.ray_port, self.port, self.env = free_port(), free_port(), env
        resources = ["--num-gpus", str(n), "--num-cpus", str(os.cpu_count())] if gpu else ["--num-gpus", "0", "--num-cpus", str(n)]
        subprocess.run([sys.executable, "-m", "ray.scripts.scripts", "start", "--head", "--port", str(self.ray_port),
                        "--include-dashboard", "false", *resources], env=env, check=True, capture_output=True)
        # "auto": the cluster this host runs (the head just started), at whichever address Ray gave its node
        cmd = [sys.executable, "-m", "server.cli", "serve", "--ray", "auto", "--no-viewer",
               "--port", str(self.port), "--data", data, "--device", "cuda" if gpu else "cpu", "--log-level", "warning"]
        self.log = open(log, "w")
        self.proc = subprocess.Popen(cmd, env=env, stdout=self.log, stderr=subprocess.STDOUT, cwd=root)
        self.client = httpx.Client(base_url=f"http://127.0.0.1:{self.port}", timeout=60)

    def wait_healthy(self, timeout: float = 180.0) -> float:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if self.proc.poll() is not None:
                raise SystemExit(f"dfsph serve exited with {self.proc.returncode}: see {self.log.name}")
            try:
                if self.client.get("/health").status_code == 200:
                    return time.monotonic() - t0
            except httpx.HTTPError:
                pass
            time.sleep(0.5)
        raise SystemExit(f"dfsph serve not healthy after {timeout:.0f} s: see {self.log.name}")

    def post(self, kind: str, body: dict) -> list[int]:
        r = self.client.post(f"/{kind}", json=body)
        if r.status_code >= 300:
            raise SystemExit(f"POST /{kind}: {r.status_code} {r.text}")
        return r.json()["jobs"] if kind == "experiments" else [r.json()["id"]]

    def stop(self) -> None:
        self.client.close()
        self.proc.send_signal(signal.SIGINT)  # a graceful stop: the head ends its workers
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.log.close()
        subprocess.run([sys.executable, "-m", "ray.scripts.scripts", "stop", "--force"], env=self.env, capture_output=True)


class GpuSampler(threading.Thread):
    """`nvidia-smi` utilisation of every visible GPU every `ms` milliseconds, with the host's clock."""

    def __init__(self, ms: int):
        super().__init__(daemon=True)
        self.ms, self.samples, self._done = ms, [], threading.Event()

    def run(self) -> None:
        while not self._done.is_set():
            out = subprocess.run(["nvidia-smi", "--query-gpu=index,utilization.gpu", "--format=csv,noheader,nounits"],
                                 capture_output=True, text=True).stdout
            now = time.time()
            for line in out.strip().splitlines():
                index, util = (int(v) for v in line.split(","))
                self.samples.append((now, index, util))
            self._done.wait(self.ms / 1000)

    def stop(self) -> None:
        self._done.set()
        self.join(timeout=5)

    def mean_by_gpu(self, t0: float, t1: float, n: int) -> list[float]:
        return [round(sum(u for t, i, u in self.samples if i == g and t0 <= t <= t1) /
                      max(1, sum(1 for t, i, _ in self.samples if i == g and t0 <= t <= t1)), 1) for g in range(n)]


def run_n(n: int, args, posts: list[tuple[str, dict]], warm_job: dict) -> dict:
    with tempfile.TemporaryDirectory() as data:
        lab = Lab(n, args.device, data, Path(args.out) / f"serve-{n}.log")
        try:
            start_s = lab.wait_healthy()
            warm = [i for _ in range(n) for i in lab.post("jobs", warm_job)]  # N at once: N workers start and compile
            wait_finished(lab.client, warm, args.timeout)
            sampler = GpuSampler(args.sample_ms) if args.device.startswith("cuda") else None
            if sampler:
                sampler.start()
            t0 = time.time()
            ids = [i for kind, body in posts for i in lab.post(kind, body)]
            jobs = wait_finished(lab.client, ids, args.timeout)
            t1 = max(j["ended"] for j in jobs)
            if sampler:
                sampler.stop()
            solve = sum(sum(r["wall_ms"] for r in lab.client.get(f"/jobs/{j['id']}/series").json()) / 1000 for j in jobs)
        finally:
            lab.stop()
    wall = t1 - t0
    return {"gpus": n, "lab_start_s": start_s, "jobs": len(jobs), "failed": sum(j["status"] != "done" for j in jobs),
            "wall_s": wall, "solve_s": solve, "overhead_per_job_s": (n * wall - solve) / len(jobs),
            "utilisation_percent": sampler.mean_by_gpu(t0, t1, n) if sampler else None}


def table(results: list[dict]) -> list[str]:
    base = results[0]
    L = ["| GPUs | jobs | failed | wall [s] | speed-up | efficiency | Σ step time [s] | overhead / job [s] | utilisation per GPU [%] |",
         "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        speedup = base["wall_s"] * base["gpus"] / r["wall_s"]
        util = " / ".join(f"{u:.0f}" for u in r["utilisation_percent"]) if r["utilisation_percent"] else "—"
        L.append(f"| {r['gpus']} | {r['jobs']} | {r['failed']} | {r['wall_s']:.1f} | {speedup:.2f}× | {100 * speedup / r['gpus']:.0f} % | "
                 f"{r['solve_s']:.1f} | {r['overhead_per_job_s']:.2f} | {util} |")
    return L


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--gpus", default="1,2,4,8", help="GPU counts, the first the baseline")
    ap.add_argument("--device", default="cuda", help="cuda or cpu")
    ap.add_argument("--scale", choices=sorted(SCALES), default="paper", help="the Tables' scene; any but paper: the pareto cases' small size")
    ap.add_argument("--measure", type=float, default=0.3, help="simulated seconds after settling, Tables 5–7")
    ap.add_argument("--parts", default="tables,pareto")
    ap.add_argument("--only", default="table5_6,table5_off,table7", help="which of paper_experiments.py's experiments")
    ap.add_argument("--sample-ms", type=int, default=500)
    ap.add_argument("--timeout", type=float, default=3600.0)
    ap.add_argument("--out", default="benchmarks/results/ray_scaling")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    scene = SCALES[a.scale]
    posts: list[tuple[str, dict]] = []
    if "tables" in a.parts:
        posts += table_posts(scene, a.measure, a.only)
    if "pareto" in a.parts:
        posts += [("jobs", spec) for spec in pareto_jobs(a.scale)]
    warm_job = {"scene": SCALES["tiny"], "steps": 20, "checkpoint_interval": 0}
    results = []
    for n in (int(v) for v in a.gpus.split(",")):
        results.append(run_n(n, a, posts, warm_job))
        print(json.dumps(results[-1]), flush=True)
    card = os.popen("nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null").read().strip().splitlines()
    where = f"{card[0]} ×{len(card)} on the host" if card else a.device
    lines = [f"# Experiments over several GPUs through `dfsph serve --ray` — {where}", "",
             f"Command: `python -m benchmarks.ray_scaling {' '.join(sys.argv[1:])}`. Jobs: {a.parts} ({a.only} at {json.dumps(scene)}, "
             f"{a.measure} s measured after settling; the pareto suite's cases). Wall: the first POST to the last job's end; "
             "efficiency: wall(first) · GPUs(first) / (wall · GPUs); overhead per job: (GPUs · wall − Σ step time) / jobs.", ""] + table(results)
    (out / "scaling.md").write_text("\n".join(lines) + "\n")
    (out / "scaling.json").write_text(json.dumps(results, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
