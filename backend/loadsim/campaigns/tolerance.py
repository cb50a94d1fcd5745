"""Feasibility with tolerances: the profile check on a few hundred plausible benches.

The tolerances are a campaign's parameter distributions, inline or those of a shipped campaign
specification (``profiles/campaigns/NAME.yaml``). Each sample is the bench with one draw of
them (drawn as a campaign's samples are, :func:`loadsim.campaigns.sampling.draw`); the
saturation check alone runs on it, in this process (no prediction, no Dask; the profile's locus
is computed once unless a parameter changes it). The answer: the
fraction of the valid benches on which the profile is feasible with its 95 % Wilson interval,
the percentiles of the check's minimum margin, and that margin's sensitivity to each parameter
(rank correlation and first-order index), the parameter that matters most being the one of the
largest first-order index (of the largest absolute rank correlation when no index can be given).
"""

from __future__ import annotations

import re
import time

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from loadsim.analysis.load_check import check_with_load
from loadsim.campaigns.sampling import bench_with, draw
from loadsim.campaigns.spec import CampaignSpec, Distribution, resolve_nominals
from loadsim.campaigns.summary import first_order_index, percentiles, spearman, wilson_interval
from loadsim.errors import ConfigError, describe_validation_error
from loadsim.physics.bench import BenchConfig
from loadsim.physics.saturation import LOCUS_SECTIONS, check_locus, profile_locus
from loadsim.plans.schema import read_document
from loadsim.profiles import Profile, profiles_dir
from loadsim.profiles.schema import BenchKey

__all__ = ["DEFAULT_SAMPLES", "MAX_SAMPLES", "Tolerances", "check_with_tolerances", "shipped_campaign"]

#: Plausible benches checked by default, and at most.
DEFAULT_SAMPLES = 300
MAX_SAMPLES = 2000
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class Tolerances(BaseModel):
    """The bench's tolerances: a shipped campaign's parameters (``campaign``) or inline ones
    (``parameters``, as a campaign specification writes them), how many benches to draw and the seed."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
    campaign: str | None = Field(None, max_length=200, description="a shipped campaign specification, by name (thesis-tolerance)")
    parameters: dict[BenchKey, Distribution] = Field(default_factory=dict, max_length=50, description="bench key -> distribution")
    samples: int = Field(DEFAULT_SAMPLES, ge=20, le=MAX_SAMPLES, description="plausible benches to check")
    seed: int | None = Field(None, ge=0, lt=2**63, description="default: the shipped campaign's seed, else 0")

    @model_validator(mode="after")
    def _one_source(self):
        if (self.campaign is None) == (not self.parameters):
            raise ValueError("give campaign (a shipped specification's name) or parameters, one of them")
        return self


def shipped_campaign(name: str) -> CampaignSpec:
    """A shipped Monte Carlo specification by name; ConfigError ``campaign: ...``."""
    path = profiles_dir() / "campaigns" / f"{name}.yaml"
    if not _NAME.match(name) or not path.is_file():
        raise ConfigError(f"campaign: no shipped campaign {name!r} (profiles/campaigns/NAME.yaml)")
    try:
        spec = CampaignSpec.model_validate(read_document(path, "campaign"))
    except ValidationError as exc:
        raise ConfigError(f"campaign: {path.name}: {describe_validation_error(exc)}") from None
    if spec.sizing is not None:
        raise ConfigError(f"campaign: {name} is a sizing study: it has no tolerances")
    return spec


def _most_important(index: dict[str, float | None], rho: dict[str, float | None]) -> str | None:
    if any(v is not None for v in index.values()):
        return max((key for key in index if index[key] is not None), key=lambda key: index[key])
    known = [key for key in rho if rho[key] is not None]
    return max(known, key=lambda key: abs(rho[key])) if known else None


def check_with_tolerances(bench: BenchConfig, profile: Profile, tolerances: Tolerances, margin_fraction: float = 0.0) -> dict:
    """The profile's feasibility on ``tolerances.samples`` benches drawn about ``bench``;
    ConfigError naming the field (``campaign: ...``, ``parameters.KEY: ...``)."""
    start = time.perf_counter()
    if tolerances.campaign is not None:
        spec = shipped_campaign(tolerances.campaign)
        parameters, seed = spec.parameters, spec.seed if tolerances.seed is None else tolerances.seed
    else:
        parameters, seed = tolerances.parameters, tolerances.seed or 0
    nominals = resolve_nominals(parameters, bench)
    base = bench.model_dump(mode="json")
    loaded = profile.virtual_load is not None  # its locus is a prediction on each bench
    varies_locus = loaded or any(key.split(".")[0] in LOCUS_SECTIONS or key == "spring.coupled" for key in parameters)
    locus = None if varies_locus else profile_locus(bench, profile)
    drawn: list[dict[str, float]] = []
    margins: list[float] = []
    feasible = 0
    for index in range(tolerances.samples):
        values = draw(parameters, nominals, seed, index)
        try:
            plausible = bench_with(base, values)
        except ConfigError:
            continue  # no bench: not a plausible one
        if loaded:
            checked = check_with_load(plausible, profile, margin_fraction)
        else:
            checked = check_locus(plausible, *(profile_locus(plausible, profile) if varies_locus else locus), margin_fraction)
        margins.append(checked.min_margin)
        feasible += checked.feasible
        drawn.append(values)
    margin = np.array(margins, dtype=float)
    lo, hi = wilson_interval(feasible, margin.size)
    columns = {key: np.array([values[key] for values in drawn], dtype=float) for key in parameters}
    rho = {key: spearman(column, margin) for key, column in columns.items()}
    index = {key: first_order_index(column, margin) for key, column in columns.items()}
    return {
        "source": f"campaign {tolerances.campaign}" if tolerances.campaign is not None else "inline",
        "parameters": list(parameters),
        "seed": seed,
        "samples": tolerances.samples,
        "valid": int(margin.size),
        "feasible": feasible,
        "feasible_fraction": feasible / margin.size if margin.size else None,
        "feasible_fraction_ci95": [lo, hi],
        "min_margin": percentiles(margin),
        "sensitivity": rho,
        "sensitivity_index": index,
        "most_important": _most_important(index, rho),
        "wall_s": time.perf_counter() - start,
    }
