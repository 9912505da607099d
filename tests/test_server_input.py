"""Bad input as a careless user or an attacker sends it: always a 4xx with a short detail, never a 5xx or a hang;
and a bug, should one remain, answers a JSON 500 without dropping the connection."""

from __future__ import annotations

import http.client
import json
import threading

import pytest
import uvicorn
from fastapi.testclient import TestClient

from server.app import create_app
from tests.server_util import TINY, tiny, wait_for

SCENE = json.dumps(TINY["scene"])


@pytest.fixture
def client(tmp_path):
    app = create_app(tmp_path / "data", device="cpu", start_worker=False)
    with TestClient(app) as c:  # raises any exception that reaches the ASGI server: a 5xx fails the test there
        yield c


@pytest.mark.parametrize("method, path, text", [
    ("post", "/jobs", "[" * 100_000 + "]" * 100_000),  # nesting deeper than any parser's stack
    ("post", "/jobs", '{"scene": {"kind": "' + "x" * 500_000 + '"}}'),  # echoed back in the error message whole
    ("post", "/jobs", '{"' + "k" * 500_000 + '": 1, "scene": ' + SCENE + "}"),
    ("post", "/jobs", f'{{"scene": {SCENE}, "steps": 1{"0" * 4000}}}'),  # an integer of 4000 digits
    ("post", "/jobs", f'{{"scene": {SCENE}, "params": {{"dt": 1{"0" * 400}}}}}'),  # an integer no double holds
    ("post", "/jobs", f'{{"scene": {SCENE}, "steps": -1}}'),
    ("post", "/jobs", f'{{"scene": {SCENE}, "steps": "ten"}}'),
    ("post", "/jobs", f'{{"scene": {SCENE}, "steps": 9223372036854775808}}'),
    ("post", "/jobs", f'{{"scene": {SCENE}, "snapshot_interval": 1e30}}'),
    ("post", "/jobs", '{"scene": {"kind": "hydrostatic", "spacing": 1e-300}}'),  # 10^900 particles
    ("post", "/jobs", '{"scene": {"kind": "dam_break", "box": [1e300, 1e300, 1e300], "fluid": [1e300, 1e300, 1e300]}}'),
    ("post", "/jobs", '{"scene": "h\u00e9llo \U0001f600", "steps": 5}'),
    ("post", "/jobs", '"just a string"'),
    ("post", "/jobs", "null"),
    ("post", "/experiments", '{"base": {"scene": ' + SCENE + '}, "sweep": {"params.dt": [' + "[" * 900 + "]" * 900 + "]}}"),
    ("post", "/experiments", '{"base": {"scene": ' + SCENE + '}, "sweep": {"scene.spacing": [1e-300]}}'),
    ("post", "/experiments", '{"base": {"scene": ' + SCENE + '}, "repeats": 1e300}'),
    ("patch", "/jobs/1/params", '{"dt": [[[[[]]]]]}'),
    ("patch", "/jobs/9223372036854775807/params", '{"dt": 0.001}'),
    ("post", "/jobs/-1/pause", ""),
    ("delete", "/jobs/99999999999999999999999999", ""),
    ("get", "/jobs/%F0%9F%98%80", ""),
    ("get", "/jobs?offset=99999999999999999999999&limit=-5", ""),
    ("get", "/jobs/1/series?from_step=1e400", ""),
    ("get", "/jobs/1/export?format=../../etc/passwd", ""),
    ("get", "/experiments/0?format=md", ""),
])
def test_hostile_input_gets_a_4xx_with_a_short_detail(client, method, path, text):
    client.post("/jobs", json=tiny(5))  # job 1 exists (the worker is off: it stays queued)
    r = client.request(method.upper(), path, content=text or None, headers={"content-type": "application/json"} if text else {})
    assert 400 <= r.status_code < 500, (path, text[:80], r.status_code, r.text[:300])
    detail = r.json()["detail"]
    assert detail and len(json.dumps(detail)) < 8000, len(json.dumps(detail))  # not the input echoed back


@pytest.mark.parametrize("method, path, text, detail", [
    ("post", "/jobs", '{"scene": {"kind": "hydrostatic", "spacing": 0.1}, "steps": 5 "x": 1}',
     "body: invalid JSON at line 1, column 63: Expecting ',' delimiter"),
    ("post", "/jobs", '{\n  "scene": {"kind": "hydrostatic"},\n  "steps": 5,\n}',
     "body: invalid JSON at line 4, column 1: Expecting property name enclosed in double quotes"),
    ("patch", "/jobs/1/params", "{'dt': 0.001}", "body: invalid JSON at line 1, column 2: Expecting property name enclosed in double quotes"),
    ("post", "/experiments", "nul", "body: invalid JSON at line 1, column 1: Expecting value"),
])
def test_malformed_json_says_where_and_what_was_expected(client, method, path, text, detail):
    r = client.request(method.upper(), path, content=text, headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json() == {"detail": detail}, r.text


def test_a_bug_answers_500_with_a_detail_and_the_connection_stays_open(tmp_path):
    """The last resort: a route that raises answers a JSON 500 instead of the exception reaching uvicorn, which
    closes the client's keep-alive connection; the causes found so far are fixed in validation (the tests above)."""
    app = create_app(tmp_path / "data", device="cpu", start_worker=False)

    def broken(*args, **kwargs):
        raise RuntimeError("a bug")

    app.state.store.list_jobs = broken
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="critical", lifespan="off"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        wait_for(lambda: server.started, bool, timeout=30)
        port = server.servers[0].sockets[0].getsockname()[1]
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        conn.request("GET", "/jobs")
        r = conn.getresponse()
        assert r.status == 500 and "RuntimeError" in json.loads(r.read())["detail"]
        sock = conn.sock
        for body in ('{"time": 1e308, "scene": ' + SCENE + "}", '{"time": Infinity, "scene": ' + SCENE + "}"):
            conn.request("POST", "/jobs", body=body, headers={"content-type": "application/json"})
            r = conn.getresponse()
            assert r.status in (413, 422), r.read()
            r.read()
        conn.request("GET", "/health")
        assert conn.getresponse().status == 200
        assert conn.sock is sock  # the same connection served every request
    finally:
        server.should_exit = True
        thread.join(10)
