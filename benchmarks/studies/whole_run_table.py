"""Markdown table of `whole_run.py` results, grouped by warm start and parameters (repeats pooled).

GPU runs of a splashing dam break are not reproducible (atomic sums in another order each run), so a setting is judged
by how many of its repeats finish and by the spread of what they measure, not by one run.

    python benchmarks/whole_run_table.py archive/results/dam_h100/*.json [--out table.md]
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path


def label(r: dict) -> str:
    p = dict(r["params"])
    mode = p.pop("warm_start", "splishsplash")
    num = r.get("numerics") or {}
    return (mode + ("" if not p else " " + ", ".join(f"{k} {v}" for k, v in sorted(p.items())))
            + ("" if not num else " (" + ", ".join(f"{k} {v}" for k, v in sorted(num.items())) + ")"))


def span(xs: list[float], fmt: str) -> str:
    if not xs:
        return "—"
    lo, hi = min(xs), max(xs)
    return format(lo, fmt) if lo == hi else f"{format(lo, fmt)}–{format(hi, fmt)}"


def table(runs: list[dict]) -> str:
    groups: dict[str, list[dict]] = defaultdict(list)
    for r in runs:
        groups[label(r)].append(r)
    rows = ["| warm start and parameters | finished | failed at step | wall s (finished) | median ms a step | density it | largest speed m/s | lost "
            "| of which ejected | largest energy / initial |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for name, rs in groups.items():
        ok = [r for r in rs if r["status"] == "finished"]
        failed = sorted(int(r["status"].split("step ")[1].split(":")[0]) for r in rs if r["status"] != "finished")
        rows.append(
            f"| {name} | {len(ok)} of {len(rs)} | {', '.join(map(str, failed)) or '—'} | {span([r['wall_s_total'] for r in ok], '.2f')} "
            f"| {span([r['ms_step_median'] for r in rs], '.2f')} | {span([r['density_iterations_mean'] for r in rs], '.1f')} "
            f"| {span([r['max_speed'] for r in ok], '.0f')} | {span([r['lost_last'] for r in ok], 'd')} "
            f"| {span([r['ejected_last'] for r in ok if r.get('ejected_last') is not None], 'd')} "
            f"| {span([r['energy_max_over_initial'] for r in ok if len(r.get('energy_j_per_kg', [])) > 1], '.4f')} |"
        )
    return "\n".join(rows) + "\n"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("files", nargs="+")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    runs = [r for f in a.files for r in json.loads(Path(f).read_text())]
    md = table(runs)
    print(md)
    if a.out:
        Path(a.out).write_text(md)


if __name__ == "__main__":
    main()
