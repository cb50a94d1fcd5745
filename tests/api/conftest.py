"""Fixtures of the end-to-end API suite: a real ``loadsim serve`` per database back end.

- ``server`` (session scope, ids ``[sqlite]`` and ``[postgresql]``): one server per back
  end on a fresh data directory and an empty database, with the first admin's password
  read from its output. It is stopped right after the last test that uses it, so it does
  not load the machine while other suites run. PostgreSQL comes from
  ``$LOADSIM_TEST_POSTGRES_URL`` (``source .ci/postgres`` starts one): skipped without it,
  failed without it under CI (see tests/db.py).
- ``fresh_database`` makes further empty databases, for tests that run servers of their own
  (the crash-and-restart test).
- ``admin``: an httpx client with an admin session token; ``make_user(role)`` creates users.

Tests share one bench per back end: each one leaves the lease released and the bench idle
(``settle``), and names its users uniquely.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from tests.api.live import LiveServer, new_user, settle
from tests.db import BACKENDS, scratch_postgres_database

#: Live servers by back end, so the hooks below can stop one after its last test.
_LIVE: dict[str, LiveServer] = {}
_LAST_USER: dict[str, str] = {}  # backend -> node id of the last test using its server


@contextlib.contextmanager
def database_for(backend: str, folder: Path, purpose: str) -> Iterator[str]:
    """An empty database URL on ``backend``: a SQLite file in ``folder`` or a new PostgreSQL database."""
    if backend == "sqlite":
        yield f"sqlite:///{folder / 'loadsim.db'}"
    else:
        with scratch_postgres_database(f"loadsim_api_{purpose}") as url:
            yield url


@dataclass
class Deployment:
    """A running server and what every test needs to talk to it."""

    backend: str
    server: LiveServer
    admin_token: str

    @property
    def base_url(self) -> str:
        return self.server.base_url

    @property
    def data_dir(self) -> Path:
        return self.server.data_dir

    def client(self, token: str | None = None) -> httpx.Client:
        return self.server.client(token)


@contextlib.contextmanager
def deployment(backend: str, folder: Path, purpose: str, registry: dict | None = None, env: dict | None = None) -> Iterator[Deployment]:
    """A started server on a fresh data directory and database (``env``: its LOADSIM_* settings), stopped afterwards."""
    with database_for(backend, folder, purpose) as url:
        live = LiveServer(folder / "data", url, env=env)
        if registry is not None:
            registry[backend] = live
        try:
            live.start()
            print(f"\n[{backend}] loadsim serve ({purpose}) ready in {live.startup_s:.1f} s on {live.base_url}")
            yield Deployment(backend, live, live.admin_token())
        finally:
            live.stop()
            if registry is not None:
                registry.pop(backend, None)


@pytest.fixture(scope="session", params=BACKENDS)
def server(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Deployment]:
    """``loadsim serve`` on loopback over a fresh data directory and database (one per back end)."""
    with deployment(request.param, tmp_path_factory.mktemp(f"api-{request.param}"), "session", _LIVE) as deployed:
        yield deployed


@pytest.fixture(scope="module", params=BACKENDS)
def fuzz_server(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Deployment]:
    """A server of the module's own, for fuzzing: what a fuzzer does there stays there
    (a request that stops the worker, say, must not take the shared bench down).
    Tests using it run after all others (see ``pytest_collection_modifyitems``).
    """
    with deployment(request.param, tmp_path_factory.mktemp(f"fuzz-{request.param}"), "fuzz") as deployed:
        yield deployed


@pytest.fixture
def admin(server: Deployment) -> Iterator[httpx.Client]:
    with server.client(server.admin_token) as http:
        yield http


@pytest.fixture
def make_user(server: Deployment, admin: httpx.Client):
    """``make_user(role)`` -> (username, password, client with that user's session token)."""
    made: list[httpx.Client] = []

    def make(role: str, prefix: str | None = None):
        username, password, token = new_user(server.server, admin, role, prefix)
        http = server.client(token)
        made.append(http)
        return username, password, http

    yield make
    for http in made:
        with contextlib.suppress(httpx.HTTPError):
            http.delete("/bench/lease")  # whoever still holds it lets go
        http.close()


@pytest.fixture
def idle_bench(server: Deployment, admin: httpx.Client) -> Iterator[None]:
    """The bench is idle before the test and is brought back to idle after it."""
    settle(admin)
    yield
    settle(admin)


@pytest.fixture
def lease_holder(idle_bench, make_user) -> Iterator[httpx.Client]:
    """An operator holding the bench's lease on an idle bench (released after the test)."""
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    yield http
    http.delete("/bench/lease")


# --- stop each server after its last test ---------------------------------------------


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    # Fuzzing last, when the shared servers are gone: two benches ticking at once on two
    # cores would only make the heartbeats (and the tests) flakier.
    fuzzing = [item for item in items if "fuzz_server" in getattr(item, "fixturenames", ())]
    if fuzzing:
        items[:] = [item for item in items if "fuzz_server" not in getattr(item, "fixturenames", ())] + fuzzing
    _LAST_USER.clear()
    for item in items:
        callspec = getattr(item, "callspec", None)
        if callspec is not None and "server" in getattr(item, "fixturenames", ()) and "server" in callspec.params:
            _LAST_USER[callspec.params["server"]] = item.nodeid


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item: pytest.Item, nextitem: pytest.Item | None):
    yield
    for backend, nodeid in list(_LAST_USER.items()):
        if item.nodeid == nodeid and backend in _LIVE:
            _LIVE[backend].stop()
