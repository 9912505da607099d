"""An open domain side by side: a 0.6 m block of water on the end of a 2 m floor, no walls (the scene
tests/splishsplash/Scenes/OpenFloor.json, DFSPH, Akinci boundary particles, no viscosity, fixed Δt), run by
the lab from the file as it is (`dfsph run` translates it: an open domain) and by SPlisHSPlasH 2.19 itself:

    python -m benchmarks.peer_open_floor --pss-python VENV/bin/python [--steps 500] [--every 25]

The fluid spreads along the floor and pours off its far end (x = 1.5 m). Every `--every` steps, from the positions
of both codes: the particles still over the floor (y > −0.05 m: the lab removes what leaves its domain, SPlisHSPlasH
lets it fall forever), their mean height and their front (largest x); and each step's solver iterations. Rows go to
benchmarks/results/peer/open-floor-<commit>.jsonl, the table to stdout.
"""

from __future__ import annotations

import sys

import numpy as np

from . import harness
from .peer_splishsplash import PeerRows, marks, parse, parser, run_lab, run_splishsplash, window_iterations

SCENE = harness.ROOT / "tests" / "splishsplash" / "Scenes" / "OpenFloor.json"
FLOOR_TOP = 0.0
ABOVE = -0.05  # particles above this height are on (or just off) the floor


def measures(x: np.ndarray) -> dict:
    on = x[x[:, 1] > ABOVE]
    return {"on_floor": float(len(on)), "mean_height": float(on[:, 1].mean()) if len(on) else float("nan"),
            "front": float(on[:, 0].max()) if len(on) else float("nan")}


def lab(steps: int, every: int) -> tuple[dict, dict]:
    from server.specs import build_spec
    from solver.simulation import Simulation

    return run_lab(Simulation(build_spec(str(SCENE), steps=steps), device="cpu"), steps, every)


def main(argv=None) -> int:
    args = parse(parser("peer_open_floor", __doc__), argv)
    dt = 0.002
    results = {"lab": lab(args.steps, args.every),
               "splishsplash": run_splishsplash(args.pss_python, SCENE, args.steps, args.every, obstacle=0)}
    rows = PeerRows("peer_open_floor", "open-floor", "r=0.025")
    table = ["| t [s] | on the floor: lab / SPlisHSPlasH | mean height [m] | front [m] | density it. (mean of the window) | divergence it. |",
             "|---|---|---|---|---|---|"]
    for k in marks(args.steps, args.every):
        t = round(k * dt, 4)
        per = {}
        for peer, (snaps, its) in results.items():
            m = (measures(snaps[k]) if k in snaps else {}) | window_iterations(its, k, args.every)
            per[peer] = m
            for name, v in m.items():
                rows.add(f"peer.open_floor_{peer}.{name}_t{t:g}", v, "m" if name in ("mean_height", "front") else "1")
        a, b = per["lab"], per["splishsplash"]
        cells = [f"{a['on_floor']:.0f} / {b['on_floor']:.0f}", f"{a['mean_height']:.3f} / {b['mean_height']:.3f}",
                 f"{a['front']:.3f} / {b['front']:.3f}", f"{a['density_iterations']:.1f} / {b['density_iterations']:.1f}",
                 f"{a['divergence_iterations']:.1f} / {b['divergence_iterations']:.1f}"]
        table.append(f"| {t:g} | " + " | ".join(cells) + " |")
    return rows.write(table)


if __name__ == "__main__":
    sys.exit(main())
