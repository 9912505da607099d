"""The compatibility table: every SPlisHSPlasH scene of a folder translated and run briefly, one status each.

    python -m benchmarks.splishsplash_scenes --scenes VENV/bin/data/Scenes [--device cpu] [--steps 20]
        [--max-fluid 3000] [--full] [--run NAME] [--table docs/splishsplash_table.md]

Each scene is read as `dfsph run` reads it (solver/splishsplash). Its particle radius is coarsened so that its fluid
blocks hold at most `--max-fluid` particles (`--full`: the scene's own radius, and its own length, `stopAt`, for the
GPU part; `--time-without-stop` seconds where a scene sets none), then it runs `--steps` steps. Status: `runs`
(nothing substituted), `substituted` (runs, with the warnings named), `refused` (what the lab lacks, by reason),
`invalid` (translated, then refused by the lab's own checks of a scene: the message) or `failed` (it ran and failed:
the reason). Rows go to `benchmarks/results/splishsplash/<run>.jsonl`: per scene `splishsplash.<scene>.runs` (1 or 0)
with the status, reasons and warnings in `extra`, and `fluid_particles`, `ms_per_step`, `lost` where it ran; `--table`
writes the markdown table from them."""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path

from . import harness
from .rows import RESULTS, Row, read, write

# a refusal's reason → its short name in the table (the first that matches)
REASONS = (
    ("Configuration.sim2D", "2D"),
    ("no container", "open domain"),
    ("Emitters", "emitters"),
    ("isDynamic", "dynamic bodies"),
    ("isAnimated", "animated bodies"),
    ("several fluid phases", "several phases"),
    ("has no fluid", "no fluid"),
    ("FluidModels.", "fluid from a particle file"),
    ("surfaceTensionMethod", "surface tension"),
    ("vorticityMethod", "vorticity"),
    ("dragMethod", "drag"),
    ("elasticityMethod", "elastic solids"),
    ("AnimationFields", "animation fields"),
    ("scriptFile", "scripts"),
    ("initialVelocity", "initial velocity"),
    ("initialAngularVelocity", "initial velocity"),
    ("denseMode", "dense lattice"),
    ("TargetVelocityMotorHingeJoints", "joints"),
    ("particleFile", "boundary samples from a file"),
    ("second container", "two containers"),
)


def reason_names(reasons: list[str]) -> list[str]:
    out = []
    for text in reasons:
        name = next((label for key, label in REASONS if key in text), text)
        if name not in out:
            out.append(name)
    return out


def short_warning(w: str) -> str:
    """`Configuration.simulationMethod: 0 (WCSPH) run with …` → `simulationMethod 0 (WCSPH)`."""
    if "no container" in w:
        return "open domain"
    if w.startswith("Emitters:"):
        return "emitters without their housing"
    m = re.match(r"Materials: (\d+) fluid phases", w)
    if m:
        return f"{m.group(1)} fluid phases"
    key, _, rest = w.partition(": ")
    key = key.rsplit(".", 1)[-1]
    m = re.match(r"[-\d.]+(?: \((?:[^()]|\([^()]*\))*\))?", rest)
    return f"{key} {m.group(0) if m else rest.split(' run')[0]}".strip()


def coarse_radius(data: dict, max_fluid: int) -> float:
    """The scene's particle radius, or a larger one at which its blocks hold about `max_fluid` particles."""
    c = data.get("Configuration") or {}
    r = float(c.get("particleRadius", 0.025))
    if data.get("FluidModels"):  # a particle file's spacing is its own: the radius must stay the file's
        return r
    volume, thinnest = 0.0, math.inf
    for b in data.get("FluidBlocks") or []:
        lo, hi, s = (b.get(k, d) for k, d in (("start", (0, 0, 0)), ("end", (0, 0, 0)), ("scale", (1, 1, 1))))
        sizes = [abs((h - lo_) * sc) for lo_, h, sc in zip(lo, hi, s)]
        volume += math.prod(sizes)
        thinnest = min(thinnest, min(sizes))
    if volume <= 0:
        return r
    for b in data.get("RigidBodies") or []:  # a thin box (a wall of 0.1 m) must stay thicker than its particles' depth
        if str(b.get("geometryFile", "")).endswith("UnitBox.obj"):
            thinnest = min(thinnest, 1.6 * min(abs(float(v)) for v in (b.get("scale") or (1, 1, 1))))
    # no coarser than 3 particles across the thinnest block (SPlisHSPlasH leaves a block of 1 out)
    d = max(2 * r, min((volume / max_fluid) ** (1 / 3), thinnest / 4))
    return float(f"{d / 2:.3g}")


def run_scene(path: Path, args, machine, commit: str, run: str) -> list[Row]:
    from pydantic import ValidationError

    from server.specs import validation_message
    from solver.config import JobSpec
    from solver.errors import SolverError
    from solver.simulation import Simulation
    from solver.splishsplash import Refused, job_with_translated_scene

    name = path.stem
    data = json.loads(path.read_text())
    radius = float((data.get("Configuration") or {}).get("particleRadius", 0.025))
    if not args.full and isinstance(data.get("Configuration"), dict):
        radius = coarse_radius(data, args.max_fluid)
        data["Configuration"]["particleRadius"] = radius
    extra = {"radius": radius, "status": "", "reasons": [], "warnings": []}
    values: dict[str, tuple[float, str]] = {}
    try:
        job = job_with_translated_scene(data, str(path.parent), str(path))
        if not args.full:
            job.pop("time", None)
            job["steps"] = args.steps
        elif "time" not in job:  # no stopAt: SPlisHSPlasH runs until its window is closed
            job["time"] = args.time_without_stop
            extra["time_without_stop"] = args.time_without_stop
        spec = JobSpec.model_validate(job)
        extra["warnings"] = list(spec.scene.source.warnings)
        sim = Simulation(spec, device=args.device)
        n = spec.n_steps()
        records, t0 = [], time.perf_counter()
        # an open domain whose fluid has all fallen out of it (DragTest: a blob in the air, which SPlisHSPlasH lets
        # fall without end) ends there (failure.when_empty), stated in the row
        while sim.ended is None and ((n is not None and len(records) < n) or (n is None and sim.time < spec.time - 1e-12)):
            records.append(sim.step())
        if sim.ended is not None:
            extra["ended"] = f"its fluid left the open domain at {sim.ended['time']:.3g} s"
        wall = time.perf_counter() - t0
        last = records[-1]
        values = {"fluid_particles": (float(sim.initial_fluid), "1"), "lost": (float(last.lost), "1"),
                  "emitted": (float(sim.emitters.total if sim.emitters is not None else 0), "1"),
                  "ms_per_step": (1e3 * wall / len(records), "ms"), "steps": (float(len(records)), "1"),
                  "simulated_time": (float(last.time), "s")}
        warned = [w for w in extra["warnings"] if "ignored (as SPlisHSPlasH ignores it)" not in w]
        extra["status"] = "substituted" if warned else "runs"
    except Refused as e:
        extra.update(status="refused", reasons=reason_names(e.reasons), detail=e.reasons)
    except ValidationError as e:
        msg = validation_message(e)
        extra.update(status="refused" if "SPlisHSPlasH scene refused" in msg else "invalid", detail=[msg])
    except SolverError as e:  # a scene the lab cannot build, or a run that failed
        extra.update(status="failed", detail=[str(e)])
    rows = [Row(metric=f"splishsplash.{name}.runs", value=float(extra["status"] in ("runs", "substituted")), unit="1",
                card=machine.card, driver=machine.driver, commit=commit, command=" ".join(["python -m benchmarks.splishsplash_scenes",
                *sys.argv[1:]]), date=harness.now(), device=args.device, run=run, extra=extra)]
    for metric, (v, unit) in values.items():
        rows.append(Row(metric=f"splishsplash.{name}.{metric}", value=v, unit=unit, card=machine.card, driver=machine.driver,
                        commit=commit, command=rows[0].command, date=rows[0].date, device=args.device, run=run,
                        size=f"r={radius:g}", better="lower" if metric in ("ms_per_step", "lost") else ""))
    return rows


def table(rows: list[Row]) -> str:
    """The markdown table and counts of a run's rows."""
    by_scene: dict[str, dict] = {}
    for r in rows:
        scene, metric = r.metric.split(".")[1], r.metric.split(".")[2]
        by_scene.setdefault(scene, {})[metric] = r
    counts = {"runs": 0, "substituted": 0, "refused": 0, "invalid": 0, "failed": 0}
    reasons: dict[str, int] = {}
    lines = ["| scene | status | r [m] | fluid | steps | simulated [s] | run [s] | ms/step | substituted / refused because |",
             "|---|---|---|---|---|---|---|---|---|"]
    for scene in sorted(by_scene):
        m = by_scene[scene]
        e = m["runs"].extra
        counts[e["status"]] = counts.get(e["status"], 0) + 1
        for why in e.get("reasons", []):
            reasons[why] = reasons.get(why, 0) + 1
        fluid = f"{int(m['fluid_particles'].value):,}" if "fluid_particles" in m else ""
        if m.get("emitted") is not None and m["emitted"].value > 0:
            fluid += f" + {int(m['emitted'].value):,} emitted"
        ms = f"{m['ms_per_step'].value:.{0 if m['ms_per_step'].value >= 10 else 1}f}" if "ms_per_step" in m else ""
        steps = f"{int(m['steps'].value):,}" if "steps" in m else ""
        simulated = f"{m['simulated_time'].value:.3g}" if "simulated_time" in m else ""
        run_s = f"{m['ms_per_step'].value * m['steps'].value / 1e3:.1f}" if "steps" in m and "ms_per_step" in m else ""
        if e["status"] in ("runs", "substituted"):
            what = ", ".join(dict.fromkeys(short_warning(w) for w in e["warnings"]))
            if e.get("ended"):
                what += f"; ended: {e['ended']}"
        elif e["status"] == "refused":
            what = ", ".join(e["reasons"])
        else:
            what = "; ".join(e.get("detail", []))[:200]
        lines.append(f"| {scene} | {e['status']} | {e['radius']:g} | {fluid} | {steps} | {simulated} | {run_s} | {ms} | {what} |")
    head = [f"{len(by_scene)} scenes: {counts['runs'] + counts['substituted']} run ({counts['runs']} as they are, "
            f"{counts['substituted']} with substitutions), {counts['refused']} refused, {counts['invalid']} invalid, "
            f"{counts['failed']} failed.", "",
            "Refused, by reason (a scene may have several): " + ", ".join(
                f"{k} {v}" for k, v in sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0]))) + ".", ""]
    return "\n".join(head + lines) + "\n"


def merged_rows(files: list[Path]) -> list[Row]:
    """The rows of several runs, each scene's from the last file that has it (a rerun of some scenes over a whole table)."""
    rows: list[Row] = []
    for f in files:
        new = read(f)
        scenes = {r.metric.split(".")[1] for r in new}
        rows = [r for r in rows if r.metric.split(".")[1] not in scenes] + new
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.splishsplash_scenes", description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", required=True, help="the folder of SPlisHSPlasH scene files (VENV/bin/data/Scenes)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--max-fluid", type=int, default=3000)
    ap.add_argument("--full", action="store_true", help="each scene at its own radius and to its own stopAt")
    ap.add_argument("--time-without-stop", type=float, default=3.0,
                    help="with --full, the simulated seconds of a scene that sets no stopAt")
    ap.add_argument("--only", default="", help="comma-separated scene names (default: every .json in the folder)")
    ap.add_argument("--run", default=None, help="the rows file's name (default: cpu-<commit> or <device>-<commit>-full)")
    ap.add_argument("--table", default=None, help="also write the markdown table to this file")
    ap.add_argument("--rows", nargs="+", default=None,
                    help="only write the table of these rows files (no run); a later file's scene replaces an earlier's")
    args = ap.parse_args(argv)
    if args.rows:
        text = table(merged_rows([Path(f) for f in args.rows]))
        if args.table:
            Path(args.table).write_text(text)
        print(text)
        return 0

    from server.warp_log import init_warp

    init_warp(verbose=False)
    machine, commit = harness.Machine.of(args.device), harness.commit()
    run = args.run or f"{args.device.split(':')[0]}-{commit}{'-full' if args.full else ''}"
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    files = sorted(p for p in Path(args.scenes).glob("*.json") if not only or p.stem in only)
    out = RESULTS / "splishsplash" / f"{run}.jsonl"
    all_rows = []
    for p in files:
        rows = run_scene(p, args, machine, commit, run)
        write(rows, out)
        all_rows += rows
        e = rows[0].extra
        print(f"{p.stem}: {e['status']} {', '.join(e.get('reasons', []))}", flush=True)
    text = table(all_rows)
    if args.table:
        Path(args.table).write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
