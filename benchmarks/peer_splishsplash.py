"""The lab's side of a run beside SPlisHSPlasH (benchmarks/peer_drag.py, peer_open_floor.py, peer_emitter.py): the
worker (peer_splishsplash_worker.py) run in the Python that has pysplishsplash, its positions and iterations read back;
the lab's run stepped alike; and the rows, which share their machine, commit, command and date.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from . import harness
from .rows import RESULTS, Row, write

WORKER = Path(__file__).with_name("peer_splishsplash_worker.py")


def parser(module: str, doc: str, every: int = 25) -> argparse.ArgumentParser:
    """The options every comparison takes: the Python that has pysplishsplash, the steps, and how often to compare."""
    ap = argparse.ArgumentParser(prog=f"python -m benchmarks.{module}", description=doc.split("\n\n")[0])
    ap.add_argument("--pss-python", required=True, help="the Python that has pysplishsplash 2.19")
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--every", type=int, default=every)
    return ap


def parse(ap: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """The arguments, then Warp started quietly (after them: --help answers without starting it)."""
    args = ap.parse_args(argv)
    from server.warp_log import init_warp

    init_warp(verbose=False)
    return args


def worker_env(threads: int = 2) -> dict:
    """The worker's environment: `import pysplishsplash` segfaults unless the system's libGLdispatch is preloaded (the
    wheel's bundled GL libraries and the system's mix at dlopen); `threads` OpenMP threads."""
    return dict(os.environ, LD_PRELOAD="/lib/x86_64-linux-gnu/libGLdispatch.so.0", OMP_NUM_THREADS=str(threads))


def marks(steps: int, every: int) -> range:
    """The steps whose positions both codes keep: every `every`-th up to `steps`."""
    return range(every, steps + 1, every)


def run_splishsplash(python: str, scene: Path | dict, steps: int, every: int, obstacle: int = -1, body: int = -1,
                     hold: float = 0.0, threads: int = 2) -> tuple[dict, dict]:
    """SPlisHSPlasH's run of `scene` (a file, or a scene's JSON) for `steps` steps through the worker: its positions at
    every `every`-th step, by step, and each step's iterations (`density`, `divergence`) and active particles (`active`);
    `obstacle`: the body whose force the worker rebuilds (-1: none); `body`: a dynamic body whose pose is recorded each
    step (`body_x`, `body_v`, `body_q`, `body_w`, its `body_mass`), held at rest until `hold` [s]; with it the final
    positions, pressures and densities (`x_final`, `p_final`, `rho_final`), the times and the wall time; `threads`: its
    OpenMP threads."""
    with tempfile.TemporaryDirectory() as tmp:
        if isinstance(scene, dict):
            path = Path(tmp) / "scene.json"
            path.write_text(json.dumps(scene))
            scene = path
        out = os.path.join(tmp, "pss.npz")
        subprocess.run([python, str(WORKER), str(scene), out, "--obstacle", str(obstacle), "--steps", str(steps),
                        "--snapshot-steps", ",".join(str(k) for k in marks(steps, every)), "--output-dir", os.path.join(tmp, "o"),
                        "--body", str(body), "--hold", repr(hold)],
                       check=True, env=worker_env(threads), capture_output=True, timeout=3000)
        z = np.load(out)
        snaps = {k: z[f"x_{k}"].astype(np.float64) for k in marks(steps, every) if f"x_{k}" in z}
        its = {"density": list(z["it_density"]), "divergence": list(z["it_divergence"]), "active": list(z["active"])}
        if body >= 0:
            its.update({k: z[k] for k in ("body_x", "body_v", "body_q", "body_w", "body_mass", "x_final", "p_final", "rho_final",
                                          "time", "wall_s", "dt")})
        return snaps, its


def run_lab(sim, steps: int, every: int, per_step: Callable | None = None) -> tuple[dict, dict]:
    """`steps` steps of the lab's `sim` (a `Simulation`): its positions at every `every`-th step, by step, and each step's
    iterations (`density`, `divergence`), with `per_step(sim)`'s values (a dict) under their names."""
    snaps, its = {}, {"density": [], "divergence": []}
    for k in range(1, steps + 1):
        r = sim.step()
        its["density"].append(r.density_iterations)
        its["divergence"].append(r.divergence_iterations)
        for name, v in (per_step(sim) if per_step else {}).items():
            its.setdefault(name, []).append(v)
        if k % every == 0:
            snaps[k] = sim.snapshot()["x"].astype(np.float64)
    return snaps, its


def window_iterations(its: dict, k: int, every: int) -> dict[str, float]:
    """The mean iterations of the `every` steps up to step `k`."""
    window = slice(k - every, k)
    return {"density_iterations": float(np.mean(its["density"][window])),
            "divergence_iterations": float(np.mean(its["divergence"][window]))}


class PeerRows:
    """The rows of one comparison, to benchmarks/results/peer/<name>-<commit>.jsonl: `module` the command that ran it
    (`python -m benchmarks.<module>` and its arguments), `size` the rows' size (the radius)."""

    def __init__(self, module: str, name: str, size: str):
        self.machine, self.commit = harness.Machine.of("cpu"), harness.commit()
        self.command = " ".join([f"python -m benchmarks.{module}", *sys.argv[1:]])
        self.date, self.size, self.run = harness.now(), size, f"{name}-{self.commit}"
        self.rows: list[Row] = []

    def add(self, metric: str, value: float, unit: str) -> None:
        self.rows.append(Row(metric=metric, value=value, unit=unit, card=self.machine.card, driver=self.machine.driver,
                             commit=self.commit, command=self.command, date=self.date, device="cpu", size=self.size, run=self.run))

    def write(self, table: list[str]) -> int:
        """Append the rows to their file and print the table (the exit status: 0)."""
        write(self.rows, RESULTS / "peer" / f"{self.run}.jsonl")
        print("\n".join(table))
        return 0
