"""GPU benchmark: time per step of the paper's dam breaks (1.1 M and 288 k fluid particles), fp32.

Normalised the clean way: the solvers are pinned to exactly 12 density and 2 divergence iterations
(min = max), so the measured step *is* the paper's normalised step. A second, free run (the
paper's thresholds) reports the natural iteration counts. Phase times come from CUDA events.

    python benchmarks/step_time.py [--steps 40] [--warmup 10] [--out archive/results/step_time.md]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from common import PINNED, card  # noqa: E402

from solver import JobSpec, Simulation  # noqa: E402
from solver.metrics import PHASES  # noqa: E402

SCENES = {"dam_break (1.1 M)": {"kind": "dam_break"}, "dam_break_288k": {"kind": "dam_break", "spacing": 0.0794}}


def copy_bandwidth(device: str, nbytes: int = 1 << 30) -> float:
    """Device-to-device copy bandwidth [GB/s], counting bytes read plus bytes written."""
    import warp as wp

    a = wp.zeros(nbytes // 4, dtype=wp.float32, device=device)
    b = wp.zeros_like(a)
    wp.copy(b, a)
    e0, e1 = wp.Event(device, enable_timing=True), wp.Event(device, enable_timing=True)
    times = []
    for _ in range(10):
        wp.record_event(e0)
        wp.copy(b, a)
        wp.record_event(e1)
        wp.synchronize_device(device)
        times.append(wp.get_event_elapsed_time(e0, e1))
    return 2 * nbytes / (statistics.median(times) * 1e-3) / 1e9


def pass_floor_bytes(sim) -> float:
    """Fewest bytes one solver iteration (predict + apply) must move per particle, each array once."""
    s = 4 if sim.model.dtype.__name__ == "float32" else 8
    nf = sim.solver.storage.nbr_count.numpy()[: sim.capacity].mean()
    nb = sim.solver.storage.bnbr_count.numpy()[: sim.capacity].mean()
    lists = 4 * (nf + nb) + 8  # indices + the two counts
    predict = 3 * s + 3 * s + s + s + lists + 2 * s  # x, v, ρ, a, lists → src, kr
    apply = 3 * s + s + lists + 2 * 3 * s + 2 * s  # x, kr, lists, v (r+w), κ (r+w)
    return predict + apply, nf, nb


def measure(scene: dict, params: dict, steps: int, warmup: int, device: str, graph: bool = True) -> dict:
    sim = Simulation(JobSpec(scene=scene, params=params, numerics={"cuda_graph": graph}), device=device)
    t0 = time.perf_counter()
    for _ in range(warmup):
        sim.step()
    recs = []
    wall0 = time.perf_counter()
    for _ in range(steps):
        recs.append(sim.step())
    wall = (time.perf_counter() - wall0) / steps * 1000
    floor_b, nf, nb = pass_floor_bytes(sim)
    return {
        "graph": graph, "floor_bytes_per_particle_iteration": floor_b, "mean_fluid_neighbors": float(nf), "mean_boundary_neighbors": float(nb),
        "fluid": sim.capacity, "boundary": sim.n_boundary, "setup_and_warmup_s": wall0 - t0,
        "ms_step_median": statistics.median(r.ms_total for r in recs), "ms_wall_per_step": wall,
        "phases": {p: statistics.median(r.ms_phase[p] for r in recs) for p in PHASES} if recs[0].ms_phase else {},
        "density_iterations": statistics.mean(r.density_iterations for r in recs),
        "divergence_iterations": statistics.mean(r.divergence_iterations for r in recs),
        "density_error": statistics.mean(r.density_error for r in recs),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--warmup", type=int, default=10)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--out", default="archive/results/step_time.md")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    rows = {}
    bw = copy_bandwidth(a.device)
    print(f"copy bandwidth {bw:.0f} GB/s", flush=True)
    for name, scene in SCENES.items():
        rows[name] = {"pinned": measure(scene, PINNED, a.steps, a.warmup, a.device),
                      # 12 more density iterations: their cost ÷ 12 is one iteration inside the graph, node gaps included
                      "pinned, 24 density iterations": measure(scene, PINNED | {"min_density_iterations": 24, "max_density_iterations": 24},
                                                               a.steps, a.warmup, a.device),
                      "pinned, phases (no graph)": measure(scene, PINNED, a.steps, a.warmup, a.device, graph=False),
                      "free": measure(scene, {}, a.steps, a.warmup, a.device)}
        print(name, json.dumps(rows[name]), flush=True)
    gpu = card(a.device)
    lines = [f"# Step time, dam break, fp32 — {gpu}", "",
             f"Command: `python benchmarks/step_time.py --steps {a.steps} --warmup {a.warmup}` (steps {a.warmup + 1}–{a.warmup + a.steps} of the dam break).",
             "Pinned: exactly 12 density + 2 divergence iterations per step (the paper's normalisation). Free: the paper's thresholds (η = 0.01 %, η^v = 0.1 %), "
             "warm start `splishsplash`. ms/step: median of CUDA events around the step (one captured graph per step, solver loops as conditional nodes); "
             "the 'phases (no graph)' row launches kernel by kernel with events between phases; 'wall' is host wall clock per step.", "",
             "| scene | fluid | boundary | run | ms/step | wall ms/step | " + " | ".join(PHASES) + " | density it | divergence it |",
             "|---|---|---|---|---|---|" + "---|" * len(PHASES) + "---|---|"]
    for name, r in rows.items():
        for kind, m in r.items():
            lines.append(f"| {name} | {m['fluid']:,} | {m['boundary']:,} | {kind} | {m['ms_step_median']:.2f} | {m['ms_wall_per_step']:.2f} | "
                         + " | ".join(f"{m['phases'][p]:.2f}" if m["phases"] else "–" for p in PHASES)
                         + f" | {m['density_iterations']:.1f} | {m['divergence_iterations']:.1f} |")
    lines += ["", f"Measured copy bandwidth: {bw:.0f} GB/s (read + write)."]
    for name, r in rows.items():
        m = r["pinned, phases (no graph)"]
        # one iteration in the step as it runs: the 12 extra iterations of the 24-iteration graph ÷ 12 (every kernel,
        # stop test and node gap of an iteration, none of the warm start's passes)
        per_iter = (r["pinned, 24 density iterations"]["ms_step_median"] - r["pinned"]["ms_step_median"]) / 12
        # the older figure: the density phase without the graph ÷ 13 (it also holds the warm start's mask pass and apply,
        # and the host's launch gaps)
        per_iter_phase = m["phases"]["pressure"] / 13
        floor = m["floor_bytes_per_particle_iteration"] * m["fluid"] / (bw * 1e9) * 1e3
        lines.append(f"- {name}: one density iteration (predict + apply + stop test) in the graph {per_iter:.3f} ms; floor "
                     f"{m['floor_bytes_per_particle_iteration']:.0f} B/particle (mean {m['mean_fluid_neighbors']:.1f} fluid + "
                     f"{m['mean_boundary_neighbors']:.1f} boundary neighbours) → {floor:.3f} ms; ratio {per_iter / floor:.2f}× "
                     f"(the density phase without the graph ÷ 13: {per_iter_phase:.3f} ms, {per_iter_phase / floor:.2f}×)")
    lines += ["", "Paper (Carensac et al. 2021, GTX 1070, fp32, 1.1 M): about 295–318 ms per normalised step."]
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text("\n".join(lines) + "\n")
    if a.json:
        Path(a.json).write_text(json.dumps({"card": gpu, "rows": rows}, indent=2))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
