"""Database URLs, engines, sessions and the schema migrations run at start-up.

Two back ends: a SQLite file (the default, ``<data dir>/loadsim.db``) and PostgreSQL through
psycopg 3. The schema is made only by the Alembic migrations under ``alembic/``:
:func:`upgrade_to_head` runs them and is safe to call on every start-up.

Example
-------
>>> from pathlib import Path
>>> url = database_url(None, Path("/var/lib/loadsim"))  # doctest: +SKIP
>>> upgrade_to_head(url)  # doctest: +SKIP
>>> Session = session_factory(make_engine(url))  # doctest: +SKIP
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event, exc, make_url
from sqlalchemy.engine import URL
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import StaticPool

from loadsim.errors import ConfigError

__all__ = [
    "DATABASE_URL_ENV",
    "ALEMBIC_INI_ENV",
    "default_database_url",
    "database_url",
    "normalize_url",
    "mask_url",
    "make_engine",
    "alembic_config",
    "upgrade_to_head",
    "session_factory",
]

DATABASE_URL_ENV = "LOADSIM_DATABASE_URL"
ALEMBIC_INI_ENV = "LOADSIM_ALEMBIC_INI"
DEFAULT_DATABASE_FILE = "loadsim.db"
#: Seconds a PostgreSQL connection attempt may take before it counts as unreachable.
CONNECT_TIMEOUT_S = 10

_PG_DRIVERS = {"postgres": "postgresql+psycopg", "postgresql": "postgresql+psycopg"}
_CREDENTIALS = re.compile(r"(://[^:/?#@]*:)[^@/?#]*@")


def default_database_url(data_dir: Path) -> str:
    """The SQLite file ``data_dir / "loadsim.db"`` as a URL (an absolute path)."""
    path = (Path(data_dir) / DEFAULT_DATABASE_FILE).absolute()
    return URL.create("sqlite", database=str(path)).render_as_string(hide_password=False)


def database_url(explicit: str | None, data_dir: Path) -> str:
    """The URL to use: ``explicit`` if given, else ``$LOADSIM_DATABASE_URL``, else the default.

    The result is normalised (see :func:`normalize_url`); an empty string counts as not given.

    Raises
    ------
    ConfigError
        If the chosen URL is not a SQLite or PostgreSQL URL.
    """
    chosen = explicit or os.environ.get(DATABASE_URL_ENV) or default_database_url(data_dir)
    return normalize_url(chosen)


def mask_url(url: str | URL) -> str:
    """``url`` with its password, if any, shown as ``***``; for messages and logs."""
    if isinstance(url, URL):
        return url.render_as_string(hide_password=True)
    try:
        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return _CREDENTIALS.sub(r"\1***@", str(url))


def _parse(url: str | URL) -> URL:
    if isinstance(url, URL):
        parsed = url
    else:
        try:
            parsed = make_url(str(url).strip())
        except (exc.ArgumentError, ValueError) as error:
            raise ConfigError(f"database URL {mask_url(url)!r} is not a valid URL: {error}") from None
    driver = _PG_DRIVERS.get(parsed.drivername)
    if driver:
        parsed = parsed.set(drivername=driver)
    backend = parsed.get_backend_name()
    if backend not in ("sqlite", "postgresql"):
        raise ConfigError(
            f"database URL {mask_url(parsed)!r}: back end {backend!r} is not supported "
            "(use sqlite:///PATH or postgresql://USER:PASSWORD@HOST:PORT/DATABASE)"
        )
    if backend == "postgresql" and not parsed.database:
        raise ConfigError(f"database URL {mask_url(parsed)!r} names no database (postgresql://USER:PASSWORD@HOST:PORT/DATABASE)")
    if backend == "sqlite" and (parsed.username or parsed.password or parsed.host or parsed.port):
        raise ConfigError(f"database URL {mask_url(parsed)!r}: a SQLite URL has no host or user (sqlite:////absolute/path.db)")
    return parsed


def normalize_url(url: str | URL) -> str:
    """``url`` checked and with ``postgresql://`` (or ``postgres://``) mapped to psycopg 3.

    Raises
    ------
    ConfigError
        If ``url`` cannot be parsed or names a back end other than SQLite or PostgreSQL.
    """
    return _parse(url).render_as_string(hide_password=False)


def _is_memory(url: URL) -> bool:
    return url.database in (None, "", ":memory:") or url.query.get("mode") == "memory"


def _sqlite_on_connect(dbapi_connection: Any, _record: Any) -> None:
    cursor = dbapi_connection.cursor()
    try:
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute("PRAGMA journal_mode=WAL")  # in-memory databases answer "memory"
    finally:
        cursor.close()


def make_engine(url: str | URL, **kwargs: Any) -> Engine:
    """An engine for ``url``: SQLite with foreign keys on and WAL, or PostgreSQL with pre-ping.

    SQLite connections may be used from any thread (``check_same_thread=False``); an
    in-memory database is one shared connection. The folder of a SQLite file is created if
    missing. Extra keyword arguments go to :func:`sqlalchemy.create_engine`. No connection
    is made here.

    Raises
    ------
    ConfigError
        If the URL is invalid or its driver is not installed.
    """
    parsed = _parse(url)
    options: dict[str, Any] = dict(kwargs)
    connect_args: dict[str, Any] = dict(options.pop("connect_args", {}))
    if parsed.get_backend_name() == "sqlite":
        connect_args.setdefault("check_same_thread", False)
        if _is_memory(parsed):
            options.setdefault("poolclass", StaticPool)
        elif parsed.database and not parsed.database.startswith("file:"):
            try:
                Path(parsed.database).expanduser().parent.mkdir(parents=True, exist_ok=True)
            except OSError as error:
                raise ConfigError(f"database URL {mask_url(parsed)!r}: cannot create its folder: {error}") from None
    else:
        options.setdefault("pool_pre_ping", True)
        if "connect_timeout" not in parsed.query:
            connect_args.setdefault("connect_timeout", CONNECT_TIMEOUT_S)
    try:
        engine = create_engine(parsed, connect_args=connect_args, **options)
    except (exc.ArgumentError, exc.NoSuchModuleError, ImportError) as error:
        raise ConfigError(f"database URL {mask_url(parsed)!r} cannot be used: {error}") from None
    if parsed.get_backend_name() == "sqlite":
        event.listen(engine, "connect", _sqlite_on_connect)
    return engine


def session_factory(engine: Engine) -> sessionmaker[Session]:
    """Sessions bound to ``engine`` whose objects stay readable after commit."""
    return sessionmaker(bind=engine, expire_on_commit=False)


def _alembic_ini() -> Path:
    configured = os.environ.get(ALEMBIC_INI_ENV)
    ini = Path(configured) if configured else Path(__file__).resolve().parents[3] / "alembic.ini"
    if not ini.is_file():
        where = f"${ALEMBIC_INI_ENV}" if configured else "the repository"
        raise ConfigError(f"Alembic configuration {ini} (from {where}) not found: set {ALEMBIC_INI_ENV} to the project's alembic.ini")
    return ini


def alembic_config(url: str | URL) -> Any:
    """An :class:`alembic.config.Config` for the project's migrations against ``url``.

    It leaves the application's logging alone (the ini's logging sections are not applied).
    """
    from alembic.config import Config

    config = Config(str(_alembic_ini()))
    config.attributes["url"] = normalize_url(url)
    config.attributes["configure_logger"] = False
    return config


def _first_line(error: BaseException) -> str:
    original = getattr(error, "orig", None) or error
    text = str(original).strip().splitlines()
    return text[0] if text else type(original).__name__


def upgrade_to_head(url: str | URL) -> None:
    """Run the Alembic migrations on ``url`` up to the newest; nothing to do if already there.

    The upgrade is one transaction holding a lock (an advisory lock on PostgreSQL, the write
    lock on SQLite), so processes starting together migrate one at a time. Within one process
    call it from one thread at a time: Alembic's ``context`` and ``op`` are process-wide.

    Raises
    ------
    ConfigError
        If the URL is invalid, the server cannot be reached or refuses the login, or the
        migrations are not found.
    """
    from alembic import command
    from alembic.util import CommandError

    config = alembic_config(url)
    masked = mask_url(config.attributes["url"])
    try:
        command.upgrade(config, "head")
    except (exc.OperationalError, exc.InterfaceError) as error:
        raise ConfigError(f"database {masked}: {_first_line(error)}") from error
    except CommandError as error:
        raise ConfigError(f"database {masked}: cannot migrate: {_first_line(error)}") from None
