"""The micropolar model (Bender et al. 2017): a fluid turning rigidly takes up its rotation as the particles' angular
velocity (ω → Ω, the half curl), at the model's rate 2 I⁻¹ ν_t; ν_t = 0 builds nothing. CPU, 2 197 particles."""

import numpy as np
import pytest

from solver.micropolar import Micropolar
from solver.simulation import Simulation

D = 0.04
OMEGA = np.array([0.0, 0.0, 1.0])  # [rad/s]
CENTRE = np.array([0.5, 0.5, 0.5])


def spinning(physics, steps):
    scene = {"kind": "custom", "spacing": D, "container": {"type": "box", "lo": [0, 0, 0], "hi": [1, 1, 1]},
             "fluids": [{"shape": {"type": "box", "lo": [0.22, 0.22, 0.22], "hi": [0.78, 0.78, 0.78]}}]}
    sim = Simulation({"scene": scene, "params": {"dt": 0.002, "adaptive_dt": False},
                      "physics": {"gravity": [0, 0, 0], "viscosity": 0.0, **physics}}, device="cpu")
    x, _, n = sim.state.slots()
    v = sim.state.v.numpy()
    v[:n, :3] = np.cross(OMEGA, x - CENTRE)  # a rigid rotation about the block's vertical axis
    sim.state.v.assign(v)
    for _ in range(steps):
        sim.step()
    return sim


def test_a_rigidly_turning_fluid_gives_its_particles_its_angular_velocity():
    # ν_t small, I⁻¹ large: ω relaxes at 2 I⁻¹ ν_t = 10/s while the push of ω's curl on the flow stays small
    nu_t, inv_inertia, dt, steps = 0.005, 1000.0, 0.002, 50
    sim = spinning({"vorticity": nu_t, "vorticity_inverse_inertia": inv_inertia, "vorticity_viscosity": 1e-4}, steps)
    term = next(f for f in sim.solver.extra_forces if isinstance(f, Micropolar))
    w = term.angular_velocity(sim.state)
    x, v, n = sim.state.slots()
    inner = np.linalg.norm(x - x.mean(0), axis=1) < 0.14  # a full neighbourhood: 3.5 spacings inside the surface
    assert inner.sum() > 100
    # dω/dt = I⁻¹ ν_t (∇×v − 2ω) = 2 I⁻¹ ν_t (Ω − ω) from ω = 0, stepped explicitly as SPlisHSPlasH steps it
    expected = OMEGA[2] * (1.0 - (1.0 - 2.0 * inv_inertia * nu_t * dt) ** steps)  # 0.636 Ω
    assert np.mean(w[inner, 2]) == pytest.approx(expected, rel=0.03)
    assert np.abs(w[inner, :2]).max() < 1e-3 * OMEGA[2]  # about the axis it turns about, nothing else
    # and the flow keeps turning at Ω
    r = x[inner] - x.mean(0)
    spin = np.cross(r, v[inner])[:, 2] / np.maximum((r[:, :2] ** 2).sum(1), 1e-12)
    assert np.median(spin) == pytest.approx(OMEGA[2], rel=0.03)


def test_no_vorticity_builds_no_pass_and_runs_as_before():
    plain = spinning({}, 20)
    zero = spinning({"vorticity": 0.0, "vorticity_viscosity": 0.3, "vorticity_inverse_inertia": 2.0}, 20)
    assert not any(isinstance(f, Micropolar) for f in zero.solver.extra_forces)
    assert np.array_equal(plain.snapshot()["x"], zero.snapshot()["x"])
