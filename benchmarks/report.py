"""The README's results table and docs/results.md, generated from the committed rows (`python -m benchmarks report`).

The README's table lies between `<!-- results:begin -->` and `<!-- results:end -->`; each of its rows below names the
metrics it shows, and its last column the cards, commits and files of the rows those figures come from. A cell
`{v[METRIC]:.2f}` is the newest row's value, `{p[METRIC]:.2f}` the same × 100 (a percentage), `{r[PATTERN]:.2f}` the range
(min–max) over the metrics matching a glob pattern, `{n[PATTERN]}` how many match.
"""

from __future__ import annotations

import fnmatch
import re
import string
import sys
from pathlib import Path

from . import suites
from .rows import RESULTS, Row, latest, read_all

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs" / "results.md"
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"

# (experiment, the paper's figure, our figure)
TABLE = [
    ("dam break 1.1 M, fp32, ms per step normalised to 12 + 2 iterations (one CUDA graph)", "295–318 ms (GTX 1070)",
     "**{v[scale.dam_x1.ms_per_step]:.2f} ms** ({v[scale.dam_x1_before_shared_fused.ms_per_step]:.2f} before shared boundary "
     "storage, the fused mask and verify_at_cap off)"),
    ("device memory per fluid particle, 1.1 M (pool growth)", "—",
     "**{v[scale.dam_x1.device_bytes_per_particle]:.0f} B** (shared boundary storage; "
     "{v[scale.dam_x1_boundary_lists.device_bytes_per_particle]:.0f} B with separate lists)"),
    ("dam break 288 k, fp32, same normalisation", "—", "{v[scale.dam_288k.ms_per_step]:.2f} ms"),
    ("the whole 5 s of the 288 k dam break, same normalisation (Table 1)", "31.6 s (RTX 2070 Super), 84 s (GTX 1070)",
     "{v[paper.t1_vec4_fp32.five_s_from_median_step]:.1f} s from the median step; {v[paper.t1_whole_5s.wall_s]:.2f} s of steps "
     "measured ({v[paper.t1_whole_5s.wall_s_with_setup]:.2f} s with set-up), {v[paper.t1_whole_5s.lost_max]:.0f} particles lost"),
    ("the whole 5 s of the 288 k dam break, free (the paper's thresholds)", "31.6 s (RTX 2070 Super)",
     "`filtered` + `warm_start_clamp = 1`, `max_ejected = 10`: **{v[stress.thrown_5s_max_ejected_10.finished_runs]:.0f} of "
     "{v[stress.thrown_5s_max_ejected_10.runs]:.0f} runs finish**, {v[stress.thrown_5s_max_ejected_10.wall_s_with_setup_min]:.2f}–"
     "{v[stress.thrown_5s_max_ejected_10.wall_s_with_setup_max]:.2f} s wall with set-up (the first run of a call compiles), "
     "≤ {v[stress.thrown_5s_max_ejected_10.ejected_max]:.0f} thrown; SPlisHSPlasH's warm start under the strict rule "
     "{v[stress.thrown_5s_splishsplash_strict.finished_runs]:.0f} of {v[stress.thrown_5s_splishsplash_strict.runs]:.0f}"),
    ("one density iteration at 1.1 M against its memory-traffic floor (0.129 ms: 336 B/particle at 2 988 GB/s)", "—",
     "{v[scale.density_iteration_1m.us_per_iteration]:.0f} µs, **{v[scale.density_iteration_1m.over_floor]:.2f}×** "
     "(prediction + apply + stop test, its kernels' durations)"),
    ("Table 2, 1.1 M, solver only (no neighbour phase), xyz / morton / hilbert, sorted lists", "294.7 / 302.8 / 285.7 ms (GTX 1070)",
     "{v[paper.t2_xyz_sorted.solver_only_ms]:.2f} / {v[paper.t2_morton_sorted.solver_only_ms]:.2f} / "
     "{v[paper.t2_hilbert_sorted.solver_only_ms]:.2f} ms"),
    ("Table 4, 1.1 M fp32, direct / table / table_const", "317.7 / 401.9 / 317.1 ms (GTX 1070)",
     "{v[paper.t4_direct_fp32.ms_per_step]:.2f} / {v[paper.t4_table_fp32.ms_per_step]:.2f} / {v[paper.t4_table_const_fp32.ms_per_step]:.2f} ms"),
    ("0.1–10 M scaling: ns per particle per step (pinned, lists)", "—",
     "{r[scale.dam_x*.ns_per_particle_step]:.2f} ns over {n[scale.dam_x*.ns_per_particle_step]} sizes"),
    ("sphere at rest, no warm start, η = 0.01 %, η^v = 0.1 %, min 5 divergence iterations: std F_y", "4 N",
     "**{p[paper.rest_off_free*.fy_std_over_buoyancy]:.2f} %** of ρ0gV in {n[paper.rest_off_free*.fy_std_over_buoyancy]} "
     "freely settled states, mean {r[paper.rest_off_free*.fy_mean_over_buoyancy]:.3f} ρ0gV, {v[paper.rest_off_free1.ms_per_step]:.2f} ms/step"),
    ("sphere at rest, SPlisHSPlasH warm start, same thresholds: std F_y", "2512 N (≈ 50 %)",
     "{p[paper.t7_splishsplash_eta0.01_etav0.1_mindiv1.fy_std_over_buoyancy]:.1f} % "
     "({v[paper.t7_splishsplash_eta0.01_etav0.1_mindiv1.fy_std_N]:.0f} N), {v[paper.t7_splishsplash_eta0.01_etav0.1_mindiv1.ms_per_step]:.2f} ms/step"),
    ("sphere at rest, `filtered` with a minimum of 12 density iterations", "—",
     "{p[paper.filtered_min_filtered_eta0.01_etav0.1_mindens12.fy_std_over_buoyancy]:.1f} %, "
     "**{v[paper.filtered_min_filtered_eta0.01_etav0.1_mindens12.ms_per_step]:.2f} ms/step** "
     "({v[paper.filtered_min_filtered_eta0.01_etav0.1_mindens12.density_iterations]:.1f} iterations against "
     "{v[paper.t7_splishsplash_eta0.01_etav0.1_mindiv1.density_iterations]:.1f})"),
    ("**sphere at rest, `filtered` with `filter_blend = 0.01`, minimums 20 + 8, `warm_start_clamp = 1`** (issue #6's goal: ≤ 0.5 %, "
     "mean within 1 %, ≤ 1.3× SPlisHSPlasH's step)", "—",
     "**{p[paper.rest_calm_free*.fy_std_over_buoyancy]:.2f} %** in {n[paper.rest_calm_free*.fy_std_over_buoyancy]} freely settled "
     "states, mean {r[paper.rest_calm_free*.fy_mean_over_buoyancy]:.3f} ρ0gV, **{v[paper.rest_calm_free1.ms_per_step]:.2f} ms/step** "
     "against SPlisHSPlasH's {v[paper.rest_splishsplash_free1.ms_per_step]:.2f} ms ({p[paper.rest_splishsplash_free*.fy_std_over_buoyancy]:.0f} % "
     "in the same states); from a damped state {p[paper.rest_calm_damped1.fy_std_over_buoyancy]:.2f} %"),
    ("**sphere at rest, a job that sets nothing** (`dfsph run immersed_sphere`, settling included)", "—",
     "**{p[defaults.sphere_default.fy_std_over_buoyancy]:.2f} %**, mean {v[defaults.sphere_default.fy_mean_over_buoyancy]:.3f} "
     "ρ0gV, **{v[defaults.sphere_default.ms_per_step]:.2f} ms/step** against SPlisHSPlasH's "
     "{v[defaults.sphere_splishsplash.ms_per_step]:.2f} ms ({p[defaults.sphere_splishsplash.fy_std_over_buoyancy]:.1f} %)"),
    ("Table 7, minimum divergence iterations 1 / 2 / 3 / 5 (SPlisHSPlasH form, η = 0.01 %)", "49 / 2.9 / 2.2 / 3.6 %",
     "{p[paper.t7_splishsplash_eta0.01_etav0.1_mindiv1.fy_std_over_buoyancy]:.1f} / {p[paper.t7_splishsplash_eta0.01_etav0.1_mindiv2.fy_std_over_buoyancy]:.0f}"
     " / {p[paper.t7_splishsplash_eta0.01_etav0.1_mindiv3.fy_std_over_buoyancy]:.0f} / {p[paper.t7_splishsplash_eta0.01_etav0.1_mindiv5.fy_std_over_buoyancy]:.0f} %"),
    ("Tables 5–7 through `POST /experiments` (each job settled from scratch)", "see docs/results.md",
     "mean F_y {r[paper.api_*.fy_mean_over_buoyancy]:.3f} ρ0gV over {n[paper.api_*.fy_mean_over_buoyancy]} rows; off η = 0.01 %: "
     "**{p[paper.api_t*_off_eta0.01_etav0.1*.fy_std_over_buoyancy]:.2f} %**; splishsplash η = 0.01 %: "
     "{p[paper.api_t*_splishsplash_eta0.01_etav0.1*.fy_std_over_buoyancy]:.1f} %"),
    ("stress tests, 288 k dam break: largest stable Δt (off / splishsplash / filtered)", "—",
     "{v[stress.largest_dt_off.largest_stable_dt]:.0f} / {v[stress.largest_dt_splishsplash.largest_stable_dt]:.0f} / "
     "{v[stress.largest_dt_filtered.largest_stable_dt]:.0f} ms"),
    ("20 s of the 288 k dam break (Δt = 3 ms; adaptive Δt)", "—",
     "finished {v[stress.long_20s.finished_runs]:.0f} of 1, {v[stress.long_20s.lost_max]:.0f} particles lost "
     "({v[stress.long_20s_adaptive_dt.lost_max]:.0f} with adaptive Δt, {v[stress.long_20s_adaptive_dt.steps]:.0f} steps)"),
    ("worker step time, 5 clients polling series at 10 Hz", "—", "{v[lab.polling_5_clients.slowdown_percent]:+.1f} % (288 k dam break)"),
    ("step time with 0 / 1 / 5 viewers (1.1 M, streaming defaults, iterations pinned)", "—",
     "{v[lab.viewer_0_1_5.wall_ms_0_clients]:.2f} / {v[lab.viewer_0_1_5.wall_ms_1_clients]:.2f} / {v[lab.viewer_0_1_5.wall_ms_5_clients]:.2f} ms "
     "({v[lab.viewer_0_1_5.overhead_percent_1_clients]:+.1f} % / {v[lab.viewer_0_1_5.overhead_percent_5_clients]:+.1f} %)"),
]


# The README's short table: the headline figures, one short cell each; the full TABLE heads docs/results.md.
SHORT = [
    ("dam break 1.1 M, ms per step (12 + 2 iterations, one CUDA graph)", "295–318 ms (GTX 1070)",
     "**{v[scale.dam_x1.ms_per_step]:.2f} ms**"),
    ("device memory per fluid particle, 1.1 M", "—", "{v[scale.dam_x1.device_bytes_per_particle]:.0f} B"),
    ("the whole 5 s of the 288 k dam break, free (Table 1)", "31.6 s (RTX 2070 Super)",
     "{v[stress.thrown_5s_max_ejected_10.wall_s_with_setup_min]:.2f}–{v[stress.thrown_5s_max_ejected_10.wall_s_with_setup_max]:.2f} s"),
    ("sphere at rest, std F_y, no warm start", "4 N", "{p[paper.rest_off_free*.fy_std_over_buoyancy]:.2f} % of ρ0gV"),
    ("sphere at rest, std F_y, SPlisHSPlasH warm start", "2512 N (≈ 50 %)",
     "{p[paper.t7_splishsplash_eta0.01_etav0.1_mindiv1.fy_std_over_buoyancy]:.1f} %"),
    ("sphere at rest, std F_y, a job that sets nothing", "—",
     "**{p[defaults.sphere_default.fy_std_over_buoyancy]:.2f} %** at {v[defaults.sphere_default.ms_per_step]:.2f} ms/step"),
    ("sphere at rest, std F_y, `filtered` (blend 0.01, 20 + 8 iterations)", "—",
     "**{p[paper.rest_calm_free*.fy_std_over_buoyancy]:.2f} %** at {v[paper.rest_calm_free1.ms_per_step]:.2f} ms/step"),
]


def short_card(card: str) -> str:
    m = re.search(r"(H100|H200|A100|L40S?|RTX \w+|GTX \w+)", card)
    return m.group(1) if m else card


class _Rng:
    def __init__(self, vals):
        self.vals = vals

    def __format__(self, spec):
        lo, hi = min(self.vals), max(self.vals)
        return format(lo, spec) if format(lo, spec) == format(hi, spec) else f"{format(lo, spec)}–{format(hi, spec)}"


class Lookup:
    """The newest rows by metric, recording which a cell used."""

    def __init__(self, rows: dict[str, Row]):
        self.rows = rows
        self.used: list[Row] = []

    def match(self, pattern: str) -> list[Row]:
        hits = [self.rows[m] for m in sorted(self.rows) if fnmatch.fnmatchcase(m, pattern)]
        if not hits:
            raise KeyError(f"no committed row matches {pattern!r}")
        self.used += hits
        return hits

    def mapping(self, kind: str):
        lk = self

        class M:
            def __getitem__(self, key):
                hits = lk.match(key)
                vals = [h.value for h in hits]
                if kind == "v":
                    return vals[0]
                if kind == "p":
                    return vals[0] * 100 if len(vals) == 1 else _Rng([v * 100 for v in vals])
                if kind == "r":
                    return _Rng(vals)
                return len(vals)

        return M()

    def fill(self, template: str) -> str:
        return string.Formatter().vformat(template, (), {k: self.mapping(k) for k in "vprn"})


def provenance(used: list[Row]) -> str:
    cards = sorted({short_card(r.card) for r in used})
    commits = sorted({r.commit for r in used})
    files = sorted({r.source or f"benchmarks/results/{r.suite}/{r.run}.jsonl" for r in used})
    links = ", ".join(f"[{Path(f).name if Path(f).name != 'rows.json' else Path(f).parent.name}]({f})" for f in files[:3])
    more = f" +{len(files) - 3}" if len(files) > 3 else ""
    return f"{', '.join(cards)}, {' / '.join(commits)}, {links}{more}"


def full_table(rows: list[Row], prefix: str = "") -> str:
    """Every headline figure with the cards, commits and files of its rows (links relative to `prefix`)."""
    lk = Lookup(latest(rows))
    out = ["| experiment | paper (their GPU) | ours | card, commit, source |", "| --- | --- | --- | --- |"]
    for label, paper, cell in TABLE:
        lk.used = []
        out.append(f"| {label} | {paper} | {lk.fill(cell)} | {provenance(lk.used).replace('](benchmarks/', '](' + prefix + 'benchmarks/')} |")
    return "\n".join(out)


def readme_table(rows: list[Row]) -> str:
    lk = Lookup(latest(rows))
    out = ["| experiment | paper (their GPU) | ours | card |", "| --- | --- | --- | --- |"]
    for label, paper, cell in SHORT:
        lk.used = []
        filled = lk.fill(cell)
        out.append(f"| {label} | {paper} | {filled} | {', '.join(sorted({short_card(r.card) for r in lk.used}))} |")
    out += ["", "Every figure with its card, commit and result file: [docs/results.md](docs/results.md)."]
    return "\n".join(out)


def _fmt(v: float) -> str:
    return f"{v:.4g}" if abs(v) < 1e5 else f"{v:,.0f}"


def results_page(rows: list[Row]) -> str:
    """docs/results.md: per suite, every metric's newest row; the paper's figure beside ours where a case has one."""
    new = latest(rows)
    paper_of = {f"{s}.{c.name}.{m}": v for s, cs in suites.SUITES.items() for c in cs for m, v in c.paper.items()}
    L = ["# Measured results", "", "Generated by `python -m benchmarks report` from the rows under `benchmarks/results/<suite>/*.jsonl`; do not "
         "edit by hand. Each metric shows its newest row; `paper` is the seed paper's figure where the case has one (its cards: "
         "GTX 1070 / RTX 2070 Super for Table 1's seconds, GTX 1070 elsewhere; std F_y in N). How to run each suite: "
         "[benchmarks/README.md](../benchmarks/README.md).", "", "## Headline figures", "", full_table(rows, "../"), ""]
    beside = [(m, v) for m, v in paper_of.items() if m in new]
    if beside:
        L += ["## The paper's figures beside ours", "", "| case | metric | paper | ours | card, commit |", "|---|---|---|---|---|"]
        for m, v in beside:
            r = new[m]
            case, metric = m.split(".", 1)[1].rsplit(".", 1)  # case names may hold dots (eta0.1); metric names do not
            L.append(f"| {case} | {metric} | {_fmt(v)} | {_fmt(r.value)} {'' if r.unit == '1' else r.unit} | {short_card(r.card)}, {r.commit} |")
        L.append("")
    L += pareto_fronts(new) + convergence(new)
    for suite, cs in suites.SUITES.items():
        mine = [m for m in new if m.split(".", 1)[0] == suite and not m.endswith(".case_seconds")]
        if not mine:
            continue
        order = {c.name: k for k, c in enumerate(cs)}  # the suite's cases in their order, then rows of no current case
        mine.sort(key=lambda m: (order.get(m.split(".", 1)[1].rsplit(".", 1)[0], len(order)), m))
        L += [f"## {suite}", "", suites.ABOUT[suite], "", "| metric | value | unit | ± noise | paper | card | commit | date | source |",
              "|---|---|---|---|---|---|---|---|---|"]
        for m in mine:
            r = new[m]
            src = r.source or f"benchmarks/results/{suite}/{r.run}.jsonl"
            pv = paper_of.get(m)
            L.append(f"| `{m.split('.', 1)[1]}` | {_fmt(r.value)} | {'' if r.unit == '1' else r.unit} | {_fmt(r.noise) if r.noise else ''} | "
                     f"{'' if pv is None else _fmt(pv)} | {short_card(r.card)} | {r.commit} | {r.date[:10]} | [{Path(src).name}](../{src}) |")
        L.append("")
    return "\n".join(L)


def front(points: list[tuple[float, float]]) -> set[int]:
    """Indices of the points no other point beats in both run time and error (lower is better in each)."""
    return {i for i, (t, e) in enumerate(points)
            if not any(t2 <= t and e2 <= e and (t2 < t or e2 < e) for j, (t2, e2) in enumerate(points) if j != i)}


def pareto_fronts(new: dict[str, Row]) -> list[str]:
    """The pareto suite's configurations, run time against each error, the non-dominated ones marked."""
    L = []
    for scene, err, label in (("sphere", "fy_std_over_buoyancy", "std F_y / ρ0gV"), ("dam", "density_error_mean", "mean density error")):
        cases = sorted({r.case for m, r in new.items() if m.startswith(f"pareto.{scene}_") and m.endswith(f".{err}")})
        pts = [(c, new[f"pareto.{c}.ms_per_step"], new[f"pareto.{c}.{err}"]) for c in cases if f"pareto.{c}.ms_per_step" in new]
        if not pts:
            continue
        on = front([(t.value, e.value) for _, t, e in pts])
        L += [f"## Run time against error: {scene} ({label})", "", f"| configuration | ms/step | {label} | on the front | card, commit |",
              "|---|---|---|---|---|"]
        for k, (c, t, e) in sorted(enumerate(pts), key=lambda kv: kv[1][1].value):
            L.append(f"| {c.removeprefix(scene + '_')} | {t.value:.2f} | {e.value:.3g} | {'yes' if k in on else ''} | "
                     f"{short_card(t.card)}, {t.commit} |")
        L.append("")
    return L


def convergence(new: dict[str, Row]) -> list[str]:
    """The accuracy suite's dam breaks at three resolutions: front and column height, and how the front converges."""
    L = []
    for c in sorted({r.case for m, r in new.items() if m.startswith("accuracy.") and m.endswith(".r0_spacing")}):
        g = {m.rsplit(".", 1)[1]: r for m, r in new.items() if m.startswith(f"accuracy.{c}.")}
        case = next((x for x in suites.SUITES["accuracy"] if x.name == c), None)
        heights = sorted({k.split("_T")[1] for k in g if "_height_over_initial_T" in k}, key=float)
        L += [f"## Convergence: {c}", "", case.about if case else "", "",
              "| spacing [m] | fluid particles | front / measured | " + " | ".join(f"H/H0 at T = {t}" for t in heights) + " |",
              "|---|---|---|" + "---|" * len(heights)]
        k = 0
        while f"r{k}_spacing" in g:
            def val(name, fmt="{:.3f}", k=k, g=g):
                r = g.get(f"r{k}_{name}")
                return fmt.format(r.value) if r else "–"
            L.append(f"| {val('spacing', '{:g}')} | {val('fluid_particles', '{:,.0f}')} | {val('front_over_measured')} | "
                     + " | ".join(val(f"height_over_initial_T{t}") for t in heights) + " |")
            k += 1
        parts = [f"{label} {g[m].value:.3g}" for m, label in (("front_change_coarse_to_middle", "front change coarse → middle"),
                 ("front_change_middle_to_fine", "middle → fine"), ("front_observed_order", "observed order")) if m in g]
        r0 = g["r0_spacing"]
        L += ["", f"{'; '.join(parts)} (mean |ΔZ| over the common T; {short_card(r0.card)}, {r0.commit}, {r0.date[:10]}).", ""]
    return L


def render_readme(text: str, table: str) -> str:
    if BEGIN not in text or END not in text:
        raise ValueError(f"README.md lacks the markers {BEGIN} … {END}")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{table}\n{END}{tail}"


def main(check: bool = False, root: Path = RESULTS) -> int:
    rows = [r for r in read_all(root) if r.size == "paper"]  # the figures of record: paper-size runs (small ones are CI's checks)
    readme = render_readme(README.read_text(), readme_table(rows))
    page = results_page(rows) + "\n"
    if check:
        ok = README.read_text() == readme and DOCS.is_file() and DOCS.read_text() == page
        print("README.md and docs/results.md match the rows" if ok else "README.md or docs/results.md differ from the rows: "
              "run `python -m benchmarks report`", file=sys.stderr if not ok else sys.stdout)
        return 0 if ok else 1
    README.write_text(readme)
    DOCS.parent.mkdir(parents=True, exist_ok=True)
    DOCS.write_text(page)
    print(f"wrote {README} and {DOCS}")
    return 0
