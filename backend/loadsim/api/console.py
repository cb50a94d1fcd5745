"""The browser console's files, served with plotly.js from the installed plotly package (offline)."""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

__all__ = ["mount_console", "FRONTEND_DIR"]

FRONTEND_DIR = Path(__file__).resolve().parents[3] / "frontend"


def _plotly_js() -> Path:
    import plotly

    return Path(plotly.__file__).parent / "package_data" / "plotly.min.js"


def mount_console(app: FastAPI) -> None:
    """``/`` is the console when the frontend is present, else the API's documentation."""

    @app.get("/static/plotly.min.js", include_in_schema=False)
    def plotly_js():
        return FileResponse(_plotly_js(), media_type="application/javascript")

    index = FRONTEND_DIR / "index.html"
    if index.exists():
        app.mount("/console", StaticFiles(directory=FRONTEND_DIR, html=True), name="console")

    @app.get("/", include_in_schema=False)
    def root():
        return RedirectResponse("/console/" if index.exists() else "/docs")
