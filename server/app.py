"""The REST API: FastAPI routes over the job manager and the store. OpenAPI at /docs.

Every error is a 4xx with a one-line `detail`: bad input 422, unknown id 404, a command that does
not fit the job's state 409, too large 413, missing token 401, another origin 403, a non-loopback
host name on a loopback bind 421 (docs/server.md); a bug answers 500 through the last resort. Routes
never touch Warp: they talk to `JobManager` (commands) and `Store` (reads).
"""


import logging
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Literal

from fastapi import Depends, FastAPI, Query, Request
from fastapi import Path as PathParam
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse, Response
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from solver.errors import SolverError
from solver.simulation import DEFAULT_MAX_BOUNDARY_PARTICLES, DEFAULT_MAX_PARTICLES

from . import __version__, experiments, export, inline_meshes
from .api_models import ExperimentRequest, JobCreated, JobRequest, ParamsAccepted, ParamsPatch
from .docs_pages import mount_docs
from .experiment_plots import add_plot_route
from .job_extras import JOB_EXTRA_FIELDS
from .jobs import JobError, JobManager
from .launch import add_launch_routes
from .limits import Limits
from .meshes import MeshFolder, MeshPathsConfined, add_mesh_routes, mesh_folder
from .offloop import OffLoopRoute
from .security import DEFAULT_MAX_BODY_BYTES, BodySizeLimit, LastResort, LoopbackHostOnly, SameOriginOnly, token_checker
from .specs import error_location
from .static_files import mount_static
from .store import STATUSES, StorageError, Store

log = logging.getLogger("dfsph.app")

JobId = Annotated[int, PathParam(ge=1, le=2**62, description="job id")]
ExpId = Annotated[int, PathParam(ge=1, le=2**62, description="experiment id")]
Step = Annotated[int, Query(ge=0, le=2**62)]
MAX_MESSAGE_CHARS, MAX_MESSAGES = 300, 20
# the lab's own messages (value errors: a mesh's defects with where and how to repair them) quote no input whole
MAX_OWN_MESSAGE_CHARS = 2000


def _json_error(error: dict, doc) -> str:
    """FastAPI's json_invalid error says only "JSON decode error" at a character offset: where, as an editor
    counts (line and column), and what the parser expected there."""
    pos = error["loc"][-1] if isinstance(error.get("loc", (None,))[-1], int) else None
    what = str((error.get("ctx") or {}).get("error") or "not JSON")
    if isinstance(doc, bytes):
        doc = doc.decode("utf-8", "replace")
    if pos is None or not isinstance(doc, str):
        return f"body: invalid JSON: {what}"
    line = doc.count("\n", 0, pos) + 1
    column = pos - doc.rfind("\n", 0, pos)  # json's own colno: 1-based
    return f"body: invalid JSON at line {line}, column {column}: {what}"


def _validation_detail(errors, body=None) -> str:
    parts = []
    for e in errors:
        if e.get("type") == "json_invalid":
            parts.append(_json_error(e, body))
            continue
        # "body" and the unions' tags (the scene's "hydrostatic", a shape's "mesh") say nothing the user needs
        loc = error_location(tuple(p for p in e.get("loc", ()) if p != "body"))
        msg = str(e.get("msg")).removeprefix("Value error, ")
        part = f"{loc}: {msg}" if loc else msg
        # pydantic quotes the input and the keys: a huge string is not echoed back whole
        cap = MAX_OWN_MESSAGE_CHARS if e.get("type") == "value_error" else MAX_MESSAGE_CHARS
        parts.append(part if len(part) <= cap else part[:cap] + "…")
    more = f"; and {len(parts) - MAX_MESSAGES} more" if len(parts) > MAX_MESSAGES else ""
    return "; ".join(parts[:MAX_MESSAGES]) + more or "invalid request"


def _job_view(manager: JobManager, job: dict) -> dict:
    job = manager.overlay(job)
    view = {k: job[k] for k in ("id", "status", "created", "started", "ended", "step", "total_steps", "progress",
                                *JOB_EXTRA_FIELDS, "checkpoint_step", "experiment_id", "purged")}
    view |= {"params": job["params"], "pending_params": None, "pending_from_step": None, "eta_s": None, "ms_per_step": None,
             "failure": {"reason": job["failure_reason"], "step": job["failure_step"]} if job["failure_reason"] else None,
             "summary": job["summary"], "spec": job["spec"]}
    live = manager.live(job["id"])
    if live:
        view |= live
        if view["total_steps"]:
            view["progress"] = min(1.0, live["step"] / view["total_steps"])
    return view


def create_app(data_dir: str | Path = "data", device: str | None = None, token: str | None = None,
               max_particles: int | None = DEFAULT_MAX_PARTICLES, max_boundary_particles: int = DEFAULT_MAX_BOUNDARY_PARTICLES,
               max_steps: int | None = None, max_sim_time: float | None = None,
               max_run_hours: float | None = None, max_body_bytes: int = DEFAULT_MAX_BODY_BYTES,
               max_sweep_jobs: int = experiments.DEFAULT_MAX_SWEEP_JOBS, max_series_rows: int = 100_000,
               allowed_origins: tuple[str, ...] = (), loopback_host_only: bool = False, start_worker: bool = True,
               keep_days: float | None = None, keep_jobs: int | None = None, ray_address: str | None = None,
               ray_options: dict | None = None, mesh_dir: str | Path | None = None) -> FastAPI:
    """The app with its own store (in `data_dir`) and worker; the worker runs from start-up to shut-down.

    A cap left None comes from the environment (DFSPH_MAX_STEPS, ...) or its default (server/limits.py).
    `keep_days` / `keep_jobs`: retention, the series and files of finished jobs older than that many
    days, or beyond that many most recent finished jobs, are deleted (their rows and summaries stay).
    `ray_address` ("local", "auto", "HOST:PORT") runs the jobs on a Ray cluster instead of the embedded
    worker (server/ray_dispatch.py; `ray_options` are RayJobManager's settings). `mesh_dir`: the only folder a
    client's mesh `path` may name a file in (default $DFSPH_MESH_DIR, else `<data_dir>/meshes`; server/meshes.py)."""
    limits = Limits.from_env(max_steps=max_steps, max_sim_time=max_sim_time, max_run_hours=max_run_hours)
    store = Store(data_dir)
    meshes = MeshFolder(mesh_folder(data_dir, mesh_dir))
    kw = {"device": device, "max_particles": max_particles, "max_boundary_particles": max_boundary_particles, "limits": limits,
          "keep_days": keep_days, "keep_jobs": keep_jobs}
    if ray_address is None:
        manager = JobManager(store, **kw)
    else:
        from .ray_dispatch import RayJobManager

        manager = RayJobManager(store, address=ray_address, **kw, **(ray_options or {}))

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if start_worker:
            manager.start()
        try:
            yield
        finally:
            # the store stays open: an app may see several lifespans (test clients), each restarting the worker
            manager.stop()

    app = FastAPI(title="DFSPH lab", version=__version__, lifespan=lifespan, docs_url=None, redoc_url=None,  # see mount_docs
                  description="Queue DFSPH simulations, steer their parameters live, run parameter sweeps and export results.")
    app.router.route_class = OffLoopRoute  # a body's validation (a scene's mesh and layout checks) off the event loop
    app.state.store = store
    app.state.manager = manager
    app.state.meshes = meshes
    mount_static(app)  # the dashboard at /
    mount_docs(app)  # /docs and /redoc, offline
    app.state.viewer_url = None  # the viewer sets this when it serves (see server/viewer.py)
    app.add_middleware(MeshPathsConfined, folder=meshes)  # every spec validated in a request: paths only into the folder
    app.add_middleware(LastResort)  # a bug answers 500 with a detail and keeps the connection
    app.add_middleware(BodySizeLimit, max_bytes=max_body_bytes)
    app.add_middleware(SameOriginOnly, allowed_origins=allowed_origins)  # refused before the body is read
    if loopback_host_only:
        app.add_middleware(LoopbackHostOnly)
    mutating = [Depends(token_checker(token))]

    # ------------------------------------------------------------------ errors: always 4xx with a message
    @app.exception_handler(JobError)
    async def _job_error(request: Request, exc: JobError):
        return JSONResponse({"detail": exc.message}, status_code=exc.status_code)

    @app.exception_handler(StorageError)
    async def _storage_error(request: Request, exc: StorageError):
        return JSONResponse({"detail": f"the store cannot write: {exc}"}, status_code=503)

    @app.exception_handler(SolverError)
    async def _solver_error(request: Request, exc: SolverError):
        return JSONResponse({"detail": str(exc)}, status_code=422)

    @app.exception_handler(export.NoSnapshot)
    async def _no_snapshot(request: Request, exc: export.NoSnapshot):
        return JSONResponse({"detail": str(exc)}, status_code=404)

    @app.exception_handler(ClientDisconnect)
    async def _gone(request: Request, exc: ClientDisconnect):
        # the client left, or was closed for a body it did not finish in time (server/http_protocol.py): nobody reads this
        return Response(status_code=400)

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError):
        return JSONResponse({"detail": _validation_detail(exc.errors(), exc.body)}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=getattr(exc, "headers", None))

    def job_or_404(job_id: int) -> dict:
        job = store.get_job(job_id)
        if job is None:
            raise StarletteHTTPException(404, f"no job {job_id}")
        return job

    # ------------------------------------------------------------------ jobs
    @app.post("/jobs", status_code=201, response_model=JobCreated, dependencies=mutating,
              summary="queue a job (a JobSpec plus snapshot and checkpoint intervals)")
    def submit_job(body: JobRequest):
        job_id = manager.submit(body.spec(), body.extras())
        return {"id": job_id, "status": "queued"}

    @app.get("/jobs", summary="list jobs, optionally of one status")
    def list_jobs(status: Literal[STATUSES] | None = None, limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                  offset: Annotated[int, Query(ge=0, le=2**62)] = 0,
                  inline_meshes: Annotated[bool, Query(description="each inline mesh's vertices and faces in the specs "
                                                       "(default: its `inline_mesh` content hash only; GET /jobs/{id} has them)")] = False):
        return [_job_view(manager, j) for j in store.list_jobs(status, limit, offset, meshes=inline_meshes)]

    @app.get("/jobs/{job_id}", summary="status, progress, ETA, step, parameters in effect, summary")
    async def get_job(job_id: JobId):
        # a client polls this while a job runs: answered on the event loop, the hand-off to a worker thread and
        # FastAPI's encoding cost more than the answer and hold the interpreter lock the job's thread waits for
        # (docs/server.md, "Host time of a job"); a spec with inline meshes, whose size is theirs, is read off it
        job = store.get_job(job_id, meshes=False)
        if job is not None and inline_meshes.names_meshes(job["spec"]):
            return await run_in_threadpool(lambda: JSONResponse(_job_view(manager, job_or_404(job_id))))
        if job is None:
            raise StarletteHTTPException(404, f"no job {job_id}")
        return JSONResponse(_job_view(manager, job))

    @app.delete("/jobs/{job_id}", dependencies=mutating, summary="cancel (a running job stops within one step)")
    def cancel_job(job_id: JobId):
        return {"id": job_id, "status": manager.cancel(job_id)}

    @app.post("/jobs/{job_id}/pause", dependencies=mutating)
    def pause_job(job_id: JobId):
        return {"id": job_id, "status": manager.pause(job_id)}

    @app.post("/jobs/{job_id}/resume", dependencies=mutating,
              summary="resume a paused job, or re-queue an interrupted one from its last checkpoint")
    def resume_job(job_id: JobId):
        return {"id": job_id, "status": manager.resume(job_id)}

    @app.patch("/jobs/{job_id}/params", response_model=ParamsAccepted, dependencies=mutating,
               summary="change live parameters; answers the step at which they take effect")
    def change_params(job_id: JobId, body: ParamsPatch):
        changes = body.model_dump(exclude_none=True)
        step = manager.change_params(job_id, changes)
        return {"id": job_id, "step": step, "changes": changes}

    @app.get("/jobs/{job_id}/series", summary="every metric per step (from_step, or since, for polling)")
    def get_series(job_id: JobId, format: Literal["json", "csv"] = "json", from_step: Step = 0,
                   since: Annotated[int | None, Query(ge=0, le=2**62, description="only the steps after this one")] = None,
                   limit: Annotated[int, Query(ge=1, le=max_series_rows)] = max_series_rows):
        job_or_404(job_id)
        if since is not None:
            from_step = max(from_step, since + 1)
        if format == "csv":
            return Response(export.series_csv(store.series(job_id, from_step, limit)), media_type="text/csv")
        return Response(store.series_json(job_id, from_step, limit), media_type="application/json")

    @app.get("/jobs/{job_id}/params/changes", summary="the recorded parameter changes with their steps")
    def get_param_changes(job_id: JobId):
        job_or_404(job_id)
        return store.param_changes(job_id)

    @app.get("/jobs/{job_id}/export", summary="series, summary and particle snapshots as a file",
             responses={200: {"content": {t: {} for t in set(export.MEDIA_TYPES.values())}}})
    def export_job(job_id: JobId, format: Literal[export.FORMATS] = "json", step: Annotated[int | None, Query(ge=0, le=2**62)] = None):
        job = job_or_404(job_id)
        job_dir = store.job_dir(job_id)
        if format == "json":
            data = export.job_json(store, job)
        elif format == "csv":
            data = export.series_csv(store.series(job_id))
        elif format == "npz":
            data = export.snapshot_npz(job_dir, step)
        elif format in ("vtk", "ply"):
            data = export.snapshot_mesh_bytes(store, job_dir, step, format)
        else:
            data = export.job_zip(store, job)
        name = f"job{job_id}.{'csv' if format == 'csv' else format}"
        return Response(data, media_type=export.MEDIA_TYPES[format], headers={"Content-Disposition": f'attachment; filename="{name}"'})

    # ------------------------------------------------------------------ experiments
    @app.post("/experiments", status_code=201, dependencies=mutating, summary="expand a sweep into queued jobs")
    def create_experiment(body: ExperimentRequest):
        return experiments.create(manager, body.base, body.sweep, body.repeats, body.extras(), max_jobs=max_sweep_jobs)

    @app.get("/experiments/{exp_id}", summary="a row per configuration: parameters, ms/step, iterations, density error, forces")
    def get_experiment(exp_id: ExpId, format: Literal["json", "csv", "md"] = "json"):
        exp = store.get_experiment(exp_id)
        if exp is None:
            raise StarletteHTTPException(404, f"no experiment {exp_id}")
        # one read of the jobs for both the rows and `done`, so a job ending in between cannot make them disagree
        jobs = {i: store.get_job(i) for i in exp["job_ids"]}
        rows = experiments.table(store, exp, jobs)
        if format == "csv":
            return PlainTextResponse(experiments.table_csv(rows), media_type="text/csv")
        if format == "md":
            return PlainTextResponse(experiments.table_md(rows), media_type="text/markdown")
        statuses = [jobs[i]["status"] for i in exp["job_ids"]]
        return {"id": exp_id, "sweep": exp["sweep"], "repeats": exp["repeats"], "jobs": exp["job_ids"],
                "done": all(s in ("done", "failed", "cancelled") for s in statuses), "rows": rows}

    add_launch_routes(app, manager, max_sweep_jobs)  # /presets, /jobs/estimate, /experiments/estimate
    add_plot_route(app, store)  # /experiments/{id}/plot
    add_mesh_routes(app, meshes, mutating)  # GET /meshes, PUT /meshes/{name}

    # ------------------------------------------------------------------ health
    @app.get("/health", summary="ok (200) when the worker is alive and the store can write; 503 and why otherwise")
    def health(request: Request):
        worker, storage = manager.health(), store.health()
        ok = (worker["alive"] or not start_worker) and storage["writable"]
        problems = ([] if worker["alive"] or not start_worker else ["the worker is not running"]) + \
                   ([] if storage["writable"] else [f"the store cannot write: {storage['error']}"]) + \
                   ([worker["error"]] if worker["error"] else [])
        body = {"status": "ok" if ok else "degraded", "detail": "; ".join(problems) or None, "version": __version__,
                "device": manager.device,
                "queue_length": manager.queue_length(), "running_job": manager.running_job(),
                "running_jobs": manager.running_jobs(),
                "viewer": getattr(request.app.state, "viewer_url", None), "worker": worker, "store": storage}
        return JSONResponse(body, status_code=200 if ok else 503)

    return app
