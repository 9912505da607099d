"""A SPlisHSPlasH scene file mapped onto the lab's job: its scene description, physics, live parameters and length.

What the lab does not honour is refused (every reason at once, each naming its key), or run with a close
equivalent and a warning that says what was substituted (docs/splishsplash.md has the table).
"""

from __future__ import annotations

import os

import numpy as np

from . import lattices
from . import reader as r
from . import rigid_bodies as rb
from .animation_fields import animation_fields


class Refused(ValueError):
    """The scene needs what the lab lacks: `reasons`, one per setting, each naming its key."""

    def __init__(self, reasons: list[str]):
        self.reasons = reasons
        super().__init__("SPlisHSPlasH scene refused: " + "; ".join(reasons))


def is_splishsplash(data) -> bool:
    """A SPlisHSPlasH scene: a mapping with its `Configuration` (and no lab scene `kind`)."""
    return isinstance(data, dict) and "Configuration" in data and "kind" not in data and "scene" not in data


class _Notes:
    def __init__(self):
        self.refused: list[str] = []
        self.warnings: list[str] = []


def _items(data: dict, key: str) -> list[dict]:
    v = data.get(key) or []
    if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
        raise Refused([f"{key}: expected a list of mappings"])
    return v


def translate(data: dict, base: str | None = None, file: str | None = None) -> dict:
    """The lab job (a dict: scene, physics, params, and time where `stopAt` sets one) of a SPlisHSPlasH scene.

    `base`: the scene file's folder (model paths are relative to it); None for a scene sent to a server.
    Raises `Refused` naming every setting the lab does not honour."""
    n = _Notes()
    try:
        c = r.read_configuration(data.get("Configuration") or {})
    except ValueError as e:
        raise Refused([str(e)]) from None
    for key in sorted(set(data) - set(r.SECTIONS)):
        n.warnings.append(f"{key}: not a SPlisHSPlasH 2.19 section, ignored (as SPlisHSPlasH ignores it)")
    for key in c.unknown:
        n.warnings.append(f"Configuration.{key}: not a SPlisHSPlasH 2.19 setting, ignored (as SPlisHSPlasH ignores it)")
    d = 2.0 * c.particle_radius
    if c.particle_radius <= 0:
        n.refused.append(f"Configuration.particleRadius: must be positive, got {c.particle_radius:g}")
    if c.sim2d:
        n.refused.append("Configuration.sim2D: 2D simulations are not supported (the lab is 3D)")
    if c.script:
        n.refused.append(f"Configuration.scriptFile: Python scripts run during the simulation are not supported ({c.script})")
    _solver_settings(c, n)
    physics, params = _physics(data, c, n), _params(c, n)
    fluid_ids, fluids = _fluids(data, c, d, base, n)
    material, phase_of = _material(data, fluid_ids, n)
    physics.update(material)
    for f in fluids:  # each block's and model's fluid: its phase, where it is not the first fluid's
        fid = f.pop("_id")
        if phase_of.get(fid) is not None:
            f["phase"] = phase_of[fid]
    container, solids = _bodies(data, base, n)
    emission = _emitters(data, fluid_ids, n, phase_of)
    fields = animation_fields(data, physics.get("vorticity", 0.0) > 0, n.refused, n.warnings)
    if data.get("TargetVelocityMotorHingeJoints"):
        n.refused.append("TargetVelocityMotorHingeJoints: joints of dynamic rigid bodies are not supported")
    if not fluids and not emission.get("emitters") and not n.refused:
        n.refused.append("the scene has no fluid (no fluid blocks, models or emitters)")
    if n.refused:
        raise Refused(n.refused)
    scene = {"kind": "custom", "spacing": d, "container": container, "fluids": fluids, "solids": solids, **emission,
             "source": {"format": "splishsplash", "file": file, "warnings": n.warnings}}
    if fields:
        scene["animation_fields"] = fields
    if _still_bounds_overlap(solids, d):  # SPlisHSPlasH lets bodies overlap (walls sunk into a floor)
        scene["overlapping_solids"] = "allow"
        n.warnings.append("RigidBodies: still bodies that may overlap run as the lab's still solids with their boundary "
                          "particles' volumes summed together (scene.overlapping_solids: allow; docs/scenes.md, "
                          "'Overlapping solids'), as SPlisHSPlasH allows and sums them")
    if container is None:
        scene.update(container=open_domain(fluids, solids, d, emission.get("emitters", [])), open_domain=True)
        lo, hi = (", ".join(f"{v:.4g}" for v in scene["container"][k]) for k in ("lo", "hi"))
        n.warnings.append(f"RigidBodies: no container (no body with isWall or mapInvert): run as an open domain, the box "
                          f"({lo})–({hi}) around the scene's fluid and bodies; fluid that leaves it is removed and counted "
                          "(particles.lost), where SPlisHSPlasH's domain has no bounds")
    job = {"scene": scene, "physics": physics, "params": params}
    if c.stop_at > 0:
        job["time"] = c.stop_at
    return job


def _solver_settings(c: r.Configuration, n: _Notes) -> None:
    method = r.SIMULATION_METHODS.get(c.simulation_method)
    if method is None:
        n.refused.append(f"Configuration.simulationMethod: unknown method {c.simulation_method}")
    elif method != "DFSPH":
        n.warnings.append(f"Configuration.simulationMethod: {c.simulation_method} ({method}) run with DFSPH, "
                          "SPlisHSPlasH's DFSPH defaults (maxError 0.01 %, maxErrorV 0.1 %)")
        c.min_iterations, c.max_iterations, c.max_error = 2, 100, 0.01
        c.max_iterations_v, c.max_error_v, c.divergence_solver = 100, 0.1, True
    bh = r.BOUNDARY_METHODS.get(c.boundary_method)
    if bh is None:
        n.refused.append(f"Configuration.boundaryHandlingMethod: unknown method {c.boundary_method}")
    elif c.boundary_method != 0:
        n.warnings.append(f"Configuration.boundaryHandlingMethod: {c.boundary_method} ({bh}) run with the lab's boundary "
                          "particles (Akinci et al. 2012, half a spacing behind each surface)")
    for key, value in (("kernel", c.kernel), ("gradKernel", c.grad_kernel)):
        if value is not None and value not in (0, 4):
            n.warnings.append(f"Configuration.{key}: {value} ({r.KERNELS.get(value, 'unknown')}) run with the cubic spline")


def _physics(data: dict, c: r.Configuration, n: _Notes) -> dict:
    return {"gravity": list(c.gravity)}


def _params(c: r.Configuration, n: _Notes) -> dict:
    p = {"density_threshold": c.max_error / 100.0, "divergence_threshold": c.max_error_v / 100.0,
         "min_density_iterations": c.min_iterations, "max_density_iterations": c.max_iterations,
         "min_divergence_iterations": 1,  # hard-coded in SPlisHSPlasH's divergence solver
         "max_divergence_iterations": c.max_iterations_v, "divergence_solver": c.divergence_solver,
         "warm_start": "splishsplash"}
    for key, value in (("maxError", c.max_error), ("maxErrorV", c.max_error_v)):
        if not 0 < value < 100:
            n.refused.append(f"Configuration.DFSPH.{key}: {value:g} % is outside (0, 100) %")
    if c.min_iterations > c.max_iterations:
        n.refused.append("Configuration.DFSPH.minIterations: exceeds maxIterations")
    if c.cfl_method == 0:
        p.update(dt=c.time_step, adaptive_dt=False)
        if not 0 < c.time_step <= 0.1:
            n.refused.append(f"Configuration.timeStepSize: {c.time_step:g} s is outside (0, 0.1] s")
    elif c.cfl_method in (1, 2):
        # SPlisHSPlasH: Δt = cflFactor·0.4·2r/|v|max clamped to [cflMin, cflMax]; the lab: Δt = min(dt, max(dt_min, cfl·r/|v|max))
        cfl = 0.8 * c.cfl_factor
        p.update(adaptive_dt=True, cfl=cfl, dt=c.cfl_max, dt_min=c.cfl_min)
        if not 0 < cfl <= 1.0:
            n.refused.append(f"Configuration.cflFactor: {c.cfl_factor:g} gives the lab's cfl {cfl:g}, outside (0, 1]")
        if not 0 < c.cfl_min <= c.cfl_max <= 0.1:
            n.refused.append("Configuration.cflMinTimeStepSize, cflMaxTimeStepSize: need 0 < min ≤ max ≤ 0.1 s")
        n.warnings.append(
            f"Configuration.cflMethod: {c.cfl_method} ({'CFL' if c.cfl_method == 1 else 'CFL - iterations'}) run as the lab's "
            f"CFL step, Δt = min(cflMaxTimeStepSize, max(cflMinTimeStepSize, 0.8·cflFactor·r/|v|max)) from the last step's "
            "fastest particle (SPlisHSPlasH takes |v + Δt·a| and starts at timeStepSize; the lab starts at cflMaxTimeStepSize"
            + ("; the iteration-count rule of method 2 is not applied)" if c.cfl_method == 2 else ")"))
    else:
        n.refused.append(f"Configuration.cflMethod: unknown method {c.cfl_method}")
    return p


def _material(data: dict, fluid_ids: list[str], n: _Notes) -> tuple[dict, dict[str, str | None]]:
    """The physics of the fluids the blocks, emitters and models name, and each id's phase (None: the first fluid's,
    `Physics` itself; else the name of its entry in physics.phases). One id: one fluid, no phases."""
    mats = {m.get("id", "Fluid"): (i, m) for i, m in enumerate(_items(data, "Materials"))}
    used = list(dict.fromkeys(fluid_ids))
    if not used or used[0] not in mats:
        first = _one_material(0, {}, n, several=len(used) > 1)  # a fluid of no material: SPlisHSPlasH's defaults
    else:
        first = _one_material(*mats[used[0]], n, several=len(used) > 1)
    names = {used[0]: None} if used else {}
    if len(used) <= 1:
        return first, names
    phases, taken = [], {"fluid"}
    for fid in used[1:]:
        name = _phase_name(fid, taken)
        names[fid] = name
        if fid in mats:
            own = _one_material(*mats[fid], n, several=True)
        else:
            own = _one_material(0, {}, n, several=True)
        phases.append({"name": name, **{k: v for k, v in own.items() if k in PHASE_FIELDS}})
    first["phases"] = phases
    n.warnings.append(f"Materials: {len(used)} fluid phases ({', '.join(used)}) run as the lab's phases (physics.phases, "
                      f"{used[0]} the reference fluid of rest_density; docs/scenes.md, 'Several phases'): each its own rest "
                      "density, XSPH viscosity and micropolar coefficients, viscosity and vorticity summed over its own phase")
    return first, names


# SPlisHSPlasH 2.19's defaults for a material without a viscosity method: FluidModel::init selects the Standard model,
# whose coefficient starts at 0.01 (read back from the 2.19 wheel: DragTest's material, which names none)
DEFAULT_VISCOSITY_METHOD = 1
DEFAULT_STANDARD_VISCOSITY = 0.01

# what a phase of physics.phases holds (the rest is the scene's, or not built with several phases)
PHASE_FIELDS = ("rest_density", "viscosity", "vorticity", "vorticity_viscosity", "vorticity_inverse_inertia")


def _phase_name(fid: str, taken: set) -> str:
    """A material id as a phase name (letters, digits, _ . -, at most 40), unique among those given so far."""
    import re

    base = re.sub(r"[^A-Za-z0-9_.-]", "_", str(fid))[:36] or "phase"
    if not re.match(r"[A-Za-z0-9_]", base[0]):
        base = "_" + base[:35]
    name, k = base, 1
    while name in taken:
        name, k = f"{base}_{k}", k + 1
    taken.add(name)
    return name


def _one_material(i: int, m: dict, n: _Notes, several: bool = False) -> dict:
    """One material's physics in the lab's terms; `several`: it is one of several phases, where the implicit
    viscosity, surface tension and drag are not built (each left out, with a warning naming it)."""
    where = f"Materials.{i}"
    out = {"rest_density": float(m.get("density0", 1000.0))}
    # a material that names no method has SPlisHSPlasH's Standard viscosity, 0.01 (FluidModel::init sets method 1)
    method = int(m.get("viscosityMethod", DEFAULT_VISCOSITY_METHOD))
    name = r.VISCOSITY_METHODS.get(method)
    if name is None:
        n.refused.append(f"{where}.viscosityMethod: unknown method {method}")
    elif method == 0:
        out["viscosity"] = 0.0
    elif method == 1:
        nu = float((m.get("Standard viscosity") or {}).get("viscosity", m.get("viscosity", DEFAULT_STANDARD_VISCOSITY)))
        out["viscosity"] = min(max(nu, 0.0), 1.0)
        given = "" if "viscosityMethod" in m else " (not given: SPlisHSPlasH's default)"
        n.warnings.append(f"{where}.viscosityMethod: 1{given} (Standard, viscosity {nu:g}) run as the lab's XSPH viscosity with "
                          f"coefficient {out['viscosity']:g}")
    elif several:
        out["viscosity"] = 0.0
        n.warnings.append(f"{where}.viscosityMethod: {method} ({name}): the lab's implicit viscosity is not built for several "
                          "phases: this fluid runs without viscosity")
    else:
        _implicit_viscosity(m, method, name, where, out, n)
    if several and int(m.get("surfaceTensionMethod", 0) or 0) != 0:
        n.warnings.append(f"{where}.surfaceTensionMethod: {m.get('surfaceTensionMethod')}: the lab's surface tension is not "
                          "built for several phases: left out")
    else:
        _surface_tension(m, where, out, n)
    _vorticity(m, where, out, n)
    if several and int(m.get("dragMethod", 0) or 0) != 0:
        n.warnings.append(f"{where}.dragMethod: {m.get('dragMethod')}: the lab's drag is not built for several phases: left out")
    else:
        _drag(m, where, out, n)
    v = int(m.get("elasticityMethod", 0) or 0)
    if v != 0:
        n.refused.append(f"{where}.elasticityMethod: {v} ({r.ELASTICITY_METHODS.get(v, 'unknown')}): elastic solids is not supported")
    return out


# SPlisHSPlasH's dragMethod → the lab's `physics.drag.method`; both models' `drag` defaults to 0.01 there
DRAG_MODELS = {1: "macklin2014", 2: "gissler2017"}
DRAG_DEFAULT = 0.01


def _drag(m: dict, where: str, out: dict, n: _Notes) -> None:
    """Macklin et al. 2014 (1) and Gissler et al. 2017 (2) run as they are (solver/drag.py), their `drag` from the model's own
    section or the material; the air at rest, as SPlisHSPlasH has it."""
    method = int(m.get("dragMethod", 0) or 0)
    if method == 0:
        return
    if method not in DRAG_MODELS:
        n.refused.append(f"{where}.dragMethod: {method} (unknown): drag of this model is not supported")
        return
    own = m.get(r.DRAG_METHODS[method]) if isinstance(m.get(r.DRAG_METHODS[method]), dict) else {}
    k = float(own.get("drag", m.get("drag", DRAG_DEFAULT)))
    if not 0.0 <= k <= 1e6:
        n.refused.append(f"{where}.drag: {k:g} is outside the lab's range 0–1e6")
        return
    out["drag"] = {"method": DRAG_MODELS[method], "coefficient": k}


WEILER_2018 = 6
# Viscosity_Weiler2018's defaults in SPlisHSPlasH 2.19: viscosity, viscosityBoundary, viscoMaxIter, viscoMaxError
WEILER_DEFAULTS = {"viscosity": 0.01, "viscosityBoundary": 0.0, "viscoMaxIter": 100, "viscoMaxError": 0.01}


def _implicit_viscosity(m: dict, method: int, name: str, where: str, out: dict, n: _Notes) -> None:
    """Weiler et al. 2018 (6) runs as it is; Bender 2017 (2), Peer 2015/2016 (3, 4) and Takahashi 2015 (5), the other
    implicit models, run with it, their own `viscosity`, `viscoMaxIter` and `viscoMaxError` (a warning says so)."""
    own = m.get(name) if isinstance(m.get(name), dict) else {}

    def key(k):  # the model's own section (SPlisHSPlasH 2.19's namespaced files), else the material's flat key
        return own.get(k, m.get(k, WEILER_DEFAULTS[k]))

    settings = {"kinematic": float(key("viscosity")), "boundary": float(key("viscosityBoundary")) if method == WEILER_2018 else 0.0,
                "max_iterations": int(key("viscoMaxIter")), "tolerance": float(key("viscoMaxError"))}
    out["viscosity"] = 0.0  # the lab's XSPH term off: the implicit one alone, as SPlisHSPlasH runs one model
    out["implicit_viscosity"] = settings
    checks = (("viscosity", 0.0 <= settings["kinematic"] <= 1e4), ("viscosityBoundary", 0.0 <= settings["boundary"] <= 1e4),
              ("viscoMaxError", 0.0 < settings["tolerance"] < 1.0), ("viscoMaxIter", 1 <= settings["max_iterations"] <= 10000))
    for k, ok in checks:
        if not ok:
            n.refused.append(f"{where}.{k}: {key(k):g} is outside the lab's range (viscosity, viscosityBoundary 0–1e4 m²/s, "
                             "viscoMaxError in (0, 1), viscoMaxIter 1–10000)")
    if method != WEILER_2018:
        n.warnings.append(f"{where}.viscosityMethod: {method} ({name}, viscosity {settings['kinematic']:g}) run as the lab's "
                          f"implicit viscosity, Weiler et al. 2018's, with ν = {settings['kinematic']:g} m²/s, no wall term "
                          f"(viscosityBoundary 0), viscoMaxIter {settings['max_iterations']}, viscoMaxError {settings['tolerance']:g}")


AKINCI_2013 = 2
JESKE_2023 = 4
SURFACE_TENSION_DEFAULT = 0.05  # SPlisHSPlasH's SurfaceTensionBase default


def _surface_tension(m: dict, where: str, out: dict, n: _Notes) -> None:
    """Akinci et al. 2013 (2) runs as it is; Becker 2007 (1), He 2014 (3) and Zorilla 2020 (5) run as it, with their
    `surfaceTension` as its γ; Jeske 2023 (4), an implicit model whose coefficient is of another scale, is refused."""
    method = int(m.get("surfaceTensionMethod", 0) or 0)
    if method == 0:
        return
    name = r.SURFACE_TENSION_METHODS.get(method)
    if name is None:
        n.refused.append(f"{where}.surfaceTensionMethod: {method} (unknown): surface tension of this model is not supported")
        return
    own = m.get(name) if isinstance(m.get(name), dict) else {}
    gamma = float(own.get("surfaceTension", m.get("surfaceTension", SURFACE_TENSION_DEFAULT)))
    boundary = float(own.get("surfaceTensionBoundary", m.get("surfaceTensionBoundary", 0.0)) or 0.0)
    if method == JESKE_2023:  # an implicit model: its coefficient (125–9 000 in the shipped scenes) is of another scale
        out["surface_tension"] = SURFACE_TENSION_DEFAULT
        n.warnings.append(f"{where}.surfaceTensionMethod: {method} ({name}, surfaceTension {gamma:g}) run as the lab's surface "
                          f"tension, Akinci et al. 2013's, with SPlisHSPlasH's default γ = {SURFACE_TENSION_DEFAULT:g} (the implicit "
                          "model's coefficient has no counterpart in Akinci's)")
    else:
        out["surface_tension"] = gamma
    if method not in (AKINCI_2013, JESKE_2023):
        n.warnings.append(f"{where}.surfaceTensionMethod: {method} ({name}, surfaceTension {gamma:g}) run as the lab's surface "
                          f"tension, Akinci et al. 2013's cohesion and curvature with γ = {gamma:g}")
    if boundary > 0:
        n.warnings.append(f"{where}.surfaceTensionBoundary: {boundary:g}: adhesion to the boundary is not modelled (left out)")


MICROPOLAR = 1
# MicropolarModel_Bender2017's keys, the lab's fields and SPlisHSPlasH's defaults
MICROPOLAR_KEYS = (("vorticity", "vorticity", 0.01), ("viscosityOmega", "vorticity_viscosity", 0.1),
                   ("inertiaInverse", "vorticity_inverse_inertia", 0.5))


def _vorticity(m: dict, where: str, out: dict, n: _Notes) -> None:
    """The micropolar model (1) runs as it is (solver/micropolar.py, its three coefficients from the model's own section,
    "Bender et al. 2017", or the material); vorticity confinement (2) and Liu et al. 2021 (3) are refused."""
    method = int(m.get("vorticityMethod", 0) or 0)
    if method == 0:
        return
    if method != MICROPOLAR:
        n.refused.append(f"{where}.vorticityMethod: {method} ({r.VORTICITY_METHODS.get(method, 'unknown')}): only the "
                         "micropolar model (1, Bender et al. 2017) is supported (this one's force and coefficient differ)")
        return
    own = m.get("Bender et al. 2017") if isinstance(m.get("Bender et al. 2017"), dict) else {}
    for key, field, default in MICROPOLAR_KEYS:
        try:
            value = r._number(own.get(key, m.get(key, default)), f"{where}.{key}")
        except ValueError as e:
            n.refused.append(str(e))
            continue
        top = 1.0 if key == "viscosityOmega" else 1e3
        if not 0 <= value <= top:
            n.refused.append(f"{where}.{key}: {value:g} is outside [0, {top:g}]")
        out[field] = value


def _fluids(data: dict, c: r.Configuration, d: float, base, n: _Notes) -> tuple[list[str], list[dict]]:
    ids, out = [], []
    for i, b in enumerate(_items(data, "FluidBlocks")):
        where = f"FluidBlocks.{i}"
        ids.append(b.get("id", "Fluid"))
        mode = int(b.get("denseMode", 0))
        if mode not in (0, 1, 2):
            n.refused.append(f"{where}.denseMode: {mode}: SPlisHSPlasH's lattices are 0 (cubic), 1 and 2 (hexagonal)")
            continue
        if np.any(r._vec(b.get("initialAngularVelocity"), (0, 0, 0), f"{where}.initialAngularVelocity") != 0):
            n.refused.append(f"{where}.initialAngularVelocity: a block's initial rotation is not supported")
        block = _block(b, d, where, n) if mode == 0 else _dense_block(b, mode, d, where, n)
        if block is not None:
            block["velocity"] = r._vec(b.get("initialVelocity"), (0, 0, 0), f"{where}.initialVelocity").tolist()
            block["_id"] = ids[-1]  # its material (the phase, once the materials are read)
            out.append(block)
    ids += [e.get("id", "Fluid") for e in _items(data, "Emitters")]
    for i, m in enumerate(_items(data, "FluidModels")):
        ids.append(m.get("id", "Fluid"))
        model = _model(m, base, f"FluidModels.{i}", n)
        if model is not None:
            model["_id"] = ids[-1]
            out.append(model)
    return ids, out


def _model(m: dict, base, where: str, n: _Notes) -> dict | None:
    """A fluid model: a particle file's positions as SPlisHSPlasH moves them (PartioReaderWriter::readParticles:
    x' = R·(scale[0]·x) + translation), or a closed mesh filled (SPlisHSPlasH samples OBJ and PLY meshes)."""
    name = m.get("particleFile") or m.get("samplesFile")
    if not name:
        n.refused.append(f"{where}.particleFile: missing")
        return None
    path = r.model_path(str(name), base)
    tf = r.transform_of(m, where)
    if np.any(r._vec(m.get("initialAngularVelocity"), (0, 0, 0), f"{where}.initialAngularVelocity") != 0):
        n.refused.append(f"{where}.initialAngularVelocity: a model's initial rotation is not supported")
    velocity = r._vec(m.get("initialVelocity"), (0, 0, 0), f"{where}.initialVelocity").tolist()
    suffix = path.rsplit(".", 1)[-1].lower()
    label = f"fluid{where.rsplit('.', 1)[1]}"
    if suffix in ("obj", "ply"):
        try:
            shape = _shape(path, tf)
        except ValueError as e:
            n.refused.append(f"{where}: {e}")
            return None
        n.warnings.append(f"{where}.particleFile: the mesh {os.path.basename(path)} filled on the lab's lattice (SPlisHSPlasH "
                          "samples it with its own volume sampling: the counts differ)")
        return {"name": label, "shape": shape, "velocity": velocity}
    if suffix not in ("bgeo", "vtk"):
        n.refused.append(f"{where}.particleFile: {os.path.basename(path)}: particle files are .bgeo or .vtk (meshes .obj, .ply)")
        return None
    if not np.allclose(tf.scale, tf.scale[0], rtol=0, atol=0):
        n.warnings.append(f"{where}.scale: {tf.scale.tolist()}: a particle file is scaled by its first component only, as "
                          "SPlisHSPlasH scales it")
    axis = tf.axis if float(np.linalg.norm(tf.axis)) > 0 else np.array([1.0, 0.0, 0.0])
    return {"name": label, "velocity": velocity,
            "shape": {"type": "particles", "path": path, "scale": float(tf.scale[0]), "axis": axis.tolist(),
                      "angle": tf.angle, "translate": tf.translation.tolist()}}


def _block_corners(b: dict, where: str) -> tuple[np.ndarray, np.ndarray]:
    """A block's transformed corners minX = scale ⊙ start + translation, maxX likewise, in single precision as the pip
    wheel computes them (its Real is float: L/d = 12.5 exactly at r = 0.04 and L = 1 rounds up there, where double
    precision gives 12.4999…)."""
    lo0 = r._vec(b.get("start"), (0, 0, 0), f"{where}.start")
    hi0 = r._vec(b.get("end"), (0, 0, 0), f"{where}.end")
    scale = r._vec(b.get("scale"), (1, 1, 1), f"{where}.scale")
    t = r._vec(b.get("translation"), (0, 0, 0), f"{where}.translation")
    f = np.float32
    return scale.astype(f) * lo0.astype(f) + t.astype(f), scale.astype(f) * hi0.astype(f) + t.astype(f)


def _empty(where: str, n: _Notes) -> None:
    n.warnings.append(f"{where}: empty at this particle radius (fewer than two points on an axis), left out as SPlisHSPlasH does")


def _dense_block(b: dict, mode: int, d: float, where: str, n: _Notes) -> dict | None:
    """A block of denseMode 1 or 2: SPlisHSPlasH's own positions, given one by one (`lattices.dense_block`)."""
    lo32, hi32 = _block_corners(b, where)
    pos = lattices.dense_block(mode, lo32, hi32, d)
    if len(pos) == 0:
        _empty(where, n)
        return None
    return {"name": f"block{where.rsplit('.', 1)[1]}", "shape": {"type": "particles", "positions": pos.tolist()}}


def _block(b: dict, d: float, where: str, n: _Notes) -> dict | None:
    """A block filled as SPlisHSPlasH fills one (SimulatorBase::createFluidBlocks, denseMode 0): round(L/d) − 1 points per
    axis at minX + d, minX + 2d, …, L the block's transformed size, minX its transformed lower corner."""
    lo32, hi32 = _block_corners(b, where)
    counts, _, _ = lattices.counts_and_shifts(0, lo32, hi32, d)  # C++'s round takes halves away from zero
    lo = lo32.astype(np.float64)
    if min(counts) <= 1:  # SPlisHSPlasH skips such a block ("FluidBlock ... is empty")
        _empty(where, n)
        return None
    origin = lo + 0.5 * d  # lattice points origin + (i + ½)·d = lo + (i + 1)·d
    box_hi = origin + np.asarray(counts) * d
    return {"name": f"block{where.rsplit('.', 1)[1]}", "origin": origin.tolist(),
            "shape": {"type": "box", "lo": origin.tolist(), "hi": box_hi.tolist()}}


def _bodies(data: dict, base, n: _Notes) -> tuple[dict | None, list[dict]]:
    container, solids = None, []
    items = _items(data, "RigidBodies")
    pbd = rb.pbd_runs(items)
    for i, b in enumerate(items):
        where = f"RigidBodies.{i}"
        dynamic = rb.is_dynamic(b, pbd)
        if b.get("isAnimated"):
            n.refused.append(f"{where}.isAnimated: animated bodies are not supported")
            continue
        path = b.get("geometryFile")
        if not path:
            n.refused.append(f"{where}.particleFile: boundary samples from a file without a geometryFile are not supported"
                             if b.get("particleFile") else f"{where}.geometryFile: missing")
            continue
        if b.get("particleFile"):  # SPlisHSPlasH's samples of the same geometry: the lab samples it its own way
            n.warnings.append(f"{where}.particleFile: {os.path.basename(str(b['particleFile']))} run as the lab's own sampling of "
                              f"its geometryFile {os.path.basename(str(path))} (boundary particles: docs/scenes.md, 'Set-up')")
        try:
            shape = _shape(r.model_path(path, base), r.transform_of(b, where))
        except ValueError as e:
            n.refused.append(f"{where}: {e}")
            continue
        if b.get("mapInvert") or b.get("isWall"):  # the fluid inside it: the tank
            if dynamic:
                n.refused.append(f"{where}.isDynamic: a container that moves (isWall or mapInvert) is not supported"
                                 + ("" if "isDynamic" in b else " (a body without isDynamic is dynamic once one body is)"))
                continue
            if container is not None:
                n.refused.append(f"{where}: a second container (isWall or mapInvert) is not supported")
                continue
            container = shape
        else:
            solid = {"name": f"body{i}", "shape": shape, "measure": True}
            if dynamic:
                body = rb.body_spec(b, where, n.refused, n.warnings)
                if body is None:
                    continue
                solid["body"] = body
            solids.append(solid)
    return container, solids


# an open scene's domain: the bounds of its fluid and bodies, grown by this fraction of their largest extent (at least
# OPEN_MARGIN_SPACINGS spacings); what leaves it is removed, as SPlisHSPlasH's unbounded domain never removes it
OPEN_MARGIN = 0.25
OPEN_MARGIN_SPACINGS = 4


def open_domain(fluids: list[dict], solids: list[dict], d: float, emitters: list[dict] = ()) -> dict:
    """The box an open scene (no container: a floor only, or nothing) runs in."""
    boxes = [_bounds(f["shape"]) for f in fluids] + [_bounds(s["shape"]) for s in solids] + [_emitter_bounds(e, d) for e in emitters]
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    margin = max(OPEN_MARGIN * float(np.max(hi - lo)), OPEN_MARGIN_SPACINGS * d)
    return {"type": "box", "lo": (lo - margin).tolist(), "hi": (hi + margin).tolist()}


def _still_bounds_overlap(solids: list[dict], d: float) -> bool:
    """Do the bounds of two still solids share volume (touching aside)? Only then may they overlap."""
    boxes = [_bounds(s["shape"]) for s in solids if "body" not in s]
    tol = 1e-6 * d
    return any(np.all(a[0] < b[1] - tol) and np.all(b[0] < a[1] - tol) for i, a in enumerate(boxes) for b in boxes[i + 1:])


def _emitter_bounds(e: dict, d: float) -> tuple[np.ndarray, np.ndarray]:
    """The space in front of an emitter that it clears (as a box round its region)."""
    from ..emitter_spec import EmitterSpec

    centre, half = EmitterSpec.model_validate(e).region(d)
    return centre - float(half.max()), centre + float(half.max())


def _bounds(shape: dict) -> tuple[np.ndarray, np.ndarray]:
    if shape["type"] == "box":
        return np.asarray(shape["lo"], dtype=np.float64), np.asarray(shape["hi"], dtype=np.float64)
    if shape["type"] == "particles":
        from ..scene_file import ParticleFile

        return ParticleFile.model_validate(shape).shape().bounds()
    if shape.get("vertices") is not None:
        v = np.asarray(shape["vertices"], dtype=np.float64)
        return v.min(0), v.max(0)
    v, _ = _mesh_data(shape["path"])
    v = v * shape["scale"] + np.asarray(shape["translate"])
    return v.min(0), v.max(0)


def _shape(path: str, tf: r.Transform) -> dict:
    """A body's shape in the lab's terms: a box when it is the unit box kept axis-aligned, else a mesh (its file,
    scaled and moved, or its vertices transformed where it is rotated or scaled unevenly)."""
    if np.any(tf.scale <= 0):
        raise ValueError(f"scale {tf.scale.tolist()} must be positive on every axis")
    if r.is_unit_box(path) and tf.axis_aligned():
        corners = tf.apply(np.array([[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]]))
        return {"type": "box", "lo": corners.min(0).tolist(), "hi": corners.max(0).tolist()}
    uniform = bool(np.allclose(tf.scale, tf.scale[0], rtol=0, atol=0))
    rotated = not np.allclose(tf.rotation(), np.eye(3), rtol=0, atol=1e-15)
    if uniform and not rotated:
        return {"type": "mesh", "path": path, "scale": float(tf.scale[0]), "translate": tf.translation.tolist(), "repair": "warn"}
    vertices, faces = _mesh_data(path)
    moved = tf.apply(vertices)
    return {"type": "mesh", "vertices": moved.tolist(), "faces": faces.tolist(), "repair": "warn"}


def _mesh_data(path: str) -> tuple[np.ndarray, np.ndarray]:
    if r.is_unit_box(path):
        v = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
        f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
        return v, f
    from ..geometry import load_mesh

    m = load_mesh(path, "warn")
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


# SPlisHSPlasH's defaults: an emitter's (EmitterParameterObject), a material's emitter keys (MaterialParameterObject;
# SimulatorBase takes 10 000 slots for a fluid without a material)
EMITTER_TYPES = {0: "box", 1: "circle"}
MAX_EMITTER_PARTICLES = 10000


def _emitters(data: dict, fluid_ids: list[str], n: _Notes, phase_of: dict | None = None) -> dict:
    """SPlisHSPlasH's `Emitters` as the lab's `scene.emitters`, each with its fluid's phase, with its materials'
    `maxEmitterParticles` (`emitter_slots`: their sum over the emitting fluids, as each fluid model reserves its own) and
    `emitterReuseParticles` with `emitterBoxMin/Max` (`emitter_recycle`)."""
    phase_of = phase_of or {}
    items = _items(data, "Emitters")
    if not items:
        return {}
    out = []
    for i, e in enumerate(items):
        where = f"Emitters.{i}"
        kind = int(e.get("type", 0))
        if kind not in EMITTER_TYPES:
            n.refused.append(f"{where}.type: {kind}: emitters are 0 (box) or 1 (circle)")
            continue
        try:
            spec = {"name": f"emitter{i}", "shape": EMITTER_TYPES[kind],
                    "position": r._vec(e.get("translation"), (0, 0, 0), f"{where}.translation").tolist(),
                    "axis": r._vec(e.get("rotationAxis"), (0, 0, 1), f"{where}.rotationAxis").tolist(),
                    "angle": r._number(e.get("rotationAngle", 0.0), f"{where}.rotationAngle"),
                    # unsigned ints in SPlisHSPlasH: a fractional width (16.67 in WaterBell) is cut, as its JSON reader cuts it
                    "width": int(r._number(e.get("width", 5), f"{where}.width")),
                    "height": int(r._number(e.get("height", 5), f"{where}.height")),
                    "speed": r._number(e.get("velocity", 1.0), f"{where}.velocity"),
                    "start": r._number(e.get("emitStartTime", 0.0), f"{where}.emitStartTime")}
        except ValueError as err:
            n.refused.append(str(err))
            continue
        end = e.get("emitEndTime")
        if end is not None:
            spec["end"] = r._number(end, f"{where}.emitEndTime")
        if spec["speed"] <= 0 or spec["width"] < 1 or spec["height"] < 1:
            n.refused.append(f"{where}: needs velocity > 0, width ≥ 1 and height ≥ 1")
            continue
        if phase_of.get(e.get("id", "Fluid")) is not None:
            spec["phase"] = phase_of[e.get("id", "Fluid")]
        out.append(spec)
    n.warnings.append("Emitters: SPlisHSPlasH's housing around each emitter (a boundary box or cylinder, open ahead) is not "
                      "built: the lab clears the space in front of the emitter as SPlisHSPlasH does, but fluid can pass behind it")
    mats = {m.get("id", "Fluid"): m for m in _items(data, "Materials")}
    emitting = [mats.get(fid, {}) for fid in dict.fromkeys(e.get("id", "Fluid") for e in items)]
    res = {"emitters": out, "emitter_slots": max(1, sum(int(m.get("maxEmitterParticles", MAX_EMITTER_PARTICLES)) for m in emitting))}
    reusing = [m for m in emitting if m.get("emitterReuseParticles")]
    m = reusing[0] if reusing else {}
    if len(set(phase_of.values())) > 1 and reusing:
        n.warnings.append("Materials.emitterReuseParticles: the box emitterBoxMin/Max removes the fluid of every phase that "
                          "leaves it (SPlisHSPlasH: only its own fluid's)" + (", the first such material's box" if len(reusing) > 1 else ""))
    if m.get("emitterReuseParticles"):
        lo = r._vec(m.get("emitterBoxMin"), (-1, -1, -1), "Materials.emitterBoxMin")
        hi = r._vec(m.get("emitterBoxMax"), (1, 1, 1), "Materials.emitterBoxMax")
        if np.all(hi > lo):
            res["emitter_recycle"] = {"type": "box", "lo": lo.tolist(), "hi": hi.tolist()}
        else:
            n.refused.append("Materials.emitterBoxMin, emitterBoxMax: the box must have max > min on every axis")
    return res
