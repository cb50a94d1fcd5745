"""The campaign repository: campaigns as the console stores them, their samples in batches, pages and streams of them."""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping

from sqlalchemy import Engine, func, select, update
from sqlalchemy.orm import Session

from loadsim.storage.models import LIVE_CAMPAIGN_STATES, CampaignRow, CampaignSample

__all__ = [
    "STREAM_ROWS",
    "add_samples",
    "count_samples",
    "first_graded",
    "live_campaigns",
    "iter_samples",
    "list_campaigns",
    "sample_page",
]

#: Samples read per query when streaming a campaign's samples.
STREAM_ROWS = 1000


def add_samples(session: Session, campaign_id: int, rows: Iterable[Mapping]) -> int:
    """Store finished samples (``index``, ``seed``, ``parameters``, ``verdict``, ``reason``,
    ``metrics``, ``profile_passed``) and count them into the campaign's ``samples_done``; the
    number stored. Committed with the caller's transaction."""
    samples = [CampaignSample(campaign_id=campaign_id, **row) for row in rows]
    session.add_all(samples)
    session.execute(update(CampaignRow).where(CampaignRow.id == campaign_id).values(samples_done=CampaignRow.samples_done + len(samples)))
    return len(samples)


def list_campaigns(session: Session, limit: int, offset: int = 0) -> list[CampaignRow]:
    """Campaigns, newest first."""
    query = select(CampaignRow).order_by(CampaignRow.created_at.desc(), CampaignRow.id.desc()).offset(offset).limit(limit)
    return list(session.scalars(query))


def count_samples(session: Session, campaign_id: int) -> int:
    return session.scalar(select(func.count()).select_from(CampaignSample).where(CampaignSample.campaign_id == campaign_id)) or 0


def first_graded(session: Session, campaign_id: int) -> CampaignSample | None:
    """The campaign's first sample that was graded (pass or fail): it names the metrics and profiles."""
    query = select(CampaignSample).where(CampaignSample.campaign_id == campaign_id, CampaignSample.verdict.in_(("pass", "fail")))
    return session.scalars(query.order_by(CampaignSample.index).limit(1)).first()


def sample_page(session: Session, campaign_id: int, offset: int, limit: int) -> list[CampaignSample]:
    """Samples ``offset`` .. ``offset + limit`` of a campaign in index order."""
    query = select(CampaignSample).where(CampaignSample.campaign_id == campaign_id).order_by(CampaignSample.index)
    return list(session.scalars(query.offset(offset).limit(limit)))


def iter_samples(engine: Engine, campaign_id: int) -> Iterator[CampaignSample]:
    """Every stored sample of a campaign in index order, read ``STREAM_ROWS`` at a time with sessions of its own."""
    after = -1
    while True:
        with Session(engine) as session:
            query = (
                select(CampaignSample)
                .where(CampaignSample.campaign_id == campaign_id, CampaignSample.index > after)
                .order_by(CampaignSample.index)
                .limit(STREAM_ROWS)
            )
            rows = list(session.scalars(query))
        yield from rows
        if len(rows) < STREAM_ROWS:
            return
        after = rows[-1].index


def live_campaigns(session: Session) -> list[CampaignRow]:
    """Campaigns queued or running, oldest first."""
    return list(session.scalars(select(CampaignRow).where(CampaignRow.state.in_(LIVE_CAMPAIGN_STATES)).order_by(CampaignRow.id)))
