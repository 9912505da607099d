"""Errors the solver reports to its callers (CLI, server): each carries a one-line message."""


class SolverError(Exception):
    """Base class: something the user can act on, reported as one line."""


class ConfigError(SolverError, ValueError):
    """A job spec that cannot be simulated (bad geometry, unknown scene, …)."""


class DeviceMemoryError(SolverError):
    """The scene would not fit the device's memory (estimated before allocating)."""


class SimulationFailed(SolverError):
    """The state became non-finite or exploded: the run stops, the numbers are not garbage."""

    def __init__(self, reason: str, step: int):
        super().__init__(f"simulation failed at step {step}: {reason}")
        self.reason = reason
        self.step = step
        self.records: list = []  # `Simulation.advance`: the records of the batch's steps before the failing one
