"""A SPlisHSPlasH 2.x scene file read as it is, with SPlisHSPlasH's own defaults and conventions.

The defaults are SPlisHSPlasH 2.19's (Simulation.cpp, TimeManager.cpp, TimeStepDFSPH.cpp, SceneParameterObjects.cpp);
docs/splishsplash.md lists them. Every key a shipped scene uses is classified here: read (and honoured or refused by
`translate`), or only for output and rendering (ignored: it changes no result).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

SECTIONS = ("Configuration", "Materials", "FluidBlocks", "FluidModels", "RigidBodies", "Emitters", "AnimationFields",
            "Simulation", "TargetVelocityMotorHingeJoints")

SIMULATION_METHODS = {0: "WCSPH", 1: "PCISPH", 2: "PBF", 3: "IISPH", 4: "DFSPH", 5: "Projective Fluids", 6: "ICSPH"}
BOUNDARY_METHODS = {0: "Akinci et al. 2012", 1: "Koschier and Bender 2017", 2: "Bender et al. 2019", 3: "Nogina-Sellan 2026"}
VISCOSITY_METHODS = {0: "None", 1: "Standard", 2: "Bender and Koschier 2017", 3: "Peer et al. 2015", 4: "Peer et al. 2016",
                     5: "Takahashi et al. 2015 (improved)", 6: "Weiler et al. 2018"}
SURFACE_TENSION_METHODS = {0: "None", 1: "Becker and Teschner 2007", 2: "Akinci et al. 2013", 3: "He et al. 2014",
                           4: "Jeske et al. 2023", 5: "Zorilla, Ritter, et al. 2020"}
VORTICITY_METHODS = {0: "None", 1: "Micropolar model (Bender et al. 2017)", 2: "Vorticity confinement", 3: "Liu et al. 2021"}
DRAG_METHODS = {0: "None", 1: "Macklin et al. 2014", 2: "Gissler et al. 2017"}
ELASTICITY_METHODS = {0: "None", 1: "Becker et al. 2009", 2: "Peer et al. 2018", 3: "Kugelstadt et al. 2021", 4: "Kee et al. 2023"}
KERNELS = {0: "cubic spline", 1: "Wendland quintic C2", 2: "Poly6", 3: "Spiky", 4: "precomputed cubic spline"}

# keys that only steer SPlisHSPlasH's viewer, its output files or its GUI: they change no result
OUTPUT_KEYS = {
    "Configuration": {"cameraPosition", "cameraLookat", "pause", "pauseAt", "numberOfStepsPerRenderUpdate", "particleAttributes",
                      "renderWalls", "colorMapType", "renderMaxVelocity", "renderMinVelocity", "enablePartioExport",
                      "enableVTKExport", "enableRigidBodyExport", "enableRigidBodyVTKExport", "dataExportFPS",
                      "enableStateExport", "stateExportFPS", "enableObjectSplitting", "enableZSort", "sceneScale",
                      "enableAsyncExport", "enableTemporalSmoothing"},
    "Materials": {"colorMapType", "colorField", "renderMinValue", "renderMaxValue"},
    "RigidBodies": {"color", "mapThickness", "mapResolution", "samplingMode", "tubeMapOrder", "invertSDF", "id",
                    "collisionObjectType", "collisionObjectScale", "restitution", "friction", "testMesh", "tag",
                    "boundingBoxMin", "boundingBoxMax", "mapInvert", "isWall"},
    "FluidBlocks": {"visMeshFile", "id"},
    "FluidModels": {"visMeshFile", "id", "resolutionSDF", "invert"},
}


@dataclass
class Transform:
    """x' = R·(scale ⊙ x) + translation (SPlisHSPlasH's order), R from an axis and an angle [rad]."""

    translation: np.ndarray
    scale: np.ndarray
    axis: np.ndarray
    angle: float

    def rotation(self) -> np.ndarray:
        n = float(np.linalg.norm(self.axis))
        if self.angle == 0.0 or n == 0.0:
            return np.eye(3)
        a = self.axis / n
        k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        return np.eye(3) + math.sin(self.angle) * k + (1.0 - math.cos(self.angle)) * (k @ k)

    def apply(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points, dtype=np.float64) * self.scale) @ self.rotation().T + self.translation

    def axis_aligned(self) -> bool:
        """Does R map each coordinate axis onto one (a rotation by multiples of 90° about a coordinate axis)?"""
        r = np.abs(self.rotation())
        return bool(np.all((r < 1e-9) | (r > 1 - 1e-9)))


def _vec(v, default, where: str) -> np.ndarray:
    if v is None:
        return np.asarray(default, dtype=np.float64)
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.size == 1:  # a scalar scale, as some files give it
        a = np.repeat(a, 3)
    if a.size != 3 or not np.all(np.isfinite(a)):
        raise ValueError(f"{where}: expected three finite numbers, got {v!r}")
    return a


def transform_of(item: dict, where: str) -> Transform:
    return Transform(_vec(item.get("translation"), (0, 0, 0), f"{where}.translation"),
                     _vec(item.get("scale"), (1, 1, 1), f"{where}.scale"),
                     _vec(item.get("rotationAxis"), (1, 0, 0), f"{where}.rotationAxis"),
                     float(item.get("rotationAngle", 0.0) or 0.0))


@dataclass
class Configuration:
    particle_radius: float = 0.025
    time_step: float = 0.001
    stop_at: float = -1.0
    gravity: tuple = (0.0, -9.81, 0.0)
    simulation_method: int = 4
    boundary_method: int = 2
    cfl_method: int = 1
    cfl_factor: float = 0.5
    cfl_min: float = 0.0001
    cfl_max: float = 0.005
    sim2d: bool = False
    kernel: int | None = None
    grad_kernel: int | None = None
    script: str | None = None
    # DFSPH's own (TimeStepDFSPH.cpp): percent of ρ0
    min_iterations: int = 2
    max_iterations: int = 100
    max_error: float = 0.01
    max_iterations_v: int = 100
    max_error_v: float = 0.1
    divergence_solver: bool = True
    unknown: list = field(default_factory=list)


CONFIGURATION_KEYS = {"particleRadius", "timeStepSize", "stopAt", "gravitation", "simulationMethod", "boundaryHandlingMethod",
                      "cflMethod", "cflFactor", "cflMinTimeStepSize", "cflMaxTimeStepSize", "sim2D", "kernel", "gradKernel",
                      "scriptFile", "enableDivergenceSolver", "maxError", "maxErrorV", "minIterations", "maxIterations",
                      "maxIterationsV"}
SOLVER_NAMESPACES = {"DFSPH", "WCSPH", "PCISPH", "PBF", "IISPH", "ICSPH", "Projective Fluids"}


def read_configuration(c: dict) -> Configuration:
    if not isinstance(c, dict):
        raise ValueError("Configuration: expected a mapping")
    out = Configuration()
    num = {"particleRadius": "particle_radius", "timeStepSize": "time_step", "stopAt": "stop_at", "cflFactor": "cfl_factor",
           "cflMinTimeStepSize": "cfl_min", "cflMaxTimeStepSize": "cfl_max"}
    for key, attr in num.items():
        if key in c:
            setattr(out, attr, _number(c[key], f"Configuration.{key}"))
    ints = {"simulationMethod": "simulation_method", "boundaryHandlingMethod": "boundary_method", "cflMethod": "cfl_method",
            "kernel": "kernel", "gradKernel": "grad_kernel"}
    for key, attr in ints.items():
        if key in c:
            setattr(out, attr, int(_number(c[key], f"Configuration.{key}")))
    if "gravitation" in c:
        out.gravity = tuple(float(v) for v in _vec(c["gravitation"], None, "Configuration.gravitation"))
    out.sim2d = bool(c.get("sim2D", False))
    out.script = c.get("scriptFile") or None
    # DFSPH's settings: in its namespace (2.13 and later), or at the top level (earlier files)
    dfsph = dict(c)
    if isinstance(c.get("DFSPH"), dict):
        dfsph.update(c["DFSPH"])
    solver = {"minIterations": "min_iterations", "maxIterations": "max_iterations", "maxIterationsV": "max_iterations_v"}
    for key, attr in solver.items():
        if key in dfsph:
            setattr(out, attr, int(_number(dfsph[key], f"Configuration.DFSPH.{key}")))
    for key, attr in {"maxError": "max_error", "maxErrorV": "max_error_v"}.items():
        if key in dfsph:
            setattr(out, attr, _number(dfsph[key], f"Configuration.DFSPH.{key}"))
    if "enableDivergenceSolver" in dfsph:
        out.divergence_solver = bool(dfsph["enableDivergenceSolver"])
    out.unknown = sorted(k for k in c if k not in CONFIGURATION_KEYS | SOLVER_NAMESPACES | OUTPUT_KEYS["Configuration"])
    return out


def _number(v, where: str) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected a number, got {v!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{where}: expected a finite number, got {v!r}")
    return x


def model_path(path: str, base: str | None) -> str:
    """A model file named in the scene: relative paths are relative to the scene file's folder; without one (a scene
    sent to a server), the file's name alone, looked up in the server's mesh folder."""
    if os.path.isabs(path):
        return path
    if base is None:
        return os.path.basename(path.replace("\\", "/"))
    return os.path.normpath(os.path.join(base, path))


def is_unit_box(path: str) -> bool:
    """SPlisHSPlasH's UnitBox.obj (its data/models): the cube [−0.5, 0.5]³, taken as a box without reading the file."""
    return os.path.basename(path.replace("\\", "/")) == "UnitBox.obj"
