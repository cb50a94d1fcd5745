"""Database tables. The schema is made only by the Alembic migrations under ``alembic/``."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import ClassVar

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

__all__ = [
    "Base",
    "User",
    "ApiToken",
    "Bench",
    "BenchConfigVersion",
    "Profile",
    "ProfileVersion",
    "Run",
    "TraceChunk",
    "RunEvent",
    "AuditEntry",
    "Plan",
    "PlanVersion",
    "Execution",
    "ExecutionStep",
    "CampaignRow",
    "CampaignSample",
    "DriveRow",
    "ROLES",
    "RUN_STATES",
    "EXECUTION_STATES",
    "LIVE_EXECUTION_STATES",
    "STEP_STATES",
    "CAMPAIGN_STATES",
    "LIVE_CAMPAIGN_STATES",
    "SAMPLE_VERDICTS",
    "DRIVE_STATES",
    "LIVE_DRIVE_STATES",
]

ROLES = ("viewer", "operator", "admin")
#: A run's states in the database: the worker's run ends, plus pending, running and interrupted.
RUN_STATES = ("pending", "running", "done", "stopped", "aborted", "tripped", "failed", "interrupted")
#: An execution of a test plan: running or paused while it goes on, then how it ended.
EXECUTION_STATES = ("running", "paused", "passed", "failed", "aborted", "error", "interrupted")
LIVE_EXECUTION_STATES = EXECUTION_STATES[:2]
#: One run of a plan's step.
STEP_STATES = ("pending", "running", "paused", "passed", "failed", "error", "skipped", "aborted")
#: A campaign: queued or running while it goes on, then how it ended (interrupted: the server stopped under it).
CAMPAIGN_STATES = ("queued", "running", "done", "cancelled", "failed", "interrupted")
LIVE_CAMPAIGN_STATES = CAMPAIGN_STATES[:2]
#: A campaign sample's verdict: graded pass or fail, an invalid bench, or an error (its task failed).
SAMPLE_VERDICTS = ("pass", "fail", "invalid", "error")
#: A drive iteration: queued or running while it goes on, then how it ended (cancelled keeps the iterations done).
DRIVE_STATES = ("queued", "running", "done", "cancelled", "failed", "interrupted")
LIVE_DRIVE_STATES = DRIVE_STATES[:2]


def utcnow() -> datetime:
    return datetime.now(UTC)


class UtcDateTime(TypeDecorator):
    """A moment in time, stored in UTC and always read back aware (SQLite keeps no zone)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError(f"a naive datetime cannot be stored as a moment in time: {value!r}")
        return value.astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect) -> datetime | None:
        if value is None or value.tzinfo is not None:
            return value
        return value.replace(tzinfo=UTC)


class Base(DeclarativeBase):
    type_annotation_map: ClassVar = {dict: JSON, list: JSON}


class User(Base):
    """A person or script owner; ``username`` is stored casefolded (see api/security.py ``fold_username``)."""

    __tablename__ = "users"
    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    password_hash: Mapped[str] = mapped_column(String(255))
    role: Mapped[str] = mapped_column(String(16))
    disabled: Mapped[bool] = mapped_column(Boolean, default=False)
    #: Set for a generated password (the first admin's, an admin's reset): nothing but a change is allowed until then.
    must_change_password: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class ApiToken(Base):
    """A bearer token for scripts; only its SHA-256 is stored."""

    __tablename__ = "api_tokens"
    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(100))
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    kind: Mapped[str] = mapped_column(String(16), default="api")  # api | session
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    expires_at: Mapped[datetime | None] = mapped_column(UtcDateTime, nullable=True)
    revoked: Mapped[bool] = mapped_column(Boolean, default=False)
    user: Mapped[User] = relationship()


class Bench(Base):
    __tablename__ = "benches"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class BenchConfigVersion(Base):
    """One version of a bench's configuration and calibration; never changed once written."""

    __tablename__ = "bench_config_versions"
    __table_args__ = (UniqueConstraint("bench_id", "version"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    bench_id: Mapped[int] = mapped_column(ForeignKey("benches.id"), index=True)
    version: Mapped[int] = mapped_column(Integer)
    config: Mapped[dict] = mapped_column(JSON)
    comment: Mapped[str] = mapped_column(Text, default="")
    created_by: Mapped[int | None] = mapped_column(ForeignKey("users.id"), nullable=True)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)
    #: where it came from when not written by hand: an accepted identification's job, runs, fit and diff
    provenance: Mapped[dict | None] = mapped_column(JSON, nullable=True)


class Profile(Base):
    """A named profile; ``source`` is ``library`` (shipped, read-only) or ``user``."""

    __tablename__ = "profiles"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    source: Mapped[str] = mapped_column(String(16), default="user")
    library_key: Mapped[str | None] = mapped_column(String(300), unique=True, nullable=True)
    owner_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"), nullable=True)
    latest_version: Mapped[int] = mapped_column(Integer, default=1)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class ProfileVersion(Base):
    """An immutable version of a profile's body; a changed profile is a new version."""

    __tablename__ = "profile_versions"
    __table_args__ = (UniqueConstraint("profile_id", "version"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    profile_id: Mapped[int] = mapped_column(ForeignKey("profiles.id"), index=True)
    version: Mapped[int] = mapped_column(Integer)
    body: Mapped[dict] = mapped_column(JSON)
    created_by: Mapped[int | None] = mapped_column(ForeignKey("users.id"), nullable=True)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class Run(Base):
    """One run with the exact settings it ran with, its timing, end and metrics."""

    __tablename__ = "runs"
    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    bench_id: Mapped[int] = mapped_column(ForeignKey("benches.id"), index=True)
    bench_config_version_id: Mapped[int] = mapped_column(ForeignKey("bench_config_versions.id"))
    profile_version_id: Mapped[int | None] = mapped_column(ForeignKey("profile_versions.id"), nullable=True)
    operator_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"), nullable=True, index=True)
    state: Mapped[str] = mapped_column(String(16), index=True)
    profile_name: Mapped[str] = mapped_column(String(200), default="")
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow, index=True)
    started_at: Mapped[datetime | None] = mapped_column(UtcDateTime, nullable=True)
    ended_at: Mapped[datetime | None] = mapped_column(UtcDateTime, nullable=True)
    bench_snapshot: Mapped[dict] = mapped_column(JSON)
    controller: Mapped[dict] = mapped_column(JSON)
    profile_snapshot: Mapped[dict] = mapped_column(JSON)
    limits: Mapped[dict] = mapped_column(JSON)
    allow_saturation: Mapped[bool] = mapped_column(Boolean, default=False)
    period_s: Mapped[float] = mapped_column(Float)
    channels: Mapped[list] = mapped_column(JSON)
    samples: Mapped[int] = mapped_column(BigInteger, default=0)
    duration_s: Mapped[float] = mapped_column(Float, default=0.0)
    timing: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    trip_cause: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    metrics: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    journal_path: Mapped[str] = mapped_column(Text, default="")
    software_version: Mapped[str | None] = mapped_column(String(32), nullable=True)  # the loadsim that ran it
    response_at_hz: Mapped[list] = mapped_column(JSON, default=list)  # where its metrics give the swept response
    settings_history: Mapped[list] = mapped_column(JSON, default=list)  # controller changes during it: time_s, user, change
    #: the compensator that ran: method (none, apc, pvc, drive), settings, drive_id, drive_iteration, drive_saturation, final
    compensator: Mapped[dict | None] = mapped_column(JSON, nullable=True)


class TraceChunk(Base):
    """Consecutive full-rate rows of a run, compressed (see :mod:`loadsim.storage.chunks`)."""

    __tablename__ = "trace_chunks"
    __table_args__ = (UniqueConstraint("run_id", "first_tick"),)
    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    run_id: Mapped[str] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    first_tick: Mapped[int] = mapped_column(BigInteger)
    rows: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = mapped_column(LargeBinary)


class RunEvent(Base):
    """State changes, interlock events and operator actions during a run."""

    __tablename__ = "run_events"
    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[str] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    tick: Mapped[int | None] = mapped_column(BigInteger, nullable=True)
    kind: Mapped[str] = mapped_column(String(32))
    body: Mapped[dict] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class AuditEntry(Base):
    """Who did what to the machine, when, and from where."""

    __tablename__ = "audit_log"
    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow, index=True)
    user_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"), nullable=True)
    username: Mapped[str] = mapped_column(String(64), default="")
    action: Mapped[str] = mapped_column(String(64))
    target: Mapped[str] = mapped_column(String(200), default="")
    details: Mapped[dict] = mapped_column(JSON, default=dict)
    remote_addr: Mapped[str] = mapped_column(String(64), default="")


class Plan(Base):
    """A named test plan; its bodies are its versions."""

    __tablename__ = "plans"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), index=True)
    owner_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"), nullable=True)
    latest_version: Mapped[int] = mapped_column(Integer, default=1)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class PlanVersion(Base):
    """An immutable version of a plan's body; a changed plan is a new version."""

    __tablename__ = "plan_versions"
    __table_args__ = (UniqueConstraint("plan_id", "version"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    plan_id: Mapped[int] = mapped_column(ForeignKey("plans.id"), index=True)
    version: Mapped[int] = mapped_column(Integer)
    body: Mapped[dict] = mapped_column(JSON)
    created_by: Mapped[int | None] = mapped_column(ForeignKey("users.id"), nullable=True)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow)


class Execution(Base):
    """One unattended execution of a plan version, and its verdict."""

    __tablename__ = "executions"
    id: Mapped[int] = mapped_column(primary_key=True)
    plan_version_id: Mapped[int] = mapped_column(ForeignKey("plan_versions.id"), index=True)
    plan_name: Mapped[str] = mapped_column(String(200))
    operator_id: Mapped[int | None] = mapped_column(ForeignKey("users.id"), nullable=True)
    operator: Mapped[str] = mapped_column(String(64), default="")
    state: Mapped[str] = mapped_column(String(16), index=True)
    verdict: Mapped[str | None] = mapped_column(String(8), nullable=True)
    message: Mapped[str] = mapped_column(Text, default="")
    current: Mapped[int | None] = mapped_column(Integer, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow, index=True)
    started_at: Mapped[datetime | None] = mapped_column(UtcDateTime, nullable=True)
    ended_at: Mapped[datetime | None] = mapped_column(UtcDateTime, nullable=True)
    plan_version: Mapped[PlanVersion] = relationship()


class ExecutionStep(Base):
    """One run of a step of an execution (a step repeated three times has three rows)."""

    __tablename__ = "execution_steps"
    __table_args__ = (UniqueConstraint("execution_id", "index"),)
    id: Mapped[int] = mapped_column(primary_key=True)
    execution_id: Mapped[int] = mapped_column(ForeignKey("executions.id", ondelete="CASCADE"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    step_index: Mapped[int] = mapped_column(Integer)
    repeat_index: Mapped[int] = mapped_column(Integer)
    name: Mapped[str] = mapped_column(String(200))
    state: Mapped[str] = mapped_column(String(16))
    run_id: Mapped[str | None] = mapped_column(ForeignKey("runs.id"), nullable=True)
    measurements: Mapped[list] = mapped_column(JSON, default=list)
    message: Mapped[str] = mapped_column(Text, default="")


class CampaignRow(Base):
    """A campaign started from the console: its specification, where it is, and its summary."""

    __tablename__ = "campaigns"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    kind: Mapped[str] = mapped_column(String(16))  # monte_carlo
    spec: Mapped[dict] = mapped_column(JSON)
    state: Mapped[str] = mapped_column(String(16), index=True)
    job_id: Mapped[str] = mapped_column(String(32), default="")  # the background job that runs it
    created_by: Mapped[int | None] = mapped_column(ForeignKey("users.id"), nullable=True)
    created_by_name: Mapped[str] = mapped_column(String(64), default="")
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow, index=True)
    started_at: Mapped[datetime | None] = mapped_column(UtcDateTime, nullable=True)
    ended_at: Mapped[datetime | None] = mapped_column(UtcDateTime, nullable=True)
    samples_total: Mapped[int] = mapped_column(Integer)
    samples_done: Mapped[int] = mapped_column(Integer, default=0)
    summary: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    error: Mapped[str] = mapped_column(Text, default="")


class CampaignSample(Base):
    """One finished sample of a campaign: its parameter values, metrics and verdict."""

    __tablename__ = "campaign_samples"
    __table_args__ = (UniqueConstraint("campaign_id", "index"),)
    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    campaign_id: Mapped[int] = mapped_column(ForeignKey("campaigns.id", ondelete="CASCADE"), index=True)
    index: Mapped[int] = mapped_column(Integer)
    seed: Mapped[int | None] = mapped_column(
        BigInteger, nullable=True
    )  # its own seed, from the campaign's and the index (None: a sizing study's)
    parameters: Mapped[dict] = mapped_column(JSON)
    verdict: Mapped[str] = mapped_column(String(8))
    reason: Mapped[str] = mapped_column(Text, default="")
    metrics: Mapped[dict] = mapped_column(JSON)  # PROFILE:METRIC -> value (None: not finite)
    profile_passed: Mapped[dict] = mapped_column(JSON)  # PROFILE -> passed every criterion
    design: Mapped[str] = mapped_column(String(300), default="")  # a sizing study's combination, named
    cost: Mapped[float | None] = mapped_column(Float, nullable=True)  # and its cost proxy


class DriveRow(Base):
    """A compensated drive learnt by drive iteration for one profile version on one bench
    configuration version with one controller: its iteration history and its samples. Not a
    profile version: nothing that runs the profile plays it."""

    __tablename__ = "drives"
    id: Mapped[int] = mapped_column(primary_key=True)
    profile_id: Mapped[int] = mapped_column(ForeignKey("profiles.id"), index=True)
    profile_version: Mapped[int] = mapped_column(Integer)
    profile_name: Mapped[str] = mapped_column(String(200), default="")
    bench_config_version_id: Mapped[int] = mapped_column(ForeignKey("bench_config_versions.id"))
    controller: Mapped[dict] = mapped_column(JSON)  # the controller settings it was learnt with
    method: Mapped[str] = mapped_column(String(16))  # drive
    model_only: Mapped[bool] = mapped_column(Boolean)
    max_iterations: Mapped[int] = mapped_column(Integer)
    target_rms_n: Mapped[float] = mapped_column(Float, default=0.0)
    state: Mapped[str] = mapped_column(String(16), index=True)
    job_id: Mapped[str] = mapped_column(String(32), default="")  # the background job that iterates it
    created_by: Mapped[int | None] = mapped_column(ForeignKey("users.id"), nullable=True)
    created_by_name: Mapped[str] = mapped_column(String(64), default="")
    created_at: Mapped[datetime] = mapped_column(UtcDateTime, default=utcnow, index=True)
    started_at: Mapped[datetime | None] = mapped_column(UtcDateTime, nullable=True)
    ended_at: Mapped[datetime | None] = mapped_column(UtcDateTime, nullable=True)
    #: per repeat: index, rms_error_n, max_abs_error_n, gain, accepted, reason, frf (freq_hz, magnitude, phase_deg, coherence)
    history: Mapped[list] = mapped_column(JSON, default=list)
    final: Mapped[dict | None] = mapped_column(JSON, nullable=True)  # the figures of the drive kept
    period_s: Mapped[float] = mapped_column(Float)
    #: target_n, drive_n and the last kept repeat's force_n as one chunk (storage/chunks.py); None until a repeat is kept
    samples: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    error: Mapped[str] = mapped_column(Text, default="")
