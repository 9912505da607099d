"""The start of a run as a user meets it, in fresh processes: what the interpreter, the imports and Warp's start cost,
`dfsph run` from its process start to its first step and to its end, and a job on a running `dfsph serve` from its
POST to done (issue 29: ≤ 3.5 s for `dfsph run dam_break_288k --time 5`, ≤ 2.0 s for the job on a running server).

- `import_times`: `python -c CODE` for each of IMPORTS, `repeats` fresh interpreters each: the median wall time;
- `cli_run`: `python -m server.cli run JOB.json` (the case's job: the same spec as its preset) after `warmup`
  unmeasured runs (a cold kernel cache compiles there): the process's wall time from its launch to its exit, and
  from its `summary.json` (`wall_s`) the seconds from the process start to the first step's end, the set-up, the first
  step, the other steps and the files; `exit_s` is from its JSON line to its exit (the interpreter's and Warp's teardown);
  `steps_device_s` is the device's own time of those other steps (the sum of `series.csv`'s `ms_total`, GPU events on
  the CUDA graph) and `steps_host_gap_s` what the steps stage took beyond it (the device idle between its steps);
- `server_job`: `dfsph serve` started once (no viewer), then `jobs` jobs of the case's spec posted one after the
  other: the first job's POST→done (the process's first job: its kernels built and loaded), the later ones' median;
  `device_s` is the sum of a later job's `ms_total` (its steps' device time) and `host_s` its run beyond that.

The processes and the HTTP client are benchmarks/processes.py's.
"""

from __future__ import annotations

import csv
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .cases import case_job
from .harness import ROOT, Measured
from .measures import Context, Metric
from .processes import dfsph_run, env, free_port, post_to_done, request, serve

# what each fresh interpreter runs (`import_times`); `dfsph run` imports the last one's modules before its set-up
IMPORTS = {
    "interpreter": "pass",
    "import_warp": "import warp",
    "warp_start": "import warp; warp.config.log_level = warp.LOG_WARNING; warp.init()",
    "import_cli": "import server.cli",
    "import_run": "import server.cli, server.runner, server.specs, solver",
}


def _wall(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, cwd=ROOT, env=env(), check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=600)
    return time.perf_counter() - t0


def import_times(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    out = []
    for name, code in IMPORTS.items():
        walls = [_wall([sys.executable, "-c", code]) for _ in range(s.get("repeats", 5))]
        out.append((f"{name}_s", Measured.of(walls), "s", "lower"))
    return out


def cli_run(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    with tempfile.TemporaryDirectory(prefix="dfsph-start-") as tmp:
        job_file = Path(tmp) / "job.json"
        job_file.write_text(json.dumps(case_job(spec, s)))
        for k in range(s.get("warmup", 1)):
            dfsph_run(job_file, Path(tmp) / f"warm{k}", ctx.device)
        runs = [dfsph_run(job_file, Path(tmp) / f"run{k}", ctx.device) for k in range(s.get("repeats", 3))]
        # the steps after the first (the `steps` stage): their device time from the rows' ms_total
        device = [sum(float(r["ms_total"]) for r in list(csv.DictReader((Path(tmp) / f"run{k}" / "series.csv").read_text().splitlines()))[1:])
                  / 1000 for k in range(len(runs))]
    stages = [r["summary"]["wall_s"] for r in runs]
    out = [("wall_s", Measured.of([r["wall"] for r in runs]), "s", "lower"),
           ("wall_s_min", min(r["wall"] for r in runs), "s", "lower")]
    if all(st.get("process_to_first_step") is not None for st in stages):
        out.append(("process_to_first_step_s", Measured.of([st["process_to_first_step"] for st in stages]), "s", "lower"))
    out += [(f"{stage}_s", Measured.of([st[stage] for st in stages]), "s", "lower") for stage in ("setup", "first_step", "steps", "write")]
    out += [("steps_device_s", Measured.of(device), "s", "lower"),
            ("steps_host_gap_s", Measured.of([st["steps"] - d for st, d in zip(stages, device)]), "s", "lower")]
    out += [("exit_s", Measured.of([r["exit"] for r in runs]), "s", "lower"),
            ("steps", runs[0]["line"]["steps"], "", ""), ("ms_per_step_median", Measured.of([r["line"]["ms_per_step_median"] for r in runs]), "ms", "lower"),
            ("fluid_particles", runs[0]["line"]["particles"]["fluid"], "", "")]
    return out


def server_job(spec: dict, s: dict, ctx: Context) -> list[Metric]:
    job, port = case_job(spec, s), free_port()
    base = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory(prefix="dfsph-start-") as data:
        server = serve(Path(data), port, ctx.device)
        try:
            done = [post_to_done(base, job, s.get("poll_s", 0.01)) for _ in range(s.get("jobs", 3))]
            device = [sum(r["ms_total"] for r in request(f"{base}/jobs/{j['id']}/series")) / 1000 for _, j in done]
        finally:
            server.terminate()
            server.wait(30)
    first, rest = done[0], done[1:] or done[:1]
    host = [j["ended"] - j["started"] - d for (_, j), d in zip(done, device)]  # each job's run beyond its steps' device time
    return [("post_to_done_first_s", first[0], "s", "lower"), ("post_to_done_s", Measured.of([w for w, _ in rest]), "s", "lower"),
            ("run_s", Measured.of([j["ended"] - j["started"] for _, j in rest]), "s", "lower"),
            ("queued_s", statistics.median(j["started"] - j["created"] for _, j in rest), "s", "lower"),
            ("device_s", Measured.of(device[1:] or device), "s", "lower"),
            ("host_s", Measured.of(host[1:] or host), "s", "lower"),
            ("steps", rest[0][1]["step"], "", "")]


MEASURES = {"import_times": import_times, "cli_run": cli_run, "server_job": server_job}
