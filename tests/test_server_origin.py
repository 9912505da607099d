"""Cross-site requests: a state-changing request a browser sends from another origin is refused with a 403, on
every bind and with or without a token; curl (no Origin) and the dashboard (same origin) keep working.

On today's main a cross-origin `POST /jobs/1/pause` with no body, from any web page the user opens, paused the job.
"""

from __future__ import annotations

import functools
import http.server
import threading

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from tests.server_util import tiny

EVIL = "http://evil.example"
BODY = {"density_threshold": 1e-5}


def app_client(tmp_path, **kw):
    return TestClient(create_app(tmp_path / "data", device="cpu", start_worker=False, **kw))


def status(c, jid: int) -> str:
    return c.get(f"/jobs/{jid}").json()["status"]


@pytest.mark.parametrize("headers", [
    {"Origin": EVIL},
    {"Origin": EVIL, "Sec-Fetch-Site": "cross-site"},
    {"Sec-Fetch-Site": "cross-site"},  # no Origin, but a browser says it comes from another site
    {"Origin": "null"},  # a sandboxed frame, a file:// page
    {"Origin": "http://testserver:8080"},  # another port of this host (the viewer's, or anyone's): not this server
    {"Origin": "http://testserver", "Sec-Fetch-Site": "same-site"},  # a sibling subdomain could forge nothing else
])
def test_state_changing_requests_from_other_origins_are_refused(tmp_path, headers):
    with app_client(tmp_path) as c:
        jid = c.post("/jobs", json=tiny(5)).json()["id"]
        for method, path, kw in (("post", f"/jobs/{jid}/pause", {}), ("post", f"/jobs/{jid}/resume", {}),
                                 ("delete", f"/jobs/{jid}", {}), ("patch", f"/jobs/{jid}/params", {"json": BODY}),
                                 ("post", "/jobs", {"json": tiny(5)}),
                                 ("post", "/experiments", {"json": {"base": tiny(5)}}),
                                 ("put", "/jobs/1", {})):
            r = c.request(method.upper(), path, headers=headers, **kw)
            assert r.status_code == 403 and "cross-origin" in r.json()["detail"], (method, path, r.text)
        assert status(c, jid) == "queued" and len(c.get("/jobs").json()) == 1
        assert c.get(f"/jobs/{jid}/params/changes").json() == []
        # reading is not changed: GET answers whatever the origin (the browser's CORS rules keep the answer from the page)
        assert c.get(f"/jobs/{jid}", headers=headers).status_code == 200


def test_curl_and_same_origin_pages_still_change_state(tmp_path):
    with app_client(tmp_path) as c:
        jid = c.post("/jobs", json=tiny(5)).json()["id"]  # no Origin: curl, scripts
        same = {"Origin": "http://testserver", "Sec-Fetch-Site": "same-origin"}  # the dashboard
        assert c.post(f"/jobs/{jid}/pause", headers=same).json()["status"] == "paused"
        assert c.post(f"/jobs/{jid}/resume", headers={"Origin": "http://testserver"}).json()["status"] == "queued"
        assert c.post(f"/jobs/{jid}/pause", headers={"Sec-Fetch-Site": "none"}).status_code == 200  # typed by the user


def test_the_token_does_not_let_another_origin_in(tmp_path):
    """A token stored in a page of another origin is still that origin's page: refused whatever it carries."""
    with app_client(tmp_path, token="s3cret") as c:
        auth = {"Authorization": "Bearer s3cret"}
        jid = c.post("/jobs", json=tiny(5), headers=auth).json()["id"]
        assert c.post(f"/jobs/{jid}/pause", headers=auth | {"Origin": EVIL}).status_code == 403
        assert c.post(f"/jobs/{jid}/pause", headers=auth | {"Origin": "http://testserver"}).status_code == 200


def test_an_allowed_origin_may_change_state(tmp_path):
    with app_client(tmp_path, allowed_origins=("http://127.0.0.1:3000/",)) as c:
        jid = c.post("/jobs", json=tiny(5)).json()["id"]
        headers = {"Origin": "http://127.0.0.1:3000", "Sec-Fetch-Site": "same-site"}
        assert c.post(f"/jobs/{jid}/pause", headers=headers).status_code == 200
        assert c.post(f"/jobs/{jid}/resume", headers={"Origin": "http://127.0.0.1:3001"}).status_code == 403


@pytest.mark.browser
def test_a_page_of_another_site_cannot_pause_a_job_in_a_real_browser(tmp_path):
    """Chromium, two loopback servers: a page on another port posts `no-cors` to the lab (the request a browser
    sends without asking); the job stays queued. The lab's own page, sending the same request, pauses it."""
    import uvicorn

    from tests.browser_support import browser_page, wait_for

    app = create_app(tmp_path / "data", device="cpu", start_worker=False)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning", lifespan="off"))
    threading.Thread(target=server.run, daemon=True).start()
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text("<html><body>a page of another site</body></html>")
    quiet = type("Quiet", (http.server.SimpleHTTPRequestHandler,), {"log_message": lambda *a: None})
    evil = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(quiet, directory=str(site)))
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    try:
        wait_for(lambda: server.started, 20, what="uvicorn to start")
        lab = f"http://127.0.0.1:{server.servers[0].sockets[0].getsockname()[1]}"
        with TestClient(app) as c:
            jid = c.post("/jobs", json=tiny(5)).json()["id"]
            post = "async (url) => { try { await fetch(url, {method: 'POST', mode: 'no-cors'}); } catch (e) {} return 1; }"
            with browser_page(f"http://localhost:{evil.server_address[1]}/") as page:
                page.evaluate(post, f"{lab}/jobs/{jid}/pause")
                page.goto(f"{lab}/health")  # the lab's own origin
                assert status(c, jid) == "queued"  # the other site's request changed nothing
                page.evaluate(post, f"/jobs/{jid}/pause")
                assert status(c, jid) == "paused"
    finally:
        server.should_exit = True
        evil.shutdown()


def test_a_loopback_server_answers_only_to_loopback_host_names(tmp_path):
    """DNS rebinding: attacker.test re-pointed at 127.0.0.1 makes its page same-origin to the browser (Origin and Host
    agree), so on a loopback bind (what `dfsph serve` does by default) the host name itself must be a loopback one."""
    rebound = {"Host": "attacker.test:8000", "Origin": "http://attacker.test:8000", "Sec-Fetch-Site": "same-origin"}
    with app_client(tmp_path) as c:  # the origin rule alone lets it through: the server cannot tell from the headers
        assert c.post("/jobs", json=tiny(5), headers=rebound).status_code == 201
    app = create_app(tmp_path / "d2", device="cpu", start_worker=False, loopback_host_only=True)
    with TestClient(app, base_url="http://127.0.0.1:8000") as c:
        assert c.post("/jobs", json=tiny(5), headers=rebound).status_code == 421
        assert c.get("/jobs", headers=rebound).status_code == 421  # nor read: the page could read its own origin's answers
        for host in ("127.0.0.1:8000", "localhost:8000", "[::1]:8000"):
            assert c.get("/health", headers={"Host": host}).status_code == 200, host
        assert c.post("/jobs", json=tiny(5), headers={"Origin": "http://localhost:8000", "Host": "localhost:8000"}).status_code == 201
