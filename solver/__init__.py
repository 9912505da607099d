"""DFSPH in Warp: pure simulation (warp, numpy, pydantic). `Simulation(spec).step()`."""

import warp as _wp

# no banner on stdout: the CLI prints JSON there (warp 1.19 has no config.quiet any more; `-v` raises the level again)
_wp.config.log_level = _wp.LOG_WARNING

from . import scenes  # noqa: E402
from .config import Backend, CodeGen, FailurePolicy, JobSpec, Physics, SolverParams
from .errors import ConfigError, DeviceMemoryError, SimulationFailed, SolverError
from .simulation import Simulation, estimate_memory

__all__ = ["JobSpec", "Physics", "SolverParams", "Backend", "CodeGen", "FailurePolicy", "Simulation", "scenes",
           "estimate_memory", "ConfigError", "DeviceMemoryError", "SimulationFailed", "SolverError"]
