"""Scene descriptions: read from JSON/YAML, refused with a clear reason before anything runs, built into particles."""

import json

import numpy as np
import pytest
import yaml
from pydantic import ValidationError

from solver import config, scenes
from solver.boundary import box_cell_volume, sample_box_container, sample_sphere
from solver.errors import ConfigError
from solver.scene_file import SceneDescription, read_scene_file
from solver.scene_setup import build_scene
from tests import mesh_files

TANK = {"type": "box", "lo": [0, 0, 0], "hi": [1.0, 1.0, 1.0]}
WATER = {"name": "water", "shape": {"type": "box", "lo": [0, 0, 0], "hi": [1.0, 0.6, 1.0]}}


def scene(**over) -> dict:
    return {"spacing": 0.05, "container": TANK, "fluids": [WATER]} | over


def refused(data, words):
    with pytest.raises(ValidationError, match=words):
        SceneDescription.model_validate(data)


def test_json_and_yaml_files_with_relative_mesh_paths(tmp_path):
    (tmp_path / "meshes").mkdir()
    mesh_files.write(mesh_files.icosphere(0.2, center=(0.5, 0.3, 0.5)), tmp_path / "meshes" / "ball.obj")
    data = scene(solids=[{"name": "ball", "shape": {"type": "mesh", "path": "meshes/ball.obj"}}])
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(data))
    (tmp_path / "s.json").write_text(json.dumps(data))
    a = SceneDescription.model_validate(read_scene_file(tmp_path / "s.yaml"))
    b = SceneDescription.model_validate(read_scene_file(tmp_path / "s.json"))
    assert a == b
    assert a.solids[0].shape.path == str(tmp_path / "meshes" / "ball.obj")


def test_unreadable_scene_files_are_refused(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        read_scene_file(tmp_path / "none.yaml")
    (tmp_path / "bad.yaml").write_text("container: [unclosed\n")
    with pytest.raises(ConfigError, match="cannot parse"):
        read_scene_file(tmp_path / "bad.yaml")


@pytest.mark.parametrize("field, text", [("container's hi", "hi: [1, .inf, 1]"), ("settle_time", "settle_time: .inf"),
                                         ("spacing", "spacing: .nan")])
def test_a_scene_file_refuses_nan_and_infinity_as_the_rest_api_does(tmp_path, field, text):
    body = {"container's hi": f"container: {{type: box, lo: [0, 0, 0], {text}}}"}.get(field, text)
    (tmp_path / "s.yaml").write_text(body + "\n")
    with pytest.raises(ValidationError, match="finite number"):
        SceneDescription.model_validate(read_scene_file(tmp_path / "s.yaml"))
    with pytest.raises(ValidationError, match="finite number"):  # the same model as a job's REST body
        config.JobSpec.model_validate({"scene": {"kind": "custom"} | read_scene_file(tmp_path / "s.yaml")})


@pytest.mark.parametrize("make, words", [
    (mesh_files.open_sphere, "is not closed"),
    (mesh_files.flipped_face, "not consistently oriented"),
    (mesh_files.two_overlapping_spheres, "intersects itself"),
    (mesh_files.stacked_cubes, "intersects itself"),
])
def test_bad_meshes_are_refused(tmp_path, make, words):
    m = make()
    m.apply_translation((0.5, 0.5, 0.5))
    m.apply_scale(1.0)
    path = mesh_files.write(m, tmp_path / "bad.obj")
    refused(scene(solids=[{"name": "s", "shape": {"type": "mesh", "path": path}}]), words)


def test_missing_mesh_file_is_refused(tmp_path):
    refused(scene(solids=[{"name": "s", "shape": {"type": "mesh", "path": str(tmp_path / "gone.stl")}}]), "mesh file not found")


def test_layout_errors():
    refused(scene(fluids=[{"name": "big", "shape": {"type": "box", "lo": [0, 0, 0], "hi": [1.2, 0.5, 1.0]}}]),
            "fluid block 'big' reaches outside the container")
    refused(scene(solids=[{"name": "post", "shape": {"type": "cylinder", "center": [0.9, 0.5, 0.5], "radius": 0.2, "height": 0.5}}]),
            "solid 'post' reaches outside the container")
    two = [{"name": "a", "shape": {"type": "sphere", "center": [0.4, 0.4, 0.5], "radius": 0.15}},
           {"name": "b", "shape": {"type": "box", "lo": [0.5, 0.3, 0.4], "hi": [0.7, 0.5, 0.6]}}]
    refused(scene(solids=two), "solids 'a' and 'b' overlap")
    refused(scene(solids=[two[0], dict(two[0])]), "unique")
    refused(scene(fluids=[]), "a scene needs a fluid block or an emitter")


def test_touching_is_not_overlapping():
    # a column standing on the floor, a box resting against it, a block filling the tank to the brim
    SceneDescription.model_validate(scene(
        fluids=[{"shape": TANK}],
        solids=[{"name": "col", "shape": {"type": "box", "lo": [0.4, 0.0, 0.4], "hi": [0.6, 0.8, 0.6]}},
                {"name": "side", "shape": {"type": "box", "lo": [0.6, 0.0, 0.4], "hi": [0.8, 0.2, 0.6]}}]))


def test_mesh_container_refuses_a_block_it_does_not_hold(tmp_path):
    tank = mesh_files.write(mesh_files.icosphere(0.5, center=(0.5, 0.5, 0.5)), tmp_path / "tank.stl")
    inside = {"type": "box", "lo": [0.35, 0.35, 0.35], "hi": [0.65, 0.65, 0.65]}
    SceneDescription.model_validate(scene(container={"type": "mesh", "path": tank}, fluids=[{"shape": inside}]))
    # the block's corners poke out of the ball, although it fits the ball's bounding box
    refused(scene(container={"type": "mesh", "path": tank}, fluids=[{"shape": {"type": "box", "lo": [0.1] * 3, "hi": [0.9] * 3}}]),
            "reaches outside the container")


def _lattice(lo, hi, d):
    lo = np.asarray(lo, dtype=np.float64)
    n = np.floor((np.asarray(hi, dtype=np.float64) - lo) / d + 1e-4).astype(int)
    X, Y, Z = np.meshgrid(*[lo[k] + (np.arange(n[k]) + 0.5) * d for k in range(3)], indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)


def built_before(scene):
    """The particles scenes.build made before scenes became descriptions (its code, kept here as the reference)."""
    d = scene.spacing
    walls = sample_box_container((0, 0, 0), scene.box, d)
    vols = np.full(len(walls), box_cell_volume((0, 0, 0), scene.box, d))
    if isinstance(scene, config.DamBreak):
        return _lattice((0, 0, 0), scene.fluid, d), walls, vols, None
    fluid = _lattice((0, 0, 0), (scene.box[0], scene.fluid_height, scene.box[2]), d)
    if isinstance(scene, config.Hydrostatic):
        return fluid, walls, vols, None
    c = np.asarray(scene.center or (scene.box[0] / 2, scene.fluid_height / 2, scene.box[2] / 2))
    fluid = fluid[np.linalg.norm(fluid - c, axis=1) >= scene.radius + 0.25 * d]
    return fluid, walls, vols, sample_sphere(c, scene.radius, d, scene.shell_offset)


@pytest.mark.parametrize("preset", ["dam_break_small", "dam_break_288k", "immersed_sphere", "hydrostatic"])
def test_built_in_scenes_as_descriptions_build_the_same_particles(preset):
    spec = config.JobSpec.model_validate({"scene": config.PRESETS[preset]})
    fluid, walls, vols, sphere = built_before(spec.scene)
    new = scenes.build(spec.scene)
    assert np.array_equal(new.fluid, fluid)
    assert new.solids[0].name == "container" and not new.solids[0].probed
    assert np.array_equal(new.solids[0].points, walls) and np.array_equal(new.solids[0].volumes, vols)
    if sphere is None:
        assert len(new.solids) == 1
    else:
        assert np.array_equal(new.solids[1].points, sphere) and new.solids[1].probed
        assert new.solids[1].displaced_volume() == pytest.approx(4 / 3 * np.pi * spec.scene.radius**3, rel=1e-12)
    assert (new.track_front, new.settle_time) == (spec.scene.kind == "dam_break", getattr(spec.scene, "settle_time", 0.0))


def test_fluid_overlapping_a_solid_is_carved_out_and_counted():
    d = 0.05
    post = {"name": "post", "shape": {"type": "box", "lo": [0.4, 0.0, 0.4], "hi": [0.6, 1.0, 0.6]}}
    built = build_scene(SceneDescription.model_validate(scene(solids=[post])))
    lattice = 20 * 12 * 20
    inside = 4 * 12 * 4  # the post covers 4 × 4 columns of the lattice, 12 high
    assert built.counts["lattice"] == lattice and built.counts["inside"] == inside
    # the columns next to the post are a half spacing from it: kept at the default clearance of ¼ d
    assert built.counts["too_close"] == 0 and len(built.fluid) == lattice - inside
    # a block clear of the walls: with a clearance of 0.6 d the columns beside the post go
    floating = {"shape": {"type": "box", "lo": [0.1, 0.1, 0.1], "hi": [0.9, 0.7, 0.9]}}
    tight = build_scene(SceneDescription.model_validate(scene(fluids=[floating], solids=[post], clearance=0.6)))
    ring = (6 * 6 - 4 * 4 - 4) * 12  # the four corner columns are 0.71 d from the post's edges: kept
    assert tight.counts["inside"] == 4 * 4 * 12 and tight.counts["too_close"] == ring
    assert len(tight.fluid) == 16 * 12 * 16 - 4 * 4 * 12 - ring
    assert np.all(np.abs(built.fluid - 0.5).max(1) > 0.1 + 0.5 * d - 1e-9)  # nothing inside the post


def test_overlapping_blocks_are_filled_once():
    a = {"name": "a", "shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.6, 0.5, 1.0]}}
    b = {"name": "b", "shape": {"type": "box", "lo": [0.4, 0, 0], "hi": [1.0, 0.5, 1.0]}}
    built = build_scene(SceneDescription.model_validate(scene(fluids=[a, b])))
    assert len(built.fluid) == 20 * 10 * 20 and built.counts["merged"] == 4 * 10 * 20


def test_mesh_volume_block_and_mesh_container(tmp_path):
    d = 0.05
    tank = mesh_files.write(mesh_files.box((0, 0, 0), (1, 1, 1)), tmp_path / "tank.stl")
    ball = mesh_files.write(mesh_files.icosphere(0.3, center=(0.5, 0.5, 0.5), subdivisions=4), tmp_path / "ball.obj")
    built = build_scene(SceneDescription.model_validate(scene(container={"type": "mesh", "path": tank},
                                                                fluids=[{"shape": {"type": "mesh", "path": ball}}])))
    assert len(built.fluid) * d**3 == pytest.approx(4 / 3 * np.pi * 0.027, rel=0.03)
    # the mesh container's particles sit half a spacing outside its faces
    box = build_scene(SceneDescription.model_validate(scene(container={"type": "mesh", "path": tank})))
    from solver.geometry import Box

    outer = Box((-0.5 * d,) * 3, (1 + 0.5 * d,) * 3)
    assert np.allclose(outer.surface_distance(box.container.points), 0.0, atol=0.25 * d)
    assert box.container.volumes is None  # Akinci volumes, as for any sampled surface


_TANK = {"kind": "custom", "spacing": 0.1, "container": {"type": "box", "lo": [0, 0, 0], "hi": [1, 1, 1]},
         "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [1, 0.8, 1]}}]}
_TETRA = [[0.5, 0.3, 0.5], [0.6, 0.3, 0.5], [0.55, 0.3, 0.587], [0.55, 0.382, 0.529]]
_TETRA_FACES = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]]


@pytest.mark.parametrize("solid, words", [
    ({"shape": {"type": "sphere", "center": [0.5, 0.4, 0.5], "radius": 0.001}}, "its radius 0.001 m"),
    ({"shape": {"type": "cylinder", "center": [0.5, 0.4, 0.5], "radius": 1e-6, "height": 0.3}}, "its radius or half height 1e-06 m"),
    ({"shape": {"type": "sphere", "center": [0.5, 0.4, 0.5], "radius": 0.1}, "shell_offset": -0.5}, "its radius 0.1 m"),
    ({"shape": {"type": "box", "lo": [0.5, 0.4, 0.5], "hi": [0.51, 0.41, 0.51]}}, "its half thickness 0.005 m"),
    # a mesh no larger than its particles' depth twice (thinner ones get their particles on their mid-surface)
    ({"shape": {"type": "mesh", "vertices": _TETRA, "faces": _TETRA_FACES}}, "its largest extent 0.1 m"),
    ({"shape": {"type": "mesh", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], "faces": _TETRA_FACES, "scale": 1e-300,
                "translate": [0.5, 0.4, 0.5]}}, "its size is zero or not finite"),
])
def test_a_solid_too_small_for_its_boundary_particles_is_refused_when_the_job_is_given(solid, words):
    # what POST /jobs validates: refused there, naming the solid, instead of accepted and failing at set-up
    with pytest.raises(ValidationError) as e:
        config.JobSpec.model_validate({"scene": _TANK | {"solids": [{"name": "tiny"} | solid]}})
    assert "solids.0 ('tiny')" in str(e.value) and words in str(e.value)
    # the same solid large enough for the spacing is accepted
    config.JobSpec.model_validate({"scene": _TANK | {"solids": [{"name": "ok", "shape": {"type": "sphere", "center": [0.5, 0.4, 0.5],
                                                                                          "radius": 0.2}}]}})


def _two(solid_a, solid_b):
    return {"spacing": 0.05, "container": {"type": "box", "lo": [0, 0, 0], "hi": [2, 2, 2]},
            "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [2, 1.8, 2]}}],
            "solids": [{"name": "a", "shape": solid_a}, {"name": "b", "shape": solid_b}]}


_CUBE = {"type": "mesh", "vertices": [[0.5 + (i & 1) * 0.3, 0.5 + (i >> 1 & 1) * 0.3, 0.5 + (i >> 2 & 1) * 0.3] for i in range(8)],
         "faces": [[0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6], [0, 1, 5], [0, 5, 4], [2, 6, 7], [2, 7, 3], [0, 4, 6], [0, 6, 2],
                   [1, 3, 7], [1, 7, 5]]}


@pytest.mark.parametrize("shape", [{"type": "sphere", "center": [1, 1, 1], "radius": 0.2}, _CUBE,
                                   {"type": "cylinder", "center": [1, 1, 1], "radius": 0.2, "height": 0.4}])
def test_coincident_solids_overlap(shape):
    # (issue #33, item 3) two copies of one solid share all their volume, though no face of one crosses the other
    with pytest.raises(ValidationError, match="solids 'a' and 'b' overlap"):
        SceneDescription.model_validate(_two(shape, shape))


def test_the_overlap_check_of_many_solids_is_quick():
    import time

    packed = [{"name": f"s{i}", "shape": {"type": "sphere", "center": [0.25 + 0.2 * (i % 8), 0.25 + 0.2 * (i // 8), 1.0], "radius": 0.09}}
              for i in range(64)]
    scene = _two(_CUBE, _CUBE) | {"solids": packed}
    t = time.perf_counter()
    SceneDescription.model_validate(scene)  # 2 016 pairs
    assert time.perf_counter() - t < 5.0
    # 64 in one place (every pair's bounds overlapping): refused as quickly (the former check took minutes)
    scene["solids"] = [dict(s, name=f"c{i}", shape=s["shape"] | {"center": [1, 1, 1]}) for i, s in enumerate(packed)]
    t = time.perf_counter()
    with pytest.raises(ValidationError, match="overlap"):
        SceneDescription.model_validate(scene)
    assert time.perf_counter() - t < 5.0
