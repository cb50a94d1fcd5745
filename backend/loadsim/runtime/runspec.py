"""What a run is asked to do: a profile, controller overrides, limits that only tighten, and
optionally a stored drive to play."""

from __future__ import annotations

import base64
import uuid
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from loadsim.errors import ConfigError, describe_validation_error
from loadsim.physics.bench import BenchConfig, ControllerDefaults, merge
from loadsim.profiles import Profile

__all__ = ["RunSpec", "controller_settings", "decode_drive", "encode_drive"]


class RunSpec(BaseModel):
    """A run specification as the worker receives it."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    run_id: str = Field(default_factory=lambda: uuid.uuid4().hex, min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")
    profile: Profile
    controller: dict[str, Any] = Field(default_factory=dict, description="overrides of the bench's controller section")
    limits: dict[str, float] = Field(default_factory=dict, description="interlock limits that tighten the bench's")
    drive_id: int | None = Field(None, description="the stored drive the loop follows, if any (the record's name for it)")
    drive: str | None = Field(None, description="its samples, one per profile sample: float64 little-endian, base64 (encode_drive)")

    def drive_n(self) -> np.ndarray | None:
        """The drive's samples (a writable float64 array), or None when the run plays none."""
        return None if self.drive is None else decode_drive(self.drive)


def encode_drive(drive_n: np.ndarray) -> str:
    """A drive as the worker's command channel carries it: exact, and a tenth of its JSON text."""
    return base64.b64encode(np.ascontiguousarray(drive_n, dtype="<f8").tobytes()).decode("ascii")


def decode_drive(text: str) -> np.ndarray:
    """The inverse of :func:`encode_drive`."""
    return np.frombuffer(base64.b64decode(text, validate=True), dtype="<f8").astype(np.float64)


def controller_settings(bench: BenchConfig, overrides: dict[str, Any], base: ControllerDefaults | None = None) -> ControllerDefaults:
    """The bench's controller section (or ``base``, the settings a run has in force) with overrides applied, validated.

    The control period is the bench's (the loop ticks at it); overrides cannot change it.
    """
    if "period_s" in overrides and overrides["period_s"] != bench.controller.period_s:
        raise ConfigError("controller.period_s: the control period is the bench's and cannot be overridden")
    try:
        return ControllerDefaults.model_validate(merge((base or bench.controller).model_dump(), overrides))
    except ValidationError as exc:
        raise ConfigError(describe_validation_error(exc, "controller.")) from None
