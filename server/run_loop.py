"""One job's run: build the simulation (from its checkpoint), step it to the end, keep its series,
checkpoints and snapshots in a sink, and obey the commands that arrive at each batch boundary.

It steps in batches (`Simulation.advance`): each ends at the next step after which something must happen (a
snapshot, a checkpoint, a scheduled parameter change, the end, the server's step cap) and takes about
`stepping.BATCH_WALL_S` of wall time, so that commands and live changes act within that.

`JobRun(job, sink, control, device=...).run()` is the whole loop and returns the job's outcome (the
fields of its final record); the caller records it. It does not care where it runs: the local worker
thread (`server.jobs.JobManager`) passes the `Store` as the sink and a control backed by its condition
variable; another dispatcher passes its own pair.

The sink (the `Store` methods the loop calls)::

    param_changes(job_id, after_step)   last_series_step(job_id)   series(job_id)
    add_series(job_id, rows, **job_fields)      rows and job fields in ONE transaction
    drop_series_after(job_id, step)             update_job(job_id, **fields)
    save_checkpoint(job_id, ckpt) -> step       load_checkpoint(job_id, step) -> dict | None
    prune_checkpoints(job_id, keep)             save_snapshot(job_id, step, time, snap)   snapshot_steps(job_id)

The control (`RunControl`): see its methods. Live parameter changes that `boundary` hands over must
already be recorded in the sink at that step (`add_param_change`) before the client was answered:
the loop applies them, a resume applies them again from the sink.

Durability: at a checkpoint of step s the checkpoint file is written (and flushed to disk) first,
then the series rows through s, the job's step and `checkpoint_step = s` are committed in one
transaction. A crash between the two leaves the store naming the previous checkpoint, whose file is
kept until the new one is committed. The checkpoint is built and its file written on the job's files
thread while the next batch runs (the state is copied off the device at s, on the loop's thread); the commit is the first
flush after the file is durable, whose rows reach past s (the next boundary, or at the latest the job's
end, a pause or a stop, which wait for it). A resume starts from the store's `checkpoint_step`, whose rows
are durable by construction, and drops the rows after it: checkpoint and series never disagree.
"""

from __future__ import annotations

import logging
import math
import time
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Protocol

from pydantic import ValidationError

from solver import JobSpec, Simulation
from solver.errors import SimulationFailed, SolverError
from solver.metrics import PHASES, StepRecord, bodies_of_row
from solver.simulation import estimate_memory

from .specs import validation_message
from .stepping import BatchPacer, finished, steps_before_end, steps_to_multiple
from .store import StorageError

log = logging.getLogger("dfsph.run")


class RunControl(Protocol):
    def started(self, start_step: int, params: dict, estimated_bytes: int) -> None:
        """The simulation is built at `start_step` with `params` in effect."""

    def boundary(self, step: int) -> tuple[str, dict]:
        """At the start of `step`: ("go", live changes to apply now) or ("cancel" | "pause" | "stop", {})."""

    def batch(self, first: int, last: int) -> int:
        """After a "go" at `first`: the loop would run steps `first`..`last` with no boundary between them. Returns
        the last step it may run: `first` alone where a live change queued since `boundary(first)` is due at
        `first + 1`; otherwise `last`, and changes queued from now on are due at `last + 1`."""

    def wait_paused(self) -> None:
        """Block while the job is paused (returns on resume, cancel or stop; `boundary` tells which)."""

    def stepped(self, step: int, wall_ms: float) -> None:
        """After each step (called for each step of a batch once the batch has run)."""

    def params_changed(self, params: dict) -> None:
        """The parameters in effect changed (at the step just begun)."""

    def job_started(self, sim: Simulation) -> None:
        """Listeners: the simulation is built (they may read it)."""

    def job_paused(self, sim: Simulation) -> None:
        """Listeners: the job pauses, between steps, on this thread (they may read it)."""

    def step_done(self, sim: Simulation, record: StepRecord) -> None:
        """Listeners: after each step, once its batch has run (`sim` is at the batch's last step); must be quick."""


def params_row(params: dict) -> dict:
    return {f"param_{k}": v for k, v in params.items()}


def record_from_row(row: dict, solid_names: list[str]) -> StepRecord:
    """Rebuild a StepRecord from a stored series row, so the summary covers steps of earlier segments."""
    forces = {n: tuple(row[f"force_{n}_{a}"] for a in "xyz") for n in solid_names if f"force_{n}_x" in row}
    torques = {n: tuple(row[f"torque_{n}_{a}"] for a in "xyz") for n in solid_names if f"torque_{n}_x" in row}
    front = row.get("front_x")
    return StepRecord(
        step=row["step"], time=row["time"], dt=row["dt"], ms_total=row["ms_total"],
        ms_phase={p: row.get(f"ms_{p}", 0.0) for p in PHASES},
        density_iterations=row["density_iterations"], divergence_iterations=row["divergence_iterations"],
        density_error=row["density_error"], divergence_error=row["divergence_error"],
        fluid=row["fluid"], lost=row["lost"], max_speed=row["max_speed"],
        front_x=None if front is None or (isinstance(front, float) and math.isnan(front)) else front,
        forces=forces, torques=torques, settling=bool(row.get("settling", 0)), ejected=int(row.get("ejected", 0)),
        emitted=int(row.get("emitted", 0)),
        returned=int(row.get("returned", 0)), past_walls=int(row.get("past_walls", 0)), inside_solids=int(row.get("inside_solids", 0)),
        penetration=float(row.get("penetration", 0.0)), bodies=bodies_of_row(row, solid_names),
        viscosity_iterations=row.get("viscosity_iterations"), viscosity_error=row.get("viscosity_error"),
    )


def _failed(reason: str, step: int | None, summary: dict | None = None) -> dict:
    out = {"status": "failed", "ended": time.time(), "failure_reason": reason, "failure_step": step}
    if summary is not None:
        out["summary"] = summary
    return out


class JobRun:
    keep_records = True  # the summary from this run's records where they are the whole job's (else: from the store)

    def __init__(self, job: dict, sink, control: RunControl, device: str, max_particles: int,
                 flush_interval: float = 0.25, max_steps: int | None = None):
        self.job = job
        self.job_id = int(job["id"])
        self.sink = sink
        self.control = control
        self.device = device
        self.max_particles = max_particles
        self.max_steps = max_steps  # the server's step cap: holds a time-based job however Δt adapts
        self.flush_interval = flush_interval  # seconds between series writes: polling sees rows this fresh
        self.buffer: list[dict] = []
        self.step = 0  # the last step with a row (a failing step advances the solver but leaves none)
        self.checkpoint_step = 0
        self.params: dict = {}
        self.records: list[StepRecord] | None = None
        self._files: ThreadPoolExecutor | None = None  # the checkpoint files' writes and prunes, in order
        self._writing: tuple[int, Future] | None = None  # the checkpoint being written: its step, its write

    # ------------------------------------------------------------------ start
    def _resume_point(self) -> tuple[int, dict | None]:
        """The store's checkpoint (its rows are durable); step 0 when its file is gone."""
        start = int(self.job["checkpoint_step"] or 0)
        if start <= 0:
            return 0, None
        durable = self.sink.last_series_step(self.job_id)
        ckpt = self.sink.load_checkpoint(self.job_id, start) if durable >= start else None
        if ckpt is None:
            log.warning("job %s: no usable checkpoint of step %s (rows through %s): starting again from step 0",
                        self.job_id, start, durable)
            return 0, None
        return start, ckpt

    def run(self) -> dict:
        """Run to the end (or to a command); returns the fields of the job's final record."""
        self._files = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"job{self.job_id}-files")
        try:
            return self._run()
        finally:
            self._files.shutdown(wait=True)  # no write of this job's files outlives its run

    def _run(self) -> dict:
        job_id = self.job_id
        start, ckpt = self._resume_point()
        self.sink.drop_series_after(job_id, start)
        self.step = self.checkpoint_step = start
        scheduled: dict[int, dict] = {}  # changes recorded after the checkpoint: applied again at their steps
        for c in self.sink.param_changes(job_id, after_step=start):
            scheduled[c["step"]] = scheduled.get(c["step"], {}) | c["changes"]
        try:
            spec = JobSpec.model_validate(self.job["spec"])
            sim = Simulation(spec, device=self.device, checkpoint=ckpt, max_particles=self.max_particles)
        except (SolverError, ValidationError) as e:
            return _failed(validation_message(e) if isinstance(e, ValidationError) else str(e), start + 1)
        self.params = sim.params.model_dump()
        self.control.started(start, self.params, estimate_memory(spec, self.device)["bytes"])
        self.sink.update_job(job_id, started=self.job["started"] or time.time(), params=self.params,
                             step=start, checkpoint_step=start)
        self.control.job_started(sim)
        total = self.job["total_steps"]
        progress_of = (lambda s: min(1.0, s / total)) if total is not None else (lambda s: min(1.0, sim.time / spec.time))
        self._progress_of = progress_of
        # this run's records, where they are all of the job's: the summary needs no read of the store then
        self.records = [] if start == 0 and self.keep_records else None

        self._live_row = params_row(self.params)
        self._last_flush = time.monotonic()
        snapshot_every, checkpoint_every = self.job["snapshot_interval"], self.job["checkpoint_interval"]
        pacer = BatchPacer()
        try:
            while not finished(sim, total):
                s = sim.step_index + 1
                command, live_changes = self.control.boundary(s)
                if command == "stop":
                    self._checkpoint(sim, wait=True)
                    return {"status": "interrupted"}
                if command == "cancel":
                    break
                if total is None and self.max_steps is not None and sim.step_index >= self.max_steps:
                    raise SimulationFailed(f"reached this server's limit of {self.max_steps:,} steps before "
                                           f"the simulated time {spec.time:g} s", s)
                if command == "pause":
                    self._flush(wait=True)
                    self.control.job_paused(sim)
                    self.control.wait_paused()
                    continue
                changes = scheduled.pop(s, {}) | live_changes
                if changes:
                    sim.set_params(changes)
                    self.params = sim.params.model_dump()
                    self.control.params_changed(self.params)
                    self._live_row = params_row(self.params)
                # ---- the batch: steps s..last
                last = self.control.batch(s, s - 1 + self._batch_steps(sim, total, scheduled, pacer))
                t0 = time.perf_counter()
                try:
                    recs = sim.advance(last - s + 1)
                except SimulationFailed as e:  # the steps before the failing one keep their rows
                    self._take(sim, e.records, bool(changes), time.perf_counter() - t0, len(e.records) + 1)
                    raise
                wall = time.perf_counter() - t0
                pacer.ran(len(recs), wall)
                self._take(sim, recs, bool(changes), wall, len(recs))
                if snapshot_every and sim.step_index % snapshot_every == 0:
                    self.sink.save_snapshot(job_id, sim.step_index, sim.time, sim.snapshot())
                if checkpoint_every and sim.step_index % checkpoint_every == 0:
                    self._checkpoint(sim)
                elif self._written() or time.monotonic() - self._last_flush > self.flush_interval:
                    self._flush()
        except SimulationFailed as e:
            self._flush(wait=True)
            return _failed(e.reason, e.step, self._summary(sim, "failed"))
        except StorageError as e:
            # a full disk is not the job's fault: its checkpoint and the rows up to it are intact, so it is left
            # interrupted, to be resumed from there once the store can write again (POST /jobs/{id}/resume)
            log.error("job %s: the store failed at step %s: %s; interrupted at its checkpoint (step %s)", job_id,
                      sim.step_index, e, self.checkpoint_step)
            return {"status": "interrupted", "failure_reason": f"the store could not write ({e}): resume the job once there "
                    f"is room, it goes on from its checkpoint at step {self.checkpoint_step}", "failure_step": sim.step_index}
        except Exception as e:
            log.exception("job %s failed at step %s", job_id, sim.step_index + 1)
            try:
                self._flush(wait=True)
            except StorageError:
                pass
            return _failed(f"{type(e).__name__}: {e}", sim.step_index + 1, self._summary(sim, "failed", quiet=True))
        status = "cancelled" if command == "cancel" else "done"
        if status == "done":  # all of it, an early end (`sim.ended`) included
            self._flush(progress=1.0, wait=True)
        else:
            self._flush(wait=True)
        if self.job["final_snapshot"] and sim.step_index > 0 and sim.step_index not in self.sink.snapshot_steps(job_id):
            self.sink.save_snapshot(job_id, sim.step_index, sim.time, sim.snapshot())  # the final state, for export
        return {"status": status, "ended": time.time(), "summary": self._summary(sim, status)}

    def _batch_steps(self, sim: Simulation, total: int | None, scheduled: dict, pacer: BatchPacer) -> int:
        """About the pacer's wall time of steps, ending at the first step after which something must happen: a
        snapshot, a checkpoint, the end, the server's step cap, or before a scheduled change."""
        i = sim.step_index
        k = min(pacer.steps(), steps_before_end(sim, total), steps_to_multiple(i, self.job["snapshot_interval"]),
                steps_to_multiple(i, self.job["checkpoint_interval"]))
        if total is None and self.max_steps is not None:
            k = min(k, self.max_steps - i)
        due = [c for c in scheduled if c > i + 1]
        if due:
            k = min(k, min(due) - (i + 1))
        return k

    def _take(self, sim: Simulation, recs: list[StepRecord], changed: bool, wall_s: float, ran: int) -> None:
        """The rows of a batch's records: each step's wall_ms is the batch's wall time over the `ran` steps it ran
        (the first of them carries `params_changed` where the batch began with a change)."""
        wall_ms = 1000.0 * wall_s / max(1, ran)
        for i, rec in enumerate(recs):
            row = rec.to_row()
            row["wall_ms"] = wall_ms
            row["params_changed"] = int(changed and i == 0)
            row.update(self._live_row)
            self.buffer.append(row)
            if self.records is not None:
                self.records.append(rec)
            self.step = rec.step
            self.control.stepped(rec.step, wall_ms)
            self.control.step_done(sim, rec)

    # ------------------------------------------------------------------ durable writes
    def _written(self) -> bool:
        """A checkpoint file is durable and waits for its commit."""
        return self._writing is not None and self._writing[1].done()

    def _flush(self, progress: float | None = None, wait: bool = False, **fields) -> None:
        """Commit the buffered rows with the job's step; with them `checkpoint_step`, where a checkpoint file is
        durable by now (`wait`: once the one being written is)."""
        written = None
        if self._writing is not None and (wait or self._writing[1].done()):
            write = self._writing[1]
            self._writing = None
            written = fields["checkpoint_step"] = write.result()  # a failed write (a full disk) raises its StorageError here
        progress = self._progress_of(self.step) if progress is None else progress
        self.sink.add_series(self.job_id, self.buffer, step=self.step, progress=progress, params=self.params, **fields)
        self.buffer.clear()
        self._last_flush = time.monotonic()
        if written is not None:
            previous, self.checkpoint_step = self.checkpoint_step, written
            self._files.submit(self.sink.prune_checkpoints, self.job_id, {written, previous})  # the older files go

    def _checkpoint(self, sim: Simulation, wait: bool = False) -> None:
        """The state of this step copied off the device now; the checkpoint built from that copy and its file written on
        the files thread; `_flush` commits it once the file is durable (`wait`: before returning)."""
        latest = self._writing[0] if self._writing is not None else self.checkpoint_step
        if sim.step_index != latest:
            if self._writing is not None:
                self._flush(wait=True)  # the one before first: the store names the checkpoints in their order
            build = sim.checkpoint_copy()
            self._writing = (sim.step_index, self._files.submit(lambda: self.sink.save_checkpoint(self.job_id, build())))
        if wait or self._writing is None:
            self._flush(wait=wait)

    def _summary(self, sim: Simulation, status: str, quiet: bool = False) -> dict | None:
        try:
            records = self.records
            if records is None:  # a resumed job: its earlier segments' steps are in the store only
                names = [s["name"] for s in sim.solids_info()]
                records = [record_from_row(r, names) for r in self.sink.series(self.job_id)]
            summary = sim.summary(records)
        except Exception:
            if not quiet:
                raise
            log.exception("job %s: no summary", self.job_id)
            return None
        summary["status"] = status
        return summary
