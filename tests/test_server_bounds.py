"""Issue 33's findings against a real `dfsph serve`: input-sized checks off the event loop and bounded, the
boundary particles counted and capped, slow or stalled clients timed out, a connection limit.

/health is polled throughout: it must keep answering within 100 ms whatever the other requests are doing."""

from __future__ import annotations

import io
import threading
import time

import httpx
import pytest

from tests import mesh_files
from tests.test_server_process import free_port, servers, start_server  # noqa: F401, F811  (fixture)

pytestmark = pytest.mark.slow  # each test starts `dfsph serve`

HEALTH_BOUND_S = 0.1


def _inline(mesh) -> dict:
    return {"type": "mesh", "vertices": mesh.vertices.tolist(), "faces": mesh.faces.tolist(), "translate": [0.5, 0.5, 0.5]}


def _mesh_scene(mesh) -> dict:
    return {"scene": {"kind": "custom", "spacing": 0.1, "container": {"type": "box", "lo": [0, 0, 0], "hi": [2, 2, 2]},
                      "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [2, 0.3, 2]}}],
                      "solids": [{"name": "m", "shape": _inline(mesh)}]}, "steps": 10}


class HealthProbe:
    """Polls /health on its own connection every 20 ms from a thread, and keeps the slowest answer."""

    def __init__(self, port: int):
        self.client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30)
        self.times: list[float] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self.stop.is_set():
            t = time.perf_counter()
            try:
                ok = self.client.get("/health").status_code == 200
            except httpx.TransportError:
                ok = False
            self.times.append(time.perf_counter() - t if ok else float("inf"))
            time.sleep(0.02)

    def __enter__(self):
        self.client.get("/health")  # the connection opened before timing
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(60)
        self.client.close()


def test_cone_mesh_is_checked_in_bounded_time_and_health_answers_meanwhile(tmp_path, servers):  # noqa: F811
    """Finding 1: the cone + icosphere (long faces among tiny ones) held the event loop for 100 s at 1.9 GB."""
    port = free_port()
    servers.append(start_server(tmp_path / "data", port, tmp_path / "log", "--max-body-bytes", str(8 << 20)))
    client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60)
    bodies = [_mesh_scene(mesh_files.cone_and_icosphere(rim)) for rim in (10, 100)]
    big = mesh_files.icosphere(0.3, center=(0.5, 0.5, 0.5), subdivisions=3)  # 1 280 faces, 65 kB
    bodies.append(_mesh_scene(big))
    with HealthProbe(port) as probe:
        for body in bodies:
            t = time.perf_counter()
            r = client.post("/jobs/estimate", json=body)
            took = time.perf_counter() - t
            assert r.status_code in (200, 422), r.text
            assert took < 20, f"{took:.1f} s to check a {len(body['scene']['solids'][0]['shape']['faces'])}-face mesh"
        stl = io.BytesIO()
        mesh_files.cone_and_icosphere(100).export(stl, file_type="stl")
        r = client.put("/meshes/cone.stl", content=stl.getvalue())
        assert r.status_code in (201, 422), r.text
    assert len(probe.times) >= 5
    assert max(probe.times) < HEALTH_BOUND_S, f"/health took up to {max(probe.times) * 1000:.0f} ms ({len(probe.times)} polls)"
