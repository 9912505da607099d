"""A job's result files under DIR/jobs/<id>/: checkpoints and particle snapshots, as pickle-free .npz.

Arrays are stored as arrays; scalars and nested values (step, time, parameters) as one JSON string
in a 0-d unicode array, so `np.load(..., allow_pickle=False)` reads every file back.
Writes go to a temporary file first and are renamed into place: a crash leaves the previous file.
Checkpoints are named by their step (`checkpoint_<step>.npz`) and flushed to disk before the rename:
the store records which one is valid (`jobs.checkpoint_step`), so a file written just before a crash,
whose series rows never reached the store, is never resumed from.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import threading
from pathlib import Path

import numpy as np

LEGACY_CHECKPOINT = "checkpoint.npz"  # one file per job, written before checkpoints carried their step
CHECKPOINT_RE = re.compile(r"^checkpoint_(\d{9})\.npz$")
SNAPSHOT_RE = re.compile(r"^step_(\d{9})\.npz$")


def _save_npz(path: Path, arrays: dict[str, np.ndarray], meta: dict, durable: bool = False) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays, meta=np.array(json.dumps(meta, default=float)))
            if durable:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)  # a full disk must not also keep half a file
        raise


# every read of a result file goes through this lock: np.load parses each array's header with ast.literal_eval, and
# CPython 3.11's AST constructor is not thread-safe ("SystemError: AST constructor recursion depth mismatch" in one of
# twelve concurrent zip exports, issue 33). Files are only ever renamed into place whole, so a read never sees half of one.
_READ_LOCK = threading.Lock()


def _load_npz(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    with _READ_LOCK, np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
    return arrays, meta


def probe_file(folder: Path, size: int) -> None:
    """Write a result file of `size` bytes the way every result is written, then remove it (OSError: no room)."""
    path = folder / f"probe-{os.getpid()}-{threading.get_ident()}.npz"  # its own name: probes may run at once
    _save_npz(path, {"probe": np.zeros(size // 8)}, {})
    path.unlink(missing_ok=True)


def checkpoint_path(job_dir: Path, step: int) -> Path:
    return job_dir / f"checkpoint_{int(step):09d}.npz"


def save_checkpoint(job_dir: Path, ckpt: dict) -> Path:
    arrays = {k: v for k, v in ckpt.items() if isinstance(v, np.ndarray)}
    meta = {k: v for k, v in ckpt.items() if not isinstance(v, np.ndarray)}
    path = checkpoint_path(job_dir, int(ckpt["step"]))
    _save_npz(path, arrays, meta, durable=True)
    return path


def checkpoint_steps(job_dir: Path) -> list[int]:
    if not job_dir.is_dir():
        return []
    return sorted(int(m.group(1)) for p in job_dir.iterdir() if (m := CHECKPOINT_RE.match(p.name)))


def load_checkpoint(job_dir: Path, step: int) -> dict | None:
    """The checkpoint of `step`, or None when there is no file of that step."""
    path = checkpoint_path(job_dir, step)
    if path.is_file():
        arrays, meta = _load_npz(path)
        return arrays | meta
    legacy = job_dir / LEGACY_CHECKPOINT
    if legacy.is_file():
        arrays, meta = _load_npz(legacy)
        if int(meta.get("step", -1)) == step:
            return arrays | meta
    return None


def prune_checkpoints(job_dir: Path, keep: set[int]) -> None:
    """Remove every checkpoint file but those of the steps in `keep` (the valid one and the one before)."""
    for step in checkpoint_steps(job_dir):
        if step not in keep:
            checkpoint_path(job_dir, step).unlink(missing_ok=True)
    (job_dir / LEGACY_CHECKPOINT).unlink(missing_ok=True)


def remove_results(job_dir: Path) -> None:
    """Retention: the job's checkpoints and snapshots go (its row and summary stay in the store)."""
    shutil.rmtree(job_dir, ignore_errors=True)


def snapshot_path(job_dir: Path, step: int) -> Path:
    return job_dir / "snapshots" / f"step_{int(step):09d}.npz"


def save_snapshot(job_dir: Path, step: int, time: float, snap: dict[str, np.ndarray]) -> Path:
    path = snapshot_path(job_dir, step)
    _save_npz(path, snap, {"step": int(step), "time": float(time)})
    return path


def snapshot_steps(job_dir: Path) -> list[int]:
    folder = job_dir / "snapshots"
    if not folder.is_dir():
        return []
    return sorted(int(m.group(1)) for p in folder.iterdir() if (m := SNAPSHOT_RE.match(p.name)))


def load_snapshot(job_dir: Path, step: int) -> tuple[dict[str, np.ndarray], dict]:
    return _load_npz(snapshot_path(job_dir, step))
