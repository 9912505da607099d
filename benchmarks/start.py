"""The start of a run as a user meets it, in fresh processes: what the interpreter, the imports and Warp's start cost,
`dfsph run` from its process start to its first step and to its end, and a job on a running `dfsph serve` from its
POST to done (issue 29: ≤ 3.5 s for `dfsph run dam_break_288k --time 5`, ≤ 2.0 s for the job on a running server).

- `import_times`: `python -c CODE` for each of IMPORTS, `repeats` fresh interpreters each: the median wall time;
- `cli_run`: `python -m server.cli run JOB.json` (the case's job: the same spec as its preset) after `warmup`
  unmeasured runs (a cold kernel cache compiles there): the process's wall time from its launch to its exit, and
  from its `summary.json` (`wall_s`) the seconds from the process start to the first step's end, the set-up, the first
  step, the other steps and the files; `exit_s` is from its JSON line to its exit (the interpreter's and Warp's teardown);
- `server_job`: `dfsph serve` started once (no viewer), then `jobs` jobs of the case's spec posted one after the
  other: the first job's POST→done (the process's first job: its kernels built and loaded), the later ones' median.

The HTTP client is the standard library's, so that only the server's own packages are needed on the GPU host.
"""

from __future__ import annotations

import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

from .harness import ROOT, Measured
from .measures import Context, Metric

# what each fresh interpreter runs (`import_times`); `dfsph run` imports the last one's modules before its set-up
IMPORTS = {
    "interpreter": "pass",
    "import_warp": "import warp",
    "warp_start": "import warp; warp.config.log_level = warp.LOG_WARNING; warp.init()",
    "import_cli": "import server.cli",
    "import_run": "import server.cli, server.runner, server.specs, solver",
}


def _env() -> dict:
    return os.environ | {"PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _wall(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=ROOT, env=_env(), check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=600)
    return time.perf_counter() - t0


def import_times(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    out = []
    for name, code in IMPORTS.items():
        walls = [_wall([sys.executable, "-c", code]) for _ in range(s.get("repeats", 5))]
        out.append((f"{name}_s", Measured.of(walls), "s", "lower"))
    return out


def _job(spec: dict, s: dict) -> dict:
    """The case's job: its scene and groups, and its length (`steps` or `time`)."""
    job = {k: v for k, v in spec.items() if k != "settings" and v not in (None, {})}
    return job | ({"steps": s["steps"]} if "steps" in s else {"time": s["time"]})


def _dfsph_run(job_file: Path, out: Path, device: str, extra: list[str] = (), timeout_s: float = 600) -> dict:
    """One `dfsph run` process (`extra`: more of its options): its wall time from launch to exit, its JSON line's
    arrival, and its summary."""
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen([sys.executable, "-m", "server.cli", "run", str(job_file), "--device", device, "--out", str(out), "--quiet", *extra],
                             cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=err, text=True)
        line = p.stdout.readline()
        t_line = time.perf_counter()
        p.stdout.close()
        code = p.wait(timeout_s)
        t_exit = time.perf_counter()
        if code != 0:
            err.seek(0)
            raise RuntimeError(f"dfsph run exited {code}: {err.read().decode(errors='replace')[-2000:]}")
    summary = json.loads((out / "summary.json").read_text())
    if summary["status"] != "done":
        raise RuntimeError(f"dfsph run ended {summary['status']}: {summary.get('failure')}")
    return {"wall": t_exit - t0, "exit": t_exit - t_line, "line": json.loads(line), "summary": summary}


def cli_run(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    with tempfile.TemporaryDirectory(prefix="dfsph-start-") as tmp:
        job_file = Path(tmp) / "job.json"
        job_file.write_text(json.dumps(_job(spec, s)))
        for k in range(s.get("warmup", 1)):
            _dfsph_run(job_file, Path(tmp) / f"warm{k}", ctx.device)
        runs = [_dfsph_run(job_file, Path(tmp) / f"run{k}", ctx.device) for k in range(s.get("repeats", 3))]
    stages = [r["summary"]["wall_s"] for r in runs]
    out = [("wall_s", Measured.of([r["wall"] for r in runs]), "s", "lower"),
           ("wall_s_min", min(r["wall"] for r in runs), "s", "lower")]
    if all(st.get("process_to_first_step") is not None for st in stages):
        out.append(("process_to_first_step_s", Measured.of([st["process_to_first_step"] for st in stages]), "s", "lower"))
    out += [(f"{stage}_s", Measured.of([st[stage] for st in stages]), "s", "lower") for stage in ("setup", "first_step", "steps", "write")]
    out += [("exit_s", Measured.of([r["exit"] for r in runs]), "s", "lower"),
            ("steps", runs[0]["line"]["steps"], "", ""), ("ms_per_step_median", Measured.of([r["line"]["ms_per_step_median"] for r in runs]), "ms", "lower"),
            ("fluid_particles", runs[0]["line"]["particles"]["fluid"], "", "")]
    return out


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _request(url: str, body: dict | None = None) -> dict:
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"} if data else {})
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


def _serve(data: Path, port: int, device: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--data", str(data), "--device", device,
                             "--no-viewer", "--log-level", "warning"], cwd=ROOT, env=_env())
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        try:
            _request(f"http://127.0.0.1:{port}/health")
            return proc
        except (urllib.error.URLError, ConnectionError, OSError):
            if proc.poll() is not None:
                raise RuntimeError(f"dfsph serve exited {proc.returncode}") from None
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError("dfsph serve did not come up")


def _post_to_done(base: str, job: dict, poll_s: float) -> tuple[float, dict]:
    t0 = time.perf_counter()
    job_id = _request(f"{base}/jobs", job)["id"]
    while (j := _request(f"{base}/jobs/{job_id}"))["status"] in ("queued", "running"):
        time.sleep(poll_s)
    wall = time.perf_counter() - t0
    if j["status"] != "done":
        raise RuntimeError(f"job {job_id} ended {j['status']}: {j.get('failure_reason')}")
    return wall, j


def server_job(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    job, port = _job(spec, s), _free_port()
    base = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory(prefix="dfsph-start-") as data:
        server = _serve(Path(data), port, ctx.device)
        try:
            done = [_post_to_done(base, job, s.get("poll_s", 0.01)) for _ in range(s.get("jobs", 3))]
        finally:
            server.terminate()
            server.wait(30)
    first, rest = done[0], done[1:] or done[:1]
    return [("post_to_done_first_s", first[0], "s", "lower"), ("post_to_done_s", Measured.of([w for w, _ in rest]), "s", "lower"),
            ("run_s", Measured.of([j["ended"] - j["started"] for _, j in rest]), "s", "lower"),
            ("queued_s", statistics.median(j["started"] - j["created"] for _, j in rest), "s", "lower"),
            ("steps", rest[0][1]["step"], "", "")]


MEASURES = {"import_times": import_times, "cli_run": cli_run, "server_job": server_job}
