"""An experiment as a picture (matplotlib, PNG or SVG): run time against error per configuration, and
the vertical force on each probed solid over time per configuration (the sphere's F_y / ρ0gV).

Drawn with matplotlib's object API (no pyplot state), so routes may render from several threads.
Each configuration's artists carry the SVG id `config-<k>`, k its index in the experiment's table."""

from __future__ import annotations

import io
from typing import Literal

from fastapi import FastAPI, Query
from fastapi import Path as PathParam
from fastapi.responses import Response
from starlette.exceptions import HTTPException

from . import experiments

KINDS = ("cost_error", "force", "motion")
MEDIA = {"png": "image/png", "svg": "image/svg+xml"}
COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf", "#7f7f7f"]


class NoForce(LookupError):
    """The experiment's scene has no probed solid (or, for the motion plot, no moving one): nothing to plot."""


def config_label(config: dict) -> str:
    return ", ".join(f"{k.split('.', 1)[-1]} = {v}" for k, v in config.items()) or "base"


def _figure(n_panels: int):
    from matplotlib.figure import Figure

    return Figure(figsize=(4.6 * n_panels, 3.6), dpi=100, layout="constrained")


def cost_error(store, exp: dict):
    """Median ms per step (x) against the density error and, with a probed solid, the std of F_y (y)."""
    rows = experiments.table(store, exp)
    solids = sorted({k[len("force_"):-len("_y_std")] for r in rows for k in r if k.startswith("force_") and k.endswith("_y_std")})
    panels = [("density_error", "mean density error (fraction of ρ0)", lambda r: r.get("density_error"))]
    for name in solids:
        def std_pct(r, name=name):
            mean, std, over = r.get(f"force_{name}_y_mean"), r.get(f"force_{name}_y_std"), r.get(f"force_{name}_y_over_buoyancy")
            if std is None:
                return None
            return 100.0 * std * over / mean if over and mean else std  # % of ρ0gV where the buoyancy is known
        panels.append((name, f"std F_y of {name} (% of ρ0gV)", std_pct))
    fig = _figure(len(panels))
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, (_, ylabel, value) in zip(axes, panels):
        for k, (row, config) in enumerate(zip(rows, exp["configs"])):
            x, y = row.get("ms_per_step"), value(row)
            if x is None or y is None:
                continue
            color = COLORS[k % len(COLORS)]
            if row.get("ms_per_step_std"):  # the spread over repeats
                ax.errorbar([x], [y], xerr=[row["ms_per_step_std"]], fmt="none", ecolor=color, elinewidth=1.0)
            ax.plot([x], [y], "o", color=color, label=config_label(config), gid=f"config-{k}")
        ax.set_xlabel("median ms per step")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    if any(r.get("ms_per_step") is not None for r in rows):
        axes[0].legend(fontsize=7)
    else:
        axes[0].text(0.5, 0.5, "no finished job yet", ha="center", va="center", transform=axes[0].transAxes)
    fig.suptitle(f"experiment {exp['id']}: run time against error", fontsize=10)
    return fig


def force(store, exp: dict):
    """F_y of each probed solid over simulated time, one line per configuration (its first finished job)."""
    repeats = exp["repeats"]
    curves = []  # (k, config, solid name, times, values, buoyancy)
    for k, config in enumerate(exp["configs"]):
        for job_id in exp["job_ids"][k * repeats:(k + 1) * repeats]:
            job = store.get_job(job_id)
            if not job or job["status"] != "done":
                continue
            series = store.series(job_id)
            names = sorted({c[len("force_"):-2] for r in series[:1] for c in r if c.startswith("force_") and c.endswith("_y")})
            buoyancy = {s["name"]: s.get("buoyancy") for s in (job["summary"] or {}).get("solids", [])}
            for name in names:
                curves.append((k, config, name, [r["time"] for r in series], [r[f"force_{name}_y"] for r in series], buoyancy.get(name)))
            break
    solids = sorted({c[2] for c in curves})
    if not curves:
        if exp["job_ids"] and all((store.get_job(i) or {}).get("status") == "done" for i in exp["job_ids"]):
            raise NoForce(f"experiment {exp['id']} has no probed solid: no force to plot")
        solids = ["(no finished job yet)"]
    fig = _figure(len(solids))
    axes = fig.subplots(1, len(solids), squeeze=False)[0]
    for ax, name in zip(axes, solids):
        normalised = False
        for k, config, solid, t, fy, buoyancy in curves:
            if solid != name:
                continue
            normalised = bool(buoyancy)
            y = [v / buoyancy for v in fy] if buoyancy else fy
            ax.plot(t, y, color=COLORS[k % len(COLORS)], linewidth=1.0, label=config_label(config), gid=f"config-{k}")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("simulated time [s]")
        ax.set_ylabel("F_y / ρ0gV" if normalised else "F_y [N]")
        ax.grid(alpha=0.3)
        if curves:
            ax.legend(fontsize=7)
    fig.suptitle(f"experiment {exp['id']}: vertical force per configuration", fontsize=10)
    return fig


def motion(store, exp: dict):
    """Each moving solid's height (its reference point's y) over simulated time, one line per configuration."""
    repeats = exp["repeats"]
    curves = []  # (k, config, solid name, times, heights)
    for k, config in enumerate(exp["configs"]):
        for job_id in exp["job_ids"][k * repeats:(k + 1) * repeats]:
            job = store.get_job(job_id)
            if not job or job["status"] != "done":
                continue
            series = store.series(job_id)
            names = sorted({c[len("body_"):-2] for r in series[:1] for c in r if c.startswith("body_") and c.endswith("_y")})
            for name in names:
                curves.append((k, config, name, [r["time"] for r in series], [r[f"body_{name}_y"] for r in series]))
            break
    solids = sorted({c[2] for c in curves})
    if not curves:
        if exp["job_ids"] and all((store.get_job(i) or {}).get("status") == "done" for i in exp["job_ids"]):
            raise NoForce(f"experiment {exp['id']} has no moving solid: no motion to plot")
        solids = ["(no finished job yet)"]
    fig = _figure(len(solids))
    axes = fig.subplots(1, len(solids), squeeze=False)[0]
    for ax, name in zip(axes, solids):
        for k, config, solid, t, y in curves:
            if solid == name:
                ax.plot(t, y, color=COLORS[k % len(COLORS)], linewidth=1.0, label=config_label(config), gid=f"config-{k}")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("simulated time [s]")
        ax.set_ylabel("height y [m]")
        ax.grid(alpha=0.3)
        if curves:
            ax.legend(fontsize=7)
    fig.suptitle(f"experiment {exp['id']}: moving solids' height per configuration", fontsize=10)
    return fig


def render(fig, fmt: str) -> bytes:
    import matplotlib

    buf = io.BytesIO()
    # text stays text and every point stays a vertex in the SVG (readable, and testable)
    with matplotlib.rc_context({"svg.fonttype": "none", "path.simplify": False, "svg.hashsalt": "dfsph"}):
        fig.savefig(buf, format=fmt, metadata={"Date": None} if fmt == "svg" else None)
    return buf.getvalue()


def add_plot_route(app: FastAPI, store) -> None:
    @app.get("/experiments/{exp_id}/plot", summary="the experiment as a picture: run time against error, or F_y over time",
             responses={200: {"content": {m: {} for m in MEDIA.values()}}})
    def experiment_plot(exp_id: int = PathParam(ge=1, le=2**62, description="experiment id"),
                        kind: Literal[KINDS] = Query("cost_error", description="cost_error: ms/step against error per "
                                                     "configuration; force: F_y over time per configuration; motion: each "
                                                     "moving solid's height over time per configuration"),
                        format: Literal["png", "svg"] = "png"):
        exp = store.get_experiment(exp_id)
        if exp is None:
            raise HTTPException(404, f"no experiment {exp_id}")
        try:
            fig = {"cost_error": cost_error, "force": force, "motion": motion}[kind](store, exp)
        except NoForce as e:
            raise HTTPException(404, str(e)) from None
        return Response(render(fig, format), media_type=MEDIA[format])
