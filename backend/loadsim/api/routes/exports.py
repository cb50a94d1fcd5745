"""A stored run as files: full-rate exports (CSV, MAT, HDF5) and its self-contained HTML report."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Query
from fastapi.responses import HTMLResponse, StreamingResponse

from loadsim.api.context import REPORT_CSP
from loadsim.api.deps import CurrentUser, SessionDep
from loadsim.api.downloads import FORMATS, export_response, file_responses
from loadsim.server.reports import DEFAULT_MAX_POINTS, MIN_MAX_POINTS, run_report
from loadsim.server.runs import get_run

router = APIRouter(prefix="/runs", tags=["exports"])


@router.get(
    "/{run_id}/export",
    response_class=StreamingResponse,
    responses=file_responses(*FORMATS),
    summary="every stored sample, full rate, as csv, mat (MATLAB v5) or h5 (HDF5); streamed",
)
def export(run_id: str, session: SessionDep, _user: CurrentUser, format: Literal["csv", "mat", "h5"] = Query(...)):
    return export_response(session, get_run(session, run_id), format)


@router.get("/{run_id}/report", response_class=HTMLResponse, summary="self-contained HTML report (opens offline)")
def report(
    run_id: str, session: SessionDep, _user: CurrentUser, max_points: int = Query(DEFAULT_MAX_POINTS, ge=MIN_MAX_POINTS, le=200_000)
):
    filename, page = run_report(session, run_id, max_points)
    return HTMLResponse(page, headers={"Content-Security-Policy": REPORT_CSP, "Content-Disposition": f'inline; filename="{filename}"'})
