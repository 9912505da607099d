"""Emitters (`scene.emitters`): fluid enters layer by layer through a rectangle or a disc at the emitter's speed, into
reserved slots; what SPlisHSPlasH's `Emitters` become (solver/splishsplash)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from solver import emitters
from solver.config import JobSpec
from solver.emitter_spec import EmitterSpec
from solver.simulation import Simulation
from solver.splishsplash import job_with_translated_scene, translate

D = 0.05
SCENES = Path(__file__).parent / "splishsplash" / "Scenes"


def job(emitter: dict, tank=((0, 0, 0), (1.0, 0.6, 0.6)), gravity=(0, 0, 0), time=0.3, dt=0.005, **scene) -> JobSpec:
    return JobSpec.model_validate({
        "scene": {"kind": "custom", "spacing": D, "container": {"type": "box", "lo": list(tank[0]), "hi": list(tank[1])},
                  "fluids": [], "emitters": [emitter], **scene},
        "physics": {"gravity": list(gravity), "viscosity": 0.0}, "params": {"dt": dt}, "time": time})


def run(spec: JobSpec) -> tuple[Simulation, list]:
    sim = Simulation(spec, device="cpu")
    return sim, [sim.step() for _ in range(spec.n_steps())]


def test_a_box_emitter_emits_its_layers_at_its_speed_in_its_window():
    # 3 × 2 particles a layer at 1 m/s: a layer every d/u = 0.05 s from 0.05 s to 0.27 s (5 layers), no gravity
    e = {"position": [0.1, 0.3, 0.3], "width": 3, "height": 2, "speed": 1.0, "start": 0.05, "end": 0.27}
    sim, records = run(job(e))
    layers = math.floor((0.27 - 0.05) * 1.0 / D) + 1
    assert sim.emitters.total == 3 * 2 * layers == 30
    assert records[-1].fluid == 30 and records[-1].lost == 0
    assert all(r.emitted == 0 for r in records if r.time <= 0.05)  # nothing before its start
    assert max(r.emitted for r in records if r.time <= 0.26) < 30  # the last layer only after 0.25 s
    snap = sim.snapshot()
    assert np.allclose(snap["v"], (1.0, 0.0, 0.0), atol=0.02)
    # the layers one spacing apart along the direction, the particles of a layer one spacing apart across it
    xs = np.unique(np.round(snap["x"][:, 0], 4))
    assert len(xs) == layers and np.allclose(np.diff(xs), D, rtol=0.02)
    assert sorted(np.unique(np.round(snap["x"][:, 2], 4))) == pytest.approx([0.25, 0.3, 0.35], abs=1e-4)
    assert sorted(np.unique(np.round(snap["x"][:, 1], 4))) == pytest.approx([0.275, 0.325], abs=1e-4)
    # the first layer left at 0.05 s from x = 0.1: 0.3 − 0.05 s later it is (0.3 − 0.05)·u further
    assert xs.max() == pytest.approx(0.1 + 0.25 * 1.0, abs=0.2 * D)


def test_a_circle_emitter_turned_emits_its_disc_along_its_direction():
    # a disc of diameter 5 d pointing down −y (the x axis turned −90° about z); its lattice: the points of a 5 × 5 square in it
    e = EmitterSpec(shape="circle", position=(0.5, 0.5, 0.3), axis=(0, 0, 1), angle=-math.pi / 2, width=5, speed=2.0)
    assert e.direction() == pytest.approx([0.0, -1.0, 0.0], abs=1e-12)
    offsets = e.layer_offsets(D)
    assert len(offsets) == 21  # 25 minus the 4 corners beyond the radius 2.5 d
    assert np.allclose(offsets[:, 1], 0.0)  # in the plane across the direction


def test_a_scene_without_emitters_builds_none_of_it():
    spec = JobSpec.model_validate({"scene": {"kind": "custom", "spacing": 0.1, "container": {"type": "box", "lo": [0, 0, 0], "hi": [1, 1, 1]},
                                             "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.4, 0.4, 0.4]}}]},
                                   "steps": 3})
    assert emitters.slots(spec) == 0
    sim, records = run(spec)
    assert sim.emitters is None and sim.capacity == sim.initial_fluid == 64  # no reserved slot
    s = sim.summary(records)
    assert "emitters" not in s and s["particles"]["emitted"] == 0 and records[-1].emitted == 0


def test_emitted_fluid_is_kept_in_by_the_walls():
    # poured sideways at 1.5 m/s into a 0.5 × 0.5 × 0.3 m tank under gravity, against the far wall, for 0.28 s
    e = {"position": [0.1, 0.3, 0.15], "width": 3, "height": 3, "speed": 1.5, "end": 0.28}
    spec = job(e, tank=((0, 0, 0), (0.5, 0.5, 0.3)), gravity=(0, -9.81, 0), time=0.6, dt=0.004)
    sim, records = run(spec)
    n = sim.emitters.total
    assert n == 9 * (math.floor(0.28 * 1.5 / D) + 1)
    assert records[-1].fluid == n and records[-1].lost == 0
    x = sim.snapshot()["x"]
    assert len(x) == n
    assert np.all(x >= -1e-9) and np.all(x <= np.array([0.5, 0.5, 0.3]) + 1e-9)
    assert x[:, 1].mean() < 0.15  # it has fallen onto the floor (a few splash up)


def test_an_emitter_into_an_open_domain_keeps_a_bounded_count():
    # shooting down at 2 m/s out of a domain 0.5 m high: what leaves frees its slot, so 90 slots carry on emitting
    e = {"position": [0.3, 0.45, 0.3], "axis": [0, 0, 1], "angle": -math.pi / 2, "width": 3, "height": 3, "speed": 2.0}
    spec = job(e, tank=((0, 0, 0), (0.6, 0.5, 0.6)), gravity=(0, -9.81, 0), time=0.6, dt=0.004, open_domain=True,
               emitter_slots=90)
    sim, records = run(spec)
    assert sim.capacity == 90
    last = records[-1]
    assert sim.emitters.total > 90  # more than its slots over the run
    assert all(r.fluid <= 90 and r.fluid + r.lost == r.emitted for r in records)
    assert last.lost > 0
    live = [r.fluid for r in records[len(records) // 2:]]
    assert max(live) - min(live) <= 18  # a steady stream: the count stays within two layers


def test_too_few_slots_stop_emission_with_a_warning():
    e = {"position": [0.1, 0.3, 0.3], "width": 3, "height": 3, "speed": 1.0}
    sim, records = run(job(e, time=0.2, emitter_slots=20))
    s = sim.summary(records)["emitters"]
    assert sim.emitters.total == 20 and s["not_emitted"] > 0  # the third layer only partly, the rest not at all
    assert "scene.emitter_slots" in s["warning"]


def test_the_reserve_is_what_the_emitters_emit_until_the_run_ends():
    e = {"position": [0.1, 0.3, 0.3], "width": 4, "height": 2, "speed": 1.0, "start": 0.1}
    assert emitters.slots(job(e, time=0.3)) == 8 * 5  # layers at 0.1, 0.15, …, 0.3
    assert emitters.slots(job(e | {"end": 0.2}, time=0.3)) == 8 * 3
    assert emitters.slots(job(e, time=0.3, emitter_slots=10)) == 10


def test_an_emitter_must_stand_in_the_container():
    with pytest.raises(ValueError, match=r"emitters.0 \('emitter'\): its position"):
        job({"position": [2.0, 0.3, 0.3]})


def test_splishsplash_emitters_become_the_labs():
    data = json.loads((SCENES / "Emitter.json").read_text())
    s = JobSpec.model_validate(job_with_translated_scene(data, str(SCENES))).scene
    a, b = s.emitters
    assert (a.shape, a.width, a.height, a.speed, a.start, a.end) == ("box", 8, 3, 2.0, 0.0, 2.0)
    assert a.direction() == pytest.approx([1, 0, 0])
    assert (b.shape, b.width, b.speed, b.start, b.end) == ("circle", 7, 3.0, 2.0, 5.0)
    assert b.direction() == pytest.approx([-1, 0, 0], abs=1e-12)  # turned π about y
    assert s.emitter_slots == 8000 and s.emitter_recycle is None  # maxEmitterParticles, emitterReuseParticles false
    assert any(w.startswith("Emitters: SPlisHSPlasH's housing") for w in s.source.warnings)


def test_an_emitter_only_scene_with_jeske_surface_tension_runs_with_akincis_and_a_warning():
    data = {"Configuration": {"particleRadius": 0.05, "cflMethod": 0, "timeStepSize": 0.002, "stopAt": 0.05},
            "Materials": [{"id": "Fluid", "surfaceTensionMethod": 4, "Jeske et al. 2023": {"surfaceTension": 125},
                           "maxEmitterParticles": 100000, "emitterReuseParticles": True,
                           "emitterBoxMin": [-1, -1, -1], "emitterBoxMax": [1, 1, 1]}],
            "Emitters": [{"type": 1, "width": 4, "velocity": 2.0, "translation": [0, 0, 0]}]}
    job_ = translate(data, None)
    assert job_["physics"]["surface_tension"] == 0.05
    assert any("surfaceTensionMethod: 4 (Jeske et al. 2023, surfaceTension 125) run as the lab's" in w
               for w in job_["scene"]["source"]["warnings"])
    spec = JobSpec.model_validate(job_)
    assert spec.scene.open_domain and spec.scene.fluids == []
    assert spec.scene.emitter_recycle.lo == (-1, -1, -1)
    assert emitters.slots(spec) < 100000  # what 0.05 s emits, not maxEmitterParticles


def test_a_resumed_run_carries_on_emitting_where_it_stopped():
    e = {"position": [0.1, 0.3, 0.3], "width": 3, "height": 3, "speed": 1.0, "end": 0.23}
    spec = job(e, time=0.3)
    whole, _ = run(spec)
    first = Simulation(spec, device="cpu")
    for _ in range(27):
        first.step()
    ck = first.checkpoint()
    assert ck["emitters"]["emitted"] == [27]  # 3 layers (0, 0.05, 0.1 s) before 0.135 s
    resumed = Simulation(spec, device="cpu", checkpoint=ck)
    assert resumed.capacity == whole.capacity
    records = [resumed.step() for _ in range(spec.n_steps() - 27)]
    assert resumed.emitters.total == whole.emitters.total == 45 and records[-1].fluid == 45
    assert np.allclose(np.sort(resumed.snapshot()["x"][:, 0]), np.sort(whole.snapshot()["x"][:, 0]), atol=1e-5)
