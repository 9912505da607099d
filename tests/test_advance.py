"""`Simulation.advance(n)` is `n` steps: same records, same state (on the CPU it is the fallback path)."""

import numpy as np
from small_scenes import tiny_hydrostatic

from solver import JobSpec, Simulation


def test_advance_gives_the_records_and_state_of_step():
    spec = JobSpec(scene=tiny_hydrostatic(settle_time=0.009))  # the settling phase ends inside the batch
    a, b = Simulation(spec, device="cpu"), Simulation(spec, device="cpu")
    ra = [a.step() for _ in range(6)]
    rb = b.advance(6)
    assert [r.step for r in rb] == [1, 2, 3, 4, 5, 6] and b.step_index == a.step_index == 6
    assert [r.settling for r in rb] == [r.settling for r in ra] == [True] * 3 + [False] * 3
    assert [r.density_iterations for r in rb] == [r.density_iterations for r in ra]
    assert np.array_equal(a.snapshot()["x"], b.snapshot()["x"])
