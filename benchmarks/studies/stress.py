"""Stress tests of numerical stability, full versions (issue 6; the CPU versions are tests/test_stress.py).

1. Δt sweep up to failure, per warm-start mode: the largest Δt whose run finishes with ≤ 1 % of the
   particles lost (a run that explodes stops as `failed`, with its reason).
2. Extreme thresholds with an iteration cap: the solver stops at the cap and reports the error it
   left, above the unreachable target.
3. Violent initial velocities (Gaussian, σ = 3 / 10 / 30 m/s) in a tank at rest: it runs, or fails
   cleanly, never returns garbage.
4. fp32 against fp64: how the positions part over time (the dam break is chaotic).

    python benchmarks/stress.py --device cpu --out archive/results/stress_cpu        # dam_break_small
    python benchmarks/stress.py --device cuda:0 --preset dam_break_288k --out …          # the paper's size
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from solver import JobSpec, Simulation, SimulationFailed  # noqa: E402
from solver.config import PRESETS  # noqa: E402

# warm-start modes by name: the three of the paper's comparison, and filtered with SPlisHSPlasH's clamp on its store
MODE_PARAMS = {"off": {"warm_start": "off"}, "splishsplash": {"warm_start": "splishsplash"}, "filtered": {"warm_start": "filtered"},
               "filtered_clamp": {"warm_start": "filtered", "warm_start_clamp": 1.0}}
MODES = ("off", "splishsplash", "filtered", "filtered_clamp")


def run(scene: dict, params: dict, t_end: float, device: str, numerics: dict | None = None, kick=None, sample=()):
    sim = Simulation(JobSpec(scene=scene, params=params, numerics=numerics or {}), device=device)
    if kick:
        kick(sim)
    recs, failure, snaps = [], None, {}
    t0 = time.perf_counter()
    try:
        while sim.time < t_end - 1e-9:
            recs.append(sim.step())
            for ts in sample:
                if ts not in snaps and sim.time >= ts - 1e-9:
                    snaps[ts] = sim.snapshot()
    except SimulationFailed as e:
        failure = {"step": e.step, "reason": e.reason}
    last = recs[-1] if recs else None
    return sim, recs, {
        "params": params, "steps": len(recs), "t": sim.time, "failed": failure, "wall_s": time.perf_counter() - t0,
        "lost": last.lost if last else None, "lost_fraction": (last.lost / sim.initial_fluid) if last else None,
        "max_speed": max(r.max_speed for r in recs) if recs else None,
        "density_iterations": float(np.mean([r.density_iterations for r in recs])) if recs else None,
        "density_error_mean": float(np.mean([r.density_error for r in recs])) if recs else None,
    }, snaps


def dt_sweep(scene, t_end, device, dts):
    rows, largest = [], {}
    for mode in MODES:
        for dt in dts:
            _, _, r = run(scene, MODE_PARAMS[mode] | {"dt": dt}, t_end, device)[:3]
            r |= {"mode": mode, "dt": dt, "stable": r["failed"] is None and r["lost_fraction"] <= 0.01}
            rows.append(r)
            print(json.dumps({k: r[k] for k in ("mode", "dt", "stable", "failed", "lost", "max_speed", "density_iterations")}), flush=True)
            if r["stable"]:
                largest[mode] = dt
            elif r["failed"]:
                break  # larger steps only fail sooner
    return rows, largest


def extreme_thresholds(scene, device, steps_time):
    rows = []
    for mode in MODES:
        p = MODE_PARAMS[mode] | {"density_threshold": 1e-7, "divergence_threshold": 1e-6, "max_density_iterations": 100,
             "max_divergence_iterations": 100}
        # verify_at_cap: the error reported is the one the last correction left, not the one it was computed from
        _, recs, r = run(scene, p, steps_time, device, numerics={"verify_at_cap": True})[:3]
        r |= {"mode": mode, "at_cap": float(np.mean([x.density_iterations == 100 for x in recs])) if recs else None,
              "error_above_target": float(np.mean([x.density_error > 1e-7 for x in recs])) if recs else None}
        rows.append(r)
        print(json.dumps({k: r[k] for k in ("mode", "failed", "at_cap", "error_above_target", "density_error_mean")}), flush=True)
    return rows


def violent(device, t_end):
    rows = []
    tank = {"kind": "hydrostatic", "box": [0.8, 1.0, 0.8], "fluid_height": 0.5, "spacing": 0.04, "settle_time": 0.0}
    for sigma in (3.0, 10.0, 30.0):
        for mode in MODES:
            def kick(sim, sigma=sigma):
                v = sim.state.v.numpy()
                v[:, :3] = np.random.default_rng(7).normal(0.0, sigma, (sim.capacity, 3))
                sim.state.v.assign(v)

            _, recs, r = run(tank, MODE_PARAMS[mode], t_end, device, kick=kick)[:3]
            finite = all(math.isfinite(x.max_speed) and math.isfinite(x.density_error) for x in recs)
            r |= {"sigma": sigma, "mode": mode, "all_records_finite": finite}
            rows.append(r)
            print(json.dumps({k: r[k] for k in ("sigma", "mode", "failed", "lost_fraction", "max_speed", "all_records_finite")}), flush=True)
    return rows


def precision_drift(scene, device, times):
    out = {}
    for prec in ("fp32", "fp64"):
        out[prec] = run(scene, {"warm_start": "off"}, times[-1], device, numerics={"precision": prec}, sample=times)[3]
    rows = []
    for t in times:
        a, b = out["fp32"].get(t), out["fp64"].get(t)
        if a is None or b is None:
            break
        common, ia, ib = np.intersect1d(a["id"], b["id"], return_indices=True)
        d = np.linalg.norm(a["x"][ia].astype(np.float64) - b["x"][ib].astype(np.float64), axis=1)

        def energy(snap):  # mechanical energy per unit mass, ½|v|² + g·y, mean over the fluid [J/kg]
            return float(np.mean(0.5 * (snap["v"].astype(np.float64) ** 2).sum(1) + 9.81 * snap["x"][:, 1]))

        rows.append({"t": t, "median_m": float(np.median(d)), "p99_m": float(np.percentile(d, 99)), "max_m": float(d.max()),
                     "particles": int(len(common)), "energy_fp32": energy(a), "energy_fp64": energy(b),
                     "front_fp32": float(a["x"][:, 0].max()), "front_fp64": float(b["x"][:, 0].max()),
                     "fluid_fp32": int(len(a["id"])), "fluid_fp64": int(len(b["id"]))})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def report(res, out: Path, title: str, cmd: str):
    L = [f"# Stress tests of numerical stability — {title}", "", f"Command: `{cmd}`; scene `{res['preset']}` "
         f"({res['fluid']:,} fluid particles); total {res['total_s']:.0f} s.", "",
         "## 1. Δt sweep up to failure", "", f"Runs to t = {res['t_end']} s; stable = finished with ≤ 1 % of the particles lost.", "",
         "| warm start | Δt [ms] | outcome | lost | largest speed [m/s] | density it |", "|---|---|---|---|---|---|"]
    for r in res["dt_sweep"]:
        outcome = "stable" if r["stable"] else (f"failed at step {r['failed']['step']}: {r['failed']['reason']}" if r["failed"] else "finished, too many lost")
        L.append(f"| {r['mode']} | {r['dt'] * 1000:g} | {outcome} | {r['lost']} | {r['max_speed']:.1f} | {r['density_iterations']:.1f} |")
    L += ["", "Largest stable Δt: " + ", ".join(f"{m} {dt * 1000:g} ms" for m, dt in res["largest_dt"].items()) + ".", "",
          "## 2. Extreme thresholds, iteration cap 100", "", "η = 1e-7, η^v = 1e-6 (unreachable in fp32).", "",
          "| warm start | outcome | steps at the cap | steps reporting error above the target | mean reported density error |", "|---|---|---|---|---|"]
    for r in res["extreme"]:
        L.append(f"| {r['mode']} | {'failed: ' + r['failed']['reason'] if r['failed'] else 'finished'} | {100 * r['at_cap']:.0f} % | "
                 f"{100 * r['error_above_target']:.0f} % | {r['density_error_mean']:.2e} |")
    L += ["", "## 3. Violent initial velocities (tank 0.8 × 1 × 0.8 m filled to 0.5 m, d = 0.04 m)", "",
          "| σ [m/s] | warm start | outcome | lost | largest speed [m/s] | every record finite |", "|---|---|---|---|---|---|"]
    for r in res["violent"]:
        outcome = f"failed at step {r['failed']['step']}: {r['failed']['reason']}" if r["failed"] else "finished"
        speed = "–" if r["max_speed"] is None else f"{r['max_speed']:.1f}"
        L.append(f"| {r['sigma']:g} | {r['mode']} | {outcome} | {'–' if r['lost'] is None else r['lost']} | {speed} | {r['all_records_finite']} |")
    L += ["", "## 4. fp32 against fp64 (warm start off)", "",
          "Particle positions part (a chaotic, splashing flow amplifies rounding); the integral quantities are what to compare.", "",
          "| t [s] | median |Δx| [m] | 99th percentile [m] | max [m] | energy fp32 / fp64 [J/kg] | front fp32 / fp64 [m] | fluid fp32 / fp64 |",
          "|---|---|---|---|---|---|---|---|"]
    for r in res["drift"]:
        L.append(f"| {r['t']:g} | {r['median_m']:.2e} | {r['p99_m']:.2e} | {r['max_m']:.2e} | {r['energy_fp32']:.4f} / {r['energy_fp64']:.4f} | "
                 f"{r['front_fp32']:.3f} / {r['front_fp64']:.3f} | {r['fluid_fp32']} / {r['fluid_fp64']} |")
    (out / "stress.md").write_text("\n".join(L) + "\n")
    print("\n".join(L))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--preset", default="dam_break_small")
    ap.add_argument("--t-end", type=float, default=1.5)
    ap.add_argument("--dts", default="0.002,0.004,0.006,0.009,0.013,0.018")
    ap.add_argument("--title", default="")
    ap.add_argument("--out", default="benchmarks/results/stress")
    ap.add_argument("--report-only", action="store_true", help="rewrite stress.md from the stress.json in --out")
    a = ap.parse_args()
    if a.report_only:
        d = json.loads((Path(a.out) / "stress.json").read_text())
        return report(d, Path(a.out), a.title or f"{d['preset']} on {a.device}", d.get("command", ""))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    scene = PRESETS[a.preset]
    res = {"preset": a.preset, "t_end": a.t_end, "fluid": Simulation(JobSpec(scene=scene), device=a.device).initial_fluid}
    res["dt_sweep"], res["largest_dt"] = dt_sweep(scene, a.t_end, a.device, [float(x) for x in a.dts.split(",")])
    res["extreme"] = extreme_thresholds(scene, a.device, 0.15)
    res["violent"] = violent(a.device, 0.3)
    res["drift"] = precision_drift(scene, a.device, (0.05, 0.1, 0.25, 0.5, 1.0, a.t_end))
    res["total_s"] = time.perf_counter() - t0
    res["command"] = "python benchmarks/stress.py " + " ".join(sys.argv[1:])
    (out / "stress.json").write_text(json.dumps(res, indent=1))
    report(res, out, a.title or f"{a.preset} on {a.device}", "python benchmarks/stress.py " + " ".join(sys.argv[1:]))


if __name__ == "__main__":
    main()
