"""Run time against error: solver settings swept on the immersed sphere and the dam break.

For each warm-start mode and density threshold η (η^v = 10 η): ms per step (the device's own timing),
and the errors — std of F_y on the settled sphere (fraction of ρ0gV), the mean density error of the
dam break, and the dam break's surge front against Ritter's dry-bed solution x = a + 2√(ga)·t
(shallow water; measured fronts, e.g. Martin & Moyce 1952, run behind it). The non-dominated
configurations form the Pareto front, plotted and tabled.

    python benchmarks/pareto.py --device cuda:0 --scale 1        # paper-size scenes (GPU)
    python benchmarks/pareto.py --device cpu --scale small       # the committed CPU run
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from solver import JobSpec, Simulation, SimulationFailed  # noqa: E402

MODES = ("off", "splishsplash", "filtered")
ETAS = (1e-3, 3e-4, 1e-4, 3e-5)
SCALES = {
    "small": {"sphere": {"kind": "immersed_sphere", "spacing": 0.1, "box": [1.6, 1.6, 1.6], "fluid_height": 1.4, "radius": 0.4,
                         "settle_time": 1.5},
              "dam": {"kind": "dam_break", "box": [1.6, 0.8, 0.4], "fluid": [0.4, 0.4, 0.4], "spacing": 0.025}},
    "paper": {"sphere": {"kind": "immersed_sphere", "settle_time": 2.0}, "dam": {"kind": "dam_break", "spacing": 0.0794}},
}


def pareto(points):
    """Indices of the points not dominated in (time, error), both lower-is-better."""
    keep = []
    for i, (t, e) in enumerate(points):
        if not any((t2 <= t and e2 <= e) and (t2 < t or e2 < e) for j, (t2, e2) in enumerate(points) if j != i):
            keep.append(i)
    return keep


def sphere_rows(scene, steps, device):
    spec = JobSpec(scene=scene, params={"warm_start": "off"})
    sim = Simulation(spec, device=device)
    while sim.time < scene["settle_time"] - 1e-9:
        sim.step()
    ckpt = sim.checkpoint()
    rows = []
    for mode in MODES:
        for eta in ETAS:
            p = {"warm_start": mode, "density_threshold": eta, "divergence_threshold": 10 * eta}
            s = Simulation(spec, device=device, checkpoint=ckpt)
            s.set_params(p)
            try:
                recs = [s.step() for _ in range(steps)]
            except SimulationFailed as e:
                rows.append({"scene": "sphere", **p, "failed": e.reason})
                continue
            fy = np.array([r.forces["sphere"][1] for r in recs])
            b = s.solids[1].buoyancy
            rows.append({"scene": "sphere", **p, "ms": statistics.median(r.ms_total for r in recs),
                         "it": float(np.mean([r.density_iterations for r in recs])),
                         "error": float(fy.std() / b), "fy_mean": float(fy.mean() / b)})
    return rows


def dam_rows(scene, t_end, device):
    a = scene.get("fluid", [6.0, 6.0, 4.0])[0]
    rows = []
    for mode in MODES:
        for eta in ETAS:
            p = {"warm_start": mode, "density_threshold": eta, "divergence_threshold": 10 * eta}
            sim = Simulation(JobSpec(scene=scene, params=p), device=device)
            recs = []
            try:
                while sim.time < t_end - 1e-9:
                    recs.append(sim.step())
            except SimulationFailed as e:
                rows.append({"scene": "dam", **p, "failed": e.reason})
                continue
            # surge front against Ritter, while the front is in the open (before it reaches the far wall)
            t = np.array([r.time for r in recs])
            x = np.array([r.front_x for r in recs])
            ritter = a + 2 * math.sqrt(9.81 * a) * t
            box_x = scene.get("box", [16.0])[0]
            ok = ritter < 0.9 * box_x
            rows.append({"scene": "dam", **p, "ms": statistics.median(r.ms_total for r in recs),
                         "it": float(np.mean([r.density_iterations for r in recs])),
                         "error": float(np.mean([r.density_error for r in recs])),
                         "front_over_ritter": float(np.mean(x[ok] / ritter[ok])) if ok.any() else None,
                         "front": [[float(ti), float(xi)] for ti, xi in zip(t[::5], x[::5])]})
    return rows


def report(rows, out: Path, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = [f"# Run time against error — {title}", ""]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, scene, label in ((axes[0], "sphere", "std F_y / ρ0gV"), (axes[1], "dam", "mean density error (fraction of ρ0)")):
        sel = [r for r in rows if r["scene"] == scene and "failed" not in r]
        front = set(pareto([(r["ms"], r["error"]) for r in sel]))
        for mode, marker in zip(MODES, "os^"):
            pts = [r for r in sel if r["warm_start"] == mode]
            ax.scatter([r["ms"] for r in pts], [r["error"] for r in pts], marker=marker, label=mode)
        fr = sorted((sel[i] for i in front), key=lambda r: r["ms"])
        ax.plot([r["ms"] for r in fr], [r["error"] for r in fr], "k--", lw=1, label="Pareto front")
        ax.set_xlabel("ms per step")
        ax.set_ylabel(label)
        ax.set_yscale("log")
        ax.set_title(scene)
        ax.legend()
        lines += [f"## {scene}", "", "| warm start | η | η^v | ms/step | density it | error | on the front | extra |", "|---|---|---|---|---|---|---|---|"]
        for i, r in enumerate(sel):
            extra = f"mean F_y/ρ0gV {r['fy_mean']:.3f}" if scene == "sphere" else (
                f"front / Ritter {r['front_over_ritter']:.3f}" if r.get("front_over_ritter") else "")
            lines.append(f"| {r['warm_start']} | {r['density_threshold']:g} | {r['divergence_threshold']:g} | {r['ms']:.2f} | {r['it']:.1f} | "
                         f"{r['error']:.3g} | {'yes' if i in front else ''} | {extra} |")
        for r in rows:
            if r["scene"] == scene and "failed" in r:
                lines.append(f"| {r['warm_start']} | {r['density_threshold']:g} | {r['divergence_threshold']:g} | – | – | failed: {r['failed']} | | |")
        lines.append("")
    fig.tight_layout()
    fig.savefig(out / "pareto.png", dpi=110)
    lines += ["![pareto](pareto.png)", ""]
    (out / "pareto.md").write_text("\n".join(lines))
    print("\n".join(lines))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--scale", choices=sorted(SCALES), default="paper")
    ap.add_argument("--sphere-steps", type=int, default=300)
    ap.add_argument("--dam-time", type=float, default=0.4)
    ap.add_argument("--title", default="")
    ap.add_argument("--out", default="benchmarks/results/pareto")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    sc = SCALES[a.scale]
    rows = sphere_rows(sc["sphere"], a.sphere_steps, a.device) + dam_rows(sc["dam"], a.dam_time, a.device)
    (out / "pareto.json").write_text(json.dumps(rows, indent=1))
    report(rows, out, a.title or f"{a.scale} scenes on {a.device}")


if __name__ == "__main__":
    main()
