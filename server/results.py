"""A job's result files under DIR/jobs/<id>/: checkpoints and particle snapshots, as pickle-free .npz.

Arrays are stored as arrays; scalars and nested values (step, time, parameters) as one JSON string
in a 0-d unicode array, so `np.load(..., allow_pickle=False)` reads every file back.
Writes go to a temporary file first and are renamed into place: a crash leaves the previous file.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np

CHECKPOINT = "checkpoint.npz"
SNAPSHOT_RE = re.compile(r"^step_(\d{9})\.npz$")


def _save_npz(path: Path, arrays: dict[str, np.ndarray], meta: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        np.savez(f, **arrays, meta=np.array(json.dumps(meta, default=float)))
    os.replace(tmp, path)


def _load_npz(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"])) if "meta" in z.files else {}
    return arrays, meta


def save_checkpoint(job_dir: Path, ckpt: dict) -> None:
    arrays = {k: v for k, v in ckpt.items() if isinstance(v, np.ndarray)}
    meta = {k: v for k, v in ckpt.items() if not isinstance(v, np.ndarray)}
    _save_npz(job_dir / CHECKPOINT, arrays, meta)


def load_checkpoint(job_dir: Path) -> dict | None:
    path = job_dir / CHECKPOINT
    if not path.is_file():
        return None
    arrays, meta = _load_npz(path)
    return arrays | meta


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
