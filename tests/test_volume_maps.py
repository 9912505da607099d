"""Volume maps (`physics.boundary_model = volume_maps`, solver/volume_maps.py): the container and still solids as a
distance and a kernel integral on a grid, one virtual boundary particle per fluid particle and map."""

import numpy as np
import pytest

from benchmarks.suites import boundary_solid, solid_at_depth
from solver import JobSpec, Simulation
from solver.errors import ConfigError

D = 0.1
TANK = {"kind": "custom", "spacing": D, "container": {"type": "box", "lo": [0, 0, 0], "hi": [0.8, 1.0, 0.8]},
        "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.8, 0.6, 0.8]}}]}
MAPS = {"boundary_model": "volume_maps"}


def densities_at_start(scene: dict):
    sim = Simulation(JobSpec(scene=scene, physics=MAPS), device="cpu")
    s, d = sim.state, sim.data
    sim.solver.find_neighbors(s, d)
    sim.solver.maps.sample(s)
    sim.solver.density_and_alpha(s, d, sim.spec.params)
    n = int(s.n_active.numpy()[0])
    return sim, s.x.numpy()[:n, :3].astype(np.float64), d.rho.numpy()[:n].astype(np.float64)


def test_the_lattice_against_a_flat_wall_map_starts_at_rest_density_in_its_first_and_second_layer():
    # γ is set for the first layer (half a spacing from the face); the region starting half a spacing behind the face
    # leaves the second layer (1.5 d) out of the kernel's reach, as the walls' particles do
    sim, x, rho = densities_at_start(TANK)
    assert sim.model.n_boundary == 0 and len(sim.model.volume_maps) == 6  # a box container: one map a face, no particle
    away = (np.minimum(x[:, 0], 0.8 - x[:, 0]) > 0.3) & (np.minimum(x[:, 2], 0.8 - x[:, 2]) > 0.3) & (x[:, 1] < 0.35)
    bulk = rho[away & (x[:, 1] > 0.3)].mean()
    for layer in (0.05, 0.15):
        sel = away & (np.abs(x[:, 1] - layer) < 0.01)
        assert sel.sum() == 4
        assert np.abs(rho[sel] / bulk - 1.0).max() < 1e-4, (layer, rho[sel] / bulk)


def test_fluid_at_rest_against_volume_map_walls_never_goes_past_them():
    # the walls' particles let 21 particles past the floor in the same second (put back by the containment pass)
    sim = Simulation(JobSpec(scene=TANK, physics=MAPS), device="cpu")
    nearest = np.inf
    while sim.time < 1.0:
        rec = sim.step()
        assert rec.past_walls == 0 and rec.lost == 0, rec.step
        x = sim.snapshot()["x"].astype(np.float64)
        nearest = min(nearest, x[:, 1].min(), x[:, [0, 2]].min(), (0.8 - x[:, [0, 2]]).min())
    assert nearest > 0.2 * D, nearest / D


@pytest.mark.slow
def test_a_sphere_at_rest_in_a_tank_reads_its_buoyancy_within_three_percent():
    # R = 3 d with 3 d of fluid beside and below it and 5 d above (1 880 particles), settled 1 s, mean over the next 1 s:
    # 1.024 ρ0gV (the walls' particles with the fitted shell offset: 0.976; docs/findings.md, "Volume maps"); no fluid
    # enters it or goes past a wall
    solid, edges = boundary_solid("sphere", 3, None, d=D, margin=3)
    sim = Simulation(JobSpec(scene=solid_at_depth(solid, edges, 5, d=D, margin=3) | {"settle_time": 1.0}, physics=MAPS), device="cpu")
    recs = []
    while sim.time < 2.0 - 1e-9:
        recs.append(sim.step())
    out = sim.summary(recs)
    ratio = out["solids"][0]["force_y_over_buoyancy"]
    assert abs(ratio - 1.0) < 0.03, ratio
    assert out["containment"]["inside_solids_total"] == 0 and out["containment"]["past_walls_total"] == 0


def test_volume_maps_refuse_a_moving_solid_and_the_mirrored_pressure_naming_the_field():
    ball = {"name": "ball", "shape": {"type": "sphere", "center": [0.4, 0.3, 0.4], "radius": 0.15},
            "motion": {"type": "velocity", "velocity": [0.1, 0.0, 0.0]}}
    with pytest.raises(ConfigError, match="physics.boundary_model"):
        Simulation(JobSpec(scene=TANK | {"solids": [ball]}, physics=MAPS), device="cpu")
    with pytest.raises(ConfigError, match="physics.boundary_pressure_weight"):
        Simulation(JobSpec(scene=TANK, physics=MAPS | {"boundary_pressure_weight": 2.0}), device="cpu")
