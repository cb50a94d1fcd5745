"""Logging of the server and the worker: the ``loadsim`` logger tree to stderr and, for the
server, to a rotating ``loadsim.log``; as text or as one JSON object per line; every record
made while a request is handled carries that request's id.

A logging call only puts the record on a queue: a background thread formats and writes it, so
neither the server's event loop nor the worker's tick waits on a terminal or a disk."""

from __future__ import annotations

import atexit
import contextvars
import copy
import json
import logging
import logging.handlers
import queue
import sys
from datetime import UTC, datetime
from pathlib import Path

__all__ = [
    "REQUEST_ID",
    "LOG_FORMATS",
    "LOG_MAX_BYTES",
    "LOG_BACKUPS",
    "configure_logging",
    "stop_logging",
    "PlainFormatter",
    "JsonFormatter",
]

#: The id of the request being handled ("" outside requests); set by the API's middleware.
REQUEST_ID: contextvars.ContextVar[str] = contextvars.ContextVar("request_id", default="")
LOG_FORMATS = ("plain", "json")
#: Rotation of the log file: this size, this many old files kept.
LOG_MAX_BYTES = 5 * 1024 * 1024
LOG_BACKUPS = 3


def _with_request_id(factory):
    def make(*args, **kwargs) -> logging.LogRecord:
        record = factory(*args, **kwargs)
        record.request_id = REQUEST_ID.get()
        return record

    make.loadsim = True
    return make


if not getattr(logging.getLogRecordFactory(), "loadsim", False):  # every record, from any logger, carries ``request_id``
    logging.setLogRecordFactory(_with_request_id(logging.getLogRecordFactory()))


class PlainFormatter(logging.Formatter):
    """``2024-05-01 12:00:00,123 INFO loadsim.api [request id]: message``, then any traceback."""

    def __init__(self):
        super().__init__("%(asctime)s %(levelname)s %(name)s%(request)s: %(message)s")

    def format(self, record: logging.LogRecord) -> str:
        record.request = f" [{record.request_id}]" if getattr(record, "request_id", "") else ""
        return super().format(record)


class JsonFormatter(logging.Formatter):
    """One JSON object per line: ``time`` (UTC, ISO 8601), ``level``, ``logger``, ``message``,
    ``request_id`` when there is one, ``exception`` (the traceback) when there is one."""

    def format(self, record: logging.LogRecord) -> str:
        body = {
            "time": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        if getattr(record, "request_id", ""):
            body["request_id"] = record.request_id
        if record.exc_info:
            body["exception"] = self.formatException(record.exc_info)
        elif record.exc_text:
            body["exception"] = record.exc_text
        return json.dumps(body, default=str)


class _Enqueue(logging.handlers.QueueHandler):
    """Puts a record on the queue with its message and traceback made text, its format left to
    the writing handlers (the stock handler would format it first, and JSON lines lose their
    ``exception`` field)."""

    def prepare(self, record: logging.LogRecord) -> logging.LogRecord:
        record = copy.copy(record)
        record.msg, record.args = record.getMessage(), None
        if record.exc_info:
            record.exc_text = record.exc_text or logging.Formatter().formatException(record.exc_info)
            record.exc_info = None
        return record


_listener: logging.handlers.QueueListener | None = None


def stop_logging() -> None:
    """Write what is still queued and stop the writing thread."""
    global _listener
    if _listener is not None:
        _listener.stop()
        for handler in _listener.handlers:
            handler.close()
        _listener = None


atexit.register(stop_logging)


def configure_logging(level: str = "info", log_format: str = "plain", log_file: Path | None = None) -> None:
    """Send every record at ``level`` or above to stderr and, if given, to ``log_file`` (rotated).

    The queue's handler sits on the root logger, so uvicorn's records go the same way; calling
    this again replaces the handlers it installed before.
    """
    global _listener
    formatter = JsonFormatter() if log_format == "json" else PlainFormatter()
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_file is not None:
        handlers.append(logging.handlers.RotatingFileHandler(log_file, maxBytes=LOG_MAX_BYTES, backupCount=LOG_BACKUPS, encoding="utf-8"))
    for handler in handlers:
        handler.setFormatter(formatter)
    root = logging.getLogger()
    for old in [h for h in root.handlers if getattr(h, "loadsim", False)]:
        root.removeHandler(old)
    stop_logging()
    records: queue.SimpleQueue = queue.SimpleQueue()
    enqueue = _Enqueue(records)
    enqueue.loadsim = True
    root.addHandler(enqueue)
    _listener = logging.handlers.QueueListener(records, *handlers, respect_handler_level=True)
    _listener.start()
    root.setLevel(level.upper())
    logging.getLogger("alembic.runtime.plugins").setLevel(max(root.level, logging.WARNING))  # one line per plugin at start-up
