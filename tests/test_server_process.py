"""A real `dfsph serve` process on a loopback port: killed with SIGKILL mid-job, restarted on the same data.

The store must come back intact, the running job `interrupted`, and resuming it must continue from
its last checkpoint to the end with a complete series.
"""

from __future__ import annotations

import io
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.server_util import tiny, wait_for

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(data: Path, port: int, log: Path, healthy: bool = True, preexec_fn=None,
                 extra: tuple[str, ...] = ()) -> subprocess.Popen:
    """`dfsph serve` on `port`; waits until /health answers (200, or any status when not `healthy`).
    With a `preexec_fn` (resource limits) its output goes to a pipe: a limited process may not grow a file."""
    env = os.environ | {"PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = subprocess.PIPE if preexec_fn else open(log, "ab")
    proc = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--data", str(data),
                             "--device", "cpu", "--log-level", "warning", "--no-viewer", *extra], cwd=ROOT, env=env,
                            stdout=out, stderr=subprocess.STDOUT, preexec_fn=preexec_fn)
    client = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10)

    def up():
        if proc.poll() is not None:
            text = proc.stdout.read().decode() if preexec_fn else log.read_text()
            raise AssertionError(f"server exited with {proc.returncode}: {text[-2000:]}")
        try:
            code = client.get("/health").status_code
            return code == 200 or (not healthy and code == 503)
        except httpx.TransportError:
            return False

    wait_for(up, bool, timeout=60, interval=0.1)
    proc.client = client
    return proc


@pytest.fixture
def servers():
    procs = []
    yield procs
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait(10)


def test_sigkill_mid_job_then_restart_and_resume(tmp_path, servers):
    data, log = tmp_path / "data", tmp_path / "server.log"
    port = free_port()
    server = start_server(data, port, log)
    servers.append(server)
    c = server.client
    total = 1500
    jid = c.post("/jobs", json=tiny(total, checkpoint_interval=50, snapshot_interval=100)).json()["id"]
    later = c.post("/jobs", json=tiny(10)).json()["id"]
    before = wait_for(lambda: c.get(f"/jobs/{jid}").json(),
                      lambda j: j["status"] == "running" and j["checkpoint_step"] >= 100 and j["step"] > j["checkpoint_step"] + 5)
    server.send_signal(signal.SIGKILL)
    server.wait(10)

    server = start_server(data, port, log)
    servers.append(server)
    c = server.client
    j = c.get(f"/jobs/{jid}").json()
    assert j["status"] == "interrupted"
    assert j["spec"] == before["spec"] and j["checkpoint_step"] >= before["checkpoint_step"]
    rows = c.get(f"/jobs/{jid}/series").json()
    assert [r["step"] for r in rows] == list(range(1, len(rows) + 1)) and len(rows) >= j["checkpoint_step"]
    # the job queued behind it survived the crash too, and the restarted worker runs it
    wait_for(lambda: c.get(f"/jobs/{later}").json()["status"], lambda s: s == "done")

    r = c.post(f"/jobs/{jid}/resume")
    assert r.status_code == 200 and r.json()["status"] == "queued"
    done = wait_for(lambda: c.get(f"/jobs/{jid}").json(), lambda j: j["status"] in ("done", "failed"), timeout=120)
    assert done["status"] == "done" and done["step"] == total and done["summary"]["steps"] == total
    rows = c.get(f"/jobs/{jid}/series").json()
    assert [r["step"] for r in rows] == list(range(1, total + 1))
    assert rows[-1]["time"] == pytest.approx(total * 0.003, rel=1e-9)
    # the resumed run ends where an uninterrupted one does
    ref = c.post("/jobs", json=tiny(total, snapshot_interval=100)).json()["id"]
    wait_for(lambda: c.get(f"/jobs/{ref}").json()["status"], lambda s: s in ("done", "failed"), timeout=120)
    resumed, uninterrupted = (np.load(io.BytesIO(c.get(f"/jobs/{i}/export", params={"format": "npz", "step": total}).content))
                              for i in (jid, ref))
    np.testing.assert_allclose(resumed["x"], uninterrupted["x"], atol=1e-5)
    ref_rows = c.get(f"/jobs/{ref}/series").json()
    assert [r["density_iterations"] for r in rows] == [r["density_iterations"] for r in ref_rows]
