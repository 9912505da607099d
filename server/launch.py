"""Routes that help before a launch: ready-made requests suited to the device, and what a request
would cost (particles, memory, steps, run time) without queueing it."""

from __future__ import annotations

from fastapi import FastAPI

from solver.config import PRESETS

from . import estimates, experiments
from .api_models import ExperimentRequest, JobRequest
from .jobs import JobManager, TooLarge

SPHERE_SMALL = {"kind": "immersed_sphere", "box": [0.8, 1.0, 0.8], "fluid_height": 0.8, "radius": 0.2, "spacing": 0.05,
                "settle_time": 0.0}

# name → (what it is, the request); each is a valid JobRequest (tests/test_server_launch.py checks)
LAUNCH_PRESETS: dict[str, tuple[str, dict]] = {
    "small dam break": ("2 250 particles: under a minute on the CPU",
                        {"scene": dict(PRESETS["dam_break_small"]), "steps": 400, "snapshot_interval": 20}),
    "small immersed sphere": ("~3 000 particles around a sphere: the force on it against its buoyancy",
                              {"scene": SPHERE_SMALL, "steps": 300, "snapshot_interval": 50}),
    "hydrostatic column": ("125 particles at rest: the quickest check", {"scene": dict(PRESETS["hydrostatic"]) | {
        "box": [0.5, 1.0, 0.5], "fluid_height": 0.5, "spacing": 0.1, "settle_time": 0.0}, "steps": 200}),
    "dam break 288 k": ("the paper's Table 1 scene, 5 s: for a GPU", {"scene": dict(PRESETS["dam_break_288k"]), "time": 5.0,
                                                                     "snapshot_interval": 100}),
    "paper's dam break 1.1 M": ("the paper's full scene: for a GPU (minutes a step on the CPU)",
                                {"scene": dict(PRESETS["dam_break"]), "steps": 1000, "snapshot_interval": 100}),
}
DEFAULT_PRESET = {"cpu": "small dam break", "cuda": "dam break 288 k"}


def presets(device: str) -> dict:
    family = "cuda" if device.startswith("cuda") else "cpu"
    return {"device": device, "default": DEFAULT_PRESET[family],
            "presets": [{"name": n, "description": d, "request": JobRequest.model_validate(r).model_dump(mode="json", exclude_unset=True)}
                        for n, (d, r) in LAUNCH_PRESETS.items()]}


def add_launch_routes(app: FastAPI, manager: JobManager, max_sweep_jobs: int) -> None:
    @app.get("/presets", summary="ready-made job requests; `default` is the one suited to this server's device")
    def get_presets():
        return presets(manager.device)

    @app.post("/jobs/estimate", summary="particles, memory, steps and estimated run time of a job, without queueing it")
    def estimate_job(body: JobRequest):
        return estimates.estimate(manager, body.spec())

    @app.post("/experiments/estimate", summary="the same for an experiment: its jobs added up, without queueing them")
    def estimate_experiment(body: ExperimentRequest):
        try:
            configs = experiments.expand(body.base.model_dump(mode="json"), body.sweep, body.repeats, max_sweep_jobs)
        except TooLarge as e:
            return {"device": manager.device, "jobs": 0, "refused": e.message}
        return estimates.estimate_experiment(manager, configs, body.repeats)
