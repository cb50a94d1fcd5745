"""The plan document (JSON for the API, the same as YAML for ``loadsim plan run FILE``)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from loadsim.errors import ConfigError, describe_validation_error
from loadsim.plans.criteria import MAX_RESPONSE_FREQUENCIES, frequencies_hz, parse_metric
from loadsim.profiles import Profile, StoredText

__all__ = ["Criterion", "Iterate", "Step", "PlanBody", "Policy", "load_plan", "read_document"]

Policy = Literal["stop", "continue"]
_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)


class Criterion(BaseModel):
    """A metric of the run and its limits: ``lower`` and/or ``upper`` (inclusive), or ``equals`` within ``tolerance``."""

    model_config = _STRICT
    metric: StoredText = Field(
        min_length=1, max_length=100, description="a metrics key, or gain_db_at_hz[F] / phase_deg_at_hz[F] with F in Hz"
    )
    lower: float | None = Field(None, description="inclusive lower limit, in the metric's unit")
    upper: float | None = Field(None, description="inclusive upper limit, in the metric's unit")
    equals: float | None = Field(None, description="the expected value (alone, without lower or upper)")
    tolerance: float = Field(0.0, ge=0, description="how far from equals still passes, in the metric's unit")

    @field_validator("metric")
    @classmethod
    def _known(cls, name: str) -> str:
        parse_metric(name)
        return name

    @model_validator(mode="after")
    def _limits(self):
        if self.equals is not None and (self.lower is not None or self.upper is not None):
            raise ValueError("give equals alone, or lower and/or upper")
        if self.equals is None and self.lower is None and self.upper is None:
            raise ValueError("give at least one of lower, upper or equals")
        if self.lower is not None and self.upper is not None and self.lower > self.upper:
            raise ValueError(f"lower ({self.lower:g}) is above upper ({self.upper:g})")
        if self.tolerance and self.equals is None:
            raise ValueError("tolerance goes with equals")
        return self


class Iterate(BaseModel):
    """Drive iteration as the step: a drive learnt for the step's stored profile, graded by its final rms error."""

    model_config = _STRICT
    max_repeats: int = Field(5, ge=1, le=50, description="repeats after the uncompensated one, at most")
    until_rms_error_n: float = Field(gt=0, description="stop once the rms error is at most this (N); the step passes if it got there")
    model_only: bool = Field(True, description="iterate on the noise-free model alone; false: the simulated bench with sensor noise")


class Step(BaseModel):
    """One profile run (``repeat`` times), graded by its criteria; or, with ``iterate``, a drive iteration of the profile."""

    model_config = _STRICT
    name: StoredText = Field(min_length=1, max_length=200)
    profile_key: StoredText | None = Field(
        None, min_length=1, max_length=300, description="a library profile's key, e.g. thesis/loading-3kn-5hz"
    )
    profile_id: int | None = Field(None, ge=1, le=2**31 - 1, description="a stored profile (its latest version at run time)")
    profile: Profile | None = Field(None, description="an inline profile")
    controller: dict[str, Any] = Field(default_factory=dict, description="overrides of the bench's controller section")
    limits: dict[str, float] = Field(default_factory=dict, description="interlock limits that only tighten the bench's")
    allow_saturation: bool = False
    repeat: int = Field(1, ge=1, le=100, description="runs of this step, each graded")
    pause_before: bool = Field(False, description="wait for an operator's continue before this step")
    pause_message: StoredText = Field("", max_length=2000)
    on_failure: Policy | None = Field(None, description="null: the plan's policy")
    criteria: list[Criterion] = Field(default_factory=list, max_length=50)
    iterate: Iterate | None = Field(None, description="learn a drive for the profile instead of running it (a stored profile)")
    drive_id: int | None = Field(
        None, ge=1, le=2**31 - 1, description="a stored drive the step's runs play (see POST /runs); a step without one plays none"
    )

    @field_validator("criteria")
    @classmethod
    def _few_frequencies(cls, criteria: list[Criterion]) -> list[Criterion]:
        count = len(frequencies_hz(criteria))
        if count > MAX_RESPONSE_FREQUENCIES:
            raise ValueError(
                f"the criteria ask for the response at {count} frequencies; a run reports it at {MAX_RESPONSE_FREQUENCIES} at most"
            )
        return criteria

    @model_validator(mode="after")
    def _one_profile(self):
        given = [name for name in ("profile_key", "profile_id", "profile") if getattr(self, name) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of profile_key, profile_id and profile (got {', '.join(given) or 'none'})")
        if self.drive_id is not None and (self.profile is not None or self.iterate is not None):
            raise ValueError("drive_id plays a stored drive in a run step of a stored profile: give profile_key or profile_id, no iterate")
        if self.iterate is not None:
            if self.profile is not None:
                raise ValueError("iterate learns a drive for a stored profile: give profile_key or profile_id")
            kept = [name for name in ("criteria", "limits", "allow_saturation") if getattr(self, name)]
            if kept:
                raise ValueError(
                    f"an iterate step is graded by until_rms_error_n and runs nothing on the bench: leave out {', '.join(kept)}"
                )
        return self


class PlanBody(BaseModel):
    """An ordered list of steps and what a failed or errored step does to the rest."""

    model_config = _STRICT
    name: StoredText = Field(min_length=1, max_length=200)
    description: StoredText = Field("", max_length=5000)
    on_failure: Policy = Field("stop", description="stop: skip the remaining steps after a failed or errored one")
    steps: list[Step] = Field(min_length=1, max_length=100)

    def policy(self, step: Step) -> Policy:
        return step.on_failure or self.on_failure


def read_document(path: Path, what: str) -> dict[str, Any]:
    """The mapping a ``.yaml``, ``.yml`` or ``.json`` file holds (``what``: whose fields, for the
    message); ConfigError in one line naming the file."""
    try:
        text = path.read_text(encoding="utf-8")
        data = json.loads(text) if path.suffix.lower() == ".json" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the file: {exc.strerror if isinstance(exc, OSError) else exc}") from None
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        kind = "JSON" if path.suffix.lower() == ".json" else "YAML"
        raise ConfigError(f"{path.name}: invalid {kind}: {str(exc).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path.name}: expected a mapping of {what} fields at the top level")
    return data


def load_plan(path: str | os.PathLike[str]) -> PlanBody:
    """Read and validate a plan file (``.yaml``, ``.yml`` or ``.json``); ConfigError in one line."""
    path = Path(path)
    data = read_document(path, "plan")
    try:
        return PlanBody.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{path.name}: {describe_validation_error(exc)}") from None
