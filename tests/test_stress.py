"""Numerical stress on small CPU scenes: a failure is reported as such, never as garbage numbers."""

import math

import numpy as np
import pytest
from small_scenes import tiny_hydrostatic

from solver import JobSpec, Simulation, SimulationFailed

DAM = {"kind": "dam_break", "box": [1.2, 0.8, 0.4], "fluid": [0.4, 0.4, 0.4], "spacing": 0.05}


def _outcome(spec, steps, prepare=None):
    """(completed steps, failure or None, records): every record must hold finite numbers."""
    sim = Simulation(spec, device="cpu")
    if prepare:
        prepare(sim)
    recs = []
    try:
        for _ in range(steps):
            recs.append(sim.step())
    except SimulationFailed as e:
        return len(recs), e, recs
    for r in recs:
        assert all(math.isfinite(v) for v in (r.max_speed, r.density_error, r.divergence_error, r.ms_total))
    assert np.all(np.isfinite(sim.snapshot()["x"]))
    return len(recs), None, recs


def test_dt_sweep_finds_a_largest_stable_step_and_reports_the_rest_as_failures():
    results = {}
    for dt in (0.001, 0.003, 0.01, 0.03, 0.1):
        done, failure, _ = _outcome(JobSpec(scene=DAM, params={"dt": dt, "warm_start": "off"}), 25)
        results[dt] = failure
        if failure is not None:
            assert failure.step == done + 1 and failure.reason
    assert results[0.001] is None and results[0.003] is None  # the paper's Δt is stable here
    assert results[0.1] is not None  # 10 cm per step with h = 10 cm is not
    stable = [dt for dt, f in results.items() if f is None]
    assert max(stable) < 0.1


def test_extreme_threshold_with_an_iteration_cap_is_honest_about_the_error():
    spec = JobSpec(scene=DAM, params={"density_threshold": 1e-9, "max_density_iterations": 3, "min_density_iterations": 0})
    done, failure, recs = _outcome(spec, 15)
    assert failure is None and done == 15
    assert all(r.density_iterations == 3 for r in recs[2:])
    # the solver stops at its cap: the reported error is the error left, above the unreachable target
    assert all(r.density_error > 1e-9 for r in recs[2:])


@pytest.mark.parametrize("speed", [3.0, 30.0])
def test_violent_initial_velocities_run_or_fail_cleanly(speed):
    def kick(sim):
        rng = np.random.default_rng(7)
        v = sim.state.v.numpy()  # (n, 3), or (n, 4) with the density in the 4th column (layout vec4)
        v[:, :3] = rng.normal(0.0, speed, (sim.capacity, 3))
        sim.state.v.assign(v)

    spec = JobSpec(scene=tiny_hydrostatic(settle_time=0.0), params={"warm_start": "off"}, failure={"max_speed": 60.0})
    done, failure, recs = _outcome(spec, 20, kick)
    if speed == 3.0:
        assert failure is None
        assert recs[-1].lost <= 0.05 * recs[-1].fluid + 1e-9 or recs[-1].lost == 0
    else:
        # 30 m/s ≈ 2 spacings per step: either the solver tames it or says it exploded
        assert failure is None or "m/s" in failure.reason or "neighbours" in failure.reason or "non-finite" in failure.reason


def test_fp32_drift_from_fp64_grows_slowly():
    snaps = {}
    for prec in ("fp32", "fp64"):
        sim = Simulation(JobSpec(scene=DAM, backend={"precision": prec}, params={"warm_start": "off"}), device="cpu")
        out = []
        for k in range(40):
            sim.step()
            if k in (9, 39):
                out.append(sim.snapshot()["x"].astype(np.float64))
        snaps[prec] = out
    d10 = np.sqrt(np.mean(np.sum((snaps["fp32"][0] - snaps["fp64"][0]) ** 2, axis=1)))
    d40 = np.sqrt(np.mean(np.sum((snaps["fp32"][1] - snaps["fp64"][1]) ** 2, axis=1)))
    assert d10 < 1e-4 and d40 < 0.1 * 0.05, (d10, d40)


def test_skipping_the_capped_iterations_source_pass_changes_nothing_but_the_report():
    """Without verify_at_cap the last, capped iteration runs no source pass: the same particles, step for step, and the
    error reported is the one its correction was computed from — what a solve with one iteration fewer measures."""
    pinned = {"min_density_iterations": 4, "max_density_iterations": 4, "min_divergence_iterations": 2, "max_divergence_iterations": 2}
    runs = {}
    for verify in (False, True):
        sim = Simulation(JobSpec(scene=DAM, params=pinned, backend={"verify_at_cap": verify}), device="cpu")
        recs = [sim.step() for _ in range(8)]
        runs[verify] = (sim.snapshot()["x"], [(r.density_iterations, r.divergence_iterations) for r in recs], recs)
    assert np.array_equal(runs[False][0], runs[True][0])
    assert runs[False][1] == runs[True][1] == [(4, 2)] * 8
    assert any(a.density_error != b.density_error for a, b in zip(runs[False][2], runs[True][2]))
    # first step, density solve only: the skipped report at a cap of 3 is the verified error after 2 corrections
    first = {}
    for verify, cap in ((False, 3), (True, 2)):
        params = {"divergence_solver": False, "warm_start": "off", "min_density_iterations": cap, "max_density_iterations": cap}
        sim = Simulation(JobSpec(scene=DAM, params=params, backend={"verify_at_cap": verify}), device="cpu")
        first[verify] = sim.step().density_error
    assert first[False] == pytest.approx(first[True], rel=1e-6) and first[True] > 0


def _kicked(max_ejected: int, n_kick: int, speed: float = 40.0):
    """The tank at rest with its `n_kick` highest particles thrown upwards at `speed`, beyond max_speed = 20 m/s."""
    sim = Simulation(JobSpec(scene=tiny_hydrostatic(settle_time=0.0), params={"warm_start": "off"},
                             failure={"max_speed": 20.0, "max_ejected": max_ejected}), device="cpu")
    x, v, n = sim.state.x.numpy(), sim.state.v.numpy(), sim.capacity
    top = np.argsort(x[:n, 1])[-n_kick:]
    v[top, :3] = 0.0
    v[top, 1] = speed
    sim.state.v.assign(v)
    return sim, sim.state.pid.numpy()[top]


def test_a_particle_thrown_past_max_speed_is_ejected_and_counted_when_allowed():
    with pytest.raises(SimulationFailed, match="a particle reached"):  # the default: the first one fails the run
        _kicked(0, 1)[0].step()
    sim, ids = _kicked(1, 1)
    recs = [sim.step() for _ in range(5)]
    assert [r.ejected for r in recs] == [1] * 5
    assert recs[-1].lost == 1 and recs[-1].fluid == sim.initial_fluid - 1  # out of the fluid at the next index pass
    assert ids[0] not in sim.snapshot()["id"]
    assert max(r.max_speed for r in recs) < 1.0  # the rest of the tank stays at rest: the thrown one is not in the maximum
    with pytest.raises(SimulationFailed, match="2 particles thrown faster than 20 m/s"):
        _kicked(1, 2)[0].step()


def test_the_ejected_count_survives_a_checkpoint_so_max_ejected_bounds_the_whole_run():
    sim, _ = _kicked(1, 1)
    sim.step()
    resumed = Simulation(sim.spec, device="cpu", checkpoint=sim.checkpoint())
    assert resumed.step().ejected == 1
    v = resumed.state.v.numpy()
    v[0, :3] = (0.0, 40.0, 0.0)  # a second one, after the resume: the limit of one is passed
    resumed.state.v.assign(v)
    with pytest.raises(SimulationFailed, match="2 particles thrown"):
        resumed.step()
