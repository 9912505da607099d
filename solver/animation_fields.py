"""Animation fields at run time: after each step, one kernel per field sets its quantity for the fluid in its region
(SPlisHSPlasH 2.19's `AnimationFieldSystem::step`, which runs at a step's end, after the emitters).

A field's three expressions (solver/field_expr.py: parsed and checked against a whitelist) are written out as the
source of one `@wp.func` in a module file of their own, named by the hash of that source, in a folder beside Warp's
kernel cache; Warp compiles it as any kernel and caches it, so a scene pays the compile once. The launches go after
the step's CUDA graph (they take the step's time as an argument, which a captured graph would freeze). A scene
without fields builds none of this (`AnimationFields.of` is None): no file, no kernel, no launch.
"""

# no `from __future__ import annotations`: Warp evaluates the kernel's annotations from the closure

import hashlib
import importlib.util
import os
import sys
import tempfile

import numpy as np
import warp as wp

from . import field_expr
from .errors import ConfigError
from .launch import launch
from .neighbors import make_layout_funcs

QUANTITY_CODE = {"velocity": 0, "position": 1, "angular_velocity": 2}
SHAPE_CODE = {"box": 0, "sphere": 1, "cylinder": 2}

_FUNCS: dict = {}
_KERNELS: dict = {}

_HEADER = '''"""Written by solver/animation_fields.py from an animation field's checked expressions (solver/field_expr.py)."""

import warp as wp


@wp.func
def field_value(t: wp.float64, dt: wp.float64, x: wp.float64, y: wp.float64, z: wp.float64, vx: wp.float64,
                vy: wp.float64, vz: wp.float64, valuex: wp.float64, valuey: wp.float64, valuez: wp.float64):
'''


def field_source(spec) -> str:
    """The module source of a field's value function: each component's expression, or its current value where empty."""
    parts = [field_expr.warp_source(tree) if tree is not None else f"value{c}" for tree, c in zip(spec.trees(), "xyz")]
    return _HEADER + f"    return wp.vec3d({parts[0]},\n                    {parts[1]},\n                    {parts[2]})\n"


def _folder() -> str:
    wp.init()
    base = wp.config.kernel_cache_dir or tempfile.gettempdir()
    path = os.path.join(base, "dfsph_animation_fields")
    os.makedirs(path, exist_ok=True)
    return path


def value_function(spec):
    """The field's `field_value` Warp function, from its module file (written once per source, atomically)."""
    src = field_source(spec)
    name = "dfsph_field_" + hashlib.sha256(src.encode()).hexdigest()[:20]
    if name in _FUNCS:
        return _FUNCS[name]
    path = os.path.join(_folder(), name + ".py")
    if not os.path.exists(path) or open(path, encoding="utf-8").read() != src:
        fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), suffix=".tmp")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(src)
        os.replace(tmp, path)
    module_spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[name] = module  # Warp finds a function's module by its name
    module_spec.loader.exec_module(module)
    _FUNCS[name] = module.field_value
    return module.field_value


def _kernel(dtype, layout: str, value):
    key = (dtype, layout, value)
    if key in _KERNELS:
        return _KERNELS[key]
    vec3 = wp.types.vector(3, dtype)
    xvec, vvec, L = make_layout_funcs(dtype, layout)
    pos, vel, with_pos, with_vel = L["pos"], L["vel"], L["with_pos"], L["with_vel"]
    F = wp.float64
    field_value = value  # the generated function, resolved by Warp from this closure

    @wp.kernel(module="unique")
    def animate(
        # In:
        centre: wp.vec3d,
        frame_t: wp.mat33d,  # world → the region's axes
        extent: wp.vec3d,  # box: half sizes; sphere: (radius, ·, ·); cylinder: (half height, radius, ·)
        shape: int,  # SHAPE_CODE
        quantity: int,  # QUANTITY_CODE
        lo: wp.vec3d,  # the grid's bounds: fluid outside has left the domain (compacted at the next sort)
        hi: wp.vec3d,
        t: F,
        dt: F,
        # State in:
        n_active: wp.array(dtype=wp.int32),
        pid: wp.array(dtype=wp.int32),
        # Out:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        omega: wp.array(dtype=vec3),  # by particle id (the micropolar model's; one unused slot without it)
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        p3 = pos(x[i])
        p = wp.vec3d(F(p3[0]), F(p3[1]), F(p3[2]))
        if p[0] < lo[0] or p[1] < lo[1] or p[2] < lo[2] or p[0] >= hi[0] or p[1] >= hi[1] or p[2] >= hi[2]:
            return
        q = frame_t @ (p - centre)
        inside = False
        if shape == 0:
            inside = wp.abs(q[0]) < extent[0] and wp.abs(q[1]) < extent[1] and wp.abs(q[2]) < extent[2]
        elif shape == 1:
            inside = wp.length(q) < extent[0]
        else:
            inside = wp.abs(q[0]) < extent[0] and q[1] * q[1] + q[2] * q[2] < extent[1] * extent[1]
        if not inside:
            return
        u3 = vel(v[i])
        u = wp.vec3d(F(u3[0]), F(u3[1]), F(u3[2]))
        k = pid[i]
        old = p
        if quantity == 0:
            old = u
        elif quantity == 2:
            w = omega[k]
            old = wp.vec3d(F(w[0]), F(w[1]), F(w[2]))
        r = field_value(t, dt, p[0], p[1], p[2], u[0], u[1], u[2], old[0], old[1], old[2])
        out = vec3(dtype(r[0]), dtype(r[1]), dtype(r[2]))
        if quantity == 0:
            v[i] = with_vel(v[i], out)
        elif quantity == 1:
            x[i] = with_pos(x[i], out)
        else:
            omega[k] = out

    _KERNELS[key] = animate
    return animate


class AnimationFields:
    """The fields of one run: their windows on the host, their kernels on the device."""

    def __init__(self, specs: list, model, layout: str, omega=None):
        self.specs, self.model = specs, model
        self.kernels = [_kernel(model.dtype, layout, value_function(s)) for s in specs]
        g = model.grid
        self.lo = wp.vec3d(*g.origin)
        self.hi = wp.vec3d(*(o + n * g.cell for o, n in zip(g.origin, g.dims)))
        self.omega = omega if omega is not None else wp.zeros(1, dtype=model.vec3, device=model.device)
        self.steps_applied = [0] * len(specs)

    @classmethod
    def of(cls, spec, model, solver):
        """The run's fields, or None for a scene without any (nothing is built)."""
        specs = list(getattr(spec.scene, "animation_fields", None) or [])
        if not specs:
            return None
        omega = None
        if any(s.quantity == "angular_velocity" for s in specs):
            micropolar = [t for t in solver.extra_forces if hasattr(t, "omega")]
            if not micropolar:
                k = next(i for i, s in enumerate(specs) if s.quantity == "angular_velocity")
                raise ConfigError(f"scene.animation_fields.{k}.quantity: angular_velocity needs the micropolar model "
                                  "(physics.vorticity > 0)")
            omega = micropolar[0].omega
        return cls(specs, model, spec.backend.layout, omega)

    @staticmethod
    def _region(s) -> tuple[np.ndarray, int]:
        if s.shape == "box":
            return 0.5 * np.asarray(s.size, dtype=np.float64), 0
        if s.shape == "sphere":
            return np.array([s.radius, 0.0, 0.0]), 1
        return np.array([0.5 * s.height, s.radius, 0.0]), 2

    def after_step(self, state, t: float, dt: float) -> None:
        """What SPlisHSPlasH's animation fields do at the end of the step that started at t and took dt."""
        dev = self.model.device
        for k, (s, kernel) in enumerate(zip(self.specs, self.kernels)):
            if not s.active(t):
                continue
            extent, shape = self._region(s)
            launch(kernel, state.capacity, dev, centre=wp.vec3d(*s.position), frame_t=wp.mat33d(*s.frame().T.ravel()),
                   extent=wp.vec3d(*extent), shape=shape, quantity=QUANTITY_CODE[s.quantity], lo=self.lo, hi=self.hi,
                   t=wp.float64(t), dt=wp.float64(dt), n_active=state.n_active, pid=state.pid, x=state.x, v=state.v,
                   omega=self.omega)
            self.steps_applied[k] += 1

    def summary(self) -> dict:
        return {"fields": [{"name": s.name, "quantity": s.quantity, "steps": n} for s, n in zip(self.specs, self.steps_applied)]}
