"""A viscous side by side: a 0.3 × 1 × 0.3 m column of fluid with Weiler et al. 2018's implicit viscosity (ν = ν_b = 5 m²/s,
viscoMaxIter 200, viscoMaxError 0.05, as SPlisHSPlasH's BucklingModel_Weiler2018) dropped 6 cm onto a 3 × 3 m floor with
no walls, gravity (0.1, −9.81, 0), DFSPH, Akinci boundary particles, Δt = 1 ms fixed (the scene
tests/splishsplash/Scenes/ViscousColumn_Weiler2018.json, 475 particles at r = 0.025 m), run by the lab from the file as it is
(an open domain, the implicit viscosity) and by SPlisHSPlasH 2.19 itself:

    python -m benchmarks.peer_viscous_column --pss-python VENV/bin/python [--steps 2000] [--every 100]

Every `--every` steps, from the positions of both codes: the particles over the floor (y > −0.05 m), their mean height and
front (largest x), and the mean iterations per step of the window (density, divergence, viscosity: the lab counts the CG's
updates, SPlisHSPlasH reports Eigen's counter, one fewer when the CG converges). Rows go to
benchmarks/results/peer/viscous-column-<commit>.jsonl, the table to stdout.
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

SCENE = harness.ROOT / "tests" / "splishsplash" / "Scenes" / "ViscousColumn_Weiler2018.json"
SOLVES = ("density", "divergence", "viscosity")


def run_lab(steps: int, every: int) -> tuple[dict, dict]:
    from server.specs import build_spec
    from solver.simulation import Simulation

    spec = build_spec(str(SCENE), steps=steps)
    sim = Simulation(spec, device="cpu")
    snaps, its = {}, {k: [] for k in SOLVES}
    for k in range(1, steps + 1):
        r = sim.step()
        its["density"].append(r.density_iterations)
        its["divergence"].append(r.divergence_iterations)
        its["viscosity"].append(r.viscosity_iterations)
        if k % every == 0:
            snaps[k] = sim.snapshot()["x"].astype(np.float64)
            print(f"lab: step {k}", file=sys.stderr, flush=True)
    return snaps, its


def run_splishsplash(python: str, steps: int, every: int) -> tuple[dict, dict]:
    worker = Path(__file__).with_name("peer_splishsplash_worker.py")
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "pss.npz")
        env = dict(os.environ, LD_PRELOAD="/lib/x86_64-linux-gnu/libGLdispatch.so.0", OMP_NUM_THREADS="1")
        marks = ",".join(str(k) for k in range(every, steps + 1, every))
        subprocess.run([python, str(worker), str(SCENE), out, "--obstacle", "0", "--steps", str(steps), "--snapshot-steps", marks,
                        "--output-dir", os.path.join(tmp, "o")], check=True, env=env, capture_output=True, timeout=6000)
        z = np.load(out)
        snaps = {k: z[f"x_{k}"].astype(np.float64) for k in range(every, steps + 1, every) if f"x_{k}" in z}
        return snaps, {"density": list(z["it_density"]), "divergence": list(z["it_divergence"]), "viscosity": list(z["it_viscosity"])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.peer_viscous_column", description=__doc__.split("\n\n")[0])
    ap.add_argument("--pss-python", required=True, help="the Python that has pysplishsplash 2.19")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--every", type=int, default=100)
    args = ap.parse_args(argv)
    from server.warp_log import init_warp

    init_warp(verbose=False)
    dt = 0.001
    results = {"lab": run_lab(args.steps, args.every), "splishsplash": run_splishsplash(args.pss_python, args.steps, args.every)}
    machine, commit = harness.Machine.of("cpu"), harness.commit()
    command = " ".join(["python -m benchmarks.peer_viscous_column", *sys.argv[1:]])
    rows, date = [], harness.now()
    table = ["| t [s] | mean height [m]: lab / SPlisHSPlasH | front [m] | density it. | divergence it. | viscosity it. |",
             "|---|---|---|---|---|---|"]
    for k in range(args.every, args.steps + 1, args.every):
        t = round(k * dt, 4)
        per = {}
        for peer, (snaps, its) in results.items():
            m = measures(snaps[k]) if k in snaps else {}
            window = slice(k - args.every, k)
            for s in SOLVES:
                m[f"{s}_iterations"] = float(np.mean(its[s][window]))
            per[peer] = m
            for name, v in m.items():
                rows.append(Row(metric=f"peer.viscous_column_{peer}.{name}_t{t:g}", value=v,
                                unit="m" if name in ("mean_height", "front") else "1", card=machine.card, driver=machine.driver,
                                commit=commit, command=command, date=date, device="cpu", size="r=0.025",
                                run=f"viscous-column-{commit}"))
        a, b = per["lab"], per["splishsplash"]
        cells = [f"{a['mean_height']:.3f} / {b['mean_height']:.3f}", f"{a['front']:.3f} / {b['front']:.3f}"]
        cells += [f"{a[f'{s}_iterations']:.1f} / {b[f'{s}_iterations']:.1f}" for s in SOLVES]
        table.append(f"| {t:g} | " + " | ".join(cells) + " |")
    write(rows, RESULTS / "peer" / f"viscous-column-{commit}.jsonl")
    print("\n".join(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
