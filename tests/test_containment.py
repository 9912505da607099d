"""The fluid stays behind every declared surface: inside the container, outside each solid, however hard it hits them."""

import numpy as np
import pytest

from solver import Simulation
from solver.config import JobSpec
from solver.geometry.mesh import box_mesh

D = 0.05


def _beyond_box(x, lo, hi):
    return np.maximum(np.max(np.asarray(lo) - x, axis=1), np.max(x - np.asarray(hi), axis=1))


def test_a_violent_dam_break_keeps_every_particle_inside_the_box_and_loses_none():
    # a tall column in a short tank at a long step: it hits the far wall at ~3.5 m/s, 0.3 d a step
    box = (0.6, 0.6, 0.2)
    spec = JobSpec(scene={"kind": "dam_break", "box": box, "fluid": [0.25, 0.55, 0.2], "spacing": D}, params={"dt": 0.004})
    sim = Simulation(spec, device="cpu")
    n0 = sim.capacity
    recs = []
    for _ in range(200):
        recs.append(sim.step())
        x = sim.snapshot()["x"]
        assert len(x) == n0
        assert _beyond_box(x, (0, 0, 0), box).max() <= 0.0
    assert all(r.lost == 0 and r.fluid == n0 for r in recs)
    # the pass did work: particles reached the walls' surface and were put back, none by more than a fraction of a spacing
    put_back = sum(r.past_walls for r in recs)
    assert put_back > 0
    deepest = max(r.penetration for r in recs)
    assert 0.0 < deepest < 0.5 * D
    c = sim.summary(recs)["containment"]
    assert c == {"lost": 0, "past_walls_total": put_back, "past_walls_max": max(r.past_walls for r in recs),
                 "inside_solids_total": 0, "inside_solids_max": 0, "penetration_max": deepest}


def _plate_scene(thickness: float, solid: str = "mesh"):
    """A tank split by a plate spanning it from the floor to the lid and wall to wall, the fluid on one side."""
    lo, hi = (0.5, 0.0, 0.0), (0.5 + thickness, 0.5, 0.3)
    if solid == "mesh":
        m = box_mesh(lo, hi)
        shape = {"type": "mesh", "vertices": m.vertices.tolist(), "faces": m.faces.tolist()}
    else:
        shape = {"type": "box", "lo": lo, "hi": hi}
    return {"kind": "custom", "spacing": D, "container": {"type": "box", "lo": [0, 0, 0], "hi": [1.0, 0.5, 0.3]},
            "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.3, 0.45, 0.3]}}],
            "solids": [{"name": "plate", "shape": shape}]}


@pytest.mark.parametrize("solid", ["mesh", "box"])
def test_a_plate_one_spacing_thick_holds_a_dam_break_back(solid):
    sim = Simulation(JobSpec(scene=_plate_scene(D, solid), params={"dt": 0.004}), device="cpu")
    for _ in range(120):  # the surge reaches the plate at ~0.25 s and piles up against it
        rec = sim.step()
        x = sim.snapshot()["x"]
        assert (x[:, 0] > 0.5).sum() == 0, rec.step
        assert rec.lost == 0


def test_a_particle_fired_through_a_thin_mesh_stops_at_its_face():
    # two spacings a step against a plate a fifth of a spacing thick: only the traced segment can catch it. With plain
    # Jacobi (ω = 1): the over-relaxed density solve (a moving scene's default) turns the particle back before the face
    sim = Simulation(JobSpec(scene=_plate_scene(D, "mesh"), params={"dt": 0.004, "density_relaxation": 1.0}), device="cpu")
    x, v = sim.state.x.numpy(), sim.state.v.numpy()
    x[0, :3] = (0.5 - 0.2 * D, 0.2, 0.15)
    v[0, :3] = (2 * D / 0.004, 0.0, 0.0)
    sim.state.x.assign(x)
    sim.state.v.assign(v)
    pid = int(sim.state.pid.numpy()[0])
    rec = sim.step()
    s = sim.snapshot()
    k = np.flatnonzero(s["id"] == pid)[0]
    assert s["x"][k, 0] <= 0.5  # stopped on the near face, not beyond
    assert s["v"][k, 0] <= 1e-6  # the velocity that carried it into the plate is gone
    assert rec.inside_solids >= 1 and rec.penetration > 0.0


def test_a_sphere_solid_keeps_fluid_out_of_its_declared_radius():
    scene = {"kind": "immersed_sphere", "box": [0.6, 0.6, 0.6], "fluid_height": 0.5, "radius": 0.12, "spacing": D, "settle_time": 0.0}
    sim = Simulation(JobSpec(scene=scene, params={"dt": 0.003}), device="cpu")
    c = np.asarray(sim.solids[1].center)
    x, v = sim.state.x.numpy(), sim.state.v.numpy()
    x[0, :3] = c + (0.0, 0.12 - 0.2 * D, 0.0)  # just inside the surface, still moving in
    v[0, :3] = (0.3, -1.0, 0.0)
    sim.state.x.assign(x)
    sim.state.v.assign(v)
    rec = sim.step()
    s = sim.snapshot()
    r = s["x"] - c
    assert np.linalg.norm(r, axis=1).min() >= 0.12
    assert rec.inside_solids >= 1


def test_the_front_is_the_fluids_largest_x_also_at_negative_coordinates():
    scene = {"kind": "custom", "spacing": D, "container": {"type": "box", "lo": [-2.0, 0, -0.15], "hi": [-1.2, 0.5, 0.15]},
             "fluids": [{"shape": {"type": "box", "lo": [-2.0, 0, -0.15], "hi": [-1.8, 0.3, 0.15]}}], "track_front": True}
    sim = Simulation(JobSpec(scene=scene, params={"dt": 0.004}), device="cpu")
    for _ in range(30):
        rec = sim.step()
    assert rec.front_x == pytest.approx(sim.snapshot()["x"][:, 0].max(), abs=1e-5)
    assert -1.8 < rec.front_x < -1.2


def test_a_mesh_container_keeps_a_dam_break_inside():
    # the tank as triangles: traced and tested as a mesh, not clamped as a box
    box = (0.6, 0.6, 0.2)
    m = box_mesh((0, 0, 0), box)
    scene = {"kind": "custom", "spacing": D, "container": {"type": "mesh", "vertices": m.vertices.tolist(), "faces": m.faces.tolist()},
             "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.25, 0.55, 0.2]}}]}
    sim = Simulation(JobSpec(scene=scene, params={"dt": 0.004}), device="cpu")
    assert not sim.model.barriers.box_container
    n0 = sim.capacity
    recs = []
    for _ in range(150):
        recs.append(sim.step())
        x = sim.snapshot()["x"]
        assert len(x) == n0 and _beyond_box(x, (0, 0, 0), box).max() <= 1e-6
    assert sum(r.past_walls for r in recs) > 0 and all(r.lost == 0 for r in recs)


@pytest.mark.slow
def test_a_plate_thinner_than_its_particles_depth_holds_the_fluid_and_reads_its_push():
    # 0.3 d: no point of it lies (½ − offset)·d deep; its particles sit on its mid-surface, so the pressure term
    # acts on it and its force is read, as on a plate one spacing thick
    push = {}
    for thickness in (0.3 * D, D):
        sim = Simulation(JobSpec(scene=_plate_scene(thickness), params={"dt": 0.004}), device="cpu")
        recs = [sim.step() for _ in range(150)]
        assert (sim.snapshot()["x"][:, 0] > 0.5).sum() == 0
        push[thickness] = np.mean([r.forces["plate"][0] for r in recs[100:]])
    # the fluid piled against it (0.27 m deep once at rest): ρ0 g H² / 2 · width ≈ 107 N
    assert 40.0 < push[0.3 * D] < 300.0
    assert abs(push[0.3 * D] / push[D] - 1.0) < 0.25, push
