"""SPlisHSPlasH's half of `benchmarks/peer_drag.py --probe`: one step of a scene in pysplishsplash, then every fluid
particle's position, non-pressure acceleration (gravity plus drag, what the step integrated before its pressure solve) and
fluid neighbour count, to an NPZ file. Run by the Python that has pysplishsplash (not the lab's), as a script:

    LD_PRELOAD=/lib/x86_64-linux-gnu/libGLdispatch.so.0 OMP_NUM_THREADS=1 /work/pssvenv/bin/python \\
        benchmarks/peer_drag_worker.py SCENE.json OUT.npz

It needs only numpy and pysplishsplash (it imports nothing of the lab).
"""

from __future__ import annotations

import sys
import tempfile

import numpy as np


def main(argv: list[str]) -> int:
    scene, out = argv
    import pysplishsplash as sph

    base = sph.Exec.SimulatorBase()
    base.init(sceneFile=scene, useGui=False, initialPause=False, useCache=False, outputDir=tempfile.mkdtemp())
    base.initSimulation()
    done: dict = {}

    def after_step() -> None:
        if done:
            return
        sim = sph.Simulation.getCurrent()
        fm = sim.getFluidModel(0)
        n = int(fm.numActiveParticles())
        done.update(x=np.array([fm.getPosition(i) for i in range(n)]), a=np.array([fm.getAcceleration(i) for i in range(n)]),
                    neighbors=np.array([sim.numberOfNeighbors(0, 0, i) for i in range(n)]))

    base.setTimeStepCB(after_step)
    base.setValueFloat(base.STOP_AT, 0.5 * float(sph.TimeManager.getCurrent().getTimeStepSize()))
    base.runSimulation()
    np.savez(out, **done)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
