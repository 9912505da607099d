"""`dfsph`: run a scene (`dfsph run`), list the scenes (`dfsph scenes`)."""

from __future__ import annotations

import argparse
import json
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
