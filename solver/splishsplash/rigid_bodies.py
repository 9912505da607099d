"""A SPlisHSPlasH dynamic rigid body (`RigidBodies[]` with `isDynamic`) as the lab's `body`.

SPlisHSPlasH 2.19 moves such bodies with its Position Based Dynamics wrapper (PBDWrapper.cpp), which reads the body's
mechanics with PBD's own scene loader (PositionBasedDynamics, Utils/SceneLoader.cpp, readRigidBodies): `density`
(default 1 kg/m³), `velocity` and `angularVelocity` (0), `restitution` (0.6), `friction` (0.2), and `isDynamic`
with the default *true*; SPlisHSPlasH's own reader (SceneParameterObjects.cpp) defaults `isDynamic` to false, and
only once one body says true does the PBD simulator run, so then a body that does not say is dynamic too. The mass
and inertia come from the body's mesh at that density (PBD's RigidBody::initBody; the lab computes them from the
shape: solver/rigid_body.py).
"""

from __future__ import annotations

from . import reader as r

PBD_DENSITY = 1.0
PBD_RESTITUTION = 0.6
PBD_FRICTION = 0.2


def is_dynamic(body: dict, pbd_runs: bool) -> bool:
    """Does SPlisHSPlasH move this body? `pbd_runs`: some body of the scene says `isDynamic: true`."""
    if "isDynamic" in body:
        return bool(body["isDynamic"])
    return pbd_runs


def pbd_runs(bodies: list[dict]) -> bool:
    return any(bool(b.get("isDynamic", False)) for b in bodies)


def body_spec(b: dict, where: str, refused: list[str], warnings: list[str]) -> dict | None:
    """The lab's `body` of a dynamic SPlisHSPlasH body (None, with the reason in `refused`, where it cannot be one)."""
    try:
        density = r._number(b.get("density", PBD_DENSITY), f"{where}.density")
        restitution = r._number(b.get("restitution", PBD_RESTITUTION), f"{where}.restitution")
        friction = r._number(b.get("friction", PBD_FRICTION), f"{where}.friction")
        v = r._vec(b.get("velocity"), (0, 0, 0), f"{where}.velocity")
        w = r._vec(b.get("angularVelocity"), (0, 0, 0), f"{where}.angularVelocity")
    except ValueError as e:
        refused.append(str(e))
        return None
    bad = len(refused)
    if density <= 0:
        refused.append(f"{where}.density: must be positive, got {density:g}")
    if not 0 <= restitution <= 1:
        refused.append(f"{where}.restitution: {restitution:g} is outside [0, 1]")
    if len(refused) > bad:
        return None
    note = (f"{where}.isDynamic: 1 (density {density:g} kg/m³) run as the lab's rigid body: mass and inertia from its shape, "
            f"the lab's contacts (restitution {restitution:g}) and added-mass stabiliser (docs/scenes.md, 'Dynamic solids') "
            "in place of SPlisHSPlasH's PBD solver and its Simulation settings")
    if friction > 0:
        note += f"; friction {friction:g} left out (the lab's contacts are frictionless)"
    warnings.append(note)
    return {"density": density, "velocity": v.tolist(), "angular_velocity": w.tolist(), "restitution": restitution}
