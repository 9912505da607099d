"""Running a suite's cases: each measured through the harness, printed as `suite.case.metric value unit`, and appended as
rows to the run's file as soon as its case ends (so a run cut short keeps what it measured)."""

from __future__ import annotations

import re
import shlex
import sys
import time
import traceback
from pathlib import Path

from . import bodies, lab, loop_host, measures, size, start
from .cases import Case
from .harness import Machine, Measured, commit, now, resolve_device
from .rows import RESULTS, Row, write

MEASURES = measures.MEASURES | lab.MEASURES | bodies.MEASURES | start.MEASURES | size.MEASURES | loop_host.MEASURES


def run_name(size: str, machine: Machine) -> str:
    slug = re.sub(r"[^a-z0-9]+", "-", machine.card.lower()).strip("-")[:24] or "cpu"
    return f"{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}-{size}-{slug}"


def rows_of(case: Case, suite: str, metrics, machine: Machine, size: str, run: str, command: str, stamp: str) -> list[Row]:
    out = []
    for name, value, unit, better in metrics:
        m = value if isinstance(value, Measured) else Measured(float(value))
        out.append(Row(metric=f"{suite}.{case.name}.{name}", value=float(m.value), unit=unit or "1", noise=float(m.noise), repeats=m.repeats,
                       better=better, card=machine.card, driver=machine.driver, commit=stamp, command=command, date=now(),
                       device=machine.device, size=size, run=run, extra={"warp": machine.warp}))
    return out


def precompile(cases: list[Case], size: str, device: str) -> None:
    """Build each case's kernels on its small scene, then compile every module at once in parallel (a fresh GPU host has no
    kernel cache: compiled one by one as the cases first launch them, ~100 modules would take minutes of a 10-minute call)."""
    import os

    import warp as wp

    from solver import Simulation

    t0 = time.perf_counter()
    seen = set()
    for case in cases:
        full = case.at(size)
        spec = {k: v for k, v in full.items() if k not in ("settings", "params")} | {"scene": case.at("small")["scene"]}
        key = repr(sorted((k, repr(v)) for k, v in spec.items() if k != "scene")) + spec["scene"]["kind"]
        if key in seen:
            continue
        seen.add(key)
        try:
            Simulation(measures.job(spec), device=device).solver.build_kernels()  # a step builds each at its first launch
        except Exception:  # a case that cannot build fails in its own turn, with its reason
            pass
    wp.force_load(device=device, max_workers=os.cpu_count())
    print(f"# compiled the kernels of {len(seen)} configurations in {time.perf_counter() - t0:.0f} s", flush=True)


def run_suite(suite: str, cases: list[Case], size: str, device: str | None, out: Path | None, argv: list[str],
              suffix: str = "") -> tuple[Path, list[Row], int]:
    """Every case in order; returns the rows file (`out`, or `<run>.jsonl` in the folder `out`), the rows and the number
    of cases that raised."""
    device = resolve_device(device)
    machine = Machine.of(device)
    run = run_name(size, machine) + suffix
    path = out if out and out.suffix == ".jsonl" else (out or RESULTS / suite) / f"{run}.jsonl"
    run = path.stem  # a row's run names its file, which the results page links to (rows.py)
    command = "python -m benchmarks " + " ".join(shlex.quote(a) for a in argv)
    stamp = commit()
    ctx = measures.Context(device)
    print(f"# {suite} ({size}) on {machine.card} (driver {machine.driver}, warp {machine.warp}), commit {stamp} -> {path}", flush=True)
    if device.startswith("cuda"):
        precompile(cases, size, device)
    all_rows, failed = [], 0
    for case in cases:
        spec = case.at(size)
        t0 = time.perf_counter()
        try:
            settings = spec.pop("settings")
            metrics = MEASURES[case.measure](spec, settings, ctx)
        except Exception as e:  # one case failing must not lose the others' rows
            traceback.print_exc(file=sys.stderr)
            metrics = [("error", 1, "", "lower")]
            failed += 1
            print(f"{suite}.{case.name}: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
        metrics.append(("case_seconds", time.perf_counter() - t0, "s", ""))
        rows = rows_of(case, suite, metrics, machine, size, run, command, stamp)
        write(rows, path)
        all_rows += rows
        for r in rows:
            print(r.line(), flush=True)
    return path, all_rows, failed
