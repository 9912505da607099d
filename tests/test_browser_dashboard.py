"""The dashboard in headless Chromium against the real app: jobs table, launch form, series plots."""

from __future__ import annotations

import pytest
from browser_support import TINY_SCENE, LiveServer, browser_page, dismiss_webgl_notice, docs_screenshot, screenshot, wait_for

pytestmark = pytest.mark.browser

SPHERE_SCENE = {"kind": "immersed_sphere", "box": [0.5, 0.5, 0.5], "fluid_height": 0.5, "radius": 0.12, "spacing": 0.05, "settle_time": 0.0}


@pytest.fixture(scope="module")
def live():
    s = LiveServer(max_points=100)
    yield s
    s.close()


@pytest.fixture(scope="module")
def page(live):
    with browser_page(live.url + "/") as page:
        yield page


def _job(live, job_id):
    with live.client() as c:
        return c.get(f"/jobs/{job_id}").json()


def test_dashboard_lists_jobs(live, page):
    with live.client() as c:
        r = c.post("/jobs", json={"scene": TINY_SCENE, "steps": 5})
        assert r.status_code == 201, r.text
        job_id = r.json()["id"]
    row = page.locator(f"#jobs tbody tr[data-id='{job_id}']")
    row.wait_for(timeout=15000)
    wait_for(lambda: _job(live, job_id)["status"] == "done", 60, what="the REST job to finish")
    page.wait_for_function(f"() => document.querySelector(\"#jobs tr[data-id='{job_id}'] .status\").textContent === 'done'",
                           timeout=15000)
    assert row.locator("td").nth(1).inner_text() == "hydrostatic"
    assert "100%" in row.inner_text()
    screenshot(page, "dashboard_jobs")


def _estimate_text(page) -> str:
    return page.inner_text("#launch-estimate")


def test_form_starts_small_on_the_cpu_and_asks_before_a_long_job(live, page):
    # the CPU's preset, with its size and cost shown before anything is submitted
    page.wait_for_function("() => /fluid particles/.test(document.querySelector('#launch-estimate').textContent)", timeout=15000)
    assert page.input_value("#launch-preset") == "small dam break"
    assert page.input_value("[name='scene.spacing']") == "0.04"
    text = _estimate_text(page)
    assert "2,250 fluid particles" in text and "400 steps" in text and "on cpu" in text
    assert "MiB" in text and "about" in text
    # the paper's scene: 1.15 M particles, hours on the CPU; the estimate follows the form
    page.select_option("#launch-preset", "paper's dam break 1.1 M")
    page.wait_for_function("() => /1,152,000 fluid particles/.test(document.querySelector('#launch-estimate').textContent)",
                           timeout=15000)
    assert page.get_attribute("#launch-estimate", "class") == "warn" and " h on cpu" in _estimate_text(page)
    page.fill("[name='steps']", "2")  # typing changes it: two steps of 1.15 M particles
    page.wait_for_function("() => /· 2 steps/.test(document.querySelector('#launch-estimate').textContent)", timeout=15000)
    page.fill("[name='steps']", "1000")
    page.wait_for_function("() => /1,000 steps/.test(document.querySelector('#launch-estimate').textContent)", timeout=15000)
    with live.client() as c:
        before = len(c.get("/jobs").json())
    dialogs = []

    def refuse(dialog):
        dialogs.append(dialog.message)
        dialog.dismiss()

    page.on("dialog", refuse)
    try:
        page.click("#launch-submit")
        page.wait_for_function("() => document.querySelector('#launch-result').textContent === 'not queued'", timeout=15000)
    finally:
        page.remove_listener("dialog", refuse)
    assert len(dialogs) == 1 and "1,152,000 fluid particles" in dialogs[0] and "Queue it anyway?" in dialogs[0]
    with live.client() as c:
        assert len(c.get("/jobs").json()) == before  # nothing queued
    page.locator("#launch-section").scroll_into_view_if_needed()
    screenshot(page, "dashboard_launch_estimate")
    page.select_option("#launch-preset", "small dam break")


def test_counts_read_in_the_singular_for_one(live, page):
    # the page's own formatting of an estimate, and the form's estimate of an experiment of one job
    one = page.evaluate("() => estimateText({jobs: 1, fluid: 1, bytes: 2 ** 20, steps: 1, steps_exact: true, seconds: 5, "
                        "device: 'cpu'})")
    assert one == "1 job · 1 fluid particle · 1.0 MiB · 1 step · about 5 s on cpu"
    two = page.evaluate("() => estimateText({jobs: 2, fluid: 2, bytes: 2 ** 20, steps: 1, steps_exact: false, seconds: 5, "
                        "device: 'cpu'})")
    assert two.startswith("2 jobs · 2 fluid particles · 1.0 MiB · 1+ steps")
    page.locator("input[name=mode][value=experiment]").check()
    page.fill("[name='sweep']", "params.density_threshold = 0.001")
    page.wait_for_function("() => /^1 job · /.test(document.querySelector('#launch-estimate').textContent)", timeout=15000)
    page.fill("[name='sweep']", "params.density_threshold = 0.001, 0.0005")
    page.wait_for_function("() => /^2 jobs · /.test(document.querySelector('#launch-estimate').textContent)", timeout=15000)
    page.locator("input[name=mode][value=job]").check()
    # the tab's icon is the lab's
    icon = page.evaluate("async () => { const r = await fetch(document.querySelector('link[rel=icon]').href); "
                         "return [r.status, r.headers.get('content-type')]; }")
    assert icon == [200, "image/svg+xml"]


def test_launch_form_runs_a_job(live, page):
    page.locator("input[name=mode][value=job]").check()
    page.click("details[data-name='params'] > summary")  # the solver parameters start folded
    page.select_option("select[name='scene.kind']", "hydrostatic")
    for name, value in [("scene.spacing", "0.1"), ("scene.box.0", "0.5"), ("scene.box.1", "1"), ("scene.box.2", "0.5"),
                        ("scene.fluid_height", "0.5"), ("scene.settle_time", "0.03"), ("steps", "40"),
                        ("params.density_threshold", "0.0005")]:
        page.fill(f"[name='{name}']", value)
    page.select_option("select[name='params.warm_start']", "filtered")
    page.click("#launch-submit")
    # the launch's line names the job and follows its state (queued, running, done)
    page.wait_for_function("() => /^job \\d+ (queued|running|done)$/.test(document.querySelector('#launch-result').textContent)",
                           timeout=15000)
    job_id = int(page.inner_text("#launch-result").split()[1])
    job = wait_for(lambda: (j := _job(live, job_id))["status"] in ("done", "failed") and j, 90, what="the launched job")
    assert job["status"] == "done", job
    page.wait_for_function(f"() => document.querySelector('#launch-result').textContent === 'job {job_id} done'", timeout=15000)
    assert job["step"] == 40
    # what the form sent is what ran: the threshold typed in, the scene chosen
    assert job["params"]["density_threshold"] == pytest.approx(5e-4)
    assert job["spec"]["scene"]["kind"] == "hydrostatic" and job["spec"]["scene"]["box"] == [0.5, 1.0, 0.5]
    # the fields left at the schema's defaults were not sent, so the scene derived them as for a REST call: filtered
    # in a tank at rest 0.5 m deep at d = 0.1 m takes ceil(H/2d) = 3 minimum iterations and SPlisHSPlasH's clamps
    assert (job["spec"]["params"]["min_density_iterations"], job["spec"]["params"]["warm_start_clamp"]) == (3, 1.0)
    screenshot(page, "dashboard_launched")


def test_form_errors_are_shown(live, page):
    page.fill("[name='scene.spacing']", "-1")
    page.click("#launch-submit")
    page.wait_for_function("() => document.querySelector('#launch-result').className === 'error'", timeout=10000)
    assert "spacing" in page.inner_text("#launch-result")
    page.fill("[name='scene.spacing']", "0.1")


def test_series_plot_receives_data(live, page):
    with live.client() as c:
        job_id = c.post("/jobs", json={"scene": TINY_SCENE, "steps": 30}).json()["id"]
    wait_for(lambda: _job(live, job_id)["status"] == "done", 60, what="the job to finish")
    page.locator(f"#jobs tbody tr[data-id='{job_id}']").click()
    # the rows the charts hold and the points uPlot draws, read from the page
    page.wait_for_function("() => window.dashboard.charts && window.dashboard.charts.rows.length === 30", timeout=15000)
    n_plots = page.evaluate("() => document.querySelectorAll('#plots .uplot').length")
    drawn = page.evaluate("() => window.dashboard.charts.charts.map((c) => c.plot.data[0].length)")
    iters = page.evaluate("() => window.dashboard.charts.charts[1].plot.data[1]")
    assert n_plots >= 3
    assert drawn == [30] * len(drawn)
    with live.client() as c:
        series = c.get(f"/jobs/{job_id}/series").json()
    assert iters == [r["density_iterations"] for r in series]
    # the fluid kept behind the walls: the put-backs per step and the lost, as the series has them
    titles = page.evaluate("() => window.dashboard.charts.charts.map((c) => c.def.title)")
    k = next(i for i, t in enumerate(titles) if t.startswith("fluid put back"))
    kept = page.evaluate(f"() => window.dashboard.charts.charts[{k}].plot.data.slice(1)")
    assert kept == [[r[col] for r in series] for col in ("past_walls", "inside_solids", "lost")]
    page.locator("#plots").scroll_into_view_if_needed()
    screenshot(page, "dashboard_series")


def _selected(page):
    return page.evaluate("() => window.dashboard.selected")


def test_series_follow_the_running_job_or_the_one_clicked(live, page):
    if page.locator("#series-follow").is_visible():
        page.click("#series-follow")  # an earlier test pinned a job by clicking it
    with live.client() as c:
        done_id = c.post("/jobs", json={"scene": TINY_SCENE, "steps": 5}).json()["id"]
        wait_for(lambda: _job(live, done_id)["status"] == "done", 60, what="the short job")
        long_id = c.post("/jobs", json={"scene": TINY_SCENE, "steps": 1_000_000, "checkpoint_interval": 0}).json()["id"]
        queued_id = c.post("/jobs", json={"scene": SPHERE_SCENE, "steps": 5}).json()["id"]
    try:
        wait_for(lambda: _job(live, long_id)["status"] == "running", 60, what="the long job to run")
        # not job 1, not the one done: the running one, and its rows
        page.wait_for_function(f"() => window.dashboard.selected === {long_id} && window.dashboard.charts.rows.length > 3", timeout=15000)
        assert page.evaluate("() => window.dashboard.charts.rows[0].step") == 1
        # a click pins a job; "follow" goes back to the running one
        page.locator(f"#jobs tbody tr[data-id='{done_id}']").click()
        page.wait_for_function(f"() => window.dashboard.charts.rows.length === 5 && window.dashboard.selected === {done_id}", timeout=15000)
        page.wait_for_timeout(1500)  # a few polls: the plots stay on the clicked job
        assert _selected(page) == done_id
        page.click("#series-follow")
        page.wait_for_function(f"() => window.dashboard.selected === {long_id}", timeout=15000)

        # ms/step for the finished job, from its summary
        with live.client() as c:
            median = c.get(f"/jobs/{done_id}").json()["summary"]["ms_per_step_median"]
        ms_cell = page.locator(f"#jobs tbody tr[data-id='{done_id}'] td").nth(5)
        assert float(ms_cell.inner_text()) == pytest.approx(median, rel=1e-2)
        # the running job's buttons are whole, inside the jobs panel (no clipped "pause ca")
        page.wait_for_function(f"() => document.querySelectorAll(\"#jobs tr[data-id='{long_id}'] .actions button\").length === 2",
                               timeout=15000)
        # measured in one go: a poll may change the rows
        boxes = page.evaluate("""(ids) => {
          const panel = document.querySelector('#jobs-section').getBoundingClientRect();
          return ids.map((id) => [...document.querySelectorAll(`#jobs tr[data-id='${id}'] .actions button`)].map((b) => {
            const r = b.getBoundingClientRect();
            return {label: b.textContent, inside: r.left >= panel.left && r.right <= panel.right && r.width > 0};
          }));
        }""", [long_id, queued_id])
        assert [[b["label"] for b in row] for row in boxes] == [["pause", "cancel"], ["cancel"]]
        assert all(b["inside"] for row in boxes for b in row), boxes
        assert page.evaluate("() => { const s = document.querySelector('#jobs-section'); return s.scrollWidth <= s.clientWidth; }")
        page.evaluate("() => window.scrollTo(0, 0)")
        dismiss_webgl_notice(page.frame_locator("#viewer"))
        docs_screenshot(page, "dashboard")
    finally:
        with live.client() as c:
            c.delete(f"/jobs/{queued_id}")
            c.delete(f"/jobs/{long_id}")
        wait_for(lambda: _job(live, long_id)["status"] == "cancelled", 60, what="the long job to stop")


def test_rows_change_in_place_and_the_status_texts_follow_the_jobs(live, page):
    # sampled in the page every 100 ms: the header's running jobs against the rows' status cells
    page.evaluate("""() => { window.samples = []; window.sampler = setInterval(() => {
      const running = [...document.querySelectorAll('#jobs tbody tr')]
        .filter((tr) => tr.cells[2].textContent === 'running').map((tr) => tr.dataset.id);
      window.samples.push([document.querySelector('#health').textContent, running.join(', ') || 'none']);
    }, 100); }""")
    with live.client() as c:
        job_id = c.post("/jobs", json={"scene": TINY_SCENE, "steps": 1_000_000, "checkpoint_interval": 0}).json()["id"]
    row = f"#jobs tbody tr[data-id='{job_id}']"

    def status_is(status):
        page.wait_for_function(f"() => document.querySelector(\"{row} .status\")?.textContent === '{status}'", timeout=15000)

    try:
        status_is("running")
        pause = f"{row} button[data-action='pause']"
        # a mark on the element itself: a poll that redrew the row would bring a new, unmarked button
        page.eval_on_selector(pause, "(b) => { b.keptAcrossPolls = true; }")
        step_before = page.inner_text(f"{row} td:nth-child(5)")
        page.wait_for_timeout(3500)  # three polls or more
        assert page.inner_text(f"{row} td:nth-child(5)") != step_before, "the step should have moved on meanwhile"
        assert page.eval_on_selector(pause, "(b) => b.keptAcrossPolls === true")
        page.click(pause)
        status_is("paused")
        assert _job(live, job_id)["status"] == "paused"
        page.click(f"{row} button[data-action='resume']")
        status_is("running")
        page.click(f"{row} button[data-action='cancel']")
        status_is("cancelled")
        page.wait_for_timeout(500)
    finally:
        with live.client() as c:
            c.delete(f"/jobs/{job_id}")
        wait_for(lambda: _job(live, job_id)["status"] == "cancelled", 60, what="the job to stop")
    samples = page.evaluate("() => { clearInterval(window.sampler); return window.samples; }")
    assert {rows for _, rows in samples} >= {str(job_id), "none"}, samples  # seen running, then not
    stale = [(header, rows) for header, rows in samples if f" · running {rows} · " not in header]
    assert not stale, stale[:5]


def test_viewer_iframe_comes_from_health(live, page):
    with live.client() as c:
        url = c.get("/health").json()["viewer"]
    assert url == live.viewer.url
    page.wait_for_function(f"() => document.querySelector('#viewer').src === '{url}'", timeout=10000)


def test_experiment_from_the_form_gives_its_table(live, page):
    page.locator("input[name=mode][value=experiment]").check()
    page.select_option("select[name='base.scene.kind']", "hydrostatic")
    for name, value in [("base.scene.spacing", "0.1"), ("base.scene.box.0", "0.5"), ("base.scene.box.1", "1"),
                        ("base.scene.box.2", "0.5"), ("base.scene.fluid_height", "0.5"), ("base.steps", "10")]:
        page.fill(f"[name='{name}']", value)
    page.fill("[name='sweep']", "params.density_threshold = 0.001, 0.0005")
    page.click("#launch-submit")
    page.wait_for_function("() => /^experiment \\d+ \\(2 jobs\\): /.test(document.querySelector('#launch-result').textContent)",
                           timeout=15000)
    exp_id = int(page.inner_text("#launch-result").split()[1])
    with live.client() as c:
        wait_for(lambda: c.get(f"/experiments/{exp_id}").json()["done"], 90, what="the experiment's jobs")
        rows = c.get(f"/experiments/{exp_id}?format=json").json()["rows"]
    table = page.locator(f"table.experiment[data-id='{exp_id}']")
    # the heading above the table's scroll box
    page.wait_for_function(f"() => /done/.test(document.querySelector(\"table.experiment[data-id='{exp_id}']\")"
                           "?.parentElement.previousElementSibling.textContent)", timeout=15000)
    assert table.locator("tbody tr").count() == len(rows) == 2
    header = table.locator("thead th").first.get_attribute("title")
    assert header == "params.density_threshold"
    page.wait_for_function(f"() => document.querySelector('#launch-result').textContent === 'experiment {exp_id} (2 jobs): 2 done'",
                           timeout=15000)
    _fits_its_panel(page, exp_id)
    # its picture, drawn by the server: run time against error (no solid here, so no force plot)
    plot_loaded = "(sel) => { const i = document.querySelector(sel); return i && i.complete && i.naturalWidth > 0; }"
    page.wait_for_function(plot_loaded, arg=f".experiment-plots[data-id='{exp_id}'] img[data-kind='cost_error']", timeout=15000)
    assert page.locator(f".experiment-plots[data-id='{exp_id}'] img").count() == 1
    table.scroll_into_view_if_needed()
    screenshot(page, "dashboard_experiment")
    page.locator("input[name=mode][value=job]").check()

    # a sphere experiment queued over REST, shown by its id: the force plot too
    with live.client() as c:
        sphere = c.post("/experiments", json={"base": {"scene": SPHERE_SCENE, "steps": 10},
                                              "sweep": {"params.warm_start": ["off", "splishsplash"]}}).json()["id"]
        wait_for(lambda: c.get(f"/experiments/{sphere}").json()["done"], 120, what="the sphere experiment")
        svg = c.get(f"/experiments/{sphere}/plot", params={"kind": "force", "format": "svg"}).text
    page.fill("#experiment-id", str(sphere))
    page.click("#experiment-load button")
    for kind in ("cost_error", "force"):
        page.wait_for_function(plot_loaded, arg=f".experiment-plots[data-id='{sphere}'] img[data-kind='{kind}']", timeout=20000)
    # the image shown is the API's plot of this experiment (same SVG bytes)
    shown = page.evaluate(f"""async () => {{ const i = document.querySelector(".experiment-plots[data-id='{sphere}'] img[data-kind='force']");
                                               return await (await fetch(i.src)).text(); }}""")
    assert shown == svg and "warm_start = splishsplash" in shown
    _fits_its_panel(page, sphere)  # its force columns too
    page.locator(f".experiment-plots[data-id='{sphere}']").scroll_into_view_if_needed()
    docs_screenshot(page, "dashboard_experiment_plots")


def _fits_its_panel(page, exp_id):
    """The experiment's table box is no wider than its panel (a wide table scrolls inside it), and the panel
    keeps the width of its grid column."""
    m = page.evaluate("""(id) => {
      const box = document.querySelector(`table.experiment[data-id='${id}']`).parentElement.getBoundingClientRect();
      const section = document.querySelector('#experiments-section'), panel = section.getBoundingClientRect();
      return {box: [box.left, box.right], panel: [panel.left, panel.right], scroll: [section.scrollWidth, section.clientWidth],
              column: document.querySelector('#jobs-section').getBoundingClientRect().width};
    }""", exp_id)
    assert m["panel"][0] <= m["box"][0] and m["box"][1] <= m["panel"][1], m
    assert m["scroll"][0] <= m["scroll"][1], m  # nothing sticks out of the panel
    assert abs((m["panel"][1] - m["panel"][0]) - m["column"]) < 1, m
