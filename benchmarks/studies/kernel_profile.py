"""GPU benchmark: where a pinned step's time goes, kernel by kernel, for several `Numerics` variants.

The step is launched kernel by kernel (no CUDA graph) under Warp's activity timing
(`wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)`), so each kernel's device time is summed per step;
the same variant's graph-replayed step time (CUDA events) is printed beside it.

    python benchmarks/kernel_profile.py [--scene 1m|288k] [--steps 5] [--variants default,vec4,cells]
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import warp as wp  # noqa: E402
from common import PINNED  # noqa: E402

from solver import JobSpec, Simulation  # noqa: E402

SCENES = {"1m": {"kind": "dam_break"}, "288k": {"kind": "dam_break", "spacing": 0.0794}}
VARIANTS = {
    "default": {},  # vec4 since this session; the first profile's "default" was vec3
    "vec3": {"layout": "vec3"},
    "vec4": {"layout": "vec4"},
    "cells": {"neighbor_storage": "cells"},
    "cells_vec4": {"neighbor_storage": "cells", "layout": "vec4"},
    "table": {"kernel_eval": "table"},
    "hilbert": {"curve": "hilbert"},
    "vec4_kappa": {"layout": "vec4_kappa"},
    "bcells": {"boundary_storage": "cells"},
    "bshared": {"boundary_storage": "shared"},
}


def profile(scene: dict, numerics: dict, steps: int, warmup: int, device: str) -> dict:
    spec = JobSpec(scene=scene, params=PINNED, numerics=numerics | {"cuda_graph": False})
    sim = Simulation(spec, device=device)
    for _ in range(warmup):
        sim.step()
    wp.synchronize_device(device)
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_MEMCPY | wp.TIMING_MEMSET)
    for _ in range(steps):
        sim.step()
    results = wp.timing_end()
    per = defaultdict(lambda: [0.0, 0])
    for r in results:
        name = re.sub(r"_[0-9a-f]{6,}$", "", r.name)
        per[name][0] += r.elapsed / steps
        per[name][1] += 1
    kernels = {k: {"ms_per_step": v[0], "launches_per_step": v[1] / steps, "us_per_launch": 1000 * v[0] * steps / v[1]}
               for k, v in sorted(per.items(), key=lambda kv: -kv[1][0])}
    # the same variant replayed as one graph
    gsim = Simulation(JobSpec(scene=scene, params=PINNED, numerics=numerics), device=device)
    for _ in range(warmup):
        gsim.step()
    graph_ms = statistics.median(gsim.step().ms_total for _ in range(steps * 2))
    return {"fluid": sim.capacity, "kernel_sum_ms": sum(v["ms_per_step"] for v in kernels.values()), "graph_ms": graph_ms, "kernels": kernels,
            "fluid_neighbors": float(sim.solver.storage.nbr_count.numpy()[: sim.capacity].mean()) if numerics.get("neighbor_storage") != "cells" else None}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="1m", choices=SCENES)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--warmup", type=int, default=8)
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    out = {}
    for name in a.variants.split(","):
        r = profile(SCENES[a.scene], VARIANTS[name], a.steps, a.warmup, a.device)
        out[name] = r
        print(f"\n## {a.scene} {name}: graph {r['graph_ms']:.2f} ms/step, kernels summed {r['kernel_sum_ms']:.2f} ms/step, fluid {r['fluid']:,}")
        for k, v in r["kernels"].items():
            if v["ms_per_step"] > 0.01:
                print(f"  {k:28s} {v['ms_per_step']:7.3f} ms  {v['launches_per_step']:5.1f}×  {v['us_per_launch']:8.1f} µs")
        sys.stdout.flush()
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
