"""SPlisHSPlasH scene files run as they are: read (`reader`) and mapped onto the lab's job (`translate`).

`dfsph run Scene.json`, `POST /jobs` (`"scene": {the file's JSON}`) and experiments take them; docs/splishsplash.md.
"""

from .translate import Refused, is_splishsplash, translate

__all__ = ["Refused", "is_splishsplash", "translate", "job_with_translated_scene"]


def job_with_translated_scene(data: dict, base: str | None = None, file: str | None = None) -> dict:
    """A job whose `scene` is a SPlisHSPlasH scene, translated: the job's own physics, params and length win over the
    file's, setting by setting. Any other job is returned as it is."""
    if not isinstance(data, dict):
        return data
    if is_splishsplash(data):  # the whole body is the file
        data = {"scene": data}
    scene = data.get("scene")
    if not is_splishsplash(scene):
        return data
    job = translate(scene, base, file)
    out = {k: v for k, v in data.items() if k != "scene"}
    out["scene"] = job["scene"]
    for group in ("physics", "params"):
        out[group] = {**job[group], **(out.get(group) or {})}
    if "time" in job and out.get("time") is None and out.get("steps") is None:
        out["time"] = job["time"]
    return out
