"""The lab's durable state: SQLite (standard library, WAL) in a data directory, result files beside it.

Layout of a data directory (docs/server.md, "Store layout and durability", says more)::

    DIR/lab.sqlite3                          jobs, parameter changes, series chunks, experiments
    DIR/jobs/<id>/checkpoint_<step>.npz      the job's checkpoints (the newest two; see `server.results`)
    DIR/jobs/<id>/snapshots/step_<n>.npz     particle snapshots

Each thread has its own connection (WAL: readers never block the writer; writers wait for each
other up to `BUSY_TIMEOUT_MS`), so no cursor is ever shared. Every change that must hold together
(a series batch with the job's step and checkpoint, an experiment with all its jobs) is one
transaction. A per-step series is kept as zlib-compressed chunks of JSON lines keyed by step range.

A failed write raises `StorageError` (disk full, I/O error, …) and marks the store unwritable
(`health()`); a later successful write, or `probe_write()`, marks it writable again.
"""

from __future__ import annotations

import json
import logging
import math
import sqlite3
import threading
import time
import weakref
import zlib
from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from . import inline_meshes, results
from .job_extras import JOB_EXTRA_FIELDS, JobExtras

log = logging.getLogger("dfsph.store")

STATUSES = ("queued", "running", "paused", "done", "failed", "cancelled", "interrupted")
FINISHED = ("done", "failed", "cancelled")
BUSY_TIMEOUT_MS = 30_000
MIN_CHUNK_ROWS = 32  # a chunk smaller than this takes the next batch in (a checkpoint every step writes 1-row batches)
PROBE_FILE_BYTES = 1 << 20  # the result file written and removed to check the disk has room (at start, then while it had none)
CHUNK_CACHE_BYTES = 64 * 2**20  # decompressed chunks kept for pollers of the same series (least recently used go)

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
    final_snapshot INTEGER NOT NULL DEFAULT 1,
    checkpoint_step INTEGER NOT NULL DEFAULT 0,
    experiment_id INTEGER,
    purged REAL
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
CREATE TABLE IF NOT EXISTS series_chunks (
    job_id INTEGER NOT NULL,
    first_step INTEGER NOT NULL,
    last_step INTEGER NOT NULL,
    data BLOB NOT NULL,
    PRIMARY KEY (job_id, first_step)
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
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS inline_meshes (digest TEXT PRIMARY KEY, data TEXT NOT NULL) WITHOUT ROWID;
"""

_JSON_COLUMNS = ("spec", "params", "summary")
_BOOL_EXTRAS = tuple(k for k, f in JobExtras.model_fields.items() if f.annotation is bool)
# what a write can meet besides a bug: a full disk, an I/O error, a read-only file, a refused constraint
_WRITE_ERRORS = (sqlite3.OperationalError, sqlite3.IntegrityError, sqlite3.DataError, OSError)


class StorageError(Exception):
    """The store could not write (or read) its files: disk full, I/O error, read-only. HTTP 503."""


_PLAIN = frozenset((int, str, bool, type(None)))


def finite(value):
    """NaN and ±inf become None, recursively: strict JSON (browsers' JSON.parse) has no NaN."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):  # the plain scalars inline: a series row is ~50 of them, every step
        return {k: v if type(v) in _PLAIN or (type(v) is float and math.isfinite(v)) else finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
    return value


def _dumps(value) -> str:
    # numpy scalars (np.float64 in solids' centres, …) become plain floats
    return json.dumps(finite(value), default=float)


def _pack(lines: list[bytes]) -> bytes:
    # level 3: ~5 µs a row (level 6: ~13 µs) for ~10 % more bytes; the worker pays it at every flush
    return zlib.compress(b"\n".join(lines), 3)


def _unpack(blob: bytes) -> list[bytes]:
    return zlib.decompress(blob).split(b"\n")


class _Connection:
    """A thread's connection: closed when the thread's locals go (the thread ended) or by `Store.close`."""

    __slots__ = ("db", "__weakref__")

    def __init__(self, db: sqlite3.Connection):
        self.db = db

    def close(self) -> None:
        try:
            self.db.close()
        except sqlite3.Error:
            pass

    __del__ = close


class Store:
    def __init__(self, data_dir: str | Path):
        self.root = Path(data_dir).resolve()
        self.root.mkdir(parents=True, exist_ok=True)
        (self.root / "jobs").mkdir(exist_ok=True)
        self.path = self.root / "lab.sqlite3"
        self._local = threading.local()
        self._holders: weakref.WeakSet[_Connection] = weakref.WeakSet()
        self._closed = False
        self._cache: OrderedDict[tuple, list[bytes]] = OrderedDict()
        self._cache_bytes = 0
        self._cache_lock = threading.Lock()
        self._read_only: sqlite3.Connection | None = None  # the one connection when the file cannot be written
        self._read_lock = threading.Lock()
        self._db_error: str | None = None  # the last SQLite write failed (cleared by the next that succeeds)
        self._file_error: str | None = None  # the last result file failed (cleared by the next that is written)
        try:
            db = self._conn()
            if db.execute("PRAGMA auto_vacuum").fetchone()[0] == 0 and not db.execute(
                    "SELECT 1 FROM sqlite_master LIMIT 1").fetchone():
                db.execute("PRAGMA auto_vacuum=INCREMENTAL")  # a new file: retention can give space back
            db.execute("PRAGMA journal_mode=WAL")
            db.executescript(SCHEMA)
            self._migrate(db)
            self.probe_write()
        except (sqlite3.OperationalError, OSError, StorageError) as e:
            self._open_read_only(e)

    @property
    def write_error(self) -> str | None:
        """Why the store cannot write now (its database or its result files), or None."""
        return self._db_error or self._file_error

    @write_error.setter
    def write_error(self, value: str | None) -> None:
        self._db_error = value

    def _files_written(self, e: OSError | None = None) -> None:
        self._file_error = None if e is None else f"result files cannot be written: {type(e).__name__}: {e}"

    # ------------------------------------------------------------------ connections
    def _connect(self) -> sqlite3.Connection:
        db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False, timeout=BUSY_TIMEOUT_MS / 1000)
        try:
            db.execute(f"PRAGMA busy_timeout={BUSY_TIMEOUT_MS}")
            db.execute("PRAGMA synchronous=NORMAL")  # WAL: a commit survives a process crash; fast per commit
        except sqlite3.Error:
            db.close()  # it may hold a lock already
            raise
        db.row_factory = sqlite3.Row
        return db

    def _conn(self) -> sqlite3.Connection:
        """This thread's connection, never shared. It closes when its thread ends (the server's pool threads come
        and go) or with the store; check_same_thread is off only so that either may close it."""
        if self._closed:
            raise StorageError("the store is closed")
        holder = getattr(self._local, "holder", None)
        if holder is None:
            holder = self._local.holder = _Connection(self._connect())
            self._local.depth = 0
            self._holders.add(holder)
        return holder.db

    def _open_read_only(self, err: Exception) -> None:
        """The file cannot be written (full disk): serve reads, and say why nothing can be written.

        A fresh process cannot even set up WAL's shared-memory index on a full disk; in exclusive
        locking mode SQLite keeps that index in the heap, so one connection (used under a lock)
        still reads every committed transaction, the WAL's included."""
        self.write_error = f"{type(err).__name__}: {err} (opened read-only: restart once the disk has room)"
        log.error("the store in %s cannot write (%s): it serves reads only", self.root, err)
        self.close()
        self._closed = False
        self._local = threading.local()
        try:
            db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
            db.execute("PRAGMA locking_mode=EXCLUSIVE")
            db.row_factory = sqlite3.Row
            db.execute("SELECT COUNT(*) FROM jobs").fetchone()
        except sqlite3.Error as e:
            raise StorageError(f"the store in {self.root} can be neither written nor read: {err}; {e}") from e
        self._read_only = db

    def close(self) -> None:
        self._closed = True
        for holder in list(self._holders):
            holder.close()
        if self._read_only is not None:
            self._read_only.close()

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """BEGIN IMMEDIATE … COMMIT on this thread's connection; nested uses join the outer one."""
        if self._read_only is not None:
            raise StorageError(self.write_error)
        db = self._conn()
        if self._local.depth:
            self._local.depth += 1
            try:
                yield db
            finally:
                self._local.depth -= 1
            return
        try:
            db.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as e:
            self._write_failed(e)
        self._local.depth = 1
        try:
            yield db
            db.execute("COMMIT")
        except BaseException as e:
            if db.in_transaction:
                db.execute("ROLLBACK")
            if isinstance(e, _WRITE_ERRORS):
                self._write_failed(e)
            raise
        finally:
            self._local.depth = 0
        self.write_error = None

    def _write_failed(self, e: Exception):
        self.write_error = f"{type(e).__name__}: {e}"
        raise StorageError(self.write_error) from e

    @contextmanager
    def _reader(self) -> Iterator[sqlite3.Connection]:
        """A connection to read with: this thread's own, or the one read-only connection under its lock."""
        try:
            if self._read_only is not None:
                with self._read_lock:
                    yield self._read_only
            else:
                yield self._conn()
        except sqlite3.OperationalError as e:
            raise StorageError(f"{type(e).__name__}: {e}") from e

    def _read(self, sql: str, args=()) -> list[sqlite3.Row]:
        with self._reader() as db:
            return db.execute(sql, args).fetchall()

    def probe_write(self) -> bool:
        """Try real writes, one row of `meta` and a result file of `PROBE_FILE_BYTES`; True when the store can write.
        Both: on a full disk SQLite may still write into its files' free pages while no new file can grow."""
        try:
            with self.transaction() as db:
                db.execute("INSERT OR REPLACE INTO meta (key, value) VALUES ('probe', ?)", (repr(time.time()),))
        except StorageError:
            return False
        try:
            results.probe_file(self.root / "jobs", PROBE_FILE_BYTES)
        except OSError as e:
            self._files_written(e)
            return False
        self._files_written()
        return True

    def health(self) -> dict:
        if self.write_error is not None and self._read_only is None:
            self.probe_write()  # the disk may have room again
        return {"writable": self.write_error is None, "error": self.write_error, "read_only": self._read_only is not None}

    def _migrate(self, db: sqlite3.Connection) -> None:
        """Stores written before series chunks (one JSON row per step) or before `purged`: converted once."""
        cols = {r[1] for r in db.execute("PRAGMA table_info(jobs)")}
        if "purged" not in cols:
            db.execute("ALTER TABLE jobs ADD COLUMN purged REAL")
        if "final_snapshot" not in cols:
            db.execute("ALTER TABLE jobs ADD COLUMN final_snapshot INTEGER NOT NULL DEFAULT 1")
        if db.execute("SELECT 1 FROM sqlite_master WHERE name='series' AND type='table'").fetchone():
            with self.transaction():
                for (job_id,) in db.execute("SELECT DISTINCT job_id FROM series").fetchall():
                    rows = [json.loads(r[0]) for r in db.execute("SELECT row FROM series WHERE job_id=? ORDER BY step", (job_id,))]
                    self._write_series(db, job_id, rows)
                db.execute("DROP TABLE series")

    # ------------------------------------------------------------------ files
    def job_dir(self, job_id: int) -> Path:
        """The job's folder; built from an integer id only, so it cannot leave the data directory."""
        path = (self.root / "jobs" / str(int(job_id))).resolve()
        if self.root not in path.parents:
            raise ValueError("job folder outside the data directory")
        return path

    def save_checkpoint(self, job_id: int, ckpt: dict) -> int:
        try:
            results.save_checkpoint(self.job_dir(job_id), ckpt)
        except OSError as e:
            self._files_written(e)
            raise StorageError(self._file_error) from e
        self._files_written()
        return int(ckpt["step"])

    def load_checkpoint(self, job_id: int, step: int) -> dict | None:
        return results.load_checkpoint(self.job_dir(job_id), step)

    def prune_checkpoints(self, job_id: int, keep: set[int]) -> None:
        try:
            results.prune_checkpoints(self.job_dir(job_id), keep)
        except OSError as e:
            log.warning("job %s: old checkpoints not removed: %s", job_id, e)

    def save_snapshot(self, job_id: int, step: int, time_: float, snap: dict) -> None:
        try:
            results.save_snapshot(self.job_dir(job_id), step, time_, snap)
        except OSError as e:
            self._files_written(e)
            raise StorageError(self._file_error) from e
        self._files_written()

    def snapshot_steps(self, job_id: int) -> list[int]:
        return results.snapshot_steps(self.job_dir(job_id))

    # ------------------------------------------------------------------ jobs
    def _insert_job(self, db, spec: dict, total_steps, extras: JobExtras, experiment_id, status) -> int:
        columns = ", ".join(JOB_EXTRA_FIELDS)  # the extras' columns bear their names
        cur = db.execute(
            f"INSERT INTO jobs (status, spec, created, total_steps, params, experiment_id, {columns})"
            f" VALUES (?,?,?,?,?,?{',?' * len(JOB_EXTRA_FIELDS)})",
            (status, _dumps(inline_meshes.pack(db, spec)), time.time(), total_steps, _dumps(spec.get("params", {})), experiment_id,
             *(getattr(extras, k) for k in JOB_EXTRA_FIELDS)),
        )
        return int(cur.lastrowid)

    def add_job(self, spec: dict, total_steps: int | None, extras: JobExtras, experiment_id: int | None = None,
                status: str = "queued") -> int:
        with self.transaction() as db:
            return self._insert_job(db, spec, total_steps, extras, experiment_id, status)

    def _job_from_row(self, row: sqlite3.Row, meshes: bool = True) -> dict:
        job = dict(row)
        for k in _JSON_COLUMNS:
            if job.get(k) is not None:
                job[k] = json.loads(job[k])
        for k in _BOOL_EXTRAS:  # SQLite holds them as 0 / 1
            if k in job:
                job[k] = bool(job[k])
        if meshes:
            with self._reader() as db:
                job["spec"] = inline_meshes.unpack(db, job["spec"])
        return job

    def get_job(self, job_id: int, meshes: bool = True) -> dict | None:
        """The job, its spec whole (each inline mesh's vertices and faces in place; with `meshes` False a reference)."""
        rows = self._read("SELECT * FROM jobs WHERE id=?", (job_id,))
        return self._job_from_row(rows[0], meshes) if rows else None

    def list_jobs(self, status: str | None = None, limit: int = 100, offset: int = 0, meshes: bool = True) -> list[dict]:
        """Jobs in id order; with `meshes` False an inline mesh stays a reference (`inline_mesh`: its content hash)."""
        if status:
            rows = self._read("SELECT * FROM jobs WHERE status=? ORDER BY id LIMIT ? OFFSET ?", (status, limit, offset))
        else:
            rows = self._read("SELECT * FROM jobs ORDER BY id LIMIT ? OFFSET ?", (limit, offset))
        return [self._job_from_row(r, meshes) for r in rows]

    def count_jobs(self, status: str) -> int:
        return int(self._read("SELECT COUNT(*) FROM jobs WHERE status=?", (status,))[0][0])

    def next_queued(self) -> int | None:
        rows = self._read("SELECT id FROM jobs WHERE status='queued' ORDER BY id LIMIT 1")
        return int(rows[0][0]) if rows else None

    @staticmethod
    def _set_clause(fields: dict) -> tuple[str, list]:
        for k in _JSON_COLUMNS:
            if k in fields and fields[k] is not None:
                fields[k] = _dumps(fields[k])
        return ", ".join(f"{k}=?" for k in fields), list(fields.values())

    def update_job(self, job_id: int, **fields) -> None:
        if not fields:
            return
        cols, values = self._set_clause(fields)
        with self.transaction() as db:
            db.execute(f"UPDATE jobs SET {cols} WHERE id=?", (*values, job_id))

    def set_status_if(self, job_id: int, allowed: tuple[str, ...], status: str, **fields) -> bool:
        """Compare-and-set of the status (one UPDATE): True when the job was in one of `allowed`."""
        cols, values = self._set_clause({"status": status, **fields})
        marks = ",".join("?" * len(allowed))
        with self.transaction() as db:
            cur = db.execute(f"UPDATE jobs SET {cols} WHERE id=? AND status IN ({marks})", (*values, job_id, *allowed))
            return cur.rowcount == 1

    def mark_interrupted(self) -> list[int]:
        """At start-up: jobs that were running (or paused inside the worker) when the process died."""
        with self.transaction() as db:
            where = "status='running' OR (status='paused' AND started IS NOT NULL)"
            ids = [int(r[0]) for r in db.execute(f"SELECT id FROM jobs WHERE {where}").fetchall()]
            db.execute(f"UPDATE jobs SET status='interrupted' WHERE {where}")
            return ids

    # ------------------------------------------------------------------ parameter changes
    def add_param_change(self, job_id: int, step: int, changes: dict) -> None:
        with self.transaction() as db:
            db.execute("INSERT INTO param_changes (job_id, step, changes, requested) VALUES (?,?,?,?)",
                       (job_id, step, _dumps(changes), time.time()))

    def param_changes(self, job_id: int, after_step: int = -1) -> list[dict]:
        rows = self._read("SELECT step, changes, requested FROM param_changes WHERE job_id=? AND step>? ORDER BY id",
                          (job_id, after_step))
        return [{"step": r["step"], "changes": json.loads(r["changes"]), "requested": r["requested"]} for r in rows]

    # ------------------------------------------------------------------ series
    def _write_series(self, db, job_id: int, rows: list[dict]) -> None:
        """Append rows of consecutive steps; steps at or after the first new one are replaced (a re-run segment)."""
        first = int(rows[0]["step"])
        if [int(r["step"]) for r in rows] != list(range(first, first + len(rows))):
            raise ValueError("series rows must have consecutive steps")
        self._truncate_series(db, job_id, first - 1)
        lines = [_dumps(r).encode() for r in rows]
        last = db.execute("SELECT first_step, last_step, data FROM series_chunks WHERE job_id=? ORDER BY first_step DESC LIMIT 1",
                          (job_id,)).fetchone()
        if last and last["last_step"] == first - 1 and last["last_step"] - last["first_step"] + 1 < MIN_CHUNK_ROWS:
            lines = _unpack(last["data"]) + lines
            first = last["first_step"]
        db.execute("INSERT OR REPLACE INTO series_chunks (job_id, first_step, last_step, data) VALUES (?,?,?,?)",
                   (job_id, first, first + len(lines) - 1, _pack(lines)))

    def _truncate_series(self, db, job_id: int, step: int) -> None:
        db.execute("DELETE FROM series_chunks WHERE job_id=? AND first_step>?", (job_id, step))
        # the one chunk that may straddle the cut: a seek on (job_id, first_step), not a scan of every chunk
        cut = db.execute("SELECT first_step, last_step, data FROM series_chunks WHERE job_id=? AND first_step<=? "
                         "ORDER BY first_step DESC LIMIT 1", (job_id, step)).fetchone()
        if cut and cut["last_step"] > step:
            keep = _unpack(cut["data"])[:step - cut["first_step"] + 1]
            db.execute("UPDATE series_chunks SET last_step=?, data=? WHERE job_id=? AND first_step=?",
                       (step, _pack(keep), job_id, cut["first_step"]))

    def add_series(self, job_id: int, rows: list[dict], **job_fields) -> None:
        """Commit the rows and (optionally) the job's fields, e.g. step and checkpoint_step, in one transaction."""
        if not rows and not job_fields:
            return
        with self.transaction() as db:
            if rows:
                self._write_series(db, job_id, rows)
            if job_fields:
                cols, values = self._set_clause(job_fields)
                db.execute(f"UPDATE jobs SET {cols} WHERE id=?", (*values, job_id))

    def _series_lines(self, job_id: int, from_step: int, limit: int | None) -> list[bytes]:
        # one statement, so one read transaction: the chunks seen are one committed state
        out: list[bytes] = []
        with self._reader() as db:
            # seek to the chunk holding from_step (the greatest first_step <= from_step): no scan of earlier chunks
            cur = db.execute("SELECT first_step, data FROM series_chunks WHERE job_id=?1 AND first_step>=COALESCE("
                             "(SELECT MAX(first_step) FROM series_chunks WHERE job_id=?1 AND first_step<=?2), 0) "
                             "ORDER BY first_step", (job_id, from_step))
            for first, blob in cur:
                out.extend(self._chunk_lines(job_id, first, blob)[max(0, from_step - first):])
                if limit is not None and len(out) >= limit:
                    cur.close()
                    return out[:limit]
        return out

    def _chunk_lines(self, job_id: int, first: int, blob: bytes) -> list[bytes]:
        """A chunk's rows; 20 clients polling one long series decompress each chunk once, not 20 times."""
        key = (job_id, first, len(blob), zlib.crc32(blob))  # the content, not just the steps: a re-run differs
        with self._cache_lock:
            lines = self._cache.get(key)
            if lines is not None:
                self._cache.move_to_end(key)
                return lines
        lines = _unpack(blob)
        size = sum(map(len, lines)) + 40 * len(lines)
        with self._cache_lock:
            if key not in self._cache:
                self._cache[key] = lines
                self._cache_bytes += size
            while self._cache_bytes > CHUNK_CACHE_BYTES and len(self._cache) > 1:
                _, old = self._cache.popitem(last=False)
                self._cache_bytes -= sum(map(len, old)) + 40 * len(old)
        return lines

    def series(self, job_id: int, from_step: int = 0, limit: int | None = None) -> list[dict]:
        return [json.loads(line) for line in self._series_lines(job_id, from_step, limit)]

    def series_json(self, job_id: int, from_step: int = 0, limit: int | None = None) -> bytes:
        """The rows as one JSON array, joined from the stored text: polling costs no decode/encode."""
        return b"[" + b",".join(self._series_lines(job_id, from_step, limit)) + b"]"

    def last_series_step(self, job_id: int) -> int:
        rows = self._read("SELECT last_step FROM series_chunks WHERE job_id=? ORDER BY first_step DESC LIMIT 1", (job_id,))
        return int(rows[0][0]) if rows else 0

    def drop_series_after(self, job_id: int, step: int) -> None:
        """Before resuming from a checkpoint: the steps after it will be computed again."""
        with self.transaction() as db:
            self._truncate_series(db, job_id, step)

    # ------------------------------------------------------------------ experiments
    def add_experiment(self, base: dict, sweep: dict, repeats: int, configs: list[dict], jobs: list[tuple],
                       extras: JobExtras) -> tuple[int, list[int]]:
        """The experiment and all its jobs (`jobs`: (spec dict, total steps) each), in one transaction: all or none."""
        with self.transaction() as db:
            cur = db.execute("INSERT INTO experiments (created, base, sweep, repeats, configs, job_ids) VALUES (?,?,?,?,?,?)",
                             (time.time(), _dumps(inline_meshes.pack(db, base)), _dumps(sweep), repeats, _dumps(configs), "[]"))
            exp_id = int(cur.lastrowid)
            ids = [self._insert_job(db, spec, total, extras, exp_id, "queued")
                   for spec, total in jobs]
            db.execute("UPDATE experiments SET job_ids=? WHERE id=?", (_dumps(ids), exp_id))
        return exp_id, ids

    def get_experiment(self, exp_id: int) -> dict | None:
        rows = self._read("SELECT * FROM experiments WHERE id=?", (exp_id,))
        if not rows:
            return None
        exp = dict(rows[0])
        for k in ("base", "sweep", "configs", "job_ids"):
            exp[k] = json.loads(exp[k])
        with self._reader() as db:
            exp["base"] = inline_meshes.unpack(db, exp["base"])
        return exp

    # ------------------------------------------------------------------ retention
    def purge(self, keep_days: float | None = None, keep_jobs: int | None = None, now: float | None = None) -> list[int]:
        """Delete the series, snapshots and checkpoints of finished jobs that ended more than `keep_days` ago,
        or that are not among the `keep_jobs` most recent finished ones. The job rows (spec, summary) stay,
        with `purged` set. Returns the ids purged."""
        if keep_days is None and keep_jobs is None:
            return []
        now = time.time() if now is None else now
        marks = ",".join("?" * len(FINISHED))
        finished = self._read(f"SELECT id, ended FROM jobs WHERE status IN ({marks}) AND purged IS NULL "
                              f"ORDER BY ended DESC, id DESC", FINISHED)
        keep_recent = set()
        if keep_jobs is not None:
            newest = self._read(f"SELECT id FROM jobs WHERE status IN ({marks}) ORDER BY ended DESC, id DESC LIMIT ?",
                                (*FINISHED, keep_jobs))
            keep_recent = {int(r[0]) for r in newest}
        ids = []
        for r in finished:
            old = keep_days is not None and (r["ended"] or 0) < now - keep_days * 86400
            beyond = keep_jobs is not None and int(r["id"]) not in keep_recent
            if old or beyond:
                ids.append(int(r["id"]))
        for job_id in ids:  # files first: `purged` is set only when nothing of the job is left to remove
            results.remove_results(self.job_dir(job_id))
            with self.transaction() as db:
                db.execute("DELETE FROM series_chunks WHERE job_id=?", (job_id,))
                db.execute("UPDATE jobs SET purged=? WHERE id=?", (now, job_id))
        if ids:
            try:
                self._conn().execute("PRAGMA incremental_vacuum").fetchall()
            except sqlite3.OperationalError as e:
                log.warning("incremental vacuum failed: %s", e)
        return ids
