"""The FastAPI application: start-up (migrations, bootstrap, worker, recorder), routers, console."""

from __future__ import annotations

import asyncio
import contextlib
import os
from dataclasses import dataclass, field

import yaml
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DataError
from sqlalchemy.orm import sessionmaker

from loadsim import __version__
from loadsim.api.bootstrap import ensure_admin, ensure_bench, sync_library
from loadsim.api.executor import Executor, interrupt_orphans
from loadsim.api.lease import Lease
from loadsim.api.recorder import Recorder, import_orphans
from loadsim.api.settings import Settings
from loadsim.api.supervisor import WorkerLink
from loadsim.api.throttle import LoginThrottle
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig, load_bench
from loadsim.server.errors import Conflict, Forbidden, NotFound, ServiceError
from loadsim.server.jobs import JobService
from loadsim.storage.db import make_engine, session_factory, upgrade_to_head

__all__ = ["AppState", "create_app", "API_PREFIX"]

API_PREFIX = "/api/v1"
#: The HTTP status of each domain exception of the services.
_SERVICE_STATUS = {NotFound: 404, Conflict: 409, Forbidden: 403}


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
    executor: Executor = field(init=False)
    login_throttle: LoginThrottle = field(init=False)

    def __post_init__(self):
        self.executor = Executor(self)
        self.login_throttle = LoginThrottle(self.settings.login_failures, self.settings.login_window_s)


def _start(settings: Settings, announce) -> AppState:
    upgrade_to_head(settings.database_url)
    engine = make_engine(settings.database_url)
    sessions = session_factory(engine)
    with sessions() as session:
        bench, bench_id, version_id = ensure_bench(session, load_bench(settings.bench_path), explicit=settings.bench_path is not None)
        sync_library(session)
        password = ensure_admin(session)
        session.commit()
    if password:
        announce(f"first start: created user 'admin' with password {password} (shown once; change it)")
    interrupted = import_orphans(sessions, settings.journal_dir)
    if interrupted:
        announce(f"imported the journals of {len(interrupted)} interrupted run(s)")
    executions = interrupt_orphans(sessions)
    if executions:
        announce(f"marked {len(executions)} execution(s) the last server left unfinished as interrupted")
    bench_file = settings.data_dir / "bench-active.yaml"
    bench_file.write_text(yaml.safe_dump(bench.model_dump(mode="json"), sort_keys=False))
    ring = f"loadsim-{os.getpid()}"
    worker = WorkerLink(
        bench_file, settings.io, settings.worker_socket, settings.journal_dir, ring, settings.heartbeat_s, settings.realtime, announce
    )
    recorder = Recorder(
        sessions, ring, settings.journal_dir, lambda: worker.status, lambda: worker.alive, lambda: worker.generation, worker.exit_cause
    )
    recorder.start()
    lease = Lease(settings.lease_s, in_use=worker.in_use, on_end=lambda _holder: worker.disarm_if_armed())
    lease.watch(worker.stopped)
    jobs = JobService(lambda: worker.status.get("state", "offline"))
    return AppState(settings, sessions, bench, bench_id, version_id, worker, recorder, lease, jobs)


def create_app(settings: Settings, announce=print) -> FastAPI:
    """The console's application; the worker starts with it and stops with it."""

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        state = await asyncio.to_thread(_start, settings, announce)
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
            task.cancel()
            state.recorder.close()
            await asyncio.to_thread(state.worker.close)

    app = FastAPI(
        title="loadsim", version=__version__, lifespan=lifespan, description="Operator console for electro-hydraulic load simulators"
    )

    @app.exception_handler(ConfigError)
    async def config_error(_request: Request, exc: ConfigError):
        key, sep, _reason = str(exc).partition(": ")
        loc = ["body", *key.split(".")] if sep and " " not in key else ["body"]
        return JSONResponse(status_code=422, content={"detail": [{"loc": loc, "msg": str(exc), "type": "value_error"}]})

    @app.exception_handler(ServiceError)
    async def service_error(_request: Request, exc: ServiceError):
        return JSONResponse(status_code=_SERVICE_STATUS.get(type(exc), 409), content={"detail": str(exc)})

    @app.exception_handler(DataError)
    async def data_error(_request: Request, _exc: DataError):
        message = "a value the database cannot store (e.g. a NUL character or an over-long text)"
        return JSONResponse(status_code=422, content={"detail": [{"loc": ["body"], "msg": message, "type": "value_error"}]})

    @app.exception_handler(RequestValidationError)
    async def validation_error(_request: Request, exc: RequestValidationError):
        errors = [{"loc": list(e["loc"]), "msg": e["msg"], "type": e["type"]} for e in exc.errors()]
        return JSONResponse(status_code=422, content={"detail": errors})

    from loadsim.api.routes import router

    app.include_router(router, prefix=API_PREFIX)
    from loadsim.api.console import mount_console

    mount_console(app)
    return app
