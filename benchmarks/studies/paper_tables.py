"""GPU benchmark: the seed paper's Tables 1–4 and Fig. 3 re-run with the `Numerics` switches.

One call measures, on the paper's dam break (box 16 × 8 × 4 m, fluid 6 × 6 × 4 m, spacing 0.05 m:
1.1 M fluid + ~420 k boundary particles; the 288 k variant at spacing 0.0794), every step with the
solvers pinned to exactly 12 density and 2 divergence iterations (min = max: the paper's
normalisation), so rows are comparable:

- Table 1: layout vec3/vec4 × precision fp32/fp64 (288 k; the paper reports the whole 5 s, 1667 steps)
- Table 2: curve random/xyz/morton/hilbert × neighbour order sorted/traversal, step time without
  the neighbour phase (the paper removed list construction and sorting) and with it (1.1 M)
- Table 3: neighbour-phase time (index pass + sort + list build) with sorted lists, each curve
  computed and read from the per-cell key table (the paper's "Hilbert-storage") (1.1 M)
- Fig. 3: sort frequency k = 1 … 500 for xyz/morton/hilbert, mean step over `--fig3-steps` steps
  from t = 0 (288 k, so that k = 500 fits a whole period in the time budget)
- Table 4: kernel evaluation direct/table/table_const × fp32/fp64 (1.1 M)
- beyond the paper: neighbour storage lists vs cells at several particle counts

Step time: median of CUDA events around each step, the step replayed as one CUDA graph
(`Numerics.cuda_graph`); phase times from a few extra steps launched kernel by kernel with events
between phases. All kernels are compiled up front in parallel (`wp.force_load`).

    python benchmarks/paper_tables.py [--scale 1] [--steps 20] [--fig3-steps 500] [--out benchmarks/results]

``--scale s`` multiplies every spacing by s (s = 4: ~17 k particles for a quick run; the CPU smoke
test is ``--scale 6 --steps 2 --fig3-steps 2 --device cpu``). Expected runtime on an H100 at
``--scale 1``: about 3 minutes, surely under 6 (≈ 0.5–1 min of parallel kernel compilation, 113
modules, on a fresh machine; 29 runs of ~1 s set-up + ~30 steps at 1.1–2.2 M; Fig. 3's 18 runs × 500
steps of the 288 k scene ≈ 30 s). CPU smoke test above: 15 s on 2 cores (cached kernels). Writes
``paper_tables.md``, ``paper_tables.json`` and PNG plots into ``--out``.
"""

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import warp as wp  # noqa: E402
from common import PINNED, card  # noqa: E402

from solver import JobSpec, Numerics, Simulation  # noqa: E402
from solver.dfsph_kernels import Features, make_dfsph_kernels  # noqa: E402
from solver.metrics import PHASES  # noqa: E402
from solver.neighbors import make_neighbor_kernels  # noqa: E402
from solver.simulation import bytes_per_particle  # noqa: E402

SPACING_1M, SPACING_288K = 0.05, 0.0794
STEPS_5S = round(5.0 / 0.003)

# The paper's figures (Carensac et al. 2021). Table 3 and Fig. 3 lost their numbers in the text
# extraction of shared/seed/000_9727095551d2d5cf.txt; what the text says about them is quoted instead.
PAPER_T1 = {  # seconds for the 5 s dam break, 288 k: (fp32, fp32 padded, fp64, fp64 padded)
    "GTX 1070": (84, 82, 216, 216), "RTX 2070 Super": (31.6, 34.9, 219, 196), "Quadro 4000k": (456, 525, 752, 791)}
PAPER_T2 = {  # ms per step, 1.1 M, neighbour lists and sorting excluded: random, xyz, morton, hilbert
    "GeForce 32 bits, neighbors sorted": (600.2, 294.7, 302.8, 285.7), "GeForce 32 bits, neighbors XYZ": (None, 294.7, 307.6, 298.3),
    "Quadro 32 bits, neighbors sorted": (None, 2403.9, 2343.7, 2170.0), "Quadro 32 bits, neighbors XYZ": (None, 2403.9, 2532.5, 2420.1)}
PAPER_T3_TEXT = ("Table 3's numbers are lost in the text extraction. The text: with the index in a lookup table the cost is "
                 "'around 10% of the construction time for the XYZ curve and 15% for the Morton curve, bringing the Morton curve "
                 "computation time close to the ones using the Hilbert curve'; the construction cost of the complex curves "
                 "'surpasses the benefit' for Morton and 'roughly equals' it for Hilbert (GTX 1070, fp32). Sorting all data: 3–5 ms.")
PAPER_F3_TEXT = ("Fig. 3's values are lost in the text extraction. The text: at k = 500 (SPlisHSPlasH's frequency) 'the XYZ index is "
                 "now 50ms slower than the other two'; Morton and Hilbert are 'more robust to less ordered data'; no k gives a "
                 "significant gain over sorting every step ('or 2 if a gain of around 1.5ms is desirable').")
PAPER_T4 = {  # ms per step, 1.1 M: direct, global-memory table, constant-memory table
    "GeForce 32 bits": (317.7, 401.9, 317.1), "GeForce 64 bits": (824.8, 546.1, 555.1),
    "Quadro 32 bits": (2437.7, 2663.5, 2526.1), "Quadro 64 bits": (4407.1, 4290.3, 4039.6)}


def dam(spacing: float) -> dict:
    return {"kind": "dam_break", "spacing": spacing}


def precompile(configs: list[dict], device: str):
    """Build every configuration's kernels and compile them in parallel (what Simulation would compile lazily)."""
    modules = {}
    for numerics in configs:
        num = Numerics(**numerics)
        dtype = wp.float32 if num.precision == "fp32" else wp.float64
        f = Features.of(num)
        kernels = list(make_neighbor_kernels(dtype, num.curve, num.curve_table, f.perm, num.layout, num.neighbor_order == "sorted").values())
        for viscous in (False, True):
            kernels += list(make_dfsph_kernels(dtype, True, False, viscous, f).values())
        for k in kernels:
            modules[id(k.module)] = k.module
    t = time.perf_counter()
    wp.force_load(device=device, modules=list(modules.values()), max_workers=os.cpu_count())
    return len(modules), time.perf_counter() - t


def del_sim_memory(device: str):
    import gc

    gc.collect()
    if device.startswith("cuda"):
        wp.synchronize_device(device)


def measure(scene: dict, numerics: dict, steps: int, warmup: int, phase_steps: int, device: str) -> dict:
    t0 = time.perf_counter()
    spec = JobSpec(scene=scene, params=PINNED, numerics={**numerics, "cuda_graph": True})
    used0 = wp.get_mempool_used_mem_current(device) if device.startswith("cuda") else 0
    sim = Simulation(spec, device=device)
    used = (wp.get_mempool_used_mem_current(device) - used0) if device.startswith("cuda") else 0
    setup = time.perf_counter() - t0
    for _ in range(warmup):
        sim.step()
    recs = [sim.step() for _ in range(steps)]
    sim.spec.backend.cuda_graph = False  # a few steps kernel by kernel, events between the phases
    precs = [sim.step() for _ in range(phase_steps)]
    bf, bb = bytes_per_particle(sim.spec)
    row = {
        "numerics": numerics, "fluid": sim.capacity, "boundary": sim.n_boundary, "setup_s": setup,
        "ms": statistics.median(r.ms_total for r in recs), "ms_mean": statistics.mean(r.ms_total for r in recs),
        "ms_series": [r.ms_total for r in recs],
        "phases": {p: statistics.median(r.ms_phase[p] for r in precs) for p in PHASES} if precs else {},
        "density_iterations": statistics.mean(r.density_iterations for r in recs),
        "divergence_iterations": statistics.mean(r.divergence_iterations for r in recs),
        "bytes_per_fluid_particle": bf, "device_bytes_per_fluid_particle": used / sim.capacity, "lost": recs[-1].lost,
    }
    print(json.dumps({k: v for k, v in row.items() if k != "ms_series"}), flush=True)
    return row


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", type=float, default=1.0, help="multiplies every spacing (1: the paper's sizes)")
    ap.add_argument("--steps", type=int, default=20, help="timed steps per configuration")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--phase-steps", type=int, default=3, help="extra steps without the graph, for phase times")
    ap.add_argument("--fig3-steps", type=int, default=500, help="steps of each Fig. 3 run (from t = 0)")
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--out", default="benchmarks/results")
    ap.add_argument("--replot", default=None, help="only redraw the plots (and the markdown) from a paper_tables.json")
    a = ap.parse_args()
    if a.replot:
        return replot(Path(a.replot))
    t_start = time.perf_counter()
    big, small = dam(SPACING_1M * a.scale), dam(SPACING_288K * a.scale)
    M = lambda scene, num, steps=a.steps: measure(scene, num, steps, a.warmup, a.phase_steps, a.device)  # noqa: E731

    t1 = [(lay, prec) for prec in ("fp32", "fp64") for lay in ("vec3", "vec4")]
    t2 = [("random", "traversal")] + [(c, o) for c in ("xyz", "morton", "hilbert") for o in ("sorted", "traversal")]
    t3 = [(c, tab) for c in ("xyz", "morton", "hilbert") for tab in (False, True)]
    f3_k = [1, 2, 5, 20, 100, 500]
    f3_curves = ("xyz", "morton", "hilbert")
    t4 = [(ke, prec) for prec in ("fp32", "fp64") for ke in ("direct", "table", "table_const")]
    sizes = [2.2, 1.5, 1.0, 0.7, 0.48]  # 0.11 M … 10.4 M fluid particles (lists); cells up to 1.1 M
    cell_sizes = [s for s in sizes if s >= 1.0]
    configs = ([{"layout": lay, "precision": p} for lay, p in t1] + [{"curve": c, "neighbor_order": o} for c, o in t2]
               + [{"curve": c, "curve_table": tab, "neighbor_order": "sorted"} for c, tab in t3]
               + [{"curve": c, "sort_every": k} for c in f3_curves for k in f3_k]
               + [{"kernel_eval": ke, "precision": p} for ke, p in t4] + [{"neighbor_storage": s} for s in ("lists", "cells")]
               + [{"boundary_storage": "cells"}])
    n_mod, t_comp = precompile(configs, a.device)
    print(f"compiled {n_mod} modules in {t_comp:.1f} s", flush=True)

    res = {"t1": {}, "t2": {}, "t3": {}, "f3": {}, "t4": {}, "storage": {}}
    for lay, p in t1:
        res["t1"][f"{lay},{p}"] = M(small, {"layout": lay, "precision": p})
    for c, o in t2:
        res["t2"][f"{c},{o}"] = M(big, {"curve": c, "neighbor_order": o})
    for c, tab in t3:
        res["t3"][f"{c},{tab}"] = res["t2"][f"{c},sorted"] if not tab else M(big, {"curve": c, "curve_table": True, "neighbor_order": "sorted"})
    for c in f3_curves:
        for k in f3_k:
            res["f3"][f"{c},{k}"] = measure(small, {"curve": c, "sort_every": k}, a.fig3_steps, 0, 0, a.device)
    for ke, p in t4:
        res["t4"][f"{ke},{p}"] = res["t2"]["xyz,traversal"] if (ke, p) == ("direct", "fp32") else M(big, {"kernel_eval": ke, "precision": p})
    for s in sizes:
        for st in ("lists", "bcells", "cells") if s in cell_sizes else ("lists", "bcells"):
            num = {"neighbor_storage": "lists", "boundary_storage": "cells"} if st == "bcells" else {"neighbor_storage": st}
            res["storage"][f"{s},{st}"] = M(dam(SPACING_1M * a.scale * s), num, min(a.steps, 10) if s < 1.0 else a.steps)
        del_sim_memory(a.device)

    gpu = card(a.device)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cmd = "python benchmarks/paper_tables.py " + " ".join(sys.argv[1:])
    total = time.perf_counter() - t_start
    lines = write_markdown(res, gpu, cmd, a, total, n_mod, t_comp)
    (out / "paper_tables.md").write_text("\n".join(lines) + "\n")
    (out / "paper_tables.json").write_text(json.dumps({"card": gpu, "command": cmd, "args": vars(a), "total_s": total, "n_modules": n_mod, "compile_s": t_comp,
                                                           "results": res}, indent=1))
    print("\n".join(lines))
    try:
        plots(res, out, gpu, f3_k, f3_curves, sizes)
    except ImportError:  # the GPU machine may lack matplotlib: `--replot paper_tables.json` draws them afterwards
        print("matplotlib missing: no plots written")


def _f(v, fmt="{:.2f}"):
    return "–" if v is None else fmt.format(v)


def write_markdown(res, gpu, cmd, a, total, n_mod, t_comp):
    big, small = res["t2"]["xyz,traversal"], res["t1"]["vec3,fp32"]
    L = [f"# The paper's Tables 1–4 and Fig. 3 re-run — {gpu}", "",
         f"Command: `{cmd}` (total {total:.0f} s, of which {t_comp:.0f} s compiling {n_mod} kernel modules in parallel).",
         f"Dam break: {big['fluid']:,} fluid + {big['boundary']:,} boundary particles ('1.1 M'), and {small['fluid']:,} + "
         f"{small['boundary']:,} ('288 k'); spacing × {a.scale:g}. Every step pinned to 12 density + 2 divergence iterations. "
         f"ms/step: median over {a.steps} steps after {a.warmup} warm-up steps (CUDA events, one graph per step); "
         "'neighbours' is the phase of index pass + sort + lists, from steps launched kernel by kernel. "
         "Paper columns: their cards (GTX 1070 = 'GeForce', Quadro 4000k), as printed.", ""]
    # Table 1
    L += ["## Table 1: layout × precision (288 k)", "",
          "| config | ms/step | 5 s (1667 steps) [s] | paper GTX 1070 [s] | paper RTX 2070 Super [s] | paper Quadro 4000k [s] |", "|---|---|---|---|---|---|"]
    for k, (lay, p) in enumerate([("vec3", "fp32"), ("vec4", "fp32"), ("vec3", "fp64"), ("vec4", "fp64")]):
        r = res["t1"][f"{lay},{p}"]
        L.append(f"| {p} {lay} | {r['ms']:.2f} | {r['ms'] * STEPS_5S / 1000:.2f} | " + " | ".join(str(v[k]) for v in PAPER_T1.values()) + " |")
    # Table 2
    curves = ("random", "xyz", "morton", "hilbert")
    L += ["", "## Table 2: cell index curve × neighbour order (1.1 M)", "",
          "Ours without the neighbour phase (the paper's definition), then the whole step. `random`: data shuffled every step "
          "(its lists in traversal order, so it appears in both rows).", "",
          "| row | " + " | ".join(curves) + " |", "|---|---|---|---|---|"]
    for o in ("sorted", "traversal"):
        def row(c, o=o):
            return res["t2"].get(f"{c},{o}") or res["t2"][f"{c},traversal"]
        L.append(f"| ours, neighbours {o}, solver only | " + " | ".join(f"{row(c)['ms'] - row(c)['phases'].get('neighbors', 0):.2f}" for c in curves) + " |")
        L.append(f"| ours, neighbours {o}, whole step | " + " | ".join(f"{row(c)['ms']:.2f}" for c in curves) + " |")
    for name, vals in PAPER_T2.items():
        L.append(f"| paper {name} | " + " | ".join(_f(v, "{:.1f}") for v in vals) + " |")
    # Table 3
    L += ["", "## Table 3: neighbour construction (index pass + sort + sorted lists), key computed vs table (1.1 M)", "",
          "| curve | computed [ms] | table [ms] | table − computed |", "|---|---|---|---|"]
    for c in ("xyz", "morton", "hilbert"):
        a0, a1 = res["t3"][f"{c},False"]["phases"]["neighbors"], res["t3"][f"{c},True"]["phases"]["neighbors"]
        L.append(f"| {c} | {a0:.3f} | {a1:.3f} | {a1 - a0:+.3f} ({(a1 - a0) / a0 * 100:+.0f} %) |")
    L += ["", PAPER_T3_TEXT]
    # Fig. 3
    ks = sorted({int(k.split(",")[1]) for k in res["f3"]})
    L += ["", "## Fig. 3: sort every k steps (288 k, mean ms/step over the run from t = 0)", "",
          "| curve | " + " | ".join(f"k={k}" for k in ks) + " |", "|---|" + "---|" * len(ks)]
    for c in ("xyz", "morton", "hilbert"):
        L.append(f"| {c} | " + " | ".join(f"{res['f3'][f'{c},{k}']['ms_mean']:.2f}" for k in ks) + " |")
    L += ["", PAPER_F3_TEXT, "", "![Fig. 3](paper_fig3_sort_every.png)"]
    # Table 4
    L += ["", "## Table 4: kernel evaluation × precision (1.1 M)", "", "| row | direct | table (global) | table_const (constant memory) |", "|---|---|---|---|"]
    for p in ("fp32", "fp64"):
        L.append(f"| ours {p} | " + " | ".join(f"{res['t4'][f'{ke},{p}']['ms']:.2f}" for ke in ("direct", "table", "table_const")) + " |")
    for name, vals in PAPER_T4.items():
        L.append(f"| paper {name} | " + " | ".join(f"{v:.1f}" for v in vals) + " |")
    # storage
    L += ["", "## Beyond the paper: neighbour storage, stored lists vs cells on the fly", "",
          "Also the scaling check: ns per fluid particle per step (lists) should stay flat from 0.1 M to 10 M (within 20 %). "
          "Bytes per particle: the estimate of `bytes_per_particle`, and what the device's memory pool grew by when the "
          "simulation was built, divided by the fluid count (boundary particles and cell ranges included).", "",
          "'boundary cells': fluid lists, boundary neighbours by walking the static boundary cells (`boundary_storage = cells`).", "",
          "| fluid particles | lists ms/step | ns/particle/step | boundary cells ms/step | cells ms/step | cells / lists | "
          "lists: neighbour phase [ms] | bytes/particle lists (est. / device) | boundary cells (est. / device) | cells (est. / device) |",
          "|---|---|---|---|---|---|---|---|---|---|"]

    def mem(r):
        return f"{r['bytes_per_fluid_particle']} / {r.get('device_bytes_per_fluid_particle', 0):.0f}" if r else "–"

    for s in sorted({float(k.split(",")[0]) for k in res["storage"]}, reverse=True):
        rl, rc, rb = (res["storage"].get(f"{s},{st}") for st in ("lists", "cells", "bcells"))
        cells = (f"{rc['ms']:.2f} | {rc['ms'] / rl['ms']:.2f}" if rc else "– | –")
        L.append(f"| {rl['fluid']:,} | {rl['ms']:.2f} | {rl['ms'] * 1e6 / rl['fluid']:.2f} | {rb['ms']:.2f} | {cells} | " if rb else
                 f"| {rl['fluid']:,} | {rl['ms']:.2f} | {rl['ms'] * 1e6 / rl['fluid']:.2f} | – | {cells} | ")
        L[-1] += f"{rl['phases'].get('neighbors', 0):.2f} | {mem(rl)} | {mem(rb)} | {mem(rc)} |"
    L += ["", "![lists vs cells](paper_storage.png)", "",
          "Raw numbers: `paper_tables.json`. Where and why our results differ from the paper's conclusions: `discussion.md`."]
    return L


def replot(path: Path):
    d = json.loads(path.read_text())
    res, args = d["results"], argparse.Namespace(**d["args"])
    ks = sorted({int(k.split(",")[1]) for k in res["f3"]})
    sizes = sorted({float(k.split(",")[0]) for k in res["storage"]}, reverse=True)
    lines = write_markdown(res, d["card"], d["command"], args, d["total_s"], d.get("n_modules", 0), d.get("compile_s", 0.0))
    (path.parent / "paper_tables.md").write_text("\n".join(lines) + "\n")
    plots(res, path.parent, d["card"], ks, ("xyz", "morton", "hilbert"), sizes)


def plots(res, out: Path, gpu: str, ks, curves, sizes):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for c in curves:
        ax.plot(ks, [res["f3"][f"{c},{k}"]["ms_mean"] for k in ks], "o-", label=c)
    ax.set_xscale("log")
    ax.set_xlabel("sort every k steps")
    ax.set_ylabel("mean ms / step (12 + 2 iterations)")
    ax.set_title(f"Fig. 3 re-run, 288 k dam break, {gpu}", fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "paper_fig3_sort_every.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for st in ("lists", "bcells", "cells"):
        rows = [res["storage"][f"{s},{st}"] for s in sizes if f"{s},{st}" in res["storage"]]
        if not rows:
            continue
        ax.plot([r["fluid"] for r in rows], [r["ms"] for r in rows], "o-", label=st)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("fluid particles")
    ax.set_ylabel("ms / step (12 + 2 iterations)")
    ax.set_title(f"neighbour storage, dam break, {gpu}", fontsize=9)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "paper_storage.png", dpi=120)
    plt.close(fig)

    fig, axs = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, (key, labels, title) in zip(axs, (
            ("t1", [("vec3", "fp32"), ("vec4", "fp32"), ("vec3", "fp64"), ("vec4", "fp64")], "Table 1: layout × precision (288 k)"),
            ("t4", [(ke, p) for p in ("fp32", "fp64") for ke in ("direct", "table", "table_const")], "Table 4: kernel evaluation (1.1 M)"))):
        vals = [res[key][f"{x},{y}"]["ms"] for x, y in labels]
        ax.bar(range(len(vals)), vals)
        ax.set_xticks(range(len(vals)), [f"{x}\n{y}" for x, y in labels], fontsize=7)
        ax.set_ylabel("ms / step")
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "paper_tables_1_4.png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
