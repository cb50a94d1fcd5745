"""A real ``loadsim serve`` on loopback for the API tests, and small clients for it.

:class:`LiveServer` starts the server as a subprocess (uvicorn, its worker and recorder, as
in production), waits for it, reads the first admin's password from its output, and stops
it (SIGTERM, then SIGKILL) or kills it (SIGKILL of the server process alone: its worker is
left to notice the silence, as after a crash). Every wait here is bounded.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
import warnings
from pathlib import Path

import httpx
from sqlalchemy import select

from loadsim.storage.db import make_engine, session_factory
from loadsim.storage.models import AuditEntry

__all__ = [
    "API",
    "CHIRP_5S",
    "PROFILE_10S",
    "LiveServer",
    "audit_entries",
    "bearer",
    "client",
    "first_admin_login",
    "free_port",
    "login",
    "new_user",
    "process_gone",
    "settle",
    "short_profile",
    "unique",
    "wait_bench_state",
    "wait_run_final",
    "wait_until",
]

API = "/api/v1"
READY_TIMEOUT_S = 300.0
STOP_TIMEOUT_S = 30.0
WORKER_EXIT_TIMEOUT_S = 30.0
ADMIN_LINE = re.compile(r"created user 'admin' with password (\S+)")
OPEN_RUN_STATES = ("pending", "running")

#: The issue's scripted profile: a 10 s, 2 kN, 2 Hz sine with 1 s fades (feasible).
PROFILE_10S = {
    "name": "api test 2 kN 2 Hz",
    "fade_in_s": 1,
    "fade_out_s": 1,
    "reference": [{"type": "sine", "duration_s": 10, "amplitude": 2000, "freq_hz": 2}],
}


#: A 5 s, 1 kN chirp from 1 to 15 Hz (feasible): long enough for a frequency response (4 s at least).
CHIRP_5S = {
    "name": "api test chirp 1 to 15 Hz",
    "fade_in_s": 0.25,
    "fade_out_s": 0.25,
    "reference": [{"type": "chirp", "duration_s": 5, "amplitude": 1000, "start_hz": 1, "end_hz": 15, "sweep": "linear"}],
}


def short_profile(duration_s: float = 2.0, amplitude: float = 1000.0, name: str | None = None) -> dict:
    """A small feasible sine, for tests that only need a run to exist or to be running."""
    fade = min(0.2, duration_s / 4)
    return {
        "name": name or f"api test {duration_s:g} s",
        "fade_in_s": fade,
        "fade_out_s": fade,
        "reference": [{"type": "sine", "duration_s": duration_s, "amplitude": amplitude, "freq_hz": 2}],
    }


def unique(prefix: str) -> str:
    return f"{prefix}_{uuid.uuid4().hex[:8]}"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def process_gone(pid: int) -> bool:
    """The process has exited (gone, or a zombie nobody reaped yet)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return True
    return stat.rsplit(")", 1)[1].split()[0] in ("Z", "X")


def wait_until(predicate, timeout_s: float, interval_s: float = 0.05, what: str = "condition"):
    """Poll ``predicate`` until it returns something truthy (returned); AssertionError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(interval_s)


class LiveServer:
    """One ``loadsim serve`` subprocess on a free loopback port."""

    def __init__(
        self, data_dir: Path, database_url: str, admin_password: str | None = None, log_path: Path | None = None, env: dict | None = None
    ):
        self.data_dir = Path(data_dir)
        self.env = dict(env or {})  # LOADSIM_* settings for this server
        self.database_url = database_url
        self.admin_password = admin_password
        self.log_path = log_path or self.data_dir.parent / f"{self.data_dir.name}-server.log"
        self.process: subprocess.Popen | None = None
        self.port: int | None = None
        self.lines: list[str] = []
        self.startup_s: float | None = None
        self._reader: threading.Thread | None = None
        self._worker_pids: list[int] = []
        self.workers_left_at_exit: list[int] | None = None

    # --- life cycle -----------------------------------------------------------------

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def ws_url(self) -> str:
        return f"ws://127.0.0.1:{self.port}{API}/stream"

    @property
    def output(self) -> str:
        return "".join(self.lines)

    @property
    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def start(self) -> LiveServer:
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        command = [
            sys.executable, "-m", "loadsim.cli.main", "serve",
            "--port", str(self.port),
            "--data-dir", str(self.data_dir),
            "--database-url", self.database_url,
            "--no-realtime",
        ]  # fmt: skip
        started = time.monotonic()
        self.lines = []
        self.process = subprocess.Popen(
            command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **self.env},
        )  # fmt: skip
        self._reader = threading.Thread(target=self._read_output, name=f"server-{self.port}-output", daemon=True)
        self._reader.start()
        try:
            self._wait_ready(started)
        except BaseException:
            self.stop()
            raise
        self.startup_s = time.monotonic() - started
        self._worker_pids = self.worker_pids()
        return self

    def _read_output(self) -> None:
        assert self.process is not None and self.process.stdout is not None
        with open(self.log_path, "a", encoding="utf-8") as log:
            for line in self.process.stdout:
                self.lines.append(line)
                log.write(line)
                log.flush()

    def _wait_ready(self, started: float) -> None:
        deadline = started + READY_TIMEOUT_S
        with httpx.Client(timeout=2.0) as http:
            while True:
                if self.process.poll() is not None:
                    self._reader.join(timeout=5)
                    raise RuntimeError(f"loadsim serve exited with {self.process.returncode}:\n{self.output[-4000:]}")
                try:
                    if http.get(f"{self.base_url}/docs").status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline:
                    raise RuntimeError(f"loadsim serve not ready after {READY_TIMEOUT_S:g} s:\n{self.output[-4000:]}")
                time.sleep(0.2)
        # The worker compiles its tick before it reports ready (minutes on a cold cache, as in a
        # fresh CI): tests begin once it has, not while their first command would wait for it.
        worker_log = self.data_dir / "worker.log"
        wait_until(
            lambda: worker_log.exists() and "worker ready" in worker_log.read_text(errors="replace"),
            max(deadline - time.monotonic(), 10.0),
            interval_s=0.2,
            what="the worker to be ready",
        )
        if self.admin_password is None:
            # Printed during start-up, before uvicorn serves: give the reader thread a moment.
            match = wait_until(lambda: ADMIN_LINE.search(self.output), 10.0, what="the first admin's password line")
            self.admin_password = match.group(1)

    def worker_pids(self) -> list[int]:
        """Live worker processes of this data directory (found by their socket argument)."""
        socket_arg = str(self.data_dir / "worker.sock").encode()
        found = []
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                argv = (entry / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"worker" in argv and socket_arg in argv and not process_gone(int(entry.name)):
                found.append(int(entry.name))
        return found

    def wait_worker_exit(self, timeout_s: float = WORKER_EXIT_TIMEOUT_S) -> float:
        """Seconds until this server's worker exited by itself (AssertionError if it does not)."""
        started = time.monotonic()
        pids = set(self._worker_pids) | set(self.worker_pids())
        wait_until(lambda: all(process_gone(pid) for pid in pids), timeout_s, what=f"worker {sorted(pids)} to exit")
        return time.monotonic() - started

    def kill(self) -> None:
        """SIGKILL the server process only (not its group): its worker must notice by itself."""
        assert self.process is not None
        self._worker_pids = self._worker_pids or self.worker_pids()
        os.kill(self.process.pid, signal.SIGKILL)
        self.process.wait(timeout=10)
        if self._reader is not None:
            self._reader.join(timeout=5)

    def stop(self) -> None:
        """SIGTERM, wait up to 30 s, then SIGKILL; then make sure the worker is gone too."""
        if self.process is None:
            return
        pids = set(self._worker_pids) | set(self.worker_pids())
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=10)
            # A graceful shutdown stops the worker before the server exits.
            self.workers_left_at_exit = sorted(pid for pid in pids if not process_gone(pid))
        deadline = time.monotonic() + WORKER_EXIT_TIMEOUT_S
        while time.monotonic() < deadline and not all(process_gone(pid) for pid in pids):
            time.sleep(0.1)
        for pid in pids:  # a worker that outlived its server by 30 s: ours, so ended by its id
            if not process_gone(pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        if self._reader is not None:
            self._reader.join(timeout=5)

    # --- clients --------------------------------------------------------------------

    def client(self, token: str | None = None, **kwargs) -> httpx.Client:
        return client(self.base_url, token, **kwargs)

    def admin_token(self) -> str:
        """A session token of ``admin``; on the first login, the generated password is changed first
        (the server asks for that) and the new one kept in ``admin_password``."""
        assert self.admin_password, "no admin password known for this server"
        token, self.admin_password = first_admin_login(self.base_url, self.admin_password)
        return token


def bearer(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


def client(base_url: str, token: str | None = None, timeout: float = 60.0, **kwargs) -> httpx.Client:
    """An httpx client on the API prefix, with a bearer token if given and no cookie jar."""
    headers = bearer(token) if token else {}
    http = httpx.Client(base_url=f"{base_url}{API}", headers=headers, timeout=timeout, **kwargs)
    # A session cookie from a login must never stand in for the token: keep no cookies.
    http.event_hooks["response"].append(lambda _response: http.cookies.clear())
    return http


def login(base_url: str, username: str, password: str) -> str:
    """A session token from the OAuth2 password form (on a throw-away client)."""
    with httpx.Client(base_url=f"{base_url}{API}", timeout=30) as http:
        response = http.post("/auth/token", data={"username": username, "password": password})
    assert response.status_code == 200, f"login {username}: {response.status_code} {response.text}"
    return response.json()["access_token"]


def first_admin_login(base_url: str, password: str) -> tuple[str, str]:
    """Log in as ``admin``: (session token, password now in force), changing a password that must be changed."""
    token = login(base_url, "admin", password)
    with client(base_url, token) as http:
        if http.get("/auth/me").json()["must_change_password"]:
            changed = f"first-{uuid.uuid4().hex}"
            answer = http.post("/auth/password", json={"current_password": password, "new_password": changed})
            assert answer.status_code == 204, f"changing the first admin's password: {answer.status_code} {answer.text}"
            password = changed
    return token, password


def new_user(server: LiveServer, admin: httpx.Client, role: str, prefix: str | None = None) -> tuple[str, str, str]:
    """Create a user with POST /users (as admin) and log in: (username, password, token)."""
    username, password = unique(prefix or role), f"pw-{uuid.uuid4().hex}"
    response = admin.post("/users", json={"username": username, "password": password, "role": role})
    assert response.status_code == 201, response.text
    assert response.json()["role"] == role
    return username, password, login(server.base_url, username, password)


def wait_run_final(http: httpx.Client, run_id: str, timeout_s: float = 90.0) -> dict:
    """GET /runs/{id} until its state is final (not pending or running)."""

    def final():
        body = http.get(f"/runs/{run_id}").json()
        return body if body["state"] not in OPEN_RUN_STATES else None

    return wait_until(final, timeout_s, interval_s=0.2, what=f"run {run_id} to end")


def wait_bench_state(http: httpx.Client, states, timeout_s: float = 60.0) -> dict:
    states = (states,) if isinstance(states, str) else tuple(states)

    def reached():
        body = http.get("/bench").json()
        return body if body["state"] in states else None

    return wait_until(reached, timeout_s, interval_s=0.05, what=f"the bench to be {'/'.join(states)}")


def settle(admin: httpx.Client, timeout_s: float = 60.0) -> dict:
    """Bring the shared bench back to idle between tests: wait out a run's unload, clear a trip.

    Clearing a trip needs the lease; it is taken and released as admin when it is free.
    """
    bench = wait_bench_state(admin, ("idle", "tripped", "armed"), timeout_s)
    if bench["state"] == "tripped":
        warnings.warn(f"the bench was left tripped ({bench.get('trip')}); reset", stacklevel=2)
        if admin.post("/bench/lease").status_code == 200:
            try:
                wait_until(lambda: admin.post("/bench/reset").status_code == 200, timeout_s, interval_s=0.2, what="bench reset")
            finally:
                admin.delete("/bench/lease")
        bench = wait_bench_state(admin, "idle", timeout_s)
    return bench


def audit_entries(server: LiveServer, action: str, target: str) -> list[AuditEntry]:
    """The server's audit entries of ``action`` on ``target``, oldest first, read from its database."""
    engine = make_engine(server.database_url)
    try:
        with session_factory(engine)() as session:
            query = select(AuditEntry).where(AuditEntry.action == action, AuditEntry.target == target).order_by(AuditEntry.id)
            return list(session.scalars(query))
    finally:
        engine.dispose()
