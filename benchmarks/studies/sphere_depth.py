"""The default job's mean F_y on a sphere against its depth: one radius, 4 spacings of fluid beside it, the fluid
column made taller so that the centre (at half depth) sits deeper, run as `dfsph run` runs a job.

    python benchmarks/studies/sphere_depth.py --device cpu --d 0.1 --radii 4 --depths 8,16,24 --out depth.jsonl

Prints `depth.R{r}d_D{depth}d.METRIC value` lines and writes one JSON row per case.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks.measures import Context, as_run  # noqa: E402
from benchmarks.suites import SPHERE_CPU_SETTLE, SPHERE_CPU_WINDOW, sphere_in_tank  # noqa: E402


def scene(rd: float, depth_d: float, d: float) -> dict:
    """The accuracy suite's sphere tank (4 d of fluid beside the sphere), its column 2 · depth_d spacings tall."""
    base = sphere_in_tank(rd, d)
    side, height = base["box"][0], 2 * depth_d * d
    return base | {"box": [side, height + 2 * d, side], "fluid_height": height}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--d", type=float, default=0.1)
    ap.add_argument("--radii", default="4")
    ap.add_argument("--depths", default="8,16,24", help="the centre's depth below the surface [spacings]")
    ap.add_argument("--params", default="{}", help="solver params as JSON (default: none, the default job)")
    ap.add_argument("--out", default="depth.jsonl")
    a = ap.parse_args()
    ctx = Context(a.device)
    for rd in (float(x) for x in a.radii.split(",")):
        for depth in (float(x) for x in a.depths.split(",")):
            name = f"R{rd:g}d_D{depth:g}d"
            spec = {"scene": scene(rd, depth, a.d), "params": json.loads(a.params)}
            t0 = time.perf_counter()
            metrics = as_run(spec, {"t_end": SPHERE_CPU_SETTLE + SPHERE_CPU_WINDOW, "discard": 10}, ctx)
            values = {m[0]: float(getattr(m[1], "value", m[1])) for m in metrics}
            row = {"case": name, "spec": spec, "wall_s": time.perf_counter() - t0} | values
            for metric, value in values.items():
                print(f"depth.{name}.{metric} {value:.6g}", flush=True)
            with open(a.out, "a") as f:
                f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
