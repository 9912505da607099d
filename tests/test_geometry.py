"""Meshes and primitives: closedness, self-intersection, volume, inside tests, surface sampling, filling."""

import math

import numpy as np
import pytest
import trimesh

from solver.geometry import Box, Cylinder, GeometryError, MeshShape, Sphere, TriangleMesh, box_mesh, load_mesh
from solver.geometry.intersect import intersecting_pairs
from solver.geometry.sampling import poisson_thin, random_surface_points
from solver.geometry.shapes import MESH_SAMPLE_RADIUS, ring_disk
from tests import mesh_files


def as_mesh(m) -> TriangleMesh:
    return TriangleMesh(np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64))


def nearest(a, b=None):
    """Distance from each point of a to its nearest other point (of b, or of a)."""
    b = a if b is None else b
    d = np.linalg.norm(a[:, None] - b[None], axis=2)
    if b is a:
        np.fill_diagonal(d, np.inf)
    return d.min(1)


def test_closed_sphere_passes_and_its_volume_is_the_tetrahedra_sum():
    m = as_mesh(mesh_files.icosphere(0.5, subdivisions=4)).checked()
    assert m.defects == [] and len(m.self_intersections()) == 0
    # the inscribed polyhedron is a little smaller than the sphere
    assert 0.99 * 4 / 3 * math.pi * 0.125 < m.signed_volume() < 4 / 3 * math.pi * 0.125
    assert box_mesh((0, 0, 0), (1, 2, 3)).checked().signed_volume() == pytest.approx(6.0, rel=1e-12)


def test_inward_oriented_mesh_is_turned_outward():
    m = mesh_files.icosphere(0.5)
    inward = TriangleMesh(np.asarray(m.vertices), np.asarray(m.faces)[:, ::-1].copy())
    assert inward.signed_volume() < 0
    assert inward.checked().signed_volume() == pytest.approx(-inward.signed_volume())


@pytest.mark.parametrize("bad, words", [
    (mesh_files.open_sphere, "not closed: 3 edges"),
    (mesh_files.flipped_face, "not consistently oriented: 3 edges"),
    (mesh_files.two_overlapping_spheres, "intersects itself"),
    (mesh_files.mirrored_spheres, "intersects itself"),
    (mesh_files.stacked_cubes, "intersects itself: .* overlap in one plane"),
    (mesh_files.overlapping_cubes, "intersects itself"),
])
def test_bad_meshes_are_refused_with_the_reason(bad, words):
    with pytest.raises(GeometryError, match=words):
        as_mesh(bad()).checked()


def test_two_disjoint_shells_do_not_count_as_intersecting():
    a, b = mesh_files.icosphere(0.5), mesh_files.icosphere(0.5, center=(1.2, 0, 0))
    m = TriangleMesh(np.concatenate([a.vertices, b.vertices]), np.concatenate([a.faces, b.faces + len(a.vertices)]))
    assert len(m.self_intersections()) == 0


@pytest.mark.parametrize("make", [
    lambda: mesh_files.box((0, 0, 0), (1, 2, 3)),
    lambda: mesh_files.grid_box((0, 0, 0), (1, 2, 3), 12),  # 144 coplanar triangles a face
    lambda: mesh_files.box((0, 0, 0), (1, 2, 3)).subdivide().subdivide(),
    lambda: mesh_files.icosphere(0.5, subdivisions=4),
    lambda: trimesh.creation.torus(major_radius=0.3, minor_radius=0.1),
    lambda: mesh_files.shells(mesh_files.box((0, 0, 0), (1, 1, 1)), mesh_files.box((1, 1, 0), (2, 2, 1))),  # an edge in common
])
def test_flat_and_curved_closed_meshes_pass(make):
    m = make()
    assert len(as_mesh(m).checked().self_intersections()) == 0
    assert as_mesh(m).checked().signed_volume() == pytest.approx(abs(m.volume), rel=1e-9)


def test_shells_meeting_face_to_face_are_refused_but_count_as_touching_between_solids():
    a, b = mesh_files.box((0, 0, 0), (1, 1, 1)), mesh_files.box((1, 0.5, 0), (2, 1.5, 1))
    with pytest.raises(GeometryError, match="overlap in one plane"):
        as_mesh(mesh_files.shells(a, b)).checked()
    assert len(intersecting_pairs(as_mesh(a).triangles, as_mesh(b).triangles)) == 0


def test_triangle_pairs_cross_only_when_they_pass_through_each_other():
    t = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], dtype=float)
    through = np.array([[[0.2, 0.2, -0.5], [0.2, 0.2, 0.5], [0.3, 0.9, 0.0]]])
    above = through + [0, 0, 0.6]
    touching = np.array([[[0.2, 0.2, 0.0], [0.2, 0.2, 1.0], [0.5, 0.9, 0.5]]])  # a vertex on the triangle
    assert len(intersecting_pairs(t, through)) == 1
    assert len(intersecting_pairs(t, above)) == 0
    assert len(intersecting_pairs(t, touching)) == 0
    # through t's hypotenuse exactly: the cuts share (0.1, 0.1)-(0.5, 0.5), but no edge pierces an interior
    at_edge = np.array([[[0.5, 0.5, -0.5], [0.5, 0.5, 0.5], [0.1, 0.1, 0.0]]])
    edge_to_edge = np.array([[[0.5, 0.5, -0.5], [0.5, 0.5, 0.5], [0.9, 0.9, 0.0]]])  # the cuts meet at a point
    assert len(intersecting_pairs(t, at_edge)) == 1
    assert len(intersecting_pairs(t, edge_to_edge)) == 0


def test_coplanar_triangles_count_when_their_interiors_overlap():
    t = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]]], dtype=float)
    inside = np.array([[[0.1, 0.1, 0], [0.6, 0.1, 0], [0.1, 0.6, 0]]])
    crossing_edges = np.array([[[0.6, 0.6, 0], [-0.2, 0.3, 0], [0.3, -0.2, 0]]])
    along_an_edge = np.array([[[1, 0, 0], [0, 1, 0], [1, 1, 0]]])
    at_a_corner = np.array([[[1, 0, 0], [2, 0, 0], [1.5, 1, 0]]])
    apart = inside + [0, 0, 1e-3]
    for other, count in ((inside, 1), (crossing_edges, 1), (along_an_edge, 0), (at_a_corner, 0), (apart, 0)):
        assert len(intersecting_pairs(t, other, coplanar=True)) == count
        assert len(intersecting_pairs(t, other)) == 0  # without `coplanar`: touching


def test_files_are_read_and_stl_vertices_merged(tmp_path):
    stl = mesh_files.write(mesh_files.box((0, 0, 0), (1, 1, 2)), tmp_path / "b.stl")
    obj = mesh_files.write(mesh_files.icosphere(0.5), tmp_path / "s.obj")
    assert load_mesh(stl).signed_volume() == pytest.approx(2.0)
    assert len(load_mesh(obj).faces) == 1280
    with pytest.raises(GeometryError, match="not found"):
        load_mesh(tmp_path / "missing.obj")
    (tmp_path / "junk.stl").write_text("solid nothing\nendsolid\n")
    with pytest.raises(GeometryError):
        load_mesh(tmp_path / "junk.stl")


def test_mesh_inside_and_distance_agree_with_the_sphere_it_tessellates():
    s = MeshShape(as_mesh(mesh_files.icosphere(0.5, subdivisions=4)).checked())
    p = np.random.default_rng(1).uniform(-0.8, 0.8, (4000, 3))
    r = np.linalg.norm(p, axis=1)
    ins, dist = s.inside_distance(p)
    clear = np.abs(r - 0.5) > 0.003  # the tessellation lies within 2 mm of the sphere
    assert np.array_equal(ins[clear], r[clear] < 0.5)
    assert np.allclose(dist, np.abs(r - 0.5), atol=0.003)


def test_box_inside_distance_is_the_distance_to_its_surface():
    box = Box((0.0, -1.0, 0.5), (1.0, 2.0, 3.0))
    p = np.random.default_rng(2).uniform(-1.0, 4.0, (20000, 3))
    p[:3] = [[0.0, 0.5, 1.0], [0.5, 2.0, 1.0], [0.5, 0.5, 1.75]]  # on two faces, and the centre
    ins, dist = box.inside_distance(p)
    # the brute-force distance to the box's surface: inside, to the nearest face; outside, to the nearest point
    nearest_face = np.min(np.concatenate([p - box.lo, box.hi - p], axis=1), axis=1)
    outside_gap = np.linalg.norm(np.maximum(np.maximum(box.lo - p, p - box.hi), 0.0), axis=1)
    inside = np.all((p > box.lo) & (p < box.hi), axis=1)
    assert np.array_equal(ins, inside) and 0.03 < inside.mean() < 0.5
    np.testing.assert_allclose(dist, np.where(inside, nearest_face, outside_gap), rtol=0, atol=1e-12)
    assert list(ins[:3]) == [False, False, True] and dist[0] == dist[1] == 0.0 and dist[2] == pytest.approx(0.5)


def test_primitive_inside_and_volume():
    p = np.array([[0.5, 0.5, 0.5], [1.1, 0.5, 0.5], [0.0, 0.9, 0.0], [0.25, 0.0, 0.25]])
    assert list(Box((0, 0, 0), (1, 1, 1)).inside(p)) == [True, False, False, False]
    cyl = Cylinder((0, 0, 0), 0.3, 2.0, "y")
    assert list(cyl.inside(p)) == [False, False, True, False]
    assert cyl.volume() == pytest.approx(math.pi * 0.09 * 2.0)
    assert Sphere((0, 0, 0), 1.0).volume() == pytest.approx(4 / 3 * math.pi)
    # the tessellated meshes hold (nearly) the same volume
    assert cyl.to_mesh().checked().signed_volume() == pytest.approx(cyl.volume(), rel=2e-3)
    assert Sphere((0, 0, 0), 1.0).to_mesh().checked().signed_volume() == pytest.approx(4 / 3 * math.pi, rel=3e-3)


@pytest.mark.slow
def test_poisson_thinning_is_a_maximal_disk_set():
    tris = as_mesh(mesh_files.icosphere(0.5)).triangles
    pts, _ = random_surface_points(tris, 4000.0, np.random.default_rng(0))
    keep = poisson_thin(pts, 0.05)
    kept = pts[keep]
    assert nearest(kept).min() >= 0.05  # no two closer than r
    assert nearest(pts, kept).max() < 0.05  # every candidate dropped was within r of one kept


@pytest.mark.parametrize("d", [0.05, 0.1])
def test_mesh_surface_sampling_is_even_at_the_spacing(d):
    m = as_mesh(mesh_files.icosphere(0.5, subdivisions=4)).checked()
    pts = MeshShape(m).sample_surface(d, 0.0)
    nn = nearest(pts)
    assert nn.min() >= MESH_SAMPLE_RADIUS * d * (1 - 1e-9)
    assert nn.max() < 2 * MESH_SAMPLE_RADIUS * d
    assert 1.1 < len(pts) * d * d / m.area() < 1.6  # about 1.3 particles per d² of area


@pytest.mark.slow
def test_mesh_samples_moved_inward_sit_at_the_offset():
    d = 0.05
    s = MeshShape(as_mesh(mesh_files.icosphere(0.5, subdivisions=4)).checked())
    pts = s.sample_surface(d, -0.5 * d)
    assert np.allclose(np.linalg.norm(pts, axis=1), 0.5 - 0.5 * d, atol=0.02 * d)  # the tessellation's sag
    # relaxed: neighbours about a spacing apart, no two much nearer, no hole much wider
    nn = nearest(pts)
    assert nn.min() > 0.6 * d and nn.max() < 1.2 * d
    # a box mesh: inward samples on the faces of the box shrunk by d/2, none left at its rims
    b = MeshShape(box_mesh((0, 0, 0), (1, 1, 1)))
    q = b.sample_surface(d, -0.5 * d)
    assert np.allclose(Box((0.5 * d,) * 3, (1 - 0.5 * d,) * 3).surface_distance(q), 0.0, atol=1e-3 * d)
    # outward: on the box grown by d/2, rounded at its edges and corners (no gap there for fluid to leak through)
    out = b.sample_surface(d, 0.5 * d)
    assert np.allclose(Box((0, 0, 0), (1, 1, 1)).signed_distance(out), 0.5 * d, atol=1e-3 * d)
    corner = out[np.all(out > 1.0, axis=1)]  # the rounded corner: an eighth of a sphere of radius d/2
    assert len(corner) >= 1


@pytest.mark.parametrize("shape", [Box((0, 0, 0), (0.6, 0.4, 0.5)), Sphere((0, 0, 0), 0.4), Cylinder((0, 0, 0), 0.3, 0.6, "z")])
def test_primitive_samples_lie_on_the_shifted_surface_about_a_spacing_apart(shape):
    d = 0.05
    pts = shape.sample_surface(d, -0.5 * d)
    # the shifted surface of a box/cylinder is the shape shrunk by d/2: its signed distance is -d/2
    assert np.allclose(shape.signed_distance(pts), -0.5 * d, atol=1e-9)
    nn = nearest(pts)
    assert nn.min() > 0.45 * d and nn.max() < 1.3 * d


def test_filling_a_mesh_volume_gives_its_volume_in_cells():
    d = 0.05
    s = MeshShape(as_mesh(mesh_files.icosphere(0.5, subdivisions=4)).checked())
    f = s.fill(d, (0.0, 0.0, 0.0))
    assert len(f) * d**3 == pytest.approx(s.volume(), rel=0.02)
    assert np.all(np.linalg.norm(f, axis=1) < 0.5)
    # the lattice is origin + (i + ½)·d
    assert np.allclose(np.mod(f / d - 0.5, 1.0) * (np.mod(f / d - 0.5, 1.0) < 0.5), 0.0, atol=1e-9)


@pytest.mark.parametrize("rim", [1.2, 2.0, 2.69, 4.4, 10.2])
def test_a_cylinder_cap_has_no_gap_wider_than_a_square_lattice(rim):
    # the largest empty circle of the top cap as sampled (its rings and the side's rim ring) against a square lattice's
    # d/√2 (+5 %); the former sunflower caps had 0.76–0.85 d, and fluid came through (docs/scenes.md, the cylinder's caps)
    d = 1.0
    points = Cylinder((0, 0, 0), rim, 4.0, "y").sample_surface(d, 0.0)
    cap = points[np.isclose(points[:, 1], 2.0)][:, [0, 2]]
    assert len(cap) > len(ring_disk(rim, d))  # the rim ring is in it
    g = np.stack(np.meshgrid(np.linspace(-rim, rim, 161), np.linspace(-rim, rim, 161)), -1).reshape(-1, 2)
    g = g[np.linalg.norm(g, axis=1) < rim]
    widest = np.sqrt(((g[:, None, :] - cap[None]) ** 2).sum(-1)).min(1).max()
    assert widest < 0.74 * d, widest


def test_a_mesh_thinner_than_its_particles_depth_gets_them_on_its_mid_surface():
    # a plate 0.4 d thick: no point of it is (½ − offset)·d deep, so the offset surface is empty; its particles go
    # half way between its faces, about as dense as on a thick solid's surface
    d = 0.05
    plate = MeshShape(box_mesh((0, 0, 0), (1, 0.4 * d, 1)))
    pts = plate.sample_surface(d, -0.475 * d)
    inner = pts[np.all((pts[:, [0, 2]] > d) & (pts[:, [0, 2]] < 1 - d), axis=1)]
    assert np.allclose(inner[:, 1], 0.2 * d, atol=1e-3 * d)
    assert 0.6 < len(inner) * d * d / (1 - 2 * d) ** 2 < 1.6
    assert nearest(pts).min() > 0.6 * d  # the two faces' samples met once, not twice
    assert plate.inside(pts).all()
    # a solid thick everywhere gets no particle beyond its offset surface
    cube = MeshShape(box_mesh((0, 0, 0), (0.3, 0.3, 0.3)))
    q = cube.sample_surface(d, -0.475 * d)
    assert np.allclose(Box((0.475 * d,) * 3, (0.3 - 0.475 * d,) * 3).surface_distance(q), 0.0, atol=1e-3 * d)


def test_long_faces_among_tiny_ones_are_checked_in_bounded_time_and_memory():
    """Issue 33, finding 1: the cone + icosphere listed up to 128³ grid cells per long face (22 s, 0.7 GB on a 2-core CPU;
    100 s at 1.9 GB in the issue's probe). The broad phase now coarsens its cells until the entries are bounded."""
    import resource
    import time

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    for rim in (10, 100):
        m = mesh_files.cone_and_icosphere(rim)
        t = time.perf_counter()
        assert len(as_mesh(m).self_intersections()) == 0
        assert time.perf_counter() - t < 2.0
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 200 * 1024  # kB: no GB-sized broad phase


def test_a_check_too_dense_to_bound_is_refused_with_a_message():
    """A fan of thousands of long faces round one point: every pair's boxes overlap there, so the candidates grow as
    the square of the faces; past the bound the check refuses instead of running for minutes."""
    m = as_mesh(mesh_files.cone(rim=6000))
    with pytest.raises(GeometryError, match="too close together to check"):
        m.self_intersections()
    with pytest.raises(GeometryError, match="more than the 2,000,000 this lab checks"):
        intersecting_pairs(np.broadcast_to(np.eye(3), (2_000_001, 3, 3)), np.eye(3)[None])  # a view: no memory
