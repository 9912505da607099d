"""/docs and /redoc render the API's operations with every request off this machine blocked (a GPU host
behind a firewall): their scripts and styles come from the app itself; so do the dashboard's and the viewer's."""

from __future__ import annotations

import shutil

import pytest
from browser_support import LiveServer, launch_browser, playwright_or_skip, screenshot

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def live():
    s = LiveServer()
    yield s
    s.close()


@pytest.fixture()
def offline_page(live):
    """A page that can reach the live server and nothing else; `page.blocked` lists (type, url) of what it tried."""
    sync_playwright = playwright_or_skip()
    with sync_playwright() as p:
        context, user_dir = launch_browser(p)
        try:
            page = context.new_page()
            page.blocked = []

            def only_local(route):
                if route.request.url.startswith(("http://127.0.0.1:", "ws://127.0.0.1:")):  # the lab: API and viewer
                    return route.continue_()
                page.blocked.append((route.request.resource_type, route.request.url))
                return route.abort()

            page.route("**/*", only_local)
            yield page
        finally:
            context.close()
            shutil.rmtree(user_dir, ignore_errors=True)


def _operation_count(live) -> int:
    with live.client() as c:
        return sum(len(ops) for ops in c.get("/openapi.json").json()["paths"].values())


def test_swagger_ui_renders_offline(live, offline_page):
    page = offline_page
    page.goto(live.url + "/docs")
    page.wait_for_selector(".opblock", timeout=30000)
    # every operation of the schema is drawn, with its path
    assert page.locator(".opblock").count() == _operation_count(live)
    assert page.locator(".opblock-summary-path", has_text="/jobs/{job_id}/params").count() >= 1
    assert page.blocked == [], page.blocked
    screenshot(page, "docs_offline")


def test_redoc_renders_offline(live, offline_page):
    page = offline_page
    page.goto(live.url + "/redoc")
    page.wait_for_selector("[data-section-id^='operation/']", timeout=30000)
    # each operation's section (ReDoc marks its menu entry and its body with the same id)
    sections = page.evaluate("() => new Set([...document.querySelectorAll(\"[data-section-id^='operation/']\")]"
                             ".map((e) => e.dataset.sectionId)).size")
    assert sections == _operation_count(live)
    assert page.get_by_text("/jobs/{job_id}/params").count() >= 1
    # nothing from outside, ReDoc's "API docs by Redocly" logo (on a CDN in its script) included
    assert page.blocked == [], page.blocked
    screenshot(page, "redoc_offline")


def test_dashboard_and_its_viewer_need_nothing_from_outside(live, offline_page):
    page = offline_page
    page.goto(live.url + "/")
    page.wait_for_function("() => /fluid particles/.test(document.querySelector('#launch-estimate').textContent)", timeout=30000)
    page.wait_for_function(f"() => document.querySelector('#viewer').src === '{live.viewer.url}'", timeout=15000)
    frame = page.query_selector("#viewer").content_frame()
    frame.wait_for_selector("canvas", timeout=30000)
    page.wait_for_timeout(2000)  # the viewer's late requests (fonts, environment maps) have been made
    assert page.blocked == [], page.blocked
