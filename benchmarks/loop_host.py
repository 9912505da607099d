"""The server's run loop's own host time (docs/server.md, "Host time of a job"): a job of the case's spec run by
`server.run_loop.JobRun` on a real `Store`, whose `Simulation.advance` runs real steps at first and then hands out
those steps' records again after a wait of `device_ms` a step (the device's time, which the host spends waiting),
so that the loop's batches, rows, series writes, checkpoints, final snapshot and summary are the real job's.

- `loop_host`: per job (median of `repeats` jobs, the first unmeasured), the loop thread's time outside `advance` and
  the set-up (`host_ms`), and of it the rows (`rows_ms`), the series writes (`series_ms`), the checkpoints' copies on
  the loop's thread (`checkpoint_ms`), the final snapshot (`snapshot_ms`) and the summary (`summary_ms`).

On a GPU host the copies off the device are real (the simulation is on the case's device); the steps are not timed.
"""

from __future__ import annotations

import dataclasses
import statistics
import tempfile
import time
from collections import defaultdict
from contextlib import ExitStack
from pathlib import Path
from unittest import mock

from server import run_loop
from server.job_extras import JobExtras
from server.store import Store
from solver import JobSpec, Simulation

from .cases import case_job
from .harness import Measured
from .measures import Context, Metric


class _Go:
    """A `RunControl` that never stops the job: every boundary "go", every batch as asked."""

    def started(self, start_step, params, estimated_bytes): ...
    def boundary(self, step): return "go", {}
    def batch(self, first, last): return last
    def wait_paused(self): ...
    def stepped(self, step, wall_ms): ...
    def params_changed(self, params): ...
    def job_started(self, sim): ...
    def job_paused(self, sim): ...
    def step_done(self, sim, record): ...


def _replaying(real_steps: int, device_ms: float, in_advance: list):
    class Replaying(Simulation):
        """Real steps first, then their records again (step and time moved on) after `device_ms` a step."""

        pool: list = []

        def advance(self, n):
            t0 = time.perf_counter()
            try:
                if len(self.pool) < real_steps:
                    recs = super().advance(n)
                    self.pool.extend(recs)
                    return recs
                out = []
                for _ in range(n):
                    rec = self.pool[self.step_index % len(self.pool)]
                    self.step_index += 1
                    self.time += rec.dt
                    out.append(dataclasses.replace(rec, step=self.step_index, time=self.time))
                time.sleep(n * device_ms / 1000)
                return out
            finally:
                in_advance[0] += time.perf_counter() - t0

    return Replaying


def loop_host(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    js = JobSpec.model_validate(case_job(spec, s))
    extras = JobExtras(**s.get("extras", {}))
    in_advance, built = [0.0], [0.0]
    Replaying = _replaying(s.get("real_steps", 3), s.get("device_ms", 1.646), in_advance)
    pieces: dict[str, float] = defaultdict(float)

    def timed(owner, name: str, piece: str):
        original = getattr(owner, name)

        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return original(*a, **k)
            finally:
                pieces[piece] += time.perf_counter() - t0
        return mock.patch.object(owner, name, wrapper)

    def build(*a, **k):
        t0 = time.perf_counter()
        sim = Replaying(*a, **k)
        built[0] = time.perf_counter() - t0
        return sim

    jobs = []
    with tempfile.TemporaryDirectory(prefix="dfsph-loop-") as data, ExitStack() as patches:
        for p in (mock.patch.object(run_loop, "Simulation", build), timed(run_loop.JobRun, "_take", "rows"),
                  timed(Store, "add_series", "series"), timed(Replaying, "checkpoint_copy", "checkpoint"),
                  timed(Replaying, "snapshot", "snapshot"), timed(Store, "save_snapshot", "snapshot"),
                  timed(Replaying, "summary", "summary")):
            patches.enter_context(p)
        store = Store(Path(data))
        for k in range(s.get("repeats", 3) + 1):
            job_id = store.add_job(js.model_dump(mode="json"), js.n_steps(), extras)
            store.set_status_if(job_id, ("queued",), "running")
            pieces.clear()
            in_advance[0] = 0.0
            t0 = time.perf_counter()
            out = run_loop.JobRun(store.get_job(job_id), store, _Go(), device=ctx.device, max_particles=None).run()
            wall = time.perf_counter() - t0
            if out["status"] != "done":
                raise RuntimeError(f"the job ended {out['status']}: {out.get('failure_reason')}")
            if k:  # the first builds and loads the kernels
                jobs.append({"host": wall - in_advance[0] - built[0], **pieces, "steps": store.get_job(job_id)["step"]})
        store.close()
    ms = lambda key: Measured.of([1000 * j.get(key, 0.0) for j in jobs])  # noqa: E731
    return [("host_ms", ms("host"), "ms", "lower"), ("rows_ms", ms("rows"), "ms", "lower"),
            ("series_ms", ms("series"), "ms", "lower"), ("checkpoint_ms", ms("checkpoint"), "ms", "lower"),
            ("snapshot_ms", ms("snapshot"), "ms", "lower"), ("summary_ms", ms("summary"), "ms", "lower"),
            ("steps", statistics.median(j["steps"] for j in jobs), "", "")]


MEASURES = {"loop_host": loop_host}
