"""The pressure read-out along the vertical line through a settled sphere and along one 2.5 d beside it, as the head
offset p/(ρ0 g) − depth below the surface, in spacings, averaged over 20 steps (the 4 d sphere of sphere_depth.py).

    python benchmarks/studies/sphere_pressure_profile.py --depth 24
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from sphere_depth import scene  # noqa: E402

from benchmarks.measures import run_until  # noqa: E402
from solver import JobSpec, Simulation  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--depth", type=float, default=24, help="the centre's depth below the surface [spacings]")
    ap.add_argument("--radius", type=float, default=4)
    ap.add_argument("--d", type=float, default=0.1)
    ap.add_argument("--settle", type=float, default=2.4, help="simulated seconds before the 20 averaged steps")
    a = ap.parse_args()
    d = a.d
    sim = Simulation(JobSpec.model_validate({"scene": scene(a.radius, a.depth, d)}), device="cpu")
    run_until(sim, a.settle)
    solid = next(s for s in sim.solids_info() if s.get("buoyancy"))
    c, radius = np.asarray(solid["center"]), solid["radius"]
    rows: dict[tuple[str, int], list[float]] = {}
    for _ in range(20):
        sim.step()
        snap = sim.snapshot()
        x, p = snap["x"].astype(np.float64), snap["p"].astype(np.float64)
        for line, offset in (("axis", 0.0), ("side", radius + 2.5 * d)):
            on = np.hypot(x[:, 0] - (c[0] + offset), x[:, 2] - c[2]) < 0.75 * d
            for y, pressure in zip(x[on, 1], p[on]):
                rows.setdefault((line, int(round((y - c[1]) / d))), []).append(pressure)
    rho0, g = sim.model.rho0, float(np.linalg.norm(sim.model.gravity))
    surface = float(sim.snapshot()["x"][:, 1].max())
    print(f"depth {a.depth:g} d, R {a.radius:g} d: (y − y_c)/d, head offset p/(ρ0 g) − depth [d] on the axis and beside")
    for j in range(-int(a.radius) - 5, int(a.radius) + 6):
        depth_m = surface - (c[1] + j * d)
        cells = [f"{(np.mean(rows[(line, j)]) / (rho0 * g) - depth_m) / d:+.3f}" if (line, j) in rows else "—"
                 for line in ("axis", "side")]
        print(f"  {j:+d}: axis {cells[0]}  side {cells[1]}", flush=True)


if __name__ == "__main__":
    main()
