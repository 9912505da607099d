"""Candidate at-rest defaults on the paper's sphere, run as `dfsph run` runs a job (settling included, with the
job's own settings), through the `defaults` suite's `as_run` measure.

    python benchmarks/studies/at_rest_defaults.py --device cuda:0 --window 2 --out $OUT/at_rest.jsonl [--only a,b]

Prints `at_rest.VARIANT.METRIC value` lines and writes one JSON row per variant.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks.measures import Context, as_run  # noqa: E402
from benchmarks.suites import COMPRESSED, SPHERE  # noqa: E402
from benchmarks.suites import EVERYWHERE as EVERY  # noqa: E402

# EVERY and COMPRESSED spell out the bound a scene at rest now derives: the rows of 2026-12-21 ran before it existed
OFF_SETTLE = {"settle_warm_start": "off"}
VARIANTS = {
    "compressed": COMPRESSED,
    "compressed_settle_off": COMPRESSED | OFF_SETTLE,
    "everywhere": EVERY,
    "everywhere_settle_off": EVERY | OFF_SETTLE,
    "everywhere_md099": EVERY | {"warm_start_min_density": 0.99},
    "everywhere_md099_settle_off": EVERY | OFF_SETTLE | {"warm_start_min_density": 0.99},
    "everywhere_md1_settle_off": EVERY | OFF_SETTLE | {"warm_start_min_density": 1.0},
    "everywhere_scale0.8": EVERY | {"filter_scale": 0.8},
    "everywhere_scale0.8_settle_off": EVERY | OFF_SETTLE | {"filter_scale": 0.8},
    "everywhere_scale0.7_settle_off": EVERY | OFF_SETTLE | {"filter_scale": 0.7},
    "everywhere_md095": EVERY | {"warm_start_min_density": 0.95},
    "everywhere_md098": EVERY | {"warm_start_min_density": 0.98},
    "everywhere_md0995": EVERY | {"warm_start_min_density": 0.995},
    "everywhere_md0999": EVERY | {"warm_start_min_density": 0.999},
    "splishsplash": {"warm_start": "splishsplash"},
    "off": {"warm_start": "off"},
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--window", type=float, default=2.0, help="seconds of statistics after the settling")
    ap.add_argument("--scene", default="{}", help="fields over the paper's sphere scene, as JSON (a small CPU check)")
    ap.add_argument("--only", default="")
    ap.add_argument("--out", default="at_rest.jsonl")
    a = ap.parse_args()
    scene = SPHERE | json.loads(a.scene)
    only = [v for v in a.only.split(",") if v]
    ctx = Context(a.device)
    for name, params in VARIANTS.items():
        if only and name not in only:
            continue
        t0 = time.perf_counter()
        metrics = as_run({"scene": scene, "params": params}, {"t_end": scene["settle_time"] + a.window, "discard": 10}, ctx)
        row = {"variant": name, "params": params, "scene": scene, "window_s": a.window, "wall_s": time.perf_counter() - t0}
        for m in metrics:
            value = getattr(m[1], "value", m[1])
            row[m[0]] = value
            print(f"at_rest.{name}.{m[0]} {value:.6g}", flush=True)
        with open(a.out, "a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
