"""The job queue on a Ray cluster: `RayJobManager`, the JobManager whose jobs run in Ray actors.

`dfsph serve --ray [ADDRESS]` (or DFSPH_RAY_ADDRESS) picks it at start-up instead of the embedded
worker; the commands, the store and the listeners are the same, so the REST routes and the viewer do
not know where a job runs.

- **Slots.** A job runs in a `JobWorker` actor (server/ray_worker.py) that holds `num_gpus` of a GPU —
  `gpus_per_job`, or `small_job_gpus` for a job with fewer than `small_job_particles` fluid particles —
  or one CPU on a cluster without GPUs. Workers are reused from job to job (their Warp kernels stay
  loaded); as many run at once as the cluster's GPUs (CPUs) allow, the rest of the queue waits in
  the store in id order.
- **The head writes.** One dispatcher thread polls every worker (`poll_interval`), writes the rows,
  parameter changes, checkpoints and snapshots it pulled into the store and the data directory,
  then acknowledges them (see the outbox in server/ray_worker.py). Remote nodes need no access to
  the data directory.
- **Faults.** A worker whose process or node dies (`worker_lost_errors`: the actor, its node or a
  result stored on that node is gone) leaves its job `interrupted`; the job is queued again (at most
  `auto_resume` times) and resumes from its last checkpoint on another worker; the rows after the
  checkpoint are computed again, so the series stays contiguous.
- **Head restarts.** Workers are named, detached actors in a namespace of the data directory: a new
  head finds them, adopts the jobs they still run (the events they hold since the last
  acknowledgement are pulled again) and adopts the idle ones. A head that stops cleanly checkpoints
  its jobs (`interrupted`, resumable) and ends its workers; an idle worker no head polls exits by
  itself after ORPHAN_TIMEOUT_S.
- **Ports.** A Ray instance the lab starts itself (address "local") is a node on 127.0.0.1, whose
  servers listen on loopback only, unless `open_ports` (see `loopback_node`).
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import signal
import threading
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from solver import JobSpec, SolverParams
from solver.errors import ConfigError
from solver.simulation import estimate_memory

from .jobs import PURGE_EVERY_S, Conflict, Invalid, JobManager, log_params_changed, log_started
from .meshes import inline_mesh_files
from .ray_worker import ORPHAN_TIMEOUT_S, WRITES, JobWorker
from .store import FINISHED, StorageError

log = logging.getLogger("dfsph.ray")

CALL_TIMEOUT_S = 30.0  # a command to a worker (pause, PATCH, …) that takes longer finds it lost


def worker_lost_errors() -> tuple[type[Exception], ...]:
    """What a call to a worker raises once its process or node is gone: the actor died or is unreachable
    (ActorDiedError, ActorUnavailableError), or the node holding the call's result died with it."""
    from ray.exceptions import NodeDiedError, ObjectLostError, RayActorError, WorkerCrashedError

    return RayActorError, ObjectLostError, NodeDiedError, WorkerCrashedError


@contextmanager
def loopback_node():
    """While `ray.init` starts a local instance: its node gets the address 127.0.0.1.

    Ray's servers (GCS, raylet, object manager, workers, agents) bind loopback only on a node whose
    address is 127.0.0.1, and ray.init replaces that address by the host's own unless Ray runs in
    its single-host mode (its default on macOS and Windows), which this turns on for the call."""
    from ray._private import ray_constants

    if not hasattr(ray_constants, "ENABLE_RAY_CLUSTER"):  # another Ray than pyproject.toml pins: fail closed
        raise ConfigError("this Ray version cannot be kept on loopback by the lab; pass --ray-open-ports to start it anyway")
    saved = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = saved


@dataclass
class _Worker:
    handle: object
    name: str
    amount: float  # GPUs (or CPUs) the actor holds
    job_id: int | None = None
    pid: int | None = None


@dataclass
class _Remote:
    """A job held by a worker, as the head knows it."""

    job_id: int
    worker: _Worker
    spec: JobSpec
    total: int | None
    start_ref: object | None = None  # the start call, until it returned
    ack: int = 0  # the last event written to the store
    live: dict = field(default_factory=dict)
    sim: RemoteSim | None = None
    poll_ref: object | None = None  # the long poll in flight


class RemoteSim:
    """What the viewer reads of a simulation, for one that runs in a worker: the scene, the live
    parameters and step, and frame gatherers that pull their frames from the worker."""

    device = "cpu"  # frames arrive as host arrays

    def __init__(self, remote: _Remote, scene: dict):
        self._remote = remote
        self.setup = SimpleNamespace(box_lo=scene["box_lo"], box_hi=scene["box_hi"], spacing=scene["spacing"])
        self.capacity = scene["capacity"]
        self.initial_fluid = scene["initial_fluid"]
        self._solids = scene["solids"]
        self._meshes = scene.get("meshes", [])

    def solids_info(self) -> list[dict]:
        return self._solids

    def solid_meshes(self) -> list[dict]:
        return self._meshes

    @property
    def params(self) -> SolverParams:
        return SolverParams.model_validate(self._remote.live.get("params") or self._remote.spec.params.model_dump())

    @property
    def step_index(self) -> int:
        return int(self._remote.live.get("step", 0))

    def frame_gatherer(self, max_points: int) -> RemoteGatherer:
        return RemoteGatherer(self, max_points)

    def remote_frame(self, mode: str, max_points: int):
        """A frame gathered by the worker between two of its steps (None once the job has ended)."""
        import ray

        return ray.get(self._remote.worker.handle.frame.remote(mode, max_points), timeout=CALL_TIMEOUT_S)


class RemoteGatherer:
    def __init__(self, sim: RemoteSim, max_points: int):
        n_ids = max(int(sim.initial_fluid), int(sim.capacity))
        self.sim, self.max_points = sim, int(max_points)
        self.n = min(n_ids, self.max_points)
        self.full = self.n == n_ids

    def gather(self, mode: str = "speed"):
        from .viewer_frames import Frame

        frame = self.sim.remote_frame(mode, self.max_points)
        if frame is None:  # the job ended between the request and the gather
            return Frame(points=np.zeros((0, 3), np.float16), scalar=np.zeros(0, np.float32), step=self.sim.step_index, full=self.full)
        return frame


def namespace_of(store) -> str:
    """The Ray namespace of a data directory: its workers are found again by a head on the same directory."""
    return "dfsph-" + hashlib.sha1(str(store.root).encode()).hexdigest()[:12]


class RayJobManager(JobManager):
    def __init__(self, store, address: str = "local", device: str | None = None, gpus_per_job: float = 1.0,
                 small_job_gpus: float | None = None, small_job_particles: int = 20_000, auto_resume: int = 3,
                 poll_interval: float = 0.1, orphan_timeout_s: float = ORPHAN_TIMEOUT_S, open_ports: bool = False, **kw):
        # the head may have no GPU: the base class resolves the CPU, the workers their own device
        if device and device.startswith("cuda:"):
            raise ConfigError(f"--device {device}: on Ray each worker uses the GPU Ray assigns it; give cuda, cpu or nothing")
        super().__init__(store, device="cpu", **kw)
        self.address = address
        self.worker_device = device
        self.device = f"ray:{device or 'auto'}"
        if gpus_per_job <= 0 or (gpus_per_job > 1 and not float(gpus_per_job).is_integer()):
            raise ValueError("gpus_per_job must be a fraction of one GPU or a whole number of GPUs")
        self.gpus_per_job = float(gpus_per_job)
        self.small_job_gpus = float(small_job_gpus) if small_job_gpus else self.gpus_per_job
        self.small_job_particles = int(small_job_particles)
        self.auto_resume = int(auto_resume)
        self.poll_interval = float(poll_interval)
        self.long_poll_s = 0.5  # a worker answers a poll at its next event, at the latest after this
        self.orphan_timeout_s = float(orphan_timeout_s)
        self.open_ports = bool(open_ports)  # a local Ray instance listens on every interface (other hosts may join it)
        self.namespace = namespace_of(store)
        self._workers: dict[str, _Worker] = {}
        self._remote: dict[int, _Remote] = {}
        self._resumed: dict[int, int] = {}  # job id -> how often it was queued again after losing its worker
        self.lost_workers: list[tuple[int, str]] = []  # (job id, reason) of each worker lost mid-job
        self._owns_ray = False
        self._kind: str | None = None  # "GPU" or "CPU": what a slot holds
        self._capacity = 0.0
        self._capacity_at = 0.0

    # ------------------------------------------------------------------ the cluster
    def _connect(self) -> None:
        import ray

        if not ray.is_initialized():
            kw = {"namespace": self.namespace, "log_to_driver": False}
            # ray.init replaces the process's SIGTERM handler with one that exits at once; the server's own
            # (uvicorn: a graceful stop, which checkpoints the running jobs) must stay
            saved = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)}
            os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # the lab reports nothing outside
            if self.address not in (None, "", "local"):
                ray.init(address=self.address, **kw)
            elif os.environ.get("RAY_ADDRESS"):
                ray.init(**kw)  # the cluster at $RAY_ADDRESS: its own `ray start` chose its ports
            elif self.open_ports:
                # "local": a new instance of its own, never a `ray start` cluster found on this host
                ray.init(address="local", dashboard_host="0.0.0.0", **kw)
                log.warning("Ray listens on every interface (open ports): other hosts join it with "
                            "`ray start --address=%s` and its token", ray.get_runtime_context().gcs_address)
            else:
                with loopback_node():
                    ray.init(address="local", _node_ip_address="127.0.0.1", dashboard_host="127.0.0.1", **kw)
            if threading.current_thread() is threading.main_thread():
                for sig, handler in saved.items():
                    if handler is not None:
                        signal.signal(sig, handler)
            self._owns_ray = True
        self._actor_cls = ray.remote(JobWorker)
        self._refresh_capacity(force=True)

    def _refresh_capacity(self, force: bool = False) -> None:
        import ray

        now = time.monotonic()
        if force or now - self._capacity_at > 5.0:  # nodes join and leave: look again every few seconds
            res = ray.cluster_resources()
            self._kind = "GPU" if res.get("GPU", 0) > 0 else "CPU"
            self._capacity = float(res.get(self._kind, 0))
            self._capacity_at = now

    def _amount(self, job: dict) -> float:
        if self._kind == "CPU":
            return 1.0
        try:
            fluid = estimate_memory(JobSpec.model_validate(job["spec"]))["fluid"]
        except Exception:  # the worker reports why the spec cannot run
            fluid = math.inf
        return self.small_job_gpus if fluid < self.small_job_particles else self.gpus_per_job

    def _new_worker(self, amount: float) -> _Worker:
        name = f"worker-{uuid.uuid4().hex[:10]}"
        res = {"num_gpus": amount, "num_cpus": 0} if self._kind == "GPU" else {"num_cpus": amount}
        handle = self._actor_cls.options(name=name, namespace=self.namespace, lifetime="detached", max_concurrency=16,
                                         max_restarts=0, **res).remote(self.worker_device, self.max_particles,
                                                                        self.orphan_timeout_s, amount, self.flush_interval)
        w = _Worker(handle, name, amount)
        self._workers[name] = w
        return w

    def _kill(self, w: _Worker) -> None:
        import ray

        self._workers.pop(w.name, None)
        try:
            ray.kill(w.handle, no_restart=True)
        except Exception:
            pass

    def _take_worker(self, amount: float) -> _Worker | None:
        """An idle worker of this size, a new one if the cluster has room, else None (after freeing an idle one of another size)."""
        for w in self._workers.values():
            if w.job_id is None and math.isclose(w.amount, amount):
                return w
        self._refresh_capacity()
        used = sum(w.amount for w in self._workers.values())
        if used + amount <= self._capacity + 1e-9:
            return self._new_worker(amount)
        idle = [w for w in self._workers.values() if w.job_id is None]
        if idle:
            self._kill(idle[0])  # its share goes to the next round
        return None

    def _adopt(self) -> None:
        """At start: the workers a previous head left in this namespace — jobs they still run are taken back."""
        import ray

        try:
            names = [a["name"] for a in ray.util.list_named_actors(all_namespaces=True) if a["namespace"] == self.namespace]
        except Exception:
            log.exception("listing the cluster's workers failed")
            return
        for name in names:
            try:
                handle = ray.get_actor(name, namespace=self.namespace)
                info = ray.get(handle.info.remote(), timeout=CALL_TIMEOUT_S)
            except Exception:
                continue
            w = _Worker(handle, name, float(info.get("amount") or self.gpus_per_job), pid=info.get("pid"))
            job_id, state = info["job_id"], info["state"]
            job = self.store.get_job(job_id) if job_id is not None else None
            self._workers[name] = w
            if job_id is None or state == "idle":
                continue
            if job is None or job["status"] in FINISHED:  # its end was written: an idle worker again
                handle.release.remote()
                continue
            w.job_id = job_id
            r = _Remote(job_id, w, JobSpec.model_validate(job["spec"]), job["total_steps"])
            self._remote[job_id] = r
            self.store.update_job(job_id, status="paused" if state == "paused" else "running")
            log.info("job %s: found again on worker %s (%s)", job_id, name, state)
            try:
                scene = ray.get(handle.scene.remote(), timeout=CALL_TIMEOUT_S)
                if scene is not None:
                    r.sim = RemoteSim(r, scene)
                    self._notify("job_started", job_id, r.sim)
            except Exception:
                pass

    # ------------------------------------------------------------------ worker control
    def start(self) -> None:
        if self._thread is None:
            self._connect()
            with self._cv:
                self._adopt()
                if not self._workers and self._capacity >= self.gpus_per_job:
                    # one worker starts with the lab: the first job does not wait for a process, Warp and CUDA
                    self._new_worker(self.gpus_per_job if self._kind == "GPU" else 1.0)
        super().start()

    def wait_ready(self, timeout: float = 120.0) -> float:
        """Wait until every worker started so far answers (the one that starts with the lab has imported Warp and
        initialised CUDA); the seconds waited. Raises TimeoutError after `timeout`."""
        import ray

        t0 = time.monotonic()
        with self._cv:
            handles = [w.handle for w in self._workers.values()]
        try:
            ray.get([h.info.remote() for h in handles], timeout=timeout)
        except ray.exceptions.GetTimeoutError as e:
            raise TimeoutError(f"the Ray workers did not answer within {timeout:.0f} s") from e
        return time.monotonic() - t0

    def stop(self, timeout: float = 30.0) -> None:
        """Checkpoint every running job (`interrupted`, resumable), end the workers, disconnect."""
        import ray

        super().stop(timeout)  # the dispatcher thread ends
        if not ray.is_initialized():
            return
        with self._cv:
            remotes = list(self._remote.values())
        for r in remotes:
            try:
                r.worker.handle.interrupt.remote()
            except Exception:
                pass
        deadline = time.monotonic() + timeout
        while self._remote and time.monotonic() < deadline:
            self._poll_all(timeout=min(2.0, max(0.1, deadline - time.monotonic())))
        for r in list(self._remote.values()):  # did not answer in time: it resumes from its last stored checkpoint
            self.store.update_job(r.job_id, status="interrupted")
            self._remote.pop(r.job_id, None)
        for w in list(self._workers.values()):
            self._kill(w)
        if self._owns_ray:
            ray.shutdown()
            self._owns_ray = False

    def _work(self) -> None:  # the dispatcher thread (replaces the embedded worker's loop)
        while True:
            with self._cv:
                if self._stop:
                    return
            try:
                if self._settle():  # the store writes: new jobs may start
                    if time.monotonic() - self._last_purge > PURGE_EVERY_S:
                        self._last_purge = time.monotonic()
                        self.store.purge(self.keep_days, self.keep_jobs)
                    self._schedule()
                with self._cv:
                    n = len(self._remote)
                self.worker_state = f"{n} job(s) on {len(self._workers)} Ray worker(s)" if n else "idle"
                if n:
                    self._poll_all(timeout=self.poll_interval)  # returns as soon as a worker has news
                    continue
            except Exception as e:
                log.exception("ray dispatcher")
                self.worker_error = f"{type(e).__name__}: {e}"
            with self._cv:
                if not self._stop:
                    self._cv.wait(self.poll_interval)  # a submit wakes it

    # ------------------------------------------------------------------ scheduling
    def _schedule(self) -> None:
        while True:
            with self._cv:
                if self._stop:
                    return
                job_id = self.store.next_queued()
                if job_id is None:
                    return
                job = self.store.get_job(job_id)
                w = self._take_worker(self._amount(job))
                if w is None:
                    return  # the cluster is full: the queue waits
                if not self.store.set_status_if(job_id, ("queued",), "running"):
                    continue
                w.job_id = job_id
                r = _Remote(job_id, w, JobSpec.model_validate(job["spec"]), job["total_steps"])
                r.live = {"step": job["checkpoint_step"], "params": job["params"]}
                self.worker_state = f"starting job {job_id}"
                self._remote[job_id] = r
                r.start_ref = w.handle.start.remote(self._payload(job))

    def _payload(self, job: dict) -> dict:
        """What the loop reads from the store, read here: the worker's sink answers from it (server/ray_worker.py)."""
        job_id = job["id"]
        step = int(job["checkpoint_step"] or 0)
        # the worker's node may not have this host's files: mesh files travel as their triangles
        job = job | {"spec": inline_mesh_files(job["spec"])}
        return {"job": job, "checkpoint": self.store.load_checkpoint(job_id, step) if step > 0 else None,
                "param_changes": self.store.param_changes(job_id), "last_series_step": self.store.last_series_step(job_id),
                "snapshot_steps": self.store.snapshot_steps(job_id), "max_steps": self.limits.max_steps}

    # ------------------------------------------------------------------ polling and writing
    def _poll_all(self, timeout: float) -> bool:
        """Wait up to `timeout` for any worker's long poll, write what came; True when something came."""
        import ray
        from ray.exceptions import GetTimeoutError

        lost = worker_lost_errors()
        with self._cv:
            remotes = list(self._remote.values())
        refs, starting = {}, []
        for r in remotes:
            if r.start_ref is not None:
                ready, _ = ray.wait([r.start_ref], timeout=0)
                if not ready:
                    starting.append(r.start_ref)  # a new worker is still starting
                    continue
                try:
                    r.worker.pid = ray.get(r.start_ref)
                    r.start_ref = None
                except (*lost, GetTimeoutError) as e:
                    self._lost(r, e)
                    continue
                except Exception as e:  # the worker refused the job (busy): it is queued again
                    log.exception("job %s: start refused", r.job_id)
                    self._lost(r, e)
                    continue
            if r.poll_ref is None:
                r.poll_ref = r.worker.handle.poll.remote(r.ack, self.long_poll_s)
            refs[r.poll_ref] = r
        if not refs:
            if starting:
                ray.wait(starting, num_returns=1, timeout=timeout)
            return False
        ready, _ = ray.wait(list(refs), num_returns=1, timeout=timeout)
        if ready:
            ready, _ = ray.wait(list(refs), num_returns=len(refs), timeout=0)
        for ref in ready:
            r = refs[ref]
            r.poll_ref = None
            try:
                res = ray.get(ref)
            except lost as e:
                self._lost(r, e)
                continue
            self._apply(r, res)
        return bool(ready)

    def _apply(self, r: _Remote, res: dict) -> None:
        """Replay the pulled events on the store, in order; what the store cannot take now is pulled again later."""
        import ray

        job_id = r.job_id
        rows: list[dict] = []
        ended = None
        try:
            for seq, kind, payload in res["events"]:
                if seq <= r.ack:
                    continue
                if kind == "write":
                    name, args, kw = payload
                    if name not in WRITES:
                        raise ValueError(f"worker asked for {name!r}")
                    getattr(self.store, name)(*args, **kw)
                    if name == "add_series":
                        rows.extend(args[1])
                elif kind == "started":
                    log_started(job_id, payload.get("device"))
                    if payload.get("scene"):
                        r.sim = RemoteSim(r, payload["scene"])
                        self._notify("job_started", job_id, r.sim)
                elif kind == "param_change":
                    self._record_change(job_id, payload["step"], payload["changes"])
                elif kind == "ended":
                    ended = payload
                r.ack = seq
        except StorageError as e:
            log.error("job %s: the store cannot take the worker's writes (%s): pulled again later", job_id, e)
            self.worker_error = f"store: {e}"
            ended = None
        live = {k: res[k] for k in ("step", "params", "pending_params", "pending_from_step", "ms_per_step")}
        with self._cv:
            r.live = live
        if self._listeners:
            for row in rows:
                self._notify("step_done", job_id, r.sim, row)
        if ended is None:
            return
        outcome = dict(ended)
        if outcome["status"] != "interrupted":  # None where the job never got a simulation (a spec that cannot run)
            try:
                summary = ray.get(r.worker.handle.summary.remote(self.store.series(job_id)), timeout=120)
                if summary is not None:
                    # the scene as queued (mesh paths), not as sent (the meshes' triangles inline)
                    outcome["summary"] = summary | {"status": outcome["status"], "scene": r.spec.scene.model_dump()}
            except Exception:
                log.exception("job %s: summary", job_id)
        self._record_outcome(job_id, outcome)
        with self._cv:
            self._remote.pop(job_id, None)
            r.worker.job_id = None
        try:
            r.worker.handle.release.remote()
        except Exception:
            pass
        self._notify("job_ended", job_id, outcome["status"])

    def _record_change(self, job_id: int, step: int, changes: dict) -> None:
        """Once: an event pulled again after a head restart, or a change both pulled and remembered, is not doubled."""
        known: dict = {}
        for c in self.store.param_changes(job_id, after_step=step - 1):
            if c["step"] == step:
                known |= c["changes"]
        if any(known.get(k, object()) != v for k, v in changes.items()):
            self.store.add_param_change(job_id, step, changes)

    def _lost(self, r: _Remote, exc: Exception) -> None:
        """The worker died (process or node): the job is `interrupted` and, within `auto_resume`, queued again."""
        job_id = r.job_id
        log.warning("job %s: worker %s lost (%s): interrupted", job_id, r.worker.name, type(exc).__name__)
        with self._cv:
            self._remote.pop(job_id, None)
            # an actor only unreachable for a while (ActorUnavailableError) must not run the job beside its resumed copy
            self._kill(r.worker)
            was = (self.store.get_job(job_id) or {}).get("status")
            self.store.update_job(job_id, status="interrupted")
            self.lost_workers.append((job_id, f"{type(exc).__name__}: {exc}"[:300]))
            n = self._resumed.get(job_id, 0)
            if was == "running" and n < self.auto_resume:
                self._resumed[job_id] = n + 1
                self.store.set_status_if(job_id, ("interrupted",), "queued")
            self._cv.notify_all()
        self._notify("job_ended", job_id, "interrupted")

    # ------------------------------------------------------------------ commands
    def _call(self, r: _Remote, name: str, *args):
        import ray
        from ray.exceptions import GetTimeoutError

        try:
            if r.start_ref is not None:  # a command sent before the job's start could overtake it
                ray.get(r.start_ref, timeout=CALL_TIMEOUT_S)
            return ray.get(getattr(r.worker.handle, name).remote(*args), timeout=CALL_TIMEOUT_S)
        except (*worker_lost_errors(), GetTimeoutError) as e:
            raise Conflict(f"job {r.job_id}: its worker does not answer ({type(e).__name__}); "
                           "it resumes from its last checkpoint") from None

    def _held(self, job_id: int) -> _Remote | None:
        with self._cv:
            return self._remote.get(job_id)

    def _device_free_bytes(self) -> int | None:
        return None  # the cluster's devices are not seen from the head: the worker checks a job's memory

    def cancel(self, job_id: int) -> str:
        with self._cv:
            r = self._remote.get(job_id)
            if r is None:
                return super().cancel(job_id)
        self._call(r, "cancel")
        log.info("job %s: cancel asked (it stops within a step)", job_id)
        return "cancelling"

    def pause(self, job_id: int) -> str:
        with self._cv:
            r = self._remote.get(job_id)
            if r is None:
                return super().pause(job_id)
        if self._call(r, "pause") == "cancelling":
            raise Conflict(f"job {job_id} is being cancelled")
        self.store.set_status_if(job_id, ("running",), "paused")
        log.info("job %s paused", job_id)
        return "paused"

    def resume(self, job_id: int) -> str:
        with self._cv:
            r = self._remote.get(job_id)
            if r is None:
                return super().resume(job_id)
        self._call(r, "resume")
        self.store.set_status_if(job_id, ("paused",), "running")
        log.info("job %s resumed", job_id)
        return "running"

    def change_params(self, job_id: int, changes: dict) -> int:
        if not changes:
            raise Invalid("no parameter given")
        unknown = set(changes) - set(SolverParams.model_fields)
        if unknown:
            raise Invalid(f"unknown parameter(s): {', '.join(sorted(unknown))}")
        with self._cv:
            r = self._remote.get(job_id)
            if r is None:
                return super().change_params(job_id, changes)
        res = self._call(r, "change_params", dict(changes))
        if "error" in res:
            raise Invalid(res["error"])
        # durable before the answer: a worker lost after this point replays it at its step on resume
        self.store.add_param_change(job_id, int(res["step"]), dict(changes))
        log_params_changed(job_id, changes, int(res["step"]))
        return int(res["step"])

    def live(self, job_id: int) -> dict | None:
        with self._cv:
            r = self._remote.get(job_id)
            if r is None or not r.live:
                return None
            live = dict(r.live)
        live.setdefault("pending_params", None)
        live.setdefault("pending_from_step", None)
        live.setdefault("ms_per_step", None)
        eta = None
        if r.total is not None and live["ms_per_step"] is not None and self.store.get_job(job_id)["status"] == "running":
            eta = max(0, r.total - live["step"]) * live["ms_per_step"] / 1000.0
        live["eta_s"] = eta
        live["worker"] = r.worker.name
        return live

    def running_jobs(self) -> list[int]:
        with self._cv:
            return sorted(self._remote)

    def running_job(self) -> int | None:
        jobs = self.running_jobs()
        return jobs[0] if jobs else None

    def worker_pid(self, job_id: int) -> int | None:
        """The process id of the worker that runs the job (on its node); None until it started."""
        r = self._held(job_id)
        return r.worker.pid if r else None
