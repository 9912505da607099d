"""The pinned step (12 density + 2 divergence iterations, one CUDA graph) for a list of variants, side by side.

Each variant is `name=JSON` with optional "params" and "numerics" objects on top of the pinned defaults, and an
optional "codegen" object (fields of solver.config.CodeGen, the kernels' compile options); the variants alternate twice (A B C A B C) so a drift of the card's clock shows as a difference between rounds.

    python benchmarks/pinned_variants.py --spacing 0.05 \\
        'splishsplash={}' 'off={"params": {"warm_start": "off"}}' 'filtered={"params": {"warm_start": "filtered"}}'
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import PINNED, card, median_step_ms  # noqa: E402

from solver import JobSpec, Simulation  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("variants", nargs="+", help="name=JSON with optional params, numerics and codegen")
    ap.add_argument("--spacing", type=float, default=0.05, help="dam-break spacing (0.05: 1.15 M, 0.0794: 288 k)")
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    variants = {}
    for v in a.variants:
        name, _, body = v.partition("=")
        variants[name] = json.loads(body or "{}")
    rows = {name: [] for name in variants}
    fluid = 0
    for _ in range(2):
        for name, v in variants.items():
            gc.collect()
            spec = JobSpec.model_validate({"scene": {"kind": "dam_break", "spacing": a.spacing}, "params": PINNED | v.get("params", {}),
                                           "numerics": v.get("numerics", {})})  # the former group, moved by JobSpec
            spec = spec.model_copy(update={"backend": spec.backend.model_copy(update={"codegen": v.get("codegen", {})})})
            spec = JobSpec.model_validate(spec.model_dump())
            sim = Simulation(spec, device=a.device)
            fluid = sim.capacity
            rows[name].append(median_step_ms(sim, a.steps))
            print(f"{name}: {rows[name][-1]:.3f} ms", flush=True)
            del sim
    print(f"card: {card(a.device)}; dam break, spacing {a.spacing} ({fluid:,} fluid), pinned step, median of {a.steps}")
    for name, ms in rows.items():
        print(f"| {name} | {ms[0]:.3f} | {ms[1]:.3f} |")
    if a.json:
        Path(a.json).write_text(json.dumps({"card": card(a.device), "command": " ".join(sys.argv), "fluid": fluid, "variants": variants,
                                            "ms": rows}, indent=1))


if __name__ == "__main__":
    main()
