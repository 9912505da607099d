"""Every suite and its cases, in one place. A case is data (cases.Case): scene, settings, what it measures, its small size.

`estimate_s` is a case's run time at the paper's size on an H100 (set-up and kernel compilation of a warm cache
included), from the committed runs its figures replace; the GPU runner packs cases into parts by it.
"""

from __future__ import annotations

import math

from .cases import Case, merged

# The paper's normalisation: every step exactly 12 density and 2 divergence iterations (min = max), with the warm start
# its committed rows were taken with (the default before filtered)
PINNED = {"warm_start": "splishsplash", "min_density_iterations": 12, "max_density_iterations": 12, "min_divergence_iterations": 2, "max_divergence_iterations": 2}
P = 0.01  # the paper's thresholds are percentages: 0.1 means 0.1 % = 1e-3

DAM_1M = {"kind": "dam_break", "spacing": 0.05}  # 1.1 M fluid + ~420 k boundary particles
DAM_288K = {"kind": "dam_break", "spacing": 0.0794}
DAM_SMALL = {"kind": "dam_break", "box": [1.6, 0.8, 0.4], "fluid": [0.6, 0.6, 0.4], "spacing": 0.08}  # 245 fluid particles
SPHERE = {"kind": "immersed_sphere", "spacing": 0.05, "box": [2.5, 3.0, 2.5], "fluid_height": 2.5, "radius": 0.5, "settle_time": 2.0}
SPHERE_SMALL = {"kind": "immersed_sphere", "spacing": 0.1, "box": [1.0, 1.0, 1.0], "fluid_height": 0.9, "radius": 0.25, "settle_time": 0.1}
TANK = {"kind": "hydrostatic", "box": [1.0, 2.0, 1.0], "fluid_height": 1.0, "spacing": 0.02, "settle_time": 0.5}
TANK_SMALL = {"kind": "hydrostatic", "box": [0.5, 1.0, 0.5], "fluid_height": 0.5, "spacing": 0.05, "settle_time": 0.03}

QUICK = {"settings": {"steps": 2, "warmup": 1, "repeats": 2, "phase_steps": 1}}  # the small size of a timing case
SMALL_DAM = {"scene": DAM_SMALL} | QUICK
TIMING = {"steps": 20, "warmup": 5, "repeats": 3}


def timing(name, scene, numerics=None, params=None, estimate_s=8.0, paper=None, about="", backend=None, **settings):
    return Case(name, "step_time", scene, params=PINNED | (params or {}), numerics=numerics or {}, groups={"backend": backend} if backend else {},
                settings=TIMING | settings, small=SMALL_DAM, estimate_s=estimate_s, paper=paper or {}, about=about)


# ---------------------------------------------------------------- paper: the seed paper's Tables 1–7 and Fig. 3
PAPER_T1 = {  # seconds for the 5 s dam break, 288 k: GTX 1070, RTX 2070 Super (vec3, vec4 per precision)
    ("vec3", "fp32"): (84, 31.6), ("vec4", "fp32"): (82, 34.9), ("vec3", "fp64"): (216, 219), ("vec4", "fp64"): (216, 196)}
PAPER_T2 = {"random": 600.2, "xyz": 294.7, "morton": 302.8, "hilbert": 285.7}  # GeForce, sorted neighbours, ms/step, 1.1 M
PAPER_T4 = {("direct", "fp32"): 317.7, ("table", "fp32"): 401.9, ("table_const", "fp32"): 317.1,
            ("direct", "fp64"): 824.8, ("table", "fp64"): 546.1, ("table_const", "fp64"): 555.1}
# Tables 5–7, the sphere at rest: (warm start, η %, η^v %, min divergence iterations) → (std F_y [N], density it, divergence it)
PAPER_T567 = {
    ("off", 0.1, 0.1, 1): (247, 12.20, 1.00), ("off", 0.01, 0.1, 1): (4, 100.0, 1.00),
    ("splishsplash", 0.1, 0.1, 1): (2569, 2.88, 1.31), ("splishsplash", 0.01, 0.1, 1): (2512, 11.80, 1.08),
    ("splishsplash", 0.001, 0.1, 1): (2445, 35.58, 1.08), ("splishsplash", 0.0001, 0.1, 1): (2496, 100.0, 1.08),
    ("splishsplash", 0.1, 0.01, 1): (2527, 3.18, 10.65), ("splishsplash", 0.01, 0.01, 1): (655, 12.93, 1.89),
    ("splishsplash", 0.001, 0.01, 1): (702, 78.44, 1.20), ("splishsplash", 0.0001, 0.01, 1): (854, 100.0, 1.42),
    ("splishsplash", 0.1, 0.001, 1): (1161, 2.67, 56.92), ("splishsplash", 0.01, 0.001, 1): (67, 14.43, 10.49),
    ("splishsplash", 0.001, 0.001, 1): (24, 59.47, 4.62), ("splishsplash", 0.0001, 0.001, 1): (36, 100.0, 9.11),
    ("splishsplash", 0.1, 0.0001, 1): (1198, 2.66, 100.0), ("splishsplash", 0.01, 0.0001, 1): (39, 13.23, 100.0),
    ("splishsplash", 0.001, 0.0001, 1): (25, 57.56, 100.0), ("splishsplash", 0.0001, 0.0001, 1): (55, 100.0, 100.0),
    ("off", 0.1, 0.1, 2): (4114, 11.92, 2.00), ("off", 0.1, 0.1, 3): (4012, 11.68, 3.00),
    ("splishsplash", 0.1, 0.1, 2): (1525, 3.20, 2.00), ("splishsplash", 0.1, 0.1, 3): (2192, 3.29, 3.00),
    ("splishsplash", 0.1, 0.1, 5): (2192, 3.28, 5.00),
    ("splishsplash", 0.01, 0.1, 2): (149, 15.67, 2.00), ("splishsplash", 0.01, 0.1, 3): (114, 16.28, 3.00),
    ("splishsplash", 0.01, 0.1, 5): (186, 15.05, 5.00),
}
SPHERE_ROW = {"steps": 300, "discard": 50}
SPHERE_SMALL_ROW = {"scene": SPHERE_SMALL, "settings": {"steps": 3, "discard": 0}}


def _sphere_case(key) -> Case:
    ws, eta, eta_v, min_div = key
    std, it, it_v = PAPER_T567[key]
    table = "t7" if min_div > 1 else "t5_6"
    name = f"{table}_{ws}_eta{eta:g}_etav{eta_v:g}" + (f"_mindiv{min_div}" if min_div > 1 else "")
    return Case(name, "sphere_force", SPHERE, params={"warm_start": ws, "density_threshold": eta * P, "divergence_threshold": eta_v * P,
                                                      "min_divergence_iterations": min_div},
                settings=SPHERE_ROW, small=SPHERE_SMALL_ROW, estimate_s=4.0,
                paper={"fy_std_N": std, "density_iterations": it, "divergence_iterations": it_v})


PAPER = (
    [timing(f"t1_{lay}_{prec}", DAM_288K, {"layout": lay, "precision": prec}, five_s=True,
            paper={"five_s_from_median_step": PAPER_T1[(lay, prec)][1]}, about="Table 1: layout × precision, 288 k")
     for prec in ("fp32", "fp64") for lay in ("vec3", "vec4")]
    + [timing(f"t2_{c}_{o}", DAM_1M, {"curve": c, "neighbor_order": o}, phase_steps=3, estimate_s=10.0,
              paper={"solver_only_ms": PAPER_T2[c]} if o == "sorted" else {}, about="Table 2: cell curve × neighbour order, 1.1 M")
       for c in ("random", "xyz", "morton", "hilbert") for o in ("sorted", "traversal") if not (c == "random" and o == "sorted")]
    + [timing(f"t3_{c}_table", DAM_1M, {"curve": c, "curve_table": True, "neighbor_order": "sorted"}, phase_steps=3, estimate_s=10.0,
              about="Table 3: the cell key read from a table (computed: t2_<curve>_sorted)") for c in ("xyz", "morton", "hilbert")]
    + [Case(f"f3_{c}_k{k}", "step_time", DAM_288K, params=PINNED, numerics={"curve": c, "sort_every": k},
            settings={"steps": 500, "statistic": "mean"}, small={"scene": DAM_SMALL, "settings": {"steps": 2}}, estimate_s=4.0,
            about="Fig. 3: sort every k steps, mean over 500 steps from t = 0, 288 k")
       for c in ("xyz", "morton", "hilbert") for k in (1, 2, 5, 20, 100, 500)]
    + [timing(f"t4_{ke}_{prec}", DAM_1M, {"kernel_eval": ke, "precision": prec}, estimate_s=10.0, paper={"ms_per_step": PAPER_T4[(ke, prec)]},
              about="Table 4: kernel evaluation × precision, 1.1 M") for prec in ("fp32", "fp64") for ke in ("direct", "table", "table_const")]
    + [_sphere_case(k) for k in PAPER_T567]
    + [Case("t1_whole_5s", "whole_run", DAM_288K, params=PINNED, settings={"t_end": 5.0, "repeats": 1, "batch": 50},
            small={"scene": DAM_SMALL, "settings": {"t_end": 0.012}}, estimate_s=12.0, paper={"wall_s": 31.6},
            about="Table 1's unit measured: the whole 5 s of the 288 k dam break, pinned, wall clock")]
)

# ---------------------------------------------------------------- pareto: run time against error
MODES = {"off": {"warm_start": "off"}, "splishsplash": {"warm_start": "splishsplash"}, "filtered": {"warm_start": "filtered"},
         "calm": {"warm_start": "filtered", "filter_blend": 0.01, "min_density_iterations": 20, "min_divergence_iterations": 8,
                  "warm_start_clamp": 1.0}}
ETAS = (1e-3, 3e-4, 1e-4, 3e-5)
DAM_MM = {"kind": "dam_break", "box": [1.6, 0.6, 0.2], "fluid": [0.2, 0.4, 0.2], "spacing": 0.02}  # Martin & Moyce's n² = 2 column
PARETO = (
    [Case(f"sphere_{m}_eta{eta:g}", "sphere_force", SPHERE, params=MODES[m] | {"density_threshold": eta, "divergence_threshold": 10 * eta},
          settings=SPHERE_ROW, small=SPHERE_SMALL_ROW, estimate_s=4.0, about="the sphere at rest: std F_y against ms/step")
     for m in MODES for eta in ETAS]
    + [Case(f"dam_{m}_eta{eta:g}", "dam_error", DAM_288K, params=MODES[m] | {"density_threshold": eta, "divergence_threshold": 10 * eta},
            settings={"t_end": 0.4}, small={"scene": DAM_SMALL, "settings": {"t_end": 0.009}}, estimate_s=4.0,
            about="the 288 k dam break's first 0.4 s: density error and surge front against ms/step")
       for m in MODES for eta in ETAS]
    + [Case(f"dam_filtered_relax{om:g}_eta0.0001", "dam_error", DAM_288K, params={"warm_start": "filtered", "density_relaxation": om},
            settings={"t_end": 0.4}, small={"scene": DAM_SMALL, "settings": {"t_end": 0.009}}, estimate_s=4.0,
            about="the 288 k dam break's first 0.4 s with the density solve relaxed by ω (1.5: a moving scene's default): "
                  "density error and surge front against ms/step")
       for om in (1.0, 1.3, 1.5, 1.7)]
)

# ---------------------------------------------------------------- stress
STRESS = (
    [Case(f"largest_dt_{m}", "max_stable_dt", DAM_288K, params=MODES[m], settings={"dts": [0.003, 0.004, 0.005, 0.006, 0.008], "t_end": 2.0},
          small={"scene": DAM_SMALL, "settings": {"dts": [0.003, 0.02], "t_end": 0.04}}, estimate_s=25.0,
          about="the largest Δt whose 2 s run finishes with ≤ 1 % of the fluid lost") for m in ("off", "splishsplash", "filtered")]
    + [Case("long_20s", "whole_run", DAM_288K, settings={"t_end": 20.0, "repeats": 1, "batch": 50},
            small={"scene": DAM_SMALL, "settings": {"t_end": 0.03}}, estimate_s=60.0, about="20 s of the 288 k dam break, Δt = 3 ms"),
       Case("thrown_5s_max_ejected_10", "whole_run", DAM_288K, params={"warm_start": "filtered", "warm_start_clamp": 1.0},
            numerics={"max_ejected": 10}, settings={"t_end": 5.0, "repeats": 3, "batch": 50},
            small={"scene": DAM_SMALL, "settings": {"t_end": 0.012, "repeats": 1}}, estimate_s=15.0,
            about="the fastest whole run: filtered + clamp, up to 10 thrown particles taken out; how many are thrown"),
       Case("thrown_5s_splishsplash_strict", "whole_run", DAM_288K, settings={"t_end": 5.0, "repeats": 3, "batch": 50},
            small={"scene": DAM_SMALL, "settings": {"t_end": 0.012, "repeats": 1}}, estimate_s=25.0,
            about="SPlisHSPlasH's warm start under the strict rule (any particle past 100 m/s fails the run)")]
    + [Case(f"kick_sigma{sig}", "kick", {"kind": "hydrostatic", "box": [2.0, 2.0, 2.0], "fluid_height": 1.0, "spacing": 0.02, "settle_time": 0.0},
            params={"warm_start": "filtered", "warm_start_clamp": 1.0}, settings={"sigma": sig, "steps": 200},
            small={"scene": TANK_SMALL | {"settle_time": 0.0}, "settings": {"steps": 3}}, estimate_s=6.0,
            about="a tank at rest given Gaussian velocities: runs on or fails cleanly") for sig in (3, 10, 30)]
)

# ---------------------------------------------------------------- scale
# a tank 2 × 0.53 × 1 m of fluid (1.0 M particles at d = 0.01), a mesh solid added by the case (benchmarks/measures.py)
MESH_TANK = {"kind": "custom", "spacing": 0.01, "container": {"type": "box", "lo": [0, 0, 0], "hi": [2.0, 1.0, 1.0]},
             "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [2.0, 0.53, 1.0]}}]}
MESH_TANK_SMALL = merged(MESH_TANK, {"spacing": 0.05})
SCALE = (
    [timing("dam_288k", DAM_288K, memory=True, per_particle=True, about="the paper's 288 k dam break pinned: the step, the memory")]
    + [timing(f"dam_x{f:g}", {"kind": "dam_break", "spacing": 0.05 * f}, memory=True, per_particle=True, estimate_s=12.0 if f >= 1 else 30.0,
            steps=10 if f < 1 else 20, about="the dam break at spacing 0.05 × f: ms/step, ns per particle, device bytes per particle")
     for f in (2.2, 1.5, 1.0, 0.7, 0.48)]
    + [timing(f"storage_{name}", DAM_1M, backend=b, estimate_s=15.0,
              about="the pinned 1.1 M step by neighbour storage and how it is read (lists, evict-first list loads, the cell walks "
                    "one-phase and masked): run the cases in one call, side by side")
       for name, b in (("lists", {"neighbor_storage": "lists"}), ("lists_streaming", {"codegen": {"streaming_list_loads": True}}),
                       ("cells", {"neighbor_storage": "cells"}), ("cells_masked", {"neighbor_storage": "cells", "codegen": {"masked_cell_walk": True}}),
                       ("boundary_cells", {"boundary_storage": "cells"}),
                       ("boundary_cells_masked", {"boundary_storage": "cells", "codegen": {"masked_cell_walk": True}}))]
    + [Case("largest", "largest_fit", DAM_1M, params=PINNED, settings={"factors": [0.44, 0.4, 0.37, 0.34, 0.32, 0.3]},
            small={"scene": DAM_SMALL, "settings": {"factors": [1.0, 0.9], "steps": 1, "warmup": 1}}, estimate_s=180.0,
            about="the finest dam break that builds on the card")]
    + [Case("mesh_100k_1M", "mesh_setup", MESH_TANK, params=PINNED,
            settings={"major": 0.3, "minor": 0.1, "sections": [250, 200], "at": [1.0, 0.25, 0.5]},
            small={"scene": MESH_TANK_SMALL, "settings": {"major": 0.3, "minor": 0.1, "sections": [24, 12], "at": [1.0, 0.25, 0.5],
                                                          "steps": 1, "warmup": 1, "repeats": 1}},
            estimate_s=90.0, about="set-up of a 1 M-particle tank around a 100 k-triangle torus: mesh checks, build, first step")]
)

# ---------------------------------------------------------------- lab: the server under load
LAB = [
    Case("polling_5_clients", "server_polling", DAM_288K, settings={"steps": 800, "warmup": 100, "clients": 5, "hz": 10.0},
         small={"scene": DAM_SMALL, "settings": {"steps": 20, "warmup": 1, "clients": 1}}, estimate_s=60.0,
         about="the worker's step with 5 clients polling the series at 10 Hz against none"),
    Case("viewer_0_1_5", "viewer_clients", DAM_1M, params=PINNED, settings={"counts": [0, 1, 5], "steps": 200, "warmup": 30, "repeats": 2},
         small={"scene": DAM_SMALL, "settings": {"counts": [0, 1], "steps": 2, "warmup": 1, "repeats": 1}}, estimate_s=60.0,
         about="the step with 0 / 1 / 5 viewers (streaming defaults), iterations pinned"),
]

# ---------------------------------------------------------------- accuracy: against experiments and theory
# A box solid fully immersed in a tank at rest, `gap` spacings of fluid on every side and above it (2 d of air over
# the fluid): sizes other than the 6 d cube LATTICE_SHELL_OFFSET was fitted on (solver/scene_file.py, docs/scenes.md)
BOX_D, BOX_GAP, BOX_SETTLE, BOX_WINDOW = 0.04, 5, 1.0, 0.4  # spacing [m], gap [spacings], settling and statistics [s]
BOX_EDGES = {"box_4d": (4, 4, 4), "box_6d": (6, 6, 6), "box_8d": (8, 8, 8), "box_10d": (10, 10, 10), "box_8x4x6d": (8, 4, 6)}


def immersed(edges, solid, d=BOX_D, gap=BOX_GAP, settle=BOX_SETTLE) -> dict:
    """A custom scene: one solid, `solid(lo, hi)` for its bounding box of `edges` spacings (x, y, z), `gap` spacings
    from the walls, the floor and the free surface."""
    tank = [(e + 2 * gap) * d for e in edges]
    lo = [gap * d] * 3
    return {"kind": "custom", "spacing": d, "settle_time": settle,
            "container": {"type": "box", "lo": [0, 0, 0], "hi": [tank[0], tank[1] + 2 * d, tank[2]]},
            "fluids": [{"name": "water", "shape": {"type": "box", "lo": [0, 0, 0], "hi": tank}}],
            "solids": [solid(lo, [a + e * d for a, e in zip(lo, edges)])]}


def immersed_box(edges, d=BOX_D, gap=BOX_GAP, settle=BOX_SETTLE) -> dict:
    return immersed(edges, lambda lo, hi: {"name": "box", "shape": {"type": "box", "lo": lo, "hi": hi}}, d, gap, settle)


# A cylinder alone in such a tank, at the box cases' settings (its sampling and default offset: docs/scenes.md)
CYLINDERS = {"cylinder_R3d_H6d": (3, 6, "y"), "cylinder_R5d_H4d_x": (5, 4, "x")}  # radius, height [spacings], axis


def immersed_cylinder(radius, height, axis, d=BOX_D, gap=BOX_GAP, settle=BOX_SETTLE) -> dict:
    edges = [2 * radius] * 3
    edges["xyz".index(axis)] = height
    return immersed(edges, lambda lo, hi: {"name": "cylinder", "shape": {
        "type": "cylinder", "center": [0.5 * (a + b) for a, b in zip(lo, hi)], "radius": radius * d, "height": height * d,
        "axis": axis}}, d, gap, settle)


# A sphere of R = rd spacings at d = 0.1 m with 4 spacings of fluid around it, settled 1.2 s, statistics over 1.2 s
SPHERE_CPU_D, SPHERE_CPU_MARGIN, SPHERE_CPU_SETTLE, SPHERE_CPU_WINDOW = 0.1, 4, 1.2, 1.2


def sphere_in_tank(rd: float, d: float = SPHERE_CPU_D, margin: float = SPHERE_CPU_MARGIN) -> dict:
    side = 2 * rd * d + 2 * margin * d
    return {"kind": "immersed_sphere", "box": [side, side + 2 * d, side], "fluid_height": side, "radius": rd * d, "spacing": d,
            "settle_time": SPHERE_CPU_SETTLE}


ACCURACY = [
    Case("surge_martin_moyce", "surge_front", DAM_MM, params={"adaptive_dt": True, "dt": 0.001},
         settings={"spacings": [0.02, 0.01, 0.005], "t_end": 0.55},
         small={"scene": {"box": [0.6, 0.5, 0.1], "fluid": [0.2, 0.4, 0.1]}, "settings": {"spacings": [0.05, 0.04, 0.033], "t_end": 0.05}},
         estimate_s=90.0, about="Martin & Moyce 1952 Fig. 3 (n² = 2): surge front and column height at three resolutions"),
    Case("surge_koshizuka_oka", "surge_front", {"kind": "dam_break"}, settings={"spacings": [0.16, 0.113, 0.08], "t_end": 1.7},
         small={"scene": DAM_SMALL, "settings": {"spacings": [0.2, 0.15, 0.1], "t_end": 0.05}}, estimate_s=40.0,
         about="Koshizuka & Oka 1996 (square column, the paper's dam break): surge front at three resolutions"),
    Case("hydrostatic_profile", "hydrostatic_profile", TANK, params={"warm_start": "off"}, settings={"layers": 4},
         small={"scene": TANK_SMALL, "settings": {"layers": 2, "t_end": 0.03}}, estimate_s=20.0,
         about="the settled column's density by depth"),
] + [Case(name, "as_run", immersed_box(edges), params={"warm_start": "off", "dt": 0.002},
          settings={"t_end": BOX_SETTLE + BOX_WINDOW, "discard": 10},
          small={"scene": immersed_box((2, 2, 2), d=0.1, gap=1, settle=0.02), "settings": {"t_end": 0.05, "discard": 0}},
          estimate_s=20.0, about="a box solid's mean F_y over ρ0gV with the default shell_offset (settled 1 s, mean over 0.4 s)")
   for name, edges in BOX_EDGES.items()
] + [Case(name, "as_run", immersed_cylinder(*dims), params={"warm_start": "off", "dt": 0.002}, settings={"t_end": 2 * BOX_SETTLE + 2 * BOX_WINDOW, "discard": 10},
          small={"scene": immersed_cylinder(2, 2, "y", d=0.1, gap=1, settle=0.02), "settings": {"t_end": 0.05, "discard": 0}},
          estimate_s=20.0, about="a cylinder's mean F_y over ρ0gV with the default shell_offset (settled 1 s, mean over 1.8 s)")
     for name, dims in CYLINDERS.items()
] + [Case(f"sphere_R{rd}d", "as_run", SPHERE | {"radius": rd * 0.05}, settings={"t_end": SPHERE["settle_time"] + 2.0, "discard": 10},
          small={"scene": SPHERE_SMALL, "settings": {"t_end": 0.13, "discard": 0}}, estimate_s=12.0,
          about="the default job's mean F_y over ρ0gV against R/d at the paper's spacing (settled 2 s, mean over 2 s)")
     for rd in (3, 4, 5, 6, 7, 8, 10, 12, 15)
] + [Case(f"sphere_cpu_R{rd}d", "as_run", sphere_in_tank(rd), settings={"t_end": SPHERE_CPU_SETTLE + SPHERE_CPU_WINDOW, "discard": 10},
          small={"scene": SPHERE_SMALL, "settings": {"t_end": 0.13, "discard": 0}}, estimate_s=10.0,
          about="the default job's mean F_y over ρ0gV against R/d at the CPU's spacing (settled 1.2 s, mean over 1.2 s)")
     for rd in (3, 4, 5, 6, 7, 8, 9, 10, 12)
] + [Case(f"sphere_d005_R{rd}d", "as_run", sphere_in_tank(rd, d=0.05), settings={"t_end": SPHERE_CPU_SETTLE + SPHERE_CPU_WINDOW, "discard": 10},
          small={"scene": SPHERE_SMALL, "settings": {"t_end": 0.13, "discard": 0}}, estimate_s=6.0,
          about="the default job's mean F_y over ρ0gV against R/d in the CPU cases' tank (4 d of fluid around), at the paper's spacing")
     for rd in (3, 4, 5, 6, 7, 8, 10, 12, 15)]

# ---------------------------------------------------------------- defaults: a job that sets nothing, against filtered with its derived settings
SPHERE_CPU = {"kind": "immersed_sphere", "box": [1.8, 2.0, 1.8], "fluid_height": 1.8, "radius": 0.5, "spacing": 0.1, "settle_time": 1.2}
# the store started everywhere, or where compressed, with no density bound (a tank at rest would derive 0.99)
EVERYWHERE = {"warm_start": "filtered", "warm_start_where": "everywhere", "warm_start_min_density": 0.0}
COMPRESSED = {"warm_start": "filtered", "warm_start_where": "compressed", "warm_start_min_density": 0.0}
# the job that sets nothing, the former default, and filtered started everywhere or (as by default) where compressed
DEFAULT_MODES = (("default", {}), ("splishsplash", {"warm_start": "splishsplash"}), ("filtered", EVERYWHERE),
                 ("filtered_compressed", COMPRESSED))
DEFAULT_SCENES = {  # name: (scene, end time [s], the CI size's scene and end time)
    "sphere": (SPHERE, 4.0, SPHERE_SMALL, 0.13),
    "sphere_cpu": (SPHERE_CPU, 2.1, SPHERE_SMALL, 0.13),
    "dam_small": ({"kind": "dam_break", "box": [1.6, 0.8, 0.4], "fluid": [0.6, 0.6, 0.4], "spacing": 0.04}, 1.0, DAM_SMALL, 0.012),
    "sphere_small": (SPHERE_SMALL, 0.6, SPHERE_SMALL, 0.13),
    "tank_small": (TANK_SMALL, 0.5, TANK_SMALL, 0.05),
    "column": ({"kind": "hydrostatic", "box": [0.5, 1.0, 0.5], "fluid_height": 0.5, "spacing": 0.05, "settle_time": 0.3}, 0.9,
               TANK_SMALL, 0.05),  # the tests' column (tests/small_scenes.py), settled 0.3 s
}
# what was tried against filtered's excess pressure at rest (docs/solver.md)
AT_REST_VARIANTS = (("filtered_settle_off", EVERYWHERE | {"settle_warm_start": "off"}),
                    ("filtered_min_density_1", EVERYWHERE | {"warm_start_min_density": 1.0}),
                    ("filtered_scale_0.7", EVERYWHERE | {"filter_scale": 0.7}))
# the at-rest default's density bound against others (docs/solver.md, "The at-rest warm start")
AT_REST_BOUNDS = tuple((f"filtered_min_density_{b:g}", EVERYWHERE | {"warm_start_min_density": b}) for b in (0.95, 0.98, 0.995, 0.999))
DEFAULTS = (
    [Case(f"{name}_{mode}", "as_run", scene, params=params, settings={"t_end": t_end, "discard": 10},
          small={"scene": small, "settings": {"t_end": small_end, "discard": 0}}, estimate_s=12.0 if name == "sphere" else 2.0,
          about="the job as `dfsph run` runs it (settling included): density error, iterations, F_y on the sphere")
     for name, (scene, t_end, small, small_end) in DEFAULT_SCENES.items()
     for mode, params in DEFAULT_MODES + (AT_REST_VARIANTS if name in ("column", "sphere_cpu", "dam_small", "sphere") else ())
     + (AT_REST_BOUNDS if name in ("sphere_cpu", "sphere") else ())]
    + [Case(f"dam_288k_5s_{mode}", "whole_run", DAM_288K, params=params, settings={"t_end": 5.0, "repeats": 3, "batch": 50},
            small={"scene": DAM_SMALL, "settings": {"t_end": 0.012, "repeats": 1}}, estimate_s=15.0,
            about="`dfsph run dam_break_288k --time 5`: finished runs and wall time")
       for mode, params in DEFAULT_MODES + AT_REST_VARIANTS[2:]]
)

# ---------------------------------------------------------------- boundaries: a solid's force against depth, per boundary model
# A solid with BOUNDARY_MARGIN spacings of fluid beside and below it and F spacings above its top, at the paper's spacing,
# the default job: settled 1.2 s, statistics over the next 1.2 s (docs/scenes.md, "Forces on solids")
BOUNDARY_D, BOUNDARY_MARGIN, BOUNDARY_SETTLE, BOUNDARY_WINDOW = 0.05, 4, 1.2, 1.2
# the boundary pressure models compared: the physics fields and the shell offset each one is run at
BOUNDARY_MODELS = {
    "akinci": ({}, None),  # the default: κ_i once, the default shell offsets
    "mirrored": ({"boundary_pressure_weight": 2.0, "boundary_hydrostatic": True}, 0.0),  # κ_i twice, extrapolated; particles at d/2
    "volume_maps": ({"boundary_model": "volume_maps"}, None),  # the container's faces and the solid as maps (no particles, no offset)
    # each boundary particle's own pressure from an MLS fit of its fluid neighbours' (Band et al. 2018) where it stands, so
    # the particles at d/2 as declared (no offset); _hydrostatic: ρ0g along the directions the fit cannot see
    "mls": ({"boundary_pressure": "mls"}, 0.0),
    "mls_hydrostatic": ({"boundary_pressure": "mls", "boundary_hydrostatic": True}, 0.0),
    # not a pressure model: the default's with particle shifting (physics.shifting, docs/algorithm.md "Particle shifting")
    "shifted": ({"shifting": {"method": "lind2012"}}, None),
}


def solid_at_depth(solid: dict, edges, above: float, d: float = BOUNDARY_D, margin: float = BOUNDARY_MARGIN) -> dict:
    """A custom scene: `solid` (its shape built by the caller in spacings of d from the tank's corner) with `margin`
    spacings of fluid beside and below it and `above` spacings above its top."""
    tank = [edges[0] + 2 * margin, margin + edges[1] + above, edges[2] + 2 * margin]
    return {"kind": "custom", "spacing": d, "settle_time": BOUNDARY_SETTLE,
            "container": {"type": "box", "lo": [0, 0, 0], "hi": [tank[0] * d, (tank[1] + 2) * d, tank[2] * d]},
            "fluids": [{"name": "water", "shape": {"type": "box", "lo": [0, 0, 0], "hi": [t * d for t in tank]}}], "solids": [solid]}


def boundary_solid(kind: str, size: float, offset, d: float = BOUNDARY_D, margin: float = BOUNDARY_MARGIN, wall_gap=None):
    """(solid spec, its bounding edges in spacings): a sphere of radius `size`, a cube of edge `size`, an upright
    cylinder of radius `size` and height 2·size; `wall_gap`: a sphere that many spacings from the x = 0 wall."""
    e = 2 * size
    lo = [(wall_gap if wall_gap is not None else margin) * d, margin * d, margin * d]
    c = [a + size * d for a in lo]
    hi = [a + size * d for a in lo]
    if kind == "mesh_sphere":  # the sphere's twin as triangles (an icosphere of 1 280 faces with its vertices on R)
        from solver.geometry import Sphere

        m = Sphere(c, size * d).to_mesh(subdivisions=3)
        shape = {"type": "mesh", "vertices": m.vertices.tolist(), "faces": m.faces.tolist()}
    elif kind == "mesh_box":  # the cube's twin as 12 triangles
        from solver.geometry.mesh import box_mesh

        m = box_mesh(lo, hi)
        shape = {"type": "mesh", "vertices": m.vertices.tolist(), "faces": m.faces.tolist()}
    else:
        shape = {"sphere": {"type": "sphere", "center": c, "radius": size * d}, "box": {"type": "box", "lo": lo, "hi": hi},
                 "cylinder": {"type": "cylinder", "center": c, "radius": size * d, "height": e * d, "axis": "y"}}[kind]
    solid = {"name": kind, "shape": shape}
    if offset is not None:
        solid["shell_offset"] = offset
    edges = (size, size, size) if kind in ("box", "mesh_box") else (e, e, e)
    if wall_gap is not None:
        edges = (e + wall_gap - margin, e, e)
    return solid, edges


def _boundary_cases() -> list[Case]:
    out = []
    shapes = [("sphere", r, f) for r in (4, 8, 15) for f in (2, 12, 40)] + [("box", 6, f) for f in (5, 30)] + [
        ("cylinder", 3, f) for f in (5, 30)]
    for model, (physics, offset) in BOUNDARY_MODELS.items():
        twins = [("sphere", 8, 5), ("mesh_sphere", 8, 5), ("mesh_box", 6, 5)] if model not in ("mirrored", "shifted") else []
        for kind, size, above in shapes + [("sphere_wall1", 6, 5)] + twins:
            base = kind.removesuffix("_wall1")
            solid, edges = boundary_solid(base, size, offset, wall_gap=1 if kind.endswith("wall1") else None)
            small_solid, small_edges = boundary_solid(base, 2, offset, d=0.1, margin=1)
            out.append(Case(f"{kind}_{size}d_F{above}d_{model}", "as_run", solid_at_depth(solid, edges, above), groups={"physics": physics},
                            settings={"t_end": BOUNDARY_SETTLE + BOUNDARY_WINDOW, "discard": 10},
                            small={"scene": solid_at_depth(small_solid, small_edges, 1, d=0.1, margin=1) | {"settle_time": 0.02},
                                   "settings": {"t_end": 0.05, "discard": 0}},
                            estimate_s=4.0, about=f"mean F_y over ρ0gV of a {base.replace('_', ' ')} at depth, "
                            + ("akinci boundary pressure with particle shifting" if model == "shifted" else f"{model} boundary pressure")))
    return out


# the fluid held behind the walls and out of solids, by the default job: the paper's dam breaks, one against a column
COLUMN = {"kind": "custom", "spacing": 0.01, "container": {"type": "box", "lo": [0, 0, 0], "hi": [1.6, 0.75, 0.61]},
          "fluids": [{"name": "water", "shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.4, 0.3, 0.61]}}],
          "solids": [{"name": "column", "shape": {"type": "box", "lo": [0.9, 0, 0.245], "hi": [1.02, 0.75, 0.365]}}]}
CONTAINMENT = [
    Case("contain_dam_288k_5s", "containment", DAM_288K, settings={"t_end": 5.0, "check_every": 50},
         small={"scene": DAM_SMALL, "settings": {"t_end": 0.06, "check_every": 10}}, estimate_s=15.0,
         about="the 288 k dam break for 5 s: fluid beyond the box at any check, lost"),
    Case("contain_dam_1m_2s", "containment", {"kind": "dam_break"}, settings={"t_end": 2.0, "check_every": 50},
         small={"scene": DAM_SMALL, "settings": {"t_end": 0.06, "check_every": 10}}, estimate_s=20.0,
         about="the paper's 1.15 M dam break for 2 s: fluid beyond the box at any check, lost"),
    Case("contain_column_1s", "containment", COLUMN, params={"dt": 0.001}, settings={"t_end": 1.0, "check_every": 50},
         small={"scene": COLUMN | {"spacing": 0.04}, "settings": {"t_end": 0.05, "check_every": 10}}, estimate_s=15.0,
         about="a dam break against a square column (examples/dam_break_column.yaml at 72 k particles): beyond the box, inside the column"),
]
BOUNDARY = CONTAINMENT + _boundary_cases()

# ---------------------------------------------------------------- bodies: moving solids against theory (benchmarks/bodies.py)
# Each case at the CPU's coarse spacing (its name's d: 0.02 or 0.025 m) and at half that for a GPU (d01, d0125); the
# small size a few hundred particles for a few steps.


def tank_with(solid: dict, tank, level: float, d: float, settle: float = 0.3) -> dict:
    """A box tank filled to `level` with one solid in it."""
    return {"kind": "custom", "spacing": d, "settle_time": settle,
            "container": {"type": "box", "lo": [0, 0, 0], "hi": list(tank)},
            "fluids": [{"name": "water", "shape": {"type": "box", "lo": [0, 0, 0], "hi": [tank[0], level, tank[2]]}}],
            "solids": [solid]}


def floating_box(density: float, d: float, spin: float = 0.0, tank=(0.6, 0.35, 0.3), size=(0.2, 0.1, 0.15), level: float = 0.2) -> dict:
    """A box declared at its equilibrium draft ρ_b/ρ0 · H, centred in the tank; `spin`: an initial roll rate about z."""
    c = [0.5 * tank[0], 0.0, 0.5 * tank[2]]
    bottom = level - density / 1000.0 * size[1]
    lo = [c[0] - 0.5 * size[0], bottom, c[2] - 0.5 * size[2]]
    hi = [lo[0] + size[0], bottom + size[1], lo[2] + size[2]]
    body = {"density": density} | ({"angular_velocity": [0.0, 0.0, spin], "rotation": "z"} if spin else {})
    return tank_with({"name": "box", "shape": {"type": "box", "lo": lo, "hi": hi}, "body": body}, tank, level, d)


def released(density: float, d: float) -> dict:
    tank = (0.5, 0.6, 0.5)
    ball = {"name": "ball", "shape": {"type": "sphere", "center": [0.25, 0.3, 0.25], "radius": 0.1}, "body": {"density": density}}
    return tank_with(ball, tank, 0.55, d)


def towed(speed: float, d: float) -> dict:
    tank = (1.0, 0.45, 0.4)
    ball = {"name": "ball", "shape": {"type": "sphere", "center": [0.2, 0.2, 0.2], "radius": 0.08},
            "motion": {"type": "velocity", "velocity": [speed, 0.0, 0.0], "start": 0.3}}
    return tank_with(ball, tank, 0.4, d)


# the roll case's initial rate: a 10° amplitude at the linear estimate's period (0.63 s for this box at 500 kg/m³)
ROLL_RATE = math.radians(10.0) * 2 * math.pi / 0.634
BODY_TINY = {"kind": "custom", "spacing": 0.05, "settle_time": 0.004,
             "container": {"type": "box", "lo": [0, 0, 0], "hi": [0.4, 0.35, 0.3]},
             "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.4, 0.2, 0.3]}}]}


def _tiny(solid: dict) -> dict:
    return BODY_TINY | {"solids": [solid]}


TINY_BOX = _tiny({"name": "box", "shape": {"type": "box", "lo": [0.1, 0.15, 0.05], "hi": [0.3, 0.25, 0.25]}, "body": {"density": 500.0}})
TINY_ROLL = _tiny({"name": "box", "shape": {"type": "box", "lo": [0.1, 0.15, 0.05], "hi": [0.3, 0.25, 0.25]},
                   "body": {"density": 500.0, "angular_velocity": [0, 0, ROLL_RATE], "rotation": "z"}})
TINY_BALL = _tiny({"name": "ball", "shape": {"type": "sphere", "center": [0.2, 0.1, 0.15], "radius": 0.06}, "body": {"density": 2000.0}})
TINY_TOW = _tiny({"name": "ball", "shape": {"type": "sphere", "center": [0.1, 0.1, 0.15], "radius": 0.06},
                  "motion": {"type": "velocity", "velocity": [0.5, 0.0, 0.0], "start": 0.004}})
BODY_DT = {"dt": 0.002}


def spheres_in_paper_tank(n: int) -> dict:
    """The paper's sphere tank (2.5 × 3 × 2.5 m, filled to 2.5 m, d = 0.05) with n spheres of 0.3 m side by side."""
    xs = [1.25] if n == 1 else [0.55 + 1.4 * k / (n - 1) for k in range(n)]
    solids = [{"name": f"sphere{k}", "shape": {"type": "sphere", "center": [x, 1.25, 1.25], "radius": 0.3 if n == 1 else 0.15}}
              for k, x in enumerate(xs)]
    return {"kind": "custom", "spacing": 0.05, "container": {"type": "box", "lo": [0, 0, 0], "hi": [2.5, 3.0, 2.5]},
            "fluids": [{"name": "water", "shape": {"type": "box", "lo": [0, 0, 0], "hi": [2.5, 2.5, 2.5]}}], "solids": solids}


def dam_and_box(d: float) -> dict:
    """A dam break hitting a loose box of 800 kg/m³ standing on the floor, the walls' force measured."""
    return {"kind": "custom", "spacing": d, "measure_container": True,
            "container": {"type": "box", "lo": [0, 0, 0], "hi": [1.0, 0.5, 0.2]},
            "fluids": [{"name": "water", "shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.3, 0.3, 0.2]}}],
            "solids": [{"name": "box", "shape": {"type": "box", "lo": [0.65, 0.0, 0.05], "hi": [0.75, 0.1, 0.15]},
                        "body": {"density": 800.0}}]}


TINY_DAM_BOX = {"kind": "custom", "spacing": 0.05, "measure_container": True,
                "container": {"type": "box", "lo": [0, 0, 0], "hi": [0.5, 0.3, 0.2]},
                "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.15, 0.15, 0.2]}}],
                "solids": [{"name": "box", "shape": {"type": "box", "lo": [0.3, 0.0, 0.05], "hi": [0.4, 0.1, 0.15]},
                            "body": {"density": 800.0}}]}
FLOAT_SETTINGS = {"body": "box", "t_end": 2.8, "window": 1.0}
BODIES = (
    [Case(f"float_{rho}_d{tag}", "floating_draft", floating_box(rho, d), params=BODY_DT, settings=FLOAT_SETTINGS,
          small={"scene": TINY_BOX, "settings": {"t_end": 0.02, "window": 0.01}}, estimate_s=60.0 if d < 0.02 else 20.0,
          about=f"a box of {rho} kg/m³ floats: its draft over its height against {rho / 1000:g}, after its heave decays")
     for rho in (500, 700) for d, tag in ((0.02, "02"), (0.01, "01"))]
    + [Case(f"release_{rho}_d{tag}", "released_sphere", released(rho, d), params=BODY_DT, settings={"body": "ball", "span": 0.1, "early": 0.02},
            small={"scene": TINY_BALL, "settings": {"span": 0.01, "early": 0.006}}, estimate_s=30.0 if d < 0.025 else 10.0,
            about=f"a sphere of {rho} kg/m³ released from rest: its mean acceleration over 0.1 s against (ρs − ρ0)gV/(m + ½ρ0V)")
       for rho in (2000, 500) for d, tag in ((0.025, "025"), (0.0125, "0125"))]
    + [Case(f"tow_{str(u).replace('.', '')}_d{tag}", "towed_drag", towed(u, d), params=BODY_DT, settings={"body": "ball", "t_end": 1.2, "window": 0.4},
            small={"scene": TINY_TOW, "settings": {"t_end": 0.02, "window": 0.01}}, estimate_s=120.0 if d < 0.025 else 30.0,
            about=f"a sphere towed at {u} m/s: its drag coefficient against the standard curve's {0.47}")
       for u in (0.25, 0.5) for d, tag in ((0.025, "025"), (0.0125, "0125"))]
    + [Case(f"roll_500_d{tag}", "roll_period", floating_box(500, d, ROLL_RATE, tank=(0.8, 0.35, 0.3), size=(0.2, 0.1, 0.2)), params=BODY_DT,
            settings={"body": "box", "t_end": 2.8}, small={"scene": TINY_ROLL, "settings": {"t_end": 0.02}},
            estimate_s=60.0 if d < 0.02 else 20.0, about="a floating box set rolling by 10°: its roll period against the metacentric estimate")
       for d, tag in ((0.02, "02"), (0.01, "01"))]
    + [Case("cost_one_sphere_d025", "moving_cost", towed(0.0, 0.025) | {"settle_time": 0.0}, params=BODY_DT,
            settings={"steps": 30, "warmup": 5, "repeats": 3}, small={"scene": TINY_TOW, "settings": {"steps": 2, "warmup": 1, "repeats": 1}},
            estimate_s=20.0, about="the step with its one solid still against the same solid on a motion that stays put (CPU size)")]
    + [Case(f"cost_{n}_spheres_paper_tank", "moving_cost", spheres_in_paper_tank(n), params=BODY_DT,
            settings={"steps": 50, "warmup": 10, "repeats": 3}, small={"scene": TINY_TOW, "settings": {"steps": 2, "warmup": 1, "repeats": 1}},
            estimate_s=40.0, about=f"the paper's tank at d = 0.05 with {n} sphere(s) still against the same on a motion that stays put (GPU size)")
       for n in (1, 4)]
    + [Case(f"budget_dam_box_d{tag}", "momentum_budget", dam_and_box(d), params=BODY_DT, settings={"body": "box", "t_end": 1.0, "every": 10},
            small={"scene": TINY_DAM_BOX, "settings": {"t_end": 0.02, "every": 5}}, estimate_s=60.0 if d < 0.02 else 20.0,
            about="a dam break hitting a loose box: fluid and body momentum against gravity's, the walls' and the contacts' impulses")
       for d, tag in ((0.02, "02"), (0.01, "01"))]
)

# ---------------------------------------------------------------- start: a run as a user starts it, in fresh processes (benchmarks/start.py)
# the default job (no parameter set), as `dfsph run dam_break_288k --time 5` runs it; the small size a few steps of 245 particles
START = [
    Case("imports", "import_times", DAM_SMALL, settings={"repeats": 5}, small={"settings": {"repeats": 1}}, estimate_s=20.0,
         about="fresh interpreters: bare, import warp, Warp's start (the CUDA driver's), import server.cli, what dfsph run imports"),
    Case("cli_first_step_288k", "cli_run", DAM_288K, settings={"steps": 1, "warmup": 1, "repeats": 3},
         small={"scene": DAM_SMALL, "settings": {"warmup": 0, "repeats": 1}}, estimate_s=30.0,
         about="dfsph run of one step of the 288 k dam break: process start to the first step's end, and to the exit"),
    Case("cli_whole_5s_288k", "cli_run", DAM_288K, settings={"time": 5.0, "warmup": 1, "repeats": 3},
         small={"scene": DAM_SMALL, "settings": {"time": 0.012, "warmup": 0, "repeats": 1}}, estimate_s=45.0,
         about="dfsph run dam_break_288k --time 5: the process's wall time from its launch to its exit (issue 29: ≤ 3.5 s)"),
    Case("server_job_5s_288k", "server_job", DAM_288K, settings={"time": 5.0, "jobs": 4},
         small={"scene": DAM_SMALL, "settings": {"time": 0.012, "jobs": 2}}, estimate_s=45.0,
         about="the 288 k dam break's 5 s as a job on a running dfsph serve: POST to done (issue 29: ≤ 2.0 s)"),
    Case("loop_host_5s_288k", "loop_host", DAM_288K, settings={"time": 5.0, "repeats": 3},
         small={"scene": DAM_SMALL, "settings": {"time": 0.03, "repeats": 1, "real_steps": 1}}, estimate_s=30.0,
         about="the server's run loop's own host time for that job, its steps replayed (benchmarks/loop_host.py)"),
]

# ---------------------------------------------------------------- size: the largest run the card holds, as a user starts it
# a 2 × 1 × 1 m tank, a 1 m cube of fluid; the spacing is set by the measure (benchmarks/size.py), cells storage
SIZE_TANK = {"kind": "dam_break", "box": [2.0, 1.0, 1.0], "fluid": [1.0, 1.0, 1.0], "spacing": 0.01}
CELLS = {"neighbor_storage": "cells"}
SIZE = [
    Case("largest_cli", "largest_cli", SIZE_TANK, groups={"backend": CELLS}, settings={"target": 1e9, "steps": 5},
         small={"scene": DAM_SMALL | {"box": [2.0, 1.0, 1.0], "fluid": [1.0, 1.0, 1.0]}, "settings": {"target": 2000, "steps": 2}},
         estimate_s=300.0, about="dfsph run of a billion fluid particles (or what the card's free memory holds, if less): set-up, steps, memory"),
    Case("largest_server", "largest_server", SIZE_TANK, groups={"backend": CELLS}, settings={"target": 1e9, "steps": 2},
         small={"scene": DAM_SMALL | {"box": [2.0, 1.0, 1.0], "fluid": [1.0, 1.0, 1.0]}, "settings": {"target": 2000, "steps": 2}},
         estimate_s=300.0, about="the same as a job on a running dfsph serve (final_snapshot off): POST to done"),
]

SUITES: dict[str, list[Case]] = {"paper": PAPER, "pareto": PARETO, "stress": STRESS, "scale": SCALE, "lab": LAB, "accuracy": ACCURACY,
                                 "defaults": DEFAULTS, "boundary": BOUNDARY, "bodies": BODIES, "start": START, "size": SIZE}
ABOUT = {
    "size": "the largest run the card holds (a billion fluid particles on an H200) through dfsph run and a running server",
    "paper": "the seed paper's Tables 1–7 and Fig. 3 (the dam break pinned to 12 + 2 iterations; the sphere at rest)",
    "pareto": "run time against error on the sphere and the dam break, per warm start and threshold",
    "stress": "the largest stable Δt, long runs, thrown particles, violent initial velocities",
    "scale": "0.1 M to the largest dam break that fits: ms/step, ns and device bytes per particle",
    "lab": "the server's worker under REST pollers and viewer clients",
    "defaults": "a job that sets nothing against the former default and filtered started everywhere, settling included",
    "accuracy": "the dam break against Martin & Moyce / Koshizuka & Oka, the hydrostatic column, the force on a sphere, a box and a cylinder against size",
    "boundary": "the force on a sphere, a cube and a cylinder from 2 to 40 spacings deep and one spacing from a wall, per boundary pressure model",
    "bodies": "moving solids against theory: a floating box's draft and roll period, a released sphere's acceleration, a towed sphere's drag",
    "start": "a run as a user starts it, in fresh processes: imports, Warp's start, dfsph run to its first step and its end, a job on a running server",
}


def cases(suite: str, only: list[str] | None = None) -> list[Case]:
    if suite not in SUITES:
        raise KeyError(f"unknown suite {suite!r}: {', '.join(SUITES)}")
    out = [c for c in SUITES[suite] if not only or c.name in only]
    missing = set(only or []) - {c.name for c in out}
    if missing:
        raise KeyError(f"no case {sorted(missing)} in suite {suite!r}")
    return out
