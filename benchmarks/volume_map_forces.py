"""The mean F_y at rest on one solid against ρ0gV, per boundary model, at the CPU's coarse spacing: the `boundary` suite's
scene builders (`boundary_solid`, `solid_at_depth`) with `margin` spacings of fluid beside and below the solid and
`above` spacings above its top, the default job, settled `settle` s, statistics over the next `window` s.

    python -m benchmarks.volume_map_forces sphere 4 30 volume_maps --out rows.jsonl
    python -m benchmarks.volume_map_forces sphere 6 5 particles --wall-gap 1 --dt 0.002
    python -m benchmarks.volume_map_forces box 6 30 mls_hydrostatic --out rows.jsonl
    python -m benchmarks.volume_map_forces box 6 30 particles --set 'physics.shifting={"method": "lind2012"}'

`particles` (or `akinci`) runs the solid with its default shell offset (the default job); every other model is the
`boundary` suite's (`suites.BOUNDARY_MODELS`: its physics fields and shell offset), `volume_maps` among them;
`--set group.key=JSON` changes one more job setting (repeatable, recorded in the row). Prints one JSON row and appends
it to --out; --rows appends the same figures as the suites' rows (`benchmarks.rows.Row`, metrics
`boundary.cpu_<case>_<model>[_<tag>].*`, size "cpu") for benchmarks/results/boundary/.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict

import numpy as np

from solver import JobSpec, Simulation

from . import harness, rows
from .suites import BOUNDARY_MODELS, boundary_solid, solid_at_depth
from .towed_candidates import override_spec


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("kind", choices=["sphere", "box", "cylinder", "mesh_sphere", "mesh_box"])
    ap.add_argument("size", type=int, help="radius (sphere, cylinder; height 2·size) or edge (box) [spacings]")
    ap.add_argument("above", type=int, help="fluid above the solid's top [spacings]")
    ap.add_argument("model", choices=["particles", *BOUNDARY_MODELS])
    ap.add_argument("--d", type=float, default=0.1)
    ap.add_argument("--margin", type=int, default=3)
    ap.add_argument("--settle", type=float, default=1.0)
    ap.add_argument("--window", type=float, default=1.0)
    ap.add_argument("--dt", type=float, default=None)
    ap.add_argument("--wall-gap", type=int, default=None, help="the solid this many spacings from the x = 0 wall")
    ap.add_argument("--shell-offset", type=float, default=None, help="the solid's shell offset instead of the model's [spacings]")
    ap.add_argument("--set", action="append", default=[], metavar="GROUP.KEY=JSON", help="a job setting, e.g. physics.viscosity=0")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", default=None)
    ap.add_argument("--rows", default=None, help="append the figures as suite rows (benchmarks.rows.Row) to this file")
    ap.add_argument("--tag", default="", help="appended to the model's name in the rows' case (what --set changed, e.g. support3)")
    a = ap.parse_args()
    physics, offset = BOUNDARY_MODELS["akinci" if a.model == "particles" else a.model]
    offset = offset if a.shell_offset is None else a.shell_offset
    solid, edges = boundary_solid(a.kind, a.size, offset, d=a.d, margin=a.margin, wall_gap=a.wall_gap)
    scene = solid_at_depth(solid, edges, a.above, d=a.d, margin=a.margin) | {"settle_time": a.settle}
    spec = JobSpec.model_validate(override_spec({"scene": scene, "physics": physics,
                                                 "params": {} if a.dt is None else {"dt": a.dt}}, a.set))
    sim = Simulation(spec, device=a.device)
    recs = []
    t0 = time.perf_counter()
    while sim.time < a.settle + a.window - 1e-9:
        recs.append(sim.step())
    summary = sim.summary(recs)
    buoyancy = summary["solids"][0]["buoyancy"]
    fy = np.array([r.forces[a.kind][1] for r in recs if r.time > a.settle + 1e-9]) / buoyancy
    commit = harness.commit()
    row = {"case": f"{a.kind}_{a.size}d_F{a.above}d" + (f"_wall{a.wall_gap}" if a.wall_gap is not None else ""),
           "model": a.model + (f"_{a.tag}" if a.tag else ""),
           "shell_offset": offset, "d": a.d, "margin": a.margin, "dt": recs[-1].dt, "settle": a.settle, "window": a.window,
           "fluid": recs[-1].fluid, "set": a.set, "boundary_particles": sim.model.n_boundary, "maps": len(sim.model.volume_maps),
           "mean_fy_over_buoyancy": float(fy.mean()), "std_fy_over_buoyancy": float(fy.std()), "steps": len(recs),
           "containment": summary["containment"], "wall_s": time.perf_counter() - t0, "commit": commit, "device": a.device, "spec": spec.model_dump()}
    print(json.dumps({k: v for k, v in row.items() if k != "spec"}), flush=True)
    if a.out:
        with open(a.out, "a") as f:
            f.write(json.dumps(row) + "\n")
    if a.rows:
        write_rows(a.rows, row, "python -m benchmarks.volume_map_forces " + " ".join(sys.argv[1:]))


def write_rows(path: str, row: dict, command: str) -> None:
    m = harness.Machine.of("cpu")
    case = f"cpu_{row['case']}_d{row['d']:g}_{row['model']}".replace(".", "")
    c = row["containment"]
    figures = (("fy_mean_over_buoyancy", row["mean_fy_over_buoyancy"], "1", ""),
               ("fy_std_over_buoyancy", row["std_fy_over_buoyancy"], "1", "lower"),
               ("past_walls_total", c["past_walls_total"], "particles", "lower"),
               ("inside_solids_total", c["inside_solids_total"], "particles", "lower"),
               ("lost", c["lost"], "particles", "lower"))
    extra = {k: row[k] for k in ("d", "margin", "dt", "settle", "window", "fluid", "boundary_particles", "steps", "wall_s")}
    with open(path, "a") as f:
        for name, value, unit, better in figures:
            r = rows.Row(metric=f"boundary.{case}.{name}", value=float(value), unit=unit, card=m.card, driver=m.driver,
                         commit=row["commit"], command=command, date=harness.now(), better=better, device="cpu", size="cpu",
                         extra=extra | {"warp": m.warp})
            f.write(json.dumps(asdict(r)) + "\n")


if __name__ == "__main__":
    main()
