"""Per-step record and the run summary computed from a list of them."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

PHASES = ("neighbors", "density", "divergence", "forces", "pressure", "integrate")


@dataclass
class StepRecord:
    step: int
    time: float  # simulated time at the end of the step [s]
    dt: float
    ms_total: float
    ms_phase: dict[str, float]
    density_iterations: int
    divergence_iterations: int
    density_error: float  # mean compression left by the density solver, fraction of ρ0
    divergence_error: float  # mean density change rate × Δt left by the divergence solver, fraction of ρ0
    fluid: int
    lost: int
    max_speed: float
    front_x: float | None
    forces: dict[str, tuple[float, float, float]] = field(default_factory=dict)  # on each measured solid [N]
    torques: dict[str, tuple[float, float, float]] = field(default_factory=dict)  # about each measured solid's centre [N·m]
    settling: bool = False
    ejected: int = 0  # of the lost: particles taken out for being faster than Numerics.max_speed (with max_ejected > 0)
    emitted: int = 0  # particles the scene's emitters have emitted before this step's end (in `fluid` and `lost`)
    returned: int = 0  # put-backs of fluid particles out of solids so far in the run (solver/containment.py): events, not particles
    past_walls: int = 0  # fluid particles found beyond the container's declared surface after this step's move, put back
    inside_solids: int = 0  # fluid particles found inside a solid's declared surface after this step's move, put back
    penetration: float = 0.0  # the deepest of those beyond its surface before the put-back [m]
    # each moving solid's pose at the step's start: x (its reference point) [m], v [m/s], q (w, x, y, z), omega [rad/s]
    bodies: dict[str, dict] = field(default_factory=dict)
    # the implicit viscosity's CG (Physics.implicit_viscosity): iterations and relative residual; None where the scene has none
    viscosity_iterations: int | None = None
    viscosity_error: float | None = None

    def to_row(self) -> dict:
        """Flat dict of scalars (one CSV row / one series entry), in the fields' order, then the timings, forces,
        torques and bodies. Read field by field (`ROW_FIELDS`), not through `dataclasses.asdict`, which deep-copies:
        this runs once per step on the server's thread (docs/server.md, "Host time of a job")."""
        row = {k: getattr(self, k) for k in ROW_FIELDS}
        if self.front_x is None:
            row["front_x"] = math.nan
        row["settling"] = int(self.settling)
        for k in ("viscosity_iterations", "viscosity_error"):
            if row[k] is None:  # a scene without the implicit viscosity has no such columns
                del row[k]
        phases = self.ms_phase
        for k in PHASES:
            row[f"ms_{k}"] = phases.get(k, 0.0)
        for name, f in self.forces.items():
            for axis, value in zip("xyz", f):
                row[f"force_{name}_{axis}"] = value
        for name, t in self.torques.items():
            for axis, value in zip("xyz", t):
                row[f"torque_{name}_{axis}"] = value
        for name, b in self.bodies.items():
            row.update(body_columns(name, b))
        return row


# the scalar fields, a row's first columns (the dict-valued ones become their own columns)
ROW_FIELDS = tuple(f.name for f in fields(StepRecord) if f.name not in ("ms_phase", "forces", "torques", "bodies"))

# a moving solid's pose in a series row: body_<name>_<column>, the state's components in this order
BODY_COLUMNS = {"x": ("x", "y", "z"), "v": ("vx", "vy", "vz"), "q": ("qw", "qx", "qy", "qz"), "omega": ("wx", "wy", "wz")}


def body_columns(name: str, b: dict) -> dict:
    return {f"body_{name}_{c}": float(v) for key, cols in BODY_COLUMNS.items() for c, v in zip(cols, b[key])}


def bodies_of_row(row: dict, names) -> dict:
    """The inverse of `body_columns` for the solids `names` that have columns in the row."""
    out = {}
    for n in names:
        if f"body_{n}_x" in row:
            out[n] = {key: tuple(row[f"body_{n}_{c}"] for c in cols) for key, cols in BODY_COLUMNS.items()}
    return out


def _viscosity_solve(records: list[StepRecord]) -> dict:
    its = [r.viscosity_iterations for r in records if r.viscosity_iterations is not None]
    if not its:
        return {}
    errs = [r.viscosity_error for r in records if r.viscosity_error is not None]
    return {"viscosity_solve": {"iterations_mean": float(np.mean(its)), "iterations_max": int(max(its)),
                                "error_mean": float(np.mean(errs)), "error_max": float(max(errs))}}


def summarize(records: list[StepRecord], solids: list[dict]) -> dict:
    """Means over the run; force statistics over the steps after settling."""
    if not records:
        return {"steps": 0}
    after = [r for r in records if not r.settling] or records
    ms = np.array([r.ms_total for r in records])
    out = {
        "steps": len(records),
        "time": records[-1].time,
        "ms_per_step_median": float(np.median(ms)),
        "ms_per_phase_median": {k: float(np.median([r.ms_phase.get(k, 0.0) for r in records])) for k in PHASES},
        "iterations": {
            "density_mean": float(np.mean([r.density_iterations for r in records])),
            "divergence_mean": float(np.mean([r.divergence_iterations for r in records])),
            "density_max": int(max(r.density_iterations for r in records)),
            "divergence_max": int(max(r.divergence_iterations for r in records)),
        },
        "density_error_mean": float(np.mean([r.density_error for r in records])),
        **_viscosity_solve(records),
        "divergence_error_mean": float(np.mean([r.divergence_error for r in records])),
        "max_speed": float(max(r.max_speed for r in records)),
        "settling_steps": sum(r.settling for r in records),
        "containment": {
            "lost": int(records[-1].lost),
            "past_walls_total": int(sum(r.past_walls for r in records)),
            "past_walls_max": int(max(r.past_walls for r in records)),
            "inside_solids_total": int(sum(r.inside_solids for r in records)),
            "inside_solids_max": int(max(r.inside_solids for r in records)),
            "penetration_max": float(max(r.penetration for r in records)),
        },
        "solids": [],
    }
    for s in solids:
        f = np.array([r.forces[s["name"]] for r in after if s["name"] in r.forces])
        if len(f) == 0:
            continue
        entry = dict(s)
        entry["force_mean"] = [float(v) for v in f.mean(0)]
        entry["force_std"] = [float(v) for v in f.std(0)]
        t = np.array([r.torques[s["name"]] for r in after if s["name"] in r.torques])
        if len(t):
            entry["torque_mean"] = [float(v) for v in t.mean(0)]
            entry["torque_std"] = [float(v) for v in t.std(0)]
        if s.get("buoyancy"):
            entry["force_y_over_buoyancy"] = float(f[:, 1].mean() / s["buoyancy"])
            entry["force_y_std_over_buoyancy"] = float(f[:, 1].std() / s["buoyancy"])
        out["solids"].append(entry)
    return out
