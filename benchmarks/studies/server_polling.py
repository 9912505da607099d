"""Worker step time with N clients polling a job's series at 10 Hz, against none (run on the GPU machine).

Starts `dfsph serve` on a free loopback port with a fresh data directory, then runs the same job three
times: with no client, with N polling clients, and with none again (so drift of the card shows up).
Each client polls `GET /jobs/{id}/series?from_step=<next>` at the given rate, as a dashboard does.
The per-step numbers come from the job's own series: `wall_ms` (the worker's wall time around
`sim.step()`, which is what client load could slow down) and `ms_total` (device time of the phases).
Medians over the steps after a warm-up.

    python benchmarks/server_polling.py --device cuda --preset dam_break_288k --steps 1500
    # writes benchmarks/results/server_polling.{json,md}
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
from common import card

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(data: str, port: int, device: str) -> subprocess.Popen:
    env = os.environ | {"PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--data", data,
                             "--device", device, "--log-level", "warning"], cwd=ROOT, env=env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/health", timeout=2).status_code == 200:
                return proc
        except httpx.TransportError:
            time.sleep(0.2)
    proc.kill()
    raise SystemExit("server did not come up")


def poller(base: str, job_id: int, hz: float, stop: threading.Event, counts: list):
    """One client: poll the new rows of the series at `hz`, like a live plot."""
    nxt, n = 0, 0
    with httpx.Client(base_url=base, timeout=10) as c:
        while not stop.is_set():
            t0 = time.monotonic()
            rows = c.get(f"/jobs/{job_id}/series", params={"from_step": nxt}).json()
            if rows:
                nxt = rows[-1]["step"] + 1
            n += 1
            stop.wait(max(0.0, 1.0 / hz - (time.monotonic() - t0)))
    counts.append(n)


def run_phase(base: str, spec: dict, clients: int, hz: float, warmup: int) -> dict:
    c = httpx.Client(base_url=base, timeout=30)
    job_id = c.post("/jobs", json=spec).json()["id"]
    while c.get(f"/jobs/{job_id}").json()["status"] == "queued":
        time.sleep(0.05)
    stop, counts = threading.Event(), []
    threads = [threading.Thread(target=poller, args=(base, job_id, hz, stop, counts)) for _ in range(clients)]
    for t in threads:
        t.start()
    while (j := c.get(f"/jobs/{job_id}").json())["status"] in ("running", "queued"):
        time.sleep(0.2)
    stop.set()
    for t in threads:
        t.join()
    if j["status"] != "done":
        raise SystemExit(f"job {job_id} ended {j['status']}: {j.get('failure')}")
    rows = [r for r in c.get(f"/jobs/{job_id}/series").json() if r["step"] > warmup]
    return {"job": job_id, "clients": clients, "polls": sum(counts), "steps": len(rows),
            "wall_ms_median": statistics.median(r["wall_ms"] for r in rows),
            "device_ms_median": statistics.median(r["ms_total"] for r in rows)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda")
    p.add_argument("--preset", default="dam_break_288k", help="scene preset (see `dfsph scenes`)")
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--warmup", type=int, default=100, help="steps left out of the medians")
    p.add_argument("--clients", type=int, default=5)
    p.add_argument("--hz", type=float, default=10.0)
    p.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "server_polling"))
    args = p.parse_args(argv)

    from solver.config import PRESETS

    spec = {"scene": dict(PRESETS[args.preset]), "steps": args.steps, "checkpoint_interval": 0}
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory(prefix="dfsph-bench-") as data:
        server = start_server(data, port, args.device)
        try:
            health = httpx.get(f"{base}/health").json()
            phases = [run_phase(base, spec, n, args.hz, args.warmup) for n in (0, args.clients, 0)]
        finally:
            server.terminate()
            server.wait(30)
    quiet = statistics.mean([phases[0]["wall_ms_median"], phases[2]["wall_ms_median"]])
    busy = phases[1]["wall_ms_median"]
    result = {"command": " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])]),
              "device": health["device"], "gpu": card(args.device) if args.device.startswith("cuda") else None, "preset": args.preset, "steps": args.steps, "hz": args.hz,
              "phases": phases, "slowdown": busy / quiet - 1.0, "within_10_percent": busy <= 1.10 * quiet}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(result, indent=2))
    lines = [f"# Worker step time with {args.clients} clients polling at {args.hz:g} Hz", "",
             f"`{result['command']}` on {result['gpu'] or result['device']}, preset `{args.preset}`, {args.steps} steps "
             f"(first {args.warmup} left out)", "",
             "| run | clients | polls | wall ms/step (median) | device ms/step (median) |", "|---|---|---|---|---|"]
    for k, ph in enumerate(phases):
        lines.append(f"| {k + 1} | {ph['clients']} | {ph['polls']} | {ph['wall_ms_median']:.3f} | {ph['device_ms_median']:.3f} |")
    lines += ["", f"Slowdown with clients vs the mean of the quiet runs: {100 * result['slowdown']:+.1f} % "
              f"({'within' if result['within_10_percent'] else 'NOT within'} 10 %)."]
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0 if result["within_10_percent"] else 1


if __name__ == "__main__":
    sys.exit(main())
