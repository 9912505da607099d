"""The immersed sphere's rows from several settled states side by side (`warmstart.py --only rows` outputs).

Each settled state is a new sample of the tank's residual motion (GPU runs are not reproducible), so a row's std F_y is
read against the no-warm-start row of the same state and over several states, not from one run.

    python benchmarks/sphere_states.py benchmarks/results/dam_h100/sphere/settle4_*/rows.json
"""

from __future__ import annotations

import argparse
import json
import statistics
from collections import defaultdict
from pathlib import Path

SKIP = {"density_threshold", "divergence_threshold"}


def label(params: dict) -> str:
    p = {k: v for k, v in params.items() if k not in SKIP}
    mode = p.pop("warm_start")
    return mode + ("" if not p else " " + ", ".join(f"{k.replace('_iterations', '')} {v}" for k, v in sorted(p.items())))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("files", nargs="+")
    a = ap.parse_args()
    by: dict[str, list[tuple[str, dict]]] = defaultdict(list)
    for f in a.files:
        d = json.loads(Path(f).read_text())
        for r in d["rows"]:
            by[label(r["params"])].append((Path(f).parent.name, r | {"steps": d["steps"], "discard": d["discard"]}))
    print("| warm start and parameters | states | std F_y / ρ0gV, each state | mean of the stds | mean F_y / ρ0gV | ms/step |")
    print("|---|---|---|---|---|---|")
    for name, rs in by.items():
        stds = [100 * r["fy_std_over_buoyancy"] for _, r in rs]
        print(f"| {name} | {len(rs)} | {', '.join(f'{s:.2f} %' for s in stds)} | {statistics.mean(stds):.2f} % "
              f"| {min(r['fy_mean_over_buoyancy'] for _, r in rs):.4f}–{max(r['fy_mean_over_buoyancy'] for _, r in rs):.4f} "
              f"| {statistics.median(r['ms_per_step'] for _, r in rs):.2f} |")


if __name__ == "__main__":
    main()
