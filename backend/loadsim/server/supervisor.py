"""The API's link to its worker: starts the worker process, supervises it with heartbeats,
forwards commands, and starts a new worker when one exits.

The heartbeats come from a small process of their own (:mod:`loadsim.runtime.heartbeat`),
which this link's thread keeps alive by writing to its pipe every period: a request that
holds this process's GIL for a while therefore cannot make the worker trip lost_supervisor,
while a dead or hung API still does (the pipe closes, or stays silent beyond its stall bound).

If the API dies, the worker's heartbeat interlock unloads the bench and the worker exits. If
the worker exits while the API lives (a crash, or a heartbeat gap on a starved host that made
it unload and leave), the API marks its run failed (see :mod:`loadsim.server.recorder`) and
starts a new worker, idle with the valve closed, after a growing pause; ``generation``
counts the workers, so readers of the trace ring know to attach to the new one's.
"""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from pydantic import ValidationError

from loadsim.runtime.channel import ChannelError, WorkerClient, WorkerInternalError
from loadsim.runtime.status import WorkerStatus

__all__ = ["WorkerLink", "WorkerGone", "RESTART_DELAYS_S", "exit_cause"]

log = logging.getLogger("loadsim.supervisor")

#: Pauses before successive attempts to start a new worker (the last one repeats).
RESTART_DELAYS_S = (1.0, 2.0, 5.0, 10.0)
_START_TIMEOUT_S = 120.0


class WorkerGone(ChannelError):
    """The worker process is not running."""


def exit_cause(returncode: int) -> dict:
    """A run's trip cause when its worker exited: the exit code, or the signal that ended it."""
    if returncode < 0:
        name = signal.Signals(-returncode).name if -returncode in signal.valid_signals() else f"signal {-returncode}"
        return {"cause": "worker_exited", "message": f"the worker process was killed by {name}", "signal": name, "exit_code": returncode}
    return {"cause": "worker_exited", "message": f"the worker process exited with code {returncode}", "exit_code": returncode}


class WorkerLink:
    """A supervised worker process and a thread-safe channel to it."""

    def __init__(
        self, bench_file: Path, io: str, socket_path: Path, journal_dir: Path, ring_name: str, heartbeat_s: float, realtime: bool,
        log_level: str = "info", log_format: str = "plain",
    ):  # fmt: skip
        self.socket_path = socket_path
        self.ring_name = ring_name
        self.log_path = socket_path.with_name("worker.log")
        self.generation = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.status = WorkerStatus.offline()  # the latest, validated once on receipt
        self._args = [
            sys.executable, "-m", "loadsim.cli.main", "worker",
            "--bench", str(bench_file), "--io", io, "--socket", str(socket_path),
            "--journal-dir", str(journal_dir), "--ring", ring_name, "--exit-when-orphaned",
            "--log-level", log_level, "--log-format", log_format,
        ]  # fmt: skip
        if not realtime:
            self._args.append("--no-realtime")
        self._client: WorkerClient | None = None
        self.last_exit: dict | None = None  # how the previous worker ended
        self._spawn()
        self._beats_args = [sys.executable, "-m", "loadsim.runtime.heartbeat", "--socket", str(socket_path), "--period-s", str(heartbeat_s)]
        self._beats = self._start_beats()
        self._thread = threading.Thread(target=self._heartbeat, args=(heartbeat_s,), name="worker-heartbeat", daemon=True)
        self._thread.start()

    def _start_beats(self) -> subprocess.Popen:
        with self.log_path.open("ab") as log:
            return subprocess.Popen(self._beats_args, stdin=subprocess.PIPE, stdout=log, stderr=subprocess.STDOUT)

    def _spawn(self) -> None:
        """Start a worker and connect to it as its supervisor."""
        self.socket_path.unlink(missing_ok=True)
        with self.log_path.open("ab") as output:  # the worker's output; never a pipe nobody reads
            process = subprocess.Popen(self._args, stdout=output, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + _START_TIMEOUT_S
        while not self.socket_path.exists():
            if process.poll() is not None or time.monotonic() > deadline:
                process.kill()
                process.wait()
                tail = self.log_path.read_text(errors="replace").strip()[-500:]
                raise WorkerGone(f"the worker did not start: {tail}")
            time.sleep(0.05)
        client = WorkerClient(self.socket_path)
        hello = client.request("hello", supervisor=True)
        status = WorkerStatus.model_validate(client.request("status"))
        with self._lock:
            previous, self._client, self.process = self._client, client, process
            self.hello, self.status = hello, status
            self.generation += 1
        if previous is not None:
            previous.close()
        log.info("worker %d started (pid %d, log %s)", self.generation, process.pid, self.log_path)

    @property
    def stopped(self) -> threading.Event:
        """Set once :meth:`close` has begun."""
        return self._stop

    @property
    def alive(self) -> bool:
        return self.process.poll() is None

    def request(self, command: str, **args) -> dict:
        if not self.alive:
            raise WorkerGone("the worker process has stopped")
        with self._lock:
            return self._client.request(command, **args)

    def request_status(self) -> WorkerStatus:
        """The worker's status now (not the last heartbeat's)."""
        return WorkerStatus.model_validate(self.request("status"))

    def exit_cause(self) -> dict | None:
        """Why the worker a run ran on is gone: the present one's exit, or the previous one's."""
        code = self.process.poll()
        return exit_cause(code) if code is not None else self.last_exit

    def in_use(self) -> str | None:
        """What the bench is doing that holds its lease (a run, or an unload), from the last status."""
        status = self.status
        if status.run is not None:
            return f"run {status.run.run_id}"
        if status.state in ("running", "unloading"):
            return f"the bench's {status.state}"
        return None

    def disarm_if_armed(self) -> None:
        """Close the valve of an armed bench (its lease has ended); a refusal is logged."""
        try:
            if self.request_status().state == "armed":
                self.request("disarm")
                log.warning("the bench's lease ended while armed: disarmed")
        except ChannelError as exc:
            log.error("could not disarm the bench: %s", exc)

    def _keep_beating(self) -> None:
        """Tell the heartbeat process the API is alive; start a new one if it has gone."""
        try:
            self._beats.stdin.write(b".")
            self._beats.stdin.flush()
        except OSError:
            self._beats.wait()
            log.warning("the heartbeat process exited (code %s); starting a new one", self._beats.returncode)
            self._beats = self._start_beats()

    def _heartbeat(self, period_s: float) -> None:
        failures = 0
        while not self._stop.wait(period_s):
            self._keep_beating()
            try:
                self.status = self.request_status()
            except WorkerInternalError as exc:
                log.error("heartbeat: %s (the worker's log has the traceback)", exc)
            except ValidationError as exc:  # a bug: worker and server share the model
                log.error("heartbeat: the worker's status does not match WorkerStatus: %s", exc)
            except ChannelError:
                self.status = WorkerStatus.offline("worker not answering")
                if not self.alive:
                    failures = self._replace(failures)

    def _replace(self, failures: int) -> int:
        """Start a new worker after the pause due; the count of failed attempts so far is returned."""
        delay_s = RESTART_DELAYS_S[min(failures, len(RESTART_DELAYS_S) - 1)]
        self.last_exit = exit_cause(self.process.returncode)
        log.warning("the worker exited (code %s); starting a new one in %g s (log: %s)", self.process.returncode, delay_s, self.log_path)
        if self._stop.wait(delay_s):
            return failures
        try:
            self._spawn()
        except (ChannelError, OSError) as exc:
            log.error("the new worker did not start: %s", exc)
            return failures + 1
        log.warning("worker %d ready", self.generation)
        return 0

    def close(self, timeout_s: float = 30.0) -> None:
        """Stop the worker: a run in progress is aborted and unloaded before it exits."""
        self._stop.set()
        self._thread.join(timeout=timeout_s)
        if self.alive:
            self.process.terminate()
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
        self._client.close()
        self._beats.stdin.close()  # the end of its pipe: it exits
        self._beats.wait(timeout=timeout_s)
