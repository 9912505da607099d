"""The device-memory estimate admission refuses by, against the peak a run reaches (one scene per process).

    python -m benchmarks.device_estimate wide_tank|dam_break [--device cuda:0]

Prints one JSON line: the estimate's `bytes`, the measured peak (the mempool's high-water mark above what a small
warm-up job left), and their ratio. A process of its own, because the mempool's high-water mark cannot be reset.
"""

from __future__ import annotations

import argparse
import json

SCENES = {
    # boundary particles dominate: a 40 m wide tank around half a cubic metre of fluid
    "wide_tank": {"kind": "custom", "spacing": 0.1, "container": {"type": "box", "lo": [0, 0, 0], "hi": [40, 1, 40]},
                  "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.5, 0.5, 0.5]}}]},
    "dam_break": {"kind": "dam_break", "spacing": 0.0794},  # the paper's dam break, coarser (281 k fluid)
}
WARM_UP = {"kind": "custom", "spacing": 0.1, "container": {"type": "box", "lo": [0, 0, 0], "hi": [1, 1, 1]},
           "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [1, 0.5, 1]}}]}


def measure(scene: dict, device: str) -> dict:
    import warp as wp

    from server.warp_log import init_warp

    init_warp(verbose=False)
    from solver import JobSpec, Simulation, estimate_memory

    Simulation(JobSpec.model_validate({"scene": WARM_UP, "steps": 1}), device=device).step()  # Warp's own first allocations
    wp.synchronize()
    base = wp.get_mempool_used_mem_current(device)
    spec = JobSpec.model_validate({"scene": scene, "steps": 1})
    Simulation(spec, device=device).step()
    wp.synchronize()
    peak = int(wp.get_mempool_used_mem_high(device) - base)
    estimate = int(estimate_memory(spec, device)["bytes"])
    return {"estimate_bytes": estimate, "peak_bytes": peak, "ratio": estimate / max(peak, 1)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.device_estimate", description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", choices=sorted(SCENES))
    ap.add_argument("--device", default="cuda:0")
    args = ap.parse_args(argv)
    print(json.dumps({"scene": args.scene, **measure(SCENES[args.scene], args.device)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
