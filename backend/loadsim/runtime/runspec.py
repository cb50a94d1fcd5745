"""What a run is asked to do: a profile, controller overrides and limits that only tighten."""

from __future__ import annotations

import uuid
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from loadsim.errors import ConfigError, describe_validation_error
from loadsim.physics.bench import BenchConfig, ControllerDefaults, merge
from loadsim.profiles import Profile

__all__ = ["RunSpec", "controller_settings"]


class RunSpec(BaseModel):
    """A run specification as the worker receives it."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    run_id: str = Field(default_factory=lambda: uuid.uuid4().hex, min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")
    profile: Profile
    controller: dict[str, Any] = Field(default_factory=dict, description="overrides of the bench's controller section")
    limits: dict[str, float] = Field(default_factory=dict, description="interlock limits that tighten the bench's")


def controller_settings(bench: BenchConfig, overrides: dict[str, Any]) -> ControllerDefaults:
    """The bench's controller section with overrides applied, validated.

    The control period is the bench's (the loop ticks at it); overrides cannot change it.
    """
    if "period_s" in overrides and overrides["period_s"] != bench.controller.period_s:
        raise ConfigError("controller.period_s: the control period is the bench's and cannot be overridden")
    try:
        return ControllerDefaults.model_validate(merge(bench.controller.model_dump(), overrides))
    except ValidationError as exc:
        raise ConfigError(describe_validation_error(exc, "controller.")) from None
