"""The job loop inside a Ray actor: one `JobWorker` per slot of the cluster (a GPU or a share of one).

A remote node cannot reach the head's SQLite file, so the worker keeps no state of its own beyond its
job: everything the embedded worker would write to the store (series rows, live parameter changes,
checkpoints, snapshots, the end) becomes an *event* in an outbox, numbered in order. The head pulls
them with `poll(ack)`; an event stays in the outbox until a later poll acknowledges its number, so a
head that dies between a pull and its write gets the same events again (their writes are idempotent).

The loop mirrors `JobManager._run`: commands (cancel, pause, parameter changes) take effect at the
next step boundary, live changes are recorded with the step at which they apply, the scheduled
changes recorded after the checkpoint are applied again at their steps. This module imports no Ray:
`server.ray_dispatch` wraps the class with `ray.remote`.
"""

from __future__ import annotations

import logging
import threading
import time

from pydantic import ValidationError

from solver import JobSpec, Simulation, SolverParams
from solver.errors import SimulationFailed, SolverError

from .specs import validation_message

log = logging.getLogger("dfsph.ray_worker")

# an idle worker that no head has polled for this long exits: a head that died for good leaks no GPU
ORPHAN_TIMEOUT_S = 600.0


def params_row(params: dict) -> dict:
    return {f"param_{k}": v for k, v in params.items()}


class JobWorker:
    """Runs one job at a time in a thread of the actor; every other method is a short command."""

    def __init__(self, device: str | None = None, max_particles: int | None = None, orphan_timeout_s: float = ORPHAN_TIMEOUT_S,
                 amount: float | None = None):
        import warp as wp

        wp.config.quiet = True
        self.device = device
        self.max_particles = max_particles
        self.orphan_timeout_s = orphan_timeout_s
        self.amount = amount  # the share of a GPU (or the CPUs) this actor holds, for a head that adopts it
        self._cv = threading.Condition()
        self._sim_lock = threading.Lock()  # a step and a frame gather never overlap (both use the sim's arrays)
        self._job_id: int | None = None
        self._sim: Simulation | None = None
        self._thread: threading.Thread | None = None
        self._outbox: list[tuple[int, str, object]] = []
        self._seq = 0
        self._gatherers: dict = {}
        self._last_poll = time.monotonic()
        self._reset_state()
        threading.Thread(target=self._watch_orphan, name="orphan-watch", daemon=True).start()

    def _reset_state(self) -> None:
        self.state = "idle"  # idle | building | running | paused | ended
        self.step = 0
        self.params: dict = {}
        self.pending: list[dict] = []
        self.applied_through = 0
        self.ms_per_step: float | None = None
        self.cancel_requested = False
        self.pause_requested = False
        self.interrupt_requested = False

    # ------------------------------------------------------------------ outbox
    def _emit(self, kind: str, payload) -> None:
        with self._cv:
            if kind == "checkpoint":  # only the newest checkpoint matters: drop an older one not yet pulled
                self._outbox = [e for e in self._outbox if e[1] != "checkpoint"]
            self._seq += 1
            self._outbox.append((self._seq, kind, payload))

    def poll(self, ack: int = 0) -> dict:
        """Events after `ack` (those up to it are dropped) and what only the worker knows: step, params, pending, speed."""
        with self._cv:
            self._last_poll = time.monotonic()
            self._outbox = [e for e in self._outbox if e[0] > ack]
            pending = {}
            for c in self.pending:
                pending |= c
            return {"job_id": self._job_id, "state": self.state, "events": list(self._outbox), "step": self.step,
                    "params": dict(self.params), "pending_params": pending or None,
                    "pending_from_step": self.applied_through + 1 if pending else None, "ms_per_step": self.ms_per_step}

    def _watch_orphan(self) -> None:
        import os

        while True:
            time.sleep(min(30.0, self.orphan_timeout_s / 4))
            with self._cv:
                idle = self.state in ("idle", "ended")
                unpolled = time.monotonic() - self._last_poll
            if idle and unpolled > self.orphan_timeout_s:
                log.warning("no head polled this worker for %.0f s: exiting", unpolled)
                os._exit(0)

    # ------------------------------------------------------------------ commands (the head calls these)
    def start(self, job: dict) -> int:
        """Take a job: {job_id, spec, checkpoint, scheduled {step: changes}, params, total, snapshot_interval,
        checkpoint_interval, snapshot_steps}; returns this worker's pid (so a test can kill the process)."""
        import os

        with self._cv:
            if self.state not in ("idle", "ended"):
                raise RuntimeError(f"worker busy with job {self._job_id}")
            self._release_locked()
            self._reset_state()
            self._job_id = int(job["job_id"])
            self.state = "building"
            self.params = dict(job["params"] or job["spec"].get("params", {}))
            self.applied_through = self.step = int(job["start_step"])
            self._outbox, self._seq = [], 0
        self._thread = threading.Thread(target=self._run_guarded, args=(job,), name=f"job-{job['job_id']}", daemon=True)
        self._thread.start()
        return os.getpid()

    def info(self) -> dict:
        """For a head that restarts: which job this worker holds, and in which state."""
        with self._cv:
            return {"job_id": self._job_id, "state": self.state, "amount": self.amount}

    def cancel(self) -> str:
        with self._cv:
            self.cancel_requested = True
            self._cv.notify_all()
            return "cancelling"

    def pause(self) -> str:
        with self._cv:
            if self.cancel_requested:
                return "cancelling"
            self.pause_requested = True
            return "paused"

    def resume(self) -> str:
        with self._cv:
            if self.pause_requested and not self.cancel_requested:
                self.pause_requested = False
                self._cv.notify_all()
            return "running"

    def interrupt(self) -> None:
        """The head shuts down: checkpoint at the next step boundary and end as `interrupted`."""
        with self._cv:
            self.interrupt_requested = True
            self._cv.notify_all()

    def change_params(self, changes: dict) -> dict:
        """Queue a change for the next step boundary: {"step": s} or {"error": message}."""
        with self._cv:
            if self.state not in ("building", "running", "paused"):
                return {"error": f"job {self._job_id} is no longer on this worker"}
            base = dict(self.params)
            for c in self.pending:
                base |= c
            try:
                SolverParams.model_validate(base | changes)
            except ValidationError as e:
                return {"error": validation_message(e)}
            self.pending.append(dict(changes))
            return {"step": self.applied_through + 1}

    def scene(self) -> dict | None:
        """What the viewer draws around the particles (the box, the solids, the spacing) and the frame size."""
        sim = self._sim
        if sim is None:
            return None
        return {"box_lo": [float(v) for v in sim.setup.box_lo], "box_hi": [float(v) for v in sim.setup.box_hi],
                "spacing": float(sim.setup.spacing), "capacity": int(sim.capacity),
                "initial_fluid": int(getattr(sim, "initial_fluid", sim.capacity)), "solids": sim.solids_info()}

    def frame(self, mode: str, max_points: int, dt: float | None = None):
        """A viewer frame of the running job, gathered between two steps (None when no job is held)."""
        from .viewer_frames import FrameGatherer

        with self._sim_lock:
            sim = self._sim
            if sim is None:
                return None
            g = self._gatherers.get(max_points)
            if g is None or g.sim is not sim:
                g = self._gatherers[max_points] = FrameGatherer(sim, max_points)
            return g.gather(mode, dt)

    def summary(self, rows: list[dict]) -> dict | None:
        """The job's summary over every stored row (also those of earlier segments, which only the head has)."""
        from .jobs import record_from_row

        sim = self._sim
        if sim is None:
            return None
        names = [s["name"] for s in sim.solids_info()]
        return sim.summary([record_from_row(r, names) for r in rows])

    def release(self) -> None:
        """Free the finished job's simulation (device memory) and its frame buffers."""
        with self._cv:
            if self.state in ("idle", "ended"):
                self._release_locked()
                self._job_id = None
                self.state = "idle"

    def _release_locked(self) -> None:
        with self._sim_lock:
            self._sim = None
            self._gatherers = {}

    # ------------------------------------------------------------------ the job loop (its own thread)
    def _run_guarded(self, job: dict) -> None:
        try:
            status, reason, step = self._run(job)
        except Exception as e:  # a bug ends the job as failed, never the worker
            log.exception("job %s failed", job["job_id"])
            status, reason, step = "failed", f"internal error: {type(e).__name__}: {e}", self.step + 1
        with self._cv:
            self._emit("ended", {"status": status, "reason": reason, "step": step})
            self.state = "ended"

    def _run(self, job: dict) -> tuple[str, str | None, int | None]:
        start = int(job["start_step"])
        scheduled = {int(k): v for k, v in (job.get("scheduled") or {}).items()}
        try:
            spec = JobSpec.model_validate(job["spec"])
            kw = {} if self.max_particles is None else {"max_particles": self.max_particles}
            sim = Simulation(spec, device=self.device, checkpoint=job.get("checkpoint"), **kw)
        except (SolverError, ValidationError) as e:
            return "failed", validation_message(e) if isinstance(e, ValidationError) else str(e), start + 1
        with self._sim_lock:
            self._sim = sim
        total = job.get("total")
        with self._cv:
            self.params = sim.params.model_dump()
            self.state = "paused" if self.pause_requested else "running"
        self._emit("started", {"params": self.params, "step": start, "device": sim.device, "scene": self.scene()})
        live_row = params_row(self.params)
        snapshot_every, checkpoint_every = job.get("snapshot_interval") or 0, job.get("checkpoint_interval") or 0
        have_snapshots = set(job.get("snapshot_steps") or ())

        def finished() -> bool:
            if total is not None:
                return sim.step_index >= total
            return sim.time >= spec.time - 1e-12

        try:
            while not finished():
                with self._cv:
                    if self.interrupt_requested:
                        self._checkpoint(sim)
                        return "interrupted", None, None
                    if self.cancel_requested:
                        break
                    if self.pause_requested:
                        self.state = "paused"
                        while self.pause_requested and not self.cancel_requested and not self.interrupt_requested:
                            self._cv.wait(1.0)
                        self.state = "running"
                        continue
                    s = sim.step_index + 1
                    changes = scheduled.pop(s, {})
                    live_changes = {}
                    for c in self.pending:
                        live_changes |= c
                    self.pending = []
                    self.applied_through = s
                if changes or live_changes:
                    sim.set_params(changes | live_changes)
                    if live_changes:
                        self._emit("param_change", {"step": s, "changes": live_changes})
                    with self._cv:
                        self.params = sim.params.model_dump()
                    live_row = params_row(self.params)
                with self._sim_lock:
                    t0 = time.perf_counter()
                    rec = sim.step()
                    wall_ms = 1000.0 * (time.perf_counter() - t0)
                row = rec.to_row()
                row["wall_ms"] = wall_ms
                row["params_changed"] = int(bool(changes or live_changes))
                row.update(live_row)
                self._emit("row", row)
                with self._cv:
                    self.step = rec.step
                    self.ms_per_step = wall_ms if self.ms_per_step is None else 0.9 * self.ms_per_step + 0.1 * wall_ms
                if snapshot_every and rec.step % snapshot_every == 0:
                    self._emit("snapshot", {"step": rec.step, "time": rec.time, "arrays": sim.snapshot()})
                    have_snapshots.add(rec.step)
                if checkpoint_every and rec.step % checkpoint_every == 0:
                    self._checkpoint(sim)
        except SimulationFailed as e:
            return "failed", e.reason, e.step
        except Exception as e:
            log.exception("job %s failed at step %s", job["job_id"], sim.step_index + 1)
            return "failed", f"{type(e).__name__}: {e}", sim.step_index + 1
        if sim.step_index > 0 and sim.step_index not in have_snapshots:  # the final state, for export
            self._emit("snapshot", {"step": sim.step_index, "time": sim.time, "arrays": sim.snapshot()})
        return ("cancelled" if self.cancel_requested else "done"), None, None

    def _checkpoint(self, sim: Simulation) -> None:
        self._emit("checkpoint", {"step": sim.step_index, "data": sim.checkpoint()})
