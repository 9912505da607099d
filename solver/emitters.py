"""Emitters at run time: reserved particle slots activated layer by layer, between steps (SPlisHSPlasH 2.19's
`EmitterSystem::step`, which runs after a step's integration).

A scene with emitters gets `Emitters.slots(spec)` extra slots after its fluid (`State` holds them beyond `n_active`);
after each step `after_step` (host: the schedule; device: three small kernels) moves the particles in front of each
emitter on at its speed, writes a due layer into free slots and, with `emitter_recycle`, takes out the fluid that left
the box. A scene without emitters builds none of this (`Emitters.of` is None): no kernel, no launch.
"""


import math

import numpy as np
import warp as wp

from .emitter_spec import CLEAR_AHEAD, EmitterSpec
from .launch import launch
from .neighbors import make_layout_funcs

# the speed SPlisHSPlasH clears an emitter's space with before it starts: radius·10/0.25 s = 20 d/s (Emitter.cpp)
CLEAR_SPEED_SPACINGS = 20.0

_KERNELS: dict = {}


def _kernels(dtype, layout: str):
    key = (dtype, layout)
    if key in _KERNELS:
        return _KERNELS[key]
    vec3 = wp.types.vector(3, dtype)
    xvec, vvec, L = make_layout_funcs(dtype, layout)
    pos, with_pos, with_vel = L["pos"], L["with_pos"], L["with_vel"]

    @wp.kernel(module="unique")
    def emit_layer(
        # In:
        points: wp.array(dtype=vec3),
        velocity: vec3,
        x_template: xvec,  # a new particle's x with its .w (the mass with vec4, κ/ρ = 0 with vec4_kappa)
        first_slot: int,
        first_id: int,
        id_span: int,  # ids run first_id, … modulo id_span, above id_base
        id_base: int,
        # Out:
        x: wp.array(dtype=xvec),
        v: wp.array(dtype=vvec),
        ks: wp.array(dtype=dtype),
        kvs: wp.array(dtype=dtype),
        pid: wp.array(dtype=wp.int32),
    ):
        j = wp.tid()
        i = first_slot + j
        x[i] = with_pos(x_template, points[j])
        v[i] = with_vel(v[i], velocity)
        ks[i] = dtype(0.0)
        kvs[i] = dtype(0.0)
        pid[i] = id_base + (first_id + j) % id_span

    @wp.kernel(module="unique")
    def clear_ahead(
        # In:
        centre: vec3,
        ax0: vec3,  # the emitter's direction
        ax1: vec3,  # its height axis
        ax2: vec3,  # its width axis
        half: vec3,  # half sizes along them
        cylinder: int,
        velocity: vec3,
        # State in:
        x: wp.array(dtype=xvec),
        n_active: wp.array(dtype=wp.int32),
        # Out:
        v: wp.array(dtype=vvec),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        p = pos(x[i]) - centre
        a = wp.dot(p, ax0)
        b = wp.dot(p, ax1)
        c = wp.dot(p, ax2)
        inside = wp.abs(a) < half[0]
        if cylinder != 0:
            inside = inside and b * b + c * c < half[1] * half[1]
        else:
            inside = inside and wp.abs(b) < half[1] and wp.abs(c) < half[2]
        if inside:
            v[i] = with_vel(v[i], velocity)

    @wp.kernel(module="unique")
    def recycle(
        # In:
        lo: vec3,
        hi: vec3,
        far: vec3,  # outside the grid: the particle is lost, its slot compacted away at the next sort
        # State in:
        n_active: wp.array(dtype=wp.int32),
        # Out:
        x: wp.array(dtype=xvec),
    ):
        i = wp.tid()
        if i >= n_active[0]:
            return
        p = pos(x[i])
        if p[0] < lo[0] or p[1] < lo[1] or p[2] < lo[2] or p[0] > hi[0] or p[1] > hi[1] or p[2] > hi[2]:
            x[i] = with_pos(x[i], far)

    _KERNELS[key] = out = {"emit_layer": emit_layer, "clear_ahead": clear_ahead, "recycle": recycle}
    return out


def run_length(spec) -> float | None:
    """The run's simulated time [s] at most: `time`, or `steps` × Δt (an adaptive Δt never exceeds `params.dt`)."""
    if spec.time is not None:
        return float(spec.time)
    if spec.steps is not None:
        return float(spec.steps) * float(spec.params.dt)
    return None


def emitters_of(scene) -> list[EmitterSpec]:
    return list(getattr(scene, "emitters", None) or [])


def needed(scene, t_end: float | None) -> int:
    """Particles the scene's emitters emit until `t_end` (None: their own end; an emitter without one then counts as
    unbounded, math.inf)."""
    d, n = float(scene.spacing), 0
    for e in emitters_of(scene):
        stop = e.end if t_end is None else (t_end if e.end is None else min(t_end, e.end))
        if stop is None:
            return math.inf
        n += e.per_layer(d) * e.layers_until(stop, d)
    return n


def slots(spec) -> int:
    """Particle slots a run reserves for its emitters: what they emit until the run's end, at most `emitter_slots`."""
    scene = spec.scene
    if not emitters_of(scene):
        return 0
    n = needed(scene, run_length(spec))
    cap = getattr(scene, "emitter_slots", None)
    if cap is not None:
        n = min(n, int(cap))
    if n == math.inf:
        raise ValueError("scene.emitter_slots: the run has no length and an emitter no end: give emitter_slots")
    return int(n)


class Emitters:
    """The emitters of one run: their schedule on the host, their kernels on the device."""

    def __init__(self, specs: list[EmitterSpec], spacing: float, model, layout: str, first_id: int, n_slots: int,
                 recycle_box=None, far=None, restored: dict | None = None):
        self.specs, self.d, self.model = specs, float(spacing), model
        self.k, self.layout = _kernels(model.dtype, layout), layout
        self.first_id, self.n_slots = int(first_id), int(n_slots)
        self.recycle_box, self.far = recycle_box, far
        self._vec = wp.types.vector(3, model.dtype)
        self.offsets = [e.layer_offsets(self.d) for e in specs]
        names = getattr(model, "phase_names", ["fluid"])
        self.phase = [0 if e.phase is None else names.index(e.phase, 1) for e in specs]  # each one's phase index
        self.next = [float(e.start) for e in specs]  # the next layer's time [s]
        self.emitted = [0] * len(specs)
        self.not_emitted = 0  # particles of due layers that found no free slot
        self.full_at: float | None = None  # the first time a layer found too few
        if restored:
            self.next = [float(v) for v in restored["next"]]
            self.emitted = [int(v) for v in restored["emitted"]]
            self.not_emitted = int(restored.get("not_emitted", 0))
            self.full_at = restored.get("full_at")

    @classmethod
    def of(cls, spec, model, state, first_id: int, n_slots: int, restored: dict | None = None):
        """The run's emitters, or None for a scene without any (nothing is built)."""
        scene = spec.scene
        specs = emitters_of(scene)
        if not specs:
            return None
        g = model.grid
        far = tuple(o - 8.0 * g.cell for o in g.origin)
        box = getattr(scene, "emitter_recycle", None)
        return cls(specs, scene.spacing, model, spec.backend.layout, first_id, n_slots,
                   (box.lo, box.hi) if box is not None else None, far, restored)

    @property
    def total(self) -> int:
        return int(sum(self.emitted))

    def still_to_come(self, t: float) -> bool:
        """Will an emitter emit after time t?"""
        return any(e.end is None or n <= e.end for e, n in zip(self.specs, self.next))

    def after_step(self, state, t: float, dt: float) -> int:
        """What SPlisHSPlasH's emitter system does at the end of the step that started at t and took dt: the recycle box,
        then per emitter its space cleared and a due layer emitted. Returns the particles emitted."""
        dev, V = self.model.device, self._vec
        n = state.capacity
        if self.recycle_box is not None:
            launch(self.k["recycle"], n, dev, lo=V(*self.recycle_box[0]), hi=V(*self.recycle_box[1]), far=V(*self.far),
                   n_active=state.n_active, x=state.x)
        new_total = 0
        active = None
        for k, e in enumerate(self.specs):
            end = math.inf if e.end is None else e.end
            if not (e.start - CLEAR_AHEAD <= t <= end):
                continue
            R = e.frame()
            speed = e.speed if t >= e.start else CLEAR_SPEED_SPACINGS * self.d
            u = speed * R[:, 0]
            centre, half = e.region(self.d, self.model.h)
            launch(self.k["clear_ahead"], n, dev, centre=V(*centre), ax0=V(*R[:, 0]), ax1=V(*R[:, 1]), ax2=V(*R[:, 2]),
                   half=V(*half), cylinder=int(e.shape == "circle"), velocity=V(*u), x=state.x, n_active=state.n_active, v=state.v)
            if t < self.next[k]:
                continue
            # SPlisHSPlasH puts the layer at position + (t − next + Δt)·u and holds it there during the next step; here
            # the next step moves it by Δt·u, so it starts Δt·u behind that and is where SPlisHSPlasH's is after the step
            points = np.asarray(e.position) + self.offsets[k] + (t - self.next[k]) * u
            self.next[k] += self.d / e.speed
            if active is None:
                active = state.n_active.numpy()
            free = n - int(active[0])
            m = min(len(points), free)
            if m < len(points):
                self.not_emitted += len(points) - m
                if self.full_at is None:
                    self.full_at = t
            if m == 0:
                continue
            pts = wp.array(points[:m], dtype=V, device=dev)
            launch(self.k["emit_layer"], m, dev, points=pts, velocity=V(*(e.speed * R[:, 0])), x_template=self._template(state),
                   first_slot=int(active[0]), first_id=self.total, id_span=max(1, self.n_slots), id_base=self.first_id,
                   x=state.x, v=state.v, ks=state.ks, kvs=state.kvs, pid=state.pid)
            if state.phase is not None:  # the emitter's fluid (its phase; physics.phases)
                state.phase[int(active[0]):int(active[0]) + m].fill_(self.phase[k])
            active[0] += m
            active[1] += m
            self.emitted[k] += m
            new_total += m
        if new_total:
            state.n_active.assign(active)
        return new_total

    def _template(self, state):
        if self.layout == "vec3":
            return state.xvec(0.0, 0.0, 0.0)
        return state.xvec(0.0, 0.0, 0.0, self.model.mass if self.layout == "vec4" else 0.0)  # x.w: the mass, or κ/ρ

    def state(self) -> dict:
        """What a checkpoint keeps of the schedule."""
        return {"next": list(self.next), "emitted": list(self.emitted), "not_emitted": self.not_emitted, "full_at": self.full_at}

    def summary(self) -> dict:
        out = {"slots": self.n_slots, "emitted": self.total, "not_emitted": self.not_emitted,
               "emitters": [{"name": e.name, "emitted": n, "per_layer": len(o)} for e, n, o in zip(self.specs, self.emitted, self.offsets)]}
        if self.not_emitted:
            out["warning"] = (f"scene.emitter_slots: every one of the {self.n_slots:,} slots was in use from t = {self.full_at:.4g} s: "
                              f"{self.not_emitted:,} particles of due layers were not emitted (more slots: scene.emitter_slots)")
        return out
