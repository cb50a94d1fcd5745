"""CSV export of a campaign's samples: one line per stored sample, in index order.

Columns: ``index``, ``seed`` (a sizing study: ``design`` and ``cost`` instead), ``verdict``,
``reason``, each parameter (its dotted bench key, units in the name), each metric
(``PROFILE:METRIC``) and ``passed:PROFILE`` (1 or 0) per profile. A value that is not finite,
or a sample without metrics (invalid, error), is empty.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator

from sqlalchemy import Engine
from sqlalchemy.orm import Session

from loadsim.storage.campaigns import STREAM_ROWS, first_graded, iter_samples
from loadsim.storage.models import CampaignRow

__all__ = ["campaign_csv_blocks", "campaign_csv_header"]


def _sizing(campaign: CampaignRow) -> bool:
    return campaign.spec.get("sizing") is not None


def _identity(campaign: CampaignRow) -> tuple[str, ...]:
    return ("index", "design", "cost") if _sizing(campaign) else ("index", "seed")


def campaign_csv_header(campaign: CampaignRow, params: list[str], metrics: list[str], profiles: list[str]) -> list[str]:
    return [*_identity(campaign), "verdict", "reason", *params, *metrics, *(f"passed:{label}" for label in profiles)]


def _cell(value) -> str | float | int:
    return "" if value is None else value


def campaign_csv_blocks(engine: Engine, campaign: CampaignRow) -> Iterator[bytes]:
    """The CSV text of the campaign's stored samples, a block per ``STREAM_ROWS`` samples; the
    metric columns are those of its first graded sample."""
    with Session(engine) as session:
        graded = first_graded(session, campaign.id)
    metrics = list(graded.metrics) if graded is not None else []
    profiles = list(graded.profile_passed) if graded is not None else []
    params = list(graded.parameters) if graded is not None else list(campaign.spec.get("parameters") or {})
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(campaign_csv_header(campaign, params, metrics, profiles))
    fields = _identity(campaign)
    for n, sample in enumerate(iter_samples(engine, campaign.id), start=1):
        writer.writerow([
            *(_cell(getattr(sample, name)) for name in fields), sample.verdict, sample.reason,
            *(_cell(sample.parameters.get(key)) for key in params),
            *(_cell(sample.metrics.get(name)) for name in metrics),
            *(_cell(None if label not in sample.profile_passed else int(sample.profile_passed[label])) for label in profiles),
        ])  # fmt: skip
        if n % STREAM_ROWS == 0:
            yield buffer.getvalue().encode()
            buffer.seek(0)
            buffer.truncate()
    yield buffer.getvalue().encode()
