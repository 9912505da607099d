"""The runs behind `solver.scene_file.CURVED_SHELL_OFFSET` (docs/solver.md, "The sphere's surface").

    python -m benchmarks.shell_offset_pool run OFFSET RADII [WINDOW]   e.g. `run 0.06 3,4,5 1.2`: rows to POOL
    python -m benchmarks.shell_offset_pool mean                        the pooled deficit from POOL's rows

Each run is the accuracy suite's CPU sphere (`sphere_cpu_R*d`: the default job, d = 0.1 m, 4 spacings of fluid around
it, settled 1.2 s) with the shell at R − (½ − OFFSET)·d and the mean F_y over WINDOW s. A mean force f·ρ0gV says the
fluid acts on a sphere of radius R·f^(1/3), i.e. on one δ = OFFSET + (R/d)(1 − f^(1/3)) spacings inside the shell's
placement at R − d/2; the constant is the mean δ over the pool.
"""

import dataclasses
import re
import statistics
import sys
from pathlib import Path

from .rows import read
from .run import run_suite
from .suites import ACCURACY, SPHERE_CPU_SETTLE, SPHERE_CPU_WINDOW, sphere_in_tank

POOL = Path(__file__).parent / "results" / "accuracy" / "cpu-shell-offset-pool.jsonl"
TEMPLATE = next(c for c in ACCURACY if c.name == "sphere_cpu_R3d")


def case_name(rd: int, offset: float, window: float) -> str:
    return f"shell_pool_R{rd}d_offset{offset:g}_window{window:g}"


CASE_NAME = re.compile(r"shell_pool_R(\d+)d_offset([-\d.e]+)_window([\d.e]+)")  # case_name's inverse


def run(offset: float, radii: list[int], window: float = SPHERE_CPU_WINDOW, out: Path = POOL) -> None:
    cases = [dataclasses.replace(TEMPLATE, name=case_name(rd, offset, window), scene=sphere_in_tank(rd) | {"shell_offset": offset},
                                 settings=TEMPLATE.settings | {"t_end": SPHERE_CPU_SETTLE + window}) for rd in radii]
    run_suite("accuracy", cases, "paper", "cpu", out, ["shell_offset_pool", "run", str(offset), ",".join(map(str, radii)), str(window)])


def deficits(path: Path = POOL) -> list[tuple[str, float]]:
    """(case, δ in spacings) for every pooled run's mean F_y."""
    out = []
    for row in read(path):
        if row.metric.endswith(".fy_mean_over_buoyancy"):
            rd, offset, _ = CASE_NAME.fullmatch(row.case).groups()
            out.append((row.case, float(offset) + int(rd) * (1.0 - row.value ** (1.0 / 3.0))))
    return out


def main(argv: list[str]) -> int:
    if argv[:1] == ["run"] and len(argv) in (3, 4):
        run(float(argv[1]), [int(r) for r in argv[2].split(",")], float(argv[3]) if len(argv) == 4 else SPHERE_CPU_WINDOW)
        return 0
    if argv == ["mean"]:
        pool = deficits()
        for name, delta in pool:
            print(f"{name} {delta:.4f}")
        values = [delta for _, delta in pool]
        print(f"mean {statistics.mean(values):.4f} d, std {statistics.stdev(values):.4f} d, n {len(values)}")
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
