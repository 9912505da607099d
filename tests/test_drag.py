"""Air drag (`physics.drag`, solver/drag.py): a lone particle falls at the terminal speed each model predicts, in still air
and in an updraft; in a block only the face the air meets feels Gissler et al. 2017's drag, by the amount its neighbour
count gives; without drag nothing is built and the step is the same, bit for bit. CPU, at most 1 000 particles."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from solver.config import JobSpec
from solver.simulation import Simulation
from solver.splishsplash import Refused, job_with_translated_scene, translate

G = 9.81


def gissler_acceleration(speed: float, d: float, n: int, rho0: float = 1000.0, k: float = 10.0) -> float:
    """|a| of Gissler et al. 2017's drag on a particle of spacing d with n neighbours and none upstream, written out from the
    paper's equations with SPlisHSPlasH's constants (docs/algorithm.md, "Air drag")."""
    rho_a, mu_a, sigma, mu_l = 1.2041, 1.845e-5, 0.0724, 0.00102
    L = (3.0 / (4.0 * math.pi)) ** (1.0 / 3.0) * d  # the sphere of volume d³
    td = rho0 * L * L / (0.5 * 5.0 * mu_l)
    omega = math.sqrt(8.0 * sigma / (rho0 * L**3) - 1.0 / td**2)
    t_max = -2.0 * (math.atan(min(math.sqrt(td**2 * omega**2 + 1.0) + td * omega, math.pi / 2)) - math.pi) / omega
    c_def = 1.0 - math.exp(-t_max / td) * (math.cos(omega * t_max) + math.sin(omega * t_max) / (omega * td))
    y = min(speed**2 * (rho_a * L / sigma) * c_def / (3.0 * 8.0 * 0.5), 1.0)
    re = 2.0 * max(rho_a * speed * L / mu_a, 0.1)
    cd_sphere = 24.0 / re * (1.0 + re ** (2.0 / 3.0) / 6.0) if re <= 1000.0 else 0.424
    f = min(n, 38 * 2 / 3) / (38 * 2 / 3)
    cd = (1.0 - f) * cd_sphere * (1.0 + 2.632 * y) + f
    area = (1.0 - f) * math.pi * (L * (1.0 + 0.5 * y)) ** 2 + f * d * d
    return k * 0.5 * rho_a * speed**2 * cd * area / (rho0 * d**3)


def terminal_speed(accel, lo: float = 1e-3, hi: float = 100.0) -> float:
    """The relative speed at which the drag balances gravity (bisection: the drag grows with the speed)."""
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if accel(mid) < G else (lo, mid)
    return 0.5 * (lo + hi)


def lone_particle(drag: dict, steps: int = 400, dt: float = 0.005) -> Simulation:
    spec = {"scene": {"kind": "custom", "spacing": 0.05, "open_domain": True,
                      "container": {"type": "box", "lo": [-0.5, -14.0, -0.5], "hi": [0.5, 1.0, 0.5]},
                      "fluids": [{"shape": {"type": "particles", "positions": [[0.0, 0.0, 0.0]]}}]},
            "physics": {"drag": drag, "viscosity": 0.0}, "params": {"dt": dt, "adaptive_dt": False}, "steps": steps}
    sim = Simulation(spec, device="cpu")
    for _ in range(steps):
        sim.step()
    return sim


def fall_speed(sim: Simulation) -> float:
    _, v, n = sim.state.slots()
    assert n == 1
    return float(-v[0, 1])


def test_a_lone_particle_falls_at_gisslers_terminal_speed():
    sim = lone_particle({"method": "gissler2017", "coefficient": 10.0})  # 2 s, 4.4 τ of v = v_t tanh(g t / v_t)
    expected = terminal_speed(lambda s: gissler_acceleration(s, 0.05, 0))  # 4.41 m/s, a fully deformed droplet (y = 1)
    assert expected == pytest.approx(4.41, abs=0.01)
    assert fall_speed(sim) == pytest.approx(expected, rel=5e-3)
    assert sim.summary([])["physics"]["drag"] == {"method": "gissler2017", "coefficient": 10.0, "air_velocity": (0.0, 0.0, 0.0)}


def test_in_an_updraft_the_drag_acts_on_the_speed_relative_to_the_air():
    sim = lone_particle({"method": "gissler2017", "coefficient": 10.0, "air_velocity": [0.0, 2.0, 0.0]})
    expected = terminal_speed(lambda s: gissler_acceleration(s, 0.05, 0)) - 2.0  # 2.41 m/s down, 4.41 m/s through the air
    assert fall_speed(sim) == pytest.approx(expected, rel=5e-3)


def test_a_lone_particle_falls_at_macklins_terminal_speed():
    # a = −k/m v (1 − ρ/ρ0); alone, ρ = m W(0) = ρ0 d³·8/(π (2d)³) = ρ0/π, so v_t = g m / (k (1 − 1/π))
    k, m = 1.0, 1000.0 * 0.05**3
    sim = lone_particle({"method": "macklin2014", "coefficient": k}, steps=300)  # 1.5 s, 8 τ of the exponential approach
    assert fall_speed(sim) == pytest.approx(G * m / (k * (1.0 - 1.0 / math.pi)), rel=2e-3)


D = 0.0625  # binary: the lattice's offsets are exact, so no neighbour sits on the support's edge by rounding
N_SIDE = 10


def falling_block(drag: dict | None) -> tuple[np.ndarray, np.ndarray, Simulation]:
    """A 10³ block moving down at 2 m/s in zero gravity, one step with every other velocity change off: (x before, v after,
    by particle id; the simulation)."""
    side = N_SIDE * D
    spec = {"scene": {"kind": "custom", "spacing": D, "open_domain": True,
                      "container": {"type": "box", "lo": [-1.0, -1.0, -1.0], "hi": [2.0, 2.0, 2.0]},
                      "fluids": [{"shape": {"type": "box", "lo": [0.0, 0.0, 0.0], "hi": [side, side, side]},
                                  "velocity": [0.0, -2.0, 0.0]}]},
            "physics": {"gravity": [0, 0, 0], "viscosity": 0.0, **({"drag": drag} if drag else {})},
            "params": {"dt": 1e-4, "adaptive_dt": False, "divergence_solver": False, "warm_start": "off",
                       "min_density_iterations": 0, "density_threshold": 0.5}, "steps": 1}
    sim = Simulation(spec, device="cpu")
    before = sim.snapshot()
    x0 = before["x"][np.argsort(before["id"])]
    sim.step()
    after = sim.snapshot()
    return x0, after["v"][np.argsort(after["id"])], sim


def test_only_the_face_the_air_meets_feels_gisslers_drag_by_its_neighbour_count():
    x, v, _ = falling_block({"method": "gissler2017", "coefficient": 10.0})
    bottom = x[:, 1] < x[:, 1].min() + 0.5 * D
    assert bottom.sum() == N_SIDE**2
    # every particle with a neighbour straight below it is hidden from the air coming from below: not touched, bit for bit
    assert np.array_equal(v[~bottom], np.tile(np.float32([0.0, -2.0, 0.0]), ((~bottom).sum(), 1)))
    # the bottom face: slowed by the drag its neighbour count gives (17 inside the face, 11 along its edges, 7 at its corners)
    r = np.linalg.norm(x[bottom][:, None, :] - x[None, :, :], axis=2)
    counts = ((r < 2 * D) & (r > 0)).sum(1)
    assert sorted(set(counts)) == [7, 11, 17]  # corners, edges, the rest
    expected = np.array([gissler_acceleration(2.0, D, int(c)) for c in counts]) * 1e-4
    assert v[bottom, 1] + 2.0 == pytest.approx(expected, rel=2e-3)
    assert np.all(v[bottom][:, [0, 2]] == 0.0)


def test_without_drag_nothing_is_built_and_the_step_is_the_same():
    x, v, sim = falling_block(None)
    assert sim.solver.drag is None
    _, v0, off = falling_block({"method": "gissler2017", "coefficient": 0.0})
    assert off.solver.drag is None
    assert np.array_equal(v, v0)
    assert np.all(v == np.float32([0.0, -2.0, 0.0]))


# ---------------------------------------------------------------- SPlisHSPlasH's dragMethod

SCENES = Path(__file__).parent / "splishsplash" / "Scenes"


def drag_test(radius: float) -> dict:
    data = json.loads((SCENES / "DragTest.json").read_text())  # SPlisHSPlasH 2.19's, as shipped
    data["Configuration"]["particleRadius"] = radius
    return data


def test_splishsplash_drag_methods_translate_with_their_coefficients():
    job = translate(drag_test(0.025), str(SCENES))
    assert job["physics"]["drag"] == {"method": "gissler2017", "coefficient": 10.0}  # from its "Gissler et al. 2017" section
    data = drag_test(0.025)
    data["Materials"][0] = {"id": "Fluid", "dragMethod": 1, "drag": 0.5}  # Macklin 2014, the flat key of older files
    assert translate(data, str(SCENES))["physics"]["drag"] == {"method": "macklin2014", "coefficient": 0.5}
    data["Materials"][0] = {"id": "Fluid", "dragMethod": 2}
    assert translate(data, str(SCENES))["physics"]["drag"]["coefficient"] == 0.01  # SPlisHSPlasH's default
    data["Materials"][0]["dragMethod"] = 3
    with pytest.raises(Refused, match="Materials.0.dragMethod: 3 .unknown."):
        translate(data, str(SCENES))


def test_drag_test_falls_slower_than_free_fall_by_the_drag_on_its_lower_face():
    # r = 0.0625: 7³ particles, binary offsets; 0.3 s at Δt = 5 ms (its CFL cap), before the blob leaves its open domain
    runs = {}
    for drag in (True, False):
        job = job_with_translated_scene(drag_test(0.0625), str(SCENES))
        if not drag:
            job["physics"].pop("drag")
        sim = Simulation(JobSpec.model_validate(job), device="cpu")
        while sim.time < 0.3 - 1e-9:
            sim.step()
        runs[drag] = (sim, sim.snapshot()["v"][:, 1])
    sim, v = runs[True]
    assert sim.solver.drag is not None and len(v) == 343 and sim.time == pytest.approx(0.3)
    assert runs[False][1].mean() == pytest.approx(-G * 0.3, rel=1e-5)  # free fall, nothing lost
    # the drag's impulse per unit mass at v = g t on the 49 particles of the lower face (25 inside with 17 neighbours, 20 on
    # its edges with 11, 4 corners with 7), the fall slower by its share of the whole blob's mass: an upper bound, as the
    # face itself falls a little slower than the rest (the drag grows with the speed squared)
    dt = 0.005
    impulse = sum(c * sum(gissler_acceleration(G * n * dt, 0.125, k) * dt for n in range(60)) for k, c in ((17, 25), (11, 20), (7, 4)))
    deficit = float(v.mean() + G * 0.3)
    assert 0.85 * impulse / 343 < deficit < impulse / 343


def gliding_over_a_floor(boundary_model: str) -> tuple[Simulation, float]:
    """A lone particle gliding at 2 m/s half a spacing above a tank's floor, zero gravity, one step: (sim, its drag [m/s²])."""
    spec = {"scene": {"kind": "custom", "spacing": D, "container": {"type": "box", "lo": [0.0, 0.0, 0.0], "hi": [1.0, 0.5, 0.5]},
                      "fluids": [{"shape": {"type": "particles", "positions": [[0.25, 0.5 * D, 0.25]]}, "velocity": [2.0, 0.0, 0.0]}]},
            "physics": {"gravity": [0, 0, 0], "viscosity": 0.0, "drag": {"method": "gissler2017", "coefficient": 10.0},
                        "boundary_model": boundary_model},
            "params": {"dt": 1e-3, "adaptive_dt": False, "divergence_solver": False, "warm_start": "off",
                       "min_density_iterations": 0, "density_threshold": 0.5}, "steps": 1}
    sim = Simulation(spec, device="cpu")
    sim.step()
    return sim, float(2.0 - sim.snapshot()["v"][0, 0]) / 1e-3


def test_boundary_particles_count_as_neighbours_and_hide_nothing():
    # the floor's particles within the support make the particle more of a face, less of a droplet; none is upstream
    sim, drag = gliding_over_a_floor("particles")
    r = np.linalg.norm(sim.model.boundary_points - np.array([0.25, 0.5 * D, 0.25]), axis=1)
    n = int((r < 2 * D).sum())
    assert n == 12 and not np.any(np.isclose(r, 2 * D, rtol=1e-6))
    assert drag == pytest.approx(gissler_acceleration(2.0, D, n), rel=2e-3)
    assert drag < 0.97 * gissler_acceleration(2.0, D, 0)  # less than the same particle in the open


def test_a_volume_map_counts_as_the_particles_its_volume_holds():
    # the floor's map: one virtual neighbour of volume V_b counting ⌊V_b/d³⌋ + 1 (SPlisHSPlasH's Bender 2019 branch)
    sim, drag = gliding_over_a_floor("volume_maps")
    psi = sim.solver.maps.bpsi.numpy()
    held = psi[psi > 0] / sim.model.mass  # V_b/d³ of the one map that reaches the particle: 12.2
    assert len(held) == 1 and 5 < held[0] < 20
    assert drag == pytest.approx(gissler_acceleration(2.0, D, int(held[0]) + 1), rel=2e-3)


def test_drag_with_several_phases_is_refused_naming_it():
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="drag: not built for several phases"):
        JobSpec.model_validate({"scene": {"kind": "hydrostatic"}, "physics": {
            "drag": {"method": "macklin2014", "coefficient": 1.0}, "phases": [{"name": "oil", "rest_density": 500.0}]}})
