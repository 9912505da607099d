"""The rigid-body mechanics of moving solids (solver/rigid_body.py): mass properties against formulas, free fall,
torque-free rotation, constraints, impulses."""

import math

import numpy as np
import pytest

from solver.geometry import Box, Cylinder, MeshShape, Sphere
from solver.geometry.mesh import box_mesh
from solver.rigid_body import (
    RigidBody,
    mass_properties,
    mesh_mass_properties,
    quat_from_euler_deg,
    quat_from_rotvec,
    quat_rotvec_between,
    quat_slerp,
    quat_to_matrix,
)


def test_sphere_and_box_inertia_match_the_formulas():
    s = mass_properties(Sphere((1.0, 2.0, 3.0), 0.5), 800.0)
    m = 800.0 * 4 / 3 * math.pi * 0.125
    assert s.mass == pytest.approx(m)
    assert np.allclose(s.inertia, np.eye(3) * 0.4 * m * 0.25)
    assert np.allclose(s.center, (1, 2, 3))
    b = mass_properties(Box((0, 0, 0), (1.0, 2.0, 3.0)), 500.0)
    assert b.mass == pytest.approx(3000.0)
    assert np.allclose(np.diag(b.inertia), [3000 * (4 + 9) / 12, 3000 * (1 + 9) / 12, 3000 * (1 + 4) / 12])
    c = mass_properties(Cylinder((0, 0, 0), 0.5, 2.0, "x"), 1000.0)
    mc = 1000.0 * math.pi * 0.25 * 2.0
    assert np.allclose(np.diag(c.inertia), [0.5 * mc * 0.25, mc * (0.75 + 4) / 12, mc * (0.75 + 4) / 12])


def test_mesh_inertia_equals_the_analytic_box_and_moves_with_it():
    lo, hi = np.array([0.2, -1.0, 3.0]), np.array([1.2, 1.0, 3.5])
    mesh = box_mesh(lo, hi)
    got = mesh_mass_properties(mesh.vertices, mesh.faces, 700.0)
    want = mass_properties(Box(lo, hi), 700.0)
    assert got.mass == pytest.approx(want.mass, rel=1e-12)
    assert np.allclose(got.center, want.center, atol=1e-12)
    assert np.allclose(got.inertia, want.inertia, rtol=1e-10, atol=1e-9)
    # a rotated mesh: its inertia turns as R I Rᵀ (off-diagonal terms appear)
    R = quat_to_matrix(quat_from_euler_deg((20.0, 35.0, -10.0)))
    rot = mesh_mass_properties((mesh.vertices - want.center) @ R.T, mesh.faces, 700.0)
    assert np.allclose(rot.inertia, R @ want.inertia @ R.T, rtol=1e-10, atol=1e-9)
    assert abs(rot.inertia[0, 1]) > 1.0
    # the same through the shape dispatch
    assert mass_properties(MeshShape(mesh), 700.0).mass == pytest.approx(want.mass)


def test_mesh_inertia_of_a_fine_sphere_approaches_the_formula():
    m = Sphere((0, 0, 0), 1.0).to_mesh(subdivisions=5)
    got = mesh_mass_properties(m.vertices, m.faces, 1.0)
    assert got.mass == pytest.approx(4 / 3 * math.pi, rel=2e-3)
    assert np.allclose(np.diag(got.inertia), 0.4 * got.mass, rtol=3e-3)


def test_an_inward_mesh_is_refused():
    m = box_mesh((0, 0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match="no volume"):
        mesh_mass_properties(m.vertices, m.faces[:, ::-1], 1.0)


def test_free_fall_follows_the_parabola():
    b = RigidBody(2.0, np.eye(3), np.array([0.0, 10.0, 0.0]))
    dt, g = 1e-3, np.array([0.0, -9.81, 0.0])
    for _ in range(1000):
        b.step(b.mass * g, np.zeros(3), dt)
    assert b.v[1] == pytest.approx(-9.81, rel=1e-9)
    # symplectic Euler: x_n = x0 − g dt² n(n+1)/2
    assert b.x[1] == pytest.approx(10.0 - 9.81 * 1e-6 * 1000 * 1001 / 2, rel=1e-9)


def test_torque_free_spin_keeps_angular_momentum_and_energy():
    box = mass_properties(Box((0, 0, 0), (1.0, 0.4, 0.2)), 1000.0)
    b = RigidBody(box.mass, box.inertia, box.center.copy())
    # near the intermediate axis: a tumbling motion (the Dzhanibekov effect), ω changes a lot
    b.omega = np.array([0.05, 3.0, 0.05])
    L0, E0 = b.angular_momentum(), b.kinetic_energy()
    omegas = []
    for _ in range(5000):
        b.step(np.zeros(3), np.zeros(3), 1e-3)
        omegas.append(b.R.T @ b.omega)  # in the body's axes
    assert np.allclose(b.angular_momentum(), L0, rtol=1e-9, atol=1e-9)
    assert b.kinetic_energy() == pytest.approx(E0, rel=0.02)
    assert np.ptp(np.array(omegas)[:, 1]) > 4.0  # it flipped over (ω about its own y axis from +3 to about −3)
    assert np.linalg.norm(b.q) == pytest.approx(1.0)


def test_constraints_hold():
    b = RigidBody(1.0, np.eye(3), np.zeros(3), locked=np.array([True, False, True]), rotation="z")
    b.step(np.array([5.0, 1.0, 5.0]), np.array([1.0, 1.0, 2.0]), 0.1)
    assert b.v[0] == 0 and b.v[2] == 0 and b.v[1] == pytest.approx(0.1)
    assert b.omega[0] == 0 and b.omega[1] == 0 and b.omega[2] == pytest.approx(0.2)
    fixed = RigidBody(1.0, np.eye(3), np.zeros(3), rotation="fixed")
    fixed.step(np.zeros(3), np.ones(3), 0.1)
    assert np.all(fixed.omega == 0) and np.allclose(fixed.q, (1, 0, 0, 0))


def test_added_mass_keeps_the_steady_acceleration():
    b = RigidBody(1.0, np.eye(3), np.zeros(3), added_mass=3.0)
    for _ in range(400):
        b.step(np.array([0.0, 2.0, 0.0]), np.zeros(3), 1e-2)
    assert b.a_prev[1] == pytest.approx(2.0, rel=1e-6)


def test_impulse_at_a_point_spins_and_stops_the_contact():
    box = mass_properties(Box((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)), 1.0)
    b = RigidBody(box.mass, box.inertia, np.zeros(3))
    b.v = np.array([0.0, -1.0, 0.0])
    at, n = np.array([0.5, -0.5, 0.0]), np.array([0.0, 1.0, 0.0])
    vn = b.point_velocity(at) @ n
    b.apply_impulse(-vn / b.inverse_mass_along(n, at) * n, at)
    assert b.point_velocity(at) @ n == pytest.approx(0.0, abs=1e-12)
    assert abs(b.omega[2]) > 0.1


def test_quaternion_helpers():
    q = quat_from_rotvec([0.0, 0.0, math.pi / 2])
    assert np.allclose(quat_to_matrix(q) @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(quat_to_matrix(quat_from_euler_deg((0, 0, 90))), quat_to_matrix(q))
    half = quat_slerp([1, 0, 0, 0], q, 0.5)
    assert np.allclose(quat_rotvec_between([1, 0, 0, 0], half), [0, 0, math.pi / 4])
