"""What the immersed-sphere benchmarks share: the scene from the command line, the settled state, a row continued from it.

Each script settles the scene once with warm start off (the scene's settling phase, damped if asked, then free steps),
checkpoints it, and runs every configuration from that checkpoint, so rows differ only in their solver settings.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from solver import JobSpec, Simulation  # noqa: E402
from solver.config import ImmersedSphere  # noqa: E402

P = 0.01  # the paper's thresholds are percentages: "0.1" means 0.1 % = 1e-3
GOAL_THRESHOLDS = {"density_threshold": 0.01 * P, "divergence_threshold": 0.1 * P}  # η = 0.01 %, η^v = 0.1 %


def add_scene_args(ap: argparse.ArgumentParser, settle: float = 2.0) -> None:
    ap.add_argument("--settle", type=float, default=settle, help="the scene's settling phase [s]")
    ap.add_argument("--settle-damping", type=float, default=0.0, help="fraction of the velocity removed each settling step (0: free settling)")
    ap.add_argument("--free-after", type=float, default=0.0, help="seconds of free steps (no warm start, no damping) after the settling phase")
    ap.add_argument("--spacing", type=float, default=0.05)
    ap.add_argument("--box", type=float, nargs=3, default=(2.5, 3.0, 2.5))
    ap.add_argument("--height", type=float, default=2.5)
    ap.add_argument("--radius", type=float, default=0.5)
    ap.add_argument("--shell-offset", type=float, default=ImmersedSphere.model_fields["shell_offset"].default,
                    help="ImmersedSphere.shell_offset: the sphere's particles at R − (½ − s)·d")
    ap.add_argument("--scene", default="{}", help="more ImmersedSphere fields as JSON, e.g. '{\"keep_fluid_out\": false}'")


def scene_from(a) -> dict:
    return {"kind": "immersed_sphere", "spacing": a.spacing, "box": a.box, "fluid_height": a.height, "radius": a.radius,
            "settle_time": a.settle, "settle_damping": a.settle_damping, "shell_offset": a.shell_offset} | json.loads(a.scene)


def settled(spec: JobSpec, device: str, until: float, adjust=None):
    """Run `spec` (warm start off) to `until` s; the checkpoint and what the preparation took out of or put back into the fluid.
    `adjust(sim)`, if given, is applied to the Simulation before its first step."""
    t0 = time.perf_counter()
    sim = Simulation(spec, device=device)
    if adjust:
        adjust(sim)
    r = None
    while sim.time < until - 1e-9:
        r = sim.step()
    info = {"fluid": sim.capacity, "trapped": 0, "returned": r.returned if r else 0, "seconds": time.perf_counter() - t0}
    print(f"settled {info['fluid']} fluid particles in {info['seconds']:.1f} s; {info['trapped']} trapped inside the sphere taken out, "
          f"{info['returned']} put back out of it", flush=True)
    return sim.checkpoint(), info


def continued(spec: JobSpec, ckpt: dict, params: dict, device: str) -> Simulation:
    """A Simulation that goes on from `ckpt` with `params` (the checkpoint's own parameters replaced)."""
    sim = Simulation(spec.model_copy(update={"params": spec.params.model_copy(update=params)}), device=device, checkpoint=ckpt)
    sim.set_params(params)
    return sim
