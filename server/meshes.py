"""The server's mesh folder: the only files a client's scene may name by `path`, and the routes that fill it.

A mesh `path` in a spec from a client is taken relative to the folder (`<data>/meshes`, or `--mesh-dir`),
resolved (symlinks, `..`) and refused unless it lands on a file inside; the spec keeps the resolved path,
so a resumed job reads the same file. The rule is in force for the whole of every HTTP request
(`MeshPathsConfined`), so each route that validates a spec — jobs, experiments and each job of their
sweeps, estimates, live changes — is covered without naming it. Files arrive by `PUT /meshes/{name}`.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Annotated

from fastapi import FastAPI, Query, Request
from fastapi import Path as PathParam
from pydantic_core import PydanticCustomError
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException

from solver.geometry import GeometryError, load_mesh
from solver.geometry.mesh import MeshDefectError
from solver.scene_file import Repair, mesh_path_rule

from .store import StorageError

MESH_DIR_ENV = "DFSPH_MESH_DIR"
REPAIR_QUERY = ("'none': a mesh with defects (holes, edges of more than two faces, inconsistent orientation, "
                "self-intersections) is refused, the answer naming where each is; 'warn': kept, its defects answered as "
                "`warnings` (a scene naming it needs the mesh's repair: warn too)")
NAME_PATTERN = r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}\.(obj|stl|ply|off)$"
MeshName = Annotated[str, PathParam(pattern=NAME_PATTERN, description="file name: letters, digits, _ . - and a mesh "
                                                                        "extension (obj, stl, ply, off)")]


def mesh_folder(data_dir: str | Path, given: str | Path | None = None, environ=None) -> Path:
    """The folder: `given` where given, else $DFSPH_MESH_DIR, else `<data_dir>/meshes`; created if it can be."""
    environ = os.environ if environ is None else environ
    folder = Path(given or environ.get(MESH_DIR_ENV) or Path(data_dir) / "meshes")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:  # a full or read-only disk: the server still starts (uploads answer 503, paths "not found")
        pass
    return folder.resolve()


class MeshFolder:
    def __init__(self, folder: Path):
        self.folder = folder
        self._clean_interrupted_uploads()

    def _clean_interrupted_uploads(self) -> None:
        """An upload killed mid-way (SIGKILL during PUT /meshes) leaves its scratch folder: removed at start."""
        try:
            for scratch in self.folder.glob(".upload-*"):
                shutil.rmtree(scratch, ignore_errors=True)
        except OSError:
            pass

    def resolve(self, path: str) -> str:
        """`path` as the file inside the folder it names, or a 422 error; never says whether a file outside exists."""
        try:
            resolved = (self.folder / path).resolve()  # an absolute `path` replaces the folder
            inside = resolved.is_relative_to(self.folder)
        except (OSError, ValueError, RuntimeError):  # a NUL byte, a name too long, a symlink loop
            inside = False
        if not inside:
            raise PydanticCustomError("mesh_path", "must be inside the server's mesh folder (a name from GET /meshes)")
        if not os.path.isfile(resolved):
            raise PydanticCustomError("mesh_path", "mesh {path} not found in the server's mesh folder (GET /meshes lists it)",
                                      {"path": path[:100]})
        return str(resolved)

    def listing(self) -> list[dict]:
        """The files a job may name by their name alone (a link placed here counts where it stays inside)."""
        try:
            names = sorted(n for n in os.listdir(self.folder) if re.match(NAME_PATTERN, n))
        except OSError:
            return []
        entries = []
        for name in names:
            try:
                entries.append({"name": name, "bytes": os.path.getsize(self.resolve(name))})
            except (PydanticCustomError, OSError):
                continue
        return entries

    def put(self, name: str, data: bytes, repair: Repair = "none") -> dict:
        """Keep `data` as `name` if it reads as a closed mesh (the checks a scene's mesh gets), or with repair="warn"
        as any mesh it reads as (its defects answered as warnings); a taken name is refused, so a queued or resumed
        job never finds another file under the path it was given."""
        dest = self.folder / name
        if os.path.lexists(dest):
            raise HTTPException(409, f"mesh {name} exists already: upload under another name")
        try:
            scratch = Path(tempfile.mkdtemp(prefix=".upload-", dir=self.folder))  # a dot name: never listed
        except OSError as e:
            raise StorageError(str(e)) from None
        try:
            tmp = scratch / name  # the file's own name and extension: trimesh reads by extension, messages say the name
            try:
                tmp.write_bytes(data)
            except OSError as e:
                raise StorageError(str(e)) from None
            try:
                mesh = load_mesh(tmp, repair)
            except MeshDefectError as e:
                hint = "or upload it with ?repair=warn to keep it as it is (and give the scene's mesh repair: warn)"
                raise HTTPException(422, f"refused: {e.message(hint)}") from None
            except GeometryError as e:
                raise HTTPException(422, f"mesh {name} refused: {str(e).replace(str(tmp), name)}") from None
            try:
                os.link(tmp, dest)  # fails if the name was taken meanwhile, where a rename would replace it
            except FileExistsError:
                raise HTTPException(409, f"mesh {name} exists already: upload under another name") from None
            except OSError as e:
                raise StorageError(str(e)) from None
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
        return {"name": name, "bytes": len(data)} | ({"warnings": list(mesh.warnings)} if mesh.warnings else {})


class MeshPathsConfined:
    """ASGI middleware: every spec validated while an HTTP request is handled (the body, its sweep's jobs, a stored
    spec re-checked) takes its mesh paths through `MeshFolder.resolve`. A context variable carries the rule, and
    the request's thread-pool calls inherit it."""

    def __init__(self, app, folder: MeshFolder):
        self.app = app
        self.folder = folder

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        with mesh_path_rule(self.folder.resolve):
            return await self.app(scope, receive, send)


def add_mesh_routes(app: FastAPI, folder: MeshFolder, mutating: list) -> None:
    @app.get("/meshes", summary="the meshes a scene may name by `path`: file names and sizes")
    def list_meshes():
        return folder.listing()

    @app.put("/meshes/{name}", status_code=201, dependencies=mutating,
             summary="upload a mesh file (the raw bytes as the body, at most the server's body limit); kept only if it "
                     "is a closed mesh, or with ?repair=warn if it reads as a mesh at all",
             openapi_extra={"requestBody": {"content": {"application/octet-stream": {}}}})
    async def put_mesh(name: MeshName, request: Request, repair: Annotated[Repair, Query(description=REPAIR_QUERY)] = "none"):
        data = await request.body()
        if not data:
            raise HTTPException(422, "the body is empty: send the mesh file's bytes")
        return await run_in_threadpool(folder.put, name, data, repair)  # the checks take a while on a large mesh


def inline_mesh_files(node):
    """A spec (or any part of one) with each mesh file's triangles given inline instead of its path: for a worker
    that may run on a node without this host's files (Ray). The triangles are those the file gives after its
    checks, so the worker builds the same solid; a file that cannot be read keeps its path, for the worker to report."""
    if isinstance(node, list):
        return [inline_mesh_files(v) for v in node]
    if not isinstance(node, dict):
        return node
    out = {k: inline_mesh_files(v) for k, v in node.items()}
    if out.get("type") == "mesh" and isinstance(out.get("path"), str):
        try:
            mesh = load_mesh(out["path"], out.get("repair", "none"))
        except GeometryError:
            return out
        out.pop("path")
        out |= {"vertices": mesh.vertices.tolist(), "faces": mesh.faces.tolist()}
    return out
