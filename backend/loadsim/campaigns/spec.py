"""The campaign specification (YAML or JSON): a base bench, parameter distributions, profiles,
criteria and a budget; :func:`load_campaign` validates it and resolves its bench and profiles.

A parameter is a dotted bench key, as ``--set`` names it, with a distribution around its
``nominal`` value (default: the base bench's). Spreads are absolute, in the key's unit, or
relative to the nominal when written with a percent sign (``tolerance: ±10 %``, ``std: 2 %``)::

    parameters:
      supply.pressure_mpa: {distribution: uniform, tolerance: ±5 %}
      spring.stiffness_n_per_mm: {distribution: normal, std: 3 %, lower: 1017, upper: 1243}
      valve.rated_flow_l_min: {distribution: triangular, low: 22, high: 27}

A sizing study instead sweeps candidate components, every combination once: valves from a
catalogue (inline or a file beside the specification), cylinders (bore and rod; the moving mass
scales with the piston area from the base bench's, the dead volumes follow the area by
themselves as a dead length), and grids of any other bench values::

    sizing:
      valves: valves.yaml            # a file whose ``valves`` key lists them
      cylinders: [{piston_diameter_mm: 50, rod_diameter_mm: 28}, {piston_diameter_mm: 60, rod_diameter_mm: 30}]
      grid: {supply.pressure_mpa: [12, 16, 21]}
      cost: {power_price_per_kw: 400}

Its cost proxy is the catalogue prices plus ``power_price_per_kw`` times the hydraulic power at
the supply: supply pressure times the valve's flow fully open with half the supply across each
metering edge.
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
    "CylinderCandidate",
    "Design",
    "Sizing",
    "ValveCandidate",
    "Distribution",
    "MAX_SAMPLES",
    "Normal",
    "Spread",
    "Triangular",
    "Uniform",
    "load_campaign",
    "resolve_campaign",
    "resolve_nominals",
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


class _Ranged(_Distribution):
    """A distribution over ``low`` .. ``high``, or over the nominal ± ``tolerance``."""

    low: float | None = None
    high: float | None = None
    tolerance: SpreadField = None

    @field_validator("tolerance")
    @classmethod
    def _tolerance(cls, raw: Any) -> Spread | None:
        return None if raw is None else _spread(raw)

    @model_validator(mode="after")
    def _one_range(self):
        if self.tolerance is not None and (self.low is not None or self.high is not None):
            raise ValueError("give low and high, or tolerance, not both")
        if self.tolerance is None and (self.low is None or self.high is None):
            raise ValueError("give low and high, or tolerance")
        if self.low is not None and self.high is not None and self.low >= self.high:
            raise ValueError(f"low ({self.low:g}) must be below high ({self.high:g})")
        return self

    def _range(self, nominal: float) -> tuple[float, float]:
        if self.tolerance is None:
            return self.low, self.high
        half = self.tolerance.about(nominal)
        if half == 0:
            raise ConfigError("tolerance must be above 0")
        return nominal - half, nominal + half


class Uniform(_Ranged):
    """A uniform distribution over ``low`` .. ``high``, or over the nominal ± ``tolerance``."""

    distribution: Literal["uniform"]

    def _cdf(self, x: float, nominal: float) -> float:
        low, high = self._range(nominal)
        return min(max((x - low) / (high - low), 0.0), 1.0)

    def _ppf(self, p: float, nominal: float) -> float:
        low, high = self._range(nominal)
        return low + p * (high - low)


class Triangular(_Ranged):
    """A triangular distribution: ``low`` .. ``high`` (or the nominal ± ``tolerance``), peak at ``mode`` (default: the nominal)."""

    distribution: Literal["triangular"]
    mode: float | None = Field(None, description="default: the nominal")

    def _peak(self, nominal: float) -> tuple[float, float, float]:
        low, high = self._range(nominal)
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


Distribution = Annotated[Normal | Uniform | Triangular, Field(discriminator="distribution")]


class Budget(BaseModel):
    """What a campaign may spend: the samples it may run and the wall time it may take."""

    model_config = _STRICT
    max_samples: int = Field(100_000, ge=1, le=MAX_SAMPLES)
    max_wall_s: float | None = Field(
        None, gt=0, description="the batches not finished this long after the start are cancelled; what finished is kept"
    )


class ValveCandidate(BaseModel):
    """A valve of the catalogue: its rating and its price (in the cost proxy's unit)."""

    model_config = _STRICT
    name: StoredText = Field(min_length=1, max_length=200)
    rated_flow_l_min: float = Field(gt=0)
    rated_drop_mpa: float = Field(gt=0, description="pressure drop per metering edge at rated flow")
    bandwidth_hz: float = Field(gt=0)
    price: float = Field(ge=0)


class CylinderCandidate(BaseModel):
    """A cylinder: bore and rod (a rod not inside its bore makes an invalid design, recorded as such)."""

    model_config = _STRICT
    piston_diameter_mm: float = Field(gt=0)
    rod_diameter_mm: float = Field(gt=0)
    price: float = Field(0.0, ge=0)


class Cost(BaseModel):
    """The cost proxy: catalogue prices plus the hydraulic power at the supply at this price."""

    model_config = _STRICT
    power_price_per_kw: float = Field(ge=0)


class Sizing(BaseModel):
    """Candidate components, every combination once; an empty list keeps the base bench's."""

    model_config = _STRICT
    valves: list[ValveCandidate] | StoredText = Field(
        default_factory=list, description="the valve catalogue, or a catalogue file beside the specification (its list under valves)"
    )
    cylinders: list[CylinderCandidate] = Field(default_factory=list, max_length=100)
    grid: dict[BenchKey, list[float]] = Field(default_factory=dict, max_length=20, description="values of other bench keys")
    cost: Cost

    @field_validator("grid")
    @classmethod
    def _values(cls, grid: dict[str, list[float]]) -> dict[str, list[float]]:
        for key, values in grid.items():
            if not 1 <= len(values) <= 100:
                raise ValueError(f"{key}: give 1 to 100 values")
        return grid


class CampaignSpec(BaseModel):
    """A Monte Carlo study (``parameters``, ``seed``, ``samples``: sample the parameters) or a
    sizing study (``sizing``: every combination of candidates); either way every profile is
    checked and predicted on each bench and graded by the criteria."""

    model_config = _STRICT
    name: StoredText = Field(min_length=1, max_length=200)
    description: StoredText = Field("", max_length=5000)
    bench: StoredText | None = Field(None, description="a bench file, relative to the specification (default: the shipped bench)")
    parameters: dict[BenchKey, Distribution] = Field(default_factory=dict, max_length=50)
    sizing: Sizing | None = None
    profiles: list[StoredText] = Field(min_length=1, max_length=20, description="library keys or profile files")
    criteria: list[Criterion] = Field(min_length=1, max_length=50, description="graded on every profile's metrics")
    budget: Budget = Budget()
    seed: int | None = Field(None, ge=0, lt=2**63, description="each sample's generator is spawned from it and the sample's index")
    samples: int | None = Field(None, ge=1, le=MAX_SAMPLES)

    @field_validator("samples")
    @classmethod
    def _within_budget(cls, samples: int | None, info: ValidationInfo) -> int | None:
        budget = info.data.get("budget")
        if samples is not None and budget is not None and samples > budget.max_samples:
            raise ValueError(f"{samples} is above budget.max_samples ({budget.max_samples})")
        return samples

    @model_validator(mode="after")
    def _one_kind(self):
        if self.sizing is None:
            given = {"parameters": self.parameters or None, "seed": self.seed, "samples": self.samples}
            missing = [name for name, value in given.items() if value is None]
            if missing:
                raise ValueError(f"a Monte Carlo study needs {', '.join(missing)} (or give sizing for a sizing study)")
        elif self.parameters or self.seed is not None or self.samples is not None:
            raise ValueError("a sizing study sweeps its candidates: give parameters, seed and samples only to a Monte Carlo study")
        return self


@dataclass(frozen=True)
class Design:
    """One combination of a sizing study: its bench values, its name and its cost proxy."""

    values: dict[str, float]
    label: str
    cost: float


@dataclass(frozen=True)
class Campaign:
    """A validated specification with what it names resolved: the base bench (as data, to
    be merged with each sample's values), each parameter's nominal value, and the profiles."""

    spec: CampaignSpec
    base: dict[str, Any]
    nominals: dict[str, float]
    profiles: tuple[tuple[str, Profile], ...]
    valves: tuple[ValveCandidate, ...] = ()  # a sizing study's catalogue, read

    @property
    def sizing(self) -> bool:
        return self.spec.sizing is not None

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The bench keys that vary between samples."""
        if not self.sizing:
            return tuple(self.spec.parameters)
        names = [f"valve.{k}" for k in ("rated_flow_l_min", "rated_drop_mpa", "bandwidth_hz")] if self.valves else []
        if self.spec.sizing.cylinders:
            names += ["cylinder.piston_diameter_mm", "cylinder.rod_diameter_mm", "cylinder.moving_mass_kg"]
        return (*names, *self.spec.sizing.grid)

    @property
    def samples(self) -> int:
        """Samples to run: the specification's count, or every combination of a sizing study."""
        if not self.sizing:
            return self.spec.samples
        sizing = self.spec.sizing
        return math.prod([max(len(self.valves), 1), max(len(sizing.cylinders), 1), *(len(v) for v in sizing.grid.values())])

    def with_samples(self, samples: int) -> Campaign:
        """The same campaign with another sample count (``--samples``), within the budget."""
        if self.sizing:
            raise ConfigError("--samples: a sizing study runs every combination of its candidates once")
        if not 1 <= samples <= self.spec.budget.max_samples:
            raise ConfigError(f"--samples {samples}: must lie in 1 .. budget.max_samples ({self.spec.budget.max_samples})")
        return Campaign(self.spec.model_copy(update={"samples": samples}), self.base, self.nominals, self.profiles)

    def design(self, index: int) -> Design:
        """Combination ``index`` of a sizing study (valves vary slowest, the last grid key fastest)."""
        sizing = self.spec.sizing
        axes = [self.valves or (None,), sizing.cylinders or [None], *sizing.grid.values()]
        picks = []
        for axis in reversed(axes):
            index, at = divmod(index, len(axis))
            picks.append(axis[at])
        valve, cylinder, *grid = reversed(picks)
        values: dict[str, float] = {}
        parts, cost = [], 0.0
        if valve is not None:
            values.update({f"valve.{k}": getattr(valve, k) for k in ("rated_flow_l_min", "rated_drop_mpa", "bandwidth_hz")})
            parts.append(valve.name)
            cost += valve.price
        if cylinder is not None:
            bore = self.base["cylinder"]["piston_diameter_mm"]
            values["cylinder.piston_diameter_mm"] = cylinder.piston_diameter_mm
            values["cylinder.rod_diameter_mm"] = cylinder.rod_diameter_mm
            values["cylinder.moving_mass_kg"] = self.base["cylinder"]["moving_mass_kg"] * (cylinder.piston_diameter_mm / bore) ** 2
            parts.append(f"{cylinder.piston_diameter_mm:g}/{cylinder.rod_diameter_mm:g} mm")
            cost += cylinder.price
        for key, value in zip(sizing.grid, grid):
            values[key] = value
            parts.append(f"{key}={value:g}")
        supply_mpa = values.get("supply.pressure_mpa", self.base["supply"]["pressure_mpa"])
        flow_l_min = values.get("valve.rated_flow_l_min", self.base["valve"]["rated_flow_l_min"])
        drop_mpa = values.get("valve.rated_drop_mpa", self.base["valve"]["rated_drop_mpa"])
        power_kw = supply_mpa * flow_l_min * math.sqrt(supply_mpa / 2 / drop_mpa) / 60  # MPa x l/min / 60 = kW
        cost += sizing.cost.power_price_per_kw * power_kw
        return Design(values, ", ".join(parts) or "the base bench", cost)


def _lookup(data: dict[str, Any], key: str) -> Any:
    value: Any = data
    for part in key.split("."):
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value


def _bench_number(key: str, bench: BenchConfig, field: str) -> float:
    value = _lookup(bench.model_dump(), key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        what = "not a bench value" if value is None else "not a number"
        raise ConfigError(f"{field}.{key}: {what} on {bench.name} (a numeric key such as supply.pressure_mpa)")
    return float(value)


def _nominal(key: str, distribution: Normal | Uniform | Triangular, bench: BenchConfig) -> float:
    return distribution.nominal if distribution.nominal is not None else _bench_number(key, bench, "parameters")


def resolve_nominals(parameters: dict[str, Distribution], bench: BenchConfig) -> dict[str, float]:
    """Each parameter's nominal on the bench, its distribution checked there; ConfigError ``parameters.KEY: ...``."""
    nominals = {key: _nominal(key, dist, bench) for key, dist in parameters.items()}
    for key, dist in parameters.items():
        try:
            dist.quantile(0.5, nominals[key])
        except ConfigError as exc:
            raise ConfigError(f"parameters.{key}: {exc}") from None
    return nominals


def _valves(sizing: Sizing, base_dir: Path | None) -> tuple[ValveCandidate, ...]:
    """The sizing study's valve catalogue, inline or read from its file (refused without
    ``base_dir``: a specification sent to the console names no files)."""
    if not isinstance(sizing.valves, str):
        return tuple(sizing.valves)
    if base_dir is None:
        raise ConfigError("sizing.valves: give the catalogue inline (a specification sent to the console names no files)")
    path = base_dir / sizing.valves
    entries = read_document(path, "valve catalogue").get("valves")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"sizing.valves: {path.name} must hold a non-empty list under valves")
    try:
        return tuple(ValveCandidate.model_validate(entry) for entry in entries)
    except ValidationError as exc:
        raise ConfigError(f"sizing.valves: {path.name}: {describe_validation_error(exc)}") from None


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
    nominals = resolve_nominals(spec.parameters, bench)
    profiles = tuple(_profile(entry, base_dir, i) for i, entry in enumerate(spec.profiles))
    labels = [label for label, _ in profiles]
    if len(set(labels)) != len(labels):
        twice = next(x for x in labels if labels.count(x) > 1)
        raise ConfigError(f"profiles.{labels.index(twice, labels.index(twice) + 1)}: two entries share the name {twice!r}")
    valves = ()
    if spec.sizing is not None:
        valves = _valves(spec.sizing, base_dir)
        for key in spec.sizing.grid:
            _bench_number(key, bench, "sizing.grid")
    campaign = Campaign(spec, bench.model_dump(mode="json"), nominals, profiles, valves)
    if campaign.samples > spec.budget.max_samples:
        raise ConfigError(f"sizing: {campaign.samples} combinations are above budget.max_samples ({spec.budget.max_samples})")
    return campaign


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
