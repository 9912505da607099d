"""SPlisHSPlasH's `AnimationFields` as the lab's `scene.animation_fields` (solver/field_spec.py).

Read as SPlisHSPlasH 2.19 reads them (SceneLoader, AnimationFieldParameterObject; SimulatorBase::createAnimationFields):
`particleField`, `expression_x/y/z` (tinyexpr; empty: that component untouched), `shapeType` 0 box, 1 sphere,
2 cylinder, `translation`, `rotationAxis` (normalised) and `rotationAngle`, `scale` (a box's edge lengths; a sphere's
radius in x; a cylinder's height in x and radius in y), `startTime` (0), `endTime` (none).
"""

from __future__ import annotations

from ..field_expr import ExpressionError, parse
from . import reader as r

SHAPES = {0: "box", 1: "sphere", 2: "cylinder"}
# SPlisHSPlasH's particle field names (FluidModel's fields and the micropolar model's) and the lab's quantities
QUANTITIES = {"velocity": "velocity", "position": "position", "angular velocity": "angular_velocity"}


def animation_fields(data: dict, micropolar: bool, refused: list[str], warnings: list[str]) -> list[dict]:
    """The lab's fields of the file's `AnimationFields`; what cannot be honoured goes to `refused`, naming its key."""
    items = data.get("AnimationFields") or []
    if not isinstance(items, list) or not all(isinstance(x, dict) for x in items):
        refused.append("AnimationFields: expected a list of mappings")
        return []
    out = []
    for i, f in enumerate(items):
        where = f"AnimationFields.{i}"
        name = f.get("particleField", "")
        quantity = QUANTITIES.get(name)
        if quantity is None:
            refused.append(f"{where}.particleField: {name!r} is not supported (the lab animates "
                           f"{', '.join(repr(k) for k in QUANTITIES)})")
            continue
        if quantity == "angular_velocity" and not micropolar:
            # SPlisHSPlasH looks the field up in the fluid's model and skips the field where no model defines it
            warnings.append(f"{where}.particleField: 'angular velocity' exists only with the micropolar model "
                            "(vorticityMethod 1): left out, as SPlisHSPlasH finds no such field and skips it")
            continue
        try:
            kind = int(r._number(f.get("shapeType", 0), f"{where}.shapeType"))
            if kind not in SHAPES:
                raise ValueError(f"{where}.shapeType: {kind}: animation fields are 0 (box), 1 (sphere) or 2 (cylinder)")
            scale = r._vec(f.get("scale"), (1, 1, 1), f"{where}.scale")
            spec = {"name": f"field{i}", "quantity": quantity, "shape": SHAPES[kind],
                    "position": r._vec(f.get("translation"), (0, 0, 0), f"{where}.translation").tolist(),
                    "axis": r._vec(f.get("rotationAxis"), (1, 0, 0), f"{where}.rotationAxis").tolist(),
                    "angle": r._number(f.get("rotationAngle", 0.0), f"{where}.rotationAngle"),
                    "start": r._number(f.get("startTime", 0.0), f"{where}.startTime")}
            if f.get("endTime") is not None:
                spec["end"] = r._number(f["endTime"], f"{where}.endTime")
        except ValueError as err:
            refused.append(str(err))
            continue
        if kind == 0:
            spec["size"] = scale.tolist()
        elif kind == 1:
            spec["radius"] = float(scale[0])
        else:
            spec["height"], spec["radius"] = float(scale[0]), float(scale[1])
        bad = [k for k in ("size", "radius", "height") if k in spec and min(spec[k] if k == "size" else [spec[k]]) <= 0]
        if bad:
            refused.append(f"{where}.scale: {scale.tolist()} gives a region of no volume")
            continue
        ok = True
        for c in "xyz":
            text = f.get(f"expression_{c}", "")
            if not isinstance(text, str):
                refused.append(f"{where}.expression_{c}: expected a string, got {text!r}")
                ok = False
                continue
            if text.strip():
                try:
                    parse(text)
                except ExpressionError as err:
                    refused.append(f"{where}.expression_{c}: {text!r}: {err}")
                    ok = False
                    continue
            spec[f"expression_{c}"] = text
        if not ok:
            continue
        if not any(spec[f"expression_{c}"].strip() for c in "xyz"):
            warnings.append(f"{where}: no expression: left out (it sets nothing)")
            continue
        if spec.get("end") is not None and spec["end"] < spec["start"]:
            warnings.append(f"{where}: endTime before startTime: left out (it acts at no step)")
            continue
        out.append(spec)
    return out
