"""The lab's costs, on public calls of `server/`: the worker's step under clients polling the REST API, and under viewers.

- `server_polling`: `dfsph serve` started as its own process on a free loopback port with a fresh data folder; the same
  job three times (no client, N clients polling its series at `hz`, no client again, so that the card's drift shows);
  the per-step figures are the job's own series (`wall_ms`: the worker's wall time around a step, which client load
  could slow down). Medians over the steps after a warm-up.
- `viewer_clients`: a `Viewer` in this process, the step exactly as the worker does it (`sim.step()` then the viewer's
  `step_done`), with 0, 1, … websocket clients speaking viser's protocol (they receive every frame and draw nothing, so
  only the server's cost is measured), alternated `repeats` times.
"""

from __future__ import annotations

import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from solver import JobSpec, Simulation

from .harness import ROOT
from .measures import Context, Metric


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def serve(root: Path, data: Path, port: int, device: str = "cpu") -> subprocess.Popen:
    """`dfsph serve` of the checkout at `root` (this one, or an older one measured beside it), once /health answers."""
    import httpx

    env = os.environ | {"PYTHONPATH": str(root) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--data", str(data), "--device", device,
                             "--no-viewer", "--log-level", "warning"], cwd=root, env=env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            if httpx.get(f"http://127.0.0.1:{port}/health", timeout=2).status_code == 200:
                return proc
        except httpx.TransportError:
            time.sleep(0.2)
    proc.kill()
    raise RuntimeError("dfsph serve did not come up")


def _poller(base: str, job_id: int, hz: float, stop: threading.Event, counts: list):
    import httpx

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


def _job(base: str, spec: dict, clients: int, hz: float, warmup: int) -> dict:
    import httpx

    c = httpx.Client(base_url=base, timeout=30)
    job_id = c.post("/jobs", json=spec).json()["id"]
    stop, counts = threading.Event(), []
    threads = [threading.Thread(target=_poller, args=(base, job_id, hz, stop, counts)) for _ in range(clients)]
    for t in threads:
        t.start()
    while (j := c.get(f"/jobs/{job_id}").json())["status"] in ("running", "queued"):
        time.sleep(0.1)
    stop.set()
    for t in threads:
        t.join()
    if j["status"] != "done":
        raise RuntimeError(f"job {job_id} ended {j['status']}: {j.get('failure')}")
    rows = [r for r in c.get(f"/jobs/{job_id}/series").json() if r["step"] > warmup] or c.get(f"/jobs/{job_id}/series").json()
    return {"polls": sum(counts), "wall_ms": statistics.median(r["wall_ms"] for r in rows)}


def server_polling(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    job = {**spec, "steps": s["steps"], "checkpoint_interval": 0}
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory(prefix="dfsph-bench-") as data:
        server = serve(ROOT, Path(data), port, ctx.device)
        try:
            runs = [_job(base, job, n, s.get("hz", 10.0), s.get("warmup", 100)) for n in (0, s["clients"], 0)]
        finally:
            server.terminate()
            server.wait(30)
    quiet = statistics.mean([runs[0]["wall_ms"], runs[2]["wall_ms"]])
    return [("quiet_wall_ms", quiet, "ms", "lower"), ("polled_wall_ms", runs[1]["wall_ms"], "ms", "lower"),
            ("slowdown_percent", 100.0 * (runs[1]["wall_ms"] / quiet - 1.0), "%", "lower"), ("polls", runs[1]["polls"], "", "")]


CAMERA = {"type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0), "position": (3.0, 3.0, 3.0), "fov": 1.3, "near": 0.01,
          "far": 1000.0, "image_height": 720, "image_width": 1280, "look_at": (0.0, 0.0, 0.0), "up_direction": (0.0, 1.0, 0.0)}


class _WsClient:
    """A viser client that reads (and drops) every message: the server pays for it as for a browser."""

    def __init__(self, url: str):
        import msgspec
        import viser
        from websockets.sync.client import connect

        self.bytes = 0
        self._ws = connect(url.replace("http", "ws"), subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
        # viser counts a client on its first camera message, as a browser sends (its wire form, as viser's client writes it)
        self._ws.send(msgspec.msgpack.encode(CAMERA))
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        try:
            for msg in self._ws:
                self.bytes += len(msg)
        except Exception:  # the socket closes under the reader when the client is closed
            pass

    def close(self):
        self._ws.close()


def viewer_clients(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    from server.viewer import Viewer

    sim = Simulation(JobSpec.model_validate({**spec, "steps": 10_000_000}), device=ctx.device)
    viewer = Viewer(port=0)  # streaming defaults
    viewer.job_started(1, sim)
    walls: dict[int, list[float]] = {n: [] for n in s["counts"]}
    fps: dict[int, list[float]] = {n: [] for n in s["counts"]}
    try:
        for _ in range(s.get("repeats", 2)):
            for n in s["counts"]:
                clients = [_WsClient(viewer.url) for _ in range(n)]
                deadline = time.monotonic() + 30
                while viewer.n_clients < n and time.monotonic() < deadline:
                    time.sleep(0.05)
                f0, t0, wall = viewer.frames_gathered, time.monotonic(), []
                for k in range(s.get("warmup", 10) + s["steps"]):
                    w0 = time.perf_counter()
                    rec = sim.step()
                    viewer.step_done(1, sim, rec)  # what the worker does after each step
                    if k >= s.get("warmup", 10):
                        wall.append(1000.0 * (time.perf_counter() - w0))
                walls[n].append(statistics.median(wall))
                fps[n].append((viewer.frames_gathered - f0) / (time.monotonic() - t0))
                for c in clients:
                    c.close()
    finally:
        viewer.close()
    base = statistics.median(walls[0]) if 0 in walls else None
    out = []
    for n in s["counts"]:
        w = statistics.median(walls[n])
        out += [(f"wall_ms_{n}_clients", w, "ms", "lower"), (f"frames_per_s_{n}_clients", statistics.median(fps[n]), "1/s", "")]
        if base and n:
            out.append((f"overhead_percent_{n}_clients", 100.0 * (w - base) / base, "%", "lower"))
    return out


MEASURES = {"server_polling": server_polling, "viewer_clients": viewer_clients}
