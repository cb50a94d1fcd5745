"""Self-contained HTML reports: a page of titled fragments (:mod:`.page`), a run's sections
(:mod:`.run`), an execution's (:mod:`.execution`), a model validation's (:mod:`.validation`),
a campaign's (:mod:`.campaign`) and a drive's (:mod:`.drive`)."""

from loadsim.reports.campaign import campaign_sections
from loadsim.reports.drive import drive_sections
from loadsim.reports.execution import execution_sections
from loadsim.reports.page import Fragment, render_page
from loadsim.reports.run import run_sections
from loadsim.reports.validation import validation_sections

__all__ = ["Fragment", "campaign_sections", "drive_sections", "execution_sections", "render_page", "run_sections", "validation_sections"]
