"""Feasibility with tolerances: the profile check on a few hundred plausible benches.

The tolerances are a campaign's parameter distributions, inline or those of a shipped campaign
specification (``profiles/campaigns/NAME.yaml``). Each sample is the bench with one draw of
them (drawn as a campaign's samples are, :func:`loadsim.campaigns.sampling.draw`); the
saturation check alone runs on it (no prediction; the profile's locus is computed once unless a
parameter changes it), in this process or in batches on a Dask cluster, with the same answer
(the console runs a large check as a background job on its cluster). The answer: the
fraction of the valid benches on which the profile is feasible with its 95 % Wilson interval,
the percentiles of the check's minimum margin, and that margin's sensitivity to each parameter
(rank correlation and first-order index), the parameter that matters most being the one of the
largest first-order index (of the largest absolute rank correlation when no index can be given).
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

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

if TYPE_CHECKING:  # Dask is imported only when a check runs on it
    from loadsim.campaigns.cluster import DaskCluster

__all__ = [
    "DEFAULT_SAMPLES",
    "MAX_SAMPLES",
    "ToleranceStudy",
    "Tolerances",
    "check_benches",
    "check_on_cluster",
    "check_with_tolerances",
    "shipped_campaign",
    "tolerance_study",
    "tolerance_summary",
]

#: Plausible benches checked by default, and at most.
DEFAULT_SAMPLES = 300
MAX_SAMPLES = 2000
#: Benches in a batch on a Dask cluster at most (a bench's check takes milliseconds).
_MAX_BATCH = 100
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


@dataclass(frozen=True)
class ToleranceStudy:
    """What checking the plausible benches needs, resolved once (and sent once to every Dask
    worker): the base bench as data, the profile, the parameters with their nominals, the seed,
    how many benches, the headroom, and the profile's locus when no parameter changes it."""

    base: dict[str, Any]
    profile: Profile
    parameters: dict[str, Distribution]
    nominals: dict[str, float]
    seed: int
    samples: int
    margin_fraction: float
    source: str
    varies_locus: bool
    locus: tuple | None


#: One bench's answer: its drawn values, the check's minimum margin and whether it is feasible (None: no bench).
Checked = tuple[dict[str, float], float, bool] | None


def tolerance_study(bench: BenchConfig, profile: Profile, tolerances: Tolerances, margin_fraction: float = 0.0) -> ToleranceStudy:
    """The study of ``tolerances.samples`` benches drawn about ``bench``; ConfigError naming the
    field (``campaign: ...``, ``parameters.KEY: ...``)."""
    if tolerances.campaign is not None:
        spec = shipped_campaign(tolerances.campaign)
        parameters, seed = spec.parameters, spec.seed if tolerances.seed is None else tolerances.seed
    else:
        parameters, seed = tolerances.parameters, tolerances.seed or 0
    nominals = resolve_nominals(parameters, bench)
    loaded = profile.virtual_load is not None  # its locus is a prediction on each bench
    varies_locus = loaded or any(key.split(".")[0] in LOCUS_SECTIONS or key == "spring.coupled" for key in parameters)
    return ToleranceStudy(
        base=bench.model_dump(mode="json"), profile=profile, parameters=dict(parameters), nominals=nominals, seed=seed,
        samples=tolerances.samples, margin_fraction=margin_fraction,
        source=f"campaign {tolerances.campaign}" if tolerances.campaign is not None else "inline",
        varies_locus=varies_locus, locus=None if varies_locus else profile_locus(bench, profile),
    )  # fmt: skip


def check_benches(study: ToleranceStudy, indices: list[int]) -> list[Checked]:
    """The check on the plausible benches of the given indices, in their order (one Dask task)."""
    checked: list[Checked] = []
    for index in indices:
        values = draw(study.parameters, study.nominals, study.seed, index)
        try:
            plausible = bench_with(study.base, values)
        except ConfigError:
            checked.append(None)  # no bench: not a plausible one
            continue
        if study.profile.virtual_load is not None:
            result = check_with_load(plausible, study.profile, study.margin_fraction)
        else:
            locus = profile_locus(plausible, study.profile) if study.varies_locus else study.locus
            result = check_locus(plausible, *locus, study.margin_fraction)
        checked.append((values, result.min_margin, result.feasible))
    return checked


def tolerance_summary(study: ToleranceStudy, checked: list[Checked], wall_s: float) -> dict:
    """The answer from every bench's check, in index order."""
    valid = [c for c in checked if c is not None]
    margin = np.array([m for _, m, _ in valid], dtype=float)
    feasible = sum(bool(f) for _, _, f in valid)
    lo, hi = wilson_interval(feasible, margin.size)
    columns = {key: np.array([values[key] for values, _, _ in valid], dtype=float) for key in study.parameters}
    rho = {key: spearman(column, margin) for key, column in columns.items()}
    index = {key: first_order_index(column, margin) for key, column in columns.items()}
    return {
        "source": study.source,
        "parameters": list(study.parameters),
        "seed": study.seed,
        "samples": study.samples,
        "valid": int(margin.size),
        "feasible": feasible,
        "feasible_fraction": feasible / margin.size if margin.size else None,
        "feasible_fraction_ci95": [lo, hi],
        "min_margin": percentiles(margin),
        "sensitivity": rho,
        "sensitivity_index": index,
        "most_important": _most_important(index, rho),
        "wall_s": wall_s,
    }


def check_with_tolerances(bench: BenchConfig, profile: Profile, tolerances: Tolerances, margin_fraction: float = 0.0) -> dict:
    """The profile's feasibility on ``tolerances.samples`` benches drawn about ``bench``, in this
    process; ConfigError naming the field (``campaign: ...``, ``parameters.KEY: ...``)."""
    start = time.perf_counter()
    study = tolerance_study(bench, profile, tolerances, margin_fraction)
    return tolerance_summary(study, check_benches(study, list(range(study.samples))), time.perf_counter() - start)


def check_on_cluster(
    study: ToleranceStudy,
    cluster: DaskCluster,
    progress: Callable[[int, int], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
    processes: Callable[[], int | None] | None = None,
) -> dict | None:
    """The answer of :func:`check_with_tolerances`, the benches checked in batches on a Dask
    cluster (``progress(done, total)`` after each; ``cancelled`` and ``processes`` as
    :func:`loadsim.campaigns.cluster.run_batches` takes them); None once cancelled. A batch
    that failed twice fails the whole check (ConfigError with the reason)."""
    from loadsim.campaigns.cluster import batches, run_batches

    start = time.perf_counter()
    checked: dict[int, Checked] = {}

    def done(batch: list[int], outputs: list[Checked]) -> None:
        checked.update(zip(batch, outputs, strict=True))
        if progress is not None:
            progress(len(checked), study.samples)

    def failed(batch: list[int], reason: str) -> list[Checked]:
        raise ConfigError(f"benches {batch[0]}..{batch[-1]}: {reason}")

    planned = batches(study.samples, cluster.threads(), _MAX_BATCH)
    if run_batches(cluster, check_benches, study, planned, done, failed, cancelled=cancelled, processes=processes) != "done":
        return None
    return tolerance_summary(study, [checked[i] for i in range(study.samples)], time.perf_counter() - start)
