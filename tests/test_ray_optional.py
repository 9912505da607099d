"""Ray is an optional extra: the embedded worker runs without it, and `--ray` without it says how to get it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # each test starts a Python that imports the server

ROOT = Path(__file__).resolve().parents[1]

# a Python in which `import ray` fails, as in an install without the extra
NO_RAY = "import sys; sys.modules['ray'] = None\n"


def _run(code: str, timeout: float = 240) -> subprocess.CompletedProcess:
    env = os.environ | {"PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-c", NO_RAY + code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=timeout)


def test_the_embedded_worker_runs_a_job_without_ray(tmp_path):
    r = _run(f"""
import time
from fastapi.testclient import TestClient
from server.app import create_app
from tests.server_util import tiny, wait_status
with TestClient(create_app({str(tmp_path / 'data')!r}, device="cpu")) as c:
    a = c.post("/jobs", json=tiny(30)).json()["id"]
    print(wait_status(c, a, "done", 120)["summary"]["steps"], c.get("/health").json()["device"])
print("ray" in sys.modules and sys.modules["ray"] is not None)
""")
    assert r.returncode == 0, r.stderr[-3000:]
    assert " ".join(r.stdout.splitlines()[-2:]).split() == ["30", "cpu", "False"]  # (after Warp's banner)


def test_serve_ray_without_ray_says_how_to_install_it(tmp_path):
    r = _run(f"from server.cli import main; sys.exit(main(['serve', '--ray', '--data', {str(tmp_path)!r}, '--no-viewer']))")
    assert r.returncode == 2
    assert "pip install 'dfsph-lab[ray]'" in r.stderr


def test_a_numbered_gpu_is_refused_on_ray(tmp_path):
    """Ray gives each worker its GPU (as cuda:0 of that process): a numbered one would name another card or none."""
    import pytest

    from server.app import create_app
    from solver.errors import ConfigError

    with pytest.raises(ConfigError, match="GPU Ray assigns"):
        create_app(tmp_path / "data", device="cuda:1", ray_address="local")
    with pytest.raises(ValueError, match="gpus_per_job"):
        create_app(tmp_path / "data", device="cpu", ray_address="local", ray_options={"gpus_per_job": 1.5})
