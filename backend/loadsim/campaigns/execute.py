"""Running a campaign: one sample is a bench built from its parameter values, the feasibility
check and the closed-loop prediction of every profile, their metrics and a verdict; batches
of samples are Dask tasks, on a local cluster of processes by default or on an existing
scheduler.

A sample's metrics are named ``PROFILE:METRIC`` (``thesis/loading-3kn-5hz:rms_error_n``):
the scalar run metrics, ``feasibility_margin`` (the check's minimum margin, a fraction of the
limit speed) and any ``gain_db_at_hz[F]`` / ``phase_deg_at_hz[F]`` the criteria ask for. A
sample passes when every profile meets every criterion. The simulated sensor noise keeps the
base bench's seed, so samples differ by their parameters alone.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from loadsim.analysis.load_check import check_with_load
from loadsim.analysis.metrics import excitation_band_hz, run_metrics
from loadsim.analysis.predict import predict
from loadsim.campaigns.cluster import SCHEDULER_ENV, DaskCluster, StopReason, batches, connect, run_batches
from loadsim.campaigns.sampling import bench_with, sample_parameters, sample_seed
from loadsim.campaigns.spec import Campaign
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig, load_bench
from loadsim.plans import frequencies_hz, grade
from loadsim.profiles import Profile

__all__ = [
    "CampaignRun",
    "SampleResult",
    "run_batch",
    "run_campaign",
    "profile_metrics",
    "run_sample",
    "sample_bench",
    "warm_up",
]


#: Run metrics that are the same for every sample of a profile, left out of the summaries.
_CONSTANT_METRICS = ("duration_s", "samples")
#: Samples in a batch at most (a sample takes tenths of a second: the task's overhead is small against it).
_MAX_BATCH = 25

SampleStatus = Literal["ok", "invalid", "failed"]


@dataclass(frozen=True)
class SampleResult:
    """One sample: its index and parameter values; ``ok`` with metrics and verdicts, ``invalid``
    (the values make no bench, or a profile cannot be checked on it) or ``failed`` (its task
    failed twice), each with the reason."""

    index: int
    parameters: dict[str, float]
    status: SampleStatus
    reason: str = ""
    metrics: dict[str, float | None] = field(default_factory=dict)
    profile_passed: dict[str, bool] = field(default_factory=dict)
    compute_s: float = field(default=0.0, compare=False)  # wall time of the sample's own work
    design: str = ""  # a sizing study's combination, named
    cost: float | None = None  # and its cost proxy
    seed: int | None = None  # a Monte Carlo sample's own seed (sampling.sample_seed)

    @classmethod
    def of(cls, campaign: Campaign, index: int, status: SampleStatus, **fields) -> SampleResult:
        """Sample ``index`` of the campaign with its parameter values (and design, or seed) filled in."""
        if campaign.sizing:
            design = campaign.design(index)
            return cls(index, design.values, status, design=design.label, cost=design.cost, **fields)
        return cls(index, sample_parameters(campaign, index), status, seed=sample_seed(campaign.spec.seed, index), **fields)

    @property
    def passed(self) -> bool:
        return self.status == "ok" and all(self.profile_passed.values())

    @property
    def verdict(self) -> str:
        """pass or fail for a graded sample, invalid for no bench, error for a failed task."""
        if self.status == "ok":
            return "pass" if self.passed else "fail"
        return "invalid" if self.status == "invalid" else "error"

    def row(self) -> dict:
        """The sample as the console stores it (a campaign sample row's values)."""
        return {
            "index": self.index, "seed": self.seed, "parameters": self.parameters, "verdict": self.verdict, "reason": self.reason,
            "metrics": self.metrics, "profile_passed": self.profile_passed, "design": self.design, "cost": self.cost,
        }  # fmt: skip


@dataclass(frozen=True)
class CampaignRun:
    """What a campaign ran: the finished samples in index order, why it stopped, and where
    its wall time went: ``compile_s`` (the prediction loaded, or compiled on a cold cache, in
    this process before a local cluster starts), ``cluster_start_s``, ``warm_up_s`` (every
    worker's warm-up), ``run_s`` (the samples) and ``wall_s`` (all of it)."""

    campaign: Campaign
    samples: list[SampleResult]
    stopped: StopReason
    workers: int
    batch_size: int
    timings_s: dict[str, float]


def sample_bench(campaign: Campaign, values: dict[str, float]) -> BenchConfig:
    """The base bench with a sample's values; ConfigError naming the key when they make no bench."""
    return bench_with(campaign.base, values)


def profile_metrics(bench: BenchConfig, profile: Profile, at_hz: tuple[float, ...]) -> dict[str, Any]:
    """The run metrics of the profile's prediction on the bench, and the feasibility margin."""
    margin = check_with_load(bench, profile).min_margin
    band = excitation_band_hz(profile)
    metrics = run_metrics(predict(bench, profile), bench.valve.max_command_v, band_hz=band, at_hz=at_hz if band else ())
    metrics["feasibility_margin"] = margin
    return metrics


def _finite(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def _flat(metrics: dict[str, Any]) -> dict[str, float | None]:
    """Scalar metrics as they are, ``name[F]`` for those measured at frequencies, None where not
    finite; constants left out."""
    flat: dict[str, float | None] = {}
    for key, value in metrics.items():
        if isinstance(value, dict):
            flat.update({f"{key}[{freq}]": _finite(v) for freq, v in value.items()})
        elif key not in _CONSTANT_METRICS:
            flat[key] = _finite(value)
    return flat


def run_sample(campaign: Campaign, index: int) -> SampleResult:
    """Sample ``index``: build its bench, check and predict every profile, grade by the criteria."""
    start = time.perf_counter()
    values = sample_parameters(campaign, index)
    criteria = campaign.spec.criteria
    at_hz = frequencies_hz(criteria)
    metrics: dict[str, float | None] = {}
    passed: dict[str, bool] = {}
    try:
        bench = sample_bench(campaign, values)
        for label, profile in campaign.profiles:
            raw = profile_metrics(bench, profile, at_hz)
            passed[label] = grade(criteria, raw)[1]
            metrics.update({f"{label}:{name}": value for name, value in _flat(raw).items()})
    except ConfigError as exc:
        return SampleResult.of(campaign, index, "invalid", reason=str(exc), compute_s=time.perf_counter() - start)
    return SampleResult.of(campaign, index, "ok", metrics=metrics, profile_passed=passed, compute_s=time.perf_counter() - start)


def run_batch(campaign: Campaign, indices: list[int]) -> list[SampleResult]:
    """One Dask task: the samples of a batch, one after another."""
    return [run_sample(campaign, index) for index in indices]


def warm_up() -> float:
    """Load (or compile, on a cold cache) the compiled prediction and check; seconds taken."""
    start = time.perf_counter()
    bench = load_bench()
    profile = Profile(name="warm-up", reference=[{"type": "sine", "duration_s": 0.02, "amplitude": 100.0, "freq_hz": 50.0}])
    check_with_load(bench, profile)
    predict(bench, profile)
    return time.perf_counter() - start


def run_campaign(
    campaign: Campaign,
    *,
    cluster: DaskCluster | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    batch_size: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
    collect: Callable[[list[SampleResult]], None] | None = None,
    processes: Callable[[], int | None] | None = None,
) -> CampaignRun:
    """Run every sample of the campaign on Dask and collect them.

    On ``cluster`` when given (kept open, its start reported by whoever started it: the timings'
    compile, start and warm-up are then 0), else on a cluster of its own (``scheduler`` or a local
    one of ``workers`` processes), closed at the end. ``collect(samples)`` receives each finished
    batch's samples, then ``progress(done, total)`` is called; ``cancelled()`` is asked between
    batches, and a true answer (or the budget's wall time running out) cancels the batches not yet
    finished and keeps those that did. A failed task is retried once, then its samples are recorded
    as ``failed``. On a local cluster, ``processes()`` may cap its worker processes (None: no cap):
    the cluster is scaled down to it, the batches of a retired worker run again on the others, and
    it grows back once the cap is lifted.
    """
    start = time.perf_counter()
    total = campaign.samples
    if batch_size is not None and batch_size < 1:
        raise ConfigError(f"batch size {batch_size}: must be at least 1")
    own = cluster is None
    compile_s = 0.0
    if own:
        local = scheduler is None and not os.environ.get(SCHEDULER_ENV)
        compile_s = warm_up() if local else 0.0  # a cold cache compiles once here; the local workers load it
        cluster = connect(scheduler, workers)
    try:
        threads = cluster.threads()
        if threads == 0:
            raise ConfigError("the Dask scheduler has no workers")
        planned = batches(total, threads, _MAX_BATCH, batch_size)
        results: list[SampleResult] = []

        def done(batch: list[int], samples: list[SampleResult]) -> None:
            results.extend(samples)
            if collect is not None:
                collect(samples)
            if progress is not None:
                progress(len(results), total)

        def failed(batch: list[int], reason: str) -> list[SampleResult]:
            return [SampleResult.of(campaign, index, "failed", reason=reason) for index in batch]

        run_start = time.perf_counter()
        budget = campaign.spec.budget.max_wall_s
        stopped = run_batches(
            cluster, run_batch, campaign, planned, done, failed,
            cancelled=cancelled, deadline=None if budget is None else start + budget, processes=processes,
        )  # fmt: skip
        run_s = time.perf_counter() - run_start
    finally:
        if own:
            cluster.close()
    results.sort(key=lambda r: r.index)
    timings = {
        "compile_s": compile_s,
        "cluster_start_s": cluster.start_s - cluster.warm_up_s if own else 0.0,
        "warm_up_s": cluster.warm_up_s if own else 0.0,
        "run_s": run_s,
        "wall_s": time.perf_counter() - start,
    }
    return CampaignRun(campaign, results, stopped, threads, max(map(len, planned), default=0), timings)
