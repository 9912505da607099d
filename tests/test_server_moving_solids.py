"""A moving solid through the server: its pose in the series, the CSV export, the summary, the experiment's table
and its motion plot."""

from __future__ import annotations

import csv
import io
import re

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from tests.server_util import wait_for

DROP = {"scene": {"kind": "custom", "spacing": 0.05, "container": {"type": "box", "lo": [0, 0, 0], "hi": [0.6, 0.5, 0.3]},
                  "fluids": [{"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.2, 0.1, 0.3]}}],
                  "solids": [{"name": "stone", "shape": {"type": "sphere", "center": [0.45, 0.35, 0.15], "radius": 0.06},
                              "body": {"density": 2000.0}}]},
        "params": {"dt": 0.002}, "steps": 40}


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    app = create_app(tmp_path_factory.mktemp("moving") / "data", device="cpu", max_sweep_jobs=4)
    with TestClient(app) as c:
        exp = c.post("/experiments", json={"base": DROP, "sweep": {"params.dt": [0.002, 0.001]}}).json()
        wait_for(lambda: c.get(f"/experiments/{exp['id']}").json(), lambda d: d["done"], timeout=180)
        yield c, exp["id"], exp["jobs"]


def test_the_series_and_its_export_carry_the_pose(lab):
    c, _, jobs = lab
    series = c.get(f"/jobs/{jobs[0]}/series").json()
    assert len(series) == 40
    # in the air: nothing but gravity, recorded at each step's start
    y = [r["body_stone_y"] for r in series]
    assert y[-1] == pytest.approx(0.35 - 9.81 * 0.002**2 * 39 * 40 / 2, rel=1e-6)
    assert series[-1]["body_stone_vy"] == pytest.approx(-9.81 * 0.002 * 39, rel=1e-6)
    assert series[-1]["body_stone_qw"] == 1.0
    rows = list(csv.DictReader(io.StringIO(c.get(f"/jobs/{jobs[0]}/export", params={"format": "csv"}).text)))
    assert float(rows[-1]["body_stone_y"]) == pytest.approx(y[-1])
    summary = c.get(f"/jobs/{jobs[0]}").json()["summary"]
    body = summary["bodies"][0]
    assert body["name"] == "stone" and body["moves"] == "body"
    assert body["mass"] == pytest.approx(2000.0 * 4 / 3 * 3.141592653589793 * 0.06**3)
    assert body["end"][1] == pytest.approx(y[-1])


def test_the_experiment_table_and_motion_plot_show_each_configuration(lab):
    c, exp, _ = lab
    rows = c.get(f"/experiments/{exp}").json()["rows"]
    assert rows[0]["body_stone_end_y"] < rows[1]["body_stone_end_y"] < 0.35  # the run of the longer step fell further
    svg = c.get(f"/experiments/{exp}/plot", params={"kind": "motion", "format": "svg"}).text
    for k in range(2):
        group = re.search(rf'<g id="config-{k}">(.*?)</g>', svg, re.S).group(1)
        path = re.search(r'<path d="([^"]+)"', group).group(1)
        assert len(re.findall(r"[ML]", path)) == 40  # one vertex per step of that configuration's run
    assert "dt = 0.002" in svg and "dt = 0.001" in svg
