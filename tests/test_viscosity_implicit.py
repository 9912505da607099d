"""The implicit viscosity (Weiler et al. 2018, `physics.implicit_viscosity`): a shear wave decays at ν k² times the lattice's
own factor, rigid translation and rotation are left alone (where XSPH slows a rotation), the boundary term's reaction on a
solid is the fluid's momentum loss, and ν = 0 builds nothing."""

from __future__ import annotations

import numpy as np
import pytest

from solver.config import JobSpec
from solver.kernels import reference_grad_w
from solver.simulation import Simulation

D = 0.05  # spacing [m]


# the pressure solves idle: a shear wave is divergence-free, and their corrections at the block's free faces (a few 1e-6 m/s)
# are a tenth of the per-step viscous change measured below
IDLE_PRESSURE = {"divergence_solver": False, "min_density_iterations": 0, "density_threshold": 0.5, "warm_start": "off"}


def block(size, physics: dict, dt: float = 0.005, solids=None, lo=(0.0, 0.0, 0.0), params=None) -> Simulation:
    """A block of fluid in an open domain, no gravity."""
    hi = [a + b for a, b in zip(lo, size)]
    spec = JobSpec.model_validate({
        "scene": {"kind": "custom", "spacing": D, "open_domain": True,
                  "container": {"type": "box", "lo": [-1, -1, -1], "hi": [2, 2, 2]},
                  "fluids": [{"shape": {"type": "box", "lo": list(lo), "hi": hi}}], "solids": solids or []},
        "physics": {"gravity": [0, 0, 0], "viscosity": 0.0, **physics}, "params": {"dt": dt, **(params or {})}, "steps": 1})
    return Simulation(spec, device="cpu")


def set_velocity(sim: Simulation, v: np.ndarray) -> None:
    # before the first step the slots are in id order (State.initial)
    w = sim.state.v.numpy()
    w[:, :3] = v
    sim.state.v.assign(w)


def lattice_factor(k: float) -> float:
    """The operator's Laplacian of u = (cos ky, 0, 0) on the regular lattice (h = 2d) over the exact one, −k² cos ky: what
    the discrete sum gives, independently of the solver (the 10 of 2(d + 2), the 0.01h² of the denominator)."""
    h, g = 2 * D, np.arange(-2, 3) * D
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)  # x_j − x_i
    r2 = (x * x).sum(1)
    grad = reference_grad_w(-x, h)  # ∇W_ij at x_ij = −x
    du = 1.0 - np.cos(k * x[:, 1])  # u_i − u_j at y_i = 0
    lap = (10 * D**3 * du * (-x[:, 0]) / (r2 + 0.01 * h * h) * grad[:, 0]).sum()
    return float(lap / -(k * k))


def shear_rate(nu: float, steps: int = 10, dt: float = 0.005, height: float = 1.2) -> float:
    """The decay rate of a shear wave u_x = U cos(k y) over ν k² in the block's middle column (k = 2π/0.8 m, one wavelength
    and a half over the block's height: its free faces at y = 0 and 1.2 m are where ∂u/∂y = 0)."""
    lam, w = 0.8, 0.6
    k = 2 * np.pi / lam
    sim = block((w, height, w), {"implicit_viscosity": {"kinematic": nu, "tolerance": 1e-6}}, dt, params=IDLE_PRESSURE)
    x0 = sim.snapshot()["x"].astype(np.float64)
    c = np.cos(k * x0[:, 1])
    v0 = np.zeros_like(x0)
    v0[:, 0] = 0.01 * c
    set_velocity(sim, v0)
    mid = (np.abs(x0[:, 0] - w / 2) < 0.15) & (np.abs(x0[:, 2] - w / 2) < 0.15) & (x0[:, 1] > 0.2) & (x0[:, 1] < height - 0.2)
    for _ in range(steps):
        rec = sim.step()
    assert rec.viscosity_iterations is not None and rec.viscosity_error <= 1e-6
    v = sim.snapshot()["v"].astype(np.float64)
    amp = (v[mid, 0] * c[mid]).sum() / (0.01 * c[mid] ** 2).sum()
    return float(-np.log(amp) / (steps * dt) / (nu * k * k))


@pytest.mark.slow
def test_a_shear_wave_decays_at_nu_k2_times_the_lattice_factor():
    k = 2 * np.pi / 0.8
    factor = lattice_factor(k)
    assert factor == pytest.approx(0.689, abs=0.002)  # the h = 2d lattice's sum (a fine lattice gives 0.96)
    slow, fast = shear_rate(0.01), shear_rate(0.02)
    assert slow == pytest.approx(factor, rel=0.02)
    assert fast == pytest.approx(factor, rel=0.02)  # the rate is ∝ ν


def test_rigid_translation_is_left_unchanged():
    sim = block((0.4, 0.4, 0.4), {"implicit_viscosity": {"kinematic": 1.0, "tolerance": 1e-6}})
    n = sim.snapshot()["x"].shape[0]
    set_velocity(sim, np.tile([0.3, -0.1, 0.2], (n, 1)))
    for _ in range(10):
        sim.step()
    v = sim.snapshot()["v"]
    assert np.abs(v - np.array([0.3, -0.1, 0.2], dtype=np.float32)).max() < 1e-5


def angular_velocity(sim: Simulation) -> float:
    s = sim.snapshot()
    r = s["x"].astype(np.float64) - s["x"].astype(np.float64).mean(0)
    v = s["v"].astype(np.float64)
    lz = (r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0]).sum()
    return float(lz / (r[:, 0] ** 2 + r[:, 1] ** 2).sum())


def spun(physics: dict, steps: int = 20) -> float:
    sim = block((0.4, 0.4, 0.4), physics, dt=0.002)
    x = sim.snapshot()["x"].astype(np.float64)
    r = x - x.mean(0)
    set_velocity(sim, np.c_[-r[:, 1], r[:, 0], np.zeros(len(r))])  # ω = 1 rad/s about z
    for _ in range(steps):
        sim.step()
    return angular_velocity(sim)


def test_rigid_rotation_is_left_unchanged_where_xsph_slows_it():
    # the pair terms are along x_ij and (ω × x_ij)·x_ij = 0: no viscous stress in a rigid rotation, and the angular momentum
    # of the central pair forces is kept
    assert spun({"implicit_viscosity": {"kinematic": 1.0, "tolerance": 1e-6}}) == pytest.approx(1.0, abs=0.01)
    assert spun({"viscosity": 0.2}) < 0.95  # XSPH averages velocities: it brakes a rotation


def test_zero_viscosity_builds_nothing_and_a_tiny_one_changes_nothing():
    def run(physics):
        sim = block((0.3, 0.3, 0.3), physics)
        x = sim.snapshot()["x"].astype(np.float64)
        set_velocity(sim, np.c_[np.sin(5 * x[:, 1]), np.zeros(len(x)), np.cos(4 * x[:, 0])] * 0.1)
        recs = [sim.step() for _ in range(5)]
        return sim, recs

    none, recs = run({})
    assert none.solver.viscosity is None and all(r.viscosity_iterations is None for r in recs)
    assert "viscosity_iterations" not in recs[-1].to_row()
    zero, _ = run({"implicit_viscosity": {"kinematic": 0.0, "boundary": 0.0, "max_iterations": 7}})
    assert zero.solver.viscosity is None
    tiny, trecs = run({"implicit_viscosity": {"kinematic": 1e-9}})
    assert tiny.solver.viscosity is not None and trecs[-1].to_row()["viscosity_iterations"] >= 0
    assert np.abs(tiny.snapshot()["v"] - none.snapshot()["v"]).max() < 1e-6
    assert np.array_equal(none.snapshot()["x"], zero.snapshot()["x"])


def test_the_wall_term_brakes_the_fluid_and_the_solid_feels_the_same_force():
    # a layer sliding at 0.2 m/s over a plate, no gravity: the boundary viscosity takes x-momentum from the fluid, and the
    # plate's measured force over the step is that momentum loss per Δt (the pressure terms of a flat plate are normal to it)
    plate = [{"name": "plate", "shape": {"type": "box", "lo": [-0.1, -0.2, -0.1], "hi": [0.5, 0.0, 0.5]}}]
    sim = block((0.4, 0.15, 0.4), {"implicit_viscosity": {"kinematic": 0.01, "boundary": 0.5, "tolerance": 1e-6}}, dt=0.002,
                solids=plate)
    n = sim.snapshot()["x"].shape[0]
    set_velocity(sim, np.tile([0.2, 0.0, 0.0], (n, 1)))
    p0 = 0.2 * n
    rec = sim.step()
    p1 = float(sim.snapshot()["v"][:, 0].astype(np.float64).sum())
    m = sim.model.mass
    assert p1 < 0.99 * p0  # braked
    fx = rec.forces["plate"][0]
    assert fx == pytest.approx(m * (p0 - p1) / 0.002, rel=0.02)
    assert sim.summary([rec])["viscosity_solve"]["iterations_max"] >= 1


def test_a_resumed_run_carries_the_warm_start_and_matches_the_continuous_one():
    physics = {"implicit_viscosity": {"kinematic": 0.05, "tolerance": 1e-3}}

    def start():
        sim = block((0.3, 0.3, 0.3), physics)
        x = sim.snapshot()["x"].astype(np.float64)
        set_velocity(sim, np.c_[np.sin(6 * x[:, 1]), np.zeros(len(x)), np.zeros(len(x))] * 0.1)
        return sim

    whole = start()
    recs = [whole.step() for _ in range(6)]
    first = start()
    for _ in range(3):
        first.step()
    ck = first.checkpoint()
    assert np.abs(ck["viscosity_warm_start"]).max() > 0
    resumed = Simulation(first.spec, device="cpu", checkpoint=ck)
    rest = [resumed.step() for _ in range(3)]
    assert [r.viscosity_iterations for r in rest] == [r.viscosity_iterations for r in recs[3:]]
    assert np.abs(resumed.snapshot()["v"] - whole.snapshot()["v"]).max() < 1e-6
