"""Why a sphere deep under fluid reads light: the force a uniform pressure would put on it through the boundary term.

The sphere's force in a step is Σ_i κ_i g_i, with g_i = m_i Σ_b∈sphere ψ_b ∇W(x_i − x_b) and κ_i the particle's
Σ κ/ρ (its p/ρ²) over both solves. Split κ_i into its mean over the particles touching the sphere and the rest: the
mean's part, mean κ · Σ_i g_i, is what the boundary term makes of a pressure that is the same all around (a closed
surface should make nothing of it), the rest is the pressure's variation, the buoyancy proper. This prints both
against the buoyancy for the last step of a settled run, beside the run's mean F_y, for the sphere of
benchmarks/studies/sphere_depth.py at several depths.

    python benchmarks/studies/sphere_closure.py --radius 4 --depths 8,24 --out closure.jsonl
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from sphere_depth import scene  # noqa: E402

from benchmarks.measures import run_until  # noqa: E402
from benchmarks.suites import SPHERE_CPU_SETTLE, SPHERE_CPU_WINDOW  # noqa: E402
from solver import JobSpec, Simulation  # noqa: E402
from solver.kernels import reference_grad_w  # noqa: E402


def boundary_terms(sim) -> tuple[np.ndarray, np.ndarray]:
    """Slots near the measured solid and, for each, g_i = m_i Σ_b∈solid ψ_b ∇W(x_i − x_b) (3,): the solid's force is
    Σ_i κ_i g_i with κ_i the particle's Σ κ/ρ over both solves of the step (its p/ρ²)."""
    m, s = sim.model, sim.state
    on = m.bsolid.numpy() >= 0
    bx, bpsi = m.boundary_points[on], m.bpsi.numpy()[on]
    n = int(s.n_active.numpy()[0])
    x = s.x.numpy()[:n, :3].astype(np.float64)
    lo, hi = bx.min(0) - m.h, bx.max(0) + m.h
    near = np.flatnonzero(np.all((x > lo) & (x < hi), axis=1))
    g = np.zeros((len(near), 3))
    for k, i in enumerate(near):
        d = x[i] - bx
        close = (d * d).sum(1) < m.h * m.h
        g[k] = m.mass * (reference_grad_w(d[close], m.h) * bpsi[close, None]).sum(0)
    return near, g


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--d", type=float, default=0.1)
    ap.add_argument("--radius", type=float, default=4)
    ap.add_argument("--depths", default="8,24")
    ap.add_argument("--out", default="closure.jsonl")
    a = ap.parse_args()
    for depth in (float(v) for v in a.depths.split(",")):
        sc = scene(a.radius, depth, a.d)
        sim = Simulation(JobSpec.model_validate({"scene": sc}), device="cpu")
        recs = run_until(sim, SPHERE_CPU_SETTLE + SPHERE_CPU_WINDOW)
        solid = next(s for s in sim.solids_info() if s.get("buoyancy"))
        window = [r for r in recs if r.time > SPHERE_CPU_SETTLE + 1e-9]
        fy = float(np.mean([r.forces[solid["name"]][1] for r in window])) / solid["buoyancy"]
        near, g = boundary_terms(sim)
        st = sim.state
        kappa = (st.kappa.numpy() + st.kappa_divergence.numpy())[near].astype(np.float64)
        touching = np.linalg.norm(g, axis=1) > 0
        uniform = float(kappa[touching].mean())
        last = recs[-1].forces[solid["name"]][1]
        b = solid["buoyancy"]
        row = {"radius_d": a.radius, "depth_d": depth, "fy_mean_over_buoyancy": fy,
               "last_fy_over_buoyancy": last / b,
               "rebuilt_fy_over_buoyancy": float((kappa[:, None] * g).sum(0)[1] / b),  # Σ κ_i g_i: should be the last
               "uniform_part_over_buoyancy": float(uniform * g[:, 1].sum() / b),  # mean κ over the touching particles × Σ g
               "rest_over_buoyancy": float(((kappa - uniform)[:, None] * g).sum(0)[1] / b),
               "closure_sum_g": g.sum(0).tolist(), "touching": int(touching.sum()), "mean_kappa": uniform}
        print(json.dumps(row), flush=True)
        with open(a.out, "a") as f:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
