"""The lab's durable state: SQLite (standard library, WAL) in a data directory, result files beside it.

Layout of a data directory::

    DIR/lab.sqlite3              jobs, parameter changes, per-step series, experiments
    DIR/jobs/<id>/checkpoint.npz the job's last checkpoint (see `server.results`)
    DIR/jobs/<id>/snapshots/     particle snapshots step_<n>.npz

One connection is shared by the worker thread and the request threads behind a lock: writes are
short (the worker batches series rows), and WAL lets a crash lose at most the unflushed batch.
"""

from __future__ import annotations

import json
import math
import sqlite3
import threading
import time
from pathlib import Path

STATUSES = ("queued", "running", "paused", "done", "failed", "cancelled", "interrupted")
FINISHED = ("done", "failed", "cancelled")

SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    status TEXT NOT NULL,
    spec TEXT NOT NULL,
    created REAL NOT NULL,
    started REAL,
    ended REAL,
    step INTEGER NOT NULL DEFAULT 0,
    total_steps INTEGER,
    progress REAL NOT NULL DEFAULT 0,
    params TEXT,
    failure_reason TEXT,
    failure_step INTEGER,
    summary TEXT,
    snapshot_interval INTEGER NOT NULL DEFAULT 0,
    checkpoint_interval INTEGER NOT NULL DEFAULT 0,
    checkpoint_step INTEGER NOT NULL DEFAULT 0,
    experiment_id INTEGER
);
CREATE INDEX IF NOT EXISTS jobs_status ON jobs(status);
CREATE TABLE IF NOT EXISTS param_changes (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    job_id INTEGER NOT NULL,
    step INTEGER NOT NULL,
    changes TEXT NOT NULL,
    requested REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS param_changes_job ON param_changes(job_id, step);
CREATE TABLE IF NOT EXISTS series (
    job_id INTEGER NOT NULL,
    step INTEGER NOT NULL,
    row TEXT NOT NULL,
    PRIMARY KEY (job_id, step)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS experiments (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    created REAL NOT NULL,
    base TEXT NOT NULL,
    sweep TEXT NOT NULL,
    repeats INTEGER NOT NULL,
    configs TEXT NOT NULL,
    job_ids TEXT NOT NULL
);
"""

_JSON_COLUMNS = ("spec", "params", "summary")


def finite(value):
    """NaN and ±inf become None, recursively: strict JSON (browsers' JSON.parse) has no NaN."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value


def _dumps(value) -> str:
    # numpy scalars (np.float64 in solids' centres, …) become plain floats
    return json.dumps(finite(value), default=float)


class Store:
    def __init__(self, data_dir: str | Path):
        self.root = Path(data_dir).resolve()
        self.root.mkdir(parents=True, exist_ok=True)
        (self.root / "jobs").mkdir(exist_ok=True)
        self._lock = threading.RLock()
        self._db = sqlite3.connect(self.root / "lab.sqlite3", check_same_thread=False, isolation_level=None)
        self._db.row_factory = sqlite3.Row
        with self._lock:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")  # durable at checkpoints of the WAL; fast per commit
            self._db.executescript(SCHEMA)

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def _exec(self, sql: str, args=()) -> sqlite3.Cursor:
        with self._lock:
            return self._db.execute(sql, args)

    # ------------------------------------------------------------------ files
    def job_dir(self, job_id: int) -> Path:
        """The job's folder; built from an integer id only, so it cannot leave the data directory."""
        path = (self.root / "jobs" / str(int(job_id))).resolve()
        if self.root not in path.parents:
            raise ValueError("job folder outside the data directory")
        return path

    # ------------------------------------------------------------------ jobs
    def add_job(self, spec: dict, total_steps: int | None, snapshot_interval: int, checkpoint_interval: int,
                experiment_id: int | None = None, status: str = "queued") -> int:
        cur = self._exec(
            "INSERT INTO jobs (status, spec, created, total_steps, params, snapshot_interval, checkpoint_interval, experiment_id)"
            " VALUES (?,?,?,?,?,?,?,?)",
            (status, _dumps(spec), time.time(), total_steps, _dumps(spec.get("params", {})), snapshot_interval,
             checkpoint_interval, experiment_id),
        )
        return int(cur.lastrowid)

    def _job_from_row(self, row: sqlite3.Row) -> dict:
        job = dict(row)
        for k in _JSON_COLUMNS:
            if job.get(k) is not None:
                job[k] = json.loads(job[k])
        return job

    def get_job(self, job_id: int) -> dict | None:
        row = self._exec("SELECT * FROM jobs WHERE id=?", (job_id,)).fetchone()
        return self._job_from_row(row) if row else None

    def list_jobs(self, status: str | None = None, limit: int = 100, offset: int = 0) -> list[dict]:
        if status:
            rows = self._exec("SELECT * FROM jobs WHERE status=? ORDER BY id LIMIT ? OFFSET ?", (status, limit, offset))
        else:
            rows = self._exec("SELECT * FROM jobs ORDER BY id LIMIT ? OFFSET ?", (limit, offset))
        return [self._job_from_row(r) for r in rows.fetchall()]

    def count_jobs(self, status: str) -> int:
        return int(self._exec("SELECT COUNT(*) FROM jobs WHERE status=?", (status,)).fetchone()[0])

    def next_queued(self) -> int | None:
        row = self._exec("SELECT id FROM jobs WHERE status='queued' ORDER BY id LIMIT 1").fetchone()
        return int(row[0]) if row else None

    def update_job(self, job_id: int, **fields) -> None:
        if not fields:
            return
        for k in _JSON_COLUMNS:
            if k in fields and fields[k] is not None:
                fields[k] = _dumps(fields[k])
        cols = ", ".join(f"{k}=?" for k in fields)
        self._exec(f"UPDATE jobs SET {cols} WHERE id=?", (*fields.values(), job_id))

    def set_status_if(self, job_id: int, allowed: tuple[str, ...], status: str, **fields) -> bool:
        """Compare-and-set of the status: True when the job was in one of `allowed`."""
        with self._lock:
            job = self._exec("SELECT status FROM jobs WHERE id=?", (job_id,)).fetchone()
            if not job or job["status"] not in allowed:
                return False
            self.update_job(job_id, status=status, **fields)
            return True

    def mark_interrupted(self) -> list[int]:
        """At start-up: jobs that were running (or paused inside the worker) when the process died."""
        with self._lock:
            rows = self._exec("SELECT id FROM jobs WHERE status='running' OR (status='paused' AND started IS NOT NULL)").fetchall()
            ids = [int(r[0]) for r in rows]
            for i in ids:
                self.update_job(i, status="interrupted")
            return ids

    # ------------------------------------------------------------------ parameter changes
    def add_param_change(self, job_id: int, step: int, changes: dict) -> None:
        self._exec("INSERT INTO param_changes (job_id, step, changes, requested) VALUES (?,?,?,?)",
                   (job_id, step, _dumps(changes), time.time()))

    def param_changes(self, job_id: int, after_step: int = -1) -> list[dict]:
        rows = self._exec("SELECT step, changes, requested FROM param_changes WHERE job_id=? AND step>? ORDER BY id",
                          (job_id, after_step)).fetchall()
        return [{"step": r["step"], "changes": json.loads(r["changes"]), "requested": r["requested"]} for r in rows]

    # ------------------------------------------------------------------ series
    def add_series(self, job_id: int, rows: list[dict]) -> None:
        if not rows:
            return
        with self._lock:
            self._db.execute("BEGIN")
            try:
                self._db.executemany("INSERT OR REPLACE INTO series (job_id, step, row) VALUES (?,?,?)",
                                     [(job_id, r["step"], _dumps(r)) for r in rows])
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise

    def series(self, job_id: int, from_step: int = 0, limit: int | None = None) -> list[dict]:
        rows = self._exec("SELECT row FROM series WHERE job_id=? AND step>=? ORDER BY step LIMIT ?",
                          (job_id, from_step, -1 if limit is None else limit)).fetchall()
        return [json.loads(r[0]) for r in rows]

    def series_json(self, job_id: int, from_step: int = 0, limit: int | None = None) -> bytes:
        """The rows as one JSON array, joined from the stored text: polling costs no decode/encode."""
        rows = self._exec("SELECT row FROM series WHERE job_id=? AND step>=? ORDER BY step LIMIT ?",
                          (job_id, from_step, -1 if limit is None else limit)).fetchall()
        return ("[" + ",".join(r[0] for r in rows) + "]").encode()

    def drop_series_after(self, job_id: int, step: int) -> None:
        """Before resuming from a checkpoint: the steps after it will be computed again."""
        self._exec("DELETE FROM series WHERE job_id=? AND step>?", (job_id, step))

    # ------------------------------------------------------------------ experiments
    def add_experiment(self, base: dict, sweep: dict, repeats: int, configs: list[dict], job_ids: list[int]) -> int:
        cur = self._exec("INSERT INTO experiments (created, base, sweep, repeats, configs, job_ids) VALUES (?,?,?,?,?,?)",
                         (time.time(), _dumps(base), _dumps(sweep), repeats, _dumps(configs), _dumps(job_ids)))
        return int(cur.lastrowid)

    def get_experiment(self, exp_id: int) -> dict | None:
        row = self._exec("SELECT * FROM experiments WHERE id=?", (exp_id,)).fetchone()
        if not row:
            return None
        exp = dict(row)
        for k in ("base", "sweep", "configs", "job_ids"):
            exp[k] = json.loads(exp[k])
        return exp

    def set_experiment_jobs(self, exp_id: int, job_ids: list[int]) -> None:
        self._exec("UPDATE experiments SET job_ids=? WHERE id=?", (_dumps(job_ids), exp_id))
