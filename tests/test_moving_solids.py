"""Solids that move: on a prescribed path (the fluid feels the moving boundary) and as bodies (gravity, the fluid's
force, contacts). CPU, a few thousand particles."""

import copy

import numpy as np
import pytest
from pydantic import ValidationError

from solver.config import JobSpec
from solver.simulation import Simulation


def tank(solids, hi=(0.8, 0.5, 0.4), fluid_hi=(0.4, 0.4, 0.4), spacing=0.04, **over):
    return {"kind": "custom", "spacing": spacing, "container": {"type": "box", "lo": [0, 0, 0], "hi": list(hi)},
            "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": list(fluid_hi)}}], "solids": solids, **over}


STILL = tank([{"name": "ball", "shape": {"type": "sphere", "center": [0.6, 0.12, 0.2], "radius": 0.1}},
              {"name": "brick", "shape": {"type": "box", "lo": [0.2, 0.0, 0.05], "hi": [0.3, 0.1, 0.15]}}])


def run(scene, steps, dt=0.002):
    sim = Simulation({"scene": scene, "params": {"dt": dt}}, device="cpu")
    return sim, [sim.step() for _ in range(steps)]


def test_a_still_scene_builds_nothing_that_moves():
    sim = Simulation({"scene": STILL}, device="cpu")
    assert sim.bodies is None and sim.solver.moving is None
    assert sim.model.bv.shape == (1,)  # the kernels' placeholder, never read


def test_solids_on_a_motion_that_stays_put_run_bit_for_bit_as_still_ones():
    # the moving variant (boundary placed and sorted again every step, velocities in Dρ/Dt, containment in the
    # solids' frames) reproduces the still scene exactly when the motion is zero
    still, a = run(STILL, 80)
    moved = copy.deepcopy(STILL)
    moved["solids"][0]["motion"] = {"type": "velocity"}
    moved["solids"][1]["motion"] = {"type": "sinusoid"}
    sim, b = run(moved, 80)
    assert sim.solver.moving is not None
    assert np.array_equal(still.snapshot()["x"], sim.snapshot()["x"])
    assert a[-1].forces == b[-1].forces


def test_a_towed_sphere_feels_drag_against_its_motion_and_none_before():
    speed, start, r = 0.5, 0.15, 0.08
    scene = tank([{"name": "ball", "shape": {"type": "sphere", "center": [0.25, 0.2, 0.2], "radius": r},
                   "motion": {"type": "velocity", "velocity": [speed, 0.0, 0.0], "start": start}}],
                 hi=(1.0, 0.45, 0.4), fluid_hi=(1.0, 0.4, 0.4))
    sim, recs = run(scene, 225)
    buoyancy = 1000 * 9.81 * 4 / 3 * np.pi * r**3
    fx = np.array([rec.forces["ball"][0] for rec in recs])
    t = np.array([rec.time for rec in recs])
    before = fx[(t > 0.05) & (t < start)]
    towing = fx[t > start + 0.1]
    assert abs(before.mean()) < 0.1 * buoyancy
    assert towing.mean() < -0.1 * buoyancy  # drag, against +x
    x = recs[-1].bodies["ball"]["x"][0]
    assert x == pytest.approx(0.25 + speed * (recs[-1].time - recs[-1].dt - start), abs=1e-9)
    assert recs[-1].bodies["ball"]["v"][0] == pytest.approx(speed)
    # no fluid left inside the sphere where it now stands
    fluid = sim.snapshot()["x"]
    centre = np.asarray(sim.bodies.solids[0].x)
    assert np.linalg.norm(fluid - centre, axis=1).min() > r - 0.5 * 0.04


def test_a_table_path_is_interpolated_and_rotates():
    scene = tank([{"name": "paddle", "shape": {"type": "box", "lo": [0.55, 0.05, 0.1], "hi": [0.6, 0.3, 0.3]},
                   "motion": {"type": "table", "times": [0.0, 0.1], "positions": [[0, 0, 0], [0.05, 0, 0]],
                              "rotations": [[0, 0, 0], [0, 0, 10]]}}])
    sim, recs = run(scene, 60)
    pose = recs[25].bodies["paddle"]  # at t = 0.05 (the step's start)
    assert pose["x"][0] == pytest.approx(0.575 + 0.025, abs=1e-9)
    angle = 2 * np.degrees(np.arccos(pose["q"][0]))
    assert angle == pytest.approx(5.0, abs=1e-6)
    assert pose["omega"][2] == pytest.approx(np.radians(100.0), rel=1e-6)
    assert recs[-1].bodies["paddle"]["v"] == (0.0, 0.0, 0.0)  # held at the table's end


def test_a_body_dropped_in_air_falls_freely_and_lands_on_the_floor():
    d, r = 0.04, 0.06
    scene = tank([{"name": "stone", "shape": {"type": "sphere", "center": [0.6, 0.3, 0.2], "radius": r},
                   "body": {"density": 2500.0}}], fluid_hi=(0.2, 0.1, 0.4), spacing=d)
    sim, recs = run(scene, 200)
    v = np.array([rec.bodies["stone"]["v"][1] for rec in recs])
    assert v[40] == pytest.approx(-9.81 * 40 * 0.002, rel=1e-6)  # nothing but gravity in the air
    y = np.array([rec.bodies["stone"]["x"][1] for rec in recs])
    assert y.min() > r - 0.25 * d  # the contact holds it at the floor
    assert abs(y[-1] - r) < 0.25 * d and abs(v[-1]) < 0.05


def test_a_dense_body_sinks_and_a_light_one_rises():
    d, r = 0.04, 0.08
    out = {}
    for rho in (3000.0, 300.0):
        scene = tank([{"name": "ball", "shape": {"type": "sphere", "center": [0.3, 0.2, 0.2], "radius": r},
                       "body": {"density": rho}}], hi=(0.6, 0.45, 0.4), fluid_hi=(0.6, 0.4, 0.4), spacing=d, settle_time=0.1)
        _, recs = run(scene, 90)
        out[rho] = recs[-1].bodies["ball"]["v"][1]
    assert out[3000.0] < -0.1
    assert out[300.0] > 0.1


def test_scene_fields_of_moving_solids_are_checked():
    ball = {"name": "b", "shape": {"type": "sphere", "center": [0.6, 0.3, 0.2], "radius": 0.05}}
    with pytest.raises(ValidationError, match="either density or mass"):
        JobSpec.model_validate({"scene": tank([ball | {"body": {}}])})
    with pytest.raises(ValidationError, match="either on a prescribed motion or as a body"):
        JobSpec.model_validate({"scene": tank([ball | {"body": {"mass": 1.0}, "motion": {"type": "velocity"}}])})
    with pytest.raises(ValidationError, match="measure"):
        JobSpec.model_validate({"scene": tank([ball | {"body": {"mass": 1.0}, "measure": False}])})
    with pytest.raises(ValidationError, match="times must increase"):
        JobSpec.model_validate({"scene": tank([ball | {"motion": {"type": "table", "times": [0, 0], "positions": [[0, 0, 0]] * 2}}])})


def test_a_body_resumes_from_its_checkpoint():
    scene = tank([{"name": "ball", "shape": {"type": "sphere", "center": [0.6, 0.3, 0.2], "radius": 0.06},
                   "body": {"density": 2000.0}}], fluid_hi=(0.2, 0.1, 0.4))
    sim, _ = run(scene, 20)
    ck = sim.checkpoint()
    again = Simulation({"scene": scene, "params": {"dt": 0.002}}, device="cpu", checkpoint=ck)
    a, b = sim.step(), again.step()
    assert a.bodies["ball"] == b.bodies["ball"]


@pytest.mark.slow
def test_the_dam_break_with_objects_example_runs_and_carries_its_bodies():
    from pathlib import Path

    import yaml

    spec = yaml.safe_load((Path(__file__).parents[1] / "examples" / "dam_break_objects.yaml").read_text())
    spec["scene"]["spacing"] = 0.1
    sim = Simulation(spec, device="cpu")
    recs = [sim.step() for _ in range(350)]
    sphere = [r.bodies["sphere"] for r in recs]
    assert sphere[-1]["x"][1] < 2.0 - 0.3  # it fell into the water
    assert recs[-1].bodies["cylinder"]["x"][0] != 1.35 or recs[-1].bodies["sphere"]["x"][0] != 1.65  # carried sideways
    assert all(np.isfinite(r.max_speed) for r in recs) and recs[-1].lost == 0


def test_a_mooring_holds_a_light_body_under_water():
    r, k = 0.06, 400.0
    ball = {"name": "buoy", "shape": {"type": "sphere", "center": [0.3, 0.16, 0.2], "radius": r},
            "body": {"density": 300.0, "moorings": [{"anchor": [0.3, 0.0, 0.2], "attach": [0.3, 0.1, 0.2], "stiffness": k,
                                                     "rest_length": 0.1, "damping": 5.0}]}}
    sim, recs = run(tank([ball], hi=(0.6, 0.45, 0.4), fluid_hi=(0.6, 0.4, 0.4)), 200)
    y = np.array([rec.bodies["buoy"]["x"][1] for rec in recs])
    # free, it would rise to the surface (0.4 m); the line stops it near where it holds the net buoyancy
    net = (1000.0 - 300.0) * 9.81 * 4 / 3 * np.pi * r**3
    assert y.max() < 0.4 - r
    assert abs(y[-1] - (0.16 + net / k)) < 0.03


def test_fluid_and_bodies_keep_momentum_to_the_impulses_of_walls_solids_and_gravity():
    # a dam break through a still obstacle into a loose box: every put-back of fluid at the walls, the obstacle and
    # the box is a momentum exchange with that surface (solver/containment.py), so P(t) − P(0) is gravity's impulse, the
    # reactions of the forces measured on the container and the obstacle, the contacts' and the bodies' unforced part
    scene = tank([{"name": "post", "shape": {"type": "box", "lo": [0.3, 0.0, 0.0], "hi": [0.34, 0.06, 0.1]}},
                  {"name": "box", "shape": {"type": "box", "lo": [0.45, 0.0, 0.05], "hi": [0.55, 0.1, 0.15]}, "body": {"density": 800.0}}],
                 hi=(0.6, 0.4, 0.2), fluid_hi=(0.2, 0.25, 0.2), spacing=0.025, measure_container=True)
    sim = Simulation({"scene": scene, "params": {"dt": 0.002}}, device="cpu")
    m, g, bodies = sim.model.mass, np.asarray(sim.model.gravity), sim.bodies
    ball = bodies.solids[0].body

    def momentum():
        return m * sim.snapshot()["v"].astype(np.float64).sum(0) + ball.mass * ball.v

    p0, outside, reached, worst, put_backs = momentum(), np.zeros(3), np.zeros(3), np.zeros(3), 0
    for _ in range(200):
        r = sim.step()
        outside += r.dt * ((r.fluid * m + ball.mass) * g - np.asarray(r.forces["container"]) - np.asarray(r.forces["post"]))
        put_backs += r.past_walls + r.inside_solids
        p = momentum() - p0
        reached = np.maximum(reached, np.abs(p))
        worst = np.maximum(worst, np.abs(p - outside - bodies.contact_impulse - bodies.unforced_impulse))
    assert put_backs > 100 and r.lost == 0
    assert np.all(worst[:2] < 0.01 * reached[:2]), (worst, reached)
