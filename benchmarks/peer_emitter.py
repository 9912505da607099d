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

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from . import harness
from .peer_open_floor import measures
from .rows import RESULTS, Row, write

SCENE = harness.ROOT / "tests" / "splishsplash" / "Scenes" / "EmitterFloor.json"
DT = 0.002


def run_lab(steps: int, every: int) -> tuple[dict, dict]:
    from server.specs import build_spec
    from solver.simulation import Simulation

    spec = build_spec(str(SCENE), steps=steps)
    sim = Simulation(spec, device="cpu")
    snaps, its = {}, {"density": [], "divergence": [], "emitted": []}
    for k in range(1, steps + 1):
        r = sim.step()
        its["density"].append(r.density_iterations)
        its["divergence"].append(r.divergence_iterations)
        its["emitted"].append(sim.emitters.total)  # after the step's end, as SPlisHSPlasH's count after its step
        if k % every == 0:
            snaps[k] = sim.snapshot()["x"].astype(np.float64)
    return snaps, its


def run_splishsplash(python: str, steps: int, every: int) -> tuple[dict, dict]:
    worker = Path(__file__).with_name("peer_splishsplash_worker.py")
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "pss.npz")
        env = dict(os.environ, LD_PRELOAD="/lib/x86_64-linux-gnu/libGLdispatch.so.0", OMP_NUM_THREADS="2")
        marks = ",".join(str(k) for k in range(every, steps + 1, every))
        subprocess.run([python, str(worker), str(SCENE), out, "--obstacle", "-1", "--steps", str(steps), "--snapshot-steps", marks,
                        "--output-dir", os.path.join(tmp, "o")], check=True, env=env, capture_output=True, timeout=3000)
        z = np.load(out)
        snaps = {k: z[f"x_{k}"].astype(np.float64) for k in range(every, steps + 1, every) if f"x_{k}" in z}
        return snaps, {"density": list(z["it_density"]), "divergence": list(z["it_divergence"]), "emitted": list(z["active"])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.peer_emitter", description=__doc__.split("\n\n")[0])
    ap.add_argument("--pss-python", required=True, help="the Python that has pysplishsplash 2.19")
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--every", type=int, default=25)
    args = ap.parse_args(argv)
    from server.warp_log import init_warp

    init_warp(verbose=False)
    results = {"lab": run_lab(args.steps, args.every), "splishsplash": run_splishsplash(args.pss_python, args.steps, args.every)}
    machine, commit = harness.Machine.of("cpu"), harness.commit()
    command = " ".join(["python -m benchmarks.peer_emitter", *sys.argv[1:]])
    rows, date = [], harness.now()
    table = ["| t [s] | emitted: lab / SPlisHSPlasH | on the floor | mean height [m] | front [m] | density it. | divergence it. |",
             "|---|---|---|---|---|---|---|"]
    for k in range(args.every, args.steps + 1, args.every):
        t = round(k * DT, 4)
        per = {}
        for peer, (snaps, its) in results.items():
            m = measures(snaps[k]) if k in snaps and len(snaps[k]) else {"on_floor": 0.0, "mean_height": float("nan"),
                                                                            "front": float("nan")}
            window = slice(k - args.every, k)
            m["emitted"] = float(its["emitted"][k - 1])
            m["density_iterations"] = float(np.mean(its["density"][window]))
            m["divergence_iterations"] = float(np.mean(its["divergence"][window]))
            per[peer] = m
            for name, v in m.items():
                rows.append(Row(metric=f"peer.emitter_floor_{peer}.{name}_t{t:g}", value=v,
                                unit="m" if name in ("mean_height", "front") else "1", card=machine.card, driver=machine.driver,
                                commit=commit, command=command, date=date, device="cpu", size="r=0.025",
                                run=f"emitter-floor-{commit}"))
        a, b = per["lab"], per["splishsplash"]
        cells = [f"{a['emitted']:.0f} / {b['emitted']:.0f}", f"{a['on_floor']:.0f} / {b['on_floor']:.0f}",
                 f"{a['mean_height']:.3f} / {b['mean_height']:.3f}", f"{a['front']:.3f} / {b['front']:.3f}",
                 f"{a['density_iterations']:.1f} / {b['density_iterations']:.1f}",
                 f"{a['divergence_iterations']:.1f} / {b['divergence_iterations']:.1f}"]
        table.append(f"| {t:g} | " + " | ".join(cells) + " |")
    write(rows, RESULTS / "peer" / f"emitter-floor-{commit}.jsonl")
    print("\n".join(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
