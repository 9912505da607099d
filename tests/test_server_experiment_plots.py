"""GET /experiments/{id}/plot: valid PNG and SVG pictures whose content is the experiment's data."""

from __future__ import annotations

import io
import re

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from tests.server_util import SPHERE, tiny, wait_for


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    app = create_app(tmp_path_factory.mktemp("plots") / "data", device="cpu", max_sweep_jobs=8)
    with TestClient(app) as c:
        sphere = c.post("/experiments", json={"base": SPHERE | {"steps": 12},
                                              "sweep": {"params.warm_start": ["off", "splishsplash"]}}).json()
        column = c.post("/experiments", json={"base": tiny(8), "sweep": {"params.density_threshold": [1e-3, 1e-4, 1e-5]}}).json()
        for exp in (sphere, column):
            wait_for(lambda exp=exp: c.get(f"/experiments/{exp['id']}").json(), lambda d: d["done"], timeout=180)
        yield c, sphere["id"], column["id"]


def _svg_group(svg: str, gid: str) -> str:
    m = re.search(rf'<g id="{gid}">(.*?)</g>', svg, re.S)
    assert m, f"no {gid} in the SVG"
    return m.group(1)


def test_png_is_a_valid_image(lab):
    from matplotlib.image import imread

    c, sphere, _ = lab
    for kind in ("cost_error", "force"):
        r = c.get(f"/experiments/{sphere}/plot", params={"kind": kind})
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        img = imread(io.BytesIO(r.content), format="png")
        # two panels for the sphere's cost plot (density error, F_y std), one for its force: 460 px a panel
        assert img.shape[:2] == ((360, 920) if kind == "cost_error" else (360, 460))
        assert img[..., :3].std() > 0.05  # not a blank canvas


def test_cost_plot_has_a_point_per_configuration_at_its_measured_cost(lab):
    c, _, column = lab
    rows = c.get(f"/experiments/{column}").json()["rows"]
    svg = c.get(f"/experiments/{column}/plot", params={"kind": "cost_error", "format": "svg"}).text
    assert svg.lstrip().startswith("<?xml") and "</svg>" in svg
    # each configuration's point, labelled with its setting; its x on the page follows its ms per step
    xs = []
    for k, row in enumerate(rows):
        assert f"density_threshold = {row['params.density_threshold']}" in svg
        group = _svg_group(svg, f"config-{k}")
        xs.append(float(re.search(r'<use [^>]*x="([-\d.]+)"', group).group(1)))
    ms = [r["ms_per_step"] for r in rows]
    assert sorted(range(3), key=lambda k: xs[k]) == sorted(range(3), key=lambda k: ms[k])
    assert "std F_y" not in svg  # no solid in this scene: one panel only


def test_force_plot_draws_every_step_of_each_configuration(lab):
    c, sphere, column = lab
    exp = c.get(f"/experiments/{sphere}").json()
    svg = c.get(f"/experiments/{sphere}/plot", params={"kind": "force", "format": "svg"}).text
    assert "F_y / ρ0gV" in svg and "warm_start = off" in svg and "warm_start = splishsplash" in svg
    for k, job_id in enumerate(exp["jobs"]):
        steps = len(c.get(f"/jobs/{job_id}/series").json())
        path = re.search(r'<path d="([^"]+)"', _svg_group(svg, f"config-{k}")).group(1)
        assert len(re.findall(r"[ML]", path)) == steps == 12  # one vertex per step: the job's own series
    # the two configurations' curves differ: they are each job's data, not a shared line
    a, b = (re.search(r'<path d="([^"]+)"', _svg_group(svg, f"config-{k}")).group(1) for k in (0, 1))
    assert a != b
    assert c.get(f"/experiments/{column}/plot", params={"kind": "force"}).status_code == 404  # no probed solid
    assert c.get("/experiments/999/plot").status_code == 404
