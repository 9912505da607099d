"""`python -m benchmarks …` (also `dfsph bench …`).

    python -m benchmarks SUITE [--size small|paper] [--device cpu|cuda:0] [--case NAME ...] [--out DIR|FILE.jsonl]
                               [--compare FILE_OR_RUN]
    python -m benchmarks list                        the suites and their cases, with estimates
    python -m benchmarks compare OLD NEW             two rows files (or run names): the changes, regressions flagged
    python -m benchmarks report [--check]            README's results table and docs/results.md from the committed rows
    python -m benchmarks plan SUITE | part SUITE K/N --out DIR | collect DIR     the GPU host's runner (gpu.py)
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from . import gpu, report, rows, suites
from .cases import SIZES

COMMANDS = ("list", "compare", "report", "plan", "part", "collect", "import-legacy")


def _suite_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--size", choices=SIZES, default=None, help="paper (the GPU sizes) or small (seconds on a CPU); default: "
                   "paper on CUDA, small on the CPU")
    p.add_argument("--device", default=None, help="cpu, cuda, cuda:N (default: cuda:0 when there is one)")
    p.add_argument("--case", action="append", default=None, help="only this case (repeatable)")
    p.add_argument("--out", type=Path, default=None, help="a folder for the run's rows file, or the .jsonl file itself")
    p.add_argument("--compare", default=None, help="an earlier rows file or run name: print the changes, exit 1 on a regression")


def _size(a) -> str:
    from .harness import resolve_device

    return a.size or ("paper" if resolve_device(a.device).startswith("cuda") else "small")


def _report_changes(old_spec: str, new_rows: list[rows.Row], suite: str | None = None) -> int:
    old = rows.read(rows.find_run(old_spec, suite=suite))
    changes = rows.compare(old, new_rows)
    for what in ("card", "size"):
        a, b = {getattr(r, what) for r in old}, {getattr(r, what) for r in new_rows}
        if a != b:
            print(f"# note: the runs differ in {what} ({', '.join(sorted(a))} against {', '.join(sorted(b))}): their times do not compare")
    for c in changes:
        print(c.line())
    bad = [c for c in changes if c.verdict == "regressed"]
    print(f"# {len(changes)} metrics compared, {len(bad)} regressed beyond noise")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        print("suites: " + ", ".join(f"{k} ({v})" for k, v in suites.ABOUT.items()))
        return 0
    cmd = argv[0]
    if cmd in suites.SUITES:
        from .run import run_suite

        p = argparse.ArgumentParser(prog=f"python -m benchmarks {cmd}")
        _suite_args(p)
        a = p.parse_args(argv[1:])
        size = _size(a)
        path, new, failed = run_suite(cmd, suites.cases(cmd, a.case), size, a.device, a.out, argv)
        print(f"# {len(new)} rows -> {path}")
        code = 2 if failed else 0
        if a.compare:
            code = max(code, _report_changes(a.compare, new, suite=cmd))
        return code
    if cmd not in COMMANDS:
        print(f"unknown suite or command {cmd!r}: suites {', '.join(suites.SUITES)}; commands {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    p = argparse.ArgumentParser(prog=f"python -m benchmarks {cmd}")
    if cmd == "list":
        for name, cs in suites.SUITES.items():
            print(f"{name}: {suites.ABOUT[name]} — {len(cs)} cases, ~{sum(c.estimate_s for c in cs) / 60:.0f} min on an H100")
            for c in cs:
                print(f"  {c.name} [{c.measure}, ~{c.estimate_s:g} s] {c.about}")
        return 0
    if cmd == "compare":
        p.add_argument("old")
        p.add_argument("new")
        a = p.parse_args(argv[1:])
        return _report_changes(a.old, rows.read(rows.find_run(a.new)))
    if cmd == "report":
        p.add_argument("--check", action="store_true", help="only check that README and docs/results.md match the rows")
        a = p.parse_args(argv[1:])
        return report.main(check=a.check)
    if cmd == "import-legacy":
        from . import legacy_import

        return legacy_import.main()
    if cmd == "plan":
        p.add_argument("suite", choices=sorted(suites.SUITES))
        p.add_argument("--budget", type=float, default=gpu.PART_BUDGET_S)
        a = p.parse_args(argv[1:])
        ps = gpu.parts(suites.cases(a.suite), a.budget)
        head = subprocess.run(["git", "rev-parse", "--short=7", "HEAD"], capture_output=True, text=True).stdout.strip() or "unknown"
        print(f"# {a.suite}: {len(ps)} parts; device calls: first carry ['.device/p1'] `bash .device/p1/stash.sh`, then carry "
              "['.device/p2'] each part below; then `python -m benchmarks collect <files_at>`")
        for k, part in enumerate(ps, 1):
            print(f"# part {k}/{len(ps)}: ~{gpu.estimate(part) / 60:.1f} min, {len(part)} cases ({part[0].name} … {part[-1].name})")
            print(gpu.device_command(a.suite, k, len(ps), head, first=k == 1))
        return 0
    if cmd == "part":
        from .run import run_suite

        p.add_argument("suite", choices=sorted(suites.SUITES))
        p.add_argument("which", help="K/N: part K of N")
        p.add_argument("--budget", type=float, default=gpu.PART_BUDGET_S)
        _suite_args(p)
        a = p.parse_args(argv[1:])
        k, n = (int(v) for v in a.which.split("/"))
        ps = gpu.parts(suites.cases(a.suite), a.budget)
        if len(ps) != n:
            print(f"the suite splits into {len(ps)} parts now, not {n}: re-run `plan`", file=sys.stderr)
            return 2
        _, _, failed = run_suite(a.suite, ps[k - 1], _size(a), a.device, a.out, argv, suffix=f"-part{k}of{n}")
        return 2 if failed else 0
    if cmd == "collect":
        p.add_argument("src", type=Path)
        a = p.parse_args(argv[1:])
        for f in gpu.collect(a.src):
            print(f)
        return 0
    return 2
