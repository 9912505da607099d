"""DFSPH in Warp: pure simulation (warp, numpy, pydantic). `Simulation(spec).step()`."""

import warp as _wp

_wp.config.quiet = True  # no banner on stdout: the CLI prints JSON there

from . import scenes  # noqa: E402
from .config import Backend, CodeGen, FailurePolicy, JobSpec, Physics, SolverParams
from .errors import ConfigError, DeviceMemoryError, SimulationFailed, SolverError
from .simulation import Simulation, estimate_memory

__all__ = ["JobSpec", "Physics", "SolverParams", "Backend", "CodeGen", "FailurePolicy", "Simulation", "scenes",
           "estimate_memory", "ConfigError", "DeviceMemoryError", "SimulationFailed", "SolverError"]
