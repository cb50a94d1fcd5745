"""Exports of a campaign's samples, one line per sample in index order, as CSV or Parquet.

Columns: ``index``, ``seed`` (a sizing study: ``design`` and ``cost`` instead), ``verdict``,
``reason``, each parameter (its dotted bench key, units in the name), each metric
(``PROFILE:METRIC``) and ``passed:PROFILE`` (1 or 0) per profile. A value that is not finite,
or a sample without metrics (invalid, error), is empty in CSV and null in Parquet. Parquet's
types are what the CSV's text holds: 64-bit integers for ``index``, ``seed`` and ``passed:``,
doubles for ``cost``, the parameters and the metrics, strings for the rest.

A sample is anything with the stored row's attributes (``index``, ``seed``, ``design``,
``cost``, ``verdict``, ``reason``, ``parameters``, ``metrics``, ``profile_passed``): a stored
:class:`~loadsim.storage.models.CampaignSample` or a campaign run's
:class:`~loadsim.campaigns.execute.SampleResult`.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from itertools import islice
from pathlib import Path

from sqlalchemy import Engine
from sqlalchemy.orm import Session

from loadsim.exports.spool import file_blocks
from loadsim.storage.campaigns import STREAM_ROWS, first_graded, iter_samples
from loadsim.storage.models import CampaignRow

__all__ = ["SampleColumns", "campaign_csv_blocks", "campaign_parquet_blocks", "csv_blocks", "stored_columns", "write_parquet"]


@dataclass(frozen=True)
class SampleColumns:
    """The columns of a campaign's sample table; the metric and profile columns are those of
    its first graded sample (the parameters too, when there is one)."""

    sizing: bool
    params: tuple[str, ...]
    metrics: tuple[str, ...] = ()
    profiles: tuple[str, ...] = ()

    @classmethod
    def of(cls, sizing: bool, graded, params: Iterable[str] = ()) -> SampleColumns:
        """The columns for a study whose first graded sample is ``graded`` (None: none was graded, ``params`` named)."""
        if graded is None:
            return cls(sizing, tuple(params))
        return cls(sizing, tuple(graded.parameters), tuple(graded.metrics), tuple(graded.profile_passed))

    @property
    def identity(self) -> tuple[str, ...]:
        return ("index", "design", "cost") if self.sizing else ("index", "seed")

    @property
    def header(self) -> list[str]:
        return [*self.identity, "verdict", "reason", *self.params, *self.metrics, *(f"passed:{label}" for label in self.profiles)]

    def cells(self, sample) -> list:
        """The sample's values in column order; None where it has none."""
        passed = sample.profile_passed
        return [
            *(getattr(sample, name) for name in self.identity), sample.verdict, sample.reason,
            *(sample.parameters.get(key) for key in self.params), *(sample.metrics.get(name) for name in self.metrics),
            *(None if label not in passed else int(passed[label]) for label in self.profiles),
        ]  # fmt: skip

    def arrow_schema(self):
        import pyarrow as pa

        identity = {"index": pa.int64(), "seed": pa.int64(), "design": pa.string(), "cost": pa.float64()}
        types = [identity[name] for name in self.identity] + [pa.string(), pa.string()]
        types += [pa.float64()] * (len(self.params) + len(self.metrics)) + [pa.int64()] * len(self.profiles)
        return pa.schema(list(zip(self.header, types, strict=True)))


def stored_columns(engine: Engine, campaign: CampaignRow) -> SampleColumns:
    """The columns of a stored campaign's samples."""
    with Session(engine) as session:
        graded = first_graded(session, campaign.id)
    return SampleColumns.of(campaign.spec.get("sizing") is not None, graded, campaign.spec.get("parameters") or {})


def csv_blocks(columns: SampleColumns, samples: Iterable) -> Iterator[bytes]:
    """The CSV text of ``samples``, a block per ``STREAM_ROWS`` of them."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns.header)
    for n, sample in enumerate(samples, start=1):
        writer.writerow(["" if value is None else value for value in columns.cells(sample)])
        if n % STREAM_ROWS == 0:
            yield buffer.getvalue().encode()
            buffer.seek(0)
            buffer.truncate()
    yield buffer.getvalue().encode()


def write_parquet(path: Path, columns: SampleColumns, samples: Iterable) -> None:
    """``samples`` as a Parquet file, a row group per ``STREAM_ROWS`` of them."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = columns.arrow_schema()
    samples = iter(samples)
    with pq.ParquetWriter(path, schema) as writer:
        while rows := [columns.cells(sample) for sample in islice(samples, STREAM_ROWS)]:
            arrays = [pa.array(values, type=field.type) for values, field in zip(zip(*rows), schema, strict=True)]
            writer.write_table(pa.Table.from_arrays(arrays, schema=schema))


def campaign_csv_blocks(engine: Engine, campaign: CampaignRow) -> Iterator[bytes]:
    """The CSV text of a stored campaign's samples, block by block (read with sessions of their own)."""
    return csv_blocks(stored_columns(engine, campaign), iter_samples(engine, campaign.id))


def campaign_parquet_blocks(engine: Engine, campaign: CampaignRow) -> Iterator[bytes]:
    """The Parquet file of a stored campaign's samples, written to a temporary file first and then streamed."""
    columns = stored_columns(engine, campaign)
    return file_blocks(lambda path: write_parquet(path, columns, iter_samples(engine, campaign.id)), suffix=".parquet")
