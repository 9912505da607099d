"""A dam break against an obstacle, in the lab and in SPlisHSPlasH, at the same particle radius and time step
(issue #28, part 3): the fluid's front, the mean and peak horizontal force and the mean vertical force on the obstacle,
side by side.

    python -m benchmarks.peer_obstacle column --radius 0.03 --dt 0.001 --time 1.0
    python -m benchmarks.peer_obstacle dragon --radius 0.04 --dt 0.001 --time 1.0 --peer lab
    python -m benchmarks.peer_obstacle column --peer splishsplash --boundary volume-maps

Cases (`--case` names; their geometry is SPlisHSPlasH's scene files', data/Scenes/ of SPlisHSPlasH 2.19):

- `column`: Obstacle.json. A 2.5 × 4 × 1 m tank (x ∈ [−1.75, 0.75]), a 0.2 × 2 × 0.85 m box standing on the floor
  against the far side wall (z ∈ [−0.35, 0.5]; the fluid passes it through the 0.15 m gap at z < −0.35), and
  a 0.5 × 1.5 × 0.96 m fluid block 5 cm in front of it, 5 cm above the floor.
- `dragon`: DamBreakModelDragons.json with one obstacle, at the first dragon's place (x = 1.5, z = −0.75, on the
  floor) in the 6 × 4 × 3 m tank, hit by a 1 × 2 × 1 m block. By default the obstacle is an icosphere written by
  trimesh (subdivisions 3, R = 0.3 m: about the dragon's volume, 0.109 m³), standing on the floor; `--mesh FILE`
  takes a mesh file instead (placed as the dragon is: translated by (1.5, 0, −0.75)), run with `repair: warn` (the
  dragon's OBJ has 16 edges with four faces, which SPlisHSPlasH also runs with).

Each peer runs the same scene: SPlisHSPlasH (`--peer splishsplash`; DFSPH, fixed Δt, the cubic kernel, Akinci
boundary particles or, with `--boundary volume-maps`, volume maps) in a subprocess with its own Python
(`--splishsplash-python`, benchmarks/peer_splishsplash_worker.py), and the lab (`--peer lab`) through its Python API
(`solver.Simulation`, the CPU). Both run without vorticity and with XSPH c = 0.01 (the lab's only viscosity; in
SPlisHSPlasH `XSPH.xsph`, no boundary XSPH), the same density and divergence thresholds (`--density-error`,
`--divergence-error`, in SPlisHSPlasH's percent of ρ0), 2 … 100 density and 1 … 100 divergence iterations. The lab
keeps its default warm start; `--lab-set k=v` sets anything else of its job (`params.warm_start=splishsplash`).

Particle counts: SPlisHSPlasH fills a block of size L with round(L/d) − 1 particles per axis, at start + d·(i+1);
the lab fills whole lattice cells, its lattice at the container's corner + (i + ½)·d. The lab's block is therefore
set to the n cells (per axis) nearest SPlisHSPlasH's particles: the same count, each axis shifted by less than d/2
(the initial centroids are printed and recorded). When SPlisHSPlasH ran, its count is checked against the lab's.

The front is the largest x of the fluid (the flow runs along +x), computed here from the particles of every step
in both codes (the lab's own `front_x` starts from 0, so it reads 0 while all fluid is at x < 0, as in `column`),
and its 99th percentile (less sensitive to a lone droplet). The force is the fluid's pressure force on the
obstacle per step, both solvers' terms together: the lab's `force_obstacle_*`; SPlisHSPlasH's is rebuilt from the
step's state with its own formula (the worker's docstring says why and how; `--momentum` checks it each step against
the fluid's momentum balance). The impact window starts at the first step whose F_x exceeds `--impact-force`
(default 1 % of the fluid's weight) and lasts `--window` seconds (default: to the end of the run); over it: mean
and peak F_x, the peak of F_x averaged over `--smooth` seconds, mean F_y and F_z. At `--front-times` (default: the
case's): the front, and the fluid particles beyond the container's nominal walls and inside the obstacle's nominal
shape, and those behind the code's own boundary particles (leaked through them; the lab's sit half a spacing
behind its walls, so fluid between its walls and its particles is beyond the walls but has not leaked). Where each
code's boundary particles lie (median distance behind the nominal surfaces, median spacing) is recorded too.
`--lab-placement surface` runs the lab (peer `lab-surface`) with its boundary particles where SPlisHSPlasH's are.

Each peer's run writes `benchmarks/results/peer/<case>-r<radius>-<peer>.jsonl` (one row per metric:
`peer.<case>.<peer>.<metric>`, value, unit, the command, commit, date, machine; `--out` elsewhere), `.series.csv`
(per step: time, front, force) and `.scene.json` (the scene file or job it ran); the table then puts every peer of
the case at that radius found there side by side, in `name.metric value` lines and as markdown.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shlex
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results" / "peer"
WORKER = Path(__file__).resolve().parent / "peer_splishsplash_worker.py"
SPLISHSPLASH_PYTHON = "/work/pssvenv/bin/python"
SPLISHSPLASH_DATA = Path("/work/pssvenv/bin/data")
SPLISHSPLASH_ENV = {"LD_PRELOAD": "/lib/x86_64-linux-gnu/libGLdispatch.so.0", "OMP_NUM_THREADS": "2"}
RHO0, G = 1000.0, 9.81
XSPH = 0.01  # the lab's default viscosity (XSPH coefficient), given to both


@dataclass(frozen=True)
class Case:
    """One scene, in SPlisHSPlasH's terms: boxes as a centre and a size (the UnitBox scaled), the fluid block as
    start, end, translation and scale."""

    name: str
    container_center: tuple
    container_size: tuple
    fluid_start: tuple
    fluid_end: tuple
    fluid_translation: tuple
    fluid_scale: tuple
    obstacle_box: tuple | None = None  # (centre, size) of a box obstacle
    sphere: tuple | None = None  # (centre, radius, subdivisions) of an icosphere obstacle, written by trimesh
    mesh_translation: tuple = (0.0, 0.0, 0.0)  # where --mesh FILE goes
    container_map: tuple = (25, 40, 20)  # volume-map resolutions (SPlisHSPlasH's scene files')
    obstacle_map: tuple = (20, 20, 20)
    radius: float = 0.03
    dt: float = 0.001
    time: float = 1.0
    front_times: tuple = (0.25, 0.5, 0.75, 1.0)  # [s]: the front and the particle counts

    def container(self) -> tuple[np.ndarray, np.ndarray]:
        c, s = np.asarray(self.container_center, float), np.asarray(self.container_size, float)
        return c - s / 2, c + s / 2


CASES = {
    "column": Case("column", container_center=(-0.5, 2.0, 0.0), container_size=(2.5, 4.0, 1.0),
                   fluid_start=(-1.7, 0.0, -0.48), fluid_end=(-1.2, 1.5, 0.48), fluid_translation=(0.0, 0.05, 0.0),
                   fluid_scale=(1.0, 1.0, 1.0), obstacle_box=((-1.05, 1.0, 0.075), (0.2, 2.0, 0.85)),
                   container_map=(25, 40, 20), obstacle_map=(20, 20, 20), radius=0.03, dt=0.001, time=1.0,
                   front_times=(0.2, 0.3, 0.4, 0.5, 1.0)),
    "dragon": Case("dragon", container_center=(0.0, 2.0, 0.0), container_size=(6.0, 4.0, 3.0),
                   fluid_start=(-0.5, 0.0, -0.5), fluid_end=(0.5, 1.0, 0.5), fluid_translation=(-2.45, 0.0, 0.0),
                   fluid_scale=(1.0, 2.0, 1.0), sphere=((1.5, 0.3, -0.75), 0.3, 3), mesh_translation=(1.5, 0.0, -0.75),
                   container_map=(40, 30, 20), obstacle_map=(20, 20, 20), radius=0.04, dt=0.001, time=2.0,
                   front_times=(0.25, 0.5, 0.75, 1.0, 1.5, 2.0)),
}
PEERS = ("lab", "lab-surface", "splishsplash-particles", "splishsplash-volume-maps")


# ------------------------------------------------------------------------------------------- the fluid block
def splishsplash_block(case: Case, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(counts per axis, first particle's position) of SPlisHSPlasH's fluid block (SimulatorBase::createFluidBlocks,
    denseMode 0: round(diff / d) − 1 particles per axis at minX + d·(i + 1), in single precision)."""
    f = np.float32
    d = f(2.0) * f(radius)
    lo = np.asarray(case.fluid_scale, f) * np.asarray(case.fluid_start, f) + np.asarray(case.fluid_translation, f)
    hi = np.asarray(case.fluid_scale, f) * np.asarray(case.fluid_end, f) + np.asarray(case.fluid_translation, f)
    q = (hi - lo) / d
    counts = (np.floor(np.abs(q) + f(0.5)) * np.sign(q)).astype(int) - 1  # C's round: half away from zero
    return counts, (lo + d).astype(np.float64)


def lab_block(case: Case, radius: float, container_lo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The lab's fluid block (lo, hi): the whole lattice cells, counted from `container_lo`, nearest SPlisHSPlasH's
    particles, as many per axis as SPlisHSPlasH has."""
    d = 2.0 * radius
    counts, first = splishsplash_block(case, radius)
    i0 = np.round((first - container_lo) / d - 0.5)
    lo = container_lo + i0 * d
    return lo, lo + counts * d


# ------------------------------------------------------------------------------------------- the obstacle
def write_sphere(case: Case, path: Path, lift: float = 0.0) -> Path:
    """The icosphere obstacle as an OBJ at its place (trimesh), lowered so that its lowest vertex touches the floor
    (raised by `lift`)."""
    import trimesh

    center, r, sub = case.sphere
    m = trimesh.creation.icosphere(subdivisions=sub, radius=r)
    m.apply_translation(np.asarray(center, float) - np.array([0.0, r + m.vertices[:, 1].min() - lift, 0.0]))
    m.export(str(path))
    return path


def write_mesh(case: Case, mesh: str, path: Path, lift: float = 0.0) -> Path:
    import trimesh

    m = trimesh.load(mesh, force="mesh")
    m.apply_translation(np.asarray(case.mesh_translation, float) + np.array([0.0, lift, 0.0]))
    m.export(str(path))
    return path


def lab_obstacle(case: Case, mesh_path: Path | None) -> dict:
    if case.obstacle_box is not None and mesh_path is None:
        c, s = np.asarray(case.obstacle_box[0], float), np.asarray(case.obstacle_box[1], float)
        return {"type": "box", "lo": list(c - s / 2), "hi": list(c + s / 2)}
    # a shipped mesh may have defects SPlisHSPlasH runs with (the dragon: 16 edges with four faces): the lab runs it too, warning
    return {"type": "mesh", "path": str(mesh_path), "repair": "warn"}


SURFACE_SHELL_OFFSET = 0.49  # `lab-surface`: the obstacle's particles 0.01 d inside its surface (the field's bound is < 0.5)


def lab_spec(case: Case, radius: float, dt: float, duration: float, density_error: float, divergence_error: float,
             mesh_path: Path | None = None, lab_set: list[str] = (), placement: str = "nominal") -> dict:
    """The lab's job: the container box, the obstacle as a measured solid, the fluid block of SPlisHSPlasH's count.

    `placement` "nominal": SPlisHSPlasH's surfaces, the lab's boundary particles where the lab puts them (half a
    spacing behind the container's walls, (½ − 0.025)·d inside a box, (½ − 0.066)·d inside a mesh). "surface": the
    boundary particles where SPlisHSPlasH's lie, on those surfaces: the container shrunk by d/2 on every side (its
    particles then sit on SPlisHSPlasH's walls), the obstacle's `shell_offset` 0.49, a box obstacle clipped to the
    shrunk container, a mesh obstacle (`mesh_path` is then the one to use) raised by d/2 off the shrunk floor's."""
    d = 2.0 * radius
    lo, hi = case.container()
    solid = {"name": "obstacle", "shape": lab_obstacle(case, mesh_path), "measure": True}
    if placement == "surface":
        lo, hi = lo + d / 2, hi - d / 2
        solid["shell_offset"] = SURFACE_SHELL_OFFSET
        if solid["shape"]["type"] == "box":
            solid["shape"]["lo"] = list(np.maximum(solid["shape"]["lo"], lo))
            solid["shape"]["hi"] = list(np.minimum(solid["shape"]["hi"], hi))
    flo, fhi = lab_block(case, radius, lo)
    spec = {
        "scene": {"kind": "custom", "spacing": d,
                  "container": {"type": "box", "lo": list(lo), "hi": list(hi)},
                  "fluids": [{"name": "water", "shape": {"type": "box", "lo": list(flo), "hi": list(fhi)}}],
                  "solids": [solid],
                  "track_front": True},
        "physics": {"rest_density": RHO0, "gravity": [0.0, -G, 0.0], "viscosity": XSPH},
        "params": {"dt": dt, "density_threshold": density_error / 100.0, "divergence_threshold": divergence_error / 100.0,
                   "min_density_iterations": 2, "max_density_iterations": 100, "min_divergence_iterations": 1,
                   "max_divergence_iterations": 100, "adaptive_dt": False},
        "steps": int(round(duration / dt)),
    }
    for item in lab_set:
        key, _, raw = item.partition("=")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        node = spec
        *path, last = key.split(".")
        for k in path:
            node = node.setdefault(k, {})
        node[last] = value
    return spec


def splishsplash_scene(case: Case, radius: float, dt: float, duration: float, boundary: str, density_error: float,
                       divergence_error: float, mesh_path: Path | None = None) -> dict:
    """SPlisHSPlasH's scene file: fixed Δt (no CFL), DFSPH, Akinci boundary particles (0) or volume maps (2)."""
    unit_box = str(SPLISHSPLASH_DATA / "models" / "UnitBox.obj")
    body = {"rotationAxis": [1, 0, 0], "rotationAngle": 0, "isDynamic": False, "mapThickness": 0.0, "samplingMode": 1}
    container = dict(body, geometryFile=unit_box, translation=list(case.container_center), scale=list(case.container_size),
                     isWall=True, mapInvert=True, mapResolution=list(case.container_map))
    if case.obstacle_box is not None and mesh_path is None:
        obstacle = dict(body, geometryFile=unit_box, translation=list(case.obstacle_box[0]), scale=list(case.obstacle_box[1]))
    else:
        obstacle = dict(body, geometryFile=str(mesh_path), translation=[0.0, 0.0, 0.0], scale=[1.0, 1.0, 1.0])
    obstacle.update(isWall=False, mapInvert=False, mapResolution=list(case.obstacle_map))
    return {
        "Configuration": {
            "timeStepSize": dt, "stopAt": duration, "particleRadius": radius, "simulationMethod": 4,
            "gravitation": [0.0, -G, 0.0], "cflMethod": 0, "boundaryHandlingMethod": 0 if boundary == "particles" else 2,
            "enableZSort": False, "numberOfStepsPerRenderUpdate": 1, "kernel": 0, "gradKernel": 0,
            "DFSPH": {"minIterations": 2, "maxIterations": 100, "maxError": density_error, "maxIterationsV": 100,
                      "maxErrorV": divergence_error, "enableDivergenceSolver": True},
        },
        "Materials": [{"id": "Fluid", "density0": RHO0, "viscosityMethod": 0, "vorticityMethod": 0,
                       "XSPH": {"xsph": XSPH, "xsphBoundary": 0.0}}],
        "RigidBodies": [container, obstacle],
        "FluidBlocks": [{"denseMode": 0, "start": list(case.fluid_start), "end": list(case.fluid_end),
                         "translation": list(case.fluid_translation), "scale": list(case.fluid_scale)}],
    }


# ------------------------------------------------------------------------------------------- one run's series
@dataclass
class Series:
    peer: str
    time: np.ndarray
    front: np.ndarray
    front_p99: np.ndarray
    force: np.ndarray  # (n, 3) [N]
    snapshots: dict  # step -> positions (n, 3)
    meta: dict = field(default_factory=dict)


def sample_steps(times: list[float], dt: float) -> list[int]:
    return sorted({max(1, int(round(t / dt))) for t in times})


def run_splishsplash(case: Case, args, work: Path, mesh_path: Path | None) -> Series:
    steps = int(round(args.time / args.dt))
    scene = splishsplash_scene(case, args.radius, args.dt, args.time, args.boundary, args.density_error,
                               args.divergence_error, mesh_path)
    scene_path = work / f"{case.name}-splishsplash.json"
    scene_path.write_text(json.dumps(scene, indent=1))
    out = work / "splishsplash.npz"
    snaps = sample_steps(args.front_times, args.dt)
    cmd = [args.splishsplash_python, str(WORKER), str(scene_path), str(out), "--obstacle", "1", "--steps", str(steps),
           "--snapshot-steps", ",".join(map(str, snaps)), "--output-dir", str(work / "splash")]
    if args.momentum:
        cmd.append("--momentum")
    env = dict(os.environ, **SPLISHSPLASH_ENV)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=args.timeout)
    wall = time.perf_counter() - t0
    if proc.returncode != 0 or not out.exists():
        sys.stderr.write(proc.stdout[-4000:] + proc.stderr[-4000:])
        raise SystemExit(f"SPlisHSPlasH failed (exit {proc.returncode})")
    d = np.load(out)
    force = d["f_density"] + d["f_divergence"]
    meta = {"fluid_particles": int(d["fluid_particles"]), "boundary_particles_container": int(d["boundary_particles"][0]),
            "boundary_particles_obstacle": int(d["boundary_particles"][1]), "wall_s": wall,
            "density_iterations_mean": float(d["it_density"].mean()), "divergence_iterations_mean": float(d["it_divergence"].mean()),
            "initial_centroid": [float(v) for v in d["x_initial"].mean(0)], "splishsplash": str(d["version"]),
            "boundary": args.boundary, "fx_divergence_share": _share(d["f_divergence"][:, 0], force[:, 0]),
            "scene_file": scene, "obstacle_bounds": d["boundary_bounds"][1].tolist() if "boundary_bounds" in d else None,
            "obstacle_points": d["obstacle_points"] if "obstacle_points" in d else None,
            "container_points": d["container_points"] if "container_points" in d else None,
            "x_initial": d["x_initial"], "rho_initial": d["rho_initial"] if "rho_initial" in d else None}
    if args.momentum:
        n, m = meta["fluid_particles"], float(d["mass"])
        weight = np.array([0.0, -G * m * n, 0.0])
        resid = d["f_all"] - (weight - d["momentum"])
        meta["momentum_residual_max_n"] = float(np.abs(resid).max())
        meta["momentum_residual_rms_n"] = float(np.sqrt((resid**2).mean()))
    counts, _ = splishsplash_block(case, args.radius)
    if int(np.prod(counts)) != meta["fluid_particles"]:
        raise SystemExit(f"SPlisHSPlasH made {meta['fluid_particles']} fluid particles, predicted {counts.tolist()}")
    snapshots = {s: d[f"x_{s}"] for s in snaps if f"x_{s}" in d}
    return Series(f"splishsplash-{args.boundary}", d["time"], d["front"], d["front_p99"], force, snapshots, meta)


def _share(part: np.ndarray, total: np.ndarray) -> float:
    s = float(np.abs(total).sum())
    return float(np.abs(part).sum()) / s if s > 0 else 0.0


def run_lab(case: Case, args, mesh_path: Path | None, progress: bool = True) -> Series:
    """The lab half: the job of `lab_spec`, stepped through `solver.Simulation` (on the CPU by default)."""
    import warp as wp

    from solver import JobSpec, Simulation

    wp.config.quiet = True
    spec = JobSpec.model_validate(lab_spec(case, args.radius, args.dt, args.time, args.density_error,
                                           args.divergence_error, mesh_path, args.lab_set, args.lab_placement))
    t0 = time.perf_counter()
    sim = Simulation(spec, device=args.device)
    counts, _ = splishsplash_block(case, args.radius)
    if len(sim.setup.fluid) != int(np.prod(counts)):
        raise SystemExit(f"the lab's block holds {len(sim.setup.fluid)} particles, SPlisHSPlasH's {int(np.prod(counts))}")
    snaps = set(sample_steps(args.front_times, args.dt))
    n = spec.n_steps()
    t, front, p99, force, lost, it_d, it_v, err = [], [], [], [], [], [], [], []
    snapshots = {}
    for k in range(1, n + 1):
        rec = sim.step()
        x = sim.snapshot()["x"]
        t.append(rec.time)
        front.append(float(x[:, 0].max()))
        p99.append(float(np.quantile(x[:, 0], 0.99)))
        force.append(rec.forces["obstacle"])
        lost.append(rec.lost)
        it_d.append(rec.density_iterations)
        it_v.append(rec.divergence_iterations)
        err.append(rec.density_error)
        if k == 1:  # the densities the first step computed, at the initial positions
            first = sim.snapshot()
            x_initial, rho_initial = first["x"].copy(), first["rho"].copy()
        if k in snaps:
            snapshots[k] = x.copy()
        if progress and k % max(1, n // 10) == 0:
            print(f"lab: step {k}/{n}, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    solids = sim.setup.solids
    meta = {"fluid_particles": len(sim.setup.fluid), "boundary_particles_container": len(solids[0].points),
            "boundary_particles_obstacle": len(solids[1].points), "wall_s": time.perf_counter() - t0,
            "density_iterations_mean": float(np.mean(it_d)), "divergence_iterations_mean": float(np.mean(it_v)),
            "density_error_mean": float(np.mean(err)),
            "initial_centroid": [float(v) for v in np.asarray(sim.setup.fluid).mean(0)], "lost_final": int(lost[-1]),
            "obstacle_bounds": [solids[1].points.min(0).tolist(), solids[1].points.max(0).tolist()],
            "warm_start": spec.params.warm_start, "spec": spec.model_dump(mode="json"), "placement": args.lab_placement,
            "obstacle_points": solids[1].points, "container_points": solids[0].points,
            "x_initial": x_initial, "rho_initial": rho_initial}
    peer = "lab" if args.lab_placement == "nominal" else f"lab-{args.lab_placement}"
    return Series(peer, np.asarray(t), np.asarray(front), np.asarray(p99), np.asarray(force), snapshots, meta)


# ------------------------------------------------------------------------------------------- the figures
def obstacle_shape(case: Case, mesh_path: Path | None):
    """The obstacle's nominal shape, as the lab tests insideness (`inside_distance`)."""
    from solver.scene_file import SolidSpec

    return SolidSpec(name="obstacle", shape=lab_obstacle(case, mesh_path)).shape.shape()


def metrics(case: Case, s: Series, args, mesh_path: Path | None) -> dict[str, tuple[float, str]]:
    """The figures of one run: name -> (value, unit)."""
    d = 2.0 * args.radius
    m = RHO0 * d**3
    weight = s.meta["fluid_particles"] * m * G
    onset_force = args.impact_force if args.impact_force is not None else 0.01 * weight
    fx = s.force[:, 0]
    above = np.nonzero(fx > onset_force)[0]
    out: dict[str, tuple[float, str]] = {
        "fluid_particles": (s.meta["fluid_particles"], "1"),
        "density_iterations_mean": (s.meta["density_iterations_mean"], "1"),
        "divergence_iterations_mean": (s.meta["divergence_iterations_mean"], "1"),
        "wall_s": (s.meta["wall_s"], "s"),
        "fluid_weight": (weight, "N"),
        "impact_force_threshold": (onset_force, "N"),
    }
    for what in ("container", "obstacle"):
        if s.meta[f"boundary_particles_{what}"]:  # none with volume maps
            out[f"boundary_particles_{what}"] = (s.meta[f"boundary_particles_{what}"], "1")
    if len(above):
        i0 = above[0]
        t_on = float(s.time[i0])
        t_end = t_on + args.window if args.window else float(s.time[-1])
        w = (s.time >= t_on - 1e-12) & (s.time <= t_end + 1e-12)
        k = max(1, int(round(args.smooth / args.dt)))
        smooth = np.convolve(fx, np.ones(k) / k, mode="valid")  # [j] = mean of fx[j : j + k]
        ws = w[: len(smooth)] & w[k - 1:]
        out.update({
            "impact_onset": (t_on, "s"),
            "impact_window": (float(s.time[w][-1] - s.time[w][0] + args.dt), "s"),
            "fx_mean": (float(fx[w].mean()), "N"),
            "fx_peak": (float(fx[w].max()), "N"),
            "fx_peak_time": (float(s.time[w][np.argmax(fx[w])]), "s"),
            f"fx_peak_{int(round(args.smooth * 1000))}ms": (float(smooth[ws].max()) if ws.any() else math.nan, "N"),
            "fy_mean": (float(s.force[w, 1].mean()), "N"),
            "fz_mean": (float(s.force[w, 2].mean()), "N"),
        })
    shape = obstacle_shape(case, mesh_path)
    lo, hi = case.container()
    layer = {"obstacle": 0.0, "container": 0.0}  # how far behind the nominal surfaces each code's particles sit [m]
    for what, pts in (("obstacle", s.meta.get("obstacle_points")), ("container", s.meta.get("container_points"))):
        if pts is None or len(pts) == 0:
            continue
        pts = np.asarray(pts, np.float64)
        if what == "obstacle":
            inside, dist = shape.inside_distance(pts)
            behind = np.where(inside, dist, -dist)  # how far inside the obstacle's nominal surface
        else:
            behind = -box_depth(pts, lo, hi)  # how far outside the container's nominal walls
        layer[what] = max(0.0, float(np.median(behind)))
        out[f"{what}_particles_behind_surface"] = (float(np.median(behind)) / d, "d")
        out[f"{what}_particles_spacing"] = (float(np.median(nearest(pts, 1.5 * d))) / d, "d")
    if s.meta.get("rho_initial") is not None:
        rho, y0 = np.asarray(s.meta["rho_initial"], np.float64) / RHO0, np.asarray(s.meta["x_initial"])[:, 1]
        out["initial_density_max"] = (float(rho.max()), "rho0")
        out["initial_density_bottom_layer"] = (float(rho[y0 < y0.min() + 0.5 * d].mean()), "rho0")
    floor_layer = lo[1] - layer["container"]  # the height of the code's floor particles
    past = float(shape.bounds()[1][0])  # the obstacle's downstream end (nominal)
    for step, x in sorted(s.snapshots.items()):
        tag = f"{int(round(step * args.dt * 1000))}ms"
        i = min(step, len(s.front)) - 1
        out[f"front_at_{tag}"] = (float(s.front[i]), "m")
        out[f"front_p99_at_{tag}"] = (float(s.front_p99[i]), "m")
        x = np.asarray(x, np.float64)
        lost = s.meta.get("fluid_particles", len(x)) - len(x)  # the lab drops particles that leave its domain
        depth_in_tank = box_depth(x, lo, hi)
        inside, depth = shape.inside_distance(x)
        # beyond the nominal walls / behind the code's own wall particles (leaked), the same for the obstacle
        out[f"beyond_walls_at_{tag}"] = (int((depth_in_tank < 0).sum()) + lost, "1")
        out[f"through_walls_at_{tag}"] = (int((depth_in_tank < -layer["container"]).sum()) + lost, "1")
        out[f"past_obstacle_at_{tag}"] = (int((x[:, 0] > past).sum()), "1")
        out[f"inside_obstacle_at_{tag}"] = (int(inside.sum()), "1")
        out[f"through_obstacle_at_{tag}"] = (int((inside & (depth > layer["obstacle"])).sum()), "1")
        above = x[:, 1][depth_in_tank > -layer["container"]] - floor_layer  # how far above the floor's particles
        out[f"floor_gap_min_at_{tag}"] = (float(above.min()) / d, "d")
        out[f"floor_gap_p1_at_{tag}"] = (float(np.quantile(above, 0.01)) / d, "d")
    if "density_error_mean" in s.meta:  # the lab's: the mean compression its density solve ended at, per step
        out["density_error_mean"] = (s.meta["density_error_mean"], "1")
    if "fx_divergence_share" in s.meta:
        out["fx_divergence_share"] = (s.meta["fx_divergence_share"], "1")
    if "momentum_residual_max_n" in s.meta:
        out["momentum_residual_max"] = (s.meta["momentum_residual_max_n"], "N")
        out["momentum_residual_rms"] = (s.meta["momentum_residual_rms_n"], "N")
    for axis, v in zip("xyz", s.meta["initial_centroid"]):
        out[f"initial_centroid_{axis}"] = (v, "m")
    return out


def box_depth(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Signed distance into the box (lo, hi): positive inside, negative outside."""
    inner = np.minimum(p - lo, hi - p)
    outside = np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0), axis=1)
    return np.where(np.all(inner >= 0, axis=1), inner.min(1), -outside)


def nearest(points: np.ndarray, within: float) -> np.ndarray:
    """Each point's distance to its nearest other point (those with none within `within` left out)."""
    from benchmarks.peer_splishsplash_worker import pairs_within

    i, j = pairs_within(points, points, within)
    keep = i != j
    i, j = i[keep], j[keep]
    dist = np.linalg.norm(points[i] - points[j], axis=1)
    best = np.full(len(points), np.inf)
    np.minimum.at(best, i, dist)
    return best[np.isfinite(best)]


def write_rows(case: Case, s: Series, figures: dict, args, out_dir: Path, command: str) -> Path:
    from benchmarks import harness
    from benchmarks.rows import Row, write

    out_dir.mkdir(parents=True, exist_ok=True)
    stem = run_name(case.name, args.radius, s.peer, args.fluid_lift)
    path = out_dir / f"{stem}.jsonl"
    path.unlink(missing_ok=True)  # one file per run
    commit, date = harness.commit(), harness.now()
    machine = f"CPU ({os.cpu_count()} cores)"
    cpu = harness._cpu_name()
    settings = {"radius": args.radius, "dt": args.dt, "time": args.time, "density_error_percent": args.density_error,
                "divergence_error_percent": args.divergence_error, "xsph": XSPH, "mesh": args.mesh or ("icosphere" if case.sphere else None),
                "lab_set": list(args.lab_set), "smooth": args.smooth, "window": args.window, "fluid_lift": args.fluid_lift}
    if s.peer.startswith("lab"):
        settings["lab_placement"] = args.lab_placement
    keep = ("splishsplash", "boundary", "warm_start", "placement", "lost_final")
    extra = {"machine": machine, "cpu": cpu, "settings": settings, "peer": s.peer, **{k: s.meta[k] for k in keep if k in s.meta}}
    rows = [Row(metric=f"peer.{case.name}.{s.peer}.{name}", value=float(v), unit=unit, card=machine, driver="none",
                commit=commit, command=command, date=date, device="cpu", size=f"r{args.radius:g}", run=path.stem, extra=extra)
            for name, (v, unit) in figures.items()]
    write(rows, path)
    with (out_dir / f"{stem}.series.csv").open("w") as f:
        f.write("time,front,front_p99,fx,fy,fz\n")
        for t, a, b, (fx, fy, fz) in zip(s.time, s.front, s.front_p99, s.force):
            f.write(f"{t:.6g},{a:.6g},{b:.6g},{fx:.6g},{fy:.6g},{fz:.6g}\n")
    scene = s.meta.get("scene_file") or s.meta.get("spec")
    (out_dir / f"{stem}.scene.json").write_text(json.dumps(scene, indent=1) + "\n")
    for r in rows:
        print(r.line())
    return path


def run_name(case: str, radius: float, peer: str, lift: float = 0.0) -> str:
    """A run's files' stem: `<case>-r<radius>-<peer>`, `<case>-lift<lift>-r<radius>-<peer>` with the block raised."""
    return f"{case}{f'-lift{lift:g}' if lift else ''}-r{radius:g}-{peer}"


def load_rows(case: str, radius: float, out_dir: Path, lift: float = 0.0) -> dict[str, dict]:
    """Every peer's figures of `case` at `radius` (block raised by `lift`) found in `out_dir`: peer -> {metric: row}."""
    found = {}
    for peer in PEERS:
        p = out_dir / f"{run_name(case, radius, peer, lift)}.jsonl"
        if p.exists():
            rows = [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
            found[peer] = {r["metric"].rsplit(".", 1)[1]: r for r in rows}
    return found


TABLE = [("fluid particles", "fluid_particles", "{:.0f}"),
         ("boundary particles: container", "boundary_particles_container", "{:.0f}"),
         ("boundary particles: obstacle", "boundary_particles_obstacle", "{:.0f}"),
         ("impact onset [s]", "impact_onset", "{:.3f}"),
         ("mean F_x over the impact window [N]", "fx_mean", "{:.1f}"),
         ("peak F_x, per step [N]", "fx_peak", "{:.1f}"),
         ("time of the peak [s]", "fx_peak_time", "{:.3f}"),
         ("peak F_x, 10 ms mean [N]", "fx_peak_10ms", "{:.1f}"),
         ("mean F_y over the impact window [N]", "fy_mean", "{:.1f}"),
         ("mean F_z over the impact window [N]", "fz_mean", "{:.1f}"),
         ("obstacle's particles: median depth behind its surface / spacing [d]", ("obstacle_particles_behind_surface", "obstacle_particles_spacing"),
          "{:.2f} / {:.2f}"),
         ("container's particles: median distance behind its walls / spacing [d]",
          ("container_particles_behind_surface", "container_particles_spacing"), "{:.2f} / {:.2f}"),
         ("initial density: max / mean of the bottom layer [ρ0]", ("initial_density_max", "initial_density_bottom_layer"),
          "{:.3f} / {:.3f}"),
         ("mean density / divergence iterations", ("density_iterations_mean", "divergence_iterations_mean"), "{:.1f} / {:.1f}"),
         ("the lab's mean density error at the end of its solve [ρ0]", "density_error_mean", "{:.1e}"),
         ("wall time [s]", "wall_s", "{:.0f}")]


def table(case: str, found: dict[str, dict]) -> str:
    peers = list(found)
    if not peers:
        return ""
    names = set().union(*[set(v) for v in found.values()])
    front_tags = sorted({n[len("front_at_"):] for n in names if n.startswith("front_at_")}, key=lambda t: int(t[:-2]))
    lines = ["| " + case + " | " + " | ".join(peers) + " |", "|---|" + "---|" * len(peers)]

    def cell(peer, key, fmt):
        rows = found[peer]
        keys = key if isinstance(key, tuple) else (key,)
        if not all(k in rows for k in keys):
            return "—"
        return fmt.format(*[rows[k]["value"] for k in keys])

    items = list(TABLE)
    for j, tag in enumerate(front_tags):
        items.insert(3 + j, (f"front (max x / 99th pct.) at {int(tag[:-2]) / 1000:g} s [m]", (f"front_at_{tag}", f"front_p99_at_{tag}"),
                         "{:.3f} / {:.3f}"))
    for j, tag in enumerate(front_tags):
        items.insert(3 + len(front_tags) + j, (f"fluid past the obstacle's downstream end at {int(tag[:-2]) / 1000:g} s",
                                               f"past_obstacle_at_{tag}", "{:.0f}"))
    items.insert(3 + 2 * len(front_tags), ("initial centroid x, y, z [m]", ("initial_centroid_x", "initial_centroid_y", "initial_centroid_z"),
                                       "{:.3f}, {:.3f}, {:.3f}"))
    last = front_tags[-1] if front_tags else None
    if last:
        at = f"{int(last[:-2]) / 1000:g} s"
        items.append((f"fluid beyond the nominal walls / behind the wall particles at {at}",
                      (f"beyond_walls_at_{last}", f"through_walls_at_{last}"), "{:.0f} / {:.0f}"))
        items.append((f"fluid above the floor's particles: lowest / 1st percentile at {at} [d]",
                      (f"floor_gap_min_at_{last}", f"floor_gap_p1_at_{last}"), "{:.2f} / {:.2f}"))
        items.append((f"fluid inside the obstacle's nominal shape / behind its particles at {at}",
                      (f"inside_obstacle_at_{last}", f"through_obstacle_at_{last}"), "{:.0f} / {:.0f}"))
    for label, key, fmt in items:
        lines.append(f"| {label} | " + " | ".join(cell(p, key, fmt) for p in peers) + " |")
    settings = {p: {k: v for k, v in found[p][next(iter(found[p]))]["extra"]["settings"].items() if k != "lab_placement"}
                for p in peers}  # the placement is the column's own
    first = next(iter(settings.values()))
    if any(v != first for v in settings.values()):
        lines.append("")
        lines.append("settings differ between the columns: " + "; ".join(f"{p}: {json.dumps(v)}" for p, v in settings.items()))
    return "\n".join(lines)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.peer_obstacle", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("case", choices=sorted(CASES))
    ap.add_argument("--peer", choices=("both", "lab", "splishsplash"), default="both")
    ap.add_argument("--radius", type=float, default=None, help="particle radius r = d/2 [m] (default: the case's)")
    ap.add_argument("--dt", type=float, default=None, help="fixed time step [s] (default: the case's)")
    ap.add_argument("--time", type=float, default=None, help="simulated time [s] (default: the case's)")
    ap.add_argument("--boundary", choices=("particles", "volume-maps"), default="particles",
                    help="SPlisHSPlasH's boundary handling: Akinci 2012 boundary particles, or Bender 2019 volume maps")
    ap.add_argument("--density-error", type=float, default=0.01, help="density threshold [%% of ρ0] (lab: /100)")
    ap.add_argument("--divergence-error", type=float, default=0.1, help="divergence threshold [%% of ρ0] (lab: /100)")
    ap.add_argument("--impact-force", type=float, default=None, help="F_x that starts the impact window [N] (default: 1%% of the fluid's weight)")
    ap.add_argument("--window", type=float, default=0.0, help="length of the impact window [s] (0: to the end)")
    ap.add_argument("--smooth", type=float, default=0.01, help="averaging time of the smoothed peak [s]")
    ap.add_argument("--front-times", default=None, help="comma-separated times [s] of the front and the particle counts")
    ap.add_argument("--fluid-lift", type=float, default=0.0,
                    help="raise the fluid block by this much [m] in both codes (Obstacle.json's block is raised 0.05 m)")
    ap.add_argument("--mesh", default=None, help="the dragon case's obstacle from this mesh file instead of the icosphere")
    ap.add_argument("--lab-placement", choices=("nominal", "surface"), default="nominal",
                    help="the lab's boundary particles where the lab puts them (peer `lab`) or on SPlisHSPlasH's surfaces (`lab-surface`)")
    ap.add_argument("--lab-set", action="append", default=[], help="a setting of the lab's job, dotted: params.warm_start=off")
    ap.add_argument("--momentum", action="store_true", help="SPlisHSPlasH: check the rebuilt force against the momentum balance")
    ap.add_argument("--device", default="cpu", help="the lab's device")
    ap.add_argument("--splishsplash-python", default=SPLISHSPLASH_PYTHON)
    ap.add_argument("--timeout", type=float, default=3600.0, help="SPlisHSPlasH's subprocess [s]")
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--no-write", action="store_true", help="print only")
    ap.add_argument("--table", action="store_true", help="run nothing: print the table of the rows found in --out")
    return ap


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line, with the case's defaults filled in."""
    args = parser().parse_args(argv)
    case = case_of(args)
    args.radius = args.radius or case.radius
    args.dt = args.dt or case.dt
    args.time = args.time or case.time
    args.front_times = ([float(v) for v in args.front_times.split(",")] if args.front_times
                        else [t for t in case.front_times if t <= args.time + 1e-9] or [args.time])
    return args


def case_of(args) -> Case:
    """The case, its fluid block raised by `--fluid-lift`."""
    case = CASES[args.case]
    if args.fluid_lift:
        t = case.fluid_translation
        case = dataclasses.replace(case, fluid_translation=(t[0], t[1] + args.fluid_lift, t[2]))
    return case


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    case = case_of(args)
    title = f"{case.name}{f', block raised {args.fluid_lift:g} m' if args.fluid_lift else ''}, r = {args.radius:g} m"
    if args.table:
        print(table(title, load_rows(case.name, args.radius, args.out, args.fluid_lift)))
        return 0
    command = "python -m benchmarks.peer_obstacle " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    with tempfile.TemporaryDirectory(prefix=f"peer-{case.name}-") as tmp:
        work = Path(tmp)
        mesh_path = lab_mesh = None
        lift = args.radius if args.lab_placement == "surface" else 0.0  # d/2
        if args.mesh:
            mesh_path = write_mesh(case, args.mesh, work / "obstacle.obj")
            lab_mesh = write_mesh(case, args.mesh, work / "obstacle-lab.obj", lift)
        elif case.sphere is not None:
            mesh_path = write_sphere(case, work / "obstacle.obj")
            lab_mesh = write_sphere(case, work / "obstacle-lab.obj", lift)
        runs = []
        if args.peer in ("both", "splishsplash"):
            runs.append(run_splishsplash(case, args, work, mesh_path))
        if args.peer in ("both", "lab"):
            runs.append(run_lab(case, args, lab_mesh))
        for s in runs:
            figures = metrics(case, s, args, mesh_path)
            if args.no_write:
                for name, (v, unit) in figures.items():
                    print(f"peer.{case.name}.{s.peer}.{name} {v:.6g}" + ("" if unit == "1" else f" {unit}"))
            else:
                write_rows(case, s, figures, args, args.out, command)
    if not args.no_write:
        print()
        print(table(title, load_rows(case.name, args.radius, args.out, args.fluid_lift)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
