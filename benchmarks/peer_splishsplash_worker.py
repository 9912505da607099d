"""SPlisHSPlasH's half of benchmarks/peer_obstacle.py: runs one scene file headless in pysplishsplash, step by step,
and writes per-step series to an NPZ file. Run by the Python that has pysplishsplash (not the lab's), as a script:

    LD_PRELOAD=/lib/x86_64-linux-gnu/libGLdispatch.so.0 OMP_NUM_THREADS=2 /work/pssvenv/bin/python \\
        benchmarks/peer_splishsplash_worker.py SCENE.json OUT.npz --obstacle 1 --snapshot-steps 250,500

It needs only numpy and pysplishsplash (it imports nothing of the lab).

The force on the obstacle. SPlisHSPlasH adds the fluid's force on a body only when the body is dynamic
(`BoundaryModel::addForce` returns at once for a static one, and `getForceAndTorque` reads zero), so a static
obstacle's force is rebuilt here from what the step leaves behind, with SPlisHSPlasH's own formula: both DFSPH
solves apply their boundary term once, after their iterations, with the final p/ρ² of each fluid particle i,

    F_body = Σ_i m_i (p_i/ρ_i² + p^v_i/ρ_i²) Σ_{b in body} V_b ∇W(x_i − x_b)     (boundary particles, Akinci 2012)
    F_body = Σ_i m_i (p_i/ρ_i² + p^v_i/ρ_i²) V_i^body ∇W(x_i − x_i^body)          (volume maps, Bender 2019)

at the positions x_i the step started from (both solves run before the positions move). After the step the fields
"p / rho^2" and "p_v / rho^2" hold those values times Δt² and Δt (the warm start's scaling), so they are divided
back. The kernel is the cubic spline with support 4r. The sum is the total of one step, density and divergence
solve together; the two parts are also written apart. `--momentum` also rebuilds the force on every boundary body
and the fluid's momentum each step: Σ bodies F = m g N − ΔP/Δt (up to the viscosity's small boundary term) checks
the reconstruction.

`--body K` records the pose of dynamic body K (its centre of mass, velocity, rotation quaternion, as its bindings give it, and angular
velocity) after every step; `--hold T` keeps it at its initial pose and at rest through the time T (a settling phase:
after each step up to T its pose and velocity are put back and its boundary particles placed again), its velocity
before the put-back recorded (m (v − 0)/Δt − m g is the fluid's force on it). The final pressure of the density solve
and the densities are written with the final positions (p = field ρ²/(ρ0 Δt²): SPlisHSPlasH's pressure accelerations
sum V_j ∇W, not m_j ∇W, times the field, so it holds ρ0 p/ρ², and Δt² times that after the step).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np


def grad_cubic(r: np.ndarray, support: float) -> np.ndarray:
    """∇W of SPlisHSPlasH's cubic spline (CubicKernel::gradW) for vectors r (n, 3), support radius `support`."""
    rl = np.linalg.norm(r, axis=1)
    q = rl / support
    ell = 48.0 / (np.pi * support**3)
    with np.errstate(divide="ignore", invalid="ignore"):
        gradq = r / (rl[:, None] * support)
    near = q <= 0.5
    f = np.where(near, ell * q * (3.0 * q - 2.0), -ell * (1.0 - q) ** 2)
    f = np.where((rl > 1e-9) & (q <= 1.0), f, 0.0)
    return np.nan_to_num(gradq) * f[:, None]


def pairs_within(a: np.ndarray, b: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) with |a_i − b_j| < radius: b binned in cells of `radius`, each a searched in its 27 cells."""
    if len(a) == 0 or len(b) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    lo = np.minimum(a.min(0), b.min(0)) - radius
    cb = np.floor((b - lo) / radius).astype(np.int64)
    ca = np.floor((a - lo) / radius).astype(np.int64)
    dims = np.maximum(cb.max(0), ca.max(0)) + 3
    key_b = (cb[:, 0] * dims[1] + cb[:, 1]) * dims[2] + cb[:, 2]
    order = np.argsort(key_b, kind="stable")
    sorted_keys = key_b[order]
    ii, jj = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                c = ca + np.array([dx, dy, dz])
                key = (c[:, 0] * dims[1] + c[:, 1]) * dims[2] + c[:, 2]
                start = np.searchsorted(sorted_keys, key, "left")
                end = np.searchsorted(sorted_keys, key, "right")
                count = end - start
                if not count.any():
                    continue
                i = np.repeat(np.arange(len(a)), count)
                offs = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
                j = order[np.repeat(start, count) + offs]
                ii.append(i)
                jj.append(j)
    if not ii:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    i, j = np.concatenate(ii), np.concatenate(jj)
    keep = np.einsum("ij,ij->i", a[i] - b[j], a[i] - b[j]) < radius * radius
    return i[keep], j[keep]


def field(fm, name: str, n: int) -> np.ndarray:
    return np.array(np.asarray(fm.getFieldBuffer(name))[:n], dtype=np.float64 if name != "id" else np.int64)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene")
    ap.add_argument("out")
    ap.add_argument("--obstacle", type=int, default=1, help="index of the measured body among the scene's RigidBodies "
                    "(-1: none, no force is rebuilt: a scene whose particle count changes, an emitter's)")
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("--snapshot-steps", default="", help="comma-separated steps after which the positions are saved")
    ap.add_argument("--momentum", action="store_true", help="also rebuild every body's force and the fluid's momentum")
    ap.add_argument("--output-dir", default=None)
    ap.add_argument("--body", type=int, default=-1, help="index of a dynamic body among the RigidBodies whose pose is recorded")
    ap.add_argument("--hold", type=float, default=0.0, help="the body held at rest at its initial pose until this time [s]")
    a = ap.parse_args(argv)

    import pysplishsplash as sph

    base = sph.Exec.SimulatorBase()
    base.init(sceneFile=a.scene, useGui=False, initialPause=False, useCache=False,
              outputDir=a.output_dir or (a.out + ".splash"))
    base.initSimulation()
    snap_steps = {int(s) for s in a.snapshot_steps.split(",") if s.strip()}
    rec = {k: [] for k in ("time", "front", "front_p99", "f_density", "f_divergence", "it_density", "it_divergence",
                           "it_viscosity", "active", "f_all", "momentum", "ms",
                           "body_x", "body_v", "body_q", "body_w")}
    snaps: dict[str, np.ndarray] = {}
    ctx: dict = {}

    def setup() -> None:
        """What the deferred set-up (inside runSimulation) has built: constants, the boundary bodies' particles."""
        sim, tm = sph.Simulation.getCurrent(), sph.TimeManager.getCurrent()
        fm = sim.getFluidModel(0)
        ctx.update(sim=sim, tm=tm, fm=fm, ts=sim.getTimeStep(), dt=float(tm.getTimeStepSize()),
                   support=float(sim.getSupportRadius()), method=int(sim.getBoundaryHandlingMethod()),  # 0 Akinci, 2 Bender
                   mass=float(fm.getMass(0)), bodies=[sim.getBoundaryModel(k) for k in range(sim.numberOfBoundaryModels())])
        ctx["bpos"], ctx["bvol"] = [], []
        for bm in ctx["bodies"]:
            if ctx["method"] == 0:
                m = bm.numberOfParticles()
                ctx["bpos"].append(np.array([bm.getPosition(j) for j in range(m)], dtype=np.float64))
                ctx["bvol"].append(np.array([bm.getVolume(j) for j in range(m)], dtype=np.float64))
            else:
                ctx["bpos"].append(None)
                ctx["bvol"].append(None)
        n = int(fm.numActiveParticles())
        # the state the first step started from: the initial positions, at rest
        ctx["x"], ctx["v"], ctx["id"] = field(fm, "position0", n), np.zeros((n, 3)), field(fm, "id", n)
        ctx["x_initial"] = ctx["x"].astype(np.float32)
        ctx["clock"] = time.perf_counter()

    def force_on(k: int, x: np.ndarray, kappa: np.ndarray) -> np.ndarray:
        """Σ_i m κ_i Σ_b V_b ∇W(x_i − x_b) over body k (κ = p/ρ² per fluid particle)."""
        bm, support, mass = ctx["bodies"][k], ctx["support"], ctx["mass"]
        if ctx["method"] == 0:
            bpos, bvol = ctx["bpos"][k], ctx["bvol"][k]
            i, j = pairs_within(x, bpos, support)
            g = grad_cubic(x[i] - bpos[j], support)
            return (mass * (kappa[i] * bvol[j])[:, None] * g).sum(0)
        vol = np.array([bm.getBoundaryVolume(0, i) for i in range(len(x))], dtype=np.float64)
        sel = np.nonzero(vol > 0.0)[0]
        xj = np.array([bm.getBoundaryXj(0, int(i)) for i in sel], dtype=np.float64).reshape(-1, 3)
        g = grad_cubic(x[sel] - xj, support)
        return (mass * (kappa[sel] * vol[sel])[:, None] * g).sum(0)

    def record_body() -> None:
        """The body's pose after the step; while held, put back to its initial pose at rest (the pose before the first
        step: x1 − Δt v1, as the step moved it by its new velocity; its rotation after the first step, turned by less
        than ω Δt)."""
        rbo = ctx["bodies"][a.body].getRigidBodyObject()
        x, v = np.array(rbo.getPosition(), np.float64), np.array(rbo.getVelocity(), np.float64)
        q = np.array(rbo.getRotation(), np.float64)  # as the bindings give it (an array of 4), set back the same way
        rec["body_x"].append(x)
        rec["body_v"].append(v)
        rec["body_q"].append(q)
        rec["body_w"].append(np.array(rbo.getAngularVelocity(), np.float64))
        if "body_x0" not in ctx:
            ctx["body_x0"], ctx["body_q0"] = x - ctx["dt"] * v, q
        if rec["time"][-1] < a.hold + 1e-9:
            rbo.setPosition(ctx["body_x0"])
            rbo.setRotation(ctx["body_q0"])
            rbo.setVelocity(np.zeros(3))
            rbo.setAngularVelocity(np.zeros(3))
            if ctx["method"] == 0:
                base.updateBoundaryParticles(False)
            else:
                base.updateVMVelocity()

    def after_step() -> None:
        if not ctx:
            setup()
        fm, ts, dt = ctx["fm"], ctx["ts"], ctx["dt"]
        now = time.perf_counter()
        n = int(fm.numActiveParticles())
        ids = field(fm, "id", n)
        prho2 = field(fm, "p / rho^2", n) / dt**2
        pvrho2 = field(fm, "p_v / rho^2", n) / dt
        x_prev, v_prev, id_prev = ctx["x"], ctx["v"], ctx["id"]
        if a.obstacle < 0:  # nothing rebuilt from the step's start state
            x_start, v_start = field(fm, "position", n), field(fm, "velocity", n)
        elif not np.array_equal(ids, id_prev[:n]):  # re-sorted during the step: the start state in this order
            where = np.empty(int(id_prev.max()) + 1, np.int64)
            where[id_prev] = np.arange(len(id_prev))
            x_start, v_start = x_prev[where[ids]], v_prev[where[ids]]
        else:
            x_start, v_start = x_prev[:n], v_prev[:n]
        x, v = field(fm, "position", n), field(fm, "velocity", n)
        rec["time"].append(float(ctx["tm"].getTime()))
        rec["front"].append(float(x[:, 0].max()))
        rec["front_p99"].append(float(np.quantile(x[:, 0], 0.99)))
        if a.obstacle >= 0:
            rec["f_density"].append(force_on(a.obstacle, x_start, prho2))
            rec["f_divergence"].append(force_on(a.obstacle, x_start, pvrho2))
        rec["it_density"].append(int(ts.getValueUInt(ts.SOLVER_ITERATIONS)))
        rec["it_divergence"].append(int(ts.getValueUInt(ts.SOLVER_ITERATIONS_V)))
        visc = fm.getViscosityBase()
        if int(fm.getViscosityMethod()) == 6 and visc is not None:  # Weiler et al. 2018: its CG's count (Eigen's, one low on convergence)
            rec["it_viscosity"].append(int(visc.getValueUInt(sph.Viscosity_Weiler2018.ITERATIONS)))
        rec["active"].append(n)
        rec["ms"].append((now - ctx["clock"]) * 1e3)  # the step and the previous record's reconstruction
        if a.momentum:
            kappa = prho2 + pvrho2
            rec["f_all"].append(sum(force_on(k, x_start, kappa) for k in range(len(ctx["bodies"]))))
            rec["momentum"].append(ctx["mass"] * (v - v_start).sum(0) / dt)
        if a.body >= 0:
            record_body()
        if len(rec["time"]) == 1:  # the densities the first step computed, from the initial positions
            ctx["rho_initial"] = field(fm, "density", n).astype(np.float32)
        if len(rec["time"]) in snap_steps:
            snaps[f"x_{len(rec['time'])}"] = x.astype(np.float32)
        ctx["x"], ctx["v"], ctx["id"] = x, v, ids
        ctx["clock"] = time.perf_counter()

    t0 = time.perf_counter()
    base.setTimeStepCB(after_step)
    # runSimulation does the deferred set-up and steps until the time passes stopAt; the callback runs after each step
    dt0 = float(sph.TimeManager.getCurrent().getTimeStepSize())
    base.setValueFloat(base.STOP_AT, (a.steps - 0.5) * dt0)
    base.runSimulation()
    fm, dt = ctx["fm"], ctx["dt"]

    out = {k: np.asarray(v) for k, v in rec.items() if v}
    out.update(snaps)
    out["dt"] = dt
    out["mass"] = ctx["mass"]
    out["support"] = ctx["support"]
    out["method"] = ctx["method"]
    out["fluid_particles"] = int(fm.numActiveParticles())
    out["boundary_particles"] = np.array([len(p) if p is not None else 0 for p in ctx["bpos"]], np.int64)
    out["boundary_bounds"] = np.array([[p.min(0), p.max(0)] if p is not None and len(p) else np.full((2, 3), np.nan) for p in ctx["bpos"]])
    out["x_initial"] = ctx["x_initial"]
    if "rho_initial" in ctx:  # in x_initial's order: position0 is held in the particles' order, as the density is
        out["rho_initial"] = ctx["rho_initial"]
    if a.obstacle >= 0 and ctx["bpos"][a.obstacle] is not None:
        out["obstacle_points"] = ctx["bpos"][a.obstacle].astype(np.float32)
        out["container_points"] = ctx["bpos"][0].astype(np.float32)
    n = int(fm.numActiveParticles())
    out["x_final"] = field(fm, "position", n).astype(np.float32)
    rho = field(fm, "density", n)
    out["rho_final"] = rho.astype(np.float32)
    # its pressure accelerations sum V_j (not m_j) ∇W times the field: the field is ρ0 p/ρ² (times Δt²)
    out["p_final"] = (field(fm, "p / rho^2", n) / dt**2 * rho**2 / float(fm.getDensity0())).astype(np.float32)
    if a.body >= 0:
        out["body_mass"] = float(ctx["bodies"][a.body].getRigidBodyObject().getMass())
    out["wall_s"] = time.perf_counter() - t0
    try:
        from importlib.metadata import version

        out["version"] = np.array(version("pysplishsplash"))
    except Exception:  # not installed as a distribution
        out["version"] = np.array("unknown")
    np.savez_compressed(a.out, **out)
    print(f"splishsplash: {len(rec['time'])} steps, {out['fluid_particles']} fluid particles, {out['wall_s']:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
