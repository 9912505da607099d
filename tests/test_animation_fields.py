"""Animation fields (`scene.animation_fields`): in a region and a time window, a quantity of the fluid set from math
expressions at the end of every step, as SPlisHSPlasH's `AnimationFields` set it (solver/splishsplash)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from solver import field_expr
from solver.animation_fields import field_source
from solver.config import JobSpec
from solver.field_spec import AnimationFieldSpec
from solver.simulation import Simulation
from solver.splishsplash import Refused, job_with_translated_scene, translate

D = 0.05
DT = 2.0**-7  # exact in binary: the steps' start times are k·DT exactly
SCENES = Path(__file__).parent / "splishsplash" / "Scenes"


def job(*fields: dict, steps=6, gravity=(0, 0, 0), **physics) -> JobSpec:
    # a 1 × 0.3 × 0.5 m block (1 200 particles) at rest in a 1 × 0.5 × 0.5 m tank
    return JobSpec.model_validate({
        "scene": {"kind": "custom", "spacing": D, "container": {"type": "box", "lo": [0, 0, 0], "hi": [1, 0.5, 0.5]},
                  "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [1, 0.3, 0.5]}}], "animation_fields": list(fields)},
        "physics": {"gravity": list(gravity), "viscosity": 0.0, **physics}, "params": {"dt": DT, "adaptive_dt": False},
        "steps": steps})


def each_step(spec: JobSpec):
    """(the step's start time, the snapshot after it) for every step."""
    sim = Simulation(spec, device="cpu")
    for _ in range(spec.n_steps()):
        t = sim.time
        sim.step()
        yield t, sim.snapshot()


def test_a_box_field_sets_the_velocity_inside_from_its_formula_at_the_steps_start_time():
    f = {"position": [0.3, 0.15, 0.25], "size": [0.33, 0.21, 0.31], "expression_x": "0.2*sin(40*t) + 0.1*x",
         "expression_z": "0.5*y"}
    field = AnimationFieldSpec.model_validate(f)
    for t, s in each_step(job(f)):
        x, v = s["x"].astype(np.float64), s["v"].astype(np.float64)
        inside = (np.abs(x - (0.3, 0.15, 0.25)) < (0.165, 0.105, 0.155)).all(1)
        assert np.array_equal(inside, field.inside(x))
        want_x, want_z = 0.2 * np.sin(40 * t) + 0.1 * x[:, 0], 0.5 * x[:, 1]
        assert v[inside, 0] == pytest.approx(want_x[inside], abs=1e-6)  # at the step's start time t
        assert v[inside, 2] == pytest.approx(want_z[inside], abs=1e-6)
        held = np.isclose(v[:, 0], want_x, rtol=0, atol=1e-6) & np.isclose(v[:, 2], want_z, rtol=0, atol=1e-6)
        assert not held[~inside].any()  # outside, the fluid moves as the flow moves it
        if t == 0:
            assert inside.sum() == 6 * 4 * 6  # the lattice points within the box
            assert np.abs(v[~inside]).max() < 1e-6  # the first step leaves the fluid outside at rest


def test_an_empty_expression_leaves_its_component_as_the_step_left_it():
    base = {"position": [0.5, 0.15, 0.25], "size": [0.4, 0.3, 0.3], "expression_x": "0.3"}
    a = list(each_step(job({**base, "expression_y": ""}, steps=4)))
    b = list(each_step(job({**base, "expression_y": "valuey"}, steps=4)))
    for (_, sa), (_, sb) in zip(a, b):
        assert np.array_equal(sa["v"], sb["v"]) and np.array_equal(sa["x"], sb["x"])
    assert np.abs(a[-1][1]["v"][:, 1]).max() > 1e-3  # the flow the field drives has a y component there


def test_nothing_is_set_outside_the_window():
    # steps start at k/128 s: the field acts in the steps that start in [4/128, 6/128] (SPlisHSPlasH: start ≤ t ≤ end)
    f = {"position": [0.5, 0.15, 0.25], "size": [0.4, 0.3, 0.3], "expression_x": "1 + 50*t", "start": 4 * DT, "end": 6 * DT}
    field = AnimationFieldSpec.model_validate(f)
    for t, s in each_step(job(f, steps=10)):
        inside = field.inside(s["x"].astype(np.float64))
        vx = s["v"][inside, 0].astype(np.float64)
        if t < 4 * DT:
            assert np.abs(s["v"]).max() < 1e-6  # at rest: no field yet
        elif t <= 6 * DT:
            assert vx == pytest.approx(1 + 50 * t, abs=1e-6)
        else:  # after it the formula has grown by 50·Δt a step, the fluid does not follow it
            assert np.abs(vx - (1 + 50 * t)).min() > 0.1


@pytest.mark.parametrize("region, inside", [
    # a slab turned 45° about z: |local x| < 0.1 across the diagonal of the tank's x-y plane
    ({"shape": "box", "position": [0.5, 0.15, 0.25], "axis": [0, 0, 1], "angle": math.pi / 4, "size": [0.2, 2.0, 0.3]},
     lambda p: (np.abs(((p[:, 0] - 0.5) + (p[:, 1] - 0.15)) / math.sqrt(2)) < 0.1) & (np.abs(p[:, 2] - 0.25) < 0.15)),
    ({"shape": "sphere", "position": [0.42, 0.13, 0.27], "radius": 0.16, "axis": [1, 1, 0], "angle": 1.0},
     lambda p: np.linalg.norm(p - (0.42, 0.13, 0.27), axis=1) < 0.16),
    # a cylinder along its x axis turned onto z (−90° about y): its axis runs along world z
    ({"shape": "cylinder", "position": [0.6, 0.12, 0.25], "axis": [0, 1, 0], "angle": -math.pi / 2, "radius": 0.12, "height": 0.22},
     lambda p: ((p[:, 0] - 0.6) ** 2 + (p[:, 1] - 0.12) ** 2 < 0.12**2) & (np.abs(p[:, 2] - 0.25) < 0.11)),
    # a box scaled along its turned axes: 0.12 along world y, 0.52 along world −x (90° about z)
    ({"shape": "box", "position": [0.5, 0.15, 0.25], "axis": [0, 0, 1], "angle": math.pi / 2, "size": [0.12, 0.52, 0.2]},
     lambda p: (np.abs(p[:, 1] - 0.15) < 0.06) & (np.abs(p[:, 0] - 0.5) < 0.26) & (np.abs(p[:, 2] - 0.25) < 0.1)),
])
def test_turned_and_scaled_regions_select_the_particles_inside_them(region, inside):
    (t, s), = each_step(job({**region, "expression_y": "7"}, steps=1))
    want = inside(s["x"].astype(np.float64))
    assert 8 < want.sum() < len(want) - 8
    assert np.array_equal(np.isclose(s["v"][:, 1], 7.0), want)


def test_a_position_field_moves_the_particles_inside():
    # every particle in the slab is put on the plane z = 0.4 − 0.1·t (its x and y kept)
    f = {"quantity": "position", "position": [0.5, 0.15, 0.1], "size": [0.4, 0.2, 0.16], "expression_z": "0.4 - 0.1*t"}
    (t, s), = each_step(job(f, steps=1))
    moved = np.isclose(s["x"][:, 2], 0.4, rtol=0, atol=1e-6)
    assert moved.sum() == 8 * 4 * 4  # the lattice points of the slab: x 0.325–0.675, y 0.075–0.225, z 0.025–0.175


def test_the_device_computes_each_function_as_numpy_does():
    expr = ("atan2(y, x) + log(1 + x) - ln(2 + z)^2 % 0.7 + cosh(y)/sinh(1 + z) + pow(abs(x - 0.5), 1.5) + sqrt(y)*tanh(z)"
            " - exp(-t) + pi*e + acos(x/2) + asin(y/2) + atan(z) + tan(0.3*x) + cos(x)*sin(z) + log10(2 + y) + -2^2^0.5")
    f = {"position": [0.5, 0.15, 0.25], "size": [0.4, 0.3, 0.3], "expression_x": expr}
    field = AnimationFieldSpec.model_validate(f)
    tree = field_expr.parse(expr)
    for t, s in each_step(job(f, steps=2)):
        x = s["x"].astype(np.float64)
        inside = field.inside(x)
        want = field_expr.evaluate(tree, {"t": t, "x": x[inside, 0], "y": x[inside, 1], "z": x[inside, 2]})
        assert s["v"][inside, 0] == pytest.approx(want, rel=1e-6, abs=1e-6)


def test_tinyexprs_precedence():
    # left to right, the sign before the power: as tinyexpr reads them in SPlisHSPlasH
    for text, value in (("2^3^2", 64.0), ("-2^2", 4.0), ("2**-1", 0.5), ("1 - 2 - 3", -4.0), ("8 / 4 / 2", 1.0),
                        ("2*3 % 4", 2.0), ("-(2^2)", -4.0), ("log(100) + ln(e)", 3.0), ("pi()", math.pi)):
        assert float(field_expr.evaluate(field_expr.parse(text), {})) == pytest.approx(value), text


@pytest.mark.parametrize("text, says", [
    ("__import__('os')", "unexpected character"),
    ("__import__(1)", "unknown function '__import__'"),
    ("q + 1", "unknown name 'q'"),
    ("1/", "ends too early"),
    ("sin(1, 2)", "takes 1 argument"),
    ("x.real", "unexpected character"),
    ("1e999", "out of range"),
    ("fac(3)", "not offered"),
    ("(x", "expected ')'"),
])
def test_a_bad_expression_is_refused_naming_the_field(text, says):
    with pytest.raises(ValidationError) as e:
        job({"position": [0.5, 0.15, 0.25], "expression_y": text})
    msg = str(e.value)
    assert "animation_fields.0.expression_y" in msg and says in msg and "Traceback" not in msg


def test_non_finite_numbers_and_empty_fields_are_refused():
    for bad in ({"position": [float("nan"), 0, 0], "expression_x": "1"}, {"size": [1, float("inf"), 1], "expression_x": "1"},
                {"expression_x": " ", "expression_y": ""}, {"expression_x": "1", "start": 1.0, "end": 0.5}):
        with pytest.raises(ValidationError):
            job(bad)


def test_a_scene_without_fields_builds_none_of_it():
    spec = job(steps=2)
    sim = Simulation(spec, device="cpu")
    records = [sim.step() for _ in range(2)]
    assert sim.fields is None and "animation_fields" not in sim.summary(records)


def test_the_generated_source_holds_only_the_checked_expression():
    src = field_source(AnimationFieldSpec(expression_x="-5.0*(y-0.5)", expression_z="2^t"))
    body = src.split("):\n", 1)[1]
    assert "valuey" in body and "wp.pow(wp.float64(2.0), t)" in body and "((-wp.float64(5.0)) * (y - wp.float64(0.5)))" in body


# ---------------------------------------------------------------- SPlisHSPlasH's AnimationFields

def scene_3d() -> dict:
    return json.loads((SCENES / "AnimationFields_3D.json").read_text())


def test_splishsplash_animation_fields_translate_to_the_labs():
    fields = translate(scene_3d(), str(SCENES))["scene"]["animation_fields"]
    assert [(f["quantity"], f["shape"]) for f in fields] == [("velocity", "box"), ("angular_velocity", "box"),
                                                             ("velocity", "sphere"), ("velocity", "cylinder")]
    assert fields[0]["size"] == [0.5, 0.25, 0.8] and fields[0]["position"] == [-0.5, -0.5, 0.0]  # scale: the box's edges
    assert fields[2]["radius"] == 0.25 and fields[2]["angle"] == 1.57  # a sphere's radius: scale's x
    assert (fields[3]["height"], fields[3]["radius"], fields[3]["start"], fields[3]["end"]) == (0.6, 0.15, 0.0175, 0.0325)
    assert "end" not in fields[0]  # SPlisHSPlasH's endTime default: none


def test_the_3d_variant_of_splishsplashs_animation_fields_scene_runs_with_them():
    spec = JobSpec.model_validate(job_with_translated_scene(scene_3d(), str(SCENES)))
    assert spec.time == 0.05 and len(spec.scene.animation_fields) == 4
    box, spin, ball, cyl = spec.scene.animation_fields
    sim = Simulation(spec, device="cpu")
    micropolar = next(t for t in sim.solver.extra_forces if hasattr(t, "omega"))
    records = []
    while sim.time < spec.time - 1e-9:
        t = sim.time
        records.append(sim.step())
        x, v, _ = sim.state.slots()
        x, v = x.astype(np.float64), v.astype(np.float64)
        assert v[box.inside(x), 0] == pytest.approx(0.1 * math.cos(2 * t), abs=1e-6)
        assert v[ball.inside(x), 0] == pytest.approx(0.2 * math.sin(2 * t), abs=1e-6)
        assert micropolar.angular_velocity(sim.state)[spin.inside(x), 2] == pytest.approx(0.125, abs=1e-7)
        in_cyl = cyl.inside(x)
        assert in_cyl.sum() > 4
        held = np.isclose(v[in_cyl, 1], -(0.3 + t / 0.005 * 0.01), rtol=0, atol=1e-6).all()
        assert held == (0.0175 <= t <= 0.0325), t
    assert len(records) == 10
    assert sim.summary(records)["animation_fields"]["fields"][3]["steps"] == 3  # the steps starting at 0.02, 0.025, 0.03


def test_unsupported_particle_fields_and_shapes_are_refused_by_name():
    data = scene_3d()
    data["AnimationFields"][1]["particleField"] = "density"
    data["AnimationFields"][2]["shapeType"] = 3
    data["AnimationFields"][3]["expression_y"] = "import os"
    with pytest.raises(Refused) as e:
        translate(data, str(SCENES))
    reasons = e.value.reasons
    assert any(r.startswith("AnimationFields.1.particleField: 'density' is not supported") for r in reasons)
    assert any(r.startswith("AnimationFields.2.shapeType: 3") for r in reasons)
    assert any(r.startswith("AnimationFields.3.expression_y: 'import os': unexpected 'os'") for r in reasons)


def test_angular_velocity_without_the_micropolar_model_is_left_out_as_splishsplash_skips_it():
    data = scene_3d()
    data["Materials"][0]["vorticityMethod"] = 0
    scene = translate(data, str(SCENES))["scene"]
    assert [f["name"] for f in scene["animation_fields"]] == ["field0", "field2", "field3"]
    assert any("AnimationFields.1.particleField" in w for w in scene["source"]["warnings"])
