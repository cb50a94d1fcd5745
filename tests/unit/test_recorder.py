"""The recorder: the metrics it stores for a run (on the record a swept profile is predicted to
give), and what it does when something fails."""

from __future__ import annotations

import logging
import time

import numpy as np
from sqlalchemy import select

from loadsim.analysis.predict import predict
from loadsim.channels import SIGNALS
from loadsim.physics.bench import load_bench
from loadsim.profiles import Profile
from loadsim.runtime.ring import TraceRing
from loadsim.runtime.status import LastRun, RunProgress, Timing, WorkerStatus
from loadsim.server import recorder as recorder_module
from loadsim.server.bootstrap import ensure_bench
from loadsim.server.recorder import Recorder, run_record_metrics
from loadsim.storage.chunks import decode_rows
from loadsim.storage.db import session_factory
from loadsim.storage.models import Run, TraceChunk
from tests.api.live import CHIRP_5S, wait_until


def test_the_response_is_given_at_the_frequencies_asked_for_and_one_outside_the_sweep_costs_only_the_response():
    bench, profile = load_bench(), Profile.model_validate(CHIRP_5S)
    run = Run(
        profile_snapshot=profile.model_dump(mode="json"), bench_snapshot=bench.model_dump(mode="json"), period_s=bench.controller.period_s
    )
    record = predict(bench, profile)
    plain = run_record_metrics(run, record)
    assert "gain_db_at_hz" not in plain and plain["dual_ten_bandwidth_hz"] > 0
    asked = run_record_metrics(run, record, (2.5, 5.0))
    assert set(asked["gain_db_at_hz"]) == set(asked["phase_deg_at_hz"]) == {"2.5", "5"}
    assert {k: v for k, v in asked.items() if not k.endswith("_at_hz")} == plain
    assert run_record_metrics(run, record, (5.0, 40.0)) == plain  # 40 Hz is above the sweep: the dual-ten stands


def test_a_recording_failure_is_logged_once_while_it_lasts_and_a_run_it_cannot_store_ends_failed_with_the_reason(
    migrated_engine, tmp_path, monkeypatch, caplog
):
    caplog.set_level(logging.INFO, logger="loadsim.recorder")
    sessions = session_factory(migrated_engine)
    with sessions() as session:
        _bench, bench_id, version_id = ensure_bench(session, load_bench(), explicit=False)
        session.add(
            Run(
                id="stuck", bench_id=bench_id, bench_config_version_id=version_id, state="running", bench_snapshot={}, controller={},
                profile_snapshot={}, limits={}, period_s=0.001, channels=[], journal_path=str(tmp_path / "stuck.journal"),
            )
        )  # fmt: skip
        session.commit()
    status: dict = {"broken": True}

    timing = Timing(ticks=0, late_ticks=0, period_jitter_us=None, tick_cost_us=None)
    ended = LastRun(
        run_id="stuck",
        end_state="done",
        cause=None,
        first_tick=0,
        rows=0,
        profile_samples=0,
        duration_s=0.0,
        timing=timing,
        io={},
        realtime={},
    )

    def worker_status() -> WorkerStatus:
        if status["broken"]:
            raise ConnectionError("the status is unreadable")
        return WorkerStatus(state="idle", last_run=ended)  # the run has ended in the worker

    def broken_store(*_args, **_kwargs):
        raise ZeroDivisionError("a bug in storing")

    monkeypatch.setattr(recorder_module, "store_journal", broken_store)
    ring = TraceRing.create(None, 1000, len(SIGNALS))
    recorder = Recorder(sessions, ring.name, tmp_path, worker_status, lambda: True, lambda: 1, poll_s=0.01)
    try:
        recorder.begin("stuck")
        recorder.start()
        wait_until(lambda: len(caplog.records) >= 1, 10, what="the first failure logged")
        time.sleep(0.3)  # some 30 more polls fail the same way
        status["broken"] = False
        with sessions() as session:
            wait_until(lambda: session.get(Run, "stuck", populate_existing=True).state == "failed", 10, what="the run marked failed")
            run = session.get(Run, "stuck")
            assert run.trip_cause["cause"] == "recorder_error"
            assert "could not store the run from its journal (ZeroDivisionError: a bug in storing)" in run.trip_cause["message"]
    finally:
        recorder.close()
        ring.close()
        ring.unlink()
    failures = [r for r in caplog.records if r.exc_info]
    assert [r.exc_info[0] for r in failures] == [ConnectionError, ZeroDivisionError]  # each once, with its traceback
    assert [r.getMessage() for r in caplog.records if not r.exc_info] == ["recording works again"]


def test_only_the_runs_rows_are_stored_never_the_idle_benchs_around_them(migrated_engine, tmp_path):
    """The ring holds idle rows before and after the run (worker ticks); the recorder stores
    run rows only, at run-relative ticks, and none beyond what the worker's status vouches for."""
    sessions = session_factory(migrated_engine)
    with sessions() as session:
        _bench, bench_id, version_id = ensure_bench(session, load_bench(), explicit=False)
        session.add(
            Run(
                id="ringed", bench_id=bench_id, bench_config_version_id=version_id, state="running", bench_snapshot={}, controller={},
                profile_snapshot={}, limits={}, period_s=0.001, channels=[], journal_path=str(tmp_path / "ringed.journal"),
            )
        )  # fmt: skip
        session.commit()
    first_tick, run_rows = 400, 2500
    ring = TraceRing.create(None, 10_000, len(SIGNALS))
    lagging = RunProgress(run_id="ringed", first_tick=first_tick, rows=1200, profile_samples=run_rows, end_state=None)
    status = {"now": WorkerStatus(state="running", run=lagging)}  # a status that lags
    recorder = Recorder(sessions, ring.name, tmp_path, lambda: status["now"], lambda: True, lambda: 1, poll_s=0.01)
    ring.write_many(0, np.full((first_tick, len(SIGNALS)), -1.0))  # the idle bench
    run = np.arange(run_rows, dtype=np.float32)[:, None] * np.ones(len(SIGNALS), dtype=np.float32)
    ring.write_many(first_tick, run)
    ring.write_many(first_tick + run_rows, np.full((600, len(SIGNALS)), -1.0))  # idle again

    def chunks() -> list[tuple[int, np.ndarray]]:
        with sessions() as session:
            stored = session.scalars(select(TraceChunk).where(TraceChunk.run_id == "ringed").order_by(TraceChunk.first_tick))
            return [(c.first_tick, decode_rows(c.data, columns=len(SIGNALS))) for c in stored]

    try:
        recorder.begin("ringed")
        recorder.start()
        wait_until(lambda: len(chunks()) == 1, 10, what="the first chunk")
        time.sleep(0.1)
        assert [tick for tick, _ in chunks()] == [0], "rows beyond the status's count were stored"
        status["now"] = WorkerStatus(state="running", run=lagging.model_copy(update={"rows": run_rows}))
        wait_until(lambda: len(chunks()) == 2, 10, what="the second chunk")
        time.sleep(0.1)
        stored = chunks()
    finally:
        recorder.close()
        ring.close()
        ring.unlink()
    assert [(tick, len(rows)) for tick, rows in stored] == [(0, 1200), (1200, 1300)]  # a chunk takes what is pending
    np.testing.assert_array_equal(np.concatenate([rows for _, rows in stored]), run)
    assert recorder.lost_rows == 0
