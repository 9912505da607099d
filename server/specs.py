"""Building a `JobSpec` from a scene name and dotted `name=value` overrides (CLI and tests)."""

from __future__ import annotations

import json

from pydantic import ValidationError

from solver.config import PRESETS, SCENE_MODELS, JobSpec
from solver.errors import ConfigError


def parse_value(text: str):
    """JSON where it parses (numbers, booleans, lists), the plain string otherwise."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def set_dotted(target: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    if not all(keys):
        raise ConfigError(f"bad parameter name {dotted!r}")
    node = target
    for k in keys[:-1]:
        node = node.setdefault(k, {})
        if not isinstance(node, dict):
            raise ConfigError(f"{dotted!r}: {k!r} is not a group of settings")
    node[keys[-1]] = value


def validation_message(err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"] if not (isinstance(p, str) and p in SCENE_MODELS))
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown parameter"
        parts.append(f"{loc}: {msg}" if loc else msg)
    return "; ".join(parts)


def build_spec(scene: str, sets: list[str] = (), steps: int | None = None, time: float | None = None) -> JobSpec:
    if scene not in PRESETS:
        raise ConfigError(f"unknown scene {scene!r}; known: {', '.join(PRESETS)}")
    data: dict = {"scene": dict(PRESETS[scene])}
    for item in sets:
        if "=" not in item:
            raise ConfigError(f"--set expects name=value, got {item!r}")
        name, text = item.split("=", 1)
        set_dotted(data, name.strip(), parse_value(text.strip()))
    if steps is not None:
        data["steps"] = steps
    if time is not None:
        data["time"] = time
    try:
        return JobSpec.model_validate(data)
    except ValidationError as e:
        raise ConfigError(validation_message(e)) from None
