"""An emitter into an open domain side by side: a box emitter (8 × 3 particles, 2 m/s, until 0.5 s) 0.2 m above the end
of a 2 m floor with no walls (tests/splishsplash/Scenes/EmitterFloor.json: DFSPH, Akinci boundary particles, no
viscosity, fixed Δt = 2 ms, r = 0.025 m), run by the lab from the file as it is (`dfsph run` translates it: an emitter
in an open domain) and by SPlisHSPlasH 2.19 itself:

    python -m benchmarks.peer_emitter --pss-python VENV/bin/python [--steps 500] [--every 25]

Every `--every` steps, from the positions of both codes: the particles emitted so far, those over the floor (y > −0.05 m:
the lab removes what leaves its domain, SPlisHSPlasH lets it fall), their mean height and front (largest x); and the
solver iterations, the mean over the window before. Rows go to benchmarks/results/peer/emitter-floor-<commit>.jsonl,
the table to stdout.
"""

from __future__ import annotations

import sys

from . import harness
from .peer_open_floor import measures
from .peer_splishsplash import PeerRows, marks, parse, parser, run_lab, run_splishsplash, window_iterations

SCENE = harness.ROOT / "tests" / "splishsplash" / "Scenes" / "EmitterFloor.json"
DT = 0.002


def lab(steps: int, every: int) -> tuple[dict, dict]:
    from server.specs import build_spec
    from solver.simulation import Simulation

    # emitted: after the step's end, as SPlisHSPlasH's count after its step
    return run_lab(Simulation(build_spec(str(SCENE), steps=steps), device="cpu"), steps, every,
                   per_step=lambda sim: {"emitted": sim.emitters.total})


def splishsplash(python: str, steps: int, every: int) -> tuple[dict, dict]:
    snaps, its = run_splishsplash(python, SCENE, steps, every)
    return snaps, its | {"emitted": its["active"]}  # its active particles: all emitted


def main(argv=None) -> int:
    args = parse(parser("peer_emitter", __doc__), argv)
    results = {"lab": lab(args.steps, args.every), "splishsplash": splishsplash(args.pss_python, args.steps, args.every)}
    rows = PeerRows("peer_emitter", "emitter-floor", "r=0.025")
    table = ["| t [s] | emitted: lab / SPlisHSPlasH | on the floor | mean height [m] | front [m] | density it. | divergence it. |",
             "|---|---|---|---|---|---|---|"]
    for k in marks(args.steps, args.every):
        t = round(k * DT, 4)
        per = {}
        for peer, (snaps, its) in results.items():
            m = measures(snaps[k]) if k in snaps and len(snaps[k]) else {"on_floor": 0.0, "mean_height": float("nan"),
                                                                            "front": float("nan")}
            m["emitted"] = float(its["emitted"][k - 1])
            m |= window_iterations(its, k, args.every)
            per[peer] = m
            for name, v in m.items():
                rows.add(f"peer.emitter_floor_{peer}.{name}_t{t:g}", v, "m" if name in ("mean_height", "front") else "1")
        a, b = per["lab"], per["splishsplash"]
        cells = [f"{a['emitted']:.0f} / {b['emitted']:.0f}", f"{a['on_floor']:.0f} / {b['on_floor']:.0f}",
                 f"{a['mean_height']:.3f} / {b['mean_height']:.3f}", f"{a['front']:.3f} / {b['front']:.3f}",
                 f"{a['density_iterations']:.1f} / {b['density_iterations']:.1f}",
                 f"{a['divergence_iterations']:.1f} / {b['divergence_iterations']:.1f}"]
        table.append(f"| {t:g} | " + " | ".join(cells) + " |")
    return rows.write(table)


if __name__ == "__main__":
    sys.exit(main())
