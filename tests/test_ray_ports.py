"""Ray's ports under `dfsph serve --ray` (no address): the Ray instance the lab starts listens on loopback
only, unless the user opens it with --ray-open-ports. Each test runs its own `dfsph serve` process, so the
Ray instance is the lab's own and its processes are those of the server's process tree.

Skipped where Ray is not installed (it is the optional extra `ray`; CI installs it)."""

from __future__ import annotations

import ipaddress
import signal
import subprocess
from contextlib import contextmanager

import pytest

ray = pytest.importorskip("ray")

import psutil  # noqa: E402  (Ray ships it)

from tests.server_util import tiny, wait_for  # noqa: E402
from tests.test_server_process import free_port, start_server  # noqa: E402

pytestmark = [pytest.mark.timeout(180), pytest.mark.slow]


@contextmanager
def lab_with_local_ray(tmp_path, *extra: str, env: dict | None = None):
    """A `dfsph serve --ray` process that started its own Ray instance and ran one job on it (so a job worker
    is up); yields the server's process and the lab's port."""
    port, log = free_port(), tmp_path / "serve.log"
    proc = start_server(tmp_path / "data", port, log, "--ray", *extra, env={"RAY_ADDRESS": None} | (env or {}), timeout=90)
    ray_processes = []
    try:
        c = proc.client
        a = c.post("/jobs", json=tiny(20)).json()["id"]
        wait_for(lambda: c.get(f"/jobs/{a}").json(), lambda j: j["status"] == "done", 90, interval=0.2)
        yield proc, port
        proc.terminate()  # a clean stop: the lab shuts its Ray instance down
        assert proc.wait(60) in (0, -signal.SIGTERM), log.read_text()[-3000:]
    finally:
        if proc.poll() is None:
            ray_processes = psutil.Process(proc.pid).children(recursive=True)
            proc.kill()
            proc.wait(10)
        _, left = psutil.wait_procs(ray_processes, timeout=10)  # a server killed leaves its Ray instance behind
        for p in left:
            p.kill()


def listening(proc: subprocess.Popen) -> dict[str, list[tuple[str, int]]]:
    """The addresses of the TCP sockets in LISTEN state of the server and of every process under it (Ray's GCS,
    raylet, agents and workers), by process name."""
    out: dict[str, list[tuple[str, int]]] = {}
    root = psutil.Process(proc.pid)
    for p in [root, *root.children(recursive=True)]:
        try:
            name = p.name()
            addrs = [(c.laddr.ip, c.laddr.port) for c in p.net_connections(kind="tcp") if c.status == psutil.CONN_LISTEN]
        except psutil.NoSuchProcess:
            continue
        out.setdefault(name, []).extend(addrs)
    return out


def is_loopback(ip: str) -> bool:
    addr = ipaddress.ip_address(ip.split("%")[0])
    mapped = getattr(addr, "ipv4_mapped", None)  # ::ffff:127.0.0.1, a dual-stack socket bound to loopback
    return addr.is_loopback or (mapped is not None and mapped.is_loopback)


def test_the_ray_the_lab_starts_listens_on_loopback_only(tmp_path):
    with lab_with_local_ray(tmp_path) as (proc, port):
        sockets = listening(proc)
    assert sockets.get("gcs_server") and sockets.get("raylet"), sockets
    assert any("JobWorker" in name and addrs for name, addrs in sockets.items()), sockets  # the job's worker listens too
    opened = {name: [a for a in addrs if not is_loopback(a[0])] for name, addrs in sockets.items()}
    assert not any(opened.values()), opened


def test_ray_open_ports_makes_the_lab_s_ray_listen_on_every_interface(tmp_path):
    """The opt-in (here through $DFSPH_RAY_OPEN_PORTS; --ray-open-ports is the flag): other hosts may then join this instance."""
    from server.cli import build_parser

    assert build_parser().parse_args(["serve", "--ray", "--ray-open-ports"]).ray_open_ports
    assert not build_parser().parse_args(["serve", "--ray"]).ray_open_ports
    with lab_with_local_ray(tmp_path, env={"DFSPH_RAY_OPEN_PORTS": "1"}) as (proc, port):
        sockets = listening(proc)
    for name in ("gcs_server", "raylet"):
        assert [a for a in sockets.get(name, []) if not is_loopback(a[0])], sockets
    lab = [ip for addrs in sockets.values() for ip, p in addrs if p == port]
    assert lab and all(is_loopback(ip) for ip in lab), sockets  # the lab's own port stays where --host put it
