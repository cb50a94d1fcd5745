"""Logging writes in a background thread: a logging call never waits on the terminal or the
disk, and what was queued is written, traceback included, when logging stops."""

from __future__ import annotations

import io
import json
import logging
import sys
import threading

from loadsim.logs import configure_logging, stop_logging


class _StuckTerminal(io.TextIOBase):
    """A stderr whose writes wait until the test lets them through."""

    def __init__(self):
        self.gate = threading.Event()
        self.lines: list[str] = []

    def write(self, text: str) -> int:
        self.gate.wait(10)
        self.lines.append(text)
        return len(text)


def test_a_logging_call_does_not_wait_for_a_stuck_terminal_and_the_line_comes_later(monkeypatch, tmp_path):
    terminal = _StuckTerminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    log_file = tmp_path / "loadsim.log"
    root = logging.getLogger()
    level = root.level
    configure_logging("info", "json", log_file)
    try:
        try:
            raise ZeroDivisionError("division by zero")
        except ZeroDivisionError:
            logging.getLogger("loadsim.test").exception("the %s failed", "division")
        assert terminal.lines == []  # the call returned while the terminal was still stuck
    finally:
        terminal.gate.set()
        stop_logging()
        for handler in [h for h in root.handlers if getattr(h, "loadsim", False)]:
            root.removeHandler(handler)
        root.setLevel(level)
    [line] = [json.loads(text) for text in log_file.read_text().splitlines()]
    assert line["message"] == "the division failed" and line["logger"] == "loadsim.test"
    assert "ZeroDivisionError" in line["exception"]
    assert "the division failed" in "".join(terminal.lines) and "ZeroDivisionError" in "".join(terminal.lines)
