"""Shared set-up of the browser tests: the real app (REST + dashboard + viewer) under uvicorn on
loopback, and headless Debian Chromium driven by playwright."""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import tempfile
import threading
import time
from pathlib import Path

import pytest

ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"  # git-ignored: a test run leaves the tree clean
# The README's pictures are copied into this folder only when it is named (`make pictures` names docs/images)
DOCS_IMAGES_VAR = "DFSPH_DOCS_IMAGES"
CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]

# The scene every browser test runs: 125 fluid particles, ~1 ms a step on the CPU.
TINY_SCENE = {"kind": "hydrostatic", "spacing": 0.1, "box": [0.5, 1.0, 0.5], "fluid_height": 0.5, "settle_time": 0.0}

# JS: the number of points of a scene node, read from three.js (the node is a group around the points)
POINT_COUNT_JS = """(name) => {
  const m = window.__viserMutable; const n = m && m.nodeRefFromName[name];
  if (!n) return -1;
  let c = -1;
  n.traverse((o) => { if (c < 0 && o.geometry && o.geometry.attributes.position) c = o.geometry.attributes.position.count; });
  return c;
}"""


def wait_for(fn, timeout: float = 30.0, interval: float = 0.1, what: str = "condition"):
    end = time.monotonic() + timeout
    last = None
    while time.monotonic() < end:
        last = fn()
        if last:
            return last
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout}s waiting for {what} (last: {last!r})")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LiveServer:
    """create_app + the dashboard + the viewer, served by uvicorn in a thread of this process."""

    def __init__(self, app_options: dict | None = None, **viewer_options):
        import uvicorn

        from server.app import create_app
        from server.viewer import start_viewer

        self.dir = tempfile.mkdtemp(prefix="dfsph-browser-")
        self.app = create_app(self.dir, device="cpu", **(app_options or {}))
        self.viewer = start_viewer(self.app, port=0, **viewer_options)
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        config = uvicorn.Config(self.app, host="127.0.0.1", port=self.port, log_level="warning", lifespan="on")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        wait_for(lambda: self.server.started, 20, what="uvicorn to start")

    @property
    def manager(self):
        return self.app.state.manager

    def client(self):
        import httpx

        return httpx.Client(base_url=self.url, timeout=10)

    def close(self):
        self.server.should_exit = True
        self.thread.join(timeout=30)
        self.viewer.close()
        shutil.rmtree(self.dir, ignore_errors=True)


def launch_browser(playwright):
    """Headless Chromium, or a skip that says why it can't start (CI must install it)."""
    # `make pictures` must not pass without taking them
    give_up = pytest.fail if os.environ.get(DOCS_IMAGES_VAR) else pytest.skip
    if not Path(CHROMIUM).exists():
        give_up(f"chromium not found at {CHROMIUM} (apt-get install chromium)")
    user_dir = tempfile.mkdtemp(prefix="dfsph-chromium-")
    try:
        context = playwright.chromium.launch_persistent_context(
            user_dir, executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True, viewport={"width": 1400, "height": 900})
    except Exception as exc:  # a missing library, a sandbox refusal: the browser truly can't start here
        give_up(f"chromium can't start: {exc}")
    return context, user_dir


def screenshot(page, name: str) -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / f"{name}.png"
    page.screenshot(path=str(path))
    return path


def dismiss_webgl_notice(frame) -> None:
    """Close viser's "software WebGL" notice (headless Chromium has no GPU) so that it hides nothing in a picture."""
    close = frame.locator(".mantine-Notification-closeButton")
    if close.count():
        close.first.click()
        frame.locator(".mantine-Notification-root").first.wait_for(state="detached", timeout=5000)


def docs_screenshot(page, name: str) -> Path:
    """A screenshot the README shows: written into test-artifacts/, and into $DFSPH_DOCS_IMAGES when that names a
    folder (`make pictures`: docs/images/). A plain test run leaves the committed pictures as they are."""
    path = screenshot(page, name)
    folder = os.environ.get(DOCS_IMAGES_VAR)
    if not folder:
        return path
    target = Path(folder) / f"{name}.png"
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_bytes(path.read_bytes())
    return target


def playwright_or_skip():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install playwright)")
    return sync_playwright


@contextlib.contextmanager
def browser_page(url: str):
    """A headless Chromium page at `url`, closed with its profile afterwards (skips without a browser)."""
    sync_playwright = playwright_or_skip()
    with sync_playwright() as p:
        context, user_dir = launch_browser(p)
        try:
            page = context.new_page()
            page.goto(url)
            yield page
        finally:
            context.close()
            shutil.rmtree(user_dir, ignore_errors=True)
