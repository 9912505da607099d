"""GUI controls generated from the `SolverParams` pydantic model (the single source of truth).

Each field becomes a widget chosen from its type (float/int → number input with the model's
bounds, Literal → dropdown, bool → checkbox), labelled with its name and hinted with its
description. A user's edit calls `on_change({name: value})`; values set from the server (a
change made over REST, a rejected edit put back) do not call it, so nothing loops.
"""

from __future__ import annotations

import typing

import annotated_types as at

from solver import SolverParams

# Fields shown, in this order (all live parameters; the model decides types, bounds and help).
FIELDS = tuple(SolverParams.model_fields)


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
    """Add one widget per live parameter; returns {field name: handle}."""
    handles = {}
    for name in FIELDS:
        field = SolverParams.model_fields[name]
        value = getattr(params, name)
        hint = field.description
        ann = field.annotation
        if typing.get_origin(ann) is typing.Literal:
            h = gui.add_dropdown(name, options=tuple(typing.get_args(ann)), initial_value=value, hint=hint)
        elif ann is bool:
            h = gui.add_checkbox(name, initial_value=bool(value), hint=hint)
        elif ann is int:
            lo, hi = _bounds(field)
            h = gui.add_number(name, int(value), min=lo, max=hi, step=1, hint=hint)
        elif ann is float:
            lo, hi = _bounds(field)
            step = _float_step(float(field.default))
            # open bounds (gt/lt) become closed ones here: the model rejects the edge, and the edit is put back
            h = gui.add_number(name, float(value), min=lo, max=hi, step=step, hint=hint)
        else:  # a type the GUI can't edit: show it read-only rather than silently drop it
            h = gui.add_text(name, initial_value=str(value), disabled=True, hint=hint)
            handles[name] = h
            continue

        def _cb(event, name=name):
            if event.client is None:  # set by the server, not typed by a user
                return
            on_change({name: event.target.value})

        h.on_update(_cb)
        handles[name] = h
    return handles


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
