"""The browser dashboard (`static/`) served by the FastAPI app: `/` is its page, `/static/…` its files."""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

STATIC_DIR = Path(__file__).resolve().parent.parent / "static"


def mount_static(app: FastAPI, directory: Path = STATIC_DIR) -> None:
    index = directory / "index.html"

    @app.get("/", include_in_schema=False)
    def dashboard():
        return FileResponse(index, media_type="text/html")

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon():  # what a browser asks for on pages that name no icon (a JSON answer, /health): the lab's SVG
        return FileResponse(directory / "favicon.svg", media_type="image/svg+xml")

    app.mount("/static", StaticFiles(directory=directory), name="static")
