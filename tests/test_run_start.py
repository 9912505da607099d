"""`dfsph run`'s start: it imports what its command needs and nothing of the server, starts Warp once, and builds
and loads only the kernels the scene launches (issue 29: the run's start-up is part of its wall time)."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

PROBE = Path(__file__).resolve().parent / "run_probe.py"
# what serving, viewing, plotting, Ray or the test tools import: a run needs none of it
SERVER_ONLY = ("fastapi", "starlette", "uvicorn", "viser", "ray", "matplotlib", "httpx", "trimesh", "sqlite3", "websockets")
UNIQUE = re.compile(r"_[0-9a-f]{8}$")  # the name Warp gives a kernel's own module (solver/config.py: module="unique")


def probe(tmp_path, *args) -> dict:
    report = tmp_path / "report.json"
    p = subprocess.run([sys.executable, str(PROBE), str(report), *args], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return json.loads(report.read_text())


def top_level(modules) -> set[str]:
    return {m.split(".")[0] for m in modules}


def test_run_imports_no_server_part_starts_warp_once_and_builds_only_what_it_launches(tmp_path):
    r = probe(tmp_path, "run", "dam_break_small", "--steps", "2", "--device", "cpu", "--out", str(tmp_path / "run"),
              "--quiet", "--format", "npz")
    found = top_level(r["modules"])
    assert not found & set(SERVER_ONLY), sorted(found & set(SERVER_ONLY))
    assert "meshio" not in found  # NPZ only: meshio is for VTK and PLY
    assert not any(m.startswith(("server.app", "server.store", "server.jobs", "server.viewer")) for m in r["modules"])
    assert r["runtimes"] == 1
    kernels = {name: loaded for name, loaded in r["warp_modules"].items() if UNIQUE.search(name)}
    assert len(kernels) >= 15  # the step's kernels: the probe sees them
    # every kernel the run built it launched: none of a feature it does not use (the random curve's shuffle, the sort
    # schedule's tick, the fused mask of the splishsplash warm start, the warm start's zeroing when it is on)
    assert all(kernels.values()), sorted(name for name, loaded in kernels.items() if not loaded)
    # a box tank and a box of fluid: no mesh or primitive query kernel is loaded
    assert not r["warp_modules"].get("solver.geometry.query", False)


def test_a_vtk_run_imports_meshio_and_still_no_server_part(tmp_path):
    r = probe(tmp_path, "run", "dam_break_small", "--steps", "1", "--device", "cpu", "--out", str(tmp_path / "run"), "--quiet")
    found = top_level(r["modules"])
    assert "meshio" in found and not found & set(SERVER_ONLY), sorted(found & set(SERVER_ONLY))
    assert (tmp_path / "run" / "snapshots" / "step_000000001.vtk").is_file()
    # imported behind the steps, on a thread of its own, not on the command's thread before its first step
    assert r["imported_on"] == {"meshio": "meshio-import"}


def test_a_snapshot_right_after_the_first_step_waits_for_the_import(tmp_path):
    import meshio

    probe(tmp_path, "run", "dam_break_small", "--steps", "2", "--device", "cpu", "--out", str(tmp_path / "run"), "--quiet",
          "--snapshot-every", "1", "--format", "vtk")
    files = sorted((tmp_path / "run" / "snapshots").glob("*.vtk"))
    assert [f.name for f in files] == ["step_000000001.vtk", "step_000000002.vtk"]
    assert all(len(meshio.read(f).points) == 2250 for f in files)  # dam_break_small's fluid, whole in each


def test_the_start_opens_only_a_cuda_device_that_exists():
    import warp as wp

    from server.start import cuda_device_of

    assert cuda_device_of("cpu") is None
    count = wp.get_cuda_device_count()
    assert cuda_device_of(None) == ("cuda:0" if count else None)
    assert cuda_device_of("cuda") == ("cuda:0" if count else None)
    assert cuda_device_of(f"cuda:{count}") is None  # past the last device: the command's own message says so
    assert cuda_device_of("cuda:x") is None


def test_a_missing_cuda_device_is_the_commands_message_not_the_starts(tmp_path):
    import warp as wp

    if wp.get_cuda_device_count() > 0:
        pytest.skip("a host with a CUDA device has one to open")
    p = subprocess.run([sys.executable, "-m", "server.cli", "run", "dam_break_small", "--steps", "1", "--device", "cuda",
                        "--out", str(tmp_path / "run"), "--quiet"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 2 and "no CUDA device is available" in p.stderr and "Traceback" not in p.stderr, p.stderr


@pytest.mark.gpu
def test_the_cuda_context_is_open_when_the_start_is_ready():
    import warp as wp

    if wp.get_cuda_device_count() == 0:
        pytest.skip("needs a CUDA device")
    # in a process of its own: this one's Warp has opened contexts already
    code = ("from server.start import Start\n"
            "s = Start(device='cuda:0')\n"
            "s._thread.join()\n"  # the start's thread alone, before the command touches Warp
            "import warp as wp\n"
            "print(wp.get_device('cuda:0').has_context)\n"
            "s.ready()\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0 and p.stdout.strip() == "True", p.stderr
