"""The campaign repository and CSV export on a migrated database: samples stored in batches and
counted, pages in index order, a stream and an export longer than one read, live campaigns
interrupted at start-up."""

from __future__ import annotations

import csv
import io

from loadsim.exports.campaignsamples import campaign_csv_blocks, campaign_parquet_blocks
from loadsim.server.campaigns import interrupt_orphans
from loadsim.storage.campaigns import (
    STREAM_ROWS,
    add_samples,
    count_samples,
    iter_samples,
    list_campaigns,
    live_campaigns,
    sample_page,
)
from loadsim.storage.db import session_factory
from loadsim.storage.models import CampaignRow
from tests.campaign_specs import assert_parquet_matches_csv

PARAMS = {"supply.pressure_mpa": {"distribution": "uniform", "tolerance": "5 %"}}


def _campaign(session, name: str, state: str = "running", total: int = 10) -> CampaignRow:
    row = CampaignRow(name=name, kind="monte_carlo", spec={"parameters": PARAMS}, state=state, samples_total=total)
    session.add(row)
    session.flush()
    return row


def _sample(index: int) -> dict:
    if index % 7 == 3:  # an invalid bench: no metrics
        return {"index": index, "seed": 10 + index, "parameters": {"supply.pressure_mpa": 12.0 + index / 1000}, "verdict": "invalid",
                "reason": "cylinder: rod_diameter_mm must be below bore_diameter_mm", "metrics": {}, "profile_passed": {}}  # fmt: skip
    return {
        "index": index, "seed": 10 + index, "parameters": {"supply.pressure_mpa": 12.0 + index / 1000},
        "verdict": "pass" if index % 2 else "fail", "reason": "", "metrics": {"p:rms_error_n": 100.0 + index, "p:gain_db_at_hz[5.0]": None},
        "profile_passed": {"p": bool(index % 2)},
    }  # fmt: skip


def _empty(sessions) -> CampaignRow:
    with sessions.begin() as session:
        return _campaign(session, "empty", total=0)


def test_samples_are_stored_in_batches_counted_paged_and_streamed(migrated_engine):
    sessions = session_factory(migrated_engine)
    total = STREAM_ROWS + 5
    with sessions.begin() as session:
        campaign = _campaign(session, "big", total=total)
        other = _campaign(session, "other")
    for start in range(0, total, 300):  # batches in the order they finish: not the index order
        with sessions.begin() as session:
            assert add_samples(session, campaign.id, [_sample(i) for i in reversed(range(start, min(start + 300, total)))]) > 0
    with sessions.begin() as session:
        add_samples(session, other.id, [_sample(0)])
    with sessions() as session:
        assert session.get(CampaignRow, campaign.id).samples_done == total == count_samples(session, campaign.id)
        assert [s.index for s in sample_page(session, campaign.id, 998, 4)] == [998, 999, 1000, 1001]
        assert [c.name for c in list_campaigns(session, 10)] == ["other", "big"]
    assert [s.index for s in iter_samples(migrated_engine, campaign.id)] == list(range(total))

    text = b"".join(campaign_csv_blocks(migrated_engine, campaign)).decode()
    table = list(csv.reader(io.StringIO(text)))
    assert table[0] == ["index", "seed", "verdict", "reason", "supply.pressure_mpa", "p:rms_error_n", "p:gain_db_at_hz[5.0]", "passed:p"]
    assert len(table) == total + 1 and [int(line[0]) for line in table[1:]] == list(range(total))
    assert table[1] == ["0", "10", "fail", "", "12.0", "100.0", "", "0"]
    assert table[4] == ["3", "13", "invalid", "cylinder: rod_diameter_mm must be below bore_diameter_mm", "12.003", "", "", ""]
    assert table[STREAM_ROWS + 1][:3] == [str(STREAM_ROWS), str(10 + STREAM_ROWS), "fail"]
    assert assert_parquet_matches_csv(b"".join(campaign_parquet_blocks(migrated_engine, campaign)), text) == total
    empty = b"".join(campaign_parquet_blocks(migrated_engine, _empty(sessions)))
    assert assert_parquet_matches_csv(empty, "index,seed,verdict,reason,supply.pressure_mpa\n") == 0


def test_campaigns_left_live_are_interrupted_and_keep_their_samples(migrated_engine):
    sessions = session_factory(migrated_engine)
    with sessions.begin() as session:
        queued, running, _done = (_campaign(session, state, state) for state in ("queued", "running", "done"))
        add_samples(session, running.id, [_sample(0), _sample(1)])
    with sessions.begin() as session:
        assert [row.id for row in live_campaigns(session)] == [queued.id, running.id]
    assert sorted(interrupt_orphans(sessions)) == sorted([queued.id, running.id])
    with sessions() as session:
        states = {row.name: (row.state, row.ended_at is not None) for row in list_campaigns(session, 10)}
        assert states == {"queued": ("interrupted", True), "running": ("interrupted", True), "done": ("done", False)}
        assert count_samples(session, running.id) == 2
