"""No input gives a 5xx: a bounded schemathesis run over the OpenAPI schema, through the ASGI app.

The worker runs, but the server refuses jobs over 300 particles or 30 steps, so whatever the
generator queues is tiny (the real work here is the routes' validation and error handling).
"""

from __future__ import annotations

import tempfile

import schemathesis

# Imported here, at a shallow stack: schemathesis loads it lazily deep inside test collection, where
# pytest's assertion rewriting of the (plugin) module hit CPython 3.11's "AST constructor recursion
# depth mismatch" on one of six fresh CI installs (the module is parsed only when no .pyc exists yet).
import schemathesis.specs.openapi.coverage._operation  # noqa: F401
from hypothesis import HealthCheck, settings

from server.app import create_app

_data = tempfile.mkdtemp(prefix="dfsph-schema-")
app = create_app(_data, device="cpu", max_particles=300, max_steps=30, max_sweep_jobs=4)

# a few jobs so that the id-taking routes meet existing ones too
for _ in range(3):
    app.state.manager.submit(
        __import__("solver").JobSpec.model_validate({"scene": {"kind": "hydrostatic", "spacing": 0.1, "box": [0.5, 1, 0.5],
                                                               "fluid_height": 0.5}, "steps": 10}), snapshot_interval=5)

schema = schemathesis.openapi.from_asgi("/openapi.json", app)


@schema.parametrize()
@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_no_server_error(case):
    response = case.call()
    assert response.status_code < 500, f"{case.method} {case.formatted_path} {case.body!r} -> {response.status_code} {response.text}"
