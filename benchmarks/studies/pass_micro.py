"""GPU micro-benchmark: one solver pass (density prediction, pressure apply) under code-generation options.

Builds the 1.1 M dam break (pinned 12 + 2 iterations), runs a few steps so the particles are sorted and
compressed, then launches the same pass kernels on its arrays, compiled under each `solver.codegen.CodeGen`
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

from solver import JobSpec, Simulation, codegen  # noqa: E402
from solver.codegen import CodeGen  # noqa: E402
from solver.dfsph_kernels import SKIP_NEVER, make_dfsph_kernels  # noqa: E402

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
    T, dev, n, dt = sim.dtype, sim.device, sim.capacity, 0.001
    b = [sim.bx, sim.bpsi]
    lists = sim._lists()

    def source():
        wp.launch(K["density_source"], n, inputs=[T(sim.mass), T(sim.h), T(sim.rho0), *b, sim.x, sim.v, sim.rho, sim.a, *lists, T(dt), sim.kappa, 0, sim.solver_it["density"], SKIP_NEVER],
                  outputs=[sim.src, sim.kr, sim.err_sum], device=dev, block_dim=block_dim)

    def apply():
        # writes into scratch copies so repeated launches see the same input
        wp.launch(K["apply_pressure"], n, inputs=[T(sim.mass), T(sim.h), *b, sim.bsolid, sim.x, sim.kr, *lists, T(dt)],
                  outputs=[sim.v2, sim.kappa, sim.force], device=dev, block_dim=block_dim)

    def alpha():
        wp.launch(K["density_alpha"], n, inputs=[T(sim.mass), T(sim.h), sim.bx, sim.bpsi, sim.x, *lists], outputs=[sim.rho, sim.a, sim.v2, sim.src],
                  device=dev, block_dim=block_dim)

    def condition():
        wp.launch_tiled(K["solver_condition"], dim=[1], block_dim=256,
                        inputs=[sim.err_sum, sim.n_active, 1.0, 1e-4, 1, 100, 0, sim.stats, 0.0, 0.5, 2.0, 0],
                        outputs=[sim.solver_it["density"], sim.solver_cond["density"], sim.solver_err["density"]], device=dev)

    return {"density_source": source, "apply_pressure": apply, "density_alpha": alpha, "solver_condition": condition}


def step_ms(spacing: float, device: str, layout: str = "vec3", curve: str = "xyz", storage: str = "lists", steps: int = 20) -> float:
    num = {"layout": layout, "curve": curve, "neighbor_storage": storage}
    if storage == "bcells":  # fluid lists, boundary cells walked
        num |= {"neighbor_storage": "lists", "boundary_storage": "cells"}
    return median_step_ms(Simulation(JobSpec(scene={"kind": "dam_break", "spacing": spacing}, params=PINNED, numerics=num), device=device), steps)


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
                                 numerics={"cuda_graph": False, "layout": layout}), device=a.device)
        for _ in range(8):
            sim.step()
        sim.kr.assign(sim.kappa)  # a realistic κ/ρ field for the apply pass (the last solve's sum)
        args = (sim.dtype, sim.has_boundary, sim.n_probed > 0, False, sim.features)
        for name in a.variants.split(","):
            codegen.use(VARIANTS[name])
            K = make_dfsph_kernels(*args)
            L = pass_launchers(sim, K, VARIANTS[name].block_dim)
            r = {k: timed(f, a.reps, a.device) for k, f in L.items()}
            rows[f"{layout} {name}"] = r
            print(f"{layout} {name:18s}: " + "  ".join(f"{k} {v:7.1f} µs" for k, v in r.items()), flush=True)
        del sim
    for spec in a.steps.split(","):
        layout, name, *curve = spec.split(":")
        codegen.use(VARIANTS[name])
        steps[spec] = step_ms(a.spacing, a.device, layout, *curve)
        print(f"whole pinned step (graph) {spec}: {steps[spec]:.2f} ms", flush=True)
    codegen.use(VARIANTS['current'])
    if a.json:
        Path(a.json).write_text(json.dumps({"passes_us": rows, "step_ms": steps}, indent=2))


if __name__ == "__main__":
    main()
