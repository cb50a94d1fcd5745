"""Self-contained HTML reports: a page of titled fragments (:mod:`.page`) and a run's sections (:mod:`.run`)."""

from loadsim.reports.page import Fragment, render_page
from loadsim.reports.run import run_sections

__all__ = ["Fragment", "render_page", "run_sections"]
