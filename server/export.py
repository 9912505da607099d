"""A job's results as files: series (JSON/CSV), particle snapshots (NPZ, VTK, PLY: `particle_mesh`), all in a ZIP.

Every function returns bytes; the only paths touched are built from the integer job id and step
(`Store.job_dir`, `results.snapshot_path`) and a temporary folder inside the data directory, so an
export can neither read nor write outside it.
"""

from __future__ import annotations

import csv
import io
import json
import tempfile
import zipfile
from pathlib import Path

from . import results
from .particle_mesh import write_mesh
from .store import StorageError, Store

FORMATS = ("json", "csv", "npz", "vtk", "ply", "zip")
MEDIA_TYPES = {
    "json": "application/json", "csv": "text/csv", "npz": "application/octet-stream",
    "vtk": "application/octet-stream", "ply": "application/octet-stream", "zip": "application/zip",
}


class NoSnapshot(LookupError):
    """The job has no particle snapshot (yet), or not at the step asked for."""


def series_csv(rows: list[dict]) -> bytes:
    buf = io.StringIO()
    if rows:
        fields = list(dict.fromkeys(k for r in rows for k in r))  # a column appears once, in first-seen order
        w = csv.DictWriter(buf, fieldnames=fields, restval="")
        w.writeheader()
        w.writerows(rows)
    return buf.getvalue().encode()


def job_json(store: Store, job: dict) -> bytes:
    doc = {"job": job, "param_changes": store.param_changes(job["id"]), "series": store.series(job["id"])}
    return json.dumps(doc, default=float).encode()


def _pick_step(job_dir: Path, step: int | None) -> int:
    steps = results.snapshot_steps(job_dir)
    if not steps:
        raise NoSnapshot("the job has no particle snapshot yet (set snapshot_interval, or wait for it to end)")
    if step is None:
        return steps[-1]
    if step not in steps:
        raise NoSnapshot(f"no snapshot at step {step}; snapshots exist at steps {steps[0]}…{steps[-1]} ({len(steps)} in all)")
    return step


def snapshot_npz(job_dir: Path, step: int | None) -> bytes:
    return results.snapshot_path(job_dir, _pick_step(job_dir, step)).read_bytes()


def snapshot_mesh_bytes(store: Store, job_dir: Path, step: int | None, fmt: str) -> bytes:
    snap, _ = results.load_snapshot(job_dir, _pick_step(job_dir, step))
    return _mesh_bytes(store, snap, fmt)


def _mesh_bytes(store: Store, snap: dict, fmt: str) -> bytes:
    """meshio writes only to a path: through a temporary file, whose write on a full disk answers 503, not 500."""
    tmp_root = store.root / "tmp"
    try:
        tmp_root.mkdir(exist_ok=True)
        with tempfile.TemporaryDirectory(dir=tmp_root) as tmp:
            path = Path(tmp) / f"snapshot.{fmt}"
            write_mesh(snap, path, fmt)
            return path.read_bytes()
    except OSError as e:
        raise StorageError(f"no room to write the {fmt} export ({e.strerror or e})") from None


def job_zip(store: Store, job: dict) -> bytes:
    """series.csv, job.json (job, changes, series), and every snapshot as .npz and .vtk."""
    job_dir = store.job_dir(job["id"])
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        rows = store.series(job["id"])
        z.writestr("series.csv", series_csv(rows))
        z.writestr("job.json", job_json(store, job))
        for step in results.snapshot_steps(job_dir):
            z.write(results.snapshot_path(job_dir, step), f"snapshots/step_{step:09d}.npz")
            snap, _ = results.load_snapshot(job_dir, step)
            z.writestr(f"snapshots/step_{step:09d}.vtk", _mesh_bytes(store, snap, "vtk"))
    return buf.getvalue()
