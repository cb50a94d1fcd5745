"""The API's request context in process (no worker: the lifespan is not run): an unhandled
exception is a 500 naming the request id, logged once with its traceback; a worker's internal
error is a 500 distinct from a refusal; log records carry the request id, as text or JSON."""

from __future__ import annotations

import json
import logging
import sys

import pytest
from fastapi.testclient import TestClient

from loadsim.api.app import create_app
from loadsim.logs import JsonFormatter, PlainFormatter
from loadsim.runtime.channel import WorkerInternalError
from loadsim.server.settings import Settings


@pytest.fixture
def app(tmp_path):
    app = create_app(Settings(data_dir=tmp_path, database_url=f"sqlite:///{tmp_path / 'unused.db'}"))

    @app.get("/boom")
    def boom():
        logging.getLogger("loadsim.test").info("about to fail")
        raise ZeroDivisionError("a bug")

    @app.get("/worker-bug")
    def worker_bug():
        raise WorkerInternalError("internal error in the worker: arm: TypeError: nope")

    return app


def test_an_unhandled_exception_is_a_500_naming_the_request_id_and_logged_once_with_its_traceback(app, caplog):
    caplog.set_level(logging.INFO)
    response = TestClient(app).get("/boom")  # outside `with`: the lifespan (worker, database) is not run
    request_id = response.headers["x-request-id"]
    assert response.status_code == 500 and response.json()["request_id"] == request_id
    assert request_id in response.json()["detail"] and "ZeroDivisionError" not in response.text  # no internals to the client
    assert response.headers["x-frame-options"] == "DENY" and response.headers["x-content-type-options"] == "nosniff"
    assert "frame-ancestors 'none'" in response.headers["content-security-policy"]
    tracebacks = [r for r in caplog.records if r.exc_info]
    assert [(r.name, r.exc_info[0], r.request_id) for r in tracebacks] == [("loadsim.api", ZeroDivisionError, request_id)]
    lines = {r.getMessage(): r.request_id for r in caplog.records if r.name in ("loadsim.test", "loadsim.api")}
    assert lines["about to fail"] == request_id  # the route's own records carry it too
    assert any(m.startswith("GET /boom 500 ") and rid == request_id for m, rid in lines.items())  # the access line


def test_a_worker_internal_error_is_a_500_whose_traceback_stays_in_the_worker_log(app, caplog):
    response = TestClient(app).get("/worker-bug")
    assert response.status_code == 500
    assert response.json() == {
        "detail": "internal error in the worker: arm: TypeError: nope (the worker's log has the details)",
        "request_id": response.headers["x-request-id"],
    }
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR] == [
        "internal error in the worker: arm: TypeError: nope (the worker's log has the traceback)"
    ]
    assert not [r for r in caplog.records if r.exc_info]


def test_the_formatters_put_the_request_id_and_the_traceback_on_the_line():
    try:
        raise ValueError("bad")
    except ValueError:
        record = logging.LogRecord("loadsim.api", logging.ERROR, __file__, 1, "failed %s", ("here",), exc_info=sys.exc_info())
    record.request_id = "abc123"
    body = json.loads(JsonFormatter().format(record))
    assert (body["level"], body["logger"], body["message"], body["request_id"]) == ("error", "loadsim.api", "failed here", "abc123")
    assert body["exception"].startswith("Traceback") and "ValueError: bad" in body["exception"]
    plain = PlainFormatter().format(record)
    assert " ERROR loadsim.api [abc123]: failed here\nTraceback" in plain
