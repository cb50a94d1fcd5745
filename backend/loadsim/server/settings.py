"""The server's settings: ``loadsim serve`` flags win over ``LOADSIM_*`` environment
variables, which win over the defaults here (every one is listed in the README's deployment section)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, ValidationError, ValidationInfo, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from loadsim.errors import ConfigError
from loadsim.profiles.library import FMU_DIRS_ENV

__all__ = ["Settings", "ENV_PREFIX"]

ENV_PREFIX = "LOADSIM_"

#: A comma-separated list in the environment or a flag (``a,b``), a list in Python.
CommaList = Annotated[list[str], NoDecode]


class Settings(BaseSettings):
    """Everything ``loadsim serve`` needs to know; paths are resolved against ``data_dir``."""

    model_config = SettingsConfigDict(env_prefix=ENV_PREFIX, frozen=True, extra="forbid")

    data_dir: Path = Field(Path("data"), validate_default=True, description="data directory: database, journals, logs")
    database_url: str = Field(
        "", validate_default=True, description="SQLAlchemy URL of SQLite or PostgreSQL (default: SQLite in the data directory)"
    )
    bench: Path | None = Field(None, description="bench configuration YAML (default: the shipped METU 2014 bench)")
    io: str = Field("sim", description="sim (the simulated bench) or udp://HOST:PORT (an I/O target)")
    host: str = Field("127.0.0.1", min_length=1, description="address to bind (default: loopback only)")
    port: int = Field(8000, ge=1, le=65535, description="TCP port to listen on")
    realtime: bool = Field(True, description="ask for SCHED_FIFO, mlockall and a pinned core for the worker")
    secure_cookies: bool = Field(False, description="mark the session cookie Secure (set it when served over HTTPS)")
    session_hours: float = Field(12.0, gt=0, le=24 * 365, description="lifetime of a login session")
    lease_s: float = Field(30.0, gt=0, le=3600, description="the bench's control lease expires unless renewed within this")
    login_failures: int = Field(5, ge=1, description="failed logins per username and address allowed within the window")
    login_window_s: float = Field(60.0, gt=0, description="the login throttle's window")
    heartbeat_s: float = Field(0.2, gt=0, le=1.0, description="period of the server's heartbeat to the worker")
    frame_hz: float = Field(25.0, gt=0, le=100, description="live-view frames per second over the WebSocket")
    cors_origins: CommaList = Field([], description="origins (scheme://host[:port]) allowed cross-origin, comma separated")
    trusted_proxies: CommaList = Field(
        [], description="addresses of proxies whose X-Forwarded-For/-Proto are believed, comma separated ('*': any)"
    )
    dask_scheduler: str | None = Field(
        None,
        description="an existing Dask scheduler (tcp://HOST:PORT) for campaigns; unset: a local cluster, held to one process while the bench is busy",
    )
    campaign_workers: int | None = Field(None, ge=1, le=256, description="processes of a campaign's local cluster (default: one per core)")
    fmu_dirs: CommaList = Field(
        [], description="directories beside the profile library that virtual-load FMUs may be loaded from, comma separated (absolute)"
    )
    campaign_cluster_idle_s: float = Field(
        300.0,
        gt=0,
        le=86400,
        description="the local cluster, kept between campaigns and tolerance checks, closes this long after the last one",
    )
    log_level: Literal["debug", "info", "warning", "error"] = Field("info", description="lowest level logged")
    log_format: Literal["plain", "json"] = Field("plain", description="log lines as text or as one JSON object each")

    @field_validator("dask_scheduler")
    @classmethod
    def _scheduler(cls, value: str | None) -> str | None:
        return value or None  # empty, as docker-compose passes an unset variable: a local cluster

    @field_validator("data_dir")
    @classmethod
    def _made(cls, value: Path) -> Path:
        path = value.expanduser().resolve()
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(f"cannot create the directory: {exc.strerror or exc}") from None
        return path

    @field_validator("database_url")
    @classmethod
    def _normalised(cls, value: str, info: ValidationInfo) -> str:
        from loadsim.storage.db import default_database_url, normalize_url

        if "data_dir" not in info.data:
            return value  # the data directory's own error is reported
        try:
            return normalize_url(value or default_database_url(info.data["data_dir"]))
        except ConfigError as exc:
            raise ValueError(str(exc)) from None

    @field_validator("io")
    @classmethod
    def _io(cls, value: str) -> str:
        if value != "sim" and not value.startswith("udp://"):
            raise ValueError("expected sim or udp://HOST:PORT")
        return value

    @field_validator("cors_origins", "trusted_proxies", "fmu_dirs", mode="before")
    @classmethod
    def _split(cls, value):
        return [part.strip() for part in value.split(",") if part.strip()] if isinstance(value, str) else value

    @field_validator("cors_origins")
    @classmethod
    def _origins(cls, value: list[str]) -> list[str]:
        for origin in value:
            scheme, sep, rest = origin.partition("://")
            if scheme not in ("http", "https") or not sep or not rest or "/" in rest:
                raise ValueError(f"{origin!r} is not an origin like https://host:port")
        return value

    @field_validator("fmu_dirs")
    @classmethod
    def _directories(cls, value: list[str]) -> list[str]:
        for directory in value:
            if not Path(directory).is_absolute() or not Path(directory).is_dir():
                raise ValueError(f"{directory!r} is not an absolute path of a directory")
        return value

    def export_fmu_dirs(self) -> None:
        """Make :attr:`fmu_dirs` the policy of this process and of the worker it starts (which
        inherits the environment): :func:`loadsim.profiles.fmu_dirs` reads it there."""
        os.environ[FMU_DIRS_ENV] = ",".join(self.fmu_dirs)

    @property
    def journal_dir(self) -> Path:
        return self.data_dir / "journals"

    @property
    def worker_socket(self) -> Path:
        return self.data_dir / "worker.sock"

    @property
    def log_file(self) -> Path:
        return self.data_dir / "loadsim.log"

    @classmethod
    def from_environment(cls, **given) -> Settings:
        """``given`` values (flags; ``None``: not given) win, then ``LOADSIM_*`` variables, then
        the defaults. A bad value raises ConfigError naming the flag or the variable."""
        from loadsim.storage.db import mask_url

        given = {name: value for name, value in given.items() if value is not None}
        try:
            return cls(**given)
        except ValidationError as exc:
            error = exc.errors()[0]
            field = str(error["loc"][0]) if error["loc"] else ""
            source = f"--{field.replace('_', '-')}" if field in given else f"{ENV_PREFIX}{field.upper()}"
            value = mask_url(str(error["input"])) if field == "database_url" else error["input"]
            reason = error["msg"].removeprefix("Value error, ")
            raise ConfigError(f"{source}={value!r}: {reason}") from None
