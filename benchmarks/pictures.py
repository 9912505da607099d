"""The README's pictures of what the lab is for, from a GPU run: the paper's dam break mid-splash, and the paper's
sphere's force under the default job against the SPlisHSPlasH warm start.

    python -m benchmarks.pictures collect --out DIR      (on the GPU host: runs both, writes DIR/pictures.npz)
    python -m benchmarks.pictures render DIR/pictures.npz [--images docs/images]    (matplotlib, anywhere)
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

DAM_TIME = 1.2  # [s] the surge has reached the far wall and starts up it
DAM_POINTS = 400_000  # particles kept for the picture (every k-th by id)
SPHERE_TIME = 4.0  # [s] settling (2 s) and as long again
WARM_STARTS = {"the default job": {}, "SPlisHSPlasH's warm start": {"warm_start": "splishsplash"}}


# a CPU check of the script: small scenes, short times
SMALL = {"dam": ("dam_break_small", 0.05), "sphere": ({"kind": "immersed_sphere", "box": [0.6, 0.6, 0.6], "fluid_height": 0.5,
                                                        "radius": 0.12, "spacing": 0.05, "settle_time": 0.03}, 0.06)}


def collect(out: Path, device: str, small: bool = False) -> Path:
    import warp as wp

    from solver import JobSpec, Simulation
    from solver.config import PRESETS

    out.mkdir(parents=True, exist_ok=True)
    data, meta = {}, {"device": wp.get_device(device).name}
    dam_scene, dam_time = (PRESETS[SMALL["dam"][0]], SMALL["dam"][1]) if small else (PRESETS["dam_break"], DAM_TIME)
    sphere_scene, sphere_time = SMALL["sphere"] if small else (PRESETS["immersed_sphere"], SPHERE_TIME)
    sim = Simulation(JobSpec.model_validate({"scene": dam_scene}), device=device)
    t0 = time.perf_counter()
    while sim.time < dam_time - 1e-9:
        sim.advance(10 if small else 50)
    snap = sim.snapshot()
    keep = np.arange(0, len(snap["id"]), max(1, len(snap["id"]) // DAM_POINTS))
    data["dam_x"] = snap["x"][keep].astype(np.float32)
    data["dam_speed"] = np.linalg.norm(snap["v"][keep], axis=1).astype(np.float32)
    meta["dam"] = {"particles": int(len(snap["id"])), "time": sim.time, "box": list(sim.spec.scene.box), "wall_s": time.perf_counter() - t0}
    for k, (label, params) in enumerate(WARM_STARTS.items()):
        sim = Simulation(JobSpec.model_validate({"scene": sphere_scene, "params": params}), device=device)
        recs = []
        while sim.time < sphere_time - 1e-9:
            recs += sim.advance(10 if small else 50)
        buoyancy = next(s["buoyancy"] for s in sim.solids_info() if s.get("buoyancy"))
        data[f"sphere_t_{k}"] = np.array([r.time for r in recs], dtype=np.float32)
        data[f"sphere_fy_{k}"] = np.array([r.forces["sphere"][1] / buoyancy for r in recs], dtype=np.float32)
        data[f"sphere_settling_{k}"] = np.array([r.settling for r in recs])
        meta[f"sphere_{k}"] = {"label": label, "params": params, "particles": sim.capacity}
    path = out / "pictures.npz"
    np.savez_compressed(path, meta=json.dumps(meta), **data)
    return path


def render(path: Path, images: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = np.load(path)
    meta = json.loads(str(d["meta"]))
    images.mkdir(parents=True, exist_ok=True)
    x, speed, dam = d["dam_x"], d["dam_speed"], meta["dam"]
    fig, ax = plt.subplots(figsize=(10, 5.2), dpi=110)
    order = np.argsort(x[:, 2])  # far particles first, near ones drawn over them
    sc = ax.scatter(x[order, 0], x[order, 1], c=speed[order], s=0.15, cmap="viridis", vmin=0, vmax=float(np.percentile(speed, 99.5)),
                    rasterized=True)
    box = dam["box"]
    ax.plot([0, box[0], box[0], 0, 0], [0, 0, box[1], box[1], 0], color="0.3", lw=0.8)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"The paper's dam break at t = {dam['time']:.2f} s: {dam['particles']:,} particles "
                 f"(1 in {max(1, dam['particles'] // len(x))} drawn), {meta['device']}")
    fig.colorbar(sc, ax=ax, label="speed [m/s]", shrink=0.8)
    fig.tight_layout()
    dam_png = images / "dam_break_gpu.png"
    fig.savefig(dam_png)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(10, 4.2), dpi=110)
    for k, color in ((1, "#d62728"), (0, "#1f77b4")):
        t, fy, settling = d[f"sphere_t_{k}"], d[f"sphere_fy_{k}"], d[f"sphere_settling_{k}"]
        after = fy[~settling]
        ax.plot(t, fy, color=color, lw=0.8, label=f"{meta[f'sphere_{k}']['label']}: after settling, mean {after.mean():.3f}, "
                f"std {100 * after.std():.2f} %")
    ax.axhline(1.0, color="0.4", lw=0.6, ls="--")
    ax.axvspan(0, float(d["sphere_t_0"][~d["sphere_settling_0"]][0]), color="0.92", zorder=0)
    ax.set_ylim(0.8, 1.2)
    ax.set_xlabel("t [s] (shaded: settling)")
    ax.set_ylabel("F_y / ρ0 g V")
    ax.set_title(f"The paper's sphere at rest (R = 0.5 m, {meta['sphere_0']['particles']:,} fluid particles), {meta['device']}")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    sphere_png = images / "sphere_force_gpu.png"
    fig.savefig(sphere_png)
    plt.close(fig)
    return [dam_png, sphere_png]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect")
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--device", default="cuda:0")
    c.add_argument("--small", action="store_true", help="small scenes for a CPU check of the script")
    r = sub.add_parser("render")
    r.add_argument("data", type=Path)
    r.add_argument("--images", type=Path, default=Path("docs/images"))
    a = ap.parse_args(argv)
    if a.cmd == "collect":
        print(collect(a.out, a.device, a.small))
    else:
        for p in render(a.data, a.images):
            print(p)


if __name__ == "__main__":
    main()
