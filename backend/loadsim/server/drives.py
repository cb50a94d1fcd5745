"""Drive iteration from the console: a drive learnt for a stored profile version on the console's
bench (the configuration version in force, the controller settings given), as a heavy background
job, its history stored repeat by repeat, its samples and final figures at the end.

A drive is its own stored artifact, never a version of the profile: a plan or a run of the
profile does not play it. A profile the saturation check rejects is refused before anything
iterates (compensation cannot beat the valve). A cancel stops before the next repeat and keeps
the repeats done, with the best drive so far.
"""

from __future__ import annotations

import logging
from datetime import UTC, datetime
from typing import Any

import numpy as np
from pydantic import BaseModel, Field
from sqlalchemy.orm import Session, sessionmaker

from loadsim.analysis.drive_iteration import Iteration, final_figures, iterate_drive
from loadsim.errors import ConfigError
from loadsim.jsonsafe import finite_or_none
from loadsim.physics.bench import BenchConfig
from loadsim.physics.saturation import check_profile
from loadsim.profiles import Profile as ProfileBody
from loadsim.runtime.runspec import controller_settings
from loadsim.server import audit
from loadsim.server.background import cancel_stored, interrupt_live, job_of
from loadsim.server.errors import Conflict, Invalid, NotFound
from loadsim.server.jobs import JobCancelled, JobContext
from loadsim.server.lifecycles import DRIVES, advance, advance_stored
from loadsim.server.profiles import PLOT_POINTS, load_version
from loadsim.storage.drives import DriveSamples, add_iteration, list_drives, live_drives, read_samples, write_samples
from loadsim.storage.models import DriveRow, User
from loadsim.storage.traces import minmax_indices

__all__ = [
    "JOB_KIND",
    "MAX_ITERATIONS",
    "DriveIn",
    "cancel_drive",
    "drive_samples",
    "get_drive",
    "interrupt_orphans",
    "job_of",
    "list_all",
    "playable",
    "plot_samples",
    "start_drive",
]

log = logging.getLogger(__name__)

JOB_KIND = "drive_iteration"
#: Repeats after the uncompensated one, at most.
MAX_ITERATIONS = 50


class DriveIn(BaseModel):
    """What a drive iteration is asked for."""

    model_config = {"extra": "forbid", "allow_inf_nan": False}
    profile_id: int = Field(ge=1, le=2**31 - 1, description="the stored force profile to compensate")
    version: int | None = Field(None, ge=1, le=2**31 - 1, description="its version (default the latest)")
    iterations: int = Field(5, ge=1, le=MAX_ITERATIONS, description="repeats after the uncompensated one, at most")
    target_rms_n: float = Field(0.0, ge=0, description="stop once the rms error is at most this (N); 0: run every repeat")
    model_only: bool = Field(
        True, description="iterate on the noise-free model alone; false: the simulated bench, sensor noise reseeded per repeat"
    )
    controller: dict[str, Any] = Field(default_factory=dict, description="overrides of the bench's controller section")


def _now() -> datetime:
    return datetime.now(UTC)


def _profile(session: Session, body: DriveIn) -> tuple[ProfileBody, int]:
    """The profile version to compensate and its number; Invalid naming the field otherwise."""
    try:
        _, version = load_version(session, body.profile_id, body.version)
    except NotFound as exc:
        where = "profile_id" if str(exc).startswith("no profile") else "version"
        raise Invalid(["body", where], str(exc)) from None
    profile = ProfileBody.model_validate(version.body)
    if profile.mode != "force":
        raise Invalid(["body", "profile_id"], "drive iteration compensates a force profile; this one commands the valve (open_loop)")
    if profile.virtual_load is not None:
        raise Invalid(
            ["body", "profile_id"], "a virtual load's reference depends on the motion and does not repeat: no drive compensates it"
        )
    return profile, version.version


def _history_entry(iteration: Iteration) -> dict:
    return finite_or_none({**iteration.as_dict(), "frf": iteration.frf})


def _work(sessions: sessionmaker, drive_id: int, bench: BenchConfig, profile: ProfileBody, body: DriveIn):
    def work(job: JobContext) -> dict:
        advance_stored(sessions, DriveRow, drive_id, DRIVES, "start", started_at=_now())

        def progress(iteration: Iteration) -> None:
            with sessions.begin() as session:
                add_iteration(session.get(DriveRow, drive_id), _history_entry(iteration))
            verdict = "kept" if iteration.accepted else f"refused: {iteration.reason}"
            try:
                job.progress(
                    (iteration.index + 1) / (body.iterations + 1),
                    f"repeat {iteration.index} of {body.iterations}: rms error {iteration.rms_error_n:.4g} N, {verdict}",
                )
            except JobCancelled:
                pass  # the iteration asks before its next repeat and keeps what it has

        try:
            result = iterate_drive(
                bench, profile, body.iterations, body.target_rms_n, model_only=body.model_only, progress=progress,
                cancelled=lambda: job.cancel_asked,
            )  # fmt: skip
            final = finite_or_none(final_figures(bench, profile, result, body.model_only))
        except Exception as exc:
            advance_stored(sessions, DriveRow, drive_id, DRIVES, "fail", ended_at=_now(), error=str(exc) or type(exc).__name__)
            raise
        cancelled = result.stopped == "cancelled"
        with sessions.begin() as session:
            row = session.get(DriveRow, drive_id)
            write_samples(row, result.target_n, result.drive_n, result.record.channel("force_n"))
            advance(row, DRIVES, "cancel" if cancelled else "finish")
            row.final, row.ended_at = final, _now()
        log.info("drive %d %s: rms error %.4g -> %.4g N", drive_id, result.stopped, final["initial_rms_error_n"], final["rms_error_n"])
        if cancelled:
            raise JobCancelled
        return {"drive_id": drive_id, **final}

    return work


def start_drive(state, session: Session, user: User, body: DriveIn, remote_addr: str = "", **audit_details) -> DriveRow:
    """Start a drive iteration of a stored profile version on the console's bench as a heavy job (audited).

    Invalid (422) naming the field: no such profile or version, not a force profile, bad controller
    settings, a profile the saturation check rejects; Conflict (409) while the bench is armed or
    running, or another drive iteration is queued or running.
    """
    profile, version = _profile(session, body)
    if live := live_drives(session):
        raise Conflict(f"drive {live[0].id} is {live[0].state}: one drive iteration at a time (it needs both cores); cancel it or wait")
    try:
        settings = controller_settings(state.bench, body.controller)
    except ConfigError as exc:
        raise Invalid(["body", "controller"], str(exc)) from None
    bench = state.bench.model_copy(update={"controller": settings})
    check = check_profile(bench, profile)
    if not check.feasible:
        raise Invalid(
            ["body", "profile_id"],
            f"“{profile.name}” saturates the valve on {bench.name}: no drive can make the force follow it",
            "value_error.saturation",
            **check.summary(),
        )
    row = DriveRow(
        profile_id=body.profile_id, profile_version=version, profile_name=profile.name, bench_config_version_id=state.config_version_id,
        controller=settings.model_dump(mode="json"), method="drive", model_only=body.model_only, max_iterations=body.iterations,
        target_rms_n=body.target_rms_n, state="queued", created_by=user.id, created_by_name=user.username, history=[],
        period_s=settings.period_s,
    )  # fmt: skip
    session.add(row)
    session.commit()
    title = f"drive iteration of {profile.name} (v{version}), {'model only' if body.model_only else 'simulated bench'}"
    try:
        job = state.jobs.submit(JOB_KIND, title, _work(state.sessions, row.id, bench, profile, body), user.id, user.username, heavy=True)
    except Conflict:
        session.delete(row)
        session.commit()
        raise
    row.job_id = job.id
    audit.record(session, user, "drive_started", str(row.id), remote_addr, job_id=job.id, profile_id=body.profile_id, version=version,
                 iterations=body.iterations, model_only=body.model_only, **audit_details)  # fmt: skip
    session.commit()
    return row


def playable(state, session: Session, drive_id: int, profile_id: int | None, version: int, settings) -> tuple[DriveRow, np.ndarray]:
    """The stored drive ``drive_id`` and its samples, for a run of version ``version`` of stored
    profile ``profile_id`` with controller ``settings`` on the console's bench; Invalid (422) at
    ``drive_id`` unless it is done, learnt for that very profile version, on the bench configuration
    version in force, with these controller settings (a drive is only honest where it was learnt)."""
    loc = ["body", "drive_id"]
    row = session.get(DriveRow, drive_id)
    if row is None:
        raise Invalid(loc, f"no drive {drive_id}")
    if row.state != "done":
        raise Invalid(loc, f"drive {drive_id} is {row.state}: only a drive whose iteration is done is played")
    if profile_id is None:
        raise Invalid(loc, "a drive is played with the stored profile it was learnt for: give profile_id, not an inline profile")
    if (row.profile_id, row.profile_version) != (profile_id, version):
        raise Invalid(
            loc,
            f"drive {drive_id} was learnt for version {row.profile_version} of profile {row.profile_id}; "
            f"this run is of version {version} of profile {profile_id}",
        )
    if row.bench_config_version_id != state.config_version_id:
        raise Invalid(
            loc,
            f"drive {drive_id} was learnt on bench configuration version id {row.bench_config_version_id}; "
            f"the bench now runs version id {state.config_version_id}: iterate a new drive",
        )
    if settings.model_dump(mode="json") != row.controller:
        changed = sorted(k for k, v in settings.model_dump(mode="json").items() if row.controller.get(k) != v)
        raise Invalid(["body", "controller"], f"drive {drive_id} was learnt with other controller settings ({', '.join(changed)})")
    return row, read_samples(row).drive_n


def get_drive(session: Session, drive_id: int) -> DriveRow:
    row = session.get(DriveRow, drive_id)
    if row is None:
        raise NotFound(f"no drive {drive_id}")
    return row


def list_all(session: Session, limit: int, offset: int, profile_id: int | None = None) -> list[DriveRow]:
    return list_drives(session, limit, offset, profile_id)


def drive_samples(session: Session, drive_id: int) -> tuple[DriveRow, DriveSamples]:
    """The drive's stored samples; Conflict while it has none (it has not ended)."""
    row = get_drive(session, drive_id)
    samples = read_samples(row)
    if samples is None:
        raise Conflict(f"drive {drive_id} is {row.state}: its samples are stored when it ends")
    return row, samples


def plot_samples(samples: DriveSamples, max_points: int = PLOT_POINTS) -> dict[str, list[float]]:
    """time_s, target_n, drive_n and force_n at the rows that keep each series' extremes (min/max decimation)."""
    columns = np.column_stack([samples.target_n, samples.drive_n, samples.force_n])
    index = minmax_indices(columns, max_points)
    return {
        "time_s": samples.time_s[index].tolist(),
        "target_n": samples.target_n[index].tolist(),
        "drive_n": samples.drive_n[index].tolist(),
        "force_n": samples.force_n[index].tolist(),
    }


def cancel_drive(state, session: Session, user: User, drive_id: int, remote_addr: str = "") -> DriveRow:
    """Stop a live drive iteration (its starter or an admin) before its next repeat; the repeats done stay."""
    return cancel_stored(state, session, user, get_drive(session, drive_id), DRIVES, "drive iteration", remote_addr)


def interrupt_orphans(sessions: sessionmaker) -> list[int]:
    """At start-up: drives the last server left queued or running marked ``interrupted`` (their history stays)."""
    return interrupt_live(sessions, live_drives, DRIVES)
