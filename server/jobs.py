"""The job queue and the one worker thread that owns the Warp device.

`JobManager` is the only door to the simulations: the REST routes and the viewer call its small
command interface and never touch Warp arrays.

Commands (any thread)::

    submit(spec, snapshot_interval=0, checkpoint_interval=..., experiment_id=None) -> job id
    cancel(id)        a running job stops at the next step boundary (within one step)
    pause(id) / resume(id)   resume also re-queues an `interrupted` job from its last checkpoint
    change_params(id, changes) -> the step at which they take effect
    live(id) -> dict | None  step, params in effect, pending changes, ETA of the running job

Lifecycle: queued → running ⇄ paused → done | failed | cancelled; a job that was running when the
process died is marked `interrupted` at start-up (resume re-queues it). The worker runs queued jobs
one after another in id order and sleeps when there is none. Any exception inside a job (a
`SimulationFailed`, a bad spec, a bug) ends that job as `failed` with the reason and the step; the
worker carries on with the next job. A paused job keeps the device: the queue waits behind it.

Parameter changes go through one path: they are validated against the parameters in effect,
queued, and applied by the worker at the next step boundary with `sim.set_params`; each is
recorded in the store with its step, and every series row carries the live values (`param_<name>`)
and `params_changed` = 1 on the step where a change took effect. After a resume from a checkpoint the
changes recorded after it are applied again at their steps, so the run replays exactly.

Listeners (the viewer)::

    manager.add_listener(obj)    # obj may define any of:
        obj.job_started(job_id, sim)            # worker thread, after the Simulation is built
        obj.step_done(job_id, sim, record)      # worker thread, after each step (StepRecord)
        obj.job_ended(job_id, status)           # worker thread, status in done/failed/cancelled/interrupted
    manager.remove_listener(obj)

They run on the worker thread, so they may read `sim` (e.g. `sim.snapshot()`), but must be quick:
the next step waits for them. With no listener the cost per step is one empty-list test. A
listener's exception is logged and ignored; it never fails a job.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass, field

from pydantic import ValidationError

from solver import JobSpec, Simulation, SolverParams
from solver.errors import SimulationFailed, SolverError
from solver.metrics import PHASES, StepRecord
from solver.simulation import DEFAULT_MAX_PARTICLES, estimate_memory, free_memory, list_index_limit, resolve_device

from . import results
from .specs import validation_message
from .store import FINISHED, Store

log = logging.getLogger("dfsph.jobs")

DEFAULT_CHECKPOINT_INTERVAL = 500


class JobError(Exception):
    """A command the manager refuses; `status_code` is the HTTP status the routes answer with."""

    status_code = 400

    def __init__(self, message: str):
        super().__init__(message)
        self.message = message


class NotFound(JobError):
    status_code = 404


class Conflict(JobError):
    status_code = 409


class Invalid(JobError):
    status_code = 422


class TooLarge(JobError):
    status_code = 413


@dataclass
class _Active:
    """The job the worker holds; guarded by the manager's condition variable."""

    job_id: int
    total: int | None
    params: dict
    applied_through: int  # the last step whose start took the pending changes
    step: int = 0
    pending: list[dict] = field(default_factory=list)
    cancel: bool = False
    pause: bool = False
    ms_per_step: float | None = None  # moving average of the worker's wall time per step
    estimated_bytes: int = 0


def params_row(params: dict) -> dict:
    return {f"param_{k}": v for k, v in params.items()}


def record_from_row(row: dict, solid_names: list[str]) -> StepRecord:
    """Rebuild a StepRecord from a stored series row, so the summary covers steps of earlier segments."""
    forces = {n: tuple(row[f"force_{n}_{a}"] for a in "xyz") for n in solid_names if f"force_{n}_x" in row}
    front = row.get("front_x")
    return StepRecord(
        step=row["step"], time=row["time"], dt=row["dt"], ms_total=row["ms_total"],
        ms_phase={p: row.get(f"ms_{p}", 0.0) for p in PHASES},
        density_iterations=row["density_iterations"], divergence_iterations=row["divergence_iterations"],
        density_error=row["density_error"], divergence_error=row["divergence_error"],
        fluid=row["fluid"], lost=row["lost"], max_speed=row["max_speed"],
        front_x=None if front is None or (isinstance(front, float) and math.isnan(front)) else front,
        forces=forces, settling=bool(row.get("settling", 0)), ejected=int(row.get("ejected", 0)),
        returned=int(row.get("returned", 0)),
    )


class JobManager:
    def __init__(self, store: Store, device: str | None = None, max_particles: int = DEFAULT_MAX_PARTICLES,
                 max_steps: int | None = None, flush_interval: float = 0.25):
        self.store = store
        self.device = resolve_device(device)
        self.max_particles = max_particles
        self.max_steps = max_steps
        self.flush_interval = flush_interval  # seconds between series writes: polling sees rows this fresh
        self._cv = threading.Condition()
        self._active: _Active | None = None
        self._listeners: list = []
        self._stop = False
        self._thread: threading.Thread | None = None
        self.interrupted_at_start = store.mark_interrupted()

    # ------------------------------------------------------------------ worker control
    def start(self) -> None:
        if self._thread is None:
            with self._cv:
                self._stop = False
            self._thread = threading.Thread(target=self._work, name="dfsph-worker", daemon=True)
            self._thread.start()

    def stop(self, timeout: float = 30.0) -> None:
        """Stop the worker; a running job is checkpointed and left `interrupted` (resumable)."""
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def add_listener(self, obj) -> None:
        self._listeners = [*self._listeners, obj]  # copy-on-write: the worker iterates without a lock

    def remove_listener(self, obj) -> None:
        self._listeners = [x for x in self._listeners if x is not obj]

    def _notify(self, name: str, *args) -> None:
        for obj in self._listeners:
            fn = getattr(obj, name, None)
            if fn is None:
                continue
            try:
                fn(*args)
            except Exception:
                log.exception("listener %r.%s failed", obj, name)

    # ------------------------------------------------------------------ commands
    def check_spec(self, spec: JobSpec) -> dict:
        """Refuse, before queueing, a job that cannot run here: too long, too many particles, too big for the device."""
        n = spec.n_steps()
        if self.max_steps is not None:
            worst = n if n is not None else math.ceil(spec.time / spec.params.dt_min)
            if worst > self.max_steps:
                raise TooLarge(f"job has up to {worst:,} steps, more than this server's limit of {self.max_steps:,}")
        try:
            est = estimate_memory(spec)
        except (ArithmeticError, ValueError, MemoryError) as e:
            raise Invalid(f"scene cannot be sized: {e}") from None
        if est["fluid"] <= 0:
            raise Invalid("the scene holds no fluid particle")
        if est["fluid"] > self.max_particles:
            raise TooLarge(f"scene has {est['fluid']:,} fluid particles, more than this server's limit of {self.max_particles:,}")
        too_long = list_index_limit(spec, est["fluid"])
        if too_long:
            raise TooLarge(too_long)
        free = self._device_free_bytes()
        if free is not None and est["bytes"] > 0.9 * free:
            raise TooLarge(f"scene needs about {est['bytes'] / 2**30:.2f} GiB on {self.device} "
                           f"({est['fluid']:,} fluid particles) but only {free / 2**30:.2f} GiB is free")
        return est

    def _device_free_bytes(self) -> int | None:
        """Device memory a new job may take; None where the head cannot see the device (a Ray worker checks it)."""
        with self._cv:
            held = self._active.estimated_bytes if self._active else 0
        return free_memory(self.device) + held  # the running job's memory is free again by the time this one starts

    def submit(self, spec: JobSpec, snapshot_interval: int = 0, checkpoint_interval: int = DEFAULT_CHECKPOINT_INTERVAL,
               experiment_id: int | None = None) -> int:
        self.check_spec(spec)
        job_id = self.store.add_job(spec.model_dump(mode="json"), spec.n_steps(), snapshot_interval, checkpoint_interval,
                                    experiment_id)
        with self._cv:
            self._cv.notify_all()
        return job_id

    def _job(self, job_id: int) -> dict:
        job = self.store.get_job(job_id)
        if job is None:
            raise NotFound(f"no job {job_id}")
        return job

    def cancel(self, job_id: int) -> str:
        with self._cv:
            a = self._active
            if a and a.job_id == job_id:
                a.cancel = True
                self._cv.notify_all()
                return "cancelling"
            job = self._job(job_id)
            if job["status"] in FINISHED:
                raise Conflict(f"job {job_id} is already {job['status']}")
            self.store.set_status_if(job_id, ("queued", "paused", "interrupted"), "cancelled", ended=time.time())
            return "cancelled"

    def pause(self, job_id: int) -> str:
        with self._cv:
            a = self._active
            if a and a.job_id == job_id:
                if a.cancel:
                    raise Conflict(f"job {job_id} is being cancelled")
                a.pause = True
                self.store.update_job(job_id, status="paused")
                return "paused"
            job = self._job(job_id)
            if job["status"] in ("queued", "paused"):
                self.store.set_status_if(job_id, ("queued", "paused"), "paused")
                return "paused"
            raise Conflict(f"job {job_id} is {job['status']}: only queued or running jobs can be paused")

    def resume(self, job_id: int) -> str:
        with self._cv:
            a = self._active
            if a and a.job_id == job_id:
                if a.pause and not a.cancel:
                    a.pause = False
                    self.store.update_job(job_id, status="running")
                    self._cv.notify_all()
                return "running"
            job = self._job(job_id)
            if job["status"] in ("paused", "interrupted"):
                self.store.set_status_if(job_id, ("paused", "interrupted"), "queued")
                self._cv.notify_all()
                return "queued"
            if job["status"] == "queued":
                return "queued"
            raise Conflict(f"job {job_id} is {job['status']}: only paused or interrupted jobs can be resumed")

    def change_params(self, job_id: int, changes: dict) -> int:
        """Queue a partial change of the live parameters; returns the step at which it takes effect."""
        if not changes:
            raise Invalid("no parameter given")
        unknown = set(changes) - set(SolverParams.model_fields)
        if unknown:
            raise Invalid(f"unknown parameter(s): {', '.join(sorted(unknown))}")
        with self._cv:
            a = self._active
            if a and a.job_id == job_id:
                base = a.params
                for c in a.pending:
                    base = base | c
                self._validate(base | changes)
                a.pending.append(dict(changes))
                return a.applied_through + 1
            job = self._job(job_id)
            if job["status"] in FINISHED:
                raise Conflict(f"job {job_id} is {job['status']}: its parameters can no longer change")
            # not on the worker: recorded now, applied when the job (re)starts from its checkpoint
            step = job["checkpoint_step"] + 1
            base = dict(job["params"] or job["spec"]["params"])
            for c in self.store.param_changes(job_id, after_step=job["checkpoint_step"]):
                base |= c["changes"]
            self._validate(base | changes)
            self.store.add_param_change(job_id, step, dict(changes))
            return step

    @staticmethod
    def _validate(params: dict) -> None:
        try:
            SolverParams.model_validate(params)
        except ValidationError as e:
            raise Invalid(validation_message(e)) from None

    def live(self, job_id: int) -> dict | None:
        """What only the worker knows about the running job: step, parameters in effect, pending changes, ETA."""
        with self._cv:
            a = self._active
            if not a or a.job_id != job_id:
                return None
            eta = None
            if a.total is not None and a.ms_per_step is not None and not a.pause:
                eta = max(0, a.total - a.step) * a.ms_per_step / 1000.0
            pending = {}
            for c in a.pending:
                pending |= c
            return {"step": a.step, "params": dict(a.params), "pending_params": pending or None,
                    "pending_from_step": a.applied_through + 1 if pending else None,
                    "ms_per_step": a.ms_per_step, "eta_s": eta}

    def queue_length(self) -> int:
        return self.store.count_jobs("queued")

    def running_job(self) -> int | None:
        with self._cv:
            return self._active.job_id if self._active else None

    def running_jobs(self) -> list[int]:
        """Every job a worker holds (one here; as many as the cluster runs with Ray)."""
        job = self.running_job()
        return [] if job is None else [job]

    # ------------------------------------------------------------------ the worker
    def _work(self) -> None:
        while True:
            with self._cv:
                job_id = None
                while not self._stop:
                    job_id = self.store.next_queued()
                    if job_id is not None and self.store.set_status_if(job_id, ("queued",), "running"):
                        break
                    job_id = None
                    self._cv.wait(1.0)
                if self._stop:
                    return
                job = self.store.get_job(job_id)
                self._active = _Active(job_id, job["total_steps"], dict(job["params"] or {}), job["checkpoint_step"],
                                       step=job["checkpoint_step"])
            status = "failed"
            try:
                status = self._run(job)
            except Exception as e:  # a bug must end this job, never the worker
                log.exception("job %s failed", job_id)
                self._finish(job_id, "failed", reason=f"internal error: {type(e).__name__}: {e}")
            finally:
                with self._cv:
                    self._active = None
                self._notify("job_ended", job_id, status)

    def _finish(self, job_id: int, status: str, reason: str | None = None, step: int | None = None,
                summary: dict | None = None) -> None:
        fields = {"status": status, "ended": time.time()}
        if reason is not None:
            fields |= {"failure_reason": reason, "failure_step": step}
        if summary is not None:
            fields["summary"] = summary
        self.store.update_job(job_id, **fields)

    def _run(self, job: dict) -> str:
        job_id = job["id"]
        a = self._active
        job_dir = self.store.job_dir(job_id)
        ckpt = results.load_checkpoint(job_dir) if job["checkpoint_step"] > 0 else None
        start = int(ckpt["step"]) if ckpt else 0
        self.store.drop_series_after(job_id, start)
        scheduled: dict[int, dict] = {}  # changes recorded after the checkpoint: applied again at their steps
        for c in self.store.param_changes(job_id, after_step=start):
            scheduled[c["step"]] = scheduled.get(c["step"], {}) | c["changes"]
        try:
            spec = JobSpec.model_validate(job["spec"])
            sim = Simulation(spec, device=self.device, checkpoint=ckpt, max_particles=self.max_particles)
        except (SolverError, ValidationError) as e:
            reason = validation_message(e) if isinstance(e, ValidationError) else str(e)
            self._finish(job_id, "failed", reason=reason, step=start + 1)
            return "failed"
        est = estimate_memory(spec)
        with self._cv:
            a.params = sim.params.model_dump()
            a.applied_through = start
            a.step = start
            a.estimated_bytes = est["bytes"]
        self.store.update_job(job_id, started=job["started"] or time.time(), params=a.params)
        self._notify("job_started", job_id, sim)
        live_row = params_row(a.params)
        buffer: list[dict] = []
        last_flush = time.monotonic()
        progress_of = self._progress_fn(spec, a.total)

        def flush(extra: dict | None = None):
            nonlocal last_flush
            self.store.add_series(job_id, buffer)
            buffer.clear()
            # a.step, not sim.step_index: a failing step advances the index but leaves no row
            self.store.update_job(job_id, step=a.step, progress=progress_of(a.step, sim), params=a.params, **(extra or {}))
            last_flush = time.monotonic()

        def finished() -> bool:
            if a.total is not None:
                return sim.step_index >= a.total
            return sim.time >= spec.time - 1e-12

        try:
            while not finished():
                # ---- the step boundary: commands take effect here
                with self._cv:
                    if self._stop:
                        flush({"checkpoint_step": self._checkpoint(job_dir, sim)})
                        self._finish(job_id, "interrupted")
                        return "interrupted"
                    if a.cancel:
                        break
                    if a.pause:
                        flush()
                        while a.pause and not a.cancel and not self._stop:
                            self._cv.wait(1.0)
                        continue
                    s = sim.step_index + 1
                    changes = scheduled.pop(s, {})
                    live_changes = {}
                    for c in a.pending:
                        live_changes |= c
                    a.pending = []
                    a.applied_through = s
                if changes or live_changes:
                    sim.set_params(changes | live_changes)
                    if live_changes:
                        self.store.add_param_change(job_id, s, live_changes)
                    new_params = sim.params.model_dump()
                    with self._cv:
                        a.params = new_params
                    live_row = params_row(new_params)
                # ---- the step
                t0 = time.perf_counter()
                rec = sim.step()
                wall_ms = 1000.0 * (time.perf_counter() - t0)
                row = rec.to_row()
                row["wall_ms"] = wall_ms
                row["params_changed"] = int(bool(changes or live_changes))
                row.update(live_row)
                buffer.append(row)
                a.step = rec.step
                a.ms_per_step = wall_ms if a.ms_per_step is None else 0.9 * a.ms_per_step + 0.1 * wall_ms
                if self._listeners:
                    self._notify("step_done", job_id, sim, rec)
                if job["snapshot_interval"] and rec.step % job["snapshot_interval"] == 0:
                    results.save_snapshot(job_dir, rec.step, rec.time, sim.snapshot())
                if job["checkpoint_interval"] and rec.step % job["checkpoint_interval"] == 0:
                    flush({"checkpoint_step": self._checkpoint(job_dir, sim)})
                elif time.monotonic() - last_flush > self.flush_interval:
                    flush()
        except SimulationFailed as e:
            flush()
            self._finish(job_id, "failed", reason=e.reason, step=e.step, summary=self._summary(job_id, sim, "failed"))
            return "failed"
        except Exception as e:
            log.exception("job %s failed at step %s", job_id, sim.step_index + 1)
            flush()
            self._finish(job_id, "failed", reason=f"{type(e).__name__}: {e}", step=sim.step_index + 1,
                         summary=self._summary(job_id, sim, "failed"))
            return "failed"
        status = "cancelled" if a.cancel else "done"
        flush()
        if sim.step_index > 0 and sim.step_index not in results.snapshot_steps(job_dir):
            results.save_snapshot(job_dir, sim.step_index, sim.time, sim.snapshot())  # the final state, for export
        self._finish(job_id, status, summary=self._summary(job_id, sim, status))
        return status

    @staticmethod
    def _progress_fn(spec: JobSpec, total: int | None):
        if total is not None:
            return lambda step, sim: min(1.0, step / total)
        return lambda step, sim: min(1.0, sim.time / spec.time)

    def _checkpoint(self, job_dir, sim: Simulation) -> int:
        results.save_checkpoint(job_dir, sim.checkpoint())
        return sim.step_index

    def _summary(self, job_id: int, sim: Simulation, status: str) -> dict:
        names = [s["name"] for s in sim.solids_info()]
        records = [record_from_row(r, names) for r in self.store.series(job_id)]
        summary = sim.summary(records)
        summary["status"] = status
        return summary
