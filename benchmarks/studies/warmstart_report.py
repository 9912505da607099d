"""Turns `benchmarks/warmstart.py` output into `warmstart.md` tables (paper side by side) and plots.

    python benchmarks/warmstart_report.py DIR [--card NAME] [--command CMD]
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

P = 0.01
# Carensac et al. 2021, Tables 5–7 (their GPU; time is their "avg computation time"; thresholds in %)
PAPER = {
    # (warm start, density %, divergence %, min divergence iterations): (time, std F_y [N], density it, divergence it)
    ("off", 0.1, 0.1, 1): (170, 247, 12.20, 1.00), ("off", 0.01, 0.1, 1): (1046, 4, 100.0, 1.00),
    ("splishsplash", 0.1, 0.1, 1): (82, 2569, 2.88, 1.31), ("splishsplash", 0.01, 0.1, 1): (165, 2512, 11.80, 1.08),
    ("splishsplash", 0.001, 0.1, 1): (400, 2445, 35.58, 1.08), ("splishsplash", 0.0001, 0.1, 1): (898, 2496, 100.0, 1.08),
    ("splishsplash", 0.1, 0.01, 1): (188, 2527, 3.18, 10.65), ("splishsplash", 0.01, 0.01, 1): (196, 655, 12.93, 1.89),
    ("splishsplash", 0.001, 0.01, 1): (850, 702, 78.44, 1.20), ("splishsplash", 0.0001, 0.01, 1): (904, 854, 100.0, 1.42),
    ("splishsplash", 0.1, 0.001, 1): (553, 1161, 2.67, 56.92), ("splishsplash", 0.01, 0.001, 1): (296, 67, 14.43, 10.49),
    ("splishsplash", 0.001, 0.001, 1): (669, 24, 59.47, 4.62), ("splishsplash", 0.0001, 0.001, 1): (1045, 36, 100.0, 9.11),
    ("splishsplash", 0.1, 0.0001, 1): (1095, 1198, 2.66, 100.0), ("splishsplash", 0.01, 0.0001, 1): (1057, 39, 13.23, 100.0),
    ("splishsplash", 0.001, 0.0001, 1): (1560, 25, 57.56, 100.0), ("splishsplash", 0.0001, 0.0001, 1): (1776, 55, 100.0, 100.0),
    ("off", 0.1, 0.1, 2): (173, 4114, 11.92, 2.00), ("off", 0.1, 0.1, 3): (182, 4012, 11.68, 3.00),
    ("splishsplash", 0.1, 0.1, 2): (101, 1525, 3.20, 2.00), ("splishsplash", 0.1, 0.1, 3): (113, 2192, 3.29, 3.00),
    ("splishsplash", 0.1, 0.1, 5): (134, 2192, 3.28, 5.00),
    ("splishsplash", 0.01, 0.1, 2): (214, 149, 15.67, 2.00), ("splishsplash", 0.01, 0.1, 3): (223, 114, 16.28, 3.00),
    ("splishsplash", 0.01, 0.1, 5): (240, 186, 15.05, 5.00),
}


def key(params: dict):
    return (params["warm_start"], round(params["density_threshold"] / P, 6), round(params["divergence_threshold"] / P, 6),
            params.get("min_divergence_iterations", 1))


def fmt(v, nd=2):
    return "–" if v is None else (f"{v:.{nd}f}" if isinstance(v, float) else str(v))


def table(rows, title):
    out = [f"### {title}", "",
           "| warm start | η % | η^v % | min it^v | extra | ours ms/step | ours F_y std [N] | std / ρ0gV | mean / ρ0gV | ours it ρ / div |"
           " paper time | paper F_y std [N] | paper it ρ / div |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        p = r["params"]
        k = key(p)
        extra = ", ".join(f"{n}={v}" for n, v in p.items() if n not in ("warm_start", "density_threshold", "divergence_threshold",
                                                                           "min_divergence_iterations")) or ""
        pap = PAPER.get(k) if not extra else None
        if r.get("failure"):
            extra = (extra + "; " if extra else "") + f"**failed after {r['failure']['steps_done']} steps: {r['failure']['reason']}**"
        out.append(f"| {k[0]} | {k[1]:g} | {k[2]:g} | {k[3]} | {extra} | {r['ms_per_step']:.2f} | {r['fy_std']:.1f} | {100 * r['fy_std_over_buoyancy']:.2f} % | "
                   f"{r['fy_mean_over_buoyancy']:.4f} | {r['density_iterations']:.1f} / {r['divergence_iterations']:.2f} | "
                   + (f"{pap[0]} | {pap[1]} | {pap[2]:.2f} / {pap[3]:.2f} |" if pap else "– | – | – |"))
    return out + [""]


def plots(d: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = {p.stem.removeprefix("series_"): list(csv.DictReader(open(p))) for p in sorted(d.glob("series_*.csv"))}
    if not series:
        return []
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    for name, rows in series.items():
        step = [int(r["step"]) for r in rows]
        axes[0].plot(step, [float(r["fy"]) for r in rows], label=name, lw=1)
        axes[1].plot(step, [float(r["density_iterations"]) for r in rows], label=name, lw=1)
        axes[2].plot(step, [float(r["kappa_density_mean"]) for r in rows], label=name, lw=1)
    axes[0].set_ylabel("F_y [N]")
    axes[1].set_ylabel("density iterations")
    axes[2].set_ylabel("mean stored κ (density)")
    axes[2].set_xlabel("step")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(d / "warmstart_series.png", dpi=110)
    return ["warmstart_series.png"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--card", default="?")
    ap.add_argument("--command", default="python benchmarks/warmstart.py")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    d = Path(a.dir)
    data = json.loads((d / "rows.json").read_text())
    rows = data["rows"]
    lines = [f"# Warm start on the immersed sphere — {a.card}", "",
             f"Scene: {json.dumps(data['scene'])}; {data['steps']} steps per configuration after the shared settled state"
             f" (statistics over the last {data['steps'] - data.get('discard', 0)}).",
             f"Command: `{a.command}`.", ""]
    for group, title in (("T5", "Table 5 / 6: thresholds, warm start off and on"), ("T7", "Table 7: minimum divergence iterations"),
                         ("ours", "Our warm start and adaptive thresholds"), ("filt", "filtered with a minimum of density iterations")):
        sel = [r for r in rows if r["group"].startswith(group)]
        if sel:
            lines += table(sel, title)
    for png in plots(d):
        lines += [f"![{png}]({png})", ""]
    Path(a.out or d / "warmstart.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
