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
# on a shared 2-core machine a poll now and then waits on other processes, not the server: nine in ten within the bound,
# and none held for long (a blocked event loop held every poll for the whole check: seconds)
HEALTH_WORST_S = 0.3


def assert_health_answered(times: list[float]) -> None:
    ordered = sorted(times)
    assert len(ordered) >= 5, ordered
    p90 = ordered[int(0.9 * (len(ordered) - 1))]
    assert p90 < HEALTH_BOUND_S and ordered[-1] < HEALTH_WORST_S, \
        f"/health: 90th percentile {p90 * 1000:.0f} ms, slowest {ordered[-1] * 1000:.0f} ms over {len(ordered)} polls"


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
    assert_health_answered(probe.times)


def _stalled(port: int, what: str):
    import socket

    s = socket.create_connection(("127.0.0.1", port), timeout=10)
    if what == "headers":  # half a request's headers, never the blank line
        s.sendall(b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
    elif what == "body":  # whole headers, a tenth of the body promised
        s.sendall(b"POST /jobs/estimate HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                  b"Content-Length: 5000\r\n\r\n" + b'{"scene": ' + b" " * 490)
    return s  # "idle": opened, nothing sent


def _closed_by_server(s) -> bool:

    try:
        while True:
            data = s.recv(65536)
            if not data:
                return True
    except (ConnectionResetError, BrokenPipeError):
        return True
    except TimeoutError:
        return False


def test_stalled_requests_are_closed_and_connections_limited_while_health_answers(tmp_path, servers):  # noqa: F811
    """Finding 6: 1 500 connections with partial headers or unfinished bodies stayed open; at the open-files limit
    /health timed out and the log grew by 1.6 GB a minute."""
    port, log = free_port(), tmp_path / "log"
    servers.append(start_server(tmp_path / "data", port, log, "--header-timeout", "1", "--body-timeout", "1.5",
                                "--max-connections", "100"))
    before = log.stat().st_size
    with HealthProbe(port) as probe:
        socks = [_stalled(port, ("headers", "body", "idle")[k % 3]) for k in range(150)]
        t = time.perf_counter()
        closed = [_closed_by_server(s) for s in socks]
        took = time.perf_counter() - t
        for s in socks:
            s.close()
        time.sleep(0.3)
        assert httpx.get(f"http://127.0.0.1:{port}/health", timeout=5).status_code == 200  # a new connection too
    assert all(closed), f"{closed.count(False)} of 150 stalled connections still open"
    assert took < 8, f"{took:.1f} s to close them"
    assert_health_answered(probe.times)
    text = log.read_text()[before:]
    assert len(text) < 8000, text[-2000:]  # 150 closings: a few lines and a count, not one line each
    assert "connection closed" in text and "more like it" in text or text.count("connection closed") <= 5


def test_repeated_log_lines_are_counted_not_written():
    import logging

    from server.server_log import RepeatLimiter

    limiter = RepeatLimiter(repeats=3, window=0.2)
    record = lambda: logging.LogRecord("asyncio", logging.ERROR, __file__, 1, "accept failed: %s", ("EMFILE",), None)  # noqa: E731
    kept = [limiter.filter(record()) for _ in range(1000)]
    assert kept.count(True) == 3
    time.sleep(0.25)
    r = record()
    assert limiter.filter(r) and "997 more like it" in r.getMessage() and "accept failed: EMFILE" in r.getMessage()
    other = logging.LogRecord("dfsph.jobs", logging.INFO, __file__, 1, "job %s done", (7,), None)
    assert limiter.filter(other)  # another message is not held back
