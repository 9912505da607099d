"""Step time of the solver with 0, 1 and 5 viewer clients, streaming defaults (≤ 250 k points, 10 Hz).

Runs the 1.1 M dam break on the GPU: each measured step is exactly what the JobManager's worker
does per step, `sim.step()` then the viewer's `step_done` listener. Clients are either python
websocket clients speaking viser's protocol (they receive every frame but draw nothing, so only the
server's cost is measured) or headless Chromium pages (`--clients browser`, which also render).

    PYTHONPATH=$PWD .venv/bin/python benchmarks/viewer_clients.py               # GPU machine
    PYTHONPATH=$PWD .venv/bin/python benchmarks/viewer_clients.py --scene dam_break_small --device cpu --steps 50  # smoke

Writes archive/results/viewer_clients.json and .md (commit them with the card's name).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import threading
import time
from pathlib import Path

import numpy as np
import viser
import warp as wp

from server.viewer import Viewer
from solver import JobSpec, Simulation
from solver.config import PRESETS

OUT = Path(__file__).resolve().parent / "results"


class WsClient:
    """A viser client that reads (and drops) every message: the server pays for it like for a browser."""

    def __init__(self, url: str):
        from websockets.sync.client import connect

        self.bytes = 0
        self.messages = 0
        import msgspec
        from viser import _messages

        self._ws = connect(url.replace("http", "ws"), subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
        # viser makes a client handle (and counts the client) on its first camera message, as a browser sends
        cam = _messages.ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(3.0, 3.0, 3.0), fov=1.3, near=0.01, far=1000.0,
                                            image_height=720, image_width=1280, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 1.0, 0.0))
        self._ws.send(msgspec.msgpack.encode(cam.as_serializable_dict()))
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        try:
            for msg in self._ws:
                self.bytes += len(msg)
                self.messages += 1
        except Exception:
            pass

    def close(self):
        self._ws.close()


class BrowserClients:
    def __init__(self, url: str, n: int):
        from playwright.sync_api import sync_playwright

        self._p = sync_playwright().start()
        args = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync"]
        self._browser = self._p.chromium.launch(executable_path="/usr/bin/chromium", args=args)
        self.pages = [self._browser.new_page() for _ in range(n)]
        for page in self.pages:
            page.goto(url)

    def close(self):
        self._browser.close()
        self._p.stop()


def measure(sim, viewer, steps: int, warmup: int) -> dict:
    wall, gpu = [], []
    for k in range(warmup + steps):
        t0 = time.perf_counter()
        rec = sim.step()
        viewer.step_done(1, sim, rec)  # what the worker does after each step
        dt = 1000.0 * (time.perf_counter() - t0)
        if k >= warmup:
            wall.append(dt)
            gpu.append(rec.ms_total)
    return {"wall_ms_median": statistics.median(wall), "wall_ms_p90": float(np.percentile(wall, 90)),
            "solver_ms_median": statistics.median(gpu)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", default="dam_break", choices=sorted(PRESETS))
    ap.add_argument("--device", default=None)
    ap.add_argument("--steps", type=int, default=300, help="measured steps per configuration")
    ap.add_argument("--warmup", type=int, default=30)
    ap.add_argument("--clients", choices=["ws", "browser"], default="ws")
    ap.add_argument("--counts", default="0,1,5")
    ap.add_argument("--repeats", type=int, default=2, help="alternate the configurations this many times (drift shows)")
    ap.add_argument("--pinned", action="store_true", help="12 density + 2 divergence iterations every step")
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args()

    params = {"min_density_iterations": 12, "max_density_iterations": 12, "min_divergence_iterations": 2, "max_divergence_iterations": 2}
    # pinned iterations: every step costs the same, so configurations measured at different times compare
    spec = JobSpec.model_validate({"scene": PRESETS[a.scene], "steps": 10_000_000, "params": params if a.pinned else {}})
    sim = Simulation(spec, device=a.device)
    viewer = Viewer(port=0)  # streaming defaults: 250 k points, 10 Hz
    viewer.job_started(1, sim)
    counts = [int(c) for c in a.counts.split(",")]
    print(f"{sim.capacity:,} fluid particles on {sim.device}; viewer {viewer.url}; clients: {a.clients}")
    results = []
    for r in range(a.repeats):
        for n in counts:
            clients = None
            if n:
                clients = BrowserClients(viewer.url, n) if a.clients == "browser" else [WsClient(viewer.url) for _ in range(n)]
                deadline = time.monotonic() + 60
                while viewer.n_clients < n and time.monotonic() < deadline:
                    time.sleep(0.1)
            f0, t0 = viewer.frames_gathered, time.monotonic()
            m = measure(sim, viewer, a.steps, a.warmup)
            m |= {"clients": n, "repeat": r, "frames_per_s": (viewer.frames_gathered - f0) / (time.monotonic() - t0)}
            if a.clients == "ws" and clients:
                m["mb_received_per_client"] = sum(c.bytes for c in clients) / len(clients) / 1e6
            print(json.dumps(m))
            results.append(m)
            if clients is not None:
                for c in clients if isinstance(clients, list) else [clients]:
                    c.close()
                time.sleep(1.0)
    viewer.close()

    base = statistics.median(m["wall_ms_median"] for m in results if m["clients"] == 0)
    rows = []
    for n in counts:
        w = statistics.median(m["wall_ms_median"] for m in results if m["clients"] == n)
        s = statistics.median(m["solver_ms_median"] for m in results if m["clients"] == n)
        fps = statistics.median(m["frames_per_s"] for m in results if m["clients"] == n)
        rows.append({"clients": n, "wall_ms": w, "solver_ms": s, "overhead_percent": 100.0 * (w - base) / base, "frames_per_s": fps})
    device = wp.get_device(sim.device)
    info = {"scene": a.scene, "fluid": sim.capacity, "device": sim.device, "card": getattr(device, "name", str(device)),
            "host": platform.node(), "clients": a.clients, "steps": a.steps, "repeats": a.repeats,
            "max_points": viewer.max_points, "rate_hz": 1.0 / viewer.frame_interval, "rows": rows, "runs": results}
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "viewer_clients.json").write_text(json.dumps(info, indent=2))
    md = [f"# Step time with viewer clients: {a.scene} ({sim.capacity:,} particles), {info['card']}", "",
          f"`python benchmarks/viewer_clients.py --scene {a.scene} --clients {a.clients} --steps {a.steps}`; "
          f"streaming defaults: ≤ {viewer.max_points:,} points at ≤ {info['rate_hz']:g} Hz. Wall time per step = "
          "sim.step() + the viewer's step_done, median.", "",
          "| clients | wall ms/step | solver ms/step | overhead vs 0 | frames/s |", "|---:|---:|---:|---:|---:|"]
    md += [f"| {r['clients']} | {r['wall_ms']:.2f} | {r['solver_ms']:.2f} | {r['overhead_percent']:+.1f} % | {r['frames_per_s']:.1f} |"
           for r in rows]
    (out / "viewer_clients.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
