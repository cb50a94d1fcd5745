"""Self-contained HTML reports: a page of titled fragments (:mod:`.page`), a run's sections
(:mod:`.run`) and an execution's (:mod:`.execution`)."""

from loadsim.reports.execution import execution_sections
from loadsim.reports.page import Fragment, render_page
from loadsim.reports.run import run_sections

__all__ = ["Fragment", "execution_sections", "render_page", "run_sections"]
