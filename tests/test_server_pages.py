"""The pages a browser asks for besides the API: the icon, and the ReDoc page with nothing fetched from outside."""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient

from server.app import create_app


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    app = create_app(tmp_path_factory.mktemp("data"), device="cpu", start_worker=False)
    with TestClient(app) as c:
        yield c


def test_favicon_is_the_labs_icon(client):
    r = client.get("/favicon.ico")
    assert r.status_code == 200 and r.headers["content-type"] == "image/svg+xml" and b"<svg" in r.content
    page = client.get("/").text
    icon = re.search(r'<link rel="icon" href="([^"]+)"', page)
    assert icon and client.get(icon.group(1)).status_code == 200


def test_redoc_page_and_its_script_address_nothing_outside_the_server(client):
    html = client.get("/redoc").text
    urls = re.findall(r'(?:src|href)="([^"]*)"', html)
    assert urls and not [u for u in urls if re.match(r"(https?:)?//", u)], urls
    scripts = re.findall(r'<script src="([^"]+)"', html)
    assert scripts
    for src in scripts:
        r = client.get(src)
        assert r.status_code == 200, src
        # what the script loads by itself (ReDoc's logo image was on cdn.redoc.ly); links a user clicks are fine
        fetched = re.findall(r'src\s*[:=]\s*["\'](https?://[^"\']+)', r.text)
        assert not fetched, fetched
