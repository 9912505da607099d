"""`dfsph run` and `dfsph scenes`: outputs, and one-line errors that leave nothing behind."""

import csv
import json
import subprocess
import sys

import meshio
import numpy as np
import pytest

pytestmark = pytest.mark.slow  # each test runs `dfsph` in a Python of its own

TINY = ["--set", "scene.box=[0.5,1,0.5]", "--set", "scene.fluid_height=0.5", "--set", "scene.spacing=0.1"]


def dfsph(*args):
    return subprocess.run([sys.executable, "-m", "server.cli", *args], capture_output=True, text=True, timeout=600)


def test_run_writes_summary_and_series(tmp_path):
    out = tmp_path / "run"
    p = dfsph("run", "hydrostatic", *TINY, "--set", "params.warm_start=off", "--steps", "6", "--device", "cpu", "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    # Warp's module-load lines stay out of the way unless -v asks for them
    assert not [line for line in p.stderr.splitlines() if "Module" in line], p.stderr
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


def test_run_writes_the_last_state_by_default(tmp_path):
    out = tmp_path / "run"
    p = dfsph("run", "hydrostatic", *TINY, "--steps", "4", "--device", "cpu", "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    assert sorted(f.name for f in (out / "snapshots").iterdir()) == ["snapshots.vtk.series", "step_000000004.npz", "step_000000004.vtk"]
    assert json.loads((out / "summary.json").read_text())["snapshots"] == {"steps": [4], "formats": ["vtk", "npz"]}


def test_run_with_format_none_writes_summary_and_series_but_no_particles(tmp_path):
    out = tmp_path / "run"
    p = dfsph("run", "hydrostatic", *TINY, "--steps", "3", "--snapshot-every", "1", "--format", "none",
              "--device", "cpu", "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    assert not (out / "snapshots").exists()
    assert json.loads((out / "summary.json").read_text())["snapshots"] == {"steps": [], "formats": []}
    assert len(list(csv.DictReader(open(out / "series.csv")))) == 3


def test_run_writes_snapshots_every_k_steps_in_each_format(tmp_path):
    out = tmp_path / "run"
    p = dfsph("run", "hydrostatic", *TINY, "--steps", "7", "--snapshot-every", "3", "--format", "vtk,ply,npz",
              "--device", "cpu", "--out", str(out), "--quiet", "-v")
    assert p.returncode == 0, p.stderr
    assert any("Module" in line and "load on device" in line for line in p.stderr.splitlines()), "-v shows Warp's module loads"
    assert json.loads(p.stdout)["steps"] == 7  # ... on stderr: stdout stays one JSON line
    snaps = out / "snapshots"
    for step in (3, 6, 7):  # every 3rd step and the last
        npz = np.load(snaps / f"step_{step:09d}.npz", allow_pickle=False)
        vtk = meshio.read(snaps / f"step_{step:09d}.vtk")
        ply = meshio.read(snaps / f"step_{step:09d}.ply")
        assert npz["x"].shape == (125, 3) and json.loads(str(npz["meta"]))["step"] == step
        # the same particles in each format: positions, velocity as a vector (VTK) or components (PLY), density
        np.testing.assert_allclose(vtk.points, npz["x"], rtol=1e-6)
        np.testing.assert_allclose(ply.points, npz["x"], rtol=1e-6)
        np.testing.assert_allclose(vtk.point_data["velocity"], npz["v"], rtol=1e-6)
        np.testing.assert_allclose(ply.point_data["vy"], npz["v"][:, 1], rtol=1e-6)
        np.testing.assert_allclose(vtk.point_data["rho"], npz["rho"], rtol=1e-6)
        assert vtk.cells[0].type == "vertex" and len(vtk.cells[0].data) == 125  # points ParaView draws
    index = json.loads((snaps / "snapshots.vtk.series").read_text())
    dt = json.loads((out / "summary.json").read_text())["dt"]
    assert [f["name"] for f in index["files"]] == [f"step_{s:09d}.vtk" for s in (3, 6, 7)]
    assert [f["time"] for f in index["files"]] == pytest.approx([3 * dt, 6 * dt, 7 * dt])


def _cuda_driver_loads() -> bool:
    import ctypes

    for name in ("libcuda.so", "libcuda.so.1"):
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            pass
    return False


def test_cpu_run_keeps_warps_cuda_driver_warning_off_stderr_unless_verbose(tmp_path):
    from server.warp_log import CUDA_DRIVER_WARNING

    quiet = dfsph("run", "dam_break_small", "--steps", "2", "--out", str(tmp_path / "quiet"), "--quiet")
    assert quiet.returncode == 0, quiet.stderr
    assert CUDA_DRIVER_WARNING not in quiet.stderr and "Warp" not in quiet.stderr, quiet.stderr
    verbose = dfsph("run", "dam_break_small", "--steps", "2", "--out", str(tmp_path / "verbose"), "--quiet", "-v")
    assert verbose.returncode == 0, verbose.stderr
    assert "initialized:" in verbose.stderr, verbose.stderr  # Warp's banner, on stderr ...
    assert json.loads(verbose.stdout)["steps"] == 2  # ... so stdout stays one JSON line
    if not _cuda_driver_loads():  # -v keeps what Warp says about the missing driver
        assert CUDA_DRIVER_WARNING in verbose.stderr, verbose.stderr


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


@pytest.mark.parametrize("args, needle", [(["--format", "vtk,obj"], "formats are"), (["--snapshot-every", "-2"], "whole number")])
def test_bad_snapshot_options_are_refused_before_running(tmp_path, args, needle):
    p = dfsph("run", "hydrostatic", *args, "--device", "cpu", "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and needle in p.stderr and not (tmp_path / "o").exists()


def test_memory_estimate_refuses_before_allocating(tmp_path):
    # 6×6×4 m at 1.45 cm: ~47 M particles, ~26 GB in fp64 with 44 + 40 list slots: more than this machine has, refused before allocating
    p = dfsph("run", "dam_break", "--set", "scene.spacing=0.0145", "--set", "backend.precision=fp64", "--set", "backend.boundary_storage=lists",
              "--set", "backend.max_fluid_neighbors=44", "--set", "backend.max_boundary_neighbors=40",
              "--device", "cpu", "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "GiB" in p.stderr and not (tmp_path / "o").exists()


def test_a_list_longer_than_one_array_can_index_is_refused_clearly(tmp_path):
    # 600 M particles: a stored list's row (n × 4 bytes) past 2^31, whatever the memory; --max-particles lifts the cap
    # the free memory sets, so the list's limit is what refuses it
    p = dfsph("run", "dam_break", "--set", "scene.spacing=0.0062", "--steps", "1", "--max-particles", "1000000000", "--device", "cpu",
              "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "2^31" in p.stderr and "536,870,911" in p.stderr and not (tmp_path / "o").exists()


def test_run_refuses_more_fluid_than_its_max_particles_or_the_free_memory(tmp_path):
    p = dfsph("run", "hydrostatic", *TINY, "--steps", "1", "--max-particles", "100", "--device", "cpu", "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "125 fluid particles, more than the limit of 100" in p.stderr and not (tmp_path / "o").exists()
    # 2.25 G particles: past what the host's free memory holds, said with its basis
    p = dfsph("run", "dam_break", "--set", "scene.spacing=0.004", "--device", "cpu", "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "the device's free memory holds (90% of" in p.stderr and "GiB free on cpu" in p.stderr


def test_scenes_lists_kinds_and_presets():
    p = dfsph("scenes")
    assert p.returncode == 0
    d = json.loads(p.stdout)
    assert {"dam_break", "immersed_sphere", "hydrostatic"} <= set(d["kinds"])
    assert "dam_break_288k" in d["presets"] and d["kinds"]["immersed_sphere"]["fields"]["radius"]["default"] == 0.5


def test_serve_log_has_no_warp_module_lines(tmp_path):
    import os
    import signal
    import socket
    import time
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = open(tmp_path / "serve.log", "w+")  # noqa: SIM115
    proc = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--data", str(tmp_path / "data"),
                             "--device", "cpu", "--no-viewer", "--demo", "--log-level", "warning"],
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # the demo job past its first steps: every kernel module loaded
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/jobs/1", timeout=2) as r:
                    if json.loads(r.read())["step"] >= 5:
                        break
            except OSError:
                pass
            time.sleep(0.3)
        else:
            raise AssertionError("the demo job did not start")
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(60)
    log.seek(0)
    text = log.read()
    assert "queued demo job 1" in text
    assert not [line for line in text.splitlines() if "Module" in line or "Kernel cache" in line], text
    assert "CUDA driver" not in text, text


def _laughs() -> str:
    """A few hundred bytes of YAML whose aliases nest to 10^9 values (the billion laughs)."""
    text, prev = 'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n', "a"
    for k in "bcdefghi":
        text += f"{k}: &{k} [" + ",".join(["*" + prev] * 10) + "]\n"
        prev = k
    return text


@pytest.mark.parametrize("name, body, needle", [
    ("laughs.yaml", _laughs(), "expands to more than"),
    ("tiny.yaml", "spacing: 1.0e-300\ncontainer: {type: box, lo: [0, 0, 0], hi: [1, 1, 1]}\n"
                  "fluids: [{shape: {type: box, lo: [0, 0, 0], hi: [0.5, 0.5, 0.5]}}]\n", "particles"),
    ("inf.yaml", "container: {type: box, lo: [0, 0, 0], hi: [1, .inf, 1]}\n", "finite"),
    ("binary.yaml", b"spacing: 0.1\n\xff\xfe\x00garbage".decode("latin-1"), "not UTF-8"),
])
def test_a_bad_scene_file_is_one_line_and_exit_2_in_bounded_time(tmp_path, name, body, needle):
    f = tmp_path / name
    f.write_bytes(body.encode("latin-1") if name == "binary.yaml" else body.encode())
    p = dfsph("run", str(f), "--steps", "1", "--device", "cpu", "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    lines = [line for line in p.stderr.splitlines() if line.startswith("dfsph:")]
    assert len(lines) == 1 and needle in lines[0], p.stderr
    assert not (tmp_path / "o").exists()


def test_a_utf16_scene_file_runs(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("spacing: 0.1\ncontainer: {type: box, lo: [0, 0, 0], hi: [0.5, 0.5, 0.5]}\n"
                 "fluids: [{shape: {type: box, lo: [0, 0, 0], hi: [0.5, 0.3, 0.5]}}]\n", encoding="utf-16")
    p = dfsph("run", str(f), "--steps", "1", "--device", "cpu", "--out", str(tmp_path / "o"), "--quiet")
    assert p.returncode == 0, p.stderr
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["particles"]["fluid"] == 5 * 3 * 5


def test_dfsph_bench_keeps_warps_start_quiet_too(tmp_path):
    p = dfsph("bench", "defaults", "--size", "small", "--device", "cpu", "--case", "tank_small_default", "--out", str(tmp_path / "r.jsonl"))
    assert p.returncode == 0, p.stderr
    assert "CUDA driver" not in p.stderr and (tmp_path / "r.jsonl").exists()


def test_run_of_an_open_domain_whose_fluid_all_falls_out_ends_done_or_fails_as_its_failure_policy_says(tmp_path):
    from tests.test_open_domain import falling_blob

    scene = tmp_path / "blob.json"
    scene.write_text(json.dumps(falling_blob(200)))
    p = dfsph("run", str(scene), "--device", "cpu", "--out", str(tmp_path / "end"), "--quiet")
    assert p.returncode == 0, p.stderr
    s = json.loads((tmp_path / "end" / "summary.json").read_text())
    assert s["status"] == "done" and s["ended_early"]["reason"] == "every fluid particle left the domain"
    assert s["ended_early"]["step"] == s["steps"] < 200 and s["particles"]["fluid"] == 0
    p = dfsph("run", str(scene), "--set", "failure.when_empty=fail", "--device", "cpu", "--out", str(tmp_path / "fail"), "--quiet")
    assert p.returncode == 3 and "every fluid particle left the domain" in p.stderr
    s = json.loads((tmp_path / "fail" / "summary.json").read_text())
    assert s["status"] == "failed" and "ended_early" not in s and s["failure"]["step"] == s["steps"] + 1
