"""The GPU host's runner: a suite split into parts that each fit one device call (10 minutes), by the cases' estimates.

    python -m benchmarks plan paper            # the parts, their estimated minutes, and the device command of each
    python -m benchmarks part paper 2/4 --out $OUT   # on the GPU host: part 2 of 4, rows into $OUT/<run>-part2of4.jsonl
    python -m benchmarks collect DIR           # here: file the rows a device call brought back under results/<suite>/
"""

from __future__ import annotations

import shutil
from pathlib import Path

from .cases import Case
from .rows import RESULTS, read

PART_BUDGET_S = 420.0  # of a call's 600 s: the rest for warp's unpacking, a slow start and estimates that run over
COMPILE_S = 60.0  # a fresh machine compiles each part's kernel modules once (in parallel) before its first case


def parts(cases: list[Case], budget_s: float = PART_BUDGET_S) -> list[list[Case]]:
    """Consecutive cases packed greedily into parts of at most `budget_s` estimated seconds (a case longer than the budget
    gets a part of its own); consecutive, so that cases sharing a settled state stay together."""
    out: list[list[Case]] = [[]]
    used = COMPILE_S
    for c in cases:
        if out[-1] and used + c.estimate_s > budget_s:
            out.append([])
            used = COMPILE_S
        out[-1].append(c)
        used += c.estimate_s
    return [p for p in out if p]


def estimate(part: list[Case]) -> float:
    return COMPILE_S + sum(c.estimate_s for c in part)


def device_command(suite: str, k: int, n: int, commit: str, first: bool) -> str:
    """The command of one device call (the `run` tool's `command`, carry [".device/p2"] after the stash call)."""
    setup = "bash .device/p2/install.sh && " if first else ""
    return (f"{setup}export PYTHONPATH=/tmp/site:$PWD DFSPH_COMMIT={commit} && "
            f"python3 -m benchmarks part {suite} {k}/{n} --device cuda:0 --out $OUT")


def collect(src: Path, root: Path = RESULTS) -> list[Path]:
    """Copy every rows file under `src` into results/<suite>/ (its suite read from its rows)."""
    done = []
    for f in sorted(Path(src).rglob("*.jsonl")):
        rows = read(f)
        if not rows:
            continue
        dest = root / rows[0].suite / f.name
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(f, dest)
        done.append(dest)
    return done
