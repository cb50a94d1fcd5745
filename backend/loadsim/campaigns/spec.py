"""The campaign specification (YAML or JSON): a base bench, parameter distributions, profiles,
criteria and a budget; :func:`load_campaign` validates it and resolves its bench and profiles.

A parameter is a dotted bench key, as ``--set`` names it, with a distribution around its
``nominal`` value (default: the base bench's). Spreads are absolute, in the key's unit, or
relative to the nominal when written with a percent sign (``tolerance: ±10 %``, ``std: 2 %``)::

    parameters:
      supply.pressure_mpa: {distribution: uniform, tolerance: ±5 %}
      spring.stiffness_n_per_mm: {distribution: normal, std: 3 %, lower: 1017, upper: 1243}
      valve.rated_flow_l_min: {distribution: triangular, low: 22, high: 27}
"""

from __future__ import annotations

import math
import os
import re
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PlainSerializer, ValidationError, ValidationInfo, field_validator, model_validator
from scipy.special import ndtr, ndtri

from loadsim.errors import ConfigError, describe_validation_error
from loadsim.physics.bench import BenchConfig, default_bench_path, load_bench
from loadsim.plans import Criterion
from loadsim.plans.schema import read_document
from loadsim.profiles import PROFILE_SUFFIXES, Profile, StoredText, load_profile, profiles_dir
from loadsim.profiles.schema import BenchKey

__all__ = [
    "Budget",
    "Campaign",
    "CampaignSpec",
    "Distribution",
    "MAX_SAMPLES",
    "Normal",
    "Spread",
    "Triangular",
    "Uniform",
    "load_campaign",
    "resolve_campaign",
]

#: The most samples one campaign may ask for.
MAX_SAMPLES = 1_000_000
_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
_TINY = 1e-12  # keeps a normal's inverse CDF finite at a draw of exactly 0
_SPREAD = re.compile(r"^\s*(?:±|\+-|\+/-)?\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*(%?)\s*$")


@dataclass(frozen=True)
class Spread:
    """A non-negative spread, absolute (in the parameter's unit) or relative to the nominal."""

    value: float
    relative: bool

    def about(self, nominal: float) -> float:
        return self.value * abs(nominal) if self.relative else self.value


def _spread(raw: Any) -> Spread:
    if isinstance(raw, bool):
        raise ValueError("expected a number or a percentage such as '±5 %'")
    if isinstance(raw, (int, float)):
        value, relative = float(raw), False
    elif isinstance(raw, str) and (match := _SPREAD.match(raw)):
        value, relative = float(match.group(1)), bool(match.group(2))
        value = value / 100 if relative else value
    else:
        raise ValueError(f"{raw!r}: expected a number or a percentage such as '±5 %'")
    if not (math.isfinite(value) and value >= 0):
        raise ValueError("must be a non-negative number")
    return Spread(value, relative)


def _spread_json(spread: Spread) -> float | str:
    """A spread as it is written (``'5 %'`` or a number), so a dumped specification validates again."""
    return f"{round(spread.value * 100, 12):g} %" if spread.relative else spread.value


SpreadField = Annotated[
    Any,
    Field(description="a number in the parameter's unit, or a percentage of the nominal: '±5 %'"),
    PlainSerializer(_spread_json),
]


class _Distribution(BaseModel, ABC):
    model_config = _STRICT
    nominal: float | None = Field(None, description="the centre of the spread (default: the base bench's value)")
    lower: float | None = Field(None, description="no draw below this (the distribution is truncated)")
    upper: float | None = Field(None, description="no draw above this")

    @model_validator(mode="after")
    def _bounds_ordered(self):
        if self.lower is not None and self.upper is not None and self.lower >= self.upper:
            raise ValueError(f"lower ({self.lower:g}) must be below upper ({self.upper:g})")
        return self

    def probability_range(self, nominal: float) -> tuple[float, float]:
        """The cumulative probabilities of the bounds; ConfigError if they leave nothing to draw."""
        low = 0.0 if self.lower is None else self._cdf(self.lower, nominal)
        high = 1.0 if self.upper is None else self._cdf(self.upper, nominal)
        if not high > low:
            raise ConfigError("lower .. upper leave no probability to draw from")
        return low, high

    def quantile(self, fraction: float, nominal: float) -> float:
        """The value at ``fraction`` (0 .. 1) of the distribution truncated to its bounds (inverse CDF)."""
        low, high = self.probability_range(nominal)
        p = min(max(low + fraction * (high - low), _TINY), 1 - _TINY)
        value = self._ppf(p, nominal)
        return min(max(value, -math.inf if self.lower is None else self.lower), math.inf if self.upper is None else self.upper)

    @abstractmethod
    def _cdf(self, x: float, nominal: float) -> float:
        """The cumulative probability at x, untruncated."""

    @abstractmethod
    def _ppf(self, p: float, nominal: float) -> float:
        """The value at cumulative probability p, untruncated."""


class Normal(_Distribution):
    """A normal distribution: ``mean`` (default: the nominal) and ``std``, truncated to the bounds."""

    distribution: Literal["normal"]
    mean: float | None = Field(None, description="default: the nominal")
    std: SpreadField

    @field_validator("std")
    @classmethod
    def _std(cls, raw: Any) -> Spread:
        return _spread(raw)

    def _cdf(self, x: float, nominal: float) -> float:
        mean, std = self._mean_std(nominal)
        return float(ndtr((x - mean) / std)) if std > 0 else float(x >= mean)

    def _ppf(self, p: float, nominal: float) -> float:
        mean, std = self._mean_std(nominal)
        return mean + std * float(ndtri(p)) if std > 0 else mean

    def _mean_std(self, nominal: float) -> tuple[float, float]:
        mean = nominal if self.mean is None else self.mean
        return mean, self.std.about(nominal)


class Uniform(_Distribution):
    """A uniform distribution over ``low`` .. ``high``, or over the nominal ± ``tolerance``."""

    distribution: Literal["uniform"]
    low: float | None = None
    high: float | None = None
    tolerance: SpreadField = None

    @field_validator("tolerance")
    @classmethod
    def _tolerance(cls, raw: Any) -> Spread | None:
        return None if raw is None else _spread(raw)

    @model_validator(mode="after")
    def _one_range(self):
        _one_range(self.low, self.high, self.tolerance)
        return self

    def _cdf(self, x: float, nominal: float) -> float:
        low, high = _range(self, nominal)
        return min(max((x - low) / (high - low), 0.0), 1.0)

    def _ppf(self, p: float, nominal: float) -> float:
        low, high = _range(self, nominal)
        return low + p * (high - low)


class Triangular(_Distribution):
    """A triangular distribution: ``low`` .. ``high`` (or the nominal ± ``tolerance``), peak at ``mode`` (default: the nominal)."""

    distribution: Literal["triangular"]
    low: float | None = None
    high: float | None = None
    mode: float | None = Field(None, description="default: the nominal")
    tolerance: SpreadField = None

    @field_validator("tolerance")
    @classmethod
    def _tolerance(cls, raw: Any) -> Spread | None:
        return None if raw is None else _spread(raw)

    @model_validator(mode="after")
    def _one_range(self):
        _one_range(self.low, self.high, self.tolerance)
        return self

    def _peak(self, nominal: float) -> tuple[float, float, float]:
        low, high = _range(self, nominal)
        mode = nominal if self.mode is None else self.mode
        if not low <= mode <= high:
            raise ConfigError(f"mode ({mode:g}) must lie in low .. high ({low:g} .. {high:g})")
        return low, mode, high

    def _cdf(self, x: float, nominal: float) -> float:
        a, c, b = self._peak(nominal)
        if x <= a or x >= b:
            return float(x >= b)
        return (x - a) ** 2 / ((b - a) * (c - a)) if x <= c else 1 - (b - x) ** 2 / ((b - a) * (b - c))

    def _ppf(self, p: float, nominal: float) -> float:
        a, c, b = self._peak(nominal)
        if p < (c - a) / (b - a):
            return a + math.sqrt(p * (b - a) * (c - a))
        return b - math.sqrt((1 - p) * (b - a) * (b - c))


def _range(dist: Uniform | Triangular, nominal: float) -> tuple[float, float]:
    if dist.tolerance is None:
        return dist.low, dist.high
    half = dist.tolerance.about(nominal)
    if half == 0:
        raise ConfigError("tolerance must be above 0")
    return nominal - half, nominal + half


def _one_range(low: float | None, high: float | None, tolerance: Spread | None) -> None:
    if tolerance is not None and (low is not None or high is not None):
        raise ValueError("give low and high, or tolerance, not both")
    if tolerance is None and (low is None or high is None):
        raise ValueError("give low and high, or tolerance")
    if low is not None and high is not None and low >= high:
        raise ValueError(f"low ({low:g}) must be below high ({high:g})")


Distribution = Annotated[Normal | Uniform | Triangular, Field(discriminator="distribution")]


class Budget(BaseModel):
    """What a campaign may spend: the samples it may run and the wall time it may take."""

    model_config = _STRICT
    max_samples: int = Field(100_000, ge=1, le=MAX_SAMPLES)
    max_wall_s: float | None = Field(
        None, gt=0, description="the batches not finished this long after the start are cancelled; what finished is kept"
    )


class CampaignSpec(BaseModel):
    """A Monte Carlo study: sample the parameters, predict every profile on each sampled bench, grade by the criteria."""

    model_config = _STRICT
    name: StoredText = Field(min_length=1, max_length=200)
    description: StoredText = Field("", max_length=5000)
    bench: StoredText | None = Field(None, description="a bench file, relative to the specification (default: the shipped bench)")
    parameters: dict[BenchKey, Distribution] = Field(min_length=1, max_length=50)
    profiles: list[StoredText] = Field(min_length=1, max_length=20, description="library keys or profile files")
    criteria: list[Criterion] = Field(min_length=1, max_length=50, description="graded on every profile's metrics")
    budget: Budget = Budget()
    seed: int = Field(ge=0, lt=2**63, description="each sample's generator is spawned from it and the sample's index")
    samples: int = Field(ge=1, le=MAX_SAMPLES)

    @field_validator("samples")
    @classmethod
    def _within_budget(cls, samples: int, info: ValidationInfo) -> int:
        budget = info.data.get("budget")
        if budget is not None and samples > budget.max_samples:
            raise ValueError(f"{samples} is above budget.max_samples ({budget.max_samples})")
        return samples


@dataclass(frozen=True)
class Campaign:
    """A validated specification with what it names resolved: the base bench (as data, to
    be merged with each sample's values), each parameter's nominal value, and the profiles."""

    spec: CampaignSpec
    base: dict[str, Any]
    nominals: dict[str, float]
    profiles: tuple[tuple[str, Profile], ...]

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(self.spec.parameters)

    def with_samples(self, samples: int) -> Campaign:
        """The same campaign with another sample count (``--samples``), within the budget."""
        if not 1 <= samples <= self.spec.budget.max_samples:
            raise ConfigError(f"--samples {samples}: must lie in 1 .. budget.max_samples ({self.spec.budget.max_samples})")
        return Campaign(self.spec.model_copy(update={"samples": samples}), self.base, self.nominals, self.profiles)


def _lookup(data: dict[str, Any], key: str) -> Any:
    value: Any = data
    for part in key.split("."):
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value


def _nominal(key: str, distribution: Normal | Uniform | Triangular, bench: BenchConfig) -> float:
    if distribution.nominal is not None:
        return distribution.nominal
    value = _lookup(bench.model_dump(), key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        what = "not a bench value" if value is None else "not a number"
        raise ConfigError(f"parameters.{key}: {what} on {bench.name} (give nominal, or a numeric key such as supply.pressure_mpa)")
    return float(value)


def _profile(entry: str, base_dir: Path | None, index: int) -> tuple[str, Profile]:
    """A library key (``thesis/loading-3kn-5hz``) or a profile file relative to the specification
    (refused without ``base_dir``: a specification sent to the console names library keys)."""
    path = Path(entry)
    if path.suffix.lower() in PROFILE_SUFFIXES:
        if base_dir is None:
            raise ConfigError(
                f"profiles.{index}: give a library key such as thesis/loading-3kn-5hz (profile files are read by the CLI only)"
            )
        label, path = path.stem, base_dir / path
    else:
        label = entry
        path = next((p for s in PROFILE_SUFFIXES if (p := profiles_dir() / f"{entry}{s}").is_file()), None)
        if path is None:
            raise ConfigError(f"profiles.{index}: no library profile {entry!r} (or give a file ending in {', '.join(PROFILE_SUFFIXES)})")
    try:
        profile = load_profile(path)
    except ConfigError as exc:
        raise ConfigError(f"profiles.{index}: {exc}") from None
    if profile.mode != "force":
        raise ConfigError(f"profiles.{index}: {label} is an open-loop profile; a campaign checks and predicts force profiles")
    return label, profile


def resolve_campaign(spec: CampaignSpec, bench: BenchConfig, base_dir: Path | None = None) -> Campaign:
    """A validated specification on its base bench, with its nominals and profiles resolved;
    ConfigError naming the field (``parameters.KEY: ...``, ``profiles.N: ...``)."""
    nominals = {key: _nominal(key, dist, bench) for key, dist in spec.parameters.items()}
    for key, dist in spec.parameters.items():
        try:
            dist.quantile(0.5, nominals[key])
        except ConfigError as exc:
            raise ConfigError(f"parameters.{key}: {exc}") from None
    profiles = tuple(_profile(entry, base_dir, i) for i, entry in enumerate(spec.profiles))
    labels = [label for label, _ in profiles]
    if len(set(labels)) != len(labels):
        twice = next(x for x in labels if labels.count(x) > 1)
        raise ConfigError(f"profiles.{labels.index(twice, labels.index(twice) + 1)}: two entries share the name {twice!r}")
    return Campaign(spec, bench.model_dump(mode="json"), nominals, profiles)


def load_campaign(path: str | os.PathLike[str]) -> Campaign:
    """Read and validate a campaign file (``.yaml``, ``.yml`` or ``.json``); ConfigError in one
    line naming the file and the field."""
    path = Path(path)
    data = read_document(path, "campaign")
    try:
        spec = CampaignSpec.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{path.name}: {describe_validation_error(exc)}") from None
    try:
        bench_path = path.parent / spec.bench if spec.bench is not None else default_bench_path()
        try:
            bench = load_bench(bench_path)
        except ConfigError as exc:
            raise ConfigError(f"bench: {exc}") from None
        return resolve_campaign(spec, bench, path.parent)
    except ConfigError as exc:
        raise ConfigError(f"{path.name}: {exc}") from None
