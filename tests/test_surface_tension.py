"""Surface tension (Akinci et al. 2013, `physics.surface_tension`): a cube of fluid without gravity pulls itself round;
without it nothing is built."""

from __future__ import annotations

import numpy as np
import pytest

from solver.config import JobSpec
from solver.simulation import Simulation


def cube(gamma: float, steps: int) -> Simulation:
    # 512 particles, a 0.4 m cube in an open domain, no gravity
    spec = JobSpec.model_validate({
        "scene": {"kind": "custom", "spacing": 0.05, "open_domain": True,
                  "container": {"type": "box", "lo": [-1, -1, -1], "hi": [1, 1, 1]},
                  "fluids": [{"shape": {"type": "box", "lo": [-0.2, -0.2, -0.2], "hi": [0.2, 0.2, 0.2]}}]},
        "physics": {"gravity": [0, 0, 0], "surface_tension": gamma}, "params": {"dt": 0.002}, "steps": steps})
    sim = Simulation(spec, device="cpu")
    for _ in range(steps):
        sim.step()
    return sim


def roundness(sim: Simulation) -> float:
    """The farthest particle's distance from the centre over the largest coordinate offset: √3 for a cube, 1 for a ball."""
    x = sim.snapshot()["x"]
    c = x.mean(0)
    return float(np.linalg.norm(x - c, axis=1).max() / np.abs(x - c).max())


def test_a_cube_without_gravity_pulls_itself_round():
    sim = cube(1.0, 150)
    assert roundness(sim) < 1.2
    assert sim.snapshot()["x"].shape[0] == 512  # nothing flew off
    x = sim.snapshot()["x"]
    r = np.linalg.norm(x - x.mean(0), axis=1).max()
    assert r == pytest.approx((3 * 0.4**3 / (4 * np.pi)) ** (1 / 3), rel=0.1)  # about the ball of the cube's volume


def test_without_surface_tension_the_cube_stays_a_cube_and_no_pass_is_built():
    sim = cube(0.0, 150)
    assert roundness(sim) == pytest.approx(3**0.5, rel=0.02)
    assert sim.solver.extra_forces == []
    assert len(cube(1.0, 1).solver.extra_forces) == 1
