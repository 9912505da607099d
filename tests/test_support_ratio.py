"""`physics.support_ratio` (h/d): the default is the lab's h = 2d to the bit, and a wider support starts a lattice at ρ0
and keeps a column at rest (docs/algorithm.md, "Kernel support")."""

import numpy as np
import pytest
from pydantic import ValidationError
from small_scenes import tiny_hydrostatic

from solver import JobSpec, Simulation
from solver.kernels import reference_w


def _densities(sim) -> tuple[np.ndarray, np.ndarray]:
    """(x, ρ) of every fluid particle from the positions as set up: m Σ_j W_ij + Σ_b Ψ_b W_ib, in float64."""
    m = sim.model
    x = sim.snapshot()["x"].astype(np.float64)
    xb, psi = m.boundary_points, m.bpsi.numpy().astype(np.float64)
    rho = np.empty(len(x))
    for k in range(0, len(x), 200):
        xi = x[k:k + 200, None]
        rho[k:k + 200] = (m.mass * reference_w(np.linalg.norm(xi - x[None], axis=2), m.h).sum(1)
                          + (psi * reference_w(np.linalg.norm(xi - xb[None], axis=2), m.h)).sum(1))
    return x, rho


def test_the_default_support_is_two_spacings_with_the_lattice_mass_and_the_former_slots():
    spec = JobSpec(scene=tiny_hydrostatic())
    model = Simulation(spec, device="cpu").model
    d = spec.scene.spacing
    assert spec.physics.support_ratio == 2.0 and model.h == 2.0 * d and model.mass == 1000.0 * d**3
    assert (spec.backend.max_fluid_neighbors, spec.backend.max_boundary_neighbors) == (64, 48)


def test_a_wider_support_gets_more_slots_unless_the_job_sets_them_and_refuses_volume_maps():
    wide = JobSpec(scene=tiny_hydrostatic(), physics={"support_ratio": 3.0})
    assert (wide.backend.max_fluid_neighbors, wide.backend.max_boundary_neighbors) == (216, 168)
    assert "max_fluid_neighbors" not in wide.backend.model_fields_set  # derived, as a sweep derives it again
    own = JobSpec(scene=tiny_hydrostatic(), physics={"support_ratio": 3.0}, backend={"max_fluid_neighbors": 300})
    assert own.backend.max_fluid_neighbors == 300
    with pytest.raises(ValidationError, match="support_ratio"):
        JobSpec(scene=tiny_hydrostatic(), physics={"support_ratio": 2.5, "boundary_model": "volume_maps"})
    with pytest.raises(ValidationError, match="support_ratio"):
        JobSpec(scene=tiny_hydrostatic(), physics={"support_ratio": 5.0})


@pytest.mark.parametrize("ratio", [2.0, 2.5, 3.0])
def test_the_lattice_in_its_tank_starts_at_rest_density_at_every_support(ratio):
    """Every particle whose support the free surface does not reach sums to ρ0, those against the walls and in the corners
    included: the mass and the walls' cells follow the lattice's kernel sum (at 2.5 ρ0 d³ alone would read 0.9985 ρ0)."""
    sim = Simulation(JobSpec(scene=tiny_hydrostatic(), physics={"support_ratio": ratio}), device="cpu")
    x, rho = _densities(sim)
    below = x[:, 1] < x[:, 1].max() - sim.model.h
    assert below.sum() > 300
    assert np.abs(rho[below] / 1000.0 - 1.0).max() < 1e-4


@pytest.mark.slow
def test_a_column_at_rest_stays_at_rest_with_a_support_of_two_and_a_half_spacings():
    """At h = 2.5d the column keeps its particles, its height, ρ0 in the bulk and a hydrostatic pressure (at h = 3d the
    cubic spline's pairing takes it apart: docs/findings.md, "Kernel support")."""
    spec = JobSpec(scene=tiny_hydrostatic(settle_time=0.3), physics={"support_ratio": 2.5})
    sim = Simulation(spec, device="cpu")
    top0 = sim.snapshot()["x"][:, 1].max()
    walls, h = sim.model.boundary_points, sim.model.h
    xs, ps, rhos = [], [], []
    for k in range(300):  # 0.3 s settling, 0.3 s more to relax, then 0.3 s of samples
        r = sim.step()
        assert r.lost == 0 and r.fluid == sim.capacity
        if k >= 200 and k % 4 == 0:
            s = sim.snapshot()
            xs.append(s["x"].astype(np.float64))
            ps.append(s["p"].astype(np.float64))
            rhos.append(s["rho"])
    x, p, rho = np.concatenate(xs), np.concatenate(ps), np.concatenate(rhos)
    assert abs(np.quantile(xs[-1][:, 1], 0.99) - top0) < 0.05  # the free surface within a spacing of where it started
    assert abs(np.median(rho[x[:, 1] < top0 - h]) / 1000.0 - 1.0) < 2e-3
    depth = np.quantile(x[:, 1], 0.995) - x[:, 1]
    away = (np.linalg.norm(x[:, None] - walls[None], axis=2).min(1) >= h) & (depth > 0.05)  # no boundary neighbour
    slope, _ = np.polyfit(depth[away], p[away], 1)
    assert abs(slope / (1000.0 * 9.81) - 1.0) < 0.03, slope


@pytest.mark.parametrize("ratio", [2.0, 2.5, 3.0])
def test_a_flat_wall_of_akinci_layers_holds_the_fluid_lattice_at_rest_density(ratio):
    """γ (`wall_gamma`) for the layers the support needs: with V_b = γ / Σ_k W_bk over the wall's own particles, the fluid's
    first layers in front of a flat wall sum to ρ0 (one layer at 2.5 would leave the second 8·10⁻⁵ over, at 3 2.4·10⁻³)."""
    from solver.boundary import wall_gamma
    from solver.support import boundary_layers, lattice_mass_factor

    n = 8
    r = np.arange(-n, n + 1, dtype=np.float64)
    X, Z = np.meshgrid(r, r, indexing="ij")
    plane = np.stack([X.ravel(), np.zeros(X.size), Z.ravel()], 1)
    layers = boundary_layers(ratio)
    wall = np.concatenate([plane - [0.0, 0.5 + k, 0.0] for k in range(layers)])  # d = 1, the surface at y = 0
    fluid = np.concatenate([plane + [0.0, 0.5 + j, 0.0] for j in range(6)])
    near = lambda p, q: reference_w(np.linalg.norm(p[:, None] - q[None], axis=2), ratio)  # noqa: E731
    centre = np.abs(wall[:, 0]) + np.abs(wall[:, 2]) < 1e-9
    vol = wall_gamma(ratio, layers) / near(wall[centre], wall).sum(1)  # each layer's V_b at the patch's centre
    vol = np.repeat(vol, len(plane))
    probe = np.array([[0.0, 0.5 + j, 0.0] for j in range(3)])
    rho = lattice_mass_factor(ratio) * near(probe, fluid).sum(1) + (near(probe, wall) * vol).sum(1)
    assert np.abs(rho - 1.0).max() < 1e-4, rho
