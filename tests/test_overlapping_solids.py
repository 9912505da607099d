"""Still solids that overlap (`overlapping_solids: allow`, as SPlisHSPlasH's scenes have them): their boundary particles
share the boundary's volume, so two coincident boxes act on the fluid as one box does, and their forces add up to
its force. CPU, a few hundred particles."""

import numpy as np
import pytest
from pydantic import ValidationError

from solver.config import JobSpec
from solver.simulation import Simulation

BOX = {"type": "box", "lo": [0.24, 0.0, 0.12], "hi": [0.36, 0.2, 0.28]}


def tank(solids, **over):
    return {"kind": "custom", "spacing": 0.04, "container": {"type": "box", "lo": [0, 0, 0], "hi": [0.6, 0.4, 0.4]},
            "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.6, 0.28, 0.4]}}], "solids": solids, **over}


def run(scene, steps=40):
    sim = Simulation({"scene": scene, "params": {"dt": 0.002}}, device="cpu")
    return sim, [sim.step() for _ in range(steps)]


def test_the_lab_refuses_overlapping_solids_unless_the_scene_allows_them():
    two = [{"name": "a", "shape": BOX}, {"name": "b", "shape": BOX}]
    with pytest.raises(ValidationError, match="solids 'a' and 'b' overlap"):
        JobSpec.model_validate({"scene": tank(two)})
    JobSpec.model_validate({"scene": tank(two, overlapping_solids="allow")})
    moving = [two[0], two[1] | {"motion": {"type": "velocity"}}]  # a moving solid's contacts need it apart
    with pytest.raises(ValidationError, match="solids 'a' and 'b' overlap"):
        JobSpec.model_validate({"scene": tank(moving, overlapping_solids="allow")})


def test_two_coincident_boxes_act_as_one_and_their_forces_add_up_to_its_force():
    one_sim, one = run(tank([{"name": "box", "shape": BOX}]))
    two_sim, two = run(tank([{"name": "a", "shape": BOX}, {"name": "b", "shape": BOX}], overlapping_solids="allow"))
    # the same fluid, to float32 rounding (a hundredth of a spacing after 40 steps; each box counting its own
    # volume in full, the boundary twice as dense, moves it by 3.7 spacings)
    assert np.abs(one_sim.snapshot()["x"] - two_sim.snapshot()["x"]).max() < 0.02 * 0.04
    f_one = np.array([r.forces["box"] for r in one[5:]])
    f_a, f_b = (np.array([r.forces[k] for r in two[5:]]) for k in ("a", "b"))
    assert np.array_equal(f_a, f_b)  # the pair shares it evenly
    assert f_one[:, 1].mean() > 0  # the submerged box is pushed up
    assert (f_a + f_b).mean(0) == pytest.approx(f_one.mean(0), abs=0.05 * f_one[:, 1].mean())


def test_a_splishsplash_wall_sunk_into_its_floor_is_allowed_and_a_scene_without_overlap_is_not_changed():
    from solver.splishsplash import job_with_translated_scene

    def box(t, s):
        return {"geometryFile": "UnitBox.obj", "translation": t, "scale": s, "isDynamic": False}

    data = {"Configuration": {"particleRadius": 0.02},  # the Crown scene's layout: walls 0.05 m into the floor
            "RigidBodies": [box([0.0, -0.15, 0.0], [1.2, 0.3, 1.2]), box([0.45, 0.2, 0.0], [0.1, 0.5, 0.8])],
            "FluidBlocks": [{"start": [-0.3, 0.02, -0.3], "end": [0.3, 0.3, 0.3]}]}
    spec = JobSpec.model_validate(job_with_translated_scene(data))
    assert spec.scene.overlapping_solids == "allow"
    assert any("overlapping_solids: allow" in w for w in spec.scene.source.warnings)
    data["RigidBodies"][1]["translation"][1] = 0.25  # standing on the floor: touching, no overlap
    assert JobSpec.model_validate(job_with_translated_scene(data)).scene.overlapping_solids == "refuse"
