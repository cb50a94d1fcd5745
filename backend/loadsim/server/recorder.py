"""The recorder: drains the worker's trace ring into the database while a run goes on, and
makes the stored run equal to its journal when it ends.

The ring carries the worker's own tick numbers and rows of the idle bench too; a run's rows
are the ticks from its ``first_tick`` on, as many as the worker's status says it has.

It reads the ring on its own thread, never touching the loop. At start-up, journals whose
runs never reached an end in the database are imported and those runs marked
``interrupted``; no journaled sample is lost.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from sqlalchemy import delete, select
from sqlalchemy.orm import Session, sessionmaker

from loadsim.analysis.metrics import excitation_band_hz, run_metrics, virtual_load_metrics
from loadsim.analysis.records import Record
from loadsim.profiles import Profile, sample_count
from loadsim.runtime.journal import read_journal
from loadsim.runtime.ring import TraceRing
from loadsim.server.lifecycles import RUNS, advance, end_run_event
from loadsim.storage.chunks import encode_rows
from loadsim.storage.models import Run, RunEvent, TraceChunk

__all__ = ["Recorder", "store_journal", "import_orphans", "run_record_metrics", "CHUNK_ROWS"]

log = logging.getLogger("loadsim.recorder")

#: Rows per stored chunk (1 s at 1 kHz).
CHUNK_ROWS = 1000
_OPEN_STATES = tuple(sorted(RUNS.live))  # pending, running: the runs the recorder may still finish


def run_record_metrics(run: Run, record: Record, at_hz: tuple[float, ...] = ()) -> dict | None:
    """The run's metrics over its profile part (the unload excluded); ``at_hz``: frequencies
    for gain and phase of a swept reference (none if one lies outside the estimated band)."""
    profile = Profile.model_validate(run.profile_snapshot)
    full = sample_count(profile, run.period_s)
    n = min(len(record), full)
    if n < 2:
        return None
    part = Record(record.period_s, record.samples[:n])
    max_v = run.bench_snapshot["valve"]["max_command_v"]
    band = excitation_band_hz(profile) if n == full else None
    try:
        metrics = run_metrics(part, max_v, profile.mode == "open_loop", band, at_hz if band else ())
    except ValueError:  # a frequency outside the estimated band, or too short for a frequency response
        if band and at_hz:
            return run_record_metrics(run, record)  # the dual-ten stands
        metrics = run_metrics(part, max_v, profile.mode == "open_loop")
    try:
        metrics.update(virtual_load_metrics(part, profile))
    except ValueError:  # a run stopped within its motion's first period
        pass
    return metrics


def store_journal(session: Session, run: Run, journal_path: Path, end_state: str | None = None, cause: dict | None = None) -> None:
    """Replace the run's chunks with every row of its journal, and finish the run from it
    (``end_state`` and ``cause`` override the journal's, which a killed worker never wrote)."""
    contents = read_journal(journal_path)
    record = contents.record(run.period_s) if len(contents.ticks) else None
    session.execute(delete(TraceChunk).where(TraceChunk.run_id == run.id))
    if record is not None:
        for start in range(0, len(record), CHUNK_ROWS):
            rows = record.samples[start : start + CHUNK_ROWS]
            session.add(TraceChunk(run_id=run.id, first_tick=record.first_tick + start, rows=len(rows), data=encode_rows(rows)))
    trailer = contents.trailer or {}
    run.samples = 0 if record is None else len(record)
    run.duration_s = run.samples * run.period_s
    advance(run, RUNS, end_run_event(end_state or trailer.get("end_state", "interrupted")))
    run.timing = trailer.get("timing")
    if run.timing is not None and trailer.get("virtual_load"):
        run.timing = {**run.timing, "virtual_load": trailer["virtual_load"]}  # a stream's statistics beside the loop's
    run.trip_cause = cause or trailer.get("cause")
    if trailer.get("compensator"):  # what ran last and its final state (the start's record names the drive)
        run.compensator = {**(run.compensator or {}), **trailer["compensator"]}
    run.ended_at = run.ended_at or datetime.now(UTC)
    run.metrics = run_record_metrics(run, record, tuple(run.response_at_hz)) if record is not None else None
    for event in trailer.get("events", []):
        session.add(RunEvent(run_id=run.id, tick=event.get("run_tick"), kind=str(event.get("kind", "event")), body=event))


def import_orphans(sessions: sessionmaker, journal_dir: Path) -> list[str]:
    """Runs left open by a dead server: import their journals, mark them interrupted."""
    imported = []
    with sessions() as session:
        for run in session.scalars(select(Run).where(Run.state.in_(_OPEN_STATES))):
            path = Path(run.journal_path) if run.journal_path else journal_dir / f"{run.id}.journal"
            if path.exists():
                store_journal(session, run, path, end_state="interrupted")
            else:
                advance(run, RUNS, "interrupt")
                run.ended_at = datetime.now(UTC)
            imported.append(run.id)
        session.commit()
    return imported


class Recorder:
    """Drains the ring into chunks of the running run; finishes the run from its journal."""

    def __init__(
        self,
        sessions: sessionmaker,
        ring_name: str,
        journal_dir: Path,
        status,
        alive,
        generation,
        exit_cause=lambda: None,
        poll_s: float = 0.1,
    ):
        self._sessions = sessions
        self._ring_name = ring_name
        self._ring = TraceRing.attach(ring_name)
        self._journal_dir = journal_dir
        self._status = status  # callable returning the worker's latest status
        self._alive = alive  # callable: is the worker process running?
        self._generation = generation  # callable: which worker (a new one writes a new ring)
        self._exit_cause = exit_cause  # callable: how the worker a run ran on exited (its trip cause)
        self._ring_generation = generation()
        self._poll_s = poll_s
        self._stop = threading.Event()
        self._run_id: str | None = None
        self._cursor = self._ring.written
        self._pending: list[np.ndarray] = []
        self._pending_first = 0
        self.lost_rows = 0
        self._failure: str | None = None  # the failure logged last, while it lasts
        self._lock = threading.Lock()  # begin, drain and finish from the API and the recorder's thread
        self._listeners: list[Callable[[str, str], None]] = []
        self._thread = threading.Thread(target=self._loop, name="recorder", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def begin(self, run_id: str) -> None:
        """A run was started: its rows are the ring's from now on (a previous run still
        pointed at has ended: the bench was idle; it is finished first)."""
        with self._lock:
            if self._run_id is not None and self._run_id != run_id:
                self._finish(self._run_id)
            self._run_id = run_id
            self._pending, self._pending_first = [], 0

    def _loop(self) -> None:
        while not self._stop.wait(self._poll_s):
            try:
                self._drain()
            except Exception as exc:
                failure = f"{type(exc).__name__}: {exc}"
                if failure != self._failure:  # once, not every poll while it lasts
                    log.exception("recording failed; trying again every %g s", self._poll_s)
                self._failure = failure
            else:
                if self._failure is not None:
                    log.info("recording works again")
                self._failure = None

    def _drain(self) -> None:
        with self._lock:
            self._drain_locked()

    def _drain_locked(self) -> None:
        if self._generation() != self._ring_generation:
            self._attach_new_ring()
        if self._run_id is None:
            self._cursor = self._ring.written  # the worker writes rows while idle too: they are no run's
            return
        if not self._alive():
            self._finish(self._run_id, end_state="failed", cause=self._exit_cause())  # the worker died: keep what it journaled
            return
        status = self._status()
        run, last = status.run, status.last_run
        if run is not None and run.run_id == self._run_id:
            self._take(run.first_tick, run.first_tick + run.rows)
        elif last is not None and last.run_id == self._run_id:
            self._finish(self._run_id)
        # else: a status from before the start; the run's rows wait in the ring

    def _take(self, first_tick: int, end_tick: int) -> None:
        """Pend the ring's rows of the run: worker ticks ``first_tick`` up to ``end_tick``, the
        rows the worker's status says the run has so far. Rows after those may be the run's or
        the idle bench's after it: they stay in the ring until a later status tells."""
        ticks, rows, cursor, lost = self._ring.read_since(self._cursor)
        self.lost_rows += lost
        begin, end = np.searchsorted(ticks, (first_tick, end_tick))
        self._cursor = cursor - (len(ticks) - int(end))
        if end > begin:
            if not self._pending:
                self._pending_first = int(ticks[begin]) - first_tick  # stored chunks count the run's rows
            self._pending.append(rows[begin:end])
            if sum(len(r) for r in self._pending) >= CHUNK_ROWS:
                self._flush()

    def _attach_new_ring(self) -> None:
        """A new worker: a run the old one left open has failed (its journal holds what it ran)."""
        if self._run_id is not None:
            self._finish(self._run_id, end_state="failed", cause=self._exit_cause())
        generation = self._generation()
        ring = TraceRing.attach(self._ring_name)
        self._ring.close()
        self._ring, self._cursor, self._ring_generation = ring, ring.written, generation

    def _flush(self) -> None:
        if self._run_id is None or not self._pending:
            return
        rows = np.concatenate(self._pending)
        with self._sessions() as session:
            session.add(TraceChunk(run_id=self._run_id, first_tick=self._pending_first, rows=len(rows), data=encode_rows(rows)))
            session.commit()
        self._pending = []

    def _finish(self, run_id: str, end_state: str | None = None, cause: dict | None = None) -> None:
        """The run ended: store every journaled row and its end (``end_state`` and ``cause`` override the journal's)."""
        self._pending = []
        self._run_id = None
        with self._sessions() as session:
            run = session.get(Run, run_id)
            if run is None or run.state not in _OPEN_STATES:
                return
            try:
                store_journal(session, run, Path(run.journal_path), end_state, cause)
                session.commit()
            except Exception as exc:
                log.exception("run %s: storing it from its journal failed; it is marked failed", run_id)
                session.rollback()
                message = f"the recorder could not store the run from its journal ({type(exc).__name__}: {exc}); the journal is kept"
                run = session.get(Run, run_id)
                advance(run, RUNS, "fail")
                run.ended_at = datetime.now(UTC)
                run.trip_cause = {"cause": "recorder_error", "message": message}
                session.commit()
            ended = run.state
        for listener in self._listeners:
            try:
                listener(run_id, ended)
            except Exception:
                log.exception("run %s: a listener of its end failed", run_id)

    def on_run_end(self, listener: Callable[[str, str], None]) -> None:
        """Call ``listener(run_id, state)`` each time a run has been stored as ended (on the recorder's thread)."""
        self._listeners.append(listener)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self._ring.close()
