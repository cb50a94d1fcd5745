"""The executor: runs a test plan's steps unattended, in order, on one background thread.

One execution at a time. It holds the bench lease for its operator (purpose ``plan <name>``)
and renews it until the end; each step's run is started exactly as an operator's
``POST /runs`` (:func:`loadsim.server.runs.start_run`, with the response at the
frequencies its criteria name), awaited until the recorder announces it stored as ended,
and graded by the step's criteria on the metrics the recorder stored. An ``iterate`` step
instead learns a drive for its profile as an operator's ``POST /drives``
(:func:`loadsim.server.drives.start_drive`, on a disarmed bench), awaited until its job ends,
and graded by the drive's final rms error against ``until_rms_error_n``. A run that trips or
ends other than ``done`` makes the step ``error`` (the cause in its message) and the bench
is reset before the next step. Every wait is bounded; an unexpected exception ends the
execution in ``error`` with the message and unloads the bench.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from datetime import UTC, datetime

from sqlalchemy import select

from loadsim.plans import Criterion, PlanBody, Step, evaluate, frequencies_hz, grade
from loadsim.profiles import Profile as ProfileBody
from loadsim.server.bench import worker_call, worker_status
from loadsim.server.drives import DriveIn, get_drive, start_drive
from loadsim.server.errors import Conflict, Invalid, ServiceError
from loadsim.server.jobs import LIVE_JOB_STATES
from loadsim.server.lifecycles import EXECUTIONS, STEPS, advance
from loadsim.server.profiles import library_profile, load_version
from loadsim.server.runs import RunIn, start_run
from loadsim.storage.models import LIVE_EXECUTION_STATES, Execution, ExecutionStep, PlanVersion, Run, User

__all__ = ["Executor", "interrupt_orphans"]

log = logging.getLogger("loadsim.executor")

POLL_S = 0.2
#: Ended runs remembered for a step that waits on one (a run may end before its wait begins).
KEEP_ENDED_RUNS = 100
#: How long a run may take beyond its profile's duration before it is aborted.
RUN_OVERTIME_S = 60.0
#: How long the bench may take to be ready for the next step (an unload, a trip's reset).
BENCH_READY_S = 60.0
#: How long a paused execution waits for an operator's continue.
PAUSE_LIMIT_S = 8 * 3600.0
#: How long an abort or a shutdown waits for the execution's thread to end.
ABORT_WAIT_S = 60.0
#: An iterate step's repeat may take this many times its profile's duration, plus ITERATION_OVERTIME_S, before it is cancelled.
ITERATION_SLOWDOWN = 20.0
ITERATION_OVERTIME_S = 60.0


class _Aborted(Exception):
    """The execution was aborted (by an operator, a shutdown, or the lost lease)."""


class _BenchFault(Exception):
    """The bench cannot go on (not ready, a run that does not end): the execution ends in error."""


def _now() -> datetime:
    return datetime.now(UTC)


def _trip_text(run: Run) -> str:
    cause = run.trip_cause or {}
    reason = cause.get("message") or cause.get("cause")
    return f"the run ended {run.state}" + (f": {reason}" if reason else "")


@dataclass
class _Active:
    """The execution going on, as the API's request threads and the executor's share it."""

    execution_id: int
    plan_name: str
    user_id: int
    username: str
    total: int
    abort: threading.Event = field(default_factory=threading.Event)
    resume: threading.Event = field(default_factory=threading.Event)
    abort_reason: str = ""
    snapshot: dict = field(default_factory=dict)
    thread: threading.Thread | None = None

    @property
    def purpose(self) -> str:
        return f"plan {self.plan_name}"[:200]


def _close_rows(rows: list[ExecutionStep], open_event: str | None, message: str) -> None:
    """An execution ends: its pending step runs are skipped, a running or paused one takes
    ``open_event`` (abort, error); an execution that ends normally has none open."""
    for row in rows:
        if row.state == "pending":
            advance(row, STEPS, "skip")
        elif row.state in ("running", "paused"):
            advance(row, STEPS, open_event or "end")  # "end" is refused, naming the open step
            row.message = row.message or message


def interrupt_orphans(sessions) -> list[int]:
    """Executions left running or paused by a dead server: mark them ``interrupted``."""
    ids = []
    with sessions() as session:
        for execution in session.scalars(select(Execution).where(Execution.state.in_(LIVE_EXECUTION_STATES))):
            advance(execution, EXECUTIONS, "interrupt")
            execution.verdict, execution.current = None, None
            execution.message = "the server stopped during the execution"
            execution.ended_at = _now()
            _close_rows(Executor._rows(session, execution.id), "abort", "the server stopped")
            ids.append(execution.id)
        session.commit()
    return ids


class Executor:
    """Starts, follows, pauses, resumes and aborts executions; one at a time."""

    def __init__(self, state):
        self._state = state
        self._lock = threading.Lock()
        self._active: _Active | None = None
        self._run_end = threading.Condition()
        self._ended: OrderedDict[str, str] = OrderedDict()  # run id -> end state, the latest KEEP_ENDED_RUNS

    # --- what the routes and the stream ask --------------------------------------------

    def active_id(self) -> int | None:
        active = self._active
        return active.execution_id if active else None

    def describe(self) -> dict | None:
        """The WebSocket frame's ``execution`` field."""
        active = self._active
        return dict(active.snapshot) if active else None

    def refuse_manual_control(self) -> None:
        """Conflict naming the execution while one holds the bench."""
        active = self._active
        if active is not None:
            raise Conflict(f"execution {active.execution_id} of plan {active.plan_name!r} controls the bench; abort it first")

    # --- commands ----------------------------------------------------------------------

    def start(self, session, version: PlanVersion, plan: PlanBody, user: User) -> Execution:
        """Create the execution of a plan version (one row per run of a step), take the lease
        and start the thread; Conflict, with nothing written, if the bench is not free."""
        state = self._state
        with self._lock:
            if self._active is not None:
                raise Conflict(
                    f"execution {self._active.execution_id} is already {self._active.snapshot.get('state', 'running')}",
                )
            holder = state.lease.holder()
            if holder is not None and holder.user_id != user.id:
                raise Conflict(f"the bench is controlled by {holder.username}")
            bench = state.worker.status.state
            if bench not in ("idle", "armed"):
                raise Conflict(f"the bench is {bench}")
            execution = Execution(
                plan_version_id=version.id,
                plan_name=plan.name,
                operator_id=user.id,
                operator=user.username,
                state="running",
                started_at=_now(),
            )
            session.add(execution)
            session.flush()
            runs = [(i, r, step.name) for i, step in enumerate(plan.steps) for r in range(step.repeat)]
            for index, (step_index, repeat_index, name) in enumerate(runs):
                session.add(
                    ExecutionStep(
                        execution_id=execution.id, index=index, step_index=step_index, repeat_index=repeat_index, name=name, state="pending"
                    )
                )
            active = _Active(execution.id, plan.name, user.id, user.username, len(runs))
            if state.lease.take(user.id, user.username, active.purpose) is None:
                raise Conflict("the bench's lease was just taken by someone else")
            try:
                session.commit()
            except Exception:
                state.lease.release(user.id)
                raise
            active.snapshot = self._snapshot(active, "running", None, None, "")
            active.thread = threading.Thread(target=self._main, args=(active,), name=f"execution-{execution.id}", daemon=True)
            self._active = active
            active.thread.start()
            return execution

    def proceed(self, execution_id: int, wait_s: float = 5.0) -> bool:
        """Resume a paused execution and wait (bounded) until it has; False if it is not live here."""
        active = self._active
        if active is None or active.execution_id != execution_id:
            return False
        active.resume.set()
        deadline = time.monotonic() + wait_s
        while active.snapshot.get("state") == "paused" and time.monotonic() < deadline and active.thread.is_alive():
            time.sleep(0.02)
        return True

    def abort(self, execution_id: int, reason: str, wait_s: float = ABORT_WAIT_S) -> bool:
        """Abort the execution and wait (bounded) for its run to unload; False if it is not live here."""
        active = self._active
        if active is None or active.execution_id != execution_id:
            return False
        active.abort_reason = active.abort_reason or reason
        active.abort.set()
        if active.thread is not None and active.thread is not threading.current_thread():
            active.thread.join(timeout=wait_s)
        return True

    def shutdown(self) -> None:
        """The server stops: a live execution is aborted (its run unloaded)."""
        active = self._active
        if active is not None:
            self.abort(active.execution_id, "the server was shut down")

    # --- the thread --------------------------------------------------------------------

    def _main(self, active: _Active) -> None:
        try:
            self._execute(active)
        except Exception as exc:
            if isinstance(exc, _BenchFault):
                log.warning("execution %s: %s", active.execution_id, exc)
            else:
                log.exception("execution %s: internal error; it ends in error", active.execution_id)
            self._unload()
            message = str(exc) if isinstance(exc, _BenchFault) else f"internal error: {type(exc).__name__}: {exc}"
            try:
                self._end(active, "error", "fail", message, "error")
            except Exception:
                log.exception("execution %s: could not be ended in error", active.execution_id)
        finally:
            self._state.lease.release(active.user_id)
            with self._lock:
                self._active = None

    def _execute(self, active: _Active) -> None:
        sessions = self._state.sessions
        with sessions() as session:
            execution = session.get(Execution, active.execution_id)
            plan = PlanBody.model_validate(execution.plan_version.body)
            rows = [(r.id, r.step_index, r.repeat_index) for r in self._rows(session, active.execution_id)]
        failed = stopped = False
        try:
            for row_id, step_index, repeat_index in rows:
                step = plan.steps[step_index]
                if stopped:
                    self._set_row(row_id, "skip", message="skipped: an earlier step failed and the policy is stop")
                    continue
                if step.pause_before and repeat_index == 0:
                    self._pause(active, row_id, step)
                outcome = self._run_step(active, row_id, step)
                if outcome in ("failed", "error"):
                    failed = True
                    stopped = plan.policy(step) == "stop"
        except _Aborted:
            self._end(active, "abort", None, active.abort_reason or "aborted", "abort")
            return
        with sessions() as session:
            rows_done = self._rows(session, active.execution_id)
            passed = sum(r.state == "passed" for r in rows_done)
        summary = f"{passed} of {len(rows_done)} step runs passed"
        self._end(active, "fail" if failed else "pass", "fail" if failed else "pass", summary, None)

    @staticmethod
    def _rows(session, execution_id: int) -> list[ExecutionStep]:
        return list(session.scalars(select(ExecutionStep).where(ExecutionStep.execution_id == execution_id).order_by(ExecutionStep.index)))

    def _set_row(self, row_id: int, event: str | None = None, **values) -> None:
        """A step run's values, and its state after ``event`` (through the step table)."""
        with self._state.sessions() as session:
            row = session.get(ExecutionStep, row_id)
            if event is not None:
                advance(row, STEPS, event)
            for key, value in values.items():
                setattr(row, key, value)
            session.commit()

    def _set_execution(self, active: _Active, row_id: int, event: str, step_event: str, message: str = "") -> None:
        """The execution's ``event`` and its current step run's ``step_event``, in the database and the stream's snapshot."""
        with self._state.sessions() as session:
            execution = session.get(Execution, active.execution_id)
            row = session.get(ExecutionStep, row_id)
            advance(execution, EXECUTIONS, event)
            advance(row, STEPS, step_event)
            execution.message, execution.current = message, row.index
            session.commit()
            active.snapshot = self._snapshot(active, execution.state, row, execution.current, message)

    @staticmethod
    def _snapshot(active: _Active, state: str, row: ExecutionStep | None, current: int | None, message: str) -> dict:
        return {
            "id": active.execution_id, "plan_name": active.plan_name, "state": state, "current": current, "total": active.total,
            "step_name": row.name if row is not None else None, "repeat_index": row.repeat_index if row is not None else None, "message": message,
        }  # fmt: skip

    def _end(self, active: _Active, event: str, verdict: str | None, message: str, open_event: str | None) -> None:
        """Finish the execution by ``event``; step runs still open take ``open_event`` (pending ones are skipped)."""
        with self._state.sessions() as session:
            execution = session.get(Execution, active.execution_id)
            advance(execution, EXECUTIONS, event)
            execution.verdict, execution.message, execution.current = verdict, message[:5000], None
            execution.ended_at = _now()
            _close_rows(self._rows(session, active.execution_id), open_event, message[:5000])
            session.commit()
            state = execution.state
        active.snapshot = self._snapshot(active, state, None, None, message)

    # --- waiting -------------------------------------------------------------------------

    def _tick(self, active: _Active, abortable: bool = True, pause: bool = True) -> None:
        """Between waits: renew the lease; raise _Aborted when aborted (or the lease is lost); then pause POLL_S."""
        if self._state.lease.take(active.user_id, active.username, active.purpose) is None:
            active.abort_reason = active.abort_reason or "the bench's lease was lost"
            active.abort.set()
        if abortable and active.abort.is_set():
            raise _Aborted
        if pause:
            time.sleep(POLL_S)

    def _pause(self, active: _Active, row_id: int, step: Step) -> None:
        active.resume.clear()
        self._set_execution(active, row_id, "pause", "pause", step.pause_message or f"paused before {step.name}")
        deadline = time.monotonic() + PAUSE_LIMIT_S
        while not active.resume.is_set():
            if time.monotonic() > deadline:
                active.abort_reason = f"no continue within {PAUSE_LIMIT_S:g} s of the pause"
                active.abort.set()
            self._tick(active)

    def _bench_ready(self, active: _Active) -> None:
        """Wait until the bench is idle or armed, resetting a trip once its unload is done;
        a bench that is not ready after the bound ends the execution (_BenchFault)."""
        deadline = time.monotonic() + BENCH_READY_S
        while True:
            bench = self._state.worker.status.state
            if bench in ("idle", "armed"):
                return
            if bench == "tripped":
                try:
                    worker_call(self._state, "reset")
                except ServiceError:
                    pass  # its unload is still running: try again
            if time.monotonic() > deadline:
                raise _BenchFault(f"the bench was {bench} for {BENCH_READY_S:g} s, not ready for the next step")
            self._tick(active)

    def _bench_idle(self, active: _Active) -> None:
        """Wait until the bench is ready and disarm it if armed (a heavy job is refused on an armed
        bench); a bench not idle after the bound ends the execution (_BenchFault). The worker is
        asked, as the job service asks it: its last heartbeat's state may lag."""
        self._bench_ready(active)
        if worker_status(self._state).state == "armed":
            worker_call(self._state, "disarm")
        deadline = time.monotonic() + BENCH_READY_S
        while (bench := worker_status(self._state).state) != "idle":
            if time.monotonic() > deadline:
                raise _BenchFault(f"the bench was {bench} for {BENCH_READY_S:g} s after its disarm, not idle for a drive iteration")
            self._tick(active)

    def _unload(self) -> None:
        """Controlled unload of whatever the bench is doing (errors ignored: best effort)."""
        if self._state.worker.status.state in ("armed", "running"):
            try:
                worker_call(self._state, "abort")
            except ServiceError:
                pass

    def run_ended(self, run_id: str, state: str) -> None:
        """The recorder has stored run ``run_id`` as ended (its listener; any run, on the recorder's thread)."""
        with self._run_end:
            self._ended[run_id] = state
            while len(self._ended) > KEEP_ENDED_RUNS:
                self._ended.popitem(last=False)
            self._run_end.notify_all()

    def _wait_run(self, active: _Active, run_id: str, duration_s: float) -> Run:
        """The run, once the recorder says it has stored it as ended; aborting it on an abort or overtime."""
        deadline = time.monotonic() + duration_s + RUN_OVERTIME_S
        aborting = False
        while True:
            with self._run_end:
                ended = self._run_end.wait_for(lambda: run_id in self._ended, POLL_S)
            if ended:
                with self._state.sessions() as session:
                    return session.get(Run, run_id)
            if not aborting and (active.abort.is_set() or time.monotonic() > deadline):
                aborting = True
                active.abort_reason = active.abort_reason or f"the run did not end within {duration_s + RUN_OVERTIME_S:g} s"
                active.abort.set()
                self._unload()
                deadline = time.monotonic() + BENCH_READY_S
            elif aborting and time.monotonic() > deadline:
                raise _BenchFault(f"run {run_id} did not end within {BENCH_READY_S:g} s of its abort")
            self._tick(active, abortable=False, pause=False)  # the wait for the run's end was the pause

    # --- a step --------------------------------------------------------------------------

    @staticmethod
    def _profile_id(session, step: Step) -> int | None:
        """The stored profile a step names (a library key looked up), or None for an inline one."""
        if step.profile_key is not None:
            row = library_profile(session, step.profile_key)
            if row is None:
                raise Invalid(["steps", "profile_key"], f"no library profile {step.profile_key!r}")
            return row.id
        return step.profile_id

    def _run_in(self, session, step: Step) -> RunIn:
        settings = {
            "controller": step.controller, "limits": step.limits, "allow_saturation": step.allow_saturation,
            "response_at_hz": list(frequencies_hz(step.criteria)),
        }  # fmt: skip
        profile_id = self._profile_id(session, step)
        if profile_id is not None:
            return RunIn(profile_id=profile_id, drive_id=step.drive_id, **settings)
        return RunIn(profile=step.profile, **settings)

    def _iterate_step(self, active: _Active, row_id: int, step: Step) -> str:
        """A drive iteration of the step's profile as its job, awaited (cancelled on an abort or overtime) and graded."""
        self._bench_idle(active)
        self._set_execution(active, row_id, "next", "start")
        iterate = step.iterate
        with self._state.sessions() as session:
            user = session.get(User, active.user_id)
            try:
                body = DriveIn(profile_id=self._profile_id(session, step), iterations=iterate.max_repeats,
                               target_rms_n=iterate.until_rms_error_n, model_only=iterate.model_only, controller=step.controller)  # fmt: skip
                drive = start_drive(self._state, session, user, body, execution=active.execution_id)
            except ServiceError as exc:
                self._set_row(row_id, "error", message=f"the drive iteration did not start: {exc}")
                return "error"
            drive_id, job_id = drive.id, drive.job_id
            duration_s = ProfileBody.model_validate(load_version(session, drive.profile_id, drive.profile_version)[1].body).duration_s
        self._set_row(row_id, message=f"drive {drive_id}")
        deadline = time.monotonic() + (iterate.max_repeats + 1) * duration_s * ITERATION_SLOWDOWN + ITERATION_OVERTIME_S
        while self._state.jobs.get(job_id).state in LIVE_JOB_STATES:
            if active.abort.is_set() or time.monotonic() > deadline:
                active.abort_reason = active.abort_reason or f"drive {drive_id} did not end in time"
                active.abort.set()
                if self._state.jobs.get(job_id).state in ("queued", "running"):
                    self._state.jobs.cancel(job_id, active.user_id, admin=True)
            self._tick(active, abortable=False)
        with self._state.sessions() as session:
            drive = get_drive(session, drive_id)
            state, final, error = drive.state, drive.final, drive.error
        if active.abort.is_set():
            self._set_row(row_id, "abort", message=f"drive {drive_id}: {active.abort_reason}")
            raise _Aborted
        if state != "done":
            self._set_row(row_id, "error", message=f"drive {drive_id} ended {state}" + (f": {error}" if error else ""))
            return "error"
        measurement = evaluate(Criterion(metric="rms_error_n", upper=iterate.until_rms_error_n), {"rms_error_n": final["rms_error_n"]})
        passed = measurement["passed"]
        kept = final["iterations_kept"]
        self._set_row(
            row_id, "pass" if passed else "fail", measurements=[measurement],
            message=f"drive {drive_id}: rms error {final['initial_rms_error_n']:.4g} -> {final['rms_error_n']:.4g} N in {kept} kept repeat(s)",
        )  # fmt: skip
        return "passed" if passed else "failed"

    def _run_step(self, active: _Active, row_id: int, step: Step) -> str:
        if step.iterate is not None:
            return self._iterate_step(active, row_id, step)
        self._bench_ready(active)
        self._set_execution(active, row_id, "next", "start")
        with self._state.sessions() as session:
            user = session.get(User, active.user_id)
            try:
                run = start_run(self._state, session, user, self._run_in(session, step), execution=active.execution_id)
            except ServiceError as exc:
                self._set_row(row_id, "error", message=f"the run did not start: {exc}")
                return "error"
            run_id = run.id
            duration_s = ProfileBody.model_validate(run.profile_snapshot).duration_s
        self._set_row(row_id, run_id=run_id)
        run = self._wait_run(active, run_id, duration_s)
        if active.abort.is_set():
            self._set_row(row_id, "abort", message=active.abort_reason)
            raise _Aborted
        if run.state != "done":
            self._set_row(row_id, "error", message=_trip_text(run))
            return "error"
        measurements, passed = grade(step.criteria, run.metrics)
        failing = sum(not m["passed"] for m in measurements)
        outcome = "passed" if passed else "failed"
        self._set_row(
            row_id, "pass" if passed else "fail", measurements=measurements,
            message="" if passed else f"{failing} of {len(measurements)} criteria failed",
        )  # fmt: skip
        return outcome
