"""Boundary-neighbour storage side by side: device memory per fluid particle and the pinned step time.

For each dam break (by spacing) and each `boundary_storage` (lists / shared / cells): the memory pool's
growth while the simulation is built, divided by the fluid count (boundary particles, cell ranges and
statistics included), the estimate of `bytes_per_particle`, and the median pinned step (12 density + 2
divergence iterations, one CUDA graph). The variants alternate twice (A B C A B C) so a drift of the
card's clock shows as a difference between the two rounds.

    python benchmarks/storage_compare.py --json out.json
    python benchmarks/storage_compare.py --device cpu --spacings 0.1 --steps 2   # a smoke run (no pool figure)
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
from pathlib import Path

import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import PINNED, card, median_step_ms  # noqa: E402

from solver import JobSpec, Simulation  # noqa: E402
from solver.simulation import bytes_per_particle  # noqa: E402


def measure(spacing: float, storage: str, steps: int, device: str, numerics: dict) -> dict:
    gc.collect()
    wp.init()
    wp.synchronize_device(device)
    pool = device.startswith("cuda")  # on the CPU (a smoke run) there is no pool to read
    used0 = wp.get_mempool_used_mem_current(device) if pool else 0
    sim = Simulation(JobSpec(scene={"kind": "dam_break", "spacing": spacing}, params=PINNED,
                             numerics=numerics | {"boundary_storage": storage}), device=device)
    used = wp.get_mempool_used_mem_current(device) - used0 if pool else 0
    ms = median_step_ms(sim, steps)
    row = {"spacing": spacing, "storage": storage, "fluid": sim.capacity, "boundary": sim.n_boundary, "ms": ms,
           "device_bytes_per_fluid_particle": used / sim.capacity, "estimate_bytes_per_fluid_particle": bytes_per_particle(sim.spec)[0],
           "fullest_list": int((sim.solver.storage.nbr_count.numpy() + (sim.solver.storage.bnbr_count.numpy() if sim.solver.storage.bnbr_count.shape[0] > 1 else 0)).max())}
    del sim
    print(json.dumps(row), flush=True)
    return row


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--spacings", default="0.0794,0.05,0.024")
    ap.add_argument("--storages", default="lists,shared,cells")
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--numerics", default="{}", help="other Numerics fields, JSON")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    num = json.loads(a.numerics)
    rows = []
    for s in map(float, a.spacings.split(",")):
        for _ in range(2):
            for st in a.storages.split(","):
                rows.append(measure(s, st, a.steps, a.device, num))
    lines = [f"card: {card(a.device)}", "| spacing | fluid | storage | B/particle (pool) | estimate | fullest list | ms/step (rounds 1, 2) |",
             "|---|---|---|---|---|---|---|"]
    for s in map(float, a.spacings.split(",")):
        for st in a.storages.split(","):
            r = [x for x in rows if x["spacing"] == s and x["storage"] == st]
            lines.append(f"| {s} | {r[0]['fluid']:,} | {st} | {r[0]['device_bytes_per_fluid_particle']:.0f} | {r[0]['estimate_bytes_per_fluid_particle']} | "
                         f"{r[0]['fullest_list']} | {r[0]['ms']:.2f}, {r[1]['ms']:.2f} |")
    print("\n".join(lines))
    if a.json:
        Path(a.json).write_text(json.dumps({"card": card(a.device), "command": " ".join(sys.argv), "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
