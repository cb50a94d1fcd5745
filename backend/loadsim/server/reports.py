"""Reports as the services give them: a stored run's or an execution's self-contained HTML page."""

from __future__ import annotations

from pydantic_core import to_jsonable_python
from sqlalchemy.orm import Session

from loadsim.reports import execution_sections, render_page, run_sections
from loadsim.reports.run import DEFAULT_MAX_POINTS, MIN_MAX_POINTS
from loadsim.server.plans import execution_summary, get_execution
from loadsim.server.runs import get_run

__all__ = ["DEFAULT_MAX_POINTS", "MIN_MAX_POINTS", "execution_report", "run_report"]


def run_report(session: Session, run_id: str, max_points: int) -> tuple[str, str]:
    """The report of a stored run: its file name and its page, time plots decimated to ``max_points``."""
    run = get_run(session, run_id)
    return f"run-{run.id}-report.html", render_page(f"Run {run.profile_name}", run_sections(session, run, max_points))


def execution_report(session: Session, execution_id: int, max_points: int) -> tuple[str, str]:
    """The report of a plan's execution, each step run's sections included: its file name and its page."""
    execution = get_execution(session, execution_id)
    summary = to_jsonable_python(execution_summary(session, execution))
    sections = execution_sections(session, summary, execution.plan_version.body, max_points)
    return f"execution-{execution.id}-report.html", render_page(f"Test plan {execution.plan_name}: {execution.state}", sections)
