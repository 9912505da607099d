"""Fresh processes of `dfsph run` and `dfsph serve` as a user starts them, and the HTTP client that posts a job to a
served one (benchmarks/start.py, benchmarks/size.py).

The client is the standard library's, so that only the server's own packages are needed on the GPU host.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

from .harness import ROOT


def env() -> dict:
    """This environment with the checkout first on PYTHONPATH: the child runs this tree's code."""
    return os.environ | {"PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def dfsph_run(job_file: Path, out: Path, device: str, extra: list[str] = (), timeout_s: float = 600) -> dict:
    """One `dfsph run` process (`extra`: more of its options): its wall time from launch to exit, its JSON line's
    arrival, and its summary."""
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen([sys.executable, "-m", "server.cli", "run", str(job_file), "--device", device, "--out", str(out), "--quiet", *extra],
                             cwd=ROOT, env=env(), stdout=subprocess.PIPE, stderr=err, text=True)
        line = p.stdout.readline()
        t_line = time.perf_counter()
        p.stdout.close()
        code = p.wait(timeout_s)
        t_exit = time.perf_counter()
        if code != 0:
            err.seek(0)
            raise RuntimeError(f"dfsph run exited {code}: {err.read().decode(errors='replace')[-2000:]}")
    summary = json.loads((out / "summary.json").read_text())
    if summary["status"] != "done":
        raise RuntimeError(f"dfsph run ended {summary['status']}: {summary.get('failure')}")
    return {"wall": t_exit - t0, "exit": t_exit - t_line, "line": json.loads(line), "summary": summary}


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def request(url: str, body: dict | None = None) -> dict:
    """GET `url` (or POST `body` as JSON) and return the JSON answer."""
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"} if data else {})
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


def serve(data: Path, port: int, device: str) -> subprocess.Popen:
    """A `dfsph serve` process (no viewer) on `port`, returned once its /health answers."""
    proc = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--data", str(data), "--device", device,
                             "--no-viewer", "--log-level", "warning"], cwd=ROOT, env=env())
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            request(f"http://127.0.0.1:{port}/health")
            return proc
        except (urllib.error.URLError, ConnectionError, OSError):
            if proc.poll() is not None:
                raise RuntimeError(f"dfsph serve exited {proc.returncode}") from None
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError("dfsph serve did not come up")


def post_to_done(base: str, job: dict, poll_s: float) -> tuple[float, dict]:
    """POST `job` to the server at `base` and poll it to its end: (seconds from the POST to done, the job)."""
    t0 = time.perf_counter()
    job_id = request(f"{base}/jobs", job)["id"]
    while (j := request(f"{base}/jobs/{job_id}"))["status"] in ("queued", "running"):
        time.sleep(poll_s)
    wall = time.perf_counter() - t0
    if j["status"] != "done":
        raise RuntimeError(f"job {job_id} ended {j['status']}: {j.get('failure_reason')}")
    return wall, j
