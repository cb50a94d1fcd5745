"""The FastAPI application: start-up (migrations, bootstrap, worker, recorder), routers, console."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
from dataclasses import dataclass, field

import yaml
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DataError
from sqlalchemy.orm import sessionmaker

from loadsim import __version__
from loadsim.api.context import RequestContext
from loadsim.api.gate import Gate
from loadsim.errors import ConfigError
from loadsim.logs import REQUEST_ID
from loadsim.physics.bench import BenchConfig, load_bench
from loadsim.runtime.channel import ChannelError, WorkerInternalError
from loadsim.server import campaigns, drives
from loadsim.server.bootstrap import ensure_admin, ensure_bench, sync_library
from loadsim.server.dask_cluster import ConsoleCluster
from loadsim.server.errors import Conflict, Forbidden, Invalid, NotFound, ServiceError, Throttled, Unauthenticated
from loadsim.server.executor import Executor, interrupt_orphans
from loadsim.server.jobs import JobService
from loadsim.server.lease import Lease
from loadsim.server.recorder import Recorder, import_orphans
from loadsim.server.settings import Settings
from loadsim.server.supervisor import WorkerLink
from loadsim.server.throttle import LoginThrottle
from loadsim.storage.db import make_engine, session_factory

__all__ = ["AppState", "create_app", "API_PREFIX"]

API_PREFIX = "/api/v1"
#: The HTTP status of each domain exception of the services.
_SERVICE_STATUS = {NotFound: 404, Conflict: 409, Forbidden: 403, Unauthenticated: 401, Throttled: 429}
log = logging.getLogger("loadsim.server")


@dataclass
class AppState:
    """What every request may need: settings, database, bench, worker, lease, the plan executor."""

    settings: Settings
    sessions: sessionmaker
    bench: BenchConfig
    bench_id: int
    config_version_id: int
    worker: WorkerLink
    recorder: Recorder
    lease: Lease
    jobs: JobService
    dask: ConsoleCluster = field(init=False)  # campaigns' and tolerance checks' Dask cluster
    executor: Executor = field(init=False)
    login_throttle: LoginThrottle = field(init=False)
    bench_json: dict = field(init=False)  # the bench's configuration as JSON, made once: it holds for the process's life

    def __post_init__(self):
        self.bench_json = self.bench.model_dump(mode="json")
        self.dask = ConsoleCluster(self.settings)
        self.executor = Executor(self)
        self.recorder.on_run_end(self.executor.run_ended)
        self.login_throttle = LoginThrottle(self.settings.login_failures, self.settings.login_window_s)


def _start(settings: Settings) -> AppState:
    """Bootstrap the (migrated) database, start the worker and the recorder."""
    engine = make_engine(settings.database_url)
    sessions = session_factory(engine)
    with sessions() as session:
        bench, bench_id, version_id = ensure_bench(session, load_bench(settings.bench), explicit=settings.bench is not None)
        sync_library(session)
        password = ensure_admin(session)
        session.commit()
    if password:  # on stdout only: a password has no place in a log file
        print(f"loadsim: first start: created user 'admin' with password {password} (shown once; change it)", flush=True)
        log.warning("first start: created user 'admin'; its password is printed on standard output, once")
    interrupted = import_orphans(sessions, settings.journal_dir)
    if interrupted:
        log.warning("imported the journals of %d interrupted run(s)", len(interrupted))
    executions = interrupt_orphans(sessions)
    if executions:
        log.warning("marked %d execution(s) the last server left unfinished as interrupted", len(executions))
    orphans = campaigns.interrupt_orphans(sessions)
    if orphans:
        log.warning("marked %d campaign(s) the last server left unfinished as interrupted", len(orphans))
    drives_left = drives.interrupt_orphans(sessions)
    if drives_left:
        log.warning("marked %d drive iteration(s) the last server left unfinished as interrupted", len(drives_left))
    bench_file = settings.data_dir / "bench-active.yaml"
    bench_file.write_text(yaml.safe_dump(bench.model_dump(mode="json"), sort_keys=False))
    ring = f"loadsim-{os.getpid()}"
    worker = WorkerLink(
        bench_file, settings.io, settings.worker_socket, settings.journal_dir, ring, settings.heartbeat_s, settings.realtime,
        settings.log_level, settings.log_format,
    )  # fmt: skip
    recorder = Recorder(
        sessions, ring, settings.journal_dir, lambda: worker.status, lambda: worker.alive, lambda: worker.generation, worker.exit_cause
    )
    recorder.start()
    lease = Lease(settings.lease_s, in_use=worker.in_use, on_end=lambda _holder: worker.disarm_if_armed())
    lease.watch(worker.stopped)
    jobs = JobService(lambda: _bench_state(worker))
    return AppState(settings, sessions, bench, bench_id, version_id, worker, recorder, lease, jobs)


def _bench_state(worker: WorkerLink) -> str:
    """The bench's state asked of the worker (a run just started is already running), or the last
    one it reported when it does not answer."""
    try:
        return worker.request_status().state
    except ChannelError:
        return worker.status.state


def config_problems(message: str) -> list[dict]:
    """A ConfigError's 422 detail: one problem per ``dotted.key: reason`` it joins with "; " (as
    :func:`loadsim.errors.describe_validation_error` does), each with ``loc`` naming its key; any
    other message is one problem, at its leading key if it has one."""

    def loc(text: str) -> list | None:
        key, sep, _ = text.partition(": ")
        return ["body", *key.split(".")] if sep and key and " " not in key else None

    parts = message.split("; ")
    if len(parts) > 1 and all(loc(part) for part in parts):
        return [{"loc": loc(part), "msg": part, "type": "value_error"} for part in parts]
    return [{"loc": loc(message) or ["body"], "msg": message, "type": "value_error"}]


def create_app(settings: Settings) -> FastAPI:
    """The console's application on a migrated database; the worker starts with it and stops with it."""

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        state = await asyncio.to_thread(_start, settings)
        app.state.loadsim = state
        from loadsim.api.stream import FrameHub

        hub = FrameHub(state)
        app.state.hub = hub
        task = asyncio.create_task(hub.run())
        try:
            yield
        finally:
            await asyncio.to_thread(state.executor.shutdown)  # its run unloads while the recorder still records
            await asyncio.to_thread(state.jobs.shutdown)
            await asyncio.to_thread(state.dask.close)  # after the jobs that used it
            task.cancel()
            state.recorder.close()
            await asyncio.to_thread(state.worker.close)

    app = FastAPI(
        title="loadsim", version=__version__, lifespan=lifespan, description="Operator console for electro-hydraulic load simulators"
    )

    @app.exception_handler(ConfigError)
    async def config_error(_request: Request, exc: ConfigError):
        return JSONResponse(status_code=422, content={"detail": config_problems(str(exc))})

    @app.exception_handler(ServiceError)
    async def service_error(_request: Request, exc: ServiceError):
        if isinstance(exc, Invalid):
            return JSONResponse(status_code=422, content={"detail": exc.detail()})
        headers = {"WWW-Authenticate": "Bearer"} if isinstance(exc, Unauthenticated) else None
        return JSONResponse(status_code=_SERVICE_STATUS[type(exc)], content={"detail": str(exc)}, headers=headers)

    @app.exception_handler(DataError)
    async def data_error(_request: Request, _exc: DataError):
        message = "a value the database cannot store (e.g. a NUL character or an over-long text)"
        return JSONResponse(status_code=422, content={"detail": [{"loc": ["body"], "msg": message, "type": "value_error"}]})

    @app.exception_handler(RequestValidationError)
    async def validation_error(_request: Request, exc: RequestValidationError):
        errors = [{"loc": list(e["loc"]), "msg": e["msg"], "type": e["type"]} for e in exc.errors()]
        return JSONResponse(status_code=422, content={"detail": errors})

    @app.exception_handler(WorkerInternalError)
    async def worker_internal_error(_request: Request, exc: WorkerInternalError):
        log.error("%s (the worker's log has the traceback)", exc)  # logged there, once, with its traceback
        return JSONResponse(
            status_code=500, content={"detail": f"{exc} (the worker's log has the details)", "request_id": REQUEST_ID.get()}
        )

    app.add_middleware(Gate, prefix=API_PREFIX, cors_origins=settings.cors_origins)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware, allow_origins=settings.cors_origins, allow_credentials=True, allow_methods=["*"], allow_headers=["*"]
        )
    app.add_middleware(RequestContext)  # outermost: every response has its request id and security headers

    from loadsim.api.routes import router

    app.include_router(router, prefix=API_PREFIX)
    from loadsim.api.console import mount_console

    mount_console(app)
    return app
