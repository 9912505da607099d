"""GPU benchmark: what a scene pays for features it does not use (issue 3: ≤ 3 %).

The kernels are generated per scene feature (`wp.static`): a dam break with zero viscosity gets a
non-pressure kernel without the XSPH loop, and a scene without a probed solid gets a pressure apply
without the force accumulation. This times the 1.1 M dam break (pinned 12 + 2 iterations, viscosity
0) with those specialised kernels, and with the general ones forced in (viscous loop compiled with
c = 0, force probe compiled with no probed solid) — the build a non-specialising code would run.

    python benchmarks/feature_cost.py [--spacing 0.05] [--steps 30]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from common import PINNED, median_step_ms  # noqa: E402

from solver import JobSpec, Simulation  # noqa: E402
from solver.dfsph_kernels import make_dfsph_kernels  # noqa: E402


def time_steps(spacing: float, device: str, steps: int, probe: bool | None, viscous: bool | None) -> float:
    sim = Simulation(JobSpec(scene={"kind": "dam_break", "spacing": spacing}, params=PINNED | {"viscosity": 0.0}), device=device)
    if probe is not None or viscous is not None:
        m = sim.model
        p = m.n_probed if probe is None else max(int(probe), m.n_probed)
        v = m.viscosity > 0.0 if viscous is None else viscous
        # the step's kernels swapped for more general builds of the same code (the solver's public kernel table)
        sim.solver.kernels = make_dfsph_kernels(m.dtype, m.has_boundary, p, v, m.features, sim.spec.backend.codegen)
    return median_step_ms(sim, steps)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--spacing", type=float, default=0.05)
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    rows = {}
    for name, probe, visc in (("specialised", None, None), ("viscous loop compiled (c = 0)", None, True),
                              ("force probe compiled (no solid)", True, None), ("both compiled", True, True), ("specialised again", None, None)):
        rows[name] = time_steps(a.spacing, a.device, a.steps, probe, visc)
        print(f"{name:34s} {rows[name]:.3f} ms/step", flush=True)
    base = (rows["specialised"] + rows["specialised again"]) / 2
    for k, v in rows.items():
        print(f"{k:34s} {100 * (v / base - 1):+.1f} %")
    if a.json:
        Path(a.json).write_text(json.dumps({"spacing": a.spacing, "ms_per_step": rows}, indent=2))


if __name__ == "__main__":
    main()
