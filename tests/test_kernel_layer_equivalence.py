"""The kernel layer computes what it computed when the reference was recorded (tests/kernel_layer_runs.py).

Five short CPU runs, each with a different set of compiled-in features; iteration counts must match exactly and
every recorded array to within float32 rounding (a restructured kernel that sums in the same order matches bitwise;
one that changes a term does not match at all). Regenerate the reference only for an intended change of the physics:
`python -m tests.kernel_layer_runs`.
"""

import numpy as np
import pytest

from tests.kernel_layer_runs import REFERENCE, RUNS, run


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(RUNS))
def test_a_run_matches_its_reference(name):
    ref = np.load(REFERENCE)
    got = run(name)
    for key in ("density_iterations", "divergence_iterations", "id"):
        assert np.array_equal(got[key], ref[f"{name}/{key}"]), key
    for key in ("x", "v", "rho", "p", "forces", "density_error"):
        want = ref[f"{name}/{key}"]
        scale = max(float(np.abs(want).max()), 1e-30) if want.size else 1.0
        assert got[key].shape == want.shape, key
        assert np.abs(got[key] - want).max(initial=0.0) <= 1e-5 * scale, (key, np.abs(got[key] - want).max(initial=0.0))
