"""Geometry of user scenes: triangle meshes and analytic primitives behind one interface.

Every shape (`Box`, `Sphere`, `Cylinder`, `MeshShape`) answers `volume()`, `inside(points)`,
`surface_distance(points)`, `bounds()`, `sample_surface(spacing, shift)` (boundary particles at a
signed distance `shift` along the outward normal), `fill(spacing, origin)` (fluid lattice points
inside) and `to_mesh()` (a closed triangle mesh, exact for boxes and meshes, tessellated otherwise).
"""

from .errors import GeometryError
from .mesh import TriangleMesh, box_mesh, load_mesh
from .shapes import Box, Cylinder, MeshShape, Shape, Sphere, lattice_points

__all__ = ["GeometryError", "TriangleMesh", "box_mesh", "load_mesh", "Box", "Cylinder", "MeshShape", "Shape", "Sphere", "lattice_points"]
