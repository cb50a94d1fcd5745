"""Test plans: ordered steps of profiles with criteria, graded from a run's metrics."""

from loadsim.plans.criteria import evaluate, frequencies_hz, grade, parse_metric, unit_of
from loadsim.plans.schema import Criterion, PlanBody, Step, load_plan

__all__ = ["Criterion", "PlanBody", "Step", "evaluate", "frequencies_hz", "grade", "load_plan", "parse_metric", "unit_of"]
