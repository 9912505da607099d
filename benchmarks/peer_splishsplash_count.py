"""How many fluid particles SPlisHSPlasH itself puts in a scene, and where: the fact the lab's translation of its
FluidBlocks is checked against (tests/test_splishsplash.py). Run by the Python that has pysplishsplash, as a script:

    LD_PRELOAD=/lib/x86_64-linux-gnu/libGLdispatch.so.0 OMP_NUM_THREADS=1 /work/pssvenv/bin/python \\
        benchmarks/peer_splishsplash_count.py SCENE.json [--radius R] [--positions OUT.npy]

It prints one JSON line: the fluid particle count and the bounds of their positions after one step's set-up
(the initial positions); `--positions` writes those positions too. `--radius` writes a copy of the scene with that particleRadius beside it (model paths are
relative to the file) and removes it after. It imports nothing of the lab.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("--radius", type=float, default=None)
    ap.add_argument("--positions", default=None, help="also write every fluid particle's initial position here (.npy)")
    a = ap.parse_args(argv)
    scene = a.scene
    tmp = None
    if a.radius is not None:
        with open(scene) as f:
            data = json.load(f)
        data["Configuration"]["particleRadius"] = a.radius
        fd, tmp = tempfile.mkstemp(suffix=".json", dir=os.path.dirname(os.path.abspath(scene)))
        with os.fdopen(fd, "w") as f:
            json.dump(data, f)
        scene = tmp
    import pysplishsplash as sph

    out: dict = {}
    try:
        base = sph.Exec.SimulatorBase()
        base.init(sceneFile=scene, useGui=False, initialPause=False, useCache=False, outputDir=tempfile.mkdtemp())
        base.initSimulation()

        def after_step() -> None:
            if out:
                return
            fm = sph.Simulation.getCurrent().getFluidModel(0)
            n = int(fm.numActiveParticles())
            x = np.array([fm.getPosition0(i) for i in range(n)]) if hasattr(fm, "getPosition0") else \
                np.array([fm.getPosition(i) for i in range(n)])
            out.update(fluid_particles=n, lo=x.min(0).round(6).tolist(), hi=x.max(0).round(6).tolist())
            if a.positions:
                np.save(a.positions, x)

        base.setTimeStepCB(after_step)
        base.setValueFloat(base.STOP_AT, 1e-6)
        base.runSimulation()
    finally:
        if tmp:
            os.remove(tmp)
    print(json.dumps({"scene": os.path.basename(a.scene), "radius": a.radius, **out}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
