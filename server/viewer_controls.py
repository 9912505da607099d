"""GUI controls generated from the `SolverParams` pydantic model (the single source of truth).

Each field becomes a widget chosen from its type (float/int → number input with the model's
bounds, Literal → dropdown, bool → checkbox), labelled for a person (`LABELS`) and hinted with
its field name and description; the tuning knobs (`EXPERT`) sit in a folded "expert" folder. A
user's edit calls `on_change({name: value})`; values set from the server (a change made over REST,
a rejected edit put back) do not call it, so nothing loops.
"""

from __future__ import annotations

import typing

import annotated_types as at

from solver import SolverParams

# Fields shown, in this order (all live parameters; the model decides types, bounds and help).
FIELDS = tuple(SolverParams.model_fields)

# What the panel shows for each field: words and the unit (the field names are the API's, and
# viser's narrow label column breaks them mid-word). Every field has one (tests/test_viewer.py).
LABELS = {
    "dt": "Δt [s]",
    "density_threshold": "density threshold (fraction of ρ0)",
    "divergence_threshold": "divergence threshold (fraction of ρ0)",
    "min_density_iterations": "density iterations, min",
    "max_density_iterations": "density iterations, max",
    "min_divergence_iterations": "divergence iterations, min",
    "max_divergence_iterations": "divergence iterations, max",
    "density_relaxation": "density solver: relaxation ω",
    "divergence_relaxation": "divergence solver: relaxation ω",
    "warm_start": "warm start",
    "settle_warm_start": "warm start while settling",
    "warm_start_where": "warm-started particles",
    "warm_start_min_density": "warm start: min density (fraction of ρ0)",
    "filter_blend": "filter: weight of the newest κ",
    "filter_scale": "filter: fraction of the average used",
    "warm_start_clamp": "κ cap (× SPlisHSPlasH clamps)",
    "divergence_solver": "divergence solver",
    "adaptive_thresholds": "adaptive thresholds",
    "adaptive_speed": "adaptive thresholds' speed [m/s]",
    "adaptive_range": "adaptive thresholds' factor range",
    "adaptive_dt": "adaptive Δt",
    "cfl": "CFL number",
    "dt_min": "Δt min [s]",
}

# Fine-tuning of the warm start and of the adaptive modes: folded, so the everyday knobs stand out.
EXPERT = frozenset({"density_relaxation", "divergence_relaxation",
                    "settle_warm_start", "warm_start_where", "warm_start_min_density", "filter_blend", "filter_scale",
                    "warm_start_clamp", "adaptive_thresholds", "adaptive_speed", "adaptive_range", "cfl", "dt_min"})
EXPERT_FOLDER = "expert"


def label(name: str) -> str:
    return LABELS.get(name, name.replace("_", " "))  # a field added without a label still reads as words


def _bounds(field) -> tuple[float | None, float | None]:
    lo = hi = None
    for m in field.metadata:
        if isinstance(m, at.Ge):
            lo = m.ge
        elif isinstance(m, at.Gt):
            lo = m.gt
        elif isinstance(m, at.Le):
            hi = m.le
        elif isinstance(m, at.Lt):
            hi = m.lt
    return lo, hi


def _float_step(default: float) -> float:
    # viser rounds what is typed to the step's decimals (at most 7): thresholds like 1e-4
    # must stay editable down to 1e-7, larger values get a step two decades under them
    if default < 1.0:
        return 1e-7
    return 0.01


def add_param_controls(gui, params: SolverParams, on_change) -> dict:
    """Add one widget per live parameter, the expert ones in a folded folder; returns {field name: handle}."""
    handles = {name: _add_control(gui, name, params, on_change) for name in FIELDS if name not in EXPERT}
    with gui.add_folder(EXPERT_FOLDER, expand_by_default=False):
        handles.update({name: _add_control(gui, name, params, on_change) for name in FIELDS if name in EXPERT})
    return {name: handles[name] for name in FIELDS}  # in the model's order


def _add_control(gui, name: str, params: SolverParams, on_change):
    field = SolverParams.model_fields[name]
    value = getattr(params, name)
    text = label(name)
    hint = f"{name}: {field.description}"  # the field name, as the API, the CLI and scene files spell it
    ann = field.annotation
    if typing.get_origin(ann) is typing.Literal:
        h = gui.add_dropdown(text, options=tuple(typing.get_args(ann)), initial_value=value, hint=hint)
    elif ann is bool:
        h = gui.add_checkbox(text, initial_value=bool(value), hint=hint)
    elif ann is int:
        lo, hi = _bounds(field)
        h = gui.add_number(text, int(value), min=lo, max=hi, step=1, hint=hint)
    elif ann is float:
        lo, hi = _bounds(field)
        step = _float_step(float(field.default))
        # open bounds (gt/lt) become closed ones here: the model rejects the edge, and the edit is put back
        h = gui.add_number(text, float(value), min=lo, max=hi, step=step, hint=hint)
    else:  # a type the GUI can't edit: show it read-only rather than silently drop it
        return gui.add_text(text, initial_value=str(value), disabled=True, hint=hint)

    def _cb(event):
        if event.client is None:  # set by the server, not typed by a user
            return
        on_change({name: event.target.value})

    h.on_update(_cb)
    return h


def show_params(handles: dict, params: SolverParams) -> None:
    """Put the parameters in effect into the widgets (no callback fires)."""
    for name, h in handles.items():
        value = getattr(params, name)
        if isinstance(value, bool | int | float) and not isinstance(h.value, str):
            value = type(h.value)(value)
        elif isinstance(h.value, str):
            value = str(value)
        if h.value != value:
            h.value = value
