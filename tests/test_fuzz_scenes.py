"""Fuzzing the scene and mesh surfaces (issue 33): whatever a scene file or a request holds — odd numbers, tiny or
huge sizes, meshes with faces out of range, flat, inside out or crossing — the answer is an acceptance or a refusal
with a message (a 4xx; for the CLI a SolverError, which `dfsph` prints and exits 2 on), never a 5xx or a traceback,
and it comes in bounded time. Derandomised and bounded in examples, so it runs the same in a few seconds each time."""

from __future__ import annotations

import json
import time

import pytest
import yaml
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from server.app import create_app
from server.specs import build_spec
from solver.errors import SolverError

SECONDS_PER_INPUT = 10.0
FUZZ = settings(max_examples=25, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

number = st.one_of(st.sampled_from([0.0, -0.0, 1e-300, -1e-300, 1e-12, 0.05, 0.1, 0.3, 0.5, 1.0, 2.0, -1.0, 1e6, 1e300]),
                   st.floats(-3, 3, allow_nan=False))
positive = st.one_of(st.sampled_from([1e-300, 1e-9, 1e-3, 0.02, 0.05, 0.1, 0.25, 1.0, 1e9]), st.floats(0.01, 2.0))
vec = st.tuples(number, number, number).map(list)


def _box():
    return st.builds(lambda lo, d: {"type": "box", "lo": lo, "hi": [a + b for a, b in zip(lo, d)]}, vec,
                     st.tuples(number, number, number))


def _mesh():
    n = st.integers(1, 8)
    return n.flatmap(lambda k: st.builds(
        lambda v, f, scale, t: {"type": "mesh", "vertices": v, "faces": f, "scale": scale, "translate": t},
        st.lists(vec, min_size=k, max_size=k), st.lists(st.tuples(*[st.integers(-1, k)] * 3).map(list), min_size=1, max_size=12),
        positive, vec))


shape = st.one_of(_box(), _mesh(),
                  st.builds(lambda c, r: {"type": "sphere", "center": c, "radius": r}, vec, positive),
                  st.builds(lambda c, r, h, a: {"type": "cylinder", "center": c, "radius": r, "height": h, "axis": a},
                            vec, positive, positive, st.sampled_from(["x", "y", "z"])))
solid = st.builds(lambda s, off, k: {"name": f"s{k}", "shape": s} | ({} if off is None else {"shell_offset": off}),
                  shape, st.one_of(st.none(), st.sampled_from([-0.5, -0.2, 0.0, 0.3, 0.49])), st.integers(0, 3))
scene = st.builds(lambda d, tank, fluids, solids: {"kind": "custom", "spacing": d, "container": tank,
                                                   "fluids": [{"name": f"f{i}", "shape": f} for i, f in enumerate(fluids)],
                                                   "solids": solids},
                  positive, st.one_of(_box(), _mesh()), st.lists(st.one_of(_box(), _mesh()), min_size=1, max_size=2),
                  st.lists(solid, max_size=3))


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    with TestClient(create_app(tmp_path_factory.mktemp("fuzz") / "data", device="cpu", start_worker=False),
                    raise_server_exceptions=False) as c:
        yield c


@FUZZ
@given(scene=scene)
def test_any_scene_posted_is_accepted_or_refused_with_a_message(client, scene):
    t = time.perf_counter()
    r = client.post("/jobs/estimate", json={"scene": scene, "steps": 10})
    assert time.perf_counter() - t < SECONDS_PER_INPUT
    assert r.status_code in (200, 413, 422), r.text
    if r.status_code != 200:
        assert isinstance(r.json()["detail"], str) and r.json()["detail"]


@FUZZ
@given(scene=scene, as_yaml=st.booleans())
def test_any_scene_file_is_accepted_or_refused_with_a_message(tmp_path_factory, scene, as_yaml):
    path = tmp_path_factory.mktemp("scene") / ("scene.yaml" if as_yaml else "scene.json")
    path.write_text(yaml.safe_dump(scene) if as_yaml else json.dumps(scene))
    t = time.perf_counter()
    try:
        build_spec(str(path), steps=10)
    except SolverError as e:  # the CLI's exit 2, with this message
        assert str(e)
    except ValidationError:
        pytest.fail("a scene file's validation error must reach the CLI as a SolverError (exit 2)")
    assert time.perf_counter() - t < SECONDS_PER_INPUT
