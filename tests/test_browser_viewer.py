"""The viser viewer in headless Chromium, fed by the real job manager: points, rate cap, live controls."""

from __future__ import annotations

import contextlib
import time

import pytest
from browser_support import POINT_COUNT_JS, TINY_SCENE, LiveServer, browser_page, dismiss_webgl_notice, docs_screenshot, screenshot, wait_for

from server.jobs import Conflict
from solver import JobSpec, estimate_memory

pytestmark = pytest.mark.browser

MAX_POINTS = 100  # fewer than the scene's fluid particles, so running frames are decimated


@pytest.fixture(scope="module")
def live():
    # a run-time cap the endless job stays under when a test slows its steps to a second
    s = LiveServer(app_options={"max_run_hours": 1000.0}, max_points=MAX_POINTS, rate_hz=10.0)
    with s.client() as c:
        r = c.post("/jobs", json={"scene": TINY_SCENE, "steps": 1_000_000, "checkpoint_interval": 0})
        assert r.status_code == 201, r.text
        s.job_id = r.json()["id"]
    wait_for(lambda: s.manager.running_job() == s.job_id and s.manager.live(s.job_id)["step"] > 2, 60, what="the job to run")
    yield s
    with contextlib.suppress(Conflict):  # the last test cancels it to switch to other jobs
        s.manager.cancel(s.job_id)
    s.close()


@pytest.fixture(scope="module")
def page(live):
    with browser_page(live.viewer.url) as page:
        yield page


def _points(frame) -> int:
    return frame.evaluate(POINT_COUNT_JS, "/fluid")


def _job(live):
    with live.client() as c:
        return c.get(f"/jobs/{live.job_id}").json()


def test_viewer_receives_the_decimated_then_the_full_cloud(live, page):
    fluid = estimate_memory(JobSpec.model_validate({"scene": TINY_SCENE}))["fluid"]
    assert fluid > MAX_POINTS
    wait_for(lambda: _points(page) == MAX_POINTS, 30, what=f"{MAX_POINTS} points while running")
    screenshot(page, "viewer_running")
    with live.client() as c:
        assert c.post(f"/jobs/{live.job_id}/pause").json()["status"] == "paused"
    # paused: every particle, once the worker has been idle a moment
    wait_for(lambda: _points(page) == fluid, 30, what=f"all {fluid} points while paused")
    dismiss_webgl_notice(page)
    docs_screenshot(page, "viewer")
    with live.client() as c:
        assert c.post(f"/jobs/{live.job_id}/resume").json()["status"] == "running"
    wait_for(lambda: _points(page) == MAX_POINTS, 30, what="the decimated cloud again")


def test_frame_rate_is_capped_independently_of_steps(live, page):
    wait_for(lambda: live.viewer.n_clients >= 1, 10, what="the browser to count as a client")
    s0, f0, t0 = _job(live)["step"], live.viewer.frames_gathered, time.monotonic()
    time.sleep(3.0)
    s1, f1, t1 = _job(live)["step"], live.viewer.frames_gathered, time.monotonic()
    frames, steps = f1 - f0, s1 - s0
    assert frames >= 5, "frames should flow to a connected client"
    assert frames <= 10.0 * (t1 - t0) + 2, f"{frames} frames in {t1 - t0:.1f}s exceeds the 10 Hz cap"
    assert steps > 2 * frames, f"the solver ({steps} steps) must not wait for the viewer ({frames} frames)"


def test_threshold_changed_in_viewer_gui_is_what_rest_reports(live, page):
    box = page.get_by_label("density threshold (fraction of ρ0)", exact=True)
    box.fill("0.00005")
    box.press("Enter")
    job = wait_for(lambda: (j := _job(live))["params"]["density_threshold"] == pytest.approx(5e-5) and j, 20,
                   what="GET /jobs/{id} to report the new threshold")
    assert job["status"] == "running"
    with live.client() as c:
        changes = c.get(f"/jobs/{live.job_id}/params/changes").json()
    # recorded with its step, like a PATCH /jobs/{id}/params
    assert any(ch["changes"] == {"density_threshold": pytest.approx(5e-5)} for ch in changes), changes
    screenshot(page, "viewer_threshold")


def test_viewer_embedded_in_dashboard(live, page):
    dash = page.context.new_page()
    try:
        dash.goto(live.url + "/")
        dash.wait_for_function(f"() => document.querySelector('#viewer').src === '{live.viewer.url}'", timeout=15000)
        frame = dash.query_selector("#viewer").content_frame()
        wait_for(lambda: _points(frame) == MAX_POINTS, 30, what="points in the embedded viewer")
        screenshot(dash, "dashboard_with_viewer")
    finally:
        dash.close()


def _status_line(page, job_id) -> str:
    return page.locator(f"text=/job {job_id} ·/").first.inner_text()


def test_status_is_the_jobs_state_not_the_time_since_a_step(live, page):
    # the module's job, in its own viewer (a second server here would run a second worker: two Warp
    # simulations on two threads of one process)
    job_id = live.job_id
    seen = set()
    for _ in range(20):  # sampled often: the old guess from step timing read "paused" between slow steps
        seen.add(_status_line(page, job_id))
        time.sleep(0.1)
    assert seen == {f"job {job_id} · running"}, seen
    with live.client() as c:
        # steps over a second apart (every iteration the solvers may do), as a large job's: the old guess read "paused"
        slow = {"min_density_iterations": 10000, "max_density_iterations": 10000,
                "min_divergence_iterations": 10000, "max_divergence_iterations": 10000}
        r = c.patch(f"/jobs/{job_id}/params", json=slow)
        assert r.status_code == 200, r.text
        wait_for(lambda: (lambda j: j["params"]["min_density_iterations"] == 10000 and not j["pending_params"])(_job(live)), 30,
                 what="the slow steps")
        time.sleep(0.5)
        step, seen = live.manager.live(job_id)["step"], set()
        for _ in range(20):
            seen.add(_status_line(page, job_id))
            time.sleep(0.1)
        assert live.manager.live(job_id)["step"] - step <= 2, "the steps were not slow: the check below proves nothing"
        assert seen == {f"job {job_id} · running"}, seen
        fast = {"min_density_iterations": 2, "max_density_iterations": 100, "min_divergence_iterations": 1, "max_divergence_iterations": 100}
        assert c.patch(f"/jobs/{job_id}/params", json=fast).status_code == 200
        c.post(f"/jobs/{job_id}/pause")
        wait_for(lambda: _status_line(page, job_id) == f"job {job_id} · paused", 10, what="paused")
        c.post(f"/jobs/{job_id}/resume")
        wait_for(lambda: _status_line(page, job_id) == f"job {job_id} · running", 10, what="running again")


SPHERE_SCENE = {"kind": "immersed_sphere", "box": [0.5, 0.5, 0.5], "fluid_height": 0.5, "radius": 0.12, "spacing": 0.05,
                "settle_time": 0.0}


def test_switching_jobs_logs_no_error_in_the_page(live, page):
    # last in this file: it cancels the module's job so that others run
    errors = []
    page.on("console", lambda message: errors.append(message.text) if message.type == "error" else None)
    jobs, current = [], live.job_id
    try:
        with live.client() as c:
            for scene in (SPHERE_SCENE, TINY_SCENE):  # a solid's plots shown, then hidden
                page.wait_for_timeout(1500)  # frames, plots and the legend flowing to the page
                job = c.post("/jobs", json={"scene": scene, "steps": 1_000_000, "checkpoint_interval": 0}).json()["id"]
                jobs.append(job)
                assert c.delete(f"/jobs/{current}").status_code == 200
                wait_for(lambda job=job: live.manager.running_job() == job and live.manager.live(job)["step"] > 2, 60,
                         what=f"job {job} to run")
                wait_for(lambda job=job: _status_line(page, job) == f"job {job} · running", 15, what=f"the panel of job {job}")
                wait_for(lambda: _points(page) == MAX_POINTS, 30, what="the new job's points")
                current = job
            page.wait_for_timeout(1500)  # what was sent last reaches the page and its console
    finally:
        with live.client() as c:
            for job in jobs:
                c.delete(f"/jobs/{job}")
    stale = [e for e in errors if "non-existent component" in e]
    assert not stale, f"{len(stale)} errors, the first: {stale[:3]}"
