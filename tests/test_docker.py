"""docker/Dockerfile, docker/compose.yaml and docker/entrypoint.sh: what must hold on a GPU host.

No Docker engine runs on the test machines, so the files are parsed and checked against each other,
against the Makefile (same install) and the server's command line; the parts that can run without
Docker (the entrypoint's device choice, the health-check command) are run for real.
"""

from __future__ import annotations

import http.server
import json
import os
import re
import shlex
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DOCKER = ROOT / "docker"
DOCKERFILE = DOCKER / "Dockerfile"
COMPOSE = DOCKER / "compose.yaml"
ENTRYPOINT = DOCKER / "entrypoint.sh"
MAKEFILE = ROOT / "Makefile"


# ---------------------------------------------------------------- parsing helpers

def parse_dockerfile(path: Path) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) in order; continuation lines joined, comments dropped."""
    out, buf = [], ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not buf and (not line or line.startswith("#")):
            continue
        if buf and line.startswith("#"):
            continue
        if line.endswith("\\"):
            buf += line[:-1] + " "
            continue
        buf += line
        word, _, rest = buf.strip().partition(" ")
        out.append((word.upper(), rest.strip()))
        buf = ""
    assert not buf, "Dockerfile ends inside a continued line"
    return out


def instr(name: str) -> list[str]:
    return [args for word, args in parse_dockerfile(DOCKERFILE) if word == name]


def exec_form(args: str) -> list[str]:
    """An instruction's JSON (exec) form as a list; the shell form is not accepted where this is used."""
    value = json.loads(args)
    assert isinstance(value, list) and all(isinstance(a, str) for a in value), args
    return value


def dockerfile_env() -> dict[str, str]:
    env = {}
    for args in instr("ENV"):
        for tok in shlex.split(args):
            key, sep, val = tok.partition("=")
            assert sep, f"use ENV KEY=VALUE: {args}"
            env[key] = val
    return env


_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?:(:?[-?])([^}]*))?\}|\$([A-Za-z_][A-Za-z0-9_]*)")


def interpolate(text: str, env: dict[str, str]) -> str:
    """Compose's variable interpolation: ${V}, $V, ${V:-default}, ${V-default}, ${V:?error}, ${V?error}."""

    def sub(m):
        name = m.group(1) or m.group(4)
        op, arg = m.group(2), m.group(3)
        val = env.get(name)
        if op in (":-", "-"):
            if val is None or (op == ":-" and val == ""):
                return arg
            return val
        if op in (":?", "?"):
            if val is None or (op == ":?" and val == ""):
                raise KeyError(f"{name}: {arg}")
            return val
        return val or ""

    return _VAR.sub(sub, text.replace("$$", "\0")).replace("\0", "$")


def compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text())


def service() -> dict:
    services = compose()["services"]
    default = {name: s for name, s in services.items() if not s.get("profiles")}
    assert list(default) == ["lab"], "one service without a profile: the lab"
    return default["lab"]


def cmd() -> list[str]:
    (args,) = instr("CMD")
    return exec_form(args)


def cmd_option(name: str) -> str:
    c = cmd()
    assert name in c, f"CMD has no {name}: {c}"
    return c[c.index(name) + 1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------- compose.yaml

def test_compose_reserves_an_nvidia_gpu():
    devices = service()["deploy"]["resources"]["reservations"]["devices"]
    gpus = [d for d in devices if d.get("driver") == "nvidia" and "gpu" in d.get("capabilities", [])]
    assert gpus, devices
    for d in gpus:
        count = d.get("count", d.get("device_ids"))
        assert count == "all" or (isinstance(count, int) and count >= 1) or isinstance(count, list), d


def test_compose_builds_the_dockerfile_from_the_repository_root():
    build = service()["build"]
    context = (COMPOSE.parent / build["context"]).resolve()
    assert context == ROOT
    assert (context / build["dockerfile"]).resolve() == DOCKERFILE
    # the whole repository is the build context: the local venv and data must stay out of it
    ignore = DOCKER / "Dockerfile.dockerignore"
    if not ignore.exists():
        ignore = ROOT / ".dockerignore"
    patterns = {p.strip().rstrip("/") for p in ignore.read_text().splitlines() if p.strip() and not p.startswith("#")}
    assert {".venv", "data", ".git"} <= patterns, patterns


def test_compose_keeps_the_data_dir_in_a_named_volume():
    data_dir = cmd_option("--data")
    declared = compose().get("volumes") or {}
    mounts = {}
    for v in service()["volumes"]:
        if isinstance(v, str):
            src, _, rest = v.partition(":")
            mounts[rest.split(":")[0]] = (src, "volume" if src in declared else "bind")
        else:
            mounts[v["target"]] = (v.get("source"), v.get("type", "volume"))
    assert data_dir in mounts, f"{data_dir} not mounted: {mounts}"
    src, kind = mounts[data_dir]
    assert kind == "volume" and src in declared, f"{data_dir} must be a named volume declared at top level, got {src} ({kind})"
    assert not (declared[src] or {}).get("external"), "the volume is created by compose"
    # the image declares the same directory as a volume and makes it writable by its user
    assert any(data_dir in (json.loads(a) if a.startswith("[") else a.split()) for a in instr("VOLUME"))


def _published_ports(env: dict[str, str]) -> list[tuple[str, int, int]]:
    out = []
    for p in service()["ports"]:
        if isinstance(p, dict):
            out.append((interpolate(str(p.get("host_ip", "")), env), int(p["published"]), int(p["target"])))
            continue
        parts = interpolate(str(p), env).split(":")
        assert len(parts) == 3, f"publish as HOST_IP:HOST:CONTAINER, got {p!r}"
        out.append((parts[0], int(parts[1]), int(parts[2].split("/")[0])))
    return out


def test_compose_publishes_the_api_and_viewer_on_loopback_only_by_default():
    env = {"DFSPH_TOKEN": "x"}
    ports = _published_ports(env)
    assert {ip for ip, _, _ in ports} == {"127.0.0.1"}, ports
    targets = {t for _, _, t in ports}
    exposed = {int(p.split("/")[0]) for args in instr("EXPOSE") for p in args.split()}
    assert targets == exposed == {int(cmd_option("--port")), 8080}, (targets, exposed)
    assert "network_mode" not in service(), "host networking would bypass the loopback publishing"


def test_compose_takes_the_token_from_the_environment():
    environment = service()["environment"]
    if isinstance(environment, list):
        environment = dict(e.split("=", 1) for e in environment)
    raw = str(environment["DFSPH_TOKEN"])
    assert "DFSPH_TOKEN" in raw and raw.startswith("$"), f"token must come from the environment, got {raw!r}"
    assert interpolate(raw, {"DFSPH_TOKEN": "s3cret"}) == "s3cret"
    try:
        unset = interpolate(raw, {})
    except KeyError:
        unset = None  # ${DFSPH_TOKEN:?...}: compose refuses to start without it
    assert unset in (None, ""), "no token baked into the compose file"
    # nothing else carries a secret literal
    assert "token" not in json.dumps(service().get("command", "")).lower()


def test_compose_restarts_the_lab():
    assert service()["restart"] in ("unless-stopped", "always")


# ---------------------------------------------------------------- Dockerfile

def test_dockerfile_base_is_a_small_python_image_matching_requires_python():
    (base,) = instr("FROM")
    m = re.fullmatch(r"python:(\d+)\.(\d+)-slim(-\w+)?", base.split()[0])
    assert m, f"a python:X.Y-slim base, got {base}"
    req = re.search(r'requires-python\s*=\s*">=(\d+)\.(\d+)"', (ROOT / "pyproject.toml").read_text())
    assert (int(m[1]), int(m[2])) >= (int(req[1]), int(req[2]))
    caps = set(dockerfile_env()["NVIDIA_DRIVER_CAPABILITIES"].split(","))
    assert {"compute", "utility"} <= caps or "all" in caps


def test_dockerfile_runs_as_a_created_non_root_user():
    users = instr("USER")
    assert users, "no USER: the server would run as root"
    user = users[-1].split(":")[0]
    assert user not in ("root", "0")
    assert any(re.search(rf"(useradd|adduser)\b.*\b{re.escape(user)}\b", r) for r in instr("RUN")), f"user {user} is never created"
    assert any(re.search(rf"chown\b.*\b{re.escape(user)}\b.*{re.escape(cmd_option('--data'))}", r) for r in instr("RUN")), \
        "the data dir must be writable by the user"


def test_dockerfile_health_check_hits_health_on_the_api_port():
    (hc,) = instr("HEALTHCHECK")
    assert "CMD" in hc
    probe = exec_form(hc[hc.index("CMD") + 3:].strip())
    assert probe[0] in ("python", "python3")
    assert f"http://127.0.0.1:{cmd_option('--port')}/health" in " ".join(probe)


def _serve(status: int):
    class H(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            code = status if self.path == "/health" else 404
            self.send_response(code)
            self.send_header("Content-Type", "application/json")
            self.end_headers()
            self.wfile.write(b'{"status": "ok"}')

        def log_message(self, *a):
            pass

    srv = http.server.HTTPServer(("127.0.0.1", 0), H)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv


def test_dockerfile_health_check_command_really_probes():
    (hc,) = instr("HEALTHCHECK")
    probe = exec_form(hc[hc.index("CMD") + 3:].strip())
    probe[0] = sys.executable
    port = cmd_option("--port")

    def run_on(p):
        argv = [a.replace(f"127.0.0.1:{port}", f"127.0.0.1:{p}") for a in probe]
        return subprocess.run(argv, capture_output=True, timeout=30).returncode

    ok, sick = _serve(200), _serve(503)
    try:
        assert run_on(ok.server_address[1]) == 0
        assert run_on(sick.server_address[1]) != 0
        assert run_on(free_port()) != 0  # nothing listening
    finally:
        ok.shutdown()
        sick.shutdown()


def test_dockerfile_serves_on_all_interfaces_with_token_and_exposes_ports():
    c = cmd()
    assert c[:2] == ["dfsph", "serve"]
    assert cmd_option("--host") == "0.0.0.0"
    assert "--token" not in c, "the token comes from DFSPH_TOKEN, not the image"
    entry = exec_form(instr("ENTRYPOINT")[-1])
    # the entrypoint is the script from docker/, installed into the image
    assert any("docker/entrypoint.sh" in r and entry[0].split("/")[-1] in r for r in instr("RUN") + instr("COPY")), entry


# ---------------------------------------------------------------- same install as the Makefile

def _makefile_install() -> list[list[str]]:
    """The commands of the Makefile's install recipe (the $(STAMP) target), tokenised."""
    lines = MAKEFILE.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if re.match(r"^\$\(STAMP\)\s*:", line))
    cmds = []
    for line in lines[start + 1:]:
        if not line.startswith("\t"):
            break
        tokens = shlex.split(line.strip())
        if tokens and tokens[0] != "touch":
            cmds.append(tokens)
    return cmds


def _normalise(tokens: list[str], variables: dict[str, str]) -> list[str]:
    out = []
    for t in tokens:
        for k, v in variables.items():
            t = t.replace(k, v)
        if t in ("python", "python3", "<py>"):
            t = "<python>"
        t = re.sub(r"^\.\[[^\]]*\]$", ".", t)  # extras (test, bench) are for development only
        out.append(t)
    return out


def test_dockerfile_installs_the_project_as_the_makefile_does():
    make_cmds = _makefile_install()
    assert any("pip" in c[0] and "install" in c for c in make_cmds), make_cmds
    make_vars = {"$(BIN)": "<venv>/bin", "$(VENV)": "<venv>", "$(PY)": "<py>"}
    expected = [_normalise(c, make_vars) for c in make_cmds]
    venv = dockerfile_env()["VENV"]
    docker_vars = {"${VENV}": "<venv>", "$VENV": "<venv>", venv: "<venv>"}
    runs = [[_normalise(shlex.split(part), docker_vars) for part in r.split("&&")] for r in instr("RUN")]
    assert any(
        seq[i:i + len(expected)] == expected for seq in runs for i in range(len(seq))
    ), f"no RUN in the Dockerfile does the Makefile's install {expected}; RUNs: {runs}"
    # the venv is the one the image's PATH uses, so `dfsph` and `python` in CMD/HEALTHCHECK are the project's
    assert dockerfile_env()["PATH"].split(":")[0] == f"{venv}/bin"


# ---------------------------------------------------------------- entrypoint: GPU or CPU fallback

def _entrypoint(args, env_extra=None, path_first=None):
    env = {k: v for k, v in os.environ.items() if not k.startswith("DFSPH_")}
    env["PATH"] = os.pathsep.join(([str(path_first)] if path_first else []) + [str(Path(sys.executable).parent), env.get("PATH", "")])
    env["DFSPH_DRY_RUN"] = "1"
    env.update(env_extra or {})
    return subprocess.run(["sh", str(ENTRYPOINT), *args], capture_output=True, text=True, env=env, timeout=120)


def test_entrypoint_is_a_valid_executable_script():
    assert os.access(ENTRYPOINT, os.X_OK)
    assert ENTRYPOINT.read_text().startswith("#!/bin/sh")
    assert subprocess.run(["sh", "-n", str(ENTRYPOINT)]).returncode == 0


def test_entrypoint_detects_the_device_with_warp_here():
    """On this machine: the real Warp decides; on a CPU-only machine it falls back to the CPU and says so."""
    import warp as wp

    expected = "cuda" if wp.get_cuda_device_count() > 0 else "cpu"
    r = _entrypoint(cmd())
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().split() == cmd() + ["--device", expected]
    if expected == "cpu":
        assert "no GPU visible: running on the CPU (slow)" in r.stderr
    # default command when none is given is the image's CMD
    assert _entrypoint([]).stdout.strip().split() == cmd() + ["--device", expected]


def _fake_python(tmp_path, body):
    d = tmp_path / "bin"
    d.mkdir()
    py = d / "python"
    py.write_text(f"#!/bin/sh\n{body}\n")
    py.chmod(0o755)
    return d


def test_entrypoint_uses_cuda_when_warp_sees_a_gpu(tmp_path):
    r = _entrypoint(cmd(), path_first=_fake_python(tmp_path, 'echo "Warp banner"; echo 2'))
    assert r.stdout.strip().split()[-2:] == ["--device", "cuda"]
    assert "no GPU visible" not in r.stderr


def test_entrypoint_falls_back_to_cpu_when_warp_is_broken(tmp_path):
    r = _entrypoint(cmd(), path_first=_fake_python(tmp_path, "echo 'ImportError: libcuda' >&2; exit 1"))
    assert r.returncode == 0
    assert r.stdout.strip().split()[-2:] == ["--device", "cpu"]
    assert "no GPU visible: running on the CPU (slow)" in r.stderr


def test_entrypoint_respects_an_explicit_device(tmp_path):
    fake = _fake_python(tmp_path, "echo 0")
    r = _entrypoint(cmd(), env_extra={"DFSPH_DEVICE": "cuda:1"}, path_first=fake)
    assert r.stdout.strip().split()[-2:] == ["--device", "cuda:1"]
    r = _entrypoint(["dfsph", "serve", "--device", "cpu"], path_first=fake)
    assert r.stdout.strip().split() == ["dfsph", "serve", "--device", "cpu"]
    # other commands (a shell, `dfsph run ...`) pass through untouched
    r = _entrypoint(["dfsph", "run", "hydrostatic", "--steps", "5"], path_first=fake)
    assert r.stdout.strip().split() == ["dfsph", "run", "hydrostatic", "--steps", "5"]


def test_entrypoint_execs_the_command(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("DFSPH_")}
    r = subprocess.run(["sh", str(ENTRYPOINT), "sh", "-c", "echo pid-$$"], capture_output=True, text=True, env=env, timeout=30)
    assert r.returncode == 0 and r.stdout.startswith("pid-")


def test_server_cli_accepts_the_command_the_image_runs():
    """The image's CMD plus the entrypoint's --device must parse with the real `dfsph serve`."""
    from server import cli

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    if "serve" not in sub.choices:
        pytest.skip("`dfsph serve` is not on this branch yet (issue 4)")
    args = parser.parse_args(cmd()[1:] + ["--device", "cpu"])
    assert (str(args.host), int(args.port), str(args.data), args.device) == ("0.0.0.0", 8000, "/data", "cpu")
    # the viewer must be reachable through the published port too: it binds all interfaces of the
    # container (either following --host or through its own option) on the port compose publishes
    assert getattr(args, "viewer_host", None) in (None, "0.0.0.0"), "the viewer would bind the container's loopback only"
    assert int(getattr(args, "viewer_port", None) or 8080) == 8080


# ---------------------------------------------------------------- profile "ray": the lab as a Ray head, GPU workers

def test_ray_profile_workers_join_the_lab_on_the_compose_network_only():
    services = compose()["services"]
    workers = {n: s for n, s in services.items() if "ray" in (s.get("profiles") or [])}
    assert workers, "a service in profile ray"
    port = None
    for s in workers.values():
        start = " ".join(s.get("entrypoint") or []) + " " + " ".join(s.get("command") or [])
        m = re.search(r"--address=lab:(\d+)", start)
        assert m and "--block" in start, start
        port = int(m.group(1))
        assert "ports" not in s, "Ray's ports are not published on the host"
        devices = s["deploy"]["resources"]["reservations"]["devices"]
        assert any(d.get("driver") == "nvidia" and d.get("count") == "all" for d in devices)
        env = s["environment"]
        assert env["RAY_AUTH_MODE"] == "token" and "DFSPH_RAY_TOKEN" in env["RAY_AUTH_TOKEN"]
    assert service()["environment"]["RAY_AUTH_MODE"] == "token"
    # the head the entrypoint starts listens on the port the workers dial, dashboard on loopback
    refused = _entrypoint(cmd(), env_extra={"DFSPH_RAY_HEAD": "1", "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": ""})
    assert refused.returncode == 2 and "DFSPH_RAY_TOKEN" in refused.stderr  # workers could not join a head without it
    r = _entrypoint(cmd(), env_extra={"DFSPH_RAY_HEAD": "1", "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": "s3cret"})
    head, _, serve = r.stdout.strip().partition(" && ")
    assert f"--port={port}" in head.split() and "--dashboard-host=127.0.0.1" in head.split() and "--head" in head.split()
    assert serve.split() == cmd() + ["--ray", "auto"]  # no --device: each worker picks its own
    from server.cli import build_parser

    args = build_parser().parse_args(serve.split()[1:])
    assert args.ray == "auto" and args.device is None
