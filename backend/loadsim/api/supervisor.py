"""The API's link to its worker: starts the worker process, supervises it with heartbeats,
and forwards commands. If the API dies, the worker's heartbeat interlock unloads the bench
and the worker exits; if the worker dies, the API notices and marks the run failed."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

from loadsim.runtime.channel import ChannelError, WorkerClient

__all__ = ["WorkerLink", "WorkerGone"]


class WorkerGone(ChannelError):
    """The worker process is not running."""


class WorkerLink:
    """A supervised worker process and a thread-safe channel to it."""

    def __init__(self, bench_file: Path, io: str, socket_path: Path, journal_dir: Path, ring_name: str, heartbeat_s: float, realtime: bool):
        self.socket_path = socket_path
        self.ring_name = ring_name
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.status: dict = {"state": "offline"}
        args = [
            sys.executable, "-m", "loadsim.cli.main", "worker",
            "--bench", str(bench_file), "--io", io, "--socket", str(socket_path),
            "--journal-dir", str(journal_dir), "--ring", ring_name, "--exit-when-orphaned",
        ]
        if not realtime:
            args.append("--no-realtime")
        socket_path.unlink(missing_ok=True)
        self.process = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + 120
        while not socket_path.exists():
            if self.process.poll() is not None or time.monotonic() > deadline:
                output = self.process.stdout.read() if self.process.stdout else ""
                raise WorkerGone(f"the worker did not start: {output.strip()[-500:]}")
            time.sleep(0.05)
        self._client = WorkerClient(socket_path)
        self.hello = self._client.request("hello", supervisor=True)
        self.status = self._client.request("status")
        self._thread = threading.Thread(target=self._heartbeat, args=(heartbeat_s,), name="worker-heartbeat", daemon=True)
        self._thread.start()

    @property
    def alive(self) -> bool:
        return self.process.poll() is None

    def request(self, command: str, **args) -> dict:
        if not self.alive:
            raise WorkerGone("the worker process has stopped")
        with self._lock:
            return self._client.request(command, **args)

    def _heartbeat(self, period_s: float) -> None:
        while not self._stop.wait(period_s):
            try:
                self.request("heartbeat")
                self.status = self.request("status")
            except ChannelError:
                self.status = {"state": "offline", "error": "worker not answering"}
                if not self.alive:
                    return

    def close(self, timeout_s: float = 30.0) -> None:
        """Stop the worker: a run in progress is aborted and unloaded before it exits."""
        self._stop.set()
        if self.alive:
            self.process.terminate()
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
        self._client.close()
