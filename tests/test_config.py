"""The job spec's groups: the former `numerics` layout maps onto them, and every setting reaches the summary."""

import pytest
from pydantic import ValidationError
from small_scenes import tiny_hydrostatic

from server.specs import build_spec
from solver import JobSpec, Simulation
from solver.config import RENAMED


def test_the_former_layout_is_the_new_one():
    old = JobSpec.model_validate({"scene": tiny_hydrostatic(), "params": {"viscosity": 0.02, "warm_start": "off"},
                                  "numerics": {"precision": "fp64", "gravity": [0, -1.62, 0], "max_ejected": 3, "cuda_graph": False}})
    new = JobSpec.model_validate({"scene": tiny_hydrostatic(), "params": {"warm_start": "off"},
                                  "physics": {"viscosity": 0.02, "gravity": [0, -1.62, 0]},
                                  "backend": {"precision": "fp64", "cuda_graph": False}, "failure": {"max_ejected": 3}})
    assert old == new
    assert set(RENAMED.values()) <= {f"{g}.{k}" for g in ("physics", "backend", "failure") for k in type(getattr(new, g)).model_fields}
    with pytest.raises(ValidationError, match="numerics"):
        JobSpec.model_validate({"scene": tiny_hydrostatic(), "numerics": {"no_such_switch": 1}})


def test_codegen_is_a_job_setting_and_in_the_summary():
    spec = build_spec("hydrostatic", ["scene.spacing=0.1", "backend.codegen.block_dim=64", "failure.max_speed=50"], steps=1)
    assert spec.backend.codegen.block_dim == 64 and spec.failure.max_speed == 50
    sim = Simulation(spec, device="cpu")
    s = sim.summary([sim.step()])
    assert s["backend"]["codegen"]["block_dim"] == 64 and s["failure"]["max_speed"] == 50
    assert s["physics"]["rest_density"] == 1000.0 and "viscosity" not in s["params"]
