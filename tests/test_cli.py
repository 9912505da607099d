"""`dfsph run` and `dfsph scenes`: outputs, and one-line errors that leave nothing behind."""

import csv
import json
import subprocess
import sys

import pytest

TINY = ["--set", "scene.box=[0.5,1,0.5]", "--set", "scene.fluid_height=0.5", "--set", "scene.spacing=0.1"]


def dfsph(*args):
    return subprocess.run([sys.executable, "-m", "server.cli", *args], capture_output=True, text=True, timeout=600)


def test_run_writes_summary_and_series(tmp_path):
    out = tmp_path / "run"
    p = dfsph("run", "hydrostatic", *TINY, "--set", "params.warm_start=off", "--steps", "6", "--device", "cpu", "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    s = json.loads((out / "summary.json").read_text())
    for key in ("scene", "device", "precision", "steps", "dt", "particles", "ms_per_step_median", "iterations", "density_error_mean", "solids"):
        assert key in s
    assert s["steps"] == 6 and s["device"] == "cpu" and s["precision"] == "fp32"
    assert s["particles"]["fluid"] == 125 and s["particles"]["lost"] == 0 and s["particles"]["boundary"] > 0
    assert s["params"]["warm_start"] == "off"
    rows = list(csv.DictReader(open(out / "series.csv")))
    assert [int(r["step"]) for r in rows] == list(range(1, 7))
    assert {"ms_neighbors", "ms_density", "ms_divergence", "ms_forces", "ms_pressure", "ms_integrate",
            "density_iterations", "divergence_iterations", "density_error", "divergence_error", "fluid", "lost"} <= set(rows[0])


def test_sphere_summary_has_solid_force(tmp_path):
    out = tmp_path / "sphere"
    p = dfsph("run", "immersed_sphere", "--set", "scene.box=[0.8,0.8,0.8]", "--set", "scene.fluid_height=0.8", "--set", "scene.radius=0.2",
              "--set", "scene.spacing=0.1", "--set", "scene.settle_time=0.003", "--steps", "3", "--device", "cpu", "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    solids = json.loads((out / "summary.json").read_text())["solids"]
    assert [s["name"] for s in solids] == ["sphere"]
    assert len(solids[0]["force_mean"]) == 3 and len(solids[0]["force_std"]) == 3
    assert abs(solids[0]["buoyancy"] - 1000 * 9.81 * 4 / 3 * 3.141592653589793 * 0.2**3) < 1e-6


@pytest.mark.parametrize("args, needle", [
    (["run", "nosuchscene"], "unknown scene"),
    (["run", "hydrostatic", "--set", "scene.spacing=-0.1"], "scene.spacing"),
    (["run", "hydrostatic", "--set", "params.density_threshold=0"], "params.density_threshold"),
    (["run", "hydrostatic", "--set", "params.divergence_threshold=-1"], "params.divergence_threshold"),
    (["run", "hydrostatic", "--set", "params.no_such_thing=1"], "unknown parameter"),
    (["run", "dam_break", "--set", "scene.spacing=0.004"], "particles"),
    (["run", "hydrostatic", "--set", "params.min_density_iterations=50", "--set", "params.max_density_iterations=10"], "min_density"),
    (["run", "hydrostatic", "--time", "1e308"], "steps"),  # time / dt overflowed the step count: a traceback
    (["run", "hydrostatic", "--time", "Infinity"], "finite"),
])
def test_bad_input_is_one_clear_line_and_writes_nothing(tmp_path, args, needle):
    out = tmp_path / "out"
    p = dfsph(*args, "--device", "cpu", "--out", str(out))
    assert p.returncode == 2
    lines = [line for line in p.stderr.splitlines() if line.startswith("dfsph:")]
    assert len(lines) == 1 and needle in lines[0], p.stderr
    assert not out.exists() and not any(tmp_path.iterdir())


def test_memory_estimate_refuses_before_allocating(tmp_path):
    # 6×6×4 m at 1.45 cm: ~47 M particles, ~26 GB in fp64 with 44 + 40 list slots: more than this machine has, refused before allocating
    p = dfsph("run", "dam_break", "--set", "scene.spacing=0.0145", "--set", "backend.precision=fp64", "--set", "backend.boundary_storage=lists",
              "--set", "backend.max_fluid_neighbors=44", "--set", "backend.max_boundary_neighbors=40",
              "--device", "cpu", "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "GiB" in p.stderr and not (tmp_path / "o").exists()


def test_a_list_longer_than_one_array_can_index_is_refused_clearly(tmp_path):
    # the same 47 M particles × 64 slots: past the 2^31 entries of one Warp array, whatever the memory
    p = dfsph("run", "dam_break", "--set", "scene.spacing=0.0145", "--device", "cpu", "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "2^31" in p.stderr and "33,554,431" in p.stderr and not (tmp_path / "o").exists()


def test_scenes_lists_kinds_and_presets():
    p = dfsph("scenes")
    assert p.returncode == 0
    d = json.loads(p.stdout)
    assert {"dam_break", "immersed_sphere", "hydrostatic"} <= set(d["kinds"])
    assert "dam_break_288k" in d["presets"] and d["kinds"]["immersed_sphere"]["fields"]["radius"]["default"] == 0.5
