"""Running a job to the end in this process (for `dfsph run`): `summary.json`, `series.csv`, and the
particles of the last step (and of every k-th with `snapshot_every`) under `snapshots/`, as NPZ, VTK
or PLY, the files the server exports, plus a ParaView `.series` index of the VTK files."""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
from pathlib import Path

from solver import JobSpec, Simulation
from solver.errors import SimulationFailed

from . import results
from .export import write_mesh

SNAPSHOT_FORMATS = ("npz", "vtk", "ply")


def write_series_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        if not rows:
            return
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


class SnapshotWriter:
    """The fluid's state at chosen steps, in each format, at `<dir>/snapshots/step_<9 digits>.<format>`."""

    def __init__(self, directory: Path, formats: tuple[str, ...]):
        self.dir = Path(directory)
        self.formats = formats
        self.written: list[tuple[int, float]] = []  # (step, simulated time)

    def write(self, sim: Simulation) -> None:
        step, snap = sim.step_index, sim.snapshot()
        for fmt in self.formats:
            if fmt == "npz":  # the server's own snapshot file: pickle-free, step and time inside
                results.save_snapshot(self.dir, step, sim.time, snap)
            else:
                path = results.snapshot_path(self.dir, step).with_suffix(f".{fmt}")
                path.parent.mkdir(parents=True, exist_ok=True)
                write_mesh(snap, path, fmt)
        self.written.append((step, sim.time))

    def write_series_index(self) -> None:
        # ParaView opens this as one time series with the simulated times
        if "vtk" in self.formats and self.written:
            files = [{"name": f"step_{s:09d}.vtk", "time": t} for s, t in self.written]
            (self.dir / "snapshots" / "snapshots.vtk.series").write_text(json.dumps({"file-series-version": "1.0", "files": files}))


def run_job(spec: JobSpec, device: str | None, out: Path, progress: bool = True, snapshot_every: int = 0,
            formats: tuple[str, ...] = ("vtk", "npz"), max_particles: int | None = None) -> dict:
    """Run `spec` and write its results into `out` atomically: all files appear, or none.

    The particles are written at every `snapshot_every`-th step (0: never) and at the last step of a run
    that did not fail, in each of `formats` (see SNAPSHOT_FORMATS). `max_particles`: refuse a scene with more fluid
    particles (None: what the device's free memory holds)."""
    unknown = set(formats) - set(SNAPSHOT_FORMATS)
    if unknown:
        raise ValueError(f"unknown snapshot format(s) {', '.join(sorted(unknown))}; known: {', '.join(SNAPSHOT_FORMATS)}")
    sim = Simulation(spec, device=device, max_particles=max_particles)  # validates and checks memory before anything is written
    n = spec.n_steps()
    records, failure = [], None
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    snaps = SnapshotWriter(tmp, tuple(formats))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="step", dynamic_ncols=True)
    try:
        try:
            while (n is not None and len(records) < n) or (n is None and sim.time < spec.time - 1e-12):
                try:
                    rec = sim.step()
                except SimulationFailed as e:
                    failure = e
                    break
                records.append(rec)
                if snapshot_every and rec.step % snapshot_every == 0:
                    snaps.write(sim)
                if bar:
                    bar.update(1)
                    bar.set_postfix(ms=f"{rec.ms_total:.1f}", it=f"{rec.density_iterations}/{rec.divergence_iterations}")
        finally:
            if bar:
                bar.close()
        if failure is None and sim.step_index > 0 and (not snaps.written or snaps.written[-1][0] != sim.step_index):
            snaps.write(sim)  # the last state, which a failed step would have left undefined
        snaps.write_series_index()
        summary = sim.summary(records)
        summary["status"] = "failed" if failure else "done"
        if failure:
            summary["failure"] = {"reason": failure.reason, "step": failure.step}
        summary["snapshots"] = {"steps": [s for s, _ in snaps.written], "formats": list(formats)}
        summary["spec"] = spec.model_dump()
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
        write_series_csv(tmp / "series.csv", [r.to_row() for r in records])
        out.mkdir(exist_ok=True)
        if (out / "snapshots").is_dir():
            shutil.rmtree(out / "snapshots")  # an earlier run's snapshots would mix with these
        for f in tmp.iterdir():
            os.replace(f, out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return summary
