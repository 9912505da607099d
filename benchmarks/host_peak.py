"""The host memory a job's set-up and first step take, per fluid particle: `python -m benchmarks.host_peak --fluid N`.

A fresh process sets up a dam break's tank of about N fluid particles (a box block in a box tank: solver/lattice.py fills it on the device) first
thing after its imports; then it loads the kernels on a tiny job, resets its peak (`/proc/self/clear_refs`), and
builds and steps the tank once as a whole `Simulation` (and a second step, timed: `step_ms`). It prints the peak over the process before it (`VmHWM`), the solver's own arrays
(`Simulation.device_bytes()`, host memory too on the CPU) and their difference, each per fluid particle; and, from the
first phase, the peak of the set-up alone (the scene built, the `Model` and the fluid's `State` made: what a CUDA run does
on the host) less the State's and Model's arrays: the set-up's host memory beyond the solver's own arrays. Run it in an older checkout (PYTHONPATH) for the figures before a change (docs/estimates.md).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time

MEASURE = """
import json, sys, time
def status(key):
    return next(int(l.split()[1]) * 1024 for l in open("/proc/self/status") if l.startswith(key))
from server.warp_log import init_warp
init_warp(False)
import warp as wp
from solver.simulation import Simulation
from server.specs import parse_value, set_dotted
device, n, sets = sys.argv[1], float(sys.argv[2]), json.loads(sys.argv[3])
side = 1.0  # a 2 x 1 x 1 m tank half full: a fluid block of 1 x 1 x 1 m at the spacing that gives n particles
d = (side**3 / n) ** (1 / 3)
spec = {"scene": {"kind": "dam_break", "box": [2.0, 1.0, 1.0], "fluid": [1.0, 1.0, 1.0], "spacing": d}, "steps": 3}
for item in sets:  # --set NAME=VALUE, as dfsph run's
    name, text = item.split("=", 1)
    set_dotted(spec, name.strip(), parse_value(text.strip()))
from solver import JobSpec, scenes
from solver.model import Model
from solver.state import State
job = JobSpec.model_validate(spec)
before = status("VmRSS")  # first thing after the imports (their peak is about where they end): no reset needed
# the set-up alone, as a CUDA run does it on the host: the scene built, the model and the fluid's State made
setup = scenes.build(job.scene, device)
model = Model(job, setup, device)
state = State.initial(model, job.backend.layout, setup.fluid, setup.velocity)
built = sum(a.capacity for a in state.arrays()) + sum(v.capacity for v in vars(model).values() if isinstance(v, wp.array))
built = built if device == "cpu" else 0  # on a GPU the arrays are device memory: the host's peak is the set-up's alone
setup_peak = status("VmHWM") - before
del setup, model, state
Simulation({"scene": {"kind": "dam_break", "box": [0.4, 0.4, 0.2], "fluid": [0.2, 0.2, 0.2], "spacing": 0.05}, "steps": 1},
           device=device).step()  # the step's kernels loaded before the whole job is measured
open("/proc/self/clear_refs", "w").write("5")
before = status("VmRSS")
t0 = time.perf_counter()
sim = Simulation(spec, device=device, max_particles=10**10)
t1 = time.perf_counter()
sim.step()
peak = status("VmHWM") - before
step_ms = sim.step().ms_total  # the second step: no capture, no module load
arrays = sim.device_bytes() if device == "cpu" else 0
print(json.dumps({"fluid": sim.capacity, "boundary": sim.n_boundary, "peak": peak, "arrays": arrays, "setup_s": t1 - t0, "step_ms": step_ms,
                  "setup_peak": setup_peak, "setup_arrays": built}))
"""


def measure(n: float, device: str = "cpu", sets: list[str] = ()) -> dict:
    out = subprocess.run([sys.executable, "-c", MEASURE, device, str(n), json.dumps(list(sets))], capture_output=True, text=True,
                         timeout=3600)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    r = json.loads(out.stdout.strip().splitlines()[-1])
    f = r["fluid"]
    return r | {"peak_per_fluid": r["peak"] / f, "arrays_per_fluid": r["arrays"] / f, "extra_per_fluid": (r["peak"] - r["arrays"]) / f,
                "setup_peak_per_fluid": r["setup_peak"] / f, "setup_extra_per_fluid": (r["setup_peak"] - r["setup_arrays"]) / f}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.host_peak", description=__doc__.split("\n\n")[0])
    p.add_argument("--fluid", type=float, action="append", help="fluid particles (repeat for several sizes; default 1e6 and 2e6)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="dotted job setting, e.g. backend.neighbor_storage=cells or scene.box=[1,1,1]")
    args = p.parse_args(argv)
    for n in args.fluid or [1e6, 2e6]:
        t = time.perf_counter()
        r = measure(n, args.device, args.set)
        print(json.dumps(r | {"wall_s": time.perf_counter() - t}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
