"""The background-job service: lifecycle, progress, results, failures, cancels, the busy bench."""

from __future__ import annotations

import logging
import threading
import time

import pytest

from loadsim.errors import ConfigError
from loadsim.lifecycle import TransitionError
from loadsim.server.errors import Conflict, Forbidden, NotFound
from loadsim.server.jobs import JOBS, KEEP_FINISHED, JobService


def _wait(service: JobService, job_id: str, states: set[str], timeout_s: float = 10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = service.get(job_id)
        if job.state in states:
            return job
        time.sleep(0.01)
    raise AssertionError(f"job {job_id} is {service.get(job_id).state}, not in {states}")


@pytest.fixture
def service():
    bench = {"state": "idle"}
    jobs = JobService(lambda: bench["state"])
    jobs.bench = bench
    yield jobs
    jobs.shutdown()


def test_a_job_reports_progress_and_ends_done_with_its_result(service):
    gate = threading.Event()

    def work(job):
        job.progress(0.5, "halfway")
        gate.wait(5)
        return {"answer_n": 42.0}

    job = service.submit("test", "a test job", work, owner_id=1, owner="ada")
    running = _wait(service, job.id, {"running"})
    deadline = time.monotonic() + 5
    while running.progress < 0.5 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert (running.progress, running.message) == (0.5, "halfway")
    assert service.live() == [running.describe()]
    gate.set()
    done = _wait(service, job.id, {"done"})
    assert done.result == {"answer_n": 42.0} and done.progress == 1.0 and done.ended_at >= done.started_at
    assert service.live() == []


def test_an_unexpected_exception_fails_the_job_and_is_logged_once_with_its_traceback(service, caplog):
    def work(job):
        raise ZeroDivisionError("division by zero in the fit")

    with caplog.at_level(logging.INFO, logger="loadsim.server.jobs"):
        job = _wait(service, service.submit("test", "fails", work, 1, "ada").id, {"failed"})
    assert job.error == "division by zero in the fit"
    failures = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(failures) == 1 and failures[0].exc_info and failures[0].exc_info[0] is ZeroDivisionError


def test_a_job_the_data_cannot_answer_fails_with_the_reason_and_no_traceback(service, caplog):
    def work(job):
        raise ConfigError("the piston barely moves")

    with caplog.at_level(logging.INFO, logger="loadsim.server.jobs"):
        job = _wait(service, service.submit("test", "no motion", work, 1, "ada").id, {"failed"})
    assert job.error == "the piston barely moves"
    assert [r.exc_info for r in caplog.records if r.levelno >= logging.WARNING] == [None]


def test_a_cancel_stops_a_running_job_at_its_next_progress_report(service):
    started, reports = threading.Event(), []

    def work(job):
        started.set()
        for i in range(500):
            job.progress(i / 500)
            reports.append(i)
            time.sleep(0.01)
        return {}

    job = service.submit("test", "long", work, 1, "ada")
    assert started.wait(5)
    assert service.cancel(job.id, user_id=1).state in ("cancelling", "cancelled")
    assert _wait(service, job.id, {"cancelled"}).ended_at is not None
    assert len(reports) < 500


def test_a_queued_job_cancelled_never_runs():
    service = JobService(lambda: "idle", workers=1)
    gate, ran = threading.Event(), []
    try:
        first = service.submit("test", "blocks the only worker", lambda job: gate.wait(5) and {}, 1, "ada")
        queued = service.submit("test", "waits", lambda job: ran.append(1) or {}, 1, "ada")
        assert service.cancel(queued.id, user_id=1).state == "cancelled"
        gate.set()
        _wait(service, first.id, {"done"})
        time.sleep(0.05)
        assert ran == [] and service.get(queued.id).state == "cancelled"
    finally:
        service.shutdown()


def test_only_the_owner_or_an_admin_cancels_and_an_ended_job_cannot_be(service):
    gate = threading.Event()
    job = service.submit("test", "ada's", lambda j: gate.wait(5) and {}, owner_id=1, owner="ada")
    with pytest.raises(Forbidden, match="ada's"):
        service.cancel(job.id, user_id=2)
    gate.set()
    _wait(service, job.id, {"done"})
    with pytest.raises(Conflict, match="job: cannot cancel while done"):
        service.cancel(job.id, user_id=2, admin=True)
    with pytest.raises(NotFound):
        service.get("nope")


@pytest.mark.parametrize("bench_state", ["armed", "running", "unloading"])
def test_a_heavy_job_is_refused_while_the_bench_is_busy(service, bench_state):
    service.bench["state"] = bench_state
    with pytest.raises(Conflict, match=f"the bench is {bench_state}"):
        service.submit("campaign", "heavy", lambda job: {}, 1, "ada", heavy=True)
    light = service.submit("test", "light", lambda job: {}, 1, "ada")
    assert _wait(service, light.id, {"done"}).heavy is False


def test_the_lifecycle_names_refused_transitions():
    assert JOBS.next("queued", "start") == "running"
    with pytest.raises(TransitionError, match=r"job: cannot start while done"):
        JOBS.next("done", "start")
    with pytest.raises(TransitionError, match=r"\(allowed: cancel, fail, finish\)"):
        JOBS.next("running", "start")
    assert {s for s in JOBS.states if JOBS.final(s)} == {"done", "failed", "cancelled"}


def test_the_service_keeps_a_bounded_history(service):
    ids = [service.submit("test", str(i), lambda job: {}, 1, "ada").id for i in range(KEEP_FINISHED + 30)]
    _wait(service, ids[-1], {"done"})
    service.submit("test", "one more", lambda job: {}, 1, "ada")
    assert len(service.list()) <= KEEP_FINISHED + 2
    assert service.list()[0].title == "one more"
