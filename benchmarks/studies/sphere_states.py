"""The immersed sphere's rows from several settled states side by side (`warmstart.py --only rows` outputs).

Each settled state is a new sample of the tank's residual motion (GPU runs are not reproducible), so a row's std F_y is
read against the no-warm-start row of the same state and over several states, not from one run.

    python benchmarks/sphere_states.py archive/results/dam_h100/sphere/settle4_*/rows.json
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
    ap.add_argument("--series", action="store_true", help="also analyse the per-step series kept next to each rows.json")
    a = ap.parse_args()
    by: dict[str, list[tuple[str, dict]]] = defaultdict(list)
    for f in a.files:
        d = json.loads(Path(f).read_text())
        for r in d["rows"]:
            by[label(r["params"])].append((Path(f).parent.name, r | {"steps": d["steps"], "discard": d["discard"]}))
    print("| warm start and parameters | states | std F_y / ρ0gV, each state | mean of the stds | mean F_y / ρ0gV | ms/step "
          "| put back out of the sphere, each state |")
    print("|---|---|---|---|---|---|---|")
    for name, rs in by.items():
        stds = [100 * r["fy_std_over_buoyancy"] for _, r in rs]
        print(f"| {name} | {len(rs)} | {', '.join(f'{s:.2f} %' for s in stds)} | {statistics.mean(stds):.2f} % "
              f"| {min(r['fy_mean_over_buoyancy'] for _, r in rs):.4f}–{max(r['fy_mean_over_buoyancy'] for _, r in rs):.4f} "
              f"| {statistics.median(r['ms_per_step'] for _, r in rs):.2f} "
              f"| {', '.join(str(r['returned']) if 'returned' in r else '–' for _, r in rs)} |")  # rows before the count: –
    if a.series:
        d0 = json.loads(Path(a.files[0]).read_text())
        series_table(a.files, d0["discard"], d0["rows"][0]["buoyancy"])


def series_table(files: list[str], discard: int, buoyancy: float) -> None:
    """Per row with a kept series (`warmstart.py --series-all`): std F_y, std after removing a straight-line trend (what a
    slow drift of the whole pressure field adds), and the period of the strongest oscillation left."""
    import numpy as np

    print("\n| state | row | std F_y / ρ0gV | without its linear trend | trend over the window | strongest period [steps] | its share of the variance |")
    print("|---|---|---|---|---|---|---|")
    for f in files:
        d = json.loads(Path(f).read_text())
        for k, r in enumerate(d["rows"]):
            sf = sorted(Path(f).parent.glob(f"series_{k}_*.csv"))
            if not sf:
                continue
            fy = np.genfromtxt(sf[0], delimiter=",", names=True)["fy"][discard:] / buoyancy
            t = np.arange(len(fy))
            fit = np.polyval(np.polyfit(t, fy, 1), t)
            res = fy - fit
            spec = np.abs(np.fft.rfft(res)) ** 2
            spec[0] = 0.0
            j = int(np.argmax(spec))
            print(f"| {Path(f).parent.name} | {label(r['params'])} | {100 * fy.std():.2f} % | {100 * res.std():.2f} % "
                  f"| {100 * (fit[-1] - fit[0]):+.2f} % | {len(res) / j:.1f} | {spec[j] / spec.sum():.2f} |")


if __name__ == "__main__":
    main()
