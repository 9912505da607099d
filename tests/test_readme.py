"""Every command in README.md runs as written on a fresh clone.

The convention (also stated at the end of the README): every fenced ```bash block is a set of
commands a reader runs from the repository root, and this test runs them on a copy of the working
tree (tracked and untracked, not ignored, files; the test's own venv stands in for `.venv`, so
nothing is installed):

- lines starting with `docker` are checked, not run (no Docker engine on CI): the compose file they
  name exists and defines the service they name;
- `make test`, `make check` and `make pictures` are skipped: they run the tests (this one among them);
- `make serve` / `dfsph serve` are started in the background, `/health` must answer, then stopped;
- blocks that call `curl` run as one bash script against a real `dfsph serve` started here (on a
  free port: `127.0.0.1:8000` is rewritten to it), with a token, as on the GPU host; what they
  download is then read back. Skipped, with the reason, when the branch has no server/app.py yet;
- any other line runs with bash and must exit 0.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
HAS_SERVER = (ROOT / "server" / "app.py").exists()
NO_SERVER = "server/app.py is not on this branch yet (issue 4): the server commands are checked after the merge"
DEFAULT_API = "127.0.0.1:8000"
TOKEN = "readme-test-token"

FENCE = re.compile(r"^```([\w-]*)[^\n]*\n(.*?)^```[ \t]*$", re.M | re.S)


# ---------------------------------------------------------------- extraction

def bash_blocks() -> list[str]:
    return [body for lang, body in FENCE.findall(README.read_text()) if lang in ("bash", "sh", "shell")]


def logical_lines(block: str) -> list[str]:
    """Commands of a block: continuation lines and lines inside an open quote joined; comments dropped."""
    out, buf = [], ""
    for raw in block.splitlines():
        if not buf and (not raw.strip() or raw.lstrip().startswith("#")):
            continue
        buf = f"{buf}\n{raw}" if buf else raw
        if buf.endswith("\\"):
            continue
        try:
            shlex.split(buf, comments=True)
        except ValueError:  # an open quote: the command goes on
            continue
        out.append(buf)
        buf = ""
    assert not buf, f"unterminated command in README: {buf!r}"
    return out


def words(line: str) -> list[str]:
    return shlex.split(line.replace("\\\n", " "), comments=True)


def kind(line: str) -> str:
    w = words(line)
    prog = Path(w[0]).name if w else ""
    if prog == "docker":
        return "docker"
    if w[:1] == ["make"] and w[1:2] in (["test"], ["check"], ["pictures"]):  # the test runs themselves
        return "make-test"
    if w[:2] == ["make", "serve"] or (prog == "dfsph" and w[1:2] == ["serve"]):
        return "serve"
    return "run"


def all_lines() -> list[tuple[int, str]]:
    return [(i, line) for i, b in enumerate(bash_blocks()) for line in logical_lines(b)]


def is_api_block(block: str) -> bool:
    return any(words(line)[:1] == ["curl"] or "$(curl" in line for line in logical_lines(block))


# ---------------------------------------------------------------- a fresh clone-like copy

def _tree_files() -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, capture_output=True, check=True)
        return [f for f in out.stdout.decode().split("\0") if f and (ROOT / f).is_file()]
    except (OSError, subprocess.CalledProcessError):
        skip = {".git", ".venv", "data", "runs", "__pycache__", ".pytest_cache", ".ruff_cache"}
        return [str(p.relative_to(ROOT)) for p in ROOT.rglob("*") if p.is_file() and not skip & set(p.relative_to(ROOT).parts)]


@pytest.fixture(scope="module")
def clone(tmp_path_factory):
    """A copy of the working tree with a `.venv` that is this test's venv (up to date for make)."""
    dst = tmp_path_factory.mktemp("clone")
    for f in _tree_files():
        (dst / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, dst / f)
    prefix = Path(sys.prefix)
    if prefix == Path(sys.base_prefix):
        pytest.skip("the test must run inside a venv (as `make test` does) to stand in for .venv")
    venv = dst / ".venv"
    venv.mkdir()
    shutil.copy(prefix / "pyvenv.cfg", venv / "pyvenv.cfg")
    for name in ("bin", "lib", "lib64", "include"):
        if (prefix / name).exists():
            (venv / name).symlink_to(prefix / name)
    old = time.time() - 60
    os.utime(dst / "pyproject.toml", (old, old))
    (venv / ".installed").touch()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("DFSPH_", "PYTEST_"))}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = str(dst)
    env.pop("VIRTUAL_ENV", None)
    # make must see the install as done: otherwise it would create a venv through the symlinks
    q = subprocess.run(["make", "-q", ".venv/.installed"], cwd=dst, env=env, capture_output=True)
    assert q.returncode == 0, "make would reinstall .venv in the copy; refusing to run README commands"
    return dst, env


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_in_use(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def wait_health(port: int, proc: subprocess.Popen, timeout: float = 180.0) -> dict:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"the server exited with {proc.returncode} before answering /health")
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2) as r:
                if r.status == 200:
                    return json.loads(r.read())
        except OSError:
            pass
        time.sleep(0.3)
    raise AssertionError(f"no /health on port {port} within {timeout} s")


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    for sig, wait in ((signal.SIGINT, 30), (signal.SIGTERM, 10), (signal.SIGKILL, 10)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(wait)
            return
        except subprocess.TimeoutExpired:
            continue


# ---------------------------------------------------------------- what the README must say

def test_readme_opens_with_the_two_commands():
    text = README.read_text()
    first_section = text.index("\n## ")
    head_blocks = [body.strip() for lang, body in FENCE.findall(text[:first_section]) if lang == "bash"]
    assert head_blocks == ["make serve", "make test"]
    intro = text[:text.index("```")]
    sentences = [s for s in re.split(r"(?<=[.!?])\s+", intro.split("\n", 1)[1].strip()) if s]
    assert 2 <= len(sentences) <= 4, "what the lab is, in about three sentences"


def test_readme_covers_viewer_api_results_and_layers():
    text = README.read_text()
    assert "http://127.0.0.1:8080" in text, "the viewer URL"
    api = "\n".join(b for b in bash_blocks() if is_api_block(b))
    assert re.search(r"-X POST \S*/jobs\b", api)
    assert re.search(r"-X PATCH \S*/jobs/\$\w+/params", api)
    assert re.search(r"-X POST \S*/experiments\b", api)
    assert re.search(r"/jobs/\$\w+/export\?format=vtk", api)
    results = text[text.index("## Measured results against the paper"):]
    assert re.search(r"^\|.*paper.*\|\n\|[ -|]+\|$", results, re.M), "a results table header"
    assert "](benchmarks/results/)" in results
    layers = text[text.index("## Layers"):]
    for layer in ("solver/", "server/", "static/"):
        assert layer in layers


def test_readme_links_point_into_the_repository():
    for target in re.findall(r"\]\(([^)#]+)\)", README.read_text()):
        if re.match(r"\w+://", target):
            continue
        if target.startswith("benchmarks/results") and not (ROOT / "benchmarks" / "results").exists():
            continue  # committed by the GPU benchmark runs
        assert (ROOT / target).exists(), f"README links to missing {target}"


def test_readme_make_targets_exist():
    makefile = (ROOT / "Makefile").read_text()
    for _, line in all_lines():
        w = words(line)
        if w[:1] == ["make"]:
            for target in [t for t in w[1:] if not t.startswith("-") and "=" not in t]:
                if target == "serve" and not HAS_SERVER:
                    continue
                assert re.search(rf"^{re.escape(target)}\s*:", makefile, re.M), f"`make {target}`: no such target"


def _make_serve_line(*args: str, env: dict | None = None) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PORT", "VIEWER_PORT")} | (env or {})
    r = subprocess.run(["make", "-n", "serve", *args], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    return next(words(line) for line in r.stdout.splitlines() if " serve " in f"{line} ")


@pytest.mark.parametrize("args, env, ports", [
    ((), None, ("8000", "8080")),
    (("PORT=8001", "VIEWER_PORT=8081"), None, ("8001", "8081")),
    ((), {"PORT": "8002", "VIEWER_PORT": "8082"}, ("8002", "8082")),
])
def test_make_serve_takes_its_ports_from_make_or_the_environment(args, env, ports):
    w = _make_serve_line(*args, env=env)
    assert (w[w.index("--port") + 1], w[w.index("--viewer-port") + 1]) == ports, w
    assert "make serve PORT=8001 VIEWER_PORT=8081" in README.read_text()


def test_readme_docker_commands_name_real_files_and_services():
    docker_lines = [line for _, line in all_lines() if kind(line) == "docker"]
    assert docker_lines, "the README shows the GPU host with compose"
    for line in docker_lines:
        w = words(line)
        assert w[1] == "compose", line
        f = w[w.index("-f") + 1]
        services = yaml.safe_load((ROOT / f).read_text())["services"]
        sub = next(x for x in w[w.index("-f") + 2:] if not x.startswith("-"))
        assert sub in ("up", "down", "logs", "ps", "build", "pull", "restart", "stop", "exec", "run"), line
        named = [x for x in w[w.index(sub) + 1:] if not x.startswith("-")]
        assert all(s in services for s in named), f"{line}: unknown service in {named}"


# ---------------------------------------------------------------- running them

@pytest.mark.slow
def test_readme_plain_commands_run(clone):
    """Every line that is not docker, make test, a server or a curl block runs and exits 0."""
    dst, env = clone
    ran = 0
    for block in bash_blocks():
        if is_api_block(block):
            continue
        lines = [line for line in logical_lines(block) if kind(line) == "run"]
        if not lines:
            continue
        script = "set -euo pipefail\n" + "\n".join(lines) + "\n"
        r = subprocess.run(["bash", "-c", script], cwd=dst, env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, f"README commands failed:\n{script}\nstdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}"
        ran += len(lines)
    assert ran >= 1  # the token export of the GPU-host section


@pytest.mark.slow
@pytest.mark.skipif(not HAS_SERVER, reason=NO_SERVER)
def test_readme_serve_commands_start_the_lab(clone):
    dst, env = clone
    serves = [line for _, line in all_lines() if kind(line) == "serve"]
    assert serves
    for line in serves:
        w = words(line)
        port = int(w[w.index("--port") + 1]) if "--port" in w else 8000
        if port_in_use(port):
            pytest.skip(f"port {port} is taken on this machine; `{line}` needs it")
        log = open(dst / f"serve-{port}.log", "w+")  # noqa: SIM115
        proc = subprocess.Popen(["bash", "-c", line], cwd=dst, env=env, stdout=log, stderr=subprocess.STDOUT,
                                start_new_session=True)
        try:
            health = wait_health(port, proc)
            assert "device" in health, health
        except AssertionError:
            log.seek(0)
            raise AssertionError(f"`{line}`:\n{log.read()[-4000:]}") from None
        finally:
            stop(proc)
            log.close()
        assert proc.poll() is not None, f"`{line}` did not stop"


@pytest.fixture(scope="module")
def api_server(clone):
    if not HAS_SERVER:
        pytest.skip(NO_SERVER)
    dst, env = clone
    port = free_port()
    data = dst / "api-data"
    log = open(dst / "api-server.log", "w+")  # noqa: SIM115
    argv = [sys.executable, "-m", "server.cli", "serve", "--host", "127.0.0.1", "--port", str(port), "--data", str(data), "--device", "cpu"]
    proc = subprocess.Popen(argv, cwd=dst, env={**env, "DFSPH_TOKEN": TOKEN}, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        wait_health(port, proc)
    except AssertionError:
        stop(proc)
        log.seek(0)
        raise AssertionError(log.read()[-4000:]) from None
    yield port, proc, log
    stop(proc)
    log.close()


@pytest.mark.slow
def test_readme_api_examples_run_against_a_real_server(clone, api_server):
    dst, env = clone
    port, proc, log = api_server
    blocks = [b for b in bash_blocks() if is_api_block(b)]
    assert blocks
    downloaded = []
    for block in blocks:
        assert DEFAULT_API in block, "the examples address the default API port"
        script = "set -euo pipefail\n" + block.replace(DEFAULT_API, f"127.0.0.1:{port}")
        r = subprocess.run(["bash", "-c", script], cwd=dst, env={**env, "DFSPH_TOKEN": TOKEN}, capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            log.seek(0)
            raise AssertionError(f"README block failed (rc {r.returncode}):\n{block}\nstdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}\n"
                                 f"server log:\n{log.read()[-3000:]}")
        downloaded += [w[w.index("-o") + 1] for w in map(words, logical_lines(block)) if "-o" in w]
        if "format=md" in block:
            table = [row for row in r.stdout.splitlines() if row.startswith("|")]
            assert len(table) >= 3, f"an experiment table: {r.stdout}"
    assert proc.poll() is None, "the server is still up"
    # what the examples downloaded reads back
    for name in downloaded:
        path = dst / name
        assert path.exists() and path.stat().st_size > 0, name
        if name.endswith(".vtk"):
            import meshio

            mesh = meshio.read(path)
            assert len(mesh.points) > 0 and mesh.points.shape[1] == 3
        if name.endswith(".csv"):
            lines = path.read_text().splitlines()
            assert len(lines) > 1 and "step" in lines[0].split(",")


@pytest.mark.slow
def test_readme_api_examples_need_the_token_on_a_guarded_server(clone, api_server):
    """The examples' Authorization header is what makes them work on the GPU host; without it: 401."""
    port, _, _ = api_server
    block = next(b for b in bash_blocks() if is_api_block(b))
    body = re.search(r"-d '(\{.*?\})'", block, re.S).group(1)
    req = urllib.request.Request(f"http://127.0.0.1:{port}/jobs", data=body.encode(), method="POST", headers={"Content-Type": "application/json"})
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(req, timeout=10)
    assert e.value.code == 401


def test_readme_json_blocks_are_valid_solver_parameters():
    # the recipes the README recommends are real settings: a renamed or out-of-range field fails here
    from solver.config import SolverParams

    blocks = [body for lang, body in FENCE.findall(README.read_text()) if lang == "json"]
    assert blocks
    for body in blocks:
        params = SolverParams.model_validate(json.loads(body))
        assert params.model_dump(exclude_unset=True) == json.loads(body)
