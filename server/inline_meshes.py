"""Inline meshes stored once: a spec's mesh given as vertices and faces is kept in the store's `inline_meshes` table
under the SHA-256 of its JSON text, and the stored spec names it (`"inline_mesh": digest`) in their place. A sweep
of 64 jobs over one inline mesh holds it once; listing jobs returns the reference unless asked for the meshes."""

from __future__ import annotations

import hashlib
import json
import sqlite3

REF = "inline_mesh"


def _walk(node, visit):
    if isinstance(node, list):
        return [_walk(v, visit) for v in node]
    if not isinstance(node, dict):
        return node
    out = {k: _walk(v, visit) for k, v in node.items()}
    return visit(out) if out.get("type") == "mesh" else out


def pack(db: sqlite3.Connection, spec: dict) -> dict:
    """`spec` with each inline mesh written to the table (once per content) and replaced by its digest."""

    def visit(mesh: dict) -> dict:
        if mesh.get("vertices") is None or mesh.get("faces") is None:
            return mesh
        data = json.dumps([mesh["vertices"], mesh["faces"]], separators=(",", ":"))
        digest = hashlib.sha256(data.encode()).hexdigest()
        db.execute("INSERT OR IGNORE INTO inline_meshes (digest, data) VALUES (?, ?)", (digest, data))
        return {k: v for k, v in mesh.items() if k not in ("vertices", "faces")} | {REF: digest}

    return _walk(spec, visit)


def unpack(db: sqlite3.Connection, spec: dict) -> dict:
    """`spec` with each reference replaced by the mesh's vertices and faces again (the spec as it was given)."""
    cache: dict[str, list] = {}

    def visit(mesh: dict) -> dict:
        digest = mesh.get(REF)
        if digest is None:
            return mesh
        if digest not in cache:
            row = db.execute("SELECT data FROM inline_meshes WHERE digest=?", (digest,)).fetchone()
            cache[digest] = json.loads(row[0]) if row else [None, None]
        vertices, faces = cache[digest]
        return {k: v for k, v in mesh.items() if k != REF} | {"vertices": vertices, "faces": faces}

    return _walk(spec, visit) if names_meshes(spec) else spec


def names_meshes(spec: dict) -> bool:
    """The stored spec refers to an inline mesh (whose vertices and faces `unpack` reads back)."""
    return REF in json.dumps(spec)
