"""A Dask scheduler and workers started apart on loopback (``dask scheduler``, ``dask worker``), for
the tests of campaigns on an existing cluster."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["DASK", "start_dask", "start_scheduler", "stop_dask"]

DASK = Path(sys.executable).with_name("dask")


def start_dask(*args: str, log: Path) -> subprocess.Popen:
    """``dask ARGS`` in a session of its own (so that a kill takes its children too), output to ``log``."""
    return subprocess.Popen([str(DASK), *args], stdout=log.open("wb"), stderr=subprocess.STDOUT, start_new_session=True)


def stop_dask(process: subprocess.Popen) -> None:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)


def start_scheduler(folder: Path, timeout_s: float = 60.0) -> tuple[str, subprocess.Popen]:
    """A scheduler on a free loopback port, once it accepts connections: its address and process."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    log = folder / "scheduler.log"
    scheduler = start_dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard", log=log)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return f"tcp://127.0.0.1:{port}", scheduler
        except OSError:
            if scheduler.poll() is not None or time.monotonic() > deadline:
                stop_dask(scheduler)
                raise AssertionError(f"the Dask scheduler did not start: {log.read_text()}") from None
            time.sleep(0.2)
