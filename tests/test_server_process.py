"""A real `dfsph serve` process on a loopback port: killed with SIGKILL mid-job, restarted on the same data.

The store must come back intact, the running job `interrupted`, and resuming it must continue from
its last checkpoint to the end with a complete series.
"""

from __future__ import annotations

import io
import os
import secrets
import signal
import socket
import subprocess
import sys
from pathlib import Path

import httpx
import numpy as np
import pytest

from tests.server_util import UNSTABLE, tiny, wait_for

pytestmark = pytest.mark.slow  # each test starts `dfsph serve`

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(data: Path, port: int, log: Path, *extra_args: str, env: dict | None = None, healthy: bool = True,
                 preexec_fn=None, extra: tuple[str, ...] = (), timeout: float = 60.0) -> subprocess.Popen:
    """`dfsph serve` on `port`; waits until /health answers (200, or any status when not `healthy`).
    With a `preexec_fn` (resource limits) its output goes to a pipe: a limited process may not grow a file.
    A variable that `env` sets to None is left out of the server's environment."""
    env = os.environ | {"PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")} | (env or {})
    env = {k: v for k, v in env.items() if v is not None}
    out = subprocess.PIPE if preexec_fn else open(log, "ab")
    proc = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--data", str(data),
                             "--device", "cpu", "--log-level", "warning", "--no-viewer", *extra_args, *extra], cwd=ROOT, env=env,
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

    try:
        wait_for(up, bool, timeout=timeout, interval=0.1)
    except BaseException:  # a server that never came up is not left running
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        raise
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


def test_token_from_a_file_stays_out_of_the_process_list(tmp_path, servers):
    """`--token` put the secret in `ps` for every user of the machine: a file (or DFSPH_TOKEN) keeps it out, and
    --token still works but warns. The served process also refuses other origins and non-loopback host names."""
    secret = "s3cret-" + secrets.token_hex(8)
    token_file = tmp_path / "token"
    token_file.write_text(secret + "\n")
    token_file.chmod(0o600)
    log = tmp_path / "server.log"
    server = start_server(tmp_path / "data", free_port(), log, "--token-file", str(token_file), "--no-viewer",
                          env={"DFSPH_TOKEN": ""})
    servers.append(server)
    assert secret.encode() not in Path(f"/proc/{server.pid}/cmdline").read_bytes()
    c, auth = server.client, {"Authorization": f"Bearer {secret}"}
    assert c.post("/jobs", json=tiny(5)).status_code == 401
    jid = c.post("/jobs", json=tiny(5), headers=auth).json()["id"]
    assert c.delete(f"/jobs/{jid}", headers=auth | {"Origin": "http://evil.example"}).status_code == 403
    # a name of another site re-pointed at 127.0.0.1 (DNS rebinding) is same-origin to the browser: refused by name
    assert c.get("/health", headers={"Host": f"evil.example:{c.base_url.port}"}).status_code == 421
    assert c.get("/health", headers={"Host": f"localhost:{c.base_url.port}"}).status_code == 200
    assert "--token puts the secret" not in log.read_text()
    server.kill()
    server.wait(10)

    server = start_server(tmp_path / "data", free_port(), log, "--token", secret, "--no-viewer")
    servers.append(server)
    assert server.client.post("/jobs", json=tiny(5), headers=auth).status_code == 201
    assert "warning: --token puts the secret in the process list" in log.read_text()


def test_log_says_what_happened_without_a_line_per_poll(tmp_path, servers):
    """At the default level the log has each job's start and end, its parameter changes and cancels, and the
    requests that change something, but not the dashboard's polls: successful GETs are debug lines."""
    log = tmp_path / "server.log"
    server = start_server(tmp_path / "data", free_port(), log, "--log-level", "info")
    servers.append(server)
    c = server.client
    ran = c.post("/jobs", json=tiny(300)).json()["id"]
    assert c.patch(f"/jobs/{ran}/params", json={"density_threshold": 5e-4}).status_code == 200
    cancelled = c.post("/jobs", json=tiny(100000)).json()["id"]
    failed = c.post("/jobs", json=UNSTABLE).json()["id"]
    polls = 0
    for _ in range(20):
        assert c.get(f"/jobs/{ran}").status_code == 200 and c.get("/jobs").status_code == 200
        polls += 2
    wait_for(lambda: c.get(f"/jobs/{ran}").json()["status"], lambda s: s == "done", timeout=120)
    assert c.delete(f"/jobs/{cancelled}").status_code == 200
    wait_for(lambda: c.get(f"/jobs/{failed}").json()["status"], lambda s: s in ("done", "failed"), timeout=120)
    text = log.read_text()
    lines = text.splitlines()
    assert polls >= 40 and not [ln for ln in lines if '"GET ' in ln], text
    assert [ln for ln in lines if '"POST /jobs HTTP' in ln], text  # a request that changes something keeps its line
    for needle in (f"job {ran} queued: hydrostatic, 300 steps", f"job {ran} started on cpu", f"job {ran} done after 300 steps",
                   f"job {ran}: density_threshold=0.0005 from step", f"job {cancelled} cancelled", f"job {failed} failed at step"):
        assert needle in text, (needle, text)
    server.kill()
    server.wait(10)

    debug_log = tmp_path / "debug.log"  # --log-level debug has them back
    server = start_server(tmp_path / "data", free_port(), debug_log, "--log-level", "debug")
    servers.append(server)
    assert server.client.get("/jobs").status_code == 200
    wait_for(lambda: debug_log.read_text(), lambda t: '"GET /jobs HTTP/1.1" 200' in t, timeout=10)
