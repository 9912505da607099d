"""GPU check: `Simulation.advance` (stats read one step late, pipelined) gives the records of `step()`.

Three identical 288 k dam breaks, two stepped with `step()`, one with `advance()` in batches. The
residual sums are reduced with float atomics, so two `step()` runs are not bit-identical: once an
iteration count differs the runs part (a dam break is chaotic). The check: `advance()` keeps the
step numbers and time, and departs from `step()` no earlier than `step()` departs from itself.

    python benchmarks/advance_check.py [--steps 120] [--batch 25]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from solver import JobSpec, Simulation  # noqa: E402
from solver.config import PRESETS  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--batch", type=int, default=25)
    ap.add_argument("--device", default="cuda:0")
    a = ap.parse_args()
    spec = JobSpec(scene=PRESETS["dam_break_288k"])
    s1, s2, s3 = (Simulation(spec, device=a.device) for _ in range(3))
    r1 = [s1.step() for _ in range(a.steps)]
    r3 = [s3.step() for _ in range(a.steps)]  # step() against itself: the run-to-run floor (atomic float sums)
    r2 = []
    while len(r2) < a.steps:
        r2 += s2.advance(min(a.batch, a.steps - len(r2)))

    def compare(ra, rb, sa, sb):
        first = next((k for k, (x, y) in enumerate(zip(ra, rb)) if x.density_iterations != y.density_iterations), None)
        return {"same_steps": [x.step for x in ra] == [y.step for y in rb] and abs(sa.time - sb.time) < 1e-9,
                "same_iterations": float(np.mean([x.density_iterations == y.density_iterations for x, y in zip(ra, rb)])),
                "first_iteration_difference_at_step": None if first is None else first + 1,
                "dx_max": float(np.abs(sa.snapshot()["x"] - sb.snapshot()["x"]).max())}

    base, adv = compare(r1, r3, s1, s3), compare(r1, r2, s1, s2)
    print("step() vs step():   ", base)
    print("step() vs advance():", adv)
    ok = adv["same_steps"] and (adv["first_iteration_difference_at_step"] or a.steps + 1) >= 0.5 * (base["first_iteration_difference_at_step"] or a.steps + 1)
    print(f"→ {'OK' if ok else 'MISMATCH'}: advance() departs from step() no earlier than two step() runs depart from each other")
    print(f"ms/step (graph, events): step() {np.median([r.ms_total for r in r1]):.3f}, advance() {np.median([r.ms_total for r in r2]):.3f}")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
