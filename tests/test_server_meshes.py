"""Mesh files on the server: a client's scene names only files in the server's mesh folder (no /etc/passwd, no
`../`, no symlink out), and puts its own there with PUT /meshes/{name}, checked as a scene's mesh is."""

from __future__ import annotations

import os

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.meshes import inline_mesh_files
from solver import JobSpec
from tests import mesh_files
from tests.server_util import wait_status

TANK = {"type": "box", "lo": [0, 0, 0], "hi": [0.6, 0.6, 0.4]}
WATER = {"shape": {"type": "box", "lo": [0, 0, 0], "hi": [0.6, 0.4, 0.4]}}
BALL = mesh_files.icosphere(0.12, center=(0.3, 0.2, 0.2), subdivisions=1)
REFUSED = "scene.solids.0.shape.path: must be inside the server's mesh folder (a name from GET /meshes)"


def scene_with(path: str) -> dict:
    return {"kind": "custom", "spacing": 0.1, "container": TANK, "fluids": [WATER],
            "solids": [{"name": "ball", "shape": {"type": "mesh", "path": path}}]}


def job_with(path: str) -> dict:
    return {"scene": scene_with(path), "steps": 3}


@pytest.fixture
def lab(tmp_path):
    app = create_app(tmp_path / "data", device="cpu", start_worker=False)
    # a good mesh just outside the folder, and a link inside pointing to it
    outside = mesh_files.write(BALL, tmp_path / "data" / "outside.obj")
    (tmp_path / "data" / "meshes").mkdir(exist_ok=True)  # made at start-up
    os.symlink(outside, tmp_path / "data" / "meshes" / "link.obj")
    with TestClient(app) as client:
        yield client, app


OUTSIDE = ["/etc/passwd", "../../../../../../etc/passwd", "../outside.obj", "sub/../../outside.obj", "link.obj", "OUTSIDE_ABS"]


def _path(path, tmp_path):
    return str(tmp_path / "data" / "outside.obj") if path == "OUTSIDE_ABS" else path


@pytest.mark.parametrize("path", OUTSIDE)
def test_a_job_or_estimate_naming_a_file_outside_the_mesh_folder_is_refused(lab, tmp_path, path):
    client, _ = lab
    path = _path(path, tmp_path)
    for route in ("/jobs", "/jobs/estimate"):
        r = client.post(route, json=job_with(path))
        assert r.status_code == 422, (route, r.text)
        assert r.json()["detail"] == REFUSED  # says nothing of whether the file out there exists
    assert client.get("/jobs").json() == []


def test_the_refusal_is_the_same_for_a_file_that_exists_and_one_that_does_not(lab):
    client, _ = lab
    details = {client.post("/jobs", json=job_with(p)).json()["detail"] for p in ("/etc/passwd", "/etc/no-such-file.obj",
                                                                                    "../../../etc/shadow", "../nothing.obj")}
    assert details == {REFUSED}


@pytest.mark.parametrize("path", OUTSIDE)
def test_an_experiment_whose_sweep_names_a_file_outside_is_refused_whole(lab, tmp_path, path):
    client, _ = lab
    client.put("/meshes/ball.obj", content=BALL.export(file_type="obj").encode())
    path = _path(path, tmp_path)
    inside = [{"name": "ball", "shape": {"type": "mesh", "path": "ball.obj"}}]
    outside = [{"name": "ball", "shape": {"type": "mesh", "path": path}}]
    body = {"base": {"scene": scene_with("ball.obj"), "steps": 3}, "sweep": {"scene.solids": [inside, outside]}}
    for route in ("/experiments", "/experiments/estimate"):
        r = client.post(route, json=body)
        assert r.status_code == 422, (route, r.text)
        assert REFUSED in r.json()["detail"] and "configuration" in r.json()["detail"]
    assert client.get("/jobs").json() == []
    # a mesh container swept by its path alone
    tank = {"type": "mesh", "path": "tank.stl"}
    client.put("/meshes/tank.stl", content=mesh_files.box(TANK["lo"], TANK["hi"]).export(file_type="stl"))
    base = {"scene": scene_with("ball.obj") | {"container": tank}, "steps": 3}
    r = client.post("/experiments", json={"base": base, "sweep": {"scene.container.path": ["tank.stl", path]}})
    assert r.status_code == 422 and "scene.container.path: must be inside the server's mesh folder" in r.json()["detail"], r.text
    assert client.get("/jobs").json() == []


def test_a_missing_mesh_inside_the_folder_is_not_found(lab):
    client, _ = lab
    r = client.post("/jobs", json=job_with("nothing.obj"))
    assert r.status_code == 422 and "scene.solids.0.shape.path: mesh nothing.obj not found in the server's mesh folder" in r.text


def test_an_uploaded_mesh_is_listed_and_runs_in_a_job_by_its_name(tmp_path):
    meshes = tmp_path / "my-meshes"
    app = create_app(tmp_path / "data", device="cpu", mesh_dir=meshes)
    data = BALL.export(file_type="obj").encode()
    with TestClient(app) as client:
        r = client.put("/meshes/ball.obj", content=data)
        assert r.status_code == 201, r.text
        assert client.get("/meshes").json() == [{"name": "ball.obj", "bytes": len(data)}]
        assert (meshes / "ball.obj").read_bytes() == data
        assert client.put("/meshes/ball.obj", content=data).status_code == 409  # a queued job's file is never replaced
        r = client.post("/jobs", json=job_with("ball.obj"))
        assert r.status_code == 201, r.text
        done = wait_status(client, r.json()["id"], ("done", "failed"), timeout=180)
        assert done["status"] == "done", done["failure"]
        assert [s["name"] for s in done["summary"]["solids"]] == ["ball"]
        # the stored spec holds the file it read, so a resume reads it too; sent back as it is, it is accepted
        stored = done["spec"]["scene"]["solids"][0]["shape"]["path"]
        assert stored == str((meshes / "ball.obj").resolve())
        again = client.post("/jobs/estimate", json={"scene": done["spec"]["scene"], "steps": 3})
        assert again.status_code == 200, again.text


def test_the_mesh_folder_comes_from_the_environment_when_not_given(tmp_path, monkeypatch):
    monkeypatch.setenv("DFSPH_MESH_DIR", str(tmp_path / "env-meshes"))
    app = create_app(tmp_path / "data", device="cpu", start_worker=False)
    with TestClient(app) as client:
        assert client.put("/meshes/ball.obj", content=BALL.export(file_type="obj").encode()).status_code == 201
    assert (tmp_path / "env-meshes" / "ball.obj").is_file() and not (tmp_path / "data" / "meshes" / "ball.obj").exists()


@pytest.mark.parametrize("name, content, words", [
    ("open.obj", mesh_files.open_sphere(radius=0.1).export(file_type="obj").encode(), "is not closed"),
    ("flipped.obj", mesh_files.flipped_face(radius=0.1).export(file_type="obj").encode(), "not consistently oriented"),
    ("noise.stl", b"solid x\nthis is not an STL file\n", "mesh noise.stl"),
    ("empty.ply", b"", "empty"),
])
def test_a_broken_upload_is_refused_and_not_kept(lab, tmp_path, name, content, words):
    client, _ = lab
    r = client.put(f"/meshes/{name}", content=content)
    assert r.status_code == 422 and words in r.json()["detail"], r.text
    assert str(tmp_path) not in r.text  # the server's folders are not shown
    assert client.get("/meshes").json() == []
    assert sorted(os.listdir(tmp_path / "data" / "meshes")) == ["link.obj"]  # no scratch file left either


@pytest.mark.parametrize("name", ["ball.exe", ".hidden.obj", "a b.obj", "ball", "x" * 80 + ".obj"])
def test_an_upload_needs_a_plain_file_name_with_a_mesh_extension(lab, name):
    client, _ = lab
    r = client.put(f"/meshes/{name}", content=BALL.export(file_type="obj").encode())
    assert r.status_code == 422, r.text
    assert client.get("/meshes").json() == []


def test_an_upload_past_the_body_limit_is_refused(tmp_path):
    app = create_app(tmp_path / "data", device="cpu", start_worker=False, max_body_bytes=1000)
    with TestClient(app) as client:
        r = client.put("/meshes/ball.obj", content=BALL.export(file_type="obj").encode())  # ~3 kB
        assert r.status_code == 413
        assert client.get("/meshes").json() == []


def test_an_upload_without_the_token_is_refused(tmp_path):
    app = create_app(tmp_path / "data", device="cpu", start_worker=False, token="s3cret")
    data = BALL.export(file_type="obj").encode()
    with TestClient(app) as client:
        assert client.put("/meshes/ball.obj", content=data).status_code == 401
        assert client.put("/meshes/ball.obj", content=data, headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert client.get("/meshes").json() == []
        assert client.put("/meshes/ball.obj", content=data, headers={"Authorization": "Bearer s3cret"}).status_code == 201
        assert [m["name"] for m in client.get("/meshes").json()] == ["ball.obj"]


def test_inline_meshes_are_still_accepted(lab):
    client, _ = lab
    inline = {"type": "mesh", "vertices": BALL.vertices.tolist(), "faces": BALL.faces.tolist()}
    r = client.post("/jobs", json={"scene": scene_with("x") | {"solids": [{"name": "ball", "shape": inline}]}, "steps": 3})
    assert r.status_code == 201, r.text


def test_an_inline_face_index_past_int32_or_negative_is_a_422_naming_the_field(lab):
    client, _ = lab
    faces = BALL.faces.tolist()
    for bad in (2**63, 2**31, -1):
        inline = {"type": "mesh", "vertices": BALL.vertices.tolist(), "faces": [[0, 1, bad]] + faces}
        r = client.post("/jobs/estimate", json={"scene": scene_with("x") | {"solids": [{"name": "ball", "shape": inline}]}})
        assert r.status_code == 422, (bad, r.text)
        assert "faces" in r.text


def test_a_ray_worker_gets_the_meshes_triangles_not_a_path_on_the_head(tmp_path):
    # what RayJobManager sends: a worker on another node has none of the head's files
    path = mesh_files.write(BALL, tmp_path / "ball.obj")
    spec = JobSpec.model_validate(job_with(path))
    sent = inline_mesh_files(spec.model_dump(mode="json"))
    here = spec.scene.solids[0].shape.shape().to_mesh()
    os.remove(path)
    shape = sent["scene"]["solids"][0]["shape"]
    assert "path" not in shape and len(shape["faces"]) == len(BALL.faces)
    there = JobSpec.model_validate(sent).scene.solids[0].shape.shape().to_mesh()  # built without the file
    assert (here.vertices == there.vertices).all() and (here.faces == there.faces).all()


def test_a_defective_upload_is_refused_saying_where_unless_kept_with_repair_warn_and_run_so(lab, tmp_path):
    client, _ = lab
    data = mesh_files.cubes_sharing_an_edge().encode()
    r = client.put("/meshes/cubes.obj", content=data)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail.startswith("refused: mesh cubes.obj is not manifold: 1 edge with more than two faces (up to 4), e.g. (1, 1, 0)–(1, 1, 1)")
    assert "?repair=warn" in detail and client.get("/meshes").json() == []
    r = client.put("/meshes/cubes.obj?repair=warn", content=data)
    assert r.status_code == 201, r.text
    assert len(r.json()["warnings"]) == 1 and "is not manifold" in r.json()["warnings"][0]
    # a job naming it needs the mesh's repair: warn as well
    shape = {"type": "mesh", "path": "cubes.obj", "scale": 0.15, "translate": [0.1, 0.05, 0.1]}
    job = {"scene": scene_with("x") | {"solids": [{"name": "cubes", "shape": shape}]}, "steps": 2}
    r = client.post("/jobs", json=job)
    assert r.status_code == 422 and r.json()["detail"].startswith("scene.solids.0.shape.path: mesh cubes.obj is not manifold")
    shape["repair"] = "warn"
    r = client.post("/jobs", json=job)
    assert r.status_code == 201, r.text


def test_a_job_with_a_mesh_run_as_it_is_carries_the_warning_into_its_summary(tmp_path):
    app = create_app(tmp_path / "data", device="cpu")
    with TestClient(app) as client:
        assert client.put("/meshes/cubes.obj?repair=warn", content=mesh_files.cubes_sharing_an_edge().encode()).status_code == 201
        shape = {"type": "mesh", "path": "cubes.obj", "scale": 0.15, "translate": [0.1, 0.05, 0.1], "repair": "warn"}
        r = client.post("/jobs", json={"scene": scene_with("x") | {"solids": [{"name": "cubes", "shape": shape}]}, "steps": 2})
        assert r.status_code == 201, r.text
        done = wait_status(client, r.json()["id"], ("done", "failed"), timeout=180)
        assert done["status"] == "done", done["failure"]
        warnings = done["summary"]["setup"]["warnings"]
        assert len(warnings) == 1 and warnings[0].startswith("scene.solids.0.shape: mesh cubes.obj is not manifold: 1 edge")


def test_a_thin_solid_is_accepted_and_one_too_small_refused_with_the_field_named(tmp_path):
    app = create_app(tmp_path / "data", device="cpu", start_worker=False)
    with TestClient(app) as client:
        # thin, lying flat or tilted so that its bounds are thick: its particles go on its mid-surface (issue 28)
        flat = mesh_files.box((0.1, 0.1, 0.1), (0.5, 0.13, 0.3)).export(file_type="stl")
        slab = mesh_files.tilted_slab((0.3, 0.25, 0.2), 0.2, 0.03).export(file_type="stl")
        for name, data in (("flat.stl", flat), ("slab.stl", slab)):
            assert client.put(f"/meshes/{name}", content=data).status_code == 201
            r = client.post("/jobs", json=job_with(name))
            assert r.status_code == 201, r.text
        # smaller than its particles' depth twice all over: refused when the job is given
        speck = mesh_files.box((0.3, 0.2, 0.2), (0.33, 0.23, 0.23)).export(file_type="stl")
        assert client.put("/meshes/speck.stl", content=speck).status_code == 201
        r = client.post("/jobs", json=job_with("speck.stl"))
        assert r.status_code == 422 and "solids.0 ('ball'): its largest extent" in r.text, r.text
