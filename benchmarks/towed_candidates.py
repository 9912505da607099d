"""The bodies suite's towed and released spheres (suites.towed, suites.released) with one setting changed, to find what
makes their excess resistance (docs/scenes.md, "Validation (the `bodies` suite)"):

    python -m benchmarks.towed_candidates LABEL [--speed 0.5] [--release 2000] [--spin] [--set group.key=JSON ...]

Towed (the default): C_d = −F_x / (½ ρ0 U² π R²) over the last 0.3 s of 0.9 s (the sphere starts at 0.3 s, so the
window is the last half of its 0.6 s run; shorter than the suite's 1.2 s so that a candidate costs a minute on a
CPU). `--release RHO`: the sphere of that density released from rest, its vertical velocity's slope over the first
0.1 s as the suite measures it. `--spin`: the towed case's sphere held in place and turned about z at ω = U/R, the
torque's equivalent tangential drag 1.5 T/R (a linear slip law at potential flow's slip 1.5 U sin θ): what the
boundary's roughness would take from a translating sphere. Beside each: the density solver's mean iterations, the
put-backs, lost particles, the largest speed and the wall time. Rows go to
benchmarks/results/bodies/towed-candidates-<commit>.jsonl, one case per LABEL.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np

from . import harness
from .measures import job, run_until
from .rows import RESULTS, Row, write
from .suites import BODY_DT, released, towed

RADIUS_TOWED = 0.08  # suites.towed's sphere [m]
T_END = 0.9
WINDOW = 0.3
SPAN = 0.1  # the released sphere's span (the bodies suite's)


def _override(spec: dict, assignments: list[str]) -> dict:
    """group.key[.sub]=JSON into the job spec (params, physics, numerics)."""
    for a in assignments:
        key, _, value = a.partition("=")
        *path, last = key.split(".")
        node = spec
        for p in path:
            node = node.setdefault(p, {})
        node[last] = json.loads(value)
    return spec


def measure(spec: dict, mode: str, speed: float, density: float, device: str) -> dict:
    from solver import Simulation

    t0 = time.time()
    sim = Simulation(job(spec), device=device)
    settle = spec["scene"]["settle_time"]
    recs = run_until(sim, settle + SPAN + 1e-9 if mode == "release" else T_END)
    out = {"wall_s": time.time() - t0}
    after = [r for r in recs if not r.settling]
    out |= {"density_iterations_mean": float(np.mean([r.density_iterations for r in after])),
            "put_backs_walls": sum(r.past_walls for r in after), "put_backs_solids": sum(r.inside_solids for r in after),
            "lost": recs[-1].lost, "max_speed": max(r.max_speed for r in after)}
    window = [r for r in recs if r.time > T_END - WINDOW]
    if mode == "towed":
        fx = np.array([r.forces["ball"][0] for r in window])
        out |= {"drag_coefficient": float(-fx.mean() / (0.5 * sim.rho0 * speed**2 * math.pi * RADIUS_TOWED**2)),
                "drag_std_over_mean": float(fx.std() / abs(fx.mean())), "drag": float(-fx.mean())}
    elif mode == "spin":
        tz = float(np.mean([r.torques["ball"][2] for r in window]))
        out |= {"torque_z": tz, "tangential_drag_equivalent": -1.5 * tz / RADIUS_TOWED}
    else:
        t = np.array([r.time - r.dt for r in after])  # the pose is the step's start
        v = np.array([r.bodies["ball"]["v"][1] for r in after])
        slope = float(np.polyfit(t, v, 1)[0])
        expected = (density - sim.rho0) * (-9.81) / (density + 0.5 * sim.rho0)
        out |= {"acceleration": slope, "acceleration_error": slope / expected - 1.0}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.towed_candidates", description=__doc__.split("\n\n")[0])
    ap.add_argument("label", help="the candidate's name in the rows")
    ap.add_argument("--speed", type=float, default=0.5)
    ap.add_argument("--release", type=float, default=None, metavar="RHO", help="the released sphere of this density instead")
    ap.add_argument("--spin", action="store_true", help="the sphere turned in place at ω = U/R instead")
    ap.add_argument("--spacing", type=float, default=0.025)
    ap.add_argument("--set", action="append", default=[], metavar="GROUP.KEY=JSON", help="a job setting, e.g. physics.viscosity=0")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)
    from server.warp_log import init_warp

    init_warp(verbose=False)
    if args.release is not None:
        mode, scene, case = "release", released(args.release, args.spacing), f"release_{args.release:g}"
    else:
        scene = towed(0.0 if args.spin else args.speed, args.spacing)
        if args.spin:
            scene["solids"][0]["motion"] |= {"angular_velocity": [0.0, 0.0, args.speed / RADIUS_TOWED]}
        mode, case = ("spin" if args.spin else "towed"), f"{'spin' if args.spin else 'tow'}_u{args.speed:g}"
    spec = _override({"scene": scene, "params": dict(BODY_DT)}, args.set)
    out = measure(spec, mode, args.speed, args.release or 0.0, args.device)
    machine, commit, date = harness.Machine.of(args.device), harness.commit(), harness.now()
    command = " ".join(["python -m benchmarks.towed_candidates", *sys.argv[1:]])
    print(f"{case} {args.label}: " + ", ".join(f"{k} {v:.4g}" for k, v in out.items()), flush=True)
    rows = [Row(metric=f"bodies.{case}_d{args.spacing:g}_{args.label}.{k}", value=float(v), unit="1", card=machine.card,
                driver=machine.driver, commit=commit, command=command, date=date, device=args.device, size=f"d={args.spacing:g}",
                run=f"towed-candidates-{commit}", extra={"set": args.set}) for k, v in out.items()]
    write(rows, RESULTS / "bodies" / f"towed-candidates-{commit}.jsonl")
    return 0


if __name__ == "__main__":
    sys.exit(main())
