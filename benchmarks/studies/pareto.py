"""Run time against error: solver settings swept on the immersed sphere and the dam break.

For each warm-start mode and density threshold η (η^v = 10 η): ms per step (the device's own timing),
and the errors — std of F_y on the settled sphere (fraction of ρ0gV), the mean density error of the
dam break, and the dam break's surge front against measured fronts: Martin & Moyce (1952) for a
column twice as high as wide (the small scene), Koshizuka & Oka (1996) for a square column (the
paper's scene). The non-dominated configurations form the Pareto front, plotted and tabled.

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

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from solver import JobSpec, Simulation, SimulationFailed  # noqa: E402

# each family is swept over η (η^v = 10 η); "filtered, calm" is issue #6's recipe for the sphere at rest (warmstart.md)
MODES = {"off": {"warm_start": "off"}, "splishsplash": {"warm_start": "splishsplash"}, "filtered": {"warm_start": "filtered"},
         "filtered, calm": {"warm_start": "filtered", "filter_blend": 0.01, "min_density_iterations": 20,
                            "min_divergence_iterations": 8, "warm_start_clamp": 1.0}}

# Measured surge fronts: Z = z/a against T = t·√(2g/a), z the front's distance from the column's back
# wall, a the column's initial width. Published figures, as digitised in PySPH's examples/db_exp_data.py:
# Martin & Moyce 1952, Phil. Trans. R. Soc. Lond. A 244, 312–324, Fig. 3, n² = 2 (height 2a), a = 2.25 in;
# Koshizuka & Oka 1996, Nucl. Sci. Eng. 123, 421–434, square column (n² = 1).
FRONT_DATA = {
    2: ("Martin & Moyce 1952, n² = 2", np.array([
        (0.832, 1.217), (1.219, 1.474), (1.997, 2.292), (2.547, 2.995), (3.345, 4.134), (4.034, 4.944), (4.418, 5.881),
        (5.091, 6.980), (5.685, 7.945), (6.306, 8.966), (6.822, 9.986), (7.439, 10.963), (8.031, 11.977), (8.633, 13.005),
        (9.237, 13.970)])),
    1: ("Koshizuka & Oka 1996, n² = 1", np.array([
        (0.0, 1.000), (0.381, 1.111), (0.769, 1.252), (1.153, 1.505), (1.537, 1.892), (1.935, 2.241), (2.323, 2.615),
        (2.719, 3.003), (3.096, 3.624)])),
}


def front_error(t, x, a: float, n2: int, x_max: float):
    """Mean of Z_sim / Z_measured over the measured range, while the front is short of the far wall."""
    name, data = FRONT_DATA[n2]
    T, Z = t * math.sqrt(2 * 9.81 / a), x / a
    ok = (T >= data[0, 0]) & (T <= data[-1, 0]) & (x < 0.9 * x_max)
    if not ok.any():
        return name, None
    return name, float(np.mean(Z[ok] / np.interp(T[ok], data[:, 0], data[:, 1])))
ETAS = (1e-3, 3e-4, 1e-4, 3e-5)
SCALES = {
    "small": {"sphere": {"kind": "immersed_sphere", "spacing": 0.1, "box": [1.6, 1.6, 1.6], "fluid_height": 1.4, "radius": 0.4,
                         "settle_time": 1.5},
              # a column twice as high as wide (Martin & Moyce's n² = 2), across the whole depth
              "dam": {"kind": "dam_break", "box": [1.6, 0.6, 0.2], "fluid": [0.2, 0.4, 0.2], "spacing": 0.02}},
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
            p = MODES[mode] | {"density_threshold": eta, "divergence_threshold": 10 * eta}
            s = Simulation(spec, device=device, checkpoint=ckpt)
            s.set_params(p)
            try:
                recs = [s.step() for _ in range(steps)]
            except SimulationFailed as e:
                rows.append({"scene": "sphere", "mode": mode, **p, "failed": e.reason})
                continue
            fy = np.array([r.forces["sphere"][1] for r in recs])
            b = s.solids[1].buoyancy
            rows.append({"scene": "sphere", "mode": mode, **p, "ms": statistics.median(r.ms_total for r in recs),
                         "it": float(np.mean([r.density_iterations for r in recs])),
                         "error": float(fy.std() / b), "fy_mean": float(fy.mean() / b)})
    return rows


def dam_rows(scene, t_end, device):
    fluid = scene.get("fluid", [6.0, 6.0, 4.0])
    a = fluid[0]
    n2 = round(fluid[1] / fluid[0])  # height / width: which measurement applies
    rows = []
    for mode in MODES:
        for eta in ETAS:
            p = MODES[mode] | {"density_threshold": eta, "divergence_threshold": 10 * eta}
            sim = Simulation(JobSpec(scene=scene, params=p), device=device)
            recs = []
            try:
                while sim.time < t_end - 1e-9:
                    recs.append(sim.step())
            except SimulationFailed as e:
                rows.append({"scene": "dam", "mode": mode, **p, "failed": e.reason})
                continue
            # surge front against the measured one, while the front is in the open (short of the far wall)
            t = np.array([r.time for r in recs])
            x = np.array([r.front_x for r in recs])
            ref, ratio = front_error(t, x, a, n2, scene.get("box", [16.0])[0])
            rows.append({"scene": "dam", "mode": mode, **p, "ms": statistics.median(r.ms_total for r in recs),
                         "it": float(np.mean([r.density_iterations for r in recs])),
                         "error": float(np.mean([r.density_error for r in recs])),
                         "front_reference": ref, "front_over_measured": ratio,
                         "front": [[float(ti), float(xi)] for ti, xi in zip(t[::5], x[::5])]})
    return rows


def report(rows, out: Path, title: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = [f"# Run time against error — {title}", "", f"Command: `python benchmarks/pareto.py {' '.join(sys.argv[1:])}`", ""]
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.5))

    def front_err(r):
        return abs(r["front_over_measured"] - 1.0) if r.get("front_over_measured") else None

    panels = ((axes[0], "sphere", "std F_y / ρ0gV", lambda r: r["error"]),
              (axes[1], "dam", "mean density error (fraction of ρ0)", lambda r: r["error"]),
              (axes[2], "dam", "|front / measured front − 1|", front_err))
    for ax, scene, label, err in panels:
        sel = [r for r in rows if r["scene"] == scene and "failed" not in r and err(r) is not None]
        front_pts = set(pareto([(r["ms"], err(r)) for r in sel]))
        for mode, marker in zip(MODES, "os^D"):
            pts = [r for r in sel if r["mode"] == mode]
            ax.scatter([r["ms"] for r in pts], [err(r) for r in pts], marker=marker, label=mode)
        fr = sorted((sel[i] for i in front_pts), key=lambda r: r["ms"])
        ax.plot([r["ms"] for r in fr], [err(r) for r in fr], "k--", lw=1, label="Pareto front")
        ax.set_xlabel("ms per step")
        ax.set_ylabel(label)
        ax.set_yscale("log")
        ax.set_title(scene if err is not front_err else "dam: surge front")
        ax.legend()
        if err is front_err:
            continue
        front = front_pts
        lines += [f"## {scene}", "", "| warm start | η | η^v | ms/step | density it | error | on the front | extra |", "|---|---|---|---|---|---|---|---|"]
        for i, r in enumerate(sel):
            extra = f"mean F_y/ρ0gV {r['fy_mean']:.3f}" if scene == "sphere" else (
                f"front / measured {r['front_over_measured']:.3f}" if r.get("front_over_measured") else "")
            lines.append(f"| {r['mode']} | {r['density_threshold']:g} | {r['divergence_threshold']:g} | {r['ms']:.2f} | {r['it']:.1f} | "
                         f"{r['error']:.3g} | {'yes' if i in front else ''} | {extra} |")
        for r in rows:
            if r["scene"] == scene and "failed" in r:
                lines.append(f"| {r['mode']} | {r['density_threshold']:g} | {r['divergence_threshold']:g} | – | – | failed: {r['failed']} | | |")
        if scene == "dam":
            ref = next((r["front_reference"] for r in sel if r.get("front_reference")), "")
            lines += ["", f"Surge front: the leading particle's x over the column width, against {ref} at the same "
                      "T = t·√(2g/a), averaged over the measured range before the front nears the far wall."]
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
