"""Grid, sort and neighbour lists equal brute force; particles outside the domain are removed and counted."""

import numpy as np
import pytest
from small_scenes import tiny_hydrostatic

from solver import JobSpec, Simulation
from solver.boundary import WALL_GAMMA, Solid, boundary_volumes, sample_box_container


def _sim(boundary_storage: str = "shared"):
    return Simulation(JobSpec(scene=tiny_hydrostatic(), steps=1, backend={"boundary_storage": boundary_storage}), device="cpu")


def _brute(q, pts, h, exclude_self):
    d = np.linalg.norm(q[:, None, :] - pts[None, :, :], axis=2)
    m = d < h
    if exclude_self:
        np.fill_diagonal(m, False)
    return m


@pytest.mark.parametrize("storage", ["shared", "lists"])
def test_lists_equal_brute_force_on_awkward_points(storage):
    sim = _sim(storage)
    n = sim.capacity
    rng = np.random.default_rng(3)
    lo, hi = np.array(sim.model.grid.origin), np.array(sim.model.grid.origin) + sim.model.h * np.array(sim.model.grid.dims)
    pts = rng.uniform(lo, hi, (n, 3))
    pts[:50] = pts[50:100]  # exact duplicates
    k = np.arange(100, 200)
    pts[k, 0] = lo[0] + sim.model.h * rng.integers(1, sim.model.grid.dims[0], len(k))  # on cell borders
    pts[200:230] = hi + rng.uniform(0.01, 1.0, (30, 3))  # outside the grid: lost
    pts[230:240] = lo - rng.uniform(0.01, 1.0, (10, 3))
    x = sim.state.x.numpy()  # (n, 3), or (n, 4) with the mass in the 4th column (layout vec4)
    x[:, :3] = pts
    sim.state.x.assign(x)
    sim.solver.find_neighbors(sim.state, sim.data)
    n_active = int(sim.state.n_active.numpy()[0])
    assert n_active == n - 40
    x = sim.state.x.numpy()[:n_active, :3].astype(np.float64)
    inside = np.all((pts >= lo) & (pts < hi), axis=1)
    assert set(sim.state.pid.numpy()[:n_active]) == set(np.nonzero(inside)[0])
    # the particle ids travel with the particles
    assert np.allclose(pts[sim.state.pid.numpy()[:n_active]], x, atol=1e-6)
    counts, nbr = sim.data.nbr_count.numpy(), sim.data.nbr.numpy()
    want = _brute(x, x, sim.model.h, exclude_self=True)
    for i in range(n_active):
        got = set(nbr[k, i] for k in range(counts[i]))
        assert got == set(np.nonzero(want[i])[0]), i
    bcounts = sim.data.bnbr_count.numpy()
    # shared: particle i's boundary entries follow its fluid ones in the fluid list
    bnbr, first = (nbr, counts) if storage == "shared" else (sim.data.bnbr.numpy(), np.zeros_like(counts))
    bwant = _brute(x, sim.model.bx.numpy().astype(np.float64), sim.model.h, exclude_self=False)
    for i in range(0, n_active, 7):
        assert set(bnbr[first[i] + k, i] for k in range(bcounts[i])) == set(np.nonzero(bwant[i])[0])
    # data are reordered along the cell curve: keys ascend (computed in the kernel's float32 arithmetic)
    c = np.floor((sim.state.x.numpy()[:n_active, :3] - np.float32(sim.model.grid.origin)) * np.float32(1.0 / sim.model.grid.cell)).astype(int)
    nx, ny, _ = sim.model.grid.dims
    keys = c[:, 0] + nx * (c[:, 1] + ny * c[:, 2])
    assert np.all(np.diff(keys) >= 0)


def test_lost_particles_are_counted_not_kept():
    sim = _sim()
    x = sim.state.x.numpy()
    x[:5, 1] += 10.0  # five particles far above the box
    sim.state.x.assign(x)
    rec = sim.step()
    assert rec.lost == 5 and rec.fluid == sim.capacity - 5
    assert np.all(np.isfinite(sim.snapshot()["x"]))


def test_wall_volume_puts_first_layer_at_rest_density():
    d, h = 0.05, 0.1
    pts = sample_box_container((0, 0, 0), (1, 1, 1), d)
    assert len(np.unique(np.round(pts / d, 6), axis=0)) == len(pts)  # no duplicate boundary particle
    v = boundary_volumes([Solid("box", "box", pts, False)], h, "cpu")
    face = np.argmin(np.linalg.norm(pts - np.array([0.525, -0.025, 0.525]), axis=1))
    # γ-corrected Akinci volume of a flat wall particle: one lattice cell
    assert abs(v[face] / d**3 - 1.0) < 1e-3 and 0.6 < WALL_GAMMA < 0.8
