"""GPU micro-benchmark: one solver pass (density prediction, pressure apply) under code-generation options.

Builds the 1.1 M dam break (pinned 12 + 2 iterations), runs a few steps so the particles are sorted and
compressed, then launches the same pass kernels on its arrays, compiled under each `solver.config.CodeGen`
variant and particle layout, and prints the median of CUDA-event timings. Ends with the whole step (one graph)
under the default and the fastest variant.

    python benchmarks/pass_micro.py [--spacing 0.05] [--reps 30]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import warp as wp  # noqa: E402
from common import PINNED, median_step_ms  # noqa: E402

from solver import CodeGen, JobSpec, Simulation  # noqa: E402
from solver.dfsph_kernels import SKIP_NEVER, make_dfsph_kernels  # noqa: E402
from solver.launch import launch, launch_tiled  # noqa: E402

VARIANTS = {
    "current": CodeGen(),
    "bd64": CodeGen(block_dim=64),
    "cellwise": CodeGen(row_ranges=False),
    "unfused": CodeGen(fuse_divergence_mask=False),  # the divergence warm start's mask in a pass of its own (the default fuses it)
    "bd96": CodeGen(block_dim=96),
    "reg48": CodeGen(max_registers=48),
    "reg56": CodeGen(max_registers=56),
    "reg64": CodeGen(max_registers=64),
    "reg80": CodeGen(max_registers=80),
    "default": CodeGen(fast_math=False, grid_stride=True, block_dim=256, apply_skip_zero=True),  # Warp's defaults, the old kernels
    "fast_math": CodeGen(fast_math=True, grid_stride=True, block_dim=256, apply_skip_zero=True),
    "no_grid_stride": CodeGen(fast_math=False, block_dim=256, apply_skip_zero=True),
    "fast+lean": CodeGen(block_dim=256, apply_skip_zero=True),
    "fast+lean+reg64": CodeGen(block_dim=256, apply_skip_zero=True, max_registers=64),
    "fast+lean+reg40": CodeGen(block_dim=256, apply_skip_zero=True, max_registers=40),
    "fast+lean+reg48": CodeGen(block_dim=256, apply_skip_zero=True, max_registers=48),
    "fast+lean+noskip": CodeGen(block_dim=256),
    "noskip+reg48": CodeGen(block_dim=256, max_registers=48),
    "noskip+reg56": CodeGen(block_dim=256, max_registers=56),
    "noskip+reg72": CodeGen(block_dim=256, max_registers=72),
    "noskip+bd128": CodeGen(block_dim=128),
    "noskip+bd512": CodeGen(block_dim=512),
}


def timed(fn, reps: int, device) -> float:
    e0, e1 = wp.Event(device, enable_timing=True), wp.Event(device, enable_timing=True)
    fn()
    out = []
    for _ in range(reps):
        wp.record_event(e0)
        fn()
        wp.record_event(e1)
        wp.synchronize_device(device)
        out.append(wp.get_event_elapsed_time(e0, e1))
    return statistics.median(out) * 1000  # µs


def pass_launchers(sim: Simulation, K: dict, block_dim: int):
    m, s, sv = sim.model, sim.state, sim.solver
    T, dev, n, dt = m.dtype, sim.device, sim.capacity, 0.001
    scratch_v = s.sorted["v"]  # writes into scratch copies so repeated launches see the same input
    geo = dict(mass=T(m.mass), h=T(m.h), bx=m.bx, bpsi=m.bpsi, x=s.x, n_active=s.n_active, nb=sv.nb)

    def source():
        launch(K["density_source"], n, dev, block_dim, **geo, rho0=T(m.rho0), v=s.v, rho=s.rho, a=s.a, dt=T(dt), kappa=s.kappa,
               two_sided=0, it=sv.iterations["density"], skip_from=SKIP_NEVER, src=s.src, kr=s.kr, err_sum=sv.err_sum)

    def apply():
        launch(K["apply_pressure"], n, dev, block_dim, **geo, bsolid=m.bsolid, kr=s.kr, dt=T(dt), v=scratch_v, kappa=s.kappa,
               force=sv.force)

    def alpha():
        launch(K["density_alpha"], n, dev, block_dim, **geo, rho=s.rho, a=s.a, v=scratch_v, src=s.src)

    def condition():
        launch_tiled(K["solver_condition"], [1], dev, 256, err_sum=sv.err_sum, n_active=s.n_active, scale=1.0, threshold=1e-4,
                     min_iter=1, max_iter=100, advance=0, prev_stats=sv.stats, adapt_speed=0.0, adapt_lo=0.5, adapt_hi=2.0,
                     stale_at_cap=0, it=sv.iterations["density"], cond=sv.go_on["density"], err=sv.error["density"])

    return {"density_source": source, "apply_pressure": apply, "density_alpha": alpha, "solver_condition": condition}


def step_ms(spacing: float, device: str, cg: CodeGen, layout: str = "vec3", curve: str = "xyz", storage: str = "lists",
            steps: int = 20) -> float:
    num = {"layout": layout, "curve": curve, "neighbor_storage": storage, "codegen": cg.model_dump()}
    if storage == "bcells":  # fluid lists, boundary cells walked
        num |= {"neighbor_storage": "lists", "boundary_storage": "cells"}
    return median_step_ms(Simulation(JobSpec(scene={"kind": "dam_break", "spacing": spacing}, params=PINNED, backend=num), device=device), steps)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--spacing", type=float, default=0.05)
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--json", default=None)
    ap.add_argument("--layouts", default="vec3,vec4")
    ap.add_argument("--variants", default="default,current")
    ap.add_argument("--steps", default="vec3:default,vec4:current", help="layout:variant[:curve[:storage]] timed as whole graph steps")
    a = ap.parse_args()
    rows, steps = {}, {}
    for layout in a.layouts.split(","):
        sim = Simulation(JobSpec(scene={"kind": "dam_break", "spacing": a.spacing}, params=PINNED,
                                 backend={"cuda_graph": False, "layout": layout}), device=a.device)
        for _ in range(8):
            sim.step()
        sim.state.kr.assign(sim.state.kappa)  # a realistic κ/ρ field for the apply pass (the last solve's sum)
        args = (sim.model.dtype, sim.model.has_boundary, sim.model.n_probed, False, sim.model.features)
        for name in a.variants.split(","):
            K = make_dfsph_kernels(*args, VARIANTS[name])
            L = pass_launchers(sim, K, VARIANTS[name].block_dim)
            r = {k: timed(f, a.reps, a.device) for k, f in L.items()}
            rows[f"{layout} {name}"] = r
            print(f"{layout} {name:18s}: " + "  ".join(f"{k} {v:7.1f} µs" for k, v in r.items()), flush=True)
        del sim
    for spec in a.steps.split(","):
        layout, name, *curve = spec.split(":")
        steps[spec] = step_ms(a.spacing, a.device, VARIANTS[name], layout, *curve)
        print(f"whole pinned step (graph) {spec}: {steps[spec]:.2f} ms", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps({"passes_us": rows, "step_ms": steps}, indent=2))


if __name__ == "__main__":
    main()
