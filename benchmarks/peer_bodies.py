"""The bodies suite's released spheres and floating box in the lab and in SPlisHSPlasH 2.19 (its PBD rigid bodies,
Akinci 2012 boundary particles or volume maps) at the same spacing, time step and fluid (issue #31, item 4):

    python -m benchmarks.peer_bodies release_2000 [--peer lab|particles|volume-maps|all] [--pss-python PY]
    python -m benchmarks.peer_bodies float_500

Cases (the lab's own, benchmarks/suites.py BODIES, as the suite runs them): `release_2000`, `release_500`
(`release_*_d025`: a sphere of R = 0.1 m at the centre of a 0.5 × 0.6 × 0.5 m tank filled to 0.55 m, d = 0.025 m,
held for the 0.3 s settling phase, then released; the slope of its vertical velocity over 0.1 s and over the first
0.02 s against (ρs − ρ0) g / (ρs + ½ ρ0)), `float_500` (`float_500_d02`: a 0.2 × 0.1 × 0.15 m box of 500 kg/m³
declared at its draft in a 0.6 × 0.35 × 0.3 m tank filled to 0.2 m, d = 0.02 m, held 0.3 s, run to 2.8 s; its draft
over the last second against ½ H), and `tiny` (`release_500` at d = 0.05 m over 0.06 s, for the tests). Both
codes run Δt = 2 ms fixed, the cubic kernel, XSPH 0.01 (no boundary XSPH), no vorticity, density and divergence
thresholds 0.01 % and 0.1 %, 2 … 100 and 1 … 100 iterations; the lab its default (filtered) warm start, SPlisHSPlasH
its own.

SPlisHSPlasH's scene is the lab's, with its boundary where the lab's is: the lab's boundary particles stand half a
spacing behind its container's walls and (½ − shell_offset)·d inside a solid's surface (0.066 for a sphere, 0.025 for
a box), and SPlisHSPlasH puts its boundary on the surfaces it is given, so it is given the container grown by d/2 and
the body shrunk by (½ − shell_offset)·d (an icosphere, trimesh, 4 subdivisions; the unit box scaled), for boundary
particles and volume maps alike (SPlisHSPlasH's own scenes put the fluid one spacing from a volume map's surface too).
Its PBD body takes its mass from the mesh's volume and its `density`, which is scaled so that the mass is the lab's
ρs·V of the declared shape. Its fluid is the lab's initial particles exactly (a particle file, write_bgeo).
SPlisHSPlasH has no settling phase: the worker (benchmarks/peer_splishsplash_worker.py, `--body`, `--hold`) puts the
body back at rest at its initial pose after every step of the settling phase (the case's, or `--settle` seconds for
both codes) and places its boundary again. The figures are the suite's own (benchmarks/bodies.py release_figures,
draft_figures) from the same series: the body's vertical velocity at each step's start from the release on, the box's
centre height over the window, and the final fluid positions and pressures (SPlisHSPlasH's: its density solve's, the
worker's docstring says how). Beside them: the fluid's mean vertical force on the held body over the last 0.1 s of
the settling, F_y (SPlisHSPlasH's m (Δv/Δt + g), the velocity one step gave it from rest), over ρ0 g V of the declared
shape, and the figures against that buoyancy (against_held). Rows go to
benchmarks/results/peer/bodies-<case>[-settle<T>]-<commit>.jsonl, SPlisHSPlasH's body series to
…-<peer>.series.csv beside them; what they found: docs/scenes.md, "The same cases in SPlisHSPlasH 2.19".
"""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import numpy as np

from .bodies import G, draft_figures, release_figures
from .peer_splishsplash import PeerRows, parse, run_splishsplash
from .rows import RESULTS

SPLISHSPLASH_PYTHON = "/work/pssvenv/bin/python"
UNIT_BOX = "/work/pssvenv/bin/data/models/UnitBox.obj"
ICOSPHERE_SUBDIVISIONS = 4  # 2562 vertices: SPlisHSPlasH's regular sampling keeps them all (0.25 d apart at R = 4 d)
XSPH = 0.01  # the lab's default viscosity (its XSPH coefficient), given to both
PEERS = {"lab": None, "particles": 0, "volume-maps": 2}  # SPlisHSPlasH's boundaryHandlingMethod
TINY_HOLD, TINY_DENSITY, TINY_SPACING = 0.3, 500.0, 0.05  # [s], [kg/m³], [m]
SUITE_CASES = {"release_2000": "release_2000_d025", "release_500": "release_500_d025", "float_500": "float_500_d02"}


def case_spec(case: str) -> dict:
    """The lab's spec of `case` (the suite's case's scene, params and settings; `tiny`: `release_500` at d = 0.05 m,
    R = 2 d, 1 k fluid particles, held 0.3 s and measured over 0.06 s, for the tests)."""
    from .suites import BODIES, released

    if case == "tiny":
        spec = next(c for c in BODIES if c.name == "release_500_d025").at("paper")
        spec["scene"] = released(TINY_DENSITY, TINY_SPACING) | {"settle_time": TINY_HOLD}
        spec["settings"] |= {"span": 0.06, "early": 0.02}
        return spec
    return next(c for c in BODIES if c.name == SUITE_CASES[case]).at("paper")


def lab_simulation(spec: dict):
    from solver import Simulation

    from .measures import job

    return Simulation(job(spec), device="cpu")


def the_body(spec: dict) -> dict:
    return spec["scene"]["solids"][0]


def shell_depth(solid: dict, d: float) -> float:
    """How far inside its surface the lab puts the solid's boundary particles: (½ − shell_offset)·d."""
    from solver.scene_file import SolidSpec

    return (0.5 - SolidSpec.model_validate(solid).offset()) * d


def nominal_volume(shape: dict) -> float:
    if shape["type"] == "sphere":
        return 4.0 / 3.0 * math.pi * shape["radius"] ** 3
    return float(np.prod(np.asarray(shape["hi"]) - np.asarray(shape["lo"])))


def write_bgeo(x: np.ndarray, path: Path) -> Path:
    """The points `x` as a version-5 BGEO file, as partio reads it (SPlisHSPlasH's `FluidModels` particle files):
    big-endian, a header of counts (no primitives, groups or attributes), then x, y, z, w = 1 per point. SPlisHSPlasH's
    fluid blocks hold at least 2 particles per axis, so they cannot make the lab's fluid exactly."""
    import struct

    head = b"BgeoV" + struct.pack(">9i", 5, len(x), 0, 0, 0, 0, 0, 0, 0)
    rows = np.concatenate([np.asarray(x, np.float64), np.ones((len(x), 1))], axis=1).astype(">f4")
    path.write_bytes(head + rows.tobytes() + b"\x00\xff")
    return path


def body_mesh(solid: dict, depth: float, work: Path) -> tuple[dict, float]:
    """SPlisHSPlasH's rigid body for the lab's solid, its surface moved `depth` inwards (the geometry file,
    translation, scale), and the mesh's volume."""
    import trimesh

    shape = solid["shape"]
    if shape["type"] == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=ICOSPHERE_SUBDIVISIONS, radius=shape["radius"] - depth)
        path = work / "sphere.obj"
        mesh.export(str(path))
        return {"geometryFile": str(path), "translation": list(shape["center"]), "scale": [1.0, 1.0, 1.0]}, float(mesh.volume)
    lo, hi = np.asarray(shape["lo"], float), np.asarray(shape["hi"], float)
    size = hi - lo - 2.0 * depth
    return {"geometryFile": UNIT_BOX, "translation": list(0.5 * (lo + hi)), "scale": list(size)}, float(np.prod(size))


def splishsplash_scene(spec: dict, fluid_x: np.ndarray, method: int, work: Path) -> tuple[dict, float]:
    """SPlisHSPlasH's scene of the lab's `spec` (boundaryHandlingMethod `method`) with the fluid `fluid_x`, and the
    density given to its body. Its surfaces where the lab's boundary particles stand (the container grown by d/2, the
    body shrunk by its shell depth) for either method: SPlisHSPlasH puts its fluid blocks' first particles one spacing
    from its walls for volume maps too (given the declared surfaces, the lab's fluid, half a spacing from them, throws
    a volume map's box out of the tank at 15 m/s in the first step)."""
    scene, params = spec["scene"], spec["params"]
    d = scene["spacing"]
    tank_lo, tank_hi = np.asarray(scene["container"]["lo"], float), np.asarray(scene["container"]["hi"], float)
    solid = the_body(spec)
    geometry, mesh_volume = body_mesh(solid, shell_depth(solid, d), work)
    density = solid["body"]["density"] * nominal_volume(solid["shape"]) / mesh_volume
    still = {"rotationAxis": [1, 0, 0], "rotationAngle": 0, "mapThickness": 0.0, "samplingMode": 1, "friction": 0.0, "restitution": 0.6}
    container = dict(still, geometryFile=UNIT_BOX, translation=list(0.5 * (tank_lo + tank_hi)), scale=list(tank_hi - tank_lo + d),
                     isDynamic=False, isWall=True, mapInvert=True,
                     mapResolution=[int(min(40, max(10, round(s / (2 * d))))) for s in tank_hi - tank_lo])
    body = dict(still, **geometry, isDynamic=True, density=density, isWall=False, mapInvert=False, mapResolution=[24, 24, 24])
    return {
        "Configuration": {
            "timeStepSize": params["dt"], "particleRadius": 0.5 * d, "simulationMethod": 4, "gravitation": [0.0, -G, 0.0],
            "cflMethod": 0, "boundaryHandlingMethod": method, "enableZSort": False, "numberOfStepsPerRenderUpdate": 1,
            "kernel": 0, "gradKernel": 0,
            "DFSPH": {"minIterations": 2, "maxIterations": 100, "maxError": 0.01, "maxIterationsV": 100, "maxErrorV": 0.1,
                      "enableDivergenceSolver": True},
        },
        "Materials": [{"id": "Fluid", "density0": 1000.0, "viscosityMethod": 0, "vorticityMethod": 0,
                       "XSPH": {"xsph": XSPH, "xsphBoundary": 0.0}}],
        "RigidBodies": [container, body],
        "FluidModels": [{"particleFile": str(write_bgeo(fluid_x, work / "fluid.bgeo")), "translation": [0.0, 0.0, 0.0],
                         "scale": [1.0, 1.0, 1.0]}],
    }, density


def held_buoyancy(v: np.ndarray, times: np.ndarray, hold: float, mass: float, dt: float, volume: float) -> float:
    """The fluid's mean vertical force on the held body over the hold's last 0.1 s, over ρ0 g V: F_y = m (v/Δt + g),
    v the velocity one step gave it from rest."""
    last = (times > hold - 0.1 + 1e-9) & (times < hold + 1e-9)
    return float(np.mean(mass * (v[last, 1] / dt + G)) / (1000.0 * G * volume))


def splishsplash_figures(case: str, spec: dict, method: int, python: str) -> tuple[list, np.ndarray]:
    """SPlisHSPlasH's run of the case: the suite's figures from it, and its body's series (per step: the time at its
    end, the centre's height and vertical velocity, before a hold put them back)."""
    settings, scene = spec["settings"], spec["scene"]
    solid = the_body(spec)
    hold, dt = scene["settle_time"], spec["params"]["dt"]
    t_end = hold + settings["span"] if case.startswith(("release", "tiny")) else settings["t_end"]
    steps = int(round(t_end / dt))
    fluid_x = lab_simulation(spec).snapshot()["x"].astype(np.float64)
    with tempfile.TemporaryDirectory(prefix="peer-bodies-") as tmp:
        data, density = splishsplash_scene(spec, fluid_x, method, Path(tmp))
        t0 = time.perf_counter()
        _, z = run_splishsplash(python, data, steps, steps, body=1, hold=hold, threads=1)
        wall = time.perf_counter() - t0
    times, v, x = np.asarray(z["time"]), np.asarray(z["body_v"]), np.asarray(z["body_x"])
    mass, volume = float(z["body_mass"]), nominal_volume(solid["shape"])
    held = int(np.sum(times < hold + 1e-9))  # steps whose velocity was put back
    series = np.stack([times, x[:, 1], v[:, 1]], axis=1)
    out = [("fluid_particles", len(fluid_x), "", ""), ("body_mass", mass, "kg", ""), ("body_mass_over_nominal", mass / (solid["body"]["density"] * volume), "", ""),
           ("held_buoyancy_over_nominal", held_buoyancy(v, times, hold, mass, dt, volume), "", ""),
           ("density_iterations_mean", float(np.mean(z["density"][held:])), "", ""),
           ("divergence_iterations_mean", float(np.mean(z["divergence"][held:])), "", ""), ("wall_s", wall, "s", "lower")]
    if case.startswith(("release", "tiny")):
        n = int(round(settings["span"] / dt))
        vy = np.concatenate([[0.0], v[held:held + n - 1, 1]])  # at each step's start from the release: at rest, then after each step
        t = hold + dt * np.arange(len(vy))
        return out + release_figures(t, vy, dt, solid["body"]["density"], 1000.0, settings.get("early", 0.02)), series
    window = times > t_end - settings["window"] - 1e-9
    return out + draft_figures(spec, solid["name"], x[window, 1], np.full(window.sum(), len(fluid_x)), np.asarray(z["x_final"], np.float64),
                               np.asarray(z["p_final"], np.float64), 1000.0), series


def against_held(case: str, spec: dict, figures: list) -> list:
    """The figures against what the code's own boundary reads on the held body, k = F_held / (ρ0 g V) (its buoyancy's
    share of the declared shape's; the box's at its declared draft): the released sphere's acceleration against
    (ρs − k ρ0) g / (ρs + ½ ρ0), the box's draft against T0 / k (k ρ0 g V_sub = m g)."""
    got = {name: value for name, value, *_ in figures}
    rho_s = the_body(spec)["body"]["density"]
    if case.startswith(("release", "tiny")):
        k = got["held_buoyancy_over_nominal"]
        expected = (rho_s - k * 1000.0) * (-G) / (rho_s + 500.0)
        return [("acceleration_expected_with_held_buoyancy", expected, "m/s²", ""),
                ("acceleration_error_against_held_buoyancy", got["acceleration"] / expected - 1.0, "", "lower")]
    k = got["held_buoyancy_over_nominal"] / (rho_s / 1000.0)  # the held box is at its declared draft ρs/ρ0 · H
    return [("held_buoyancy_over_submerged", k, "", ""), ("draft_over_height_expected_with_held_buoyancy", rho_s / 1000.0 / k, "", "")]


def lab_figures(case: str, spec: dict) -> list:
    """The lab's run of the case, its figures as the suite's measure takes them (released_sphere, floating_draft) from
    the same records, and the force on the held body as SPlisHSPlasH's is read."""
    from .measures import run_until

    settings, scene = spec["settings"], spec["scene"]
    solid = the_body(spec)
    name, hold = solid["name"], scene["settle_time"]
    release = case.startswith(("release", "tiny"))
    t0 = time.perf_counter()
    sim = lab_simulation(spec)
    fluid = sim.snapshot()["x"].shape[0]
    recs = run_until(sim, hold + settings["span"] + 1e-9 if release else settings["t_end"])
    wall = time.perf_counter() - t0
    held = [r for r in recs if hold - 0.1 + 1e-9 < r.time < hold + 1e-9]
    volume = nominal_volume(solid["shape"])
    out = [("fluid_particles", fluid, "", ""),
           ("held_buoyancy_over_nominal", float(np.mean([r.forces[name][1] for r in held])) / (sim.rho0 * G * volume), "", ""),
           ("density_iterations_mean", float(np.mean([r.density_iterations for r in recs if r.time > hold + 1e-9])), "", ""),
           ("divergence_iterations_mean", float(np.mean([r.divergence_iterations for r in recs if r.time > hold + 1e-9])), "", ""),
           ("wall_s", wall, "s", "lower")]
    if release:
        after = [r for r in recs if r.time > hold + 1e-9]
        t = np.array([r.time - r.dt for r in after])  # the pose is the step's start
        v = np.array([r.bodies[name]["v"][1] for r in after])
        return out + release_figures(t, v, after[0].dt, solid["body"]["density"], sim.rho0, settings.get("early", 0.02))
    window = [r for r in recs if r.time > settings["t_end"] - settings["window"]]
    snapshot = sim.snapshot()
    return out + draft_figures(spec, name, np.array([r.bodies[name]["x"][1] for r in window]), np.array([r.fluid for r in window]),
                               snapshot["x"], snapshot["p"], sim.rho0)


KEYS = {"release": ["acceleration", "acceleration_expected", "acceleration_error", "acceleration_early", "acceleration_early_error",
                    "added_mass_coefficient_early", "added_mass_coefficient_implied", "speed_at_span_end", "held_buoyancy_over_nominal",
                    "acceleration_expected_with_held_buoyancy", "acceleration_error_against_held_buoyancy", "density_iterations_mean"],
        "float": ["draft_over_height", "draft_over_height_expected", "draft_error", "draft_over_height_from_volume",
                  "draft_over_height_from_top_layer", "heave_std_over_height", "held_buoyancy_over_submerged",
                  "draft_over_height_expected_with_held_buoyancy", "density_iterations_mean"]}


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m benchmarks.peer_bodies", description=__doc__.split("\n\n")[0])
    ap.add_argument("case", choices=[*SUITE_CASES, "tiny"])
    ap.add_argument("--peer", choices=[*PEERS, "all"], default="all")
    ap.add_argument("--pss-python", default=SPLISHSPLASH_PYTHON, help="the Python that has pysplishsplash 2.19")
    ap.add_argument("--settle", type=float, default=None, help="the settling phase (the body held) [s], both codes (default: the case's)")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = parse(ap, argv)
    spec = case_spec(args.case)
    if args.settle is not None:
        spec["scene"]["settle_time"] = args.settle
        if "t_end" in spec["settings"]:  # the floating box: the same time after the settling
            spec["settings"]["t_end"] += args.settle - case_spec(args.case)["scene"]["settle_time"]
    peers = list(PEERS) if args.peer == "all" else [args.peer]
    name = f"bodies-{args.case}" + (f"-settle{args.settle:g}" if args.settle is not None else "")  # one file per setting
    rows = PeerRows("peer_bodies", name, f"d={spec['scene']['spacing']:g}")
    found = {}
    series = {}
    for peer in peers:
        if peer == "lab":
            figures = lab_figures(args.case, spec)
        else:
            figures, series[peer] = splishsplash_figures(args.case, spec, PEERS[peer], args.pss_python)
        figures += against_held(args.case, spec, figures)
        found[peer] = {name: value for name, value, *_ in figures}
        for name, value, unit, _ in figures:
            rows.add(f"peer.bodies.{args.case}.{peer}.{name}", float(value), unit or "1")
    keys = KEYS["float" if args.case.startswith("float") else "release"]
    table = [f"| {args.case} | " + " | ".join(peers) + " |", "|---|" + "---|" * len(peers)]
    table += [f"| {k} | " + " | ".join(f"{found[p][k]:.4g}" if k in found[p] else "—" for p in peers) + " |" for k in keys]
    if args.no_write:
        print("\n".join(table))
        return 0
    for peer, rows_of in series.items():
        np.savetxt(RESULTS / "peer" / f"{rows.run}-{peer}.series.csv", rows_of, fmt="%.6g", delimiter=",", header="time,y,vy", comments="")
    return rows.write(table)


if __name__ == "__main__":
    import sys

    sys.exit(main())
