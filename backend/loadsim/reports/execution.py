"""An execution's report sections: the verdict, every step run with its measurements, the plan,
then each step run's own run sections (one heading level down)."""

from __future__ import annotations

from sqlalchemy.orm import Session

from loadsim.reports.page import Fragment, json_block, paragraph, table
from loadsim.reports.run import DEFAULT_MAX_POINTS, run_sections
from loadsim.storage.models import Run

__all__ = ["execution_sections"]


def _measurements(step: dict) -> str:
    if not step["measurements"]:
        return paragraph("No criteria were graded.")
    rows = [
        (m["metric"], m["value"], m["unit"], m["lower"], m["upper"], m["equals"], "PASS" if m["passed"] else "FAIL")
        for m in step["measurements"]
    ]
    return table(rows, header=("metric", "value", "unit", "lower", "upper", "equals", "result"))


def _step_title(step: dict) -> str:
    return f"Step {step['index'] + 1}: {step['name']} (repeat {step['repeat_index'] + 1}): {step['state']}"


def execution_sections(session: Session, execution: dict, plan_body: dict, max_points: int = DEFAULT_MAX_POINTS) -> list[Fragment]:
    """The sections of an execution's report; ``execution`` is its API form (``GET /executions/{id}``)."""
    summary = [
        ("execution", execution["id"]), ("plan", f"{execution['plan_name']} (id {execution['plan_id']}, version {execution['plan_version']})"),
        ("operator", execution["operator"]), ("state", execution["state"]), ("verdict", execution["verdict"] or "none"),
        ("message", execution["message"]), ("created at", execution["created_at"]), ("started at", execution["started_at"]),
        ("ended at", execution["ended_at"]),
    ]  # fmt: skip
    steps = [
        (
            s["index"] + 1,
            s["name"],
            s["repeat_index"] + 1,
            s["state"],
            s["run_id"] or "none",
            s["message"],
            "\n".join(m["text"] for m in s["measurements"]),
        )
        for s in execution["steps"]
    ]
    sections = [
        Fragment("Verdict", table(summary)),
        Fragment("Steps", table(steps, header=("#", "step", "repeat", "state", "run", "message", "measurements"))),
        Fragment("Plan", json_block(plan_body, "Plan document (JSON)")),
    ]
    for step in execution["steps"]:
        run = session.get(Run, step["run_id"]) if step["run_id"] else None
        sections.append(Fragment(_step_title(step), _measurements(step) + ("" if run else paragraph("This step did not run."))))
        if run is not None:
            sections += run_sections(session, run, max_points, level=3)
    return sections
