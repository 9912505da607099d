"""GPU benchmark (issue 21): the set-up time of a 1 M-particle scene with a 100 k-triangle mesh, and the step
times of the paper's dam break and immersed sphere (which must not move by more than 2 % with scene files).

Prints `name value unit` lines. The step times use only the public API, so the same file run in a checkout
from before scene files gives the numbers to compare with (same card, same warm machine):

    python benchmarks/scene_setup_time.py                 # everything
    python benchmarks/scene_setup_time.py --steps-only    # only the paper's step times (for the older checkout)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import PINNED, card, median_step_ms  # noqa: E402

from solver import JobSpec, Simulation  # noqa: E402


def torus_obj(path: Path, major: float, minor: float, sections: tuple[int, int]) -> int:
    """A closed torus lying in the xz plane, written as OBJ; returns its triangle count."""
    import numpy as np
    import trimesh

    m = trimesh.creation.torus(major_radius=major, minor_radius=minor, major_sections=sections[0], minor_sections=sections[1])
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    m.export(str(path))
    return len(m.faces)


def setup_rows(device: str, spacing: float) -> list[tuple[str, float, str]]:
    tmp = Path(tempfile.mkdtemp())
    faces = torus_obj(tmp / "torus.obj", 0.3, 0.1, (250, 200))  # 100 000 triangles
    scene = {"kind": "custom", "spacing": spacing, "container": {"type": "box", "lo": [0, 0, 0], "hi": [2.0, 1.0, 1.0]},
             "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [2.0, 0.53, 1.0]}}],  # 1.0 M particles at d = 0.01
             "solids": [{"name": "torus", "shape": {"type": "mesh", "path": str(tmp / "torus.obj"), "translate": [1.0, 0.25, 0.5]}}]}
    t0 = time.perf_counter()
    spec = JobSpec(scene=scene, params=PINNED, steps=1)  # reads and checks the mesh (closed, oriented, no self-crossing), the layout
    t1 = time.perf_counter()
    sim = Simulation(spec, device=device)  # fills, carves, samples the mesh, Akinci volumes, the model on the device
    t2 = time.perf_counter()
    sim.step()  # compiles the kernels (the part a second scene of the same features does not pay)
    t3 = time.perf_counter()
    ms = median_step_ms(sim, 20, warmup=3)
    info = sim.summary([])
    return [("mesh_triangles", faces, "triangles"), ("setup_fluid_particles", info["particles"]["fluid"], "particles"),
            ("setup_boundary_particles", info["particles"]["boundary"], "particles"),
            ("setup_removed_inside", info["setup"]["inside"], "particles"), ("setup_removed_too_close", info["setup"]["too_close"], "particles"),
            ("setup_validate", t1 - t0, "s"), ("setup_build", t2 - t1, "s"), ("setup_first_step", t3 - t2, "s"),
            ("setup_total", t2 - t0, "s"), ("torus_scene_step", ms, "ms")]


def step_rows(device: str, steps: int) -> list[tuple[str, float, str]]:
    rows = []
    for name, scene in (("dam_break_1.1M", {"kind": "dam_break"}), ("dam_break_288k", {"kind": "dam_break", "spacing": 0.0794}),
                        ("immersed_sphere", {"kind": "immersed_sphere", "settle_time": 0.0})):
        sim = Simulation(JobSpec(scene=scene, params=PINNED), device=device)
        rows.append((f"step_{name}", median_step_ms(sim, steps), "ms"))
        del sim
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cuda:0")
    ap.add_argument("--spacing", type=float, default=0.01, help="the torus scene's spacing (0.01: 1 M fluid particles)")
    ap.add_argument("--steps", type=int, default=50, help="steps timed per paper scene (median)")
    ap.add_argument("--steps-only", action="store_true", help="only the paper's step times")
    a = ap.parse_args()
    print(f"card {card(a.device).replace(' ', '_')} -")
    rows = [] if a.steps_only else setup_rows(a.device, a.spacing)
    rows += step_rows(a.device, a.steps)
    for name, value, unit in rows:
        print(f"{name} {value:.6g} {unit}", flush=True)


if __name__ == "__main__":
    main()
