"""The Backend switches change speed, never physics; the curves are bijections with local neighbours.

Every switch value is exercised on a small dam break (1.2 × 0.8 × 0.4 m box, 0.4³ m of fluid at
spacing 0.05: 512 particles, 4 × 4 × ... cells) against the default backend of the same precision,
comparing per particle id (`Simulation.snapshot`), and a tiny immersed sphere compares the force.

Tolerances. Different neighbour orders only reorder floating-point sums: fp32 rounding (~1e-7
relative per sum) amplified over a few solver iterations and steps; measured ≤ 1e-5 relative in ρ,
asserted at 2e-5 (fp32) and 1e-9 (fp64). The kernel tables differ from the direct kernel by the
linear-interpolation error (measured 1.5e-6 of max W and 3e-6 of max |∇W|, the bound of
`kernels.table_error_bound`): a real, if small, change of the model, not a rounding. The solvers
respond to it non-smoothly (only compression is corrected, ρ* ← max(ρ*, ρ0), and a particle of
the lattice starts at ρ0 within 3e-5, right at that kink; the convergence test may flip one
iteration), so a particle near the kink moves by up to a few η (η = 1e-4 ρ0, the solver's own
tolerance) while the bulk moves by the kernel error: asserted median |Δρ| ≤ 1e-4 ρ0 (measured
1e-5 to 6e-5) and max ≤ 20η = 2e-3 ρ0 (measured 1e-4 to 1e-3). The interpolation of a convex W
biases ρ up by ~1e-5 everywhere, compression the solver then removes: velocities move by about
δρ/ρ0 · h/Δt per step (asserted median 6e-3 m/s, measured 2.6e-3), positions by ~1.5e-4 d.
The same two-level test (median at the precision's tolerance... of the table, max at 20η) is used
where the fluid starts at rest on the lattice (sphere) or with holes (lost particles): there every
particle sits at the clamp, so even a reordered sum switches a few particles' correction.
The force on the sphere must agree within 5e-3 of its largest |F_y| (measured ≤ 4e-4 direct).
"""

import numpy as np
import pytest
import warp as wp

from solver import Backend, JobSpec, Simulation, SimulationFailed
from solver.curves import CURVE_NAMES, curve_params, hilbert_key, key_table, keys_numpy, morton_key, xyz_key
from solver.kernels import table_error_bound
from solver.neighbors import Grid
from solver.simulation import bytes_per_particle

DAM = {"kind": "dam_break", "box": [1.2, 0.8, 0.4], "fluid": [0.4, 0.4, 0.4], "spacing": 0.05}
SPHERE = {"kind": "immersed_sphere", "box": [0.6, 0.6, 0.6], "fluid_height": 0.5, "radius": 0.12, "spacing": 0.05,
          "settle_time": 0.0}
STEPS = 6
ETA = 1e-4  # the density solver's threshold (fraction of ρ0), the default
FORCE_TOL = 5e-3  # of the largest |F_y|: measured ≤ 4e-4 (direct, any switch), see the table rows

# 16 combinations: every value of every switch, all four curves, each with and without the key table
COMBOS = [
    {"curve": "random"},
    {"curve": "random", "neighbor_storage": "cells", "layout": "vec3"},
    {"curve": "xyz", "curve_table": True, "neighbor_order": "sorted"},
    {"curve": "morton"},
    {"curve": "morton", "curve_table": True, "sort_every": 4, "neighbor_storage": "cells"},
    {"curve": "hilbert"},
    {"curve": "hilbert", "curve_table": True, "neighbor_order": "sorted", "layout": "vec3"},
    {"curve": "hilbert", "sort_every": 3, "kernel_eval": "table"},
    {"sort_every": 500, "neighbor_order": "sorted"},
    {"kernel_eval": "table_const", "layout": "vec3"},
    {"neighbor_storage": "cells"},
    {"precision": "fp64", "curve": "hilbert", "neighbor_storage": "cells", "sort_every": 2},
    {"precision": "fp64", "curve": "random", "layout": "vec3", "kernel_eval": "table"},
    {"precision": "fp64", "curve": "morton", "neighbor_order": "sorted", "kernel_eval": "table_const"},
    {"precision": "fp64", "layout": "vec3", "curve_table": True},
    {"precision": "fp64"},
    {"boundary_storage": "cells"},
    {"boundary_storage": "cells", "curve": "morton", "curve_table": True, "sort_every": 3},
    {"layout": "vec4_kappa"},
    {"layout": "vec4_kappa", "precision": "fp64", "neighbor_storage": "cells", "curve": "hilbert"},
    {"boundary_storage": "lists"},
    {"boundary_storage": "shared", "neighbor_order": "sorted", "curve": "hilbert", "sort_every": 3, "layout": "vec4_kappa"},
    {"cells_per_support": 2},
    {"cells_per_support": 2, "neighbor_storage": "cells"},
    {"cells_per_support": 2, "boundary_storage": "cells", "precision": "fp64", "sort_every": 3},
]
SPHERE_COMBOS = [COMBOS[k] for k in (1, 4, 7, 9, 11, 16, 18, 21)]


def _run(scene, backend, steps=STEPS):
    # plain Jacobi (ω = 1): the over-relaxed solve (a moving scene's default) amplifies the summation order's rounding
    # by about ω (max |Δρ|/ρ0 2.5–3.1·10⁻⁵ against the bound of 2·10⁻⁵); the switches are backends, ω a parameter
    sim = Simulation(JobSpec(scene=scene, backend=backend, steps=steps, params={"density_relaxation": 1.0}), device="cpu")
    recs = [sim.step() for _ in range(steps)]
    return sim, recs


_BASE: dict = {}


def _baseline(scene_name, scene, precision):
    key = (scene_name, precision)
    if key not in _BASE:
        sim, recs = _run(scene, {"precision": precision})
        _BASE[key] = (sim.snapshot(), recs)
    return _BASE[key]


def _tolerance(num, kinked=False):
    """(max, median) of |Δρ|/ρ0; positions and velocities (per particle) scale from them."""
    if num.get("kernel_eval", "direct") != "direct" or kinked:
        return 20 * ETA, 1e-4
    t = 2e-5 if num.get("precision", "fp32") == "fp32" else 1e-9
    return t, t


def _compare(base, got, num, kinked=False):
    """Per particle id. `kinked`: a lattice at rest (sphere) or with holes, i.e. particles sitting at the
    solvers' clamp, where a rounding-level change may switch one particle's correction on or off."""
    (s0, r0), (s1, r1) = base, got
    tol, tol_median = _tolerance(num, kinked)
    assert np.array_equal(s0["id"], s1["id"])
    drho = np.abs(s1["rho"].astype(np.float64) - s0["rho"]) / 1000.0
    dx = np.linalg.norm(s1["x"].astype(np.float64) - s0["x"], axis=1)
    dv = np.linalg.norm(s1["v"].astype(np.float64) - s0["v"], axis=1)
    assert drho.max() <= tol and np.median(drho) <= tol_median, (num, drho.max(), np.median(drho))
    # positions, × the spacing (the tables shift the bulk by ~1.5e-4 d over the 6 steps: a consistent model change)
    dx_median = 3e-4 if num.get("kernel_eval", "direct") != "direct" else tol_median
    assert dx.max() <= tol * 0.05 and np.median(dx) <= dx_median * 0.05, (num, dx.max(), np.median(dx))
    # velocities: a density bias δ = δρ/ρ0 is compression the solver removes, Δv ≈ δ·h/Δt per step
    # (δ ≈ 3e-5 for the tables: Δv ≈ 3e-5 · 33 m/s · 6 steps = 6e-3 m/s, measured median 2.6e-3)
    dv_tol = (5e-2, 6e-3) if num.get("kernel_eval", "direct") != "direct" else (tol * 25.0, tol_median * 10.0)
    assert dv.max() <= dv_tol[0] and np.median(dv) <= dv_tol[1], (num, dv.max(), np.median(dv))
    for a, b in zip(r0, r1):
        assert abs(a.density_iterations - b.density_iterations) <= 1
        assert abs(a.divergence_iterations - b.divergence_iterations) <= 1
        assert a.fluid == b.fluid and a.lost == b.lost


@pytest.mark.parametrize("num", COMBOS, ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()))
def test_switches_give_the_default_physics(num):
    base = _baseline("dam", DAM, num.get("precision", "fp32"))
    sim, recs = _run(DAM, num)
    assert recs[-1].max_speed > 0.05  # the dam is moving: the comparison is not of a fluid at rest
    _compare(base, (sim.snapshot(), recs), num)
    if num.get("neighbor_storage") == "cells":
        assert sim.data.nbr.shape == (1, 1) and sim.data.bnbr.shape == (1, 1)  # no list memory
    if num.get("boundary_storage", "shared") in ("cells", "shared") and num.get("neighbor_storage") != "cells":
        assert sim.data.bnbr.shape == (1, 1) and sim.data.nbr.shape == (sim.spec.backend.max_fluid_neighbors, sim.capacity)
    if num.get("boundary_storage") == "lists":
        assert sim.data.bnbr.shape == (sim.spec.backend.max_boundary_neighbors, sim.capacity)


@pytest.mark.parametrize("num", SPHERE_COMBOS, ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()))
def test_switches_give_the_default_force(num):
    base = _baseline("sphere", SPHERE, num.get("precision", "fp32"))
    sim, recs = _run(SPHERE, num)
    _compare(base, (sim.snapshot(), recs), num, kinked=True)
    f0 = np.array([r.forces["sphere"] for r in base[1]])
    f1 = np.array([r.forces["sphere"] for r in recs])
    scale = np.abs(f0[:, 1]).max()
    assert scale > 1.0  # the fluid pushes on the sphere
    err = np.max(np.abs(f1 - f0))
    if num.get("kernel_eval", "direct") == "direct":
        assert err <= FORCE_TOL * scale, (num, err / scale)
    else:
        # the tables' density bias δ ≈ 3e-5 is removed as compression by the particles next to the
        # sphere: each gets an extra impulse m δ h/Δt per step, i.e. a force ≤ n_shell m δ h / Δt²
        x = sim.snapshot()["x"]
        d, dt, box = SPHERE["spacing"], sim.params.dt, SPHERE["box"]
        center = np.array([box[0] / 2, SPHERE["fluid_height"] / 2, box[2] / 2])
        n_shell = int(np.sum(np.linalg.norm(x - center, axis=1) < SPHERE["radius"] + 2 * d))
        bound = n_shell * 1000.0 * d**3 * 3e-5 * (2 * d) / dt**2
        assert err <= bound, (num, err, bound)


@pytest.mark.parametrize("num", [{"sort_every": 5}, {"sort_every": 5, "neighbor_storage": "cells", "curve": "hilbert"},
                                 {"curve": "random"}])
def test_particles_lost_between_sorts_are_excluded(num):
    """Particles pushed out of the domain on a non-sort step vanish from counts and neighbours at once."""
    runs = []
    for n in ({}, num):
        sim = Simulation(JobSpec(scene=DAM, backend=n, steps=8), device="cpu")
        recs = [sim.step() for _ in range(2)]
        x = sim.state.x.numpy()
        pid = sim.state.pid.numpy()
        out = np.isin(pid, np.arange(0, 512, 37))  # 14 particles, spread through the block
        x[out, 1] += 10.0  # far above the box
        sim.state.x.assign(x)
        recs += [sim.step() for _ in range(3)]  # steps 3–5: no sort for sort_every = 5
        runs.append((sim, recs))
    (s0, r0), (s1, r1) = runs
    assert [r.lost for r in r1] == [r.lost for r in r0] == [0, 0, 14, 14, 14]
    assert [r.fluid for r in r1] == [512 - r.lost for r in r0]
    if num.get("sort_every", 1) > 1:
        assert int(s1.state.n_active.numpy()[0]) == 512  # still in their slots: not yet compacted
    _compare((s0.snapshot(), r0), (s1.snapshot(), r1), num, kinked=True)
    assert len(s1.snapshot()["id"]) == 512 - 14


def _grid_cells(dims):
    z, y, x = np.meshgrid(*(np.arange(d) for d in dims[::-1]), indexing="ij")
    return np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)


@wp.kernel
def _device_keys(cells: wp.array(dtype=wp.vec3i), cp: wp.vec4i, which: int, out: wp.array(dtype=wp.int32)):
    i = wp.tid()
    if which == 0:
        out[i] = xyz_key(cells[i], cp)
    elif which == 1:
        out[i] = morton_key(cells[i], cp)
    else:
        out[i] = hilbert_key(cells[i], cp)


@pytest.mark.parametrize("dims", [(5, 7, 3), (8, 8, 8), (13, 4, 9), (1, 6, 2)])
def test_curves_are_bijections_and_device_matches_host(dims):
    cells = _grid_cells(dims)
    n = len(cells)
    for curve in CURVE_NAMES:
        cp, n_keys = curve_params(curve, dims)
        k = keys_numpy(curve, cells, dims)
        assert len(np.unique(k)) == n and k.min() >= 0 and k.max() < n_keys, curve
        if curve != "random":
            dev = wp.zeros(n, dtype=wp.int32, device="cpu")
            wp.launch(_device_keys, n, inputs=[wp.array(cells, dtype=wp.vec3i, device="cpu"), wp.vec4i(*cp),
                                               ("xyz", "morton", "hilbert").index(curve)], outputs=[dev], device="cpu")
            assert np.array_equal(dev.numpy(), k), curve
        table = key_table(curve, dims)  # compact ranks along the curve: a permutation of the cells
        assert np.array_equal(np.sort(table), np.arange(n))
        assert np.array_equal(np.argsort(table), np.argsort(k, kind="stable"))
        g = Grid((0.0, 0.0, 0.0), 1.0, dims, n, curve, True, cp)
        assert np.array_equal(g.keys_numpy(cells + 0.5), table)


@pytest.mark.parametrize("b", [1, 2, 3, 4])
def test_hilbert_consecutive_keys_are_adjacent_cells(b):
    dims = (2**b,) * 3
    cells = _grid_cells(dims)
    order = cells[np.argsort(keys_numpy("hilbert", cells, dims))]
    steps = np.abs(np.diff(order, axis=0)).sum(axis=1)
    assert np.all(steps == 1)
    assert np.array_equal(order[0], [0, 0, 0])


def test_morton_blocks_are_local():
    dims = (8, 8, 8)
    cells = _grid_cells(dims)
    order = cells[np.argsort(keys_numpy("morton", cells, dims))]
    for level in (1, 2):  # every aligned run of 8^level keys is a cube of side 2^level
        run = order.reshape(-1, 8**level, 3)
        assert np.all(run.max(axis=1) - run.min(axis=1) == 2**level - 1)
    # on a flat, non-cubic grid (keys padded, resp. compacted by the table): runs of 64 consecutive
    # cells are compact for Morton and Hilbert, a 16 × 4 slab for XYZ
    dims = (16, 16, 4)
    cells = _grid_cells(dims)
    extent = {}
    for c in ("xyz", "morton", "hilbert"):
        run = cells[np.argsort(key_table(c, dims))].reshape(-1, 64, 3)
        extent[c] = (run.max(axis=1) - run.min(axis=1)).sum(axis=1).mean()
    assert extent["morton"] == 9 and extent["hilbert"] <= 10 and extent["xyz"] == 18, extent


def test_table_error_bound_is_small():
    assert table_error_bound() < 2e-6


def test_viewer_frames_read_the_padded_layout():
    from server.viewer_frames import FrameGatherer

    frames = []
    for layout in ("vec3", "vec4"):
        sim, _ = _run(DAM, {"layout": layout}, steps=2)
        frames.append(FrameGatherer(sim, 1 << 20).gather("speed"))
    assert np.array_equal(frames[0].points, frames[1].points)
    assert np.allclose(frames[0].scalar, frames[1].scalar, rtol=1e-4, atol=1e-6) and frames[1].scalar.max() > 0


def _device_bytes(sim) -> int:
    # every Warp array the simulation holds, as allocated
    return sim.device_bytes()


def test_memory_per_particle_by_storage():
    """Lists cost their slots; sharing the fluid list (the default) or walking the boundary cells drops the boundary list (≤ 400 B/particle)."""
    scene = DAM | {"box": [1.6, 0.8, 0.8], "fluid": [0.8, 0.6, 0.8]}
    out = {}
    for name, num in (("lists", {"boundary_storage": "lists"}), ("shared", {}), ("boundary cells", {"boundary_storage": "cells"}),
                      ("cells", {"neighbor_storage": "cells"})):
        sim = Simulation(JobSpec(scene=scene, backend=num), device="cpu")
        est, _ = bytes_per_particle(sim.spec)
        measured = _device_bytes(sim) / sim.capacity
        # the estimate counts the per-fluid-particle arrays; the rest (boundary, cells, stats) is a share on top
        assert est <= measured <= est + 120, (name, est, measured)
        out[name] = est
    nf, nb = Backend().max_fluid_neighbors, Backend().max_boundary_neighbors
    assert out["lists"] - out["boundary cells"] == 4 * (nb + 1)
    assert out["boundary cells"] - out["cells"] == 4 * (nf + 1)
    assert out["lists"] - out["shared"] == 4 * nb  # the boundary list's slots; its count stays
    assert out["boundary cells"] <= out["shared"] <= 400 < out["lists"]


@pytest.mark.parametrize("scene", ["dam", "sphere"])
def test_shared_boundary_lists_are_the_separate_lists_bit_for_bit(scene):
    """The boundary entries are the same walk in the same order, stored after the fluid ones: same arithmetic."""
    sc = DAM if scene == "dam" else SPHERE
    out = []
    for storage in ("lists", "shared"):
        sim = Simulation(JobSpec(scene=sc, params={"warm_start": "splishsplash"}, backend={"boundary_storage": storage}), device="cpu")
        recs = [sim.step() for _ in range(10)]
        out.append((sim.snapshot()["x"], [(r.density_iterations, r.divergence_iterations, r.forces) for r in recs]))
    assert out[0][1] == out[1][1]
    assert np.array_equal(out[0][0], out[1][0])


def test_shared_lists_report_an_overflow_of_the_sum():
    """max_fluid_neighbors bounds fluid + boundary neighbours together when shared: too few slots is a clear failure."""
    spec = JobSpec(scene=DAM, backend={"boundary_storage": "shared"})
    sim = Simulation(spec, device="cpu")
    for _ in range(20):
        sim.step()
    ckpt = sim.checkpoint()
    sim.step()  # its lists are built from the checkpointed positions
    nf, nb = sim.data.nbr_count.numpy()[: sim.capacity], sim.data.bnbr_count.numpy()[: sim.capacity]
    fluid_most, most = int(nf.max()), int((nf + nb).max())
    assert most > fluid_most  # a particle at the wall holds more entries than the fullest fluid-only list
    few = spec.model_copy(update={"backend": spec.backend.model_copy(update={"max_fluid_neighbors": most - 1})})
    with pytest.raises(SimulationFailed, match=f"{most} fluid and boundary neighbours together exceed max_fluid_neighbors={most - 1}"):
        Simulation(few, device="cpu", checkpoint=ckpt).step()


@pytest.mark.parametrize("layout", ["vec3", "vec4"])
def test_fused_divergence_mask_is_the_separate_mask_pass_bit_for_bit(layout):
    """CodeGen.fuse_divergence_mask moves the splishsplash divergence mask into the density/α pass: same arithmetic."""
    out = []
    for fused in (False, True):
        backend = {"layout": layout, "codegen": {"fuse_divergence_mask": fused}}
        sim = Simulation(JobSpec(scene=SPHERE, params={"warm_start": "splishsplash"}, backend=backend), device="cpu")
        assert sim.solver.fused_divergence_mask(sim.params) == fused
        recs = [sim.step() for _ in range(10)]
        out.append((sim.snapshot()["x"], [(r.density_iterations, r.divergence_iterations, r.forces) for r in recs]))
    assert out[0][1] == out[1][1]
    assert np.array_equal(out[0][0], out[1][0])


@pytest.mark.parametrize("unroll", [2])
def test_unrolled_list_loops_are_the_plain_loop_bit_for_bit(unroll):
    """CodeGen.list_unroll only issues the loads earlier: the same neighbours in the same order, the same sums."""
    out = []
    for u in (1, unroll):
        backend = {"boundary_storage": "shared", "codegen": {"list_unroll": u}}
        sim = Simulation(JobSpec(scene=SPHERE, params={"warm_start": "splishsplash"}, backend=backend), device="cpu")
        recs = [sim.step() for _ in range(10)]
        out.append((sim.snapshot()["x"], sim.snapshot()["v"],
                    [(r.density_iterations, r.divergence_iterations, r.forces) for r in recs]))
    assert out[0][2] == out[1][2]
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])



@pytest.mark.parametrize("storage", [{"neighbor_storage": "cells"}, {"boundary_storage": "cells"}])
def test_masked_cell_walk_is_the_one_phase_walk_bit_for_bit(storage):
    """CodeGen.masked_cell_walk tests the candidates first and sums over the set bits after: the same neighbours in the
    same order, so the same sums (the fluid's walk with neighbor_storage = cells, the boundary's with either)."""
    out = []
    for masked in (False, True):
        backend = storage | {"codegen": {"masked_cell_walk": masked}}
        sim = Simulation(JobSpec(scene=SPHERE, params={"warm_start": "splishsplash"}, backend=backend), device="cpu")
        assert sim.solver.kernels.spec.codegen.masked_cell_walk == masked
        recs = [sim.step() for _ in range(10)]
        out.append((sim.snapshot()["x"], sim.snapshot()["v"],
                    [(r.density_iterations, r.divergence_iterations, r.forces) for r in recs]))
    assert out[0][2] == out[1][2]
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])


def test_boundary_reach_marks_the_cells_within_the_walk_of_a_boundary_point():
    """A walk of the boundary cells is skipped where `boundary_reach` reads 0: it must read 1 wherever a boundary
    particle lies within the walk's reach (±per_h cells on each axis), and 0 beyond it."""
    from solver.neighbors import Grid, boundary_reach

    for per_h in (1, 2):
        g = Grid.around((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), 0.1, per_h=per_h)
        point = np.array([[0.52, 0.47, 0.33]])
        near = boundary_reach(g, point, per_h)
        home = g.cell_of(point)[0]
        cells = np.stack(np.meshgrid(*[np.arange(n) for n in g.dims], indexing="ij"), axis=-1).reshape(-1, 3)
        reach = np.all(np.abs(cells - home) <= per_h, axis=1)
        assert np.array_equal(near[g.cell_keys(cells)], reach.astype(np.uint8))
