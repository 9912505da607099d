"""Result rows: one measured number each, appended as JSON lines to `benchmarks/results/<suite>/<run>.jsonl`.

A row: `metric` (`suite.case.name`), `value`, `unit`, `noise` (half the spread of its repeats; 0 when unknown),
`repeats`, `better` (lower / higher / blank: which way is an improvement), `card`, `driver`, `commit`, `command`,
`date`, `device`, `size`, `run` (the file's stem) and, for figures imported from older result files, `source`.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
SUITE_DIRS = ("paper", "pareto", "stress", "scale", "lab", "accuracy", "defaults", "boundary", "bodies", "start", "size")  # the folders rows live in (older result files sit beside them)
REQUIRED = ("metric", "value", "unit", "card", "driver", "commit", "command", "date")


@dataclass
class Row:
    metric: str
    value: float
    unit: str  # "1" for a pure number
    card: str
    driver: str
    commit: str
    command: str
    date: str
    noise: float = 0.0
    repeats: int = 1
    better: str = ""
    device: str = ""
    size: str = ""
    run: str = ""
    source: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def suite(self) -> str:
        return self.metric.split(".", 1)[0]

    @property
    def case(self) -> str:
        return self.metric.split(".", 1)[1].rsplit(".", 1)[0]  # a case's name may hold dots (eta0.1), a metric's not

    def line(self) -> str:
        """`name.metric value unit` as printed while a suite runs."""
        noise = f" ± {self.noise:.3g}" if self.noise else ""
        return f"{self.metric} {self.value:.6g}{noise}" + ("" if self.unit == "1" else f" {self.unit}")


def write(rows: list[Row], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as f:
        for r in rows:
            f.write(json.dumps(asdict(r), default=float, allow_nan=True) + "\n")
    return path


def read(path: Path) -> list[Row]:
    out = []
    for line in Path(path).read_text().splitlines():
        if line.strip():
            d = json.loads(line)
            out.append(Row(**d))
    return out


def read_all(root: Path = RESULTS, suite: str | None = None) -> list[Row]:
    """Every committed row (of one suite), in file order."""
    dirs = [root / suite] if suite else [root / d for d in SUITE_DIRS]
    rows = []
    for d in dirs:
        for f in sorted(d.glob("*.jsonl")):
            for r in read(f):
                # the file it came from, where its run does not name it (rows of one run filed under another name)
                if not r.source and f.stem != r.run:
                    r.source = f"benchmarks/results/{d.name}/{f.name}"
                rows.append(r)
    return rows


def latest(rows: list[Row]) -> dict[str, Row]:
    """The newest row of each metric (by date; a later file wins a tie)."""
    best: dict[str, Row] = {}
    for r in rows:
        if r.metric not in best or r.date >= best[r.metric].date:
            best[r.metric] = r
    return best


def find_run(spec: str, root: Path = RESULTS, suite: str | None = None) -> Path:
    """A rows file by path, or by run name (its stem) under the suite's folder (any suite's without one)."""
    p = Path(spec)
    if p.is_file():
        return p
    where = suite or "*"
    hits = sorted(root.glob(f"{where}/{spec}.jsonl")) + sorted(root.glob(f"{where}/{spec}"))
    if not hits:
        raise FileNotFoundError(f"no rows file or run named {spec!r} under {root}")
    return hits[0]


@dataclass
class Change:
    metric: str
    old: float
    new: float
    unit: str  # "1" for a pure number
    noise: float
    verdict: str  # "regressed", "improved", "same", "" (no direction known)

    def line(self) -> str:
        rel = (self.new - self.old) / self.old * 100 if self.old else math.nan
        return f"{self.metric}: {self.old:.4g} -> {self.new:.4g} {self.unit} ({rel:+.1f} %, noise ±{self.noise:.2g}) {self.verdict}"


def compare(old: list[Row], new: list[Row], floor: float = 0.01) -> list[Change]:
    """Each metric in both: the change, and whether it is beyond noise. Noise: the larger half-spread of the two
    runs' repeats, at least `floor` of the old value (single repeats carry no spread of their own)."""
    o, n = latest(old), latest(new)
    out = []
    for m in sorted(set(o) & set(n)):
        if m.endswith(".case_seconds"):  # a case's own wall time (set-up, compilation): not a figure
            continue
        a, b = o[m], n[m]
        if not all(math.isfinite(v) for v in (a.value, b.value)):
            continue
        noise = max(a.noise, b.noise, floor * abs(a.value))
        d = b.value - a.value
        direction = b.better or a.better
        if abs(d) <= 2 * noise:
            verdict = "same"
        elif direction == "lower":
            verdict = "regressed" if d > 0 else "improved"
        elif direction == "higher":
            verdict = "regressed" if d < 0 else "improved"
        else:
            verdict = "changed"
        out.append(Change(m, a.value, b.value, b.unit, noise, verdict))
    return out
