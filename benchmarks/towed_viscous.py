"""The bodies suite's towed sphere (suites.towed: R = 0.08 m towed at U through a 1 × 0.45 × 0.4 m tank filled to 0.4 m)
with a physical viscosity, Weiler et al. 2018's implicit one, against the standard drag curve at the run's Reynolds number:

    python -m benchmarks.towed_viscous [--speed 0.5] [--spacing 0.025] [--nu 0.01 0.001] [--device cpu]

Per ν: C_d = −F_x / (½ ρ0 U² π R²) over the last 0.4 s of 1.2 s (the bodies suite's window; the sphere starts at 0.3 s),
Re = 2RU/ν, and Schiller–Naumann's C_d = 24/Re (1 + 0.15 Re^0.687) at Re and at the lattice's effective Re (ν_eff = 0.69 ν,
docs/algorithm.md, "Implicit viscosity"). The wall term is on (ν_b = ν: no slip on the sphere and the tank). The force is
the pressure's and the wall term's reaction. Rows go to benchmarks/results/bodies/towed-viscous-<commit>.jsonl.
"""

from __future__ import annotations

import argparse
import math
import sys

from . import harness
from .bodies import towed_drag
from .measures import Context
from .rows import RESULTS, Row, write
from .suites import BODY_DT, towed

LATTICE_FACTOR = 0.689  # the operator's shear factor on the h = 2d lattice (tests/test_viscosity_implicit.py)


def schiller_naumann(re: float) -> float:
    return 24.0 / re * (1.0 + 0.15 * re**0.687)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.towed_viscous", description=__doc__.split("\n\n")[0])
    ap.add_argument("--speed", type=float, default=0.5)
    ap.add_argument("--spacing", type=float, default=0.025)
    ap.add_argument("--nu", type=float, nargs="+", default=[0.01, 0.001])
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)
    from server.warp_log import init_warp

    init_warp(verbose=False)
    machine, commit, date = harness.Machine.of(args.device), harness.commit(), harness.now()
    command = " ".join(["python -m benchmarks.towed_viscous", *sys.argv[1:]])
    rows, R, U = [], 0.08, args.speed
    for nu in args.nu:
        spec = {"scene": towed(U, args.spacing), "params": BODY_DT, "physics": {"viscosity": 0.0, "implicit_viscosity": {
            "kinematic": nu, "boundary": nu, "max_iterations": 200, "tolerance": 0.01}}}
        got = dict((name, value) for name, value, *_ in towed_drag(spec, {"body": "ball", "t_end": 1.2, "window": 0.4}, Context(args.device)))
        re = 2 * R * U / nu
        out = {"drag_coefficient": got.get("drag_coefficient", math.nan), "reynolds": re, "schiller_naumann": schiller_naumann(re),
               "schiller_naumann_effective": schiller_naumann(re / LATTICE_FACTOR), "drag_std_over_mean": got.get("drag_std_over_mean", math.nan),
               "failed": got.get("failed", 1)}
        print(f"ν = {nu:g} m²/s: Re = {re:.3g}, C_d = {out['drag_coefficient']:.3f}, Schiller–Naumann {out['schiller_naumann']:.3f} "
              f"(at 0.69 ν: {out['schiller_naumann_effective']:.3f}), std/mean {out['drag_std_over_mean']:.2f}", flush=True)
        for name, value in out.items():
            rows.append(Row(metric=f"bodies.towed_viscous_u{U:g}_nu{nu:g}.{name}", value=float(value), unit="1", card=machine.card,
                            driver=machine.driver, commit=commit, command=command, date=date, device=args.device,
                            size=f"d={args.spacing:g}", run=f"towed-viscous-{commit}"))
    write(rows, RESULTS / "bodies" / f"towed-viscous-{commit}.jsonl")
    return 0


if __name__ == "__main__":
    sys.exit(main())
