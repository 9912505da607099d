"""Building a `JobSpec` from a scene name and dotted `name=value` overrides (CLI and tests)."""

from __future__ import annotations

import json
from pathlib import Path

from pydantic import ValidationError

from solver.config import PRESETS, SCENE_MODELS, JobSpec
from solver.errors import ConfigError
from solver.scene_file import SHAPE_TYPES, read_scene_file
from solver.splishsplash import is_splishsplash, job_with_translated_scene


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


def error_location(loc: tuple) -> str:
    """A validation error's place in the body as dotted keys (`scene.solids.0.shape.path`), without the tags pydantic
    adds for a tagged union (the scene's kind, a shape's type), which are not keys of the body."""
    keys: list = []
    for p in loc:
        tag = isinstance(p, str) and (p in SCENE_MODELS or (p in SHAPE_TYPES and keys and keys[-1] in ("shape", "container")))
        if not tag:
            keys.append(p)
    return ".".join(map(str, keys))


def validation_message(err: ValidationError) -> str:
    parts = []
    for e in err.errors():
        loc = error_location(e["loc"])
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown parameter"
        parts.append(f"{loc}: {msg}" if loc else msg)
    return "; ".join(parts)


SCENE_FILE_SUFFIXES = (".yaml", ".yml", ".json")


def job_data_from_file(path: str) -> dict:
    """A scene file's data as a job: a file holding a whole job (with `scene`) as it is, else {"scene": the file}.
    A SPlisHSPlasH scene stays as it is (translated by `build_spec`, after the --set overrides)."""
    data = read_scene_file(path)
    if "scene" not in data:
        data = {"scene": data}
    if isinstance(data["scene"], dict) and not is_splishsplash(data["scene"]):
        data["scene"].setdefault("kind", "custom")
    return data


def build_spec(scene: str, sets: list[str] = (), steps: int | None = None, time: float | None = None) -> JobSpec:
    """`scene`: a preset's name, or a scene file (JSON or YAML: a scene description, or a job with one, or a
    SPlisHSPlasH scene, docs/splishsplash.md)."""
    if scene.lower().endswith(SCENE_FILE_SUFFIXES):
        data = job_data_from_file(scene)
    elif scene in PRESETS:
        data = {"scene": dict(PRESETS[scene])}
    else:
        raise ConfigError(f"unknown scene {scene!r}; known: {', '.join(PRESETS)}, or a .yaml/.json scene file")
    for item in sets:
        if "=" not in item:
            raise ConfigError(f"--set expects name=value, got {item!r}")
        name, text = item.split("=", 1)
        set_dotted(data, name.strip(), parse_value(text.strip()))
    if steps is not None:
        data["steps"] = steps
    if time is not None:
        data["time"] = time
    if is_splishsplash(data.get("scene")):  # its model paths relative to the file's folder
        file = Path(scene).resolve()
        try:
            data = job_with_translated_scene(data, str(file.parent), str(file))
        except ValueError as e:
            raise ConfigError(f"{scene}: {e}") from None
    try:
        return JobSpec.model_validate(data)
    except ValidationError as e:
        raise ConfigError(validation_message(e)) from None
