"""A node of the cluster that dies mid-job (`dfsph serve --ray`), with Ray's multi-node simulation on one
machine (`ray.cluster_utils.Cluster`): a head that offers no GPU (node A) and nodes that offer one
logical GPU each, so the dispatcher's one-GPU workers can only go where such a node is.

Skipped where Ray is not installed (it is the optional extra `ray`; CI installs it)."""

from __future__ import annotations

import os

import pytest

ray = pytest.importorskip("ray")

import psutil  # noqa: E402  (Ray ships it)
from fastapi.testclient import TestClient  # noqa: E402
from ray.cluster_utils import Cluster  # noqa: E402

from server.app import create_app  # noqa: E402
from tests.server_util import job, tiny, wait_for, wait_status  # noqa: E402

pytestmark = [pytest.mark.timeout(180), pytest.mark.slow]

# the head declares a node dead after 3 missed health checks 0.5 s apart instead of Ray's 5 of 3 s
FAST_HEALTH_CHECK = {"health_check_initial_delay_ms": 500, "health_check_period_ms": 500,
                     "health_check_timeout_ms": 500, "health_check_failure_threshold": 3}


@pytest.fixture
def cluster():
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "num_gpus": 0, "include_dashboard": False,
                                                       "_system_config": FAST_HEALTH_CHECK})
    ray.init(address=c.address, log_to_driver=False, runtime_env={"env_vars": {"PYTHONPATH": os.getcwd()}})
    try:
        yield c
    finally:
        ray.shutdown()
        c.shutdown()


def gpu_nodes() -> int:
    return sum(1 for n in ray.nodes() if n["Alive"] and n["Resources"].get("GPU", 0) > 0)


def runs_on(node, pid: int) -> bool:
    """Whether process `pid` is one of the node's (a worker its raylet started)."""
    raylets = [p for kind, p in node.live_processes() if kind == "raylet"]
    return any(pid in {c.pid for c in psutil.Process(r.pid).children(recursive=True)} for r in raylets)


class JobEnds:
    """A listener of the dispatcher: each end of a job (`interrupted` too), with the checkpoint the store
    holds for it at that moment, the one a resumed run starts from."""

    def __init__(self, store):
        self.store, self.ends = store, []

    def job_ended(self, job_id: int, status: str) -> None:
        self.ends.append((job_id, status, self.store.get_job(job_id)["checkpoint_step"]))


def test_a_node_that_dies_interrupts_its_job_which_resumes_on_another_node(cluster, tmp_path, monkeypatch):
    node_b = cluster.add_node(num_cpus=1, num_gpus=1)  # the only GPU: the job's worker goes there
    wait_for(gpu_nodes, lambda n: n == 1, 30, interval=0.1)  # the lab sees it at start (else it would run on CPUs)
    app = create_app(tmp_path / "data", device="cpu", ray_address=cluster.address, ray_options={"poll_interval": 0.05})
    n = 6000  # long enough that node B dies mid-job on a loaded machine
    with TestClient(app) as client:
        manager = app.state.manager
        ends = JobEnds(manager.store)
        manager.add_listener(ends)
        drops = []  # where each run of the job starts: it drops the stored rows after that step
        drop = manager.store.drop_series_after

        def recorded_drop(job_id: int, step: int) -> None:
            drops.append(step)
            drop(job_id, step)

        monkeypatch.setattr(manager.store, "drop_series_after", recorded_drop)

        a = client.post("/jobs", json={**tiny(n), "checkpoint_interval": 100}).json()["id"]
        wait_for(lambda: job(client, a), lambda j: j["status"] == "running" and j["checkpoint_step"] >= 100, 120)
        first = manager.worker_pid(a)
        assert first and runs_on(node_b, first)
        node_c = cluster.add_node(num_cpus=1, num_gpus=1)  # where the job can go once B is gone
        cluster.remove_node(node_b, allow_graceful=False)  # its raylet and the node's processes are killed

        ended = wait_for(lambda: ends.ends, lambda e: bool(e), 60)
        assert ended[0][:2] == (a, "interrupted"), ended  # not done: B died mid-job
        assert any(j == a for j, _ in manager.lost_workers)
        checkpoint = ended[0][2]
        second = wait_for(lambda: manager.worker_pid(a), lambda pid: pid is not None and pid != first, 60)
        assert runs_on(node_c, second)
        done = wait_status(client, a, "done", 120)
        steps = [r["step"] for r in client.get(f"/jobs/{a}/series").json()]
        assert steps == list(range(1, n + 1))  # no row lost nor doubled: as an uninterrupted run
        assert done["summary"]["steps"] == n and done["checkpoint_step"] == n
        assert 100 <= checkpoint < n and drops == [0, checkpoint]  # the second run started at the last checkpoint
        assert ends.ends[1:] == [(a, "done", n)]
