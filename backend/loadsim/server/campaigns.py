"""Campaigns from the console: a specification resolved on the console's bench, run on Dask as a
background job, its samples stored batch by batch as they finish, its summary stored at the end;
and the tolerance check, within the request up to SYNC_TOLERANCE_SAMPLES benches, else as a job.
Both run on the console's cluster (:mod:`loadsim.server.dask_cluster`), kept between jobs.

On the console's own machine (no ``dask_scheduler`` setting) a campaign is a heavy job: it is
refused while the bench is armed or running, and should the bench arm while it runs (as the
supervisor's last heartbeat status says: the campaign never asks the worker itself), its local
cluster is held to one process until the bench is idle again, so the 1 kHz worker keeps a core
(the campaign goes on, more slowly). On an external Dask cluster neither applies. A cancel stops
the batches not yet finished; the finished samples stay, with the summary of those. A tolerance
check job follows the same rules.
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Callable, Iterator
from datetime import UTC, datetime
from typing import TYPE_CHECKING

from sqlalchemy.orm import Session, sessionmaker

from loadsim.campaigns import CampaignSpec
from loadsim.campaigns.spec import Campaign, resolve_campaign
from loadsim.campaigns.tolerance import (
    DEFAULT_SAMPLES,
    MAX_SAMPLES,
    Tolerances,
    ToleranceStudy,
    check_benches,
    tolerance_study,
    tolerance_summary,
)
from loadsim.errors import ConfigError
from loadsim.exports.campaignsamples import campaign_csv_blocks, campaign_parquet_blocks
from loadsim.jsonsafe import finite_or_none
from loadsim.physics.bench import BenchConfig
from loadsim.profiles import Profile
from loadsim.server import audit
from loadsim.server.background import cancel_stored, interrupt_live, job_of
from loadsim.server.dask_cluster import ConsoleCluster
from loadsim.server.errors import Conflict, Invalid, NotFound
from loadsim.server.jobs import BUSY_BENCH_STATES, JobCancelled, JobContext
from loadsim.server.lifecycles import CAMPAIGNS, advance_stored
from loadsim.storage.campaigns import add_samples, count_samples, list_campaigns, live_campaigns, sample_page
from loadsim.storage.models import CampaignRow, CampaignSample, User

if TYPE_CHECKING:  # Dask is imported only when a campaign runs
    from loadsim.campaigns.execute import CampaignRun, SampleResult

__all__ = [
    "CampaignSpec",
    "Tolerances",
    "HOLD_PROCESSES",
    "JOB_KIND",
    "MAX_TOLERANCE_SAMPLES",
    "SYNC_TOLERANCE_SAMPLES",
    "TOLERANCE_JOB_KIND",
    "cancel_campaign",
    "get_campaign",
    "interrupt_orphans",
    "job_of",
    "list_all",
    "samples",
    "samples_export",
    "start_campaign",
    "tolerance_check",
    "tolerance_work",
]

log = logging.getLogger(__name__)

JOB_KIND = "campaign"
TOLERANCE_JOB_KIND = "tolerance_check"
#: Plausible benches a tolerance check answers within its request at most; more run as a job.
SYNC_TOLERANCE_SAMPLES = DEFAULT_SAMPLES
#: Plausible benches a tolerance check takes at most.
MAX_TOLERANCE_SAMPLES = MAX_SAMPLES
#: Worker processes a local campaign is held to while the bench is armed or running.
HOLD_PROCESSES = 1
_PROFILE_ERROR = re.compile(r"^profiles\.(\d+): ")
_TOLERANCE_ERROR = re.compile(r"^(campaign|parameters\.(?P<key>[^:]+)): ")


def _now() -> datetime:
    return datetime.now(UTC)


def _invalid(spec: CampaignSpec, exc: ConfigError) -> Invalid:
    """A resolution error as a 422 naming the field: ``parameters.KEY: ...`` or ``profiles.N: ...``."""
    text = str(exc)
    for key in spec.parameters:
        if text.startswith(prefix := f"parameters.{key}: "):
            return Invalid(["body", "parameters", key], text.removeprefix(prefix))
    if match := _PROFILE_ERROR.match(text):
        return Invalid(["body", "profiles", int(match.group(1))], text[match.end() :])
    return Invalid(["body"], text)


def _summary(run: CampaignRun) -> dict:
    """The CLI's JSON summary, with the pass of each profile, why it stopped and its timings."""
    from loadsim.campaigns.summary import profile_pass, summarize

    return finite_or_none({
        **summarize(run), "profiles": profile_pass(run), "stopped": run.stopped, "workers": run.workers,
        "batch_size": run.batch_size, "timings_s": run.timings_s,
    })  # fmt: skip


class _Hold:
    """``processes()`` of a local campaign: one while ``bench_state()`` (the supervisor's last
    status, kept fresh by its heartbeat) is armed, running or unloading, else no cap; ``busy`` is
    the bench state that holds it."""

    def __init__(self, bench_state: Callable[[], str]):
        self._bench_state, self.busy = bench_state, None

    def __call__(self) -> int | None:
        state = self._bench_state()
        self.busy = state if state in BUSY_BENCH_STATES else None
        return HOLD_PROCESSES if self.busy else None


def _advance(sessions: sessionmaker, campaign_id: int, event: str, **values) -> None:
    """Take the stored campaign through ``event`` (its lifecycle's table) and set ``values``."""
    advance_stored(sessions, CampaignRow, campaign_id, CAMPAIGNS, event, **values)


def _work(sessions: sessionmaker, campaign_id: int, campaign: Campaign, dask: ConsoleCluster, bench_state: Callable[[], str]):
    def work(job: JobContext) -> dict:
        from loadsim.campaigns.execute import run_campaign

        hold = _Hold(bench_state) if dask.local else None
        _advance(sessions, campaign_id, "start", started_at=_now())

        def collect(batch: list[SampleResult]) -> None:
            with sessions.begin() as session:
                add_samples(session, campaign_id, [sample.row() for sample in batch])

        def progress(done: int, total: int) -> None:
            held = f", held to {HOLD_PROCESSES} process while the bench is {hold.busy}" if hold is not None and hold.busy else ""
            try:
                job.progress(done / total, f"{done}/{total} samples{held}")
            except JobCancelled:
                pass  # run_campaign sees the cancel before its next batch and keeps what finished

        try:
            job.progress(0.0, "starting the Dask cluster" if dask.local else "connecting to the Dask scheduler")
            with dask.use() as used:
                run = run_campaign(
                    campaign, cluster=used.cluster, progress=progress, cancelled=lambda: job.cancel_asked, collect=collect, processes=hold
                )
                cluster = used.describe()
        except JobCancelled:  # asked before the cluster was up: nothing ran
            _advance(sessions, campaign_id, "cancel", ended_at=_now())
            raise
        except Exception as exc:
            _advance(sessions, campaign_id, "fail", ended_at=_now(), error=str(exc) or type(exc).__name__)
            raise
        summary = {**_summary(run), "cluster": cluster}
        cancelled = run.stopped == "cancelled"
        _advance(sessions, campaign_id, "cancel" if cancelled else "finish", ended_at=_now(), summary=summary)
        log.info("campaign %d %s: %d of %d samples", campaign_id, run.stopped, len(run.samples), campaign.samples)
        if cancelled:
            raise JobCancelled
        return {"campaign_id": campaign_id, **summary}

    return work


def start_campaign(state, session: Session, user: User, spec: CampaignSpec, remote_addr: str) -> CampaignRow:
    """Resolve ``spec`` on the console's bench and start it as a background job (audited).

    Invalid (422) naming the field; Conflict (409) when it would run on this machine while the bench is armed or running.
    """
    if spec.bench is not None:
        raise Invalid(["body", "bench"], "a console's campaign runs on the console's bench: leave bench out")
    try:
        campaign = resolve_campaign(spec, state.bench)
    except ConfigError as exc:
        raise _invalid(spec, exc) from None
    local = state.dask.local
    row = CampaignRow(
        name=spec.name, kind="sizing" if campaign.sizing else "monte_carlo", spec=spec.model_dump(mode="json", exclude_none=True), state="queued", created_by=user.id,
        created_by_name=user.username, samples_total=campaign.samples,
    )  # fmt: skip
    session.add(row)
    session.commit()
    try:
        job = state.jobs.submit(JOB_KIND, f"campaign {spec.name}", _work(state.sessions, row.id, campaign, state.dask, lambda: state.worker.status.state),
                                user.id, user.username, heavy=local)  # fmt: skip
    except Conflict:
        session.delete(row)
        session.commit()
        raise
    row.job_id = job.id
    audit.record(session, user, "campaign_started", str(row.id), remote_addr, job_id=job.id, samples=campaign.samples, local=local)
    session.commit()
    return row


def get_campaign(session: Session, campaign_id: int) -> CampaignRow:
    row = session.get(CampaignRow, campaign_id)
    if row is None:
        raise NotFound(f"no campaign {campaign_id}")
    return row


def list_all(session: Session, limit: int, offset: int) -> list[CampaignRow]:
    return list_campaigns(session, limit, offset)


def samples(session: Session, campaign_id: int, offset: int, limit: int) -> tuple[int, list[CampaignSample]]:
    """The campaign's stored samples: how many there are, and a page of them in index order."""
    get_campaign(session, campaign_id)
    return count_samples(session, campaign_id), sample_page(session, campaign_id, offset, limit)


_EXPORTERS = {"csv": campaign_csv_blocks, "parquet": campaign_parquet_blocks}


def samples_export(session: Session, campaign_id: int, fmt: str) -> tuple[str, Iterator[bytes]]:
    """The file name and blocks of the campaign's stored samples as ``fmt`` (csv or parquet; read with sessions of their own)."""
    row = get_campaign(session, campaign_id)
    return f"campaign-{row.id}-samples.{fmt}", _EXPORTERS[fmt](session.get_bind(), row)


def cancel_campaign(state, session: Session, user: User, campaign_id: int, remote_addr: str) -> CampaignRow:
    """Stop a live campaign (its starter or an admin); what finished is kept. Conflict once it has ended."""
    return cancel_stored(state, session, user, get_campaign(session, campaign_id), CAMPAIGNS, "campaign", remote_addr)


def interrupt_orphans(sessions: sessionmaker) -> list[int]:
    """At start-up: campaigns the last server left queued or running marked ``interrupted`` (their finished samples stay)."""
    return interrupt_live(sessions, live_campaigns, CAMPAIGNS)


def _tolerance_study(bench: BenchConfig, profile: Profile, tolerances: Tolerances, margin_fraction: float) -> ToleranceStudy:
    """The tolerance study; Invalid (422) at ``body.tolerances.campaign`` or ``body.tolerances.parameters.KEY``."""
    try:
        return tolerance_study(bench, profile, tolerances, margin_fraction)
    except ConfigError as exc:
        text = str(exc)
        if (match := _TOLERANCE_ERROR.match(text)) is None:
            raise
        loc = ["body", "tolerances", "parameters", match["key"]] if match["key"] else ["body", "tolerances", "campaign"]
        raise Invalid(loc, text[match.end() :]) from None


def tolerance_check(bench: BenchConfig, profile: Profile, tolerances: Tolerances, margin_fraction: float) -> dict:
    """The profile's feasibility on plausible benches drawn from ``tolerances``, in this process (at
    most SYNC_TOLERANCE_SAMPLES of them: more are a job, :func:`start_tolerance_check`); Invalid (422) naming the field."""
    if tolerances.samples > SYNC_TOLERANCE_SAMPLES:
        raise Invalid(
            ["body", "tolerances", "samples"],
            f"{tolerances.samples} benches: a check of more than {SYNC_TOLERANCE_SAMPLES} runs as a background job (POST /profiles/check/tolerances)",
        )
    start = time.perf_counter()
    study = _tolerance_study(bench, profile, tolerances, margin_fraction)
    return finite_or_none(tolerance_summary(study, check_benches(study, list(range(study.samples))), time.perf_counter() - start))


def tolerance_work(state, profile: Profile, tolerances: Tolerances, margin_fraction: float):
    """The job of a tolerance check on the console's Dask cluster (held to one process while the
    bench is busy, as a campaign is); its result is the answer :func:`tolerance_check` gives, with
    the cluster it ran on. Invalid (422) naming the field, before any job starts."""
    study = _tolerance_study(state.bench, profile, tolerances, margin_fraction)
    dask: ConsoleCluster = state.dask

    def work(job: JobContext) -> dict:
        from loadsim.campaigns.tolerance import check_on_cluster

        hold = _Hold(lambda: state.worker.status.state) if dask.local else None
        job.progress(0.0, "starting the Dask cluster" if dask.local else "connecting to the Dask scheduler")

        def progress(done: int, total: int) -> None:
            held = f", held to {HOLD_PROCESSES} process while the bench is {hold.busy}" if hold is not None and hold.busy else ""
            try:
                job.progress(done / total, f"{done}/{total} benches{held}")
            except JobCancelled:
                pass  # check_on_cluster sees the cancel at its next poll

        with dask.use() as used:
            result = check_on_cluster(study, used.cluster, progress, cancelled=lambda: job.cancel_asked, processes=hold)
            cluster = used.describe()
        if result is None:
            raise JobCancelled
        return finite_or_none({**result, "cluster": cluster})

    return work
