"""Mesh files as tools write them: vertices merged by position, defects refused saying where and how to repair them,
or run as they are with `repair: warn`; a solid thinner than its boundary particles' depth sampled on its mid-surface."""

import re

import numpy as np
import pytest
import trimesh
from pydantic import ValidationError

from server.specs import validation_message
from solver import JobSpec
from solver.geometry import GeometryError, MeshShape, load_mesh
from solver.scene_file import SceneDescription
from solver.scene_setup import build_scene
from tests import mesh_files

POINT = r"\((-?[\d.e+-]+), (-?[\d.e+-]+), (-?[\d.e+-]+)\)"


def write(tmp_path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def points_in(message: str) -> np.ndarray:
    return np.array([[float(c) for c in m] for m in re.findall(POINT, message)])


@pytest.mark.parametrize("file_type", ["stl", "stl_ascii", "ply", "obj", "off"])
def test_trimesh_exports_load_as_one_closed_box(tmp_path, file_type):
    # the box's corners kept apart per face, as a mesh with per-face texture coordinates has them: every format
    # then repeats each position (STL always does), and the merge must join them again
    box = mesh_files.box((0, 0, 0), (1, 2, 3))
    box.unmerge_vertices()
    assert len(box.vertices) == 36
    path = tmp_path / f"box.{file_type.split('_')[0]}"
    data = box.export(file_type=file_type)
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    m = load_mesh(path)
    assert (len(m.vertices), len(m.faces)) == (8, 12) and m.defects == []
    assert m.signed_volume() == pytest.approx(6.0, rel=1e-12)


def test_trimesh_export_of_a_curved_mesh_keeps_its_volume(tmp_path):
    torus = trimesh.creation.torus(major_radius=0.3, minor_radius=0.1)
    for ext in ("stl", "ply", "obj"):
        m = load_mesh(mesh_files.write(torus, tmp_path / f"torus.{ext}"))
        assert len(m.vertices) == len(torus.vertices) and m.signed_volume() == pytest.approx(torus.volume, rel=1e-6)


def test_hand_written_obj_with_texture_coordinates_and_normals_is_one_closed_box(tmp_path):
    path = write(tmp_path, "box.obj", mesh_files.BOX_OBJ)
    assert len(trimesh.load(path, force="mesh", process=False).vertices) == 24  # split by (v, vt, vn)
    m = load_mesh(path)
    assert (len(m.vertices), len(m.faces)) == (8, 12) and m.defects == []
    assert m.vertices.tolist()[:2] == [[0, 0, 0], [1, 0, 0]]  # in the file's order
    assert m.signed_volume() == pytest.approx(6.0, rel=1e-12)


def test_hand_written_octahedron_with_both_face_forms_is_closed(tmp_path):
    m = load_mesh(write(tmp_path, "octa.obj", mesh_files.OCTAHEDRON_OBJ))
    assert (len(m.vertices), len(m.faces)) == (6, 8) and m.defects == []
    assert m.signed_volume() == pytest.approx(4 / 3, rel=1e-12)
    inside = MeshShape(m).inside(np.array([[0.2, 0.2, 0.2], [0.4, 0.4, 0.4], [0.0, 0.0, -0.9]]))
    assert inside.tolist() == [True, False, True]  # 0.6, 1.2 and 0.9 along the L1 norm


def test_the_merge_is_exact_and_treats_minus_zero_as_zero(tmp_path):
    v, f = mesh_files._box_corners((0, 0, 0), (1, 1, 1))
    # each face's corners written again: -0.0 for 0.0 merges; a corner moved by 1e-12 does not
    soup = v[f].reshape(-1, 3).copy()
    faces = np.arange(len(soup)).reshape(-1, 3)
    signed = np.where(soup == 0.0, -0.0, soup)
    signed[::2] = soup[::2]
    m = load_mesh(write(tmp_path, "signed.obj", mesh_files.obj_text(signed, faces)))
    assert len(m.vertices) == 8 and m.defects == []
    nudged = soup.copy()
    nudged[0] += 1e-12
    with pytest.raises(GeometryError, match="is not closed: 4 edges with one face only"):  # the moved corner's two, and the two they should meet
        load_mesh(write(tmp_path, "nudged.obj", mesh_files.obj_text(nudged, faces)))


def test_a_non_manifold_edge_is_refused_saying_where_and_accepted_with_repair_warn(tmp_path):
    path = write(tmp_path, "cubes.obj", mesh_files.cubes_sharing_an_edge())
    with pytest.raises(GeometryError) as e:
        load_mesh(path)
    msg = str(e.value)
    assert "cubes.obj is not manifold: 1 edge with more than two faces (up to 4)" in msg
    assert sorted(points_in(msg).tolist()) == [[1, 1, 0], [1, 1, 1]]  # the shared edge's end points
    assert "Repair non Manifold Edges" in msg and "repair: warn" in msg
    assert "not closed" not in msg and "intersects" not in msg  # nothing else is wrong
    m = load_mesh(path, "warn")
    assert len(m.warnings) == 1 and "is not manifold: 1 edge" in m.warnings[0] and "repair: warn" in m.warnings[0]
    assert m.signed_volume() == pytest.approx(2.0, rel=1e-12)
    inside = MeshShape(m).inside(np.array([[0.5, 0.5, 0.5], [1.5, 1.5, 0.5], [1.5, 0.5, 0.5], [0.5, 1.5, 0.5]]))
    assert inside.tolist() == [True, True, False, False]


def test_a_hole_is_refused_naming_its_edges_and_accepted_with_repair_warn_into_the_setup(tmp_path):
    path = write(tmp_path, "open_box.obj", mesh_files.box_without_its_top())
    with pytest.raises(GeometryError, match="open_box.obj is not closed: 4 edges with one face only") as e:
        load_mesh(path)
    where = points_in(str(e.value))
    assert len(where) == 6 and np.all(where[:, 1] == 1.0)  # three example edges, all on the rim at y = 1
    assert "Close Holes" in str(e.value)
    # in a scene: refused naming the field, unless the mesh says repair: warn
    solid = {"name": "cup", "shape": {"type": "mesh", "path": path, "scale": 0.2, "translate": [0.4, 0.1, 0.4]}}
    scene = {"spacing": 0.05, "container": {"type": "box", "lo": [0, 0, 0], "hi": [1, 0.6, 1]},
             "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [1, 0.5, 1]}}], "solids": [solid]}
    with pytest.raises(ValidationError) as e:
        JobSpec.model_validate({"scene": {"kind": "custom"} | scene})
    assert validation_message(e.value).startswith("scene.solids.0.shape.path: mesh open_box.obj is not closed: 4 edges")
    solid["shape"]["repair"] = "warn"
    built = build_scene(SceneDescription.model_validate(scene))
    warnings = built.counts["warnings"]
    assert len(warnings) == 1 and warnings[0].startswith("scene.solids.0.shape: mesh open_box.obj is not closed: 4 edges")
    assert len(built.solids[0].points) > 0
    # the faces' sum about the vertices' centre (the cube's centre) misses the open side's sixth
    assert built.solids[0].volume == pytest.approx(5 / 6 * 0.2**3, rel=1e-9)


def test_inconsistent_orientation_names_the_faces(tmp_path):
    lines = mesh_files.OCTAHEDRON_OBJ.splitlines()
    k = lines.index("f 2//6 3//6 6//6")  # face 5
    lines[k] = "f 2//6 6//6 3//6"
    with pytest.raises(GeometryError, match="is not consistently oriented: 3 edges") as e:
        load_mesh(write(tmp_path, "flip.obj", "\n".join(lines)))
    pairs = re.findall(r"faces (\d+) and (\d+)", str(e.value))
    assert len(pairs) == 3 and all("5" in p for p in pairs)


def test_self_intersection_is_refused_and_accepted_with_repair_warn():
    m = mesh_files.two_overlapping_spheres()
    from tests.test_geometry import as_mesh

    with pytest.raises(GeometryError, match=r"intersects itself: \d+ pairs of faces .* e\.g\. faces \d+ and \d+ near \("):
        as_mesh(m).checked()
    ok = as_mesh(m).checked("warn")
    assert len(ok.warnings) == 1 and "intersects itself" in ok.warnings[0]


def test_a_mesh_solid_thinner_than_its_boundary_depth_gets_its_particles_on_its_mid_surface(tmp_path):
    # a slab 0.4 d thick: the particles' place 0.434 d inside its faces exists nowhere; lying flat or tilted, its
    # particles go half way between its faces, and its own (thin) inside holds them
    flat = mesh_files.write(mesh_files.box((0.3, 0.1, 0.3), (0.7, 0.12, 0.7)), tmp_path / "flat.stl")
    slab = mesh_files.write(mesh_files.tilted_slab((0.5, 0.6, 0.5), 0.3, 0.02), tmp_path / "slab.stl")
    scene = {"spacing": 0.05, "container": {"type": "box", "lo": [0, 0, 0], "hi": [1, 1, 1]},
             "fluids": [{"shape": {"type": "box", "lo": [0, 0.0, 0], "hi": [1, 0.3, 1]}}],
             "solids": [{"name": "slab", "shape": {"type": "mesh", "path": flat}}]}
    pts = build_scene(SceneDescription.model_validate(scene)).solids[0].points
    assert len(pts) > 0.5 * 0.4 * 0.4 / 0.05**2 and np.allclose(pts[:, 1], 0.11, atol=1e-3)
    scene["solids"][0]["shape"]["path"] = slab
    solid = build_scene(SceneDescription.model_validate(scene)).solids[0]
    assert len(solid.points) > 0.5 * 0.3 * 0.3 / 0.05**2 and solid.shape.inside(solid.points).all()
