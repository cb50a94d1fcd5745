"""Reports as the services give them: a stored run's, an execution's, a campaign's or a drive's self-contained HTML page."""

from __future__ import annotations

from pydantic_core import to_jsonable_python
from sqlalchemy.orm import Session

from loadsim.reports import campaign_sections, drive_sections, execution_sections, render_page, run_sections
from loadsim.reports.run import DEFAULT_MAX_POINTS, MIN_MAX_POINTS
from loadsim.server.campaigns import get_campaign
from loadsim.server.drives import get_drive
from loadsim.server.plans import execution_summary, get_execution
from loadsim.server.runs import get_run
from loadsim.storage.campaigns import iter_samples
from loadsim.storage.drives import read_samples

__all__ = ["DEFAULT_MAX_POINTS", "MIN_MAX_POINTS", "campaign_report", "drive_report", "execution_report", "run_report"]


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


def campaign_report(session: Session, campaign_id: int) -> tuple[str, str]:
    """The report of a campaign, its stored samples read a page at a time: its file name and its page."""
    row = get_campaign(session, campaign_id)
    sections = campaign_sections(row, iter_samples(session.get_bind(), row.id))
    return f"campaign-{row.id}-report.html", render_page(f"Campaign {row.name}: {row.state}", sections)


def drive_report(session: Session, drive_id: int) -> tuple[str, str]:
    """The report of a drive, with its history and, once ended, its samples: its file name and its page."""
    row = get_drive(session, drive_id)
    title = f"Drive iteration of {row.profile_name} (v{row.profile_version}): {row.state}"
    return f"drive-{row.id}-report.html", render_page(title, drive_sections(row, read_samples(row)))
