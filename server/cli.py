"""`dfsph`: run a scene (`dfsph run`), list the scenes (`dfsph scenes`), serve the lab (`dfsph serve`)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from solver.errors import SolverError


def _cmd_run(args) -> int:
    from .runner import run_job
    from .specs import build_spec

    spec = build_spec(args.scene, args.set or [], steps=args.steps, time=args.time)
    summary = run_job(spec, args.device, Path(args.out), progress=not args.quiet)
    brief = {k: summary.get(k) for k in ("status", "steps", "ms_per_step_median", "density_error_mean", "particles")}
    print(json.dumps(brief, default=float))
    if summary.get("status") == "failed":
        print(f"dfsph: {summary['failure']['reason']} (step {summary['failure']['step']})", file=sys.stderr)
        return 3
    return 0


def _cmd_scenes(args) -> int:
    from solver.scenes import describe

    print(json.dumps(describe(), indent=2, default=list))
    return 0


DEMO_JOB = {"scene": "dam_break_small", "steps": 400, "snapshot_interval": 20}


def _cmd_serve(args) -> int:
    import uvicorn

    from .app import create_app
    from .security import is_loopback
    from .specs import build_spec

    token = args.token or os.environ.get("DFSPH_TOKEN") or None
    if not is_loopback(args.host) and not token:
        print(f"dfsph: binding {args.host} (not loopback) needs a token: --token or DFSPH_TOKEN", file=sys.stderr)
        return 2
    kw = {} if args.max_particles is None else {"max_particles": args.max_particles}
    ray_address = args.ray if args.ray is not None else (os.environ.get("DFSPH_RAY_ADDRESS") or None)
    if ray_address is not None:
        try:
            import ray  # noqa: F401
        except ImportError:
            print("dfsph: --ray needs Ray: pip install 'dfsph-lab[ray]'", file=sys.stderr)
            return 2
        kw["ray_address"] = ray_address
        kw["ray_options"] = {"gpus_per_job": args.ray_gpus_per_job, "small_job_gpus": args.ray_small_job_gpus,
                             "small_job_particles": args.ray_small_job_particles}
    app = create_app(args.data, device=args.device, token=token, max_steps=args.max_steps,
                     keep_days=args.keep_days, keep_jobs=args.keep_jobs, **kw)
    if ray_address is not None:
        print(f"dfsph: jobs run on the Ray cluster at {ray_address} (docs/ray.md)", file=sys.stderr)
    if app.state.store.write_error:
        try:  # stderr may be a file on the same full disk
            print(f"dfsph: the store in {os.path.abspath(args.data)} cannot write ({app.state.store.write_error}): "
                  "jobs and results can be read, but nothing can be queued, changed or run until it can (see /health)",
                  file=sys.stderr, flush=True)
        except OSError:
            pass
    if args.demo:
        spec = build_spec(DEMO_JOB["scene"], steps=DEMO_JOB["steps"])
        job_id = app.state.manager.submit(spec, snapshot_interval=DEMO_JOB["snapshot_interval"])
        print(f"dfsph: queued demo job {job_id} ({DEMO_JOB['scene']}, {DEMO_JOB['steps']} steps)", file=sys.stderr)
    viewer = None
    if not args.no_viewer:
        from .viewer import start_viewer

        if not is_loopback(args.viewer_host):
            print(f"dfsph: the viewer binds {args.viewer_host}: it has no authentication, publish its port with care", file=sys.stderr)
        # viser moves to the next free port silently when one is taken: /health reports the real one
        viewer = start_viewer(app, host=args.viewer_host, port=args.viewer_port)
        print(f"dfsph: 3D viewer on {viewer.url}", file=sys.stderr)
    print(f"dfsph: serving on http://{args.host}:{args.port} (dashboard at /, API docs at /docs), data in {os.path.abspath(args.data)}",
          file=sys.stderr)
    try:
        # one process, no reload: the worker thread inside owns the device
        uvicorn.run(app, host=args.host, port=args.port, workers=1, reload=False, log_level=args.log_level)
    finally:
        if viewer is not None:
            viewer.close()
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dfsph", description="DFSPH fluid-simulation lab")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run one scene to the end and write summary.json and series.csv")
    r.add_argument("scene", help="scene or preset name (see `dfsph scenes`)")
    r.add_argument("--set", action="append", metavar="NAME=VALUE", help="dotted job-spec setting, e.g. params.warm_start=off")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--steps", type=int, help="number of steps")
    g.add_argument("--time", type=float, help="simulated time [s]")
    r.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: the best present)")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_run)
    s = sub.add_parser("scenes", help="list the scenes, presets and their parameters")
    s.set_defaults(func=_cmd_scenes)
    v = sub.add_parser("serve", help="serve the lab: REST API and the worker that runs queued jobs")
    v.add_argument("--host", default="127.0.0.1", help="address to bind (not loopback: needs --token)")
    v.add_argument("--port", type=int, default=8000)
    v.add_argument("--data", default="data", help="data directory: SQLite store and result files (default ./data)")
    v.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: the best present)")
    v.add_argument("--token", default=None, help="bearer token for every mutating route (default: $DFSPH_TOKEN)")
    v.add_argument("--demo", action="store_true", help="queue a small demo dam break at start")
    v.add_argument("--max-particles", type=int, default=None, help="refuse jobs with more fluid particles than this")
    v.add_argument("--max-steps", type=int, default=None, help="refuse jobs with more steps than this")
    v.add_argument("--keep-days", type=float, default=None,
                   help="retention: delete the series and files of jobs that ended more than N days ago")
    v.add_argument("--keep-jobs", type=int, default=None,
                   help="retention: keep the series and files of only the N most recently ended jobs")
    v.add_argument("--viewer-host", default="127.0.0.1", help="address of the 3D viewer (viser; no authentication: keep it on loopback)")
    v.add_argument("--viewer-port", type=int, default=8080, help="port of the 3D viewer (the next free one if taken)")
    v.add_argument("--no-viewer", action="store_true", help="do not start the 3D viewer")
    v.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the jobs on a Ray cluster: 'auto' (the one `ray start` runs here), HOST:PORT, or none given: "
                        "a Ray instance of this host (default: $DFSPH_RAY_ADDRESS, else the embedded worker)")
    v.add_argument("--ray-gpus-per-job", type=float, default=float(os.environ.get("DFSPH_RAY_GPUS_PER_JOB", 1.0)),
                   help="GPUs a job holds on the cluster (default 1; $DFSPH_RAY_GPUS_PER_JOB)")
    v.add_argument("--ray-small-job-gpus", type=float, default=float(os.environ.get("DFSPH_RAY_SMALL_JOB_GPUS", 0) or 0) or None,
                   help="the share of a GPU a small job holds, e.g. 0.25 (default: as --ray-gpus-per-job; $DFSPH_RAY_SMALL_JOB_GPUS)")
    v.add_argument("--ray-small-job-particles", type=int, default=int(os.environ.get("DFSPH_RAY_SMALL_JOB_PARTICLES", 20_000)),
                   help="a job with fewer fluid particles than this is small (default 20000)")
    v.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    v.set_defaults(func=_cmd_serve)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except SolverError as e:
        print(f"dfsph: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
