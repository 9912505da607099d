"""Request bodies of the REST API, built from the solver's pydantic models (one source of truth)."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, JsonValue, StringConstraints, create_model
from pydantic.fields import FieldInfo

from solver import JobSpec, SolverParams

from .jobs import DEFAULT_CHECKPOINT_INTERVAL

MAX_INTERVAL = 10_000_000
JOB_EXTRA_FIELDS = ("snapshot_interval", "checkpoint_interval")


EXAMPLE_JOB = {"scene": {"kind": "hydrostatic", "spacing": 0.1, "box": [0.5, 1.0, 0.5], "fluid_height": 0.5},
               "params": {"density_threshold": 1e-4}, "steps": 20, "snapshot_interval": 10}


class JobRequest(JobSpec):
    """A `JobSpec` plus how often the worker keeps particle snapshots and checkpoints (0 = never)."""

    model_config = ConfigDict(json_schema_extra={"examples": [EXAMPLE_JOB]})

    snapshot_interval: int = Field(0, ge=0, le=MAX_INTERVAL, description="write a particle snapshot every N steps (0: only the final state)")
    checkpoint_interval: int = Field(DEFAULT_CHECKPOINT_INTERVAL, ge=0, le=MAX_INTERVAL,
                                     description="write a checkpoint every N steps, to resume an interrupted job (0: never)")

    def spec(self) -> JobSpec:
        return JobSpec.model_validate(self.model_dump(exclude=set(JOB_EXTRA_FIELDS)))


def _optional(f: FieldInfo) -> tuple:
    # the same type, bounds and description as in SolverParams, but absent by default
    info = FieldInfo.merge_field_infos(f, default=None)
    return (f.annotation | None, info)


ParamsPatch = create_model(
    "ParamsPatch",
    __config__=ConfigDict(extra="forbid", json_schema_extra={"examples": [{"density_threshold": 1e-5, "min_density_iterations": 3}]}),
    __doc__="Any subset of the live parameters (`SolverParams`); each is validated with its own bounds.",
    **{name: _optional(f) for name, f in SolverParams.model_fields.items()},
)

SweepKey = Annotated[str, StringConstraints(pattern=r"^(params|physics|backend|failure|scene)(\.[a-z_]+){1,2}$", max_length=64)]


class ExperimentRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "base": {k: v for k, v in EXAMPLE_JOB.items() if k != "snapshot_interval"},
        "sweep": {"params.density_threshold": [1e-3, 1e-4], "params.warm_start": ["off", "splishsplash"]}, "repeats": 1}]})

    base: JobSpec
    sweep: dict[SweepKey, Annotated[list[JsonValue], Field(min_length=1, max_length=64)]] = Field(
        default_factory=dict, description='dotted setting → values, e.g. {"params.density_threshold": [1e-3, 1e-4]}', max_length=8)
    repeats: int = Field(1, ge=1, le=100, description="jobs per configuration")
    snapshot_interval: int = Field(0, ge=0, le=MAX_INTERVAL)
    checkpoint_interval: int = Field(DEFAULT_CHECKPOINT_INTERVAL, ge=0, le=MAX_INTERVAL)


class JobCreated(BaseModel):
    id: int
    status: str


class ParamsAccepted(BaseModel):
    id: int
    step: int = Field(description="the step at whose start the change takes effect")
    changes: dict
