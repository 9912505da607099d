"""The store's cost per series row and the latency of polling a long series with 20 clients (CPU is enough).

1. A real job (the tests' 125-particle hydrostatic tank, `--real-steps` steps) runs in-process through
   the worker; its rows are what the server stores (metrics, phase times, live parameters).
2. Series of 10 k and 100 k rows are built from those rows (step and time renumbered, every timing
   and error multiplied by 1 + 1e-3·N(0,1) so no two rows repeat) and written the way the worker
   writes them (batches of `--batch` rows), into the current store and into the layout the store had
   before (one JSON text row per step), for bytes per row.
3. `dfsph serve` runs on the filled data directory; 20 threads poll it at once: the last 10 rows with
   `?since=` (a live plot), then the whole series (a client that reloads everything), then a CSV export.

Prints `name value unit` lines (and writes them to `--out`):

    python benchmarks/server_storage.py --out benchmarks/results/lab/server_storage_cpu.txt
"""

from __future__ import annotations

import argparse
import json
import os
import random
import socket
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from server.store import Store  # noqa: E402

NOISY = ("ms_", "wall_ms", "density_error", "divergence_error", "max_speed")


def real_rows(steps: int) -> list[dict]:
    from server.jobs import JobManager
    from solver import JobSpec
    from tests.server_util import tiny

    with tempfile.TemporaryDirectory(prefix="dfsph-rows-") as d:
        store = Store(d)
        m = JobManager(store, device="cpu")
        jid = m.submit(JobSpec.model_validate(tiny(steps)), checkpoint_interval=0)
        m.start()
        while store.get_job(jid)["status"] in ("queued", "running"):
            time.sleep(0.1)
        m.stop()
        rows = store.series(jid)
        size = store_bytes(store.path)
        store.close()
    return rows, size


def synth(base: list[dict], n: int, seed: int = 16) -> list[dict]:
    rng = random.Random(seed)
    dt = base[0]["dt"]
    out = []
    for k in range(n):
        r = dict(base[k % len(base)])
        r["step"], r["time"] = k + 1, (k + 1) * dt
        for key, v in r.items():
            if isinstance(v, float) and key.startswith(NOISY):
                r[key] = v * (1 + 1e-3 * rng.gauss(0, 1))
        out.append(r)
    return out


def store_bytes(path: Path) -> int:
    db = sqlite3.connect(path)
    try:
        return db.execute("PRAGMA page_count").fetchone()[0] * db.execute("PRAGMA page_size").fetchone()[0]
    finally:
        db.close()


def fill(data: Path, rows: list[dict], batch: int) -> int:
    """A finished job holding `rows`, written in worker-sized batches; returns its id."""
    store = Store(data)
    jid = store.add_job({"scene": {"kind": "hydrostatic"}, "params": {}, "steps": len(rows)}, len(rows), 0, 0, status="done")
    for i in range(0, len(rows), batch):
        store.add_series(jid, rows[i:i + batch], step=rows[min(i + batch, len(rows)) - 1]["step"])
    store.close()
    return jid


def legacy_bytes(rows: list[dict], batch: int) -> int:
    """The layout before chunks: one JSON text per step, WITHOUT ROWID keyed by (job, step)."""
    with tempfile.TemporaryDirectory() as d:
        db = sqlite3.connect(Path(d) / "old.sqlite3", isolation_level=None)
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("CREATE TABLE series (job_id INTEGER NOT NULL, step INTEGER NOT NULL, row TEXT NOT NULL, "
                   "PRIMARY KEY (job_id, step)) WITHOUT ROWID")
        for i in range(0, len(rows), batch):
            db.execute("BEGIN")
            db.executemany("INSERT INTO series VALUES (1,?,?)", [(r["step"], json.dumps(r)) for r in rows[i:i + batch]])
            db.execute("COMMIT")
        db.close()
        return store_bytes(Path(d) / "old.sqlite3")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def serve(data: Path, port: int) -> subprocess.Popen:
    env = os.environ | {"PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--data", str(data),
                             "--device", "cpu", "--no-viewer", "--log-level", "warning"], cwd=ROOT, env=env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/health", timeout=2).status_code == 200:
                return proc
        except httpx.TransportError:
            time.sleep(0.2)
    proc.kill()
    raise SystemExit("server did not come up")


def poll(base: str, path: str, params: dict, clients: int, rounds: int) -> list[float]:
    """`clients` threads each GET the path `rounds` times at once; every request's seconds."""
    times: list[float] = []
    lock = threading.Lock()
    start = threading.Barrier(clients)

    def client():
        with httpx.Client(base_url=base, timeout=600) as c:
            start.wait()
            for _ in range(rounds):
                t0 = time.perf_counter()
                r = c.get(path, params=params)
                r.raise_for_status()
                _ = r.content
                with lock:
                    times.append(time.perf_counter() - t0)

    threads = [threading.Thread(target=client) for _ in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return times


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--real-steps", type=int, default=300)
    p.add_argument("--sizes", default="10000,100000")
    p.add_argument("--batch", type=int, default=80, help="rows per write (the worker flushes every 0.25 s)")
    p.add_argument("--clients", type=int, default=20)
    p.add_argument("--rounds", type=int, default=20, help="incremental polls per client")
    p.add_argument("--full-rounds", type=int, default=1, help="whole-series polls per client")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)

    lines: list[str] = []

    def say(name: str, value: float, unit: str) -> None:
        lines.append(f"{name} {value:.4g} {unit}")
        print(lines[-1], flush=True)

    base_rows, real_size = real_rows(args.real_steps)
    say("row_json_bytes", statistics.mean(len(json.dumps(r)) for r in base_rows), "B")
    say("columns_per_row", len(base_rows[0]), "count")
    say(f"store_bytes_per_row_real_job_{args.real_steps}", real_size / args.real_steps, "B")
    for n in (int(s) for s in args.sizes.split(",")):
        rows = synth(base_rows, n)
        with tempfile.TemporaryDirectory(prefix="dfsph-store-") as d:
            data = Path(d)
            empty = store_bytes(Store(data).path)
            t0 = time.perf_counter()
            jid = fill(data, rows, args.batch)
            say(f"write_{n}_rows", (time.perf_counter() - t0) * 1e6 / n, "us_per_row")
            say(f"store_bytes_per_row_{n}", (store_bytes(data / "lab.sqlite3") - empty) / n, "B")
            say(f"legacy_bytes_per_row_{n}", legacy_bytes(rows, args.batch) / n, "B")
            port = free_port()
            server = serve(data, port)
            base = f"http://127.0.0.1:{port}"
            try:
                inc = poll(base, f"/jobs/{jid}/series", {"since": n - 10}, args.clients, args.rounds)
                say(f"poll_since_{n}_rows_{args.clients}_clients_median", statistics.median(inc) * 1000, "ms")
                say(f"poll_since_{n}_rows_{args.clients}_clients_p95", statistics.quantiles(inc, n=20)[-1] * 1000, "ms")
                full = poll(base, f"/jobs/{jid}/series", {}, args.clients, args.full_rounds)
                say(f"poll_full_{n}_rows_{args.clients}_clients_median", statistics.median(full), "s")
                t0 = time.perf_counter()
                csv = httpx.get(f"{base}/jobs/{jid}/export", params={"format": "csv"}, timeout=600)
                csv.raise_for_status()
                say(f"export_csv_{n}_rows", time.perf_counter() - t0, "s")
            finally:
                server.terminate()
                server.wait(30)
    if args.out:
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
