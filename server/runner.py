"""Running a job to the end in this process, writing `summary.json` and `series.csv` (for `dfsph run`)."""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
from pathlib import Path

from solver import JobSpec, Simulation
from solver.errors import SimulationFailed


def write_series_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as f:
        if not rows:
            return
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def run_job(spec: JobSpec, device: str | None, out: Path, progress: bool = True) -> dict:
    """Run `spec` and write its results into `out` atomically: all files appear, or none."""
    sim = Simulation(spec, device=device)  # validates and checks memory before anything is written
    n = spec.n_steps()
    records, failure = [], None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, unit="step", dynamic_ncols=True)
    try:
        while (n is not None and len(records) < n) or (n is None and sim.time < spec.time - 1e-12):
            try:
                rec = sim.step()
            except SimulationFailed as e:
                failure = e
                break
            records.append(rec)
            if bar:
                bar.update(1)
                bar.set_postfix(ms=f"{rec.ms_total:.1f}", it=f"{rec.density_iterations}/{rec.divergence_iterations}")
    finally:
        if bar:
            bar.close()
    summary = sim.summary(records)
    summary["status"] = "failed" if failure else "done"
    if failure:
        summary["failure"] = {"reason": failure.reason, "step": failure.step}
    summary["spec"] = spec.model_dump()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
        write_series_csv(tmp / "series.csv", [r.to_row() for r in records])
        out.mkdir(exist_ok=True)
        for f in tmp.iterdir():
            os.replace(f, out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return summary
