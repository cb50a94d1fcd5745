"""Database plumbing: URLs, engines, the migrations against the models, and every table's rows.

Tests taking ``database_url`` run on SQLite and on PostgreSQL (see tests/db.py).
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import sys
import threading
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Column, Engine, Integer, MetaData, String, Table, UniqueConstraint, delete, exc, func, inspect, select, text
from sqlalchemy.exc import IntegrityError

from loadsim.channels import SIGNALS
from loadsim.errors import ConfigError
from loadsim.storage import db
from loadsim.storage.chunks import decode_rows, encode_rows
from loadsim.storage.db import (
    alembic_config,
    database_url,
    default_database_url,
    make_engine,
    mask_url,
    normalize_url,
    session_factory,
    upgrade_to_head,
)
from loadsim.storage.models import (
    ApiToken,
    AuditEntry,
    Base,
    Bench,
    BenchConfigVersion,
    Execution,
    ExecutionStep,
    Plan,
    PlanVersion,
    Profile,
    ProfileVersion,
    Run,
    RunEvent,
    TraceChunk,
    User,
)

BASE_TABLES = {
    "users",
    "api_tokens",
    "benches",
    "bench_config_versions",
    "profiles",
    "profile_versions",
    "runs",
    "trace_chunks",
    "run_events",
    "audit_log",
}
PLAN_TABLES = {"plans", "plan_versions", "executions", "execution_steps"}
CAMPAIGN_TABLES = {"campaigns", "campaign_samples"}
DRIVE_TABLES = {"drives"}
TABLES = BASE_TABLES | PLAN_TABLES | CAMPAIGN_TABLES | DRIVE_TABLES
HEAD = "0010"
SECRET = "s3cret-pa55"


def schema_diff(engine: Engine, metadata: MetaData = Base.metadata) -> list:
    with engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True, "compare_server_default": True})
        return compare_metadata(context, metadata)


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


def changed_table(change: tuple) -> str:
    """The table one of compare_metadata's changes is about."""
    kind = change[0]
    if kind in ("add_column", "remove_column") or kind.startswith("modify_"):
        return change[2]  # (kind, schema, table, column, ...)
    return change[1].table.name  # (kind, index / constraint / foreign key)


def head_revision() -> str:
    return ScriptDirectory.from_config(alembic_config("sqlite://")).get_current_head()


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


# --- URLs -------------------------------------------------------------------------------------


def test_default_url_is_a_sqlite_file_in_the_data_dir(tmp_path: Path) -> None:
    url = default_database_url(tmp_path / "data")
    assert url == f"sqlite:///{tmp_path / 'data' / 'loadsim.db'}"
    engine = make_engine(url)  # makes the missing folder
    try:
        with engine.connect() as connection:
            connection.execute(text("select 1"))
    finally:
        engine.dispose()
    assert (tmp_path / "data" / "loadsim.db").is_file()


def test_database_url_precedence(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(db.DATABASE_URL_ENV, raising=False)
    assert database_url(None, tmp_path) == default_database_url(tmp_path)
    monkeypatch.setenv(db.DATABASE_URL_ENV, "")
    assert database_url(None, tmp_path) == default_database_url(tmp_path)
    monkeypatch.setenv(db.DATABASE_URL_ENV, "postgresql://env:pw@db.example/loadsim")
    assert database_url(None, tmp_path) == "postgresql+psycopg://env:pw@db.example/loadsim"
    assert database_url("sqlite:////x/y.db", tmp_path) == "sqlite:////x/y.db"


@pytest.mark.parametrize(
    ("given", "expected"),
    [
        ("postgresql://u:pw@h:5433/d", "postgresql+psycopg://u:pw@h:5433/d"),
        ("postgres://u:pw@h/d", "postgresql+psycopg://u:pw@h/d"),
        ("postgresql+psycopg://u:pw@h/d", "postgresql+psycopg://u:pw@h/d"),
        ("postgresql://u:p%40ss%2Fw@h/d?sslmode=require", "postgresql+psycopg://u:p%40ss%2Fw@h/d?sslmode=require"),
        ("sqlite:////abs/loadsim.db", "sqlite:////abs/loadsim.db"),
        ("sqlite://", "sqlite://"),
    ],
)
def test_normalize_url(given: str, expected: str) -> None:
    assert normalize_url(given) == expected


@pytest.mark.parametrize(
    "url",
    [
        f"mysql://u:{SECRET}@h/d",
        f"postgresql://u:{SECRET}@h:notaport/d",
        f"postgresql://u:{SECRET}@h",
        f"sqlite://u:{SECRET}@h/x.db",
        "not a url",
        "",
    ],
)
def test_bad_urls_are_config_errors_without_the_password(url: str) -> None:
    with pytest.raises(ConfigError) as caught:
        make_engine(url)
    message = str(caught.value)
    assert SECRET not in message and "\n" not in message
    assert "database URL" in message
    if "@" in url:
        assert "***" in message


def test_missing_driver_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match=r"u:\*\*\*@") as caught:
        make_engine(f"postgresql+nosuchdriver://u:{SECRET}@h/d")
    assert SECRET not in str(caught.value)


def test_mask_url() -> None:
    assert mask_url(f"postgresql+psycopg://u:{SECRET}@h/d") == "postgresql+psycopg://u:***@h/d"
    assert mask_url(f"weird://u:{SECRET}@h:port/d") == "weird://u:***@h:port/d"
    assert mask_url("sqlite:////a/b.db") == "sqlite:////a/b.db"


def test_unreachable_server_is_one_masked_line() -> None:
    url = f"postgresql://loadsim:{SECRET}@127.0.0.1:{free_port()}/loadsim"
    with pytest.raises(ConfigError) as caught:
        upgrade_to_head(url)
    message = str(caught.value)
    assert message.startswith("database postgresql+psycopg://loadsim:***@127.0.0.1:")
    assert SECRET not in message and "\n" not in message


def test_unwritable_sqlite_file_is_a_config_error(tmp_path: Path) -> None:
    folder = tmp_path / "not-a-folder"
    folder.write_text("a file where the folder should be")
    with pytest.raises(ConfigError):
        upgrade_to_head(f"sqlite:///{folder / 'loadsim.db'}")


def test_alembic_ini_from_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    repo_ini = Path(db.__file__).resolve().parents[3] / "alembic.ini"
    monkeypatch.setenv(db.ALEMBIC_INI_ENV, str(repo_ini))
    upgrade_to_head(f"sqlite:///{tmp_path / 'a.db'}")
    monkeypatch.setenv(db.ALEMBIC_INI_ENV, str(tmp_path / "missing.ini"))
    with pytest.raises(ConfigError, match="missing.ini"):
        upgrade_to_head(f"sqlite:///{tmp_path / 'b.db'}")


# --- engines ----------------------------------------------------------------------------------


def test_sqlite_engine_settings(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'e.db'}")
    try:
        with engine.connect() as connection:
            assert connection.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
            assert connection.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        results: list[int] = []
        with engine.connect() as connection:  # a pooled connection, used from another thread
            worker = threading.Thread(target=lambda: results.append(connection.execute(text("select 7")).scalar()))
            worker.start()
            worker.join()
        assert results == [7]
    finally:
        engine.dispose()


def test_in_memory_sqlite_is_one_shared_database() -> None:
    engine = make_engine("sqlite://")
    try:
        with engine.begin() as connection:
            connection.execute(text("create table t (x integer)"))
            connection.execute(text("insert into t values (1)"))
        seen: list[int] = []
        worker = threading.Thread(target=lambda: seen.append(engine.connect().execute(text("select x from t")).scalar()))
        worker.start()
        worker.join()
        assert seen == [1]
    finally:
        engine.dispose()


def test_engines_survive_a_dropped_connection(migrated_engine: Engine) -> None:
    """PostgreSQL: a pooled connection the server closed is replaced (pre-ping), not handed out."""
    if migrated_engine.dialect.name != "postgresql":
        pytest.skip("a SQLite connection cannot be closed by a server")
    assert migrated_engine.dialect.driver == "psycopg"
    with migrated_engine.connect() as connection:
        pid = connection.execute(text("select pg_backend_pid()")).scalar()
    other = make_engine(migrated_engine.url)
    try:
        with other.connect() as killer:
            assert killer.execute(text("select pg_terminate_backend(:pid)"), {"pid": pid}).scalar()
    finally:
        other.dispose()
    with migrated_engine.connect() as connection:  # the pool's connection is the dead one
        assert connection.execute(text("select pg_backend_pid()")).scalar() != pid


def test_sessions_keep_objects_loaded_after_commit(migrated_engine: Engine) -> None:
    Session = session_factory(migrated_engine)
    with Session() as session:
        bench = Bench(name="kept")
        session.add(bench)
        session.commit()
    assert bench.name == "kept" and bench.id is not None  # detached, still readable


# --- migrations -------------------------------------------------------------------------------


def test_migrations_make_exactly_the_models_schema(database_url: str) -> None:
    upgrade_to_head(database_url)
    engine = make_engine(database_url)
    try:
        assert schema_diff(engine) == []
        assert set(inspect(engine).get_table_names()) == TABLES | {"alembic_version"}
        assert current_revision(engine) == head_revision() == HEAD
    finally:
        engine.dispose()


def test_schema_comparison_sees_drift(database_url: str) -> None:
    """The check above is not vacuous: a changed model shows up as a difference."""
    upgrade_to_head(database_url)
    changed = MetaData()
    for table in Base.metadata.sorted_tables:
        table.to_metadata(changed)
    changed.tables["users"].append_column(Column("extra", Integer, nullable=True))
    changed.tables["trace_chunks"].c.rows.nullable = True
    changed.tables["runs"].indexes.clear()
    changed.tables["benches"].c.name.type = String(100)
    (cascade,) = changed.tables["run_events"].c.run_id.foreign_keys
    cascade.ondelete = cascade.constraint.ondelete = None
    versions = changed.tables["profile_versions"]
    versions.constraints -= {c for c in versions.constraints if isinstance(c, UniqueConstraint)}
    engine = make_engine(database_url)
    try:
        diffs = schema_diff(engine, changed)
    finally:
        engine.dispose()
    found = {(change[0], changed_table(change)) for diff in diffs for change in (diff if isinstance(diff, list) else [diff])}
    assert found == {
        ("add_column", "users"),
        ("modify_nullable", "trace_chunks"),
        ("remove_index", "runs"),
        ("modify_type", "benches"),
        ("remove_fk", "run_events"),
        ("add_fk", "run_events"),
        ("remove_constraint", "profile_versions"),
    }


def test_upgrade_twice_is_a_no_op(database_url: str) -> None:
    upgrade_to_head(database_url)
    engine = make_engine(database_url)
    try:
        with session_factory(engine).begin() as session:
            session.add(Bench(name="survives"))
        upgrade_to_head(database_url)
        assert current_revision(engine) == HEAD
        assert schema_diff(engine) == []
        with session_factory(engine)() as session:
            assert session.scalars(select(Bench.name)).all() == ["survives"]
    finally:
        engine.dispose()


START_TOGETHER = """
import os, sys, time
from loadsim.storage.db import upgrade_to_head
import alembic.command, loadsim.storage.models  # imported before the start, as at start-up
print("ready", flush=True)
while not os.path.exists(sys.argv[2]):
    time.sleep(0.001)
upgrade_to_head(sys.argv[1])
"""


def test_concurrent_upgrades_on_a_fresh_database(database_url: str, tmp_path: Path) -> None:
    """Services starting together: one migrates, the others wait and find it done.

    Processes, not threads: Alembic's ``context``/``op`` are process-wide, so one process
    runs one upgrade at a time.
    """
    go = tmp_path / "go"
    starts = [
        subprocess.Popen(
            [sys.executable, "-c", START_TOGETHER, database_url, str(go)],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for _ in range(4)
    ]
    try:
        assert all(start.stdout.readline() == "ready\n" for start in starts)
        go.touch()
        outputs = [start.communicate(timeout=120)[0] for start in starts]
    finally:
        for start in starts:
            start.kill()
    assert [start.returncode for start in starts] == [0] * 4, outputs
    engine = make_engine(database_url)
    try:
        assert current_revision(engine) == HEAD
        assert schema_diff(engine) == []
    finally:
        engine.dispose()


FAILING_MIGRATION = f"""
import sqlalchemy as sa
from alembic import op

revision = "0099"
down_revision = "{HEAD}"
branch_labels = None
depends_on = None


def upgrade():
    op.create_table("half_made", sa.Column("id", sa.Integer(), primary_key=True))
    raise RuntimeError("migration bug")


def downgrade():
    pass
"""


def test_a_failed_upgrade_changes_nothing(database_url: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """All migrations of one upgrade are one transaction: a bug in the last leaves no half schema."""
    repo = Path(db.__file__).resolve().parents[3]
    shutil.copy(repo / "alembic.ini", tmp_path / "alembic.ini")
    shutil.copytree(repo / "alembic", tmp_path / "alembic", ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "alembic" / "versions" / "0099_failing.py").write_text(FAILING_MIGRATION)
    monkeypatch.setenv(db.ALEMBIC_INI_ENV, str(tmp_path / "alembic.ini"))
    with pytest.raises(RuntimeError, match="migration bug"):
        upgrade_to_head(database_url)
    engine = make_engine(database_url)
    try:
        assert set(inspect(engine).get_table_names()) <= {"alembic_version"}
        assert current_revision(engine) is None
    finally:
        engine.dispose()


def test_downgrade_to_base_drops_everything(database_url: str) -> None:
    upgrade_to_head(database_url)
    command.downgrade(alembic_config(database_url), "base")
    engine = make_engine(database_url)
    try:
        assert set(inspect(engine).get_table_names()) <= {"alembic_version"}
        assert current_revision(engine) is None
        if engine.dialect.name == "postgresql":
            with engine.connect() as connection:
                sequences = connection.execute(
                    text("select count(*) from pg_class where relkind = 'S' and relnamespace = 'public'::regnamespace")
                ).scalar()
            assert sequences == 0
    finally:
        engine.dispose()
    upgrade_to_head(database_url)  # and back up again
    engine = make_engine(database_url)
    try:
        assert schema_diff(engine) == []
    finally:
        engine.dispose()


def test_later_migrations_upgrade_a_0001_database_and_downgrade_to_it(database_url: str) -> None:
    """0002 adds the plan tables, 0003 the runs' software version, 0004 their response
    frequencies, 0005 their settings history beside existing data (a run stored before has
    none of them) and 0007 the campaign tables; their downgrades remove only what they added."""
    config = alembic_config(database_url)
    command.upgrade(config, "0001")
    engine = make_engine(database_url)
    try:
        assert set(inspect(engine).get_table_names()) == BASE_TABLES | {"alembic_version"}
        with session_factory(engine).begin() as session:
            bench = Bench(name="kept")
            session.add(bench)
            session.flush()
            version = BenchConfigVersion(bench_id=bench.id, version=1, config={})
            session.add(version)
            session.flush()
            # A run as 0001 stores it, in the table as 0001 made it (the model's defaults name later columns).
            runs_0001 = Table("runs", MetaData(), autoload_with=session.connection())
            session.execute(runs_0001.insert().values(
                id="run-0001", bench_id=bench.id, bench_config_version_id=version.id, state="done", profile_name="", created_at=T0,
                bench_snapshot={}, controller={}, profile_snapshot={}, limits={}, allow_saturation=False, period_s=0.001, channels=[],
                samples=0, duration_s=0.0, journal_path="",
            ))  # fmt: skip
        command.upgrade(config, "0002")
        assert current_revision(engine) == "0002" and set(inspect(engine).get_table_names()) >= PLAN_TABLES
        assert "software_version" not in {c["name"] for c in inspect(engine).get_columns("runs")}
        command.upgrade(config, "0003")
        assert "response_at_hz" not in {c["name"] for c in inspect(engine).get_columns("runs")}
        command.upgrade(config, "0004")
        assert "settings_history" not in {c["name"] for c in inspect(engine).get_columns("runs")}
        command.upgrade(config, "0005")
        assert "must_change_password" not in {c["name"] for c in inspect(engine).get_columns("users")}
        command.upgrade(config, "0006")
        assert CAMPAIGN_TABLES.isdisjoint(inspect(engine).get_table_names())
        command.upgrade(config, "0007")
        assert "provenance" in {c["name"] for c in inspect(engine).get_columns("bench_config_versions")}
        assert CAMPAIGN_TABLES.isdisjoint(inspect(engine).get_table_names())
        command.upgrade(config, "0008")
        assert set(inspect(engine).get_table_names()) >= CAMPAIGN_TABLES
        assert DRIVE_TABLES.isdisjoint(inspect(engine).get_table_names())
        command.upgrade(config, "0009")
        assert set(inspect(engine).get_table_names()) >= DRIVE_TABLES
        assert "compensator" not in {c["name"] for c in inspect(engine).get_columns("runs")}
        command.upgrade(config, "0010")
        assert current_revision(engine) == HEAD and schema_diff(engine) == []
        with session_factory(engine)() as session:
            run = session.get(Run, "run-0001")
            assert (run.software_version, run.response_at_hz, run.settings_history, run.compensator) == (None, [], [], None)
        command.downgrade(config, "0001")
        assert set(inspect(engine).get_table_names()) == BASE_TABLES | {"alembic_version"}
        assert current_revision(engine) == "0001"
        assert {"software_version", "response_at_hz", "settings_history", "compensator"}.isdisjoint(
            c["name"] for c in inspect(engine).get_columns("runs")
        )
        with engine.connect() as connection:
            assert connection.execute(text("select id from runs")).scalars().all() == ["run-0001"]
    finally:
        engine.dispose()


def test_0006_folds_usernames_keeping_the_oldest_and_renaming_clashes(database_url: str) -> None:
    """Usernames become case-insensitive: the oldest of a clash keeps the name, later ones get
    ``-<id>``; every user gets ``must_change_password`` false; old API tokens get an expiry."""
    config = alembic_config(database_url)
    command.upgrade(config, "0004")
    engine = make_engine(database_url)
    try:
        names = ["Ann", "ann", "BOB", "ann-2", "carol"]
        users_0004 = Table("users", MetaData(), autoload_with=engine)
        tokens_0004 = Table("api_tokens", MetaData(), autoload_with=engine)
        with engine.begin() as connection:
            for name in names:
                connection.execute(
                    users_0004.insert().values(username=name, password_hash="x", role="viewer", disabled=False, created_at=T0)
                )
            connection.execute(tokens_0004.insert().values(
                user_id=1, name="old script", token_sha256="cd" * 32, kind="api", created_at=T0, expires_at=None, revoked=False
            ))  # fmt: skip
        command.upgrade(config, "0006")
        with engine.connect() as connection:
            rows = connection.execute(text("select id, username, must_change_password from users order by id")).all()
            expires_at = connection.execute(text("select expires_at from api_tokens")).scalar_one()
        assert [(name, bool(flag)) for _, name, flag in rows] == [
            ("ann", False), ("ann-2", False), ("bob", False), ("ann-2-4", False), ("carol", False)
        ]  # fmt: skip
        assert expires_at is not None
        with session_factory(engine)() as session:
            token = session.scalars(select(ApiToken)).one()
            assert timedelta(days=364) < token.expires_at - datetime.now(UTC) <= timedelta(days=365)
        command.downgrade(config, "0004")
        assert "must_change_password" not in {c["name"] for c in inspect(engine).get_columns("users")}
    finally:
        engine.dispose()


# --- rows -------------------------------------------------------------------------------------

T0 = datetime(2024, 5, 17, 9, 30, 0, 123456, tzinfo=UTC)


def make_run_graph(session, run_id: str = "run-0001") -> Run:
    admin = User(username="ada", password_hash="$argon2id$v=19$...", role="admin")
    session.add(admin)
    session.flush()
    session.add(ApiToken(user_id=admin.id, name="ci script", token_sha256="ab" * 32, expires_at=T0 + timedelta(days=30)))
    bench = Bench(name="METU 2014")
    session.add(bench)
    session.flush()
    config = BenchConfigVersion(bench_id=bench.id, version=1, config={"mass_kg": 8.0, "spring_n_per_mm": 1130}, created_by=admin.id)
    profile = Profile(name="chirp", source="library", library_key="thesis/force-tracking-chirp", owner_id=None)
    session.add_all([config, profile])
    session.flush()
    profile_version = ProfileVersion(profile_id=profile.id, version=1, body={"kind": "chirp", "f0_hz": 0.5}, created_by=admin.id)
    session.add(profile_version)
    session.flush()
    run = Run(
        id=run_id,
        bench_id=bench.id,
        bench_config_version_id=config.id,
        profile_version_id=profile_version.id,
        operator_id=admin.id,
        state="done",
        profile_name="chirp",
        started_at=T0,
        ended_at=T0 + timedelta(seconds=60),
        bench_snapshot={"name": "METU 2014", "nested": {"list": [1, 2.5, None, "µm"], "flag": True}},
        controller={"kp": 1.25e-4, "ki": 0.0},
        profile_snapshot={"segments": [{"t": 0.0, "f_n": 0.0}, {"t": 60.0, "f_n": 10000.0}]},
        limits={"force_n": 12000.0},
        period_s=0.001,
        channels=list(SIGNALS),
        samples=60_001,
        duration_s=60.0,
        timing={"jitter_us": 12.5},
        trip_cause=None,
        metrics={"rms_force_error_n": 41.7},
        journal_path="/var/lib/loadsim/journal/run-0001.bin",
        response_at_hz=[5.0, 12.5],
    )
    session.add(run)
    session.flush()
    return run


def test_every_table_round_trips(migrated_engine: Engine) -> None:
    Session = session_factory(migrated_engine)
    rows = np.random.default_rng(3).normal(size=(500, len(SIGNALS))).astype(np.float32)
    rows[10, 2] = np.nan
    with Session.begin() as session:
        run = make_run_graph(session)
        session.add_all(
            [
                TraceChunk(run_id=run.id, first_tick=0, rows=500, data=encode_rows(rows)),
                TraceChunk(run_id=run.id, first_tick=500, rows=500, data=encode_rows(rows[::-1])),
                RunEvent(run_id=run.id, tick=1234, kind="state", body={"from": "armed", "to": "running"}),
                RunEvent(run_id=run.id, tick=None, kind="operator", body={"action": "note", "text": "ok"}),
                AuditEntry(user_id=run.operator_id, username="ada", action="run.start", target=run.id, remote_addr="127.0.0.1"),
            ]
        )

    with Session() as session:
        user = session.scalars(select(User)).one()
        assert (user.username, user.role, user.disabled) == ("ada", "admin", False)
        assert abs(user.created_at - datetime.now(UTC)) < timedelta(minutes=5)

        token = session.scalars(select(ApiToken)).one()
        assert token.user.username == "ada"
        assert (token.kind, token.revoked, token.token_sha256) == ("api", False, "ab" * 32)
        assert token.expires_at == T0 + timedelta(days=30)

        bench = session.scalars(select(Bench)).one()
        config = session.scalars(select(BenchConfigVersion)).one()
        assert (config.bench_id, config.version, config.comment, config.created_by) == (bench.id, 1, "", user.id)
        assert config.config == {"mass_kg": 8.0, "spring_n_per_mm": 1130}

        profile = session.scalars(select(Profile)).one()
        assert (profile.source, profile.library_key, profile.latest_version, profile.owner_id) == (
            "library",
            "thesis/force-tracking-chirp",
            1,
            None,
        )
        version = session.scalars(select(ProfileVersion)).one()
        assert version.body == {"kind": "chirp", "f0_hz": 0.5}

        run = session.get(Run, "run-0001")
        assert run.bench_snapshot == {"name": "METU 2014", "nested": {"list": [1, 2.5, None, "µm"], "flag": True}}
        assert run.profile_snapshot["segments"][1] == {"t": 60.0, "f_n": 10000.0}
        assert run.controller == {"kp": 1.25e-4, "ki": 0.0}
        assert run.channels == list(SIGNALS)
        assert (run.samples, run.period_s, run.duration_s, run.allow_saturation) == (60_001, 0.001, 60.0, False)
        assert run.trip_cause is None and run.metrics == {"rms_force_error_n": 41.7}
        assert run.response_at_hz == [5.0, 12.5]
        assert run.started_at.tzinfo is not None and run.started_at == T0 and run.ended_at == T0 + timedelta(seconds=60)

        chunks = session.scalars(select(TraceChunk).order_by(TraceChunk.first_tick)).all()
        assert [(c.first_tick, c.rows) for c in chunks] == [(0, 500), (500, 500)]
        assert np.array_equal(decode_rows(chunks[0].data).view(np.uint32), rows.view(np.uint32))
        assert np.array_equal(decode_rows(chunks[1].data), rows[::-1], equal_nan=True)

        events = session.scalars(select(RunEvent).order_by(RunEvent.id)).all()
        assert [(e.tick, e.kind, e.body) for e in events] == [
            (1234, "state", {"from": "armed", "to": "running"}),
            (None, "operator", {"action": "note", "text": "ok"}),
        ]

        entry = session.scalars(select(AuditEntry)).one()
        assert (entry.username, entry.action, entry.target, entry.details, entry.remote_addr) == (
            "ada",
            "run.start",
            "run-0001",
            {},
            "127.0.0.1",
        )


def test_big_tick_numbers_fit(migrated_engine: Engine) -> None:
    """Ticks and sample counts are 64-bit: a 1 kHz run passes 2**31 ticks after 25 days."""
    big = 2**40 + 3
    with session_factory(migrated_engine).begin() as session:
        run = make_run_graph(session)
        run.samples = big
        session.add(TraceChunk(run_id=run.id, first_tick=big, rows=1, data=encode_rows(np.zeros((1, 11)))))
        session.add(RunEvent(run_id=run.id, tick=big, kind="trip", body={}))
    with session_factory(migrated_engine)() as session:
        assert session.scalars(select(TraceChunk.first_tick)).one() == big
        assert session.scalars(select(RunEvent.tick)).one() == big
        assert session.scalars(select(Run.samples)).one() == big


def test_one_chunk_per_run_and_first_tick(migrated_engine: Engine) -> None:
    Session = session_factory(migrated_engine)
    data = encode_rows(np.zeros((10, len(SIGNALS))))
    with Session.begin() as session:
        run = make_run_graph(session)
        session.add(TraceChunk(run_id=run.id, first_tick=0, rows=10, data=data))
    with Session() as session:
        session.add(TraceChunk(run_id="run-0001", first_tick=0, rows=10, data=data))
        with pytest.raises(IntegrityError):
            session.commit()
    with Session.begin() as session:
        session.add(TraceChunk(run_id="run-0001", first_tick=10, rows=10, data=data))  # the next one is fine
    with Session() as session:
        assert session.scalar(select(func.count()).select_from(TraceChunk)) == 2


@pytest.mark.parametrize(
    "orphan",
    [
        lambda: TraceChunk(run_id="no-such-run", first_tick=0, rows=0, data=b""),
        lambda: RunEvent(run_id="no-such-run", kind="state", body={}),
        lambda: ApiToken(user_id=999, name="x", token_sha256="0" * 64),
        lambda: BenchConfigVersion(bench_id=999, version=1, config={}),
    ],
    ids=["chunk", "event", "token", "config-version"],
)
def test_foreign_keys_are_enforced(migrated_engine: Engine, orphan) -> None:
    with session_factory(migrated_engine)() as session:
        session.add(orphan())
        with pytest.raises(IntegrityError):
            session.commit()


def test_unique_names(migrated_engine: Engine) -> None:
    Session = session_factory(migrated_engine)
    for make in (
        lambda: User(username="bob", password_hash="h", role="viewer"),
        lambda: Bench(name="one bench"),
        lambda: Profile(name="p", library_key="thesis/x"),
    ):
        with Session.begin() as session:
            session.add(make())
        with Session() as session:
            session.add(make())
            with pytest.raises(IntegrityError):
                session.commit()


def test_deleting_a_run_deletes_its_chunks_and_events(migrated_engine: Engine) -> None:
    Session = session_factory(migrated_engine)
    with Session.begin() as session:
        run = make_run_graph(session)
        session.add(TraceChunk(run_id=run.id, first_tick=0, rows=0, data=encode_rows(np.zeros((0, 11)))))
        session.add(RunEvent(run_id=run.id, kind="state", body={}))
    with Session.begin() as session:
        session.execute(delete(Run).where(Run.id == "run-0001"))
    with Session() as session:
        assert session.scalar(select(func.count()).select_from(TraceChunk)) == 0
        assert session.scalar(select(func.count()).select_from(RunEvent)) == 0
        assert session.scalar(select(func.count()).select_from(Bench)) == 1  # the rest stays


def test_deleting_a_user_deletes_their_tokens_but_not_their_history(migrated_engine: Engine) -> None:
    Session = session_factory(migrated_engine)
    with Session.begin() as session:
        user = User(username="temp", password_hash="h", role="viewer")
        session.add(user)
        session.flush()
        session.add(ApiToken(user_id=user.id, name="t", token_sha256="1" * 64))
    with Session.begin() as session:
        session.execute(delete(User).where(User.username == "temp"))
    with Session() as session:
        assert session.scalar(select(func.count()).select_from(ApiToken)) == 0
    with Session.begin() as session:
        make_run_graph(session)  # "ada" operated a run
    with Session() as session, pytest.raises(IntegrityError):
        session.execute(delete(User).where(User.username == "ada"))
        session.commit()


def test_wrong_password_is_a_masked_config_error(database_url: str) -> None:
    if not database_url.startswith("postgresql"):
        pytest.skip("SQLite has no login")
    from sqlalchemy import make_url

    wrong = make_url(database_url).set(password=SECRET).render_as_string(hide_password=False)
    with pytest.raises(ConfigError) as caught:
        upgrade_to_head(wrong)
    message = str(caught.value)
    assert "password authentication failed" in message
    assert SECRET not in message and "\n" not in message


def test_plan_and_execution_rows_round_trip(migrated_engine: Engine) -> None:
    Session = session_factory(migrated_engine)
    body = {
        "name": "acceptance",
        "steps": [{"name": "sweep", "profile_key": "thesis/force-tracking-chirp", "criteria": [{"metric": "rms_error_n", "upper": 50.0}]}],
    }
    measurement = {
        "metric": "rms_error_n",
        "value": 62.1,
        "unit": "N",
        "lower": None,
        "upper": 50.0,
        "equals": None,
        "passed": False,
        "text": "x",
    }
    with Session.begin() as session:
        run = make_run_graph(session)
        plan = Plan(name="acceptance", owner_id=run.operator_id, latest_version=1)
        session.add(plan)
        session.flush()
        version = PlanVersion(plan_id=plan.id, version=1, body=body, created_by=run.operator_id)
        session.add(version)
        session.flush()
        execution = Execution(
            plan_version_id=version.id, plan_name="acceptance", operator_id=run.operator_id, operator="ada", state="failed", verdict="fail"
        )
        session.add(execution)
        session.flush()
        session.add_all(
            [
                ExecutionStep(
                    execution_id=execution.id,
                    index=0,
                    step_index=0,
                    repeat_index=0,
                    name="sweep",
                    state="failed",
                    run_id=run.id,
                    measurements=[measurement],
                ),
                ExecutionStep(execution_id=execution.id, index=1, step_index=0, repeat_index=1, name="sweep", state="skipped"),
            ]
        )
    with Session() as session:
        execution = session.scalars(select(Execution)).one()
        assert (execution.state, execution.verdict, execution.message, execution.current) == ("failed", "fail", "", None)
        assert execution.plan_version.body == body and execution.plan_version.version == 1
        steps = session.scalars(select(ExecutionStep).order_by(ExecutionStep.index)).all()
        assert [(s.index, s.repeat_index, s.state, s.run_id) for s in steps] == [(0, 0, "failed", "run-0001"), (1, 1, "skipped", None)]
        assert steps[0].measurements == [measurement] and steps[1].measurements == []
    with Session.begin() as session:  # one run of a step per (execution, index)
        session.add(ExecutionStep(execution_id=execution.id, index=1, step_index=0, repeat_index=1, name="again", state="pending"))
        with pytest.raises(IntegrityError):
            session.flush()
        session.rollback()


def test_moments_are_stored_in_utc_and_read_back_aware(database_url: str) -> None:
    """Whatever zone a time is given in, it reads back as the same moment, in UTC; a naive one is refused."""
    upgrade_to_head(database_url)
    engine = make_engine(database_url)
    try:
        ankara = timezone(timedelta(hours=3))
        with session_factory(engine).begin() as session:
            session.add(Bench(name="zoned", created_at=datetime(2026, 1, 2, 15, 0, tzinfo=ankara)))
        with session_factory(engine)() as session:
            stored = session.scalars(select(Bench.created_at).where(Bench.name == "zoned")).one()
        assert stored == datetime(2026, 1, 2, 12, 0, tzinfo=UTC) and stored.utcoffset() == timedelta(0)
        with pytest.raises(exc.StatementError, match="naive datetime"), session_factory(engine).begin() as session:
            session.add(Bench(name="naive", created_at=datetime(2026, 1, 2, 12, 0)))
    finally:
        engine.dispose()
