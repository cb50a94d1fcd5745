"""Runs as a service: the one way a run starts (for an operator and a plan step alike), its
stop and abort, and reading a stored run."""

from __future__ import annotations

import threading
import uuid
from datetime import UTC, datetime
from typing import Annotated, Any

from pydantic import BaseModel, Field, field_validator, model_validator
from sqlalchemy import select
from sqlalchemy.orm import Session

from loadsim import __version__
from loadsim.analysis.drive_iteration import drive_feasibility
from loadsim.analysis.frf import GAIN_TOLERANCE_DB, PHASE_TOLERANCE_DEG, estimate_frf
from loadsim.analysis.load_check import check_with_load
from loadsim.analysis.rendered import load_analysis
from loadsim.channels import CHANNELS, SIGNALS
from loadsim.controller import compensator
from loadsim.jsonsafe import finite_or_none
from loadsim.plans.criteria import MAX_AT_HZ, MAX_RESPONSE_FREQUENCIES, nyquist_problem
from loadsim.profiles import COMPILED_MODELS
from loadsim.profiles import Profile as ProfileBody
from loadsim.runtime.interlocks import LimitError, tightened
from loadsim.runtime.runspec import controller_settings, encode_drive
from loadsim.server import audit, drives
from loadsim.server.bench import require_lease, worker_call, worker_status
from loadsim.server.errors import Conflict, Invalid, NotFound, ServiceError
from loadsim.server.lifecycles import RUNS, advance
from loadsim.server.profiles import check_external_load, load_version
from loadsim.storage.models import Run, RunEvent
from loadsim.storage.traces import Decimated, load_samples, read_decimated

__all__ = ["RESPONSE_AT_HZ", "RunIn", "end_run", "get_run", "list_runs", "run_data", "run_events", "run_frf", "start_run"]

#: Held from the check of the bench's state to the worker's start, so concurrent starts queue.
_STARTING = threading.Lock()

ResponseHz = Annotated[float, Field(gt=0, lt=MAX_AT_HZ, allow_inf_nan=False)]
RESPONSE_AT_HZ = (
    f"the frequencies (Hz, above 0 and below the Nyquist frequency of the run's record, half its rate: 500 at 1 kHz, "
    f"{MAX_AT_HZ:g} at the fastest loop) at which a swept "
    "(chirp or multisine) run's tracking response is reported as gain_db_at_hz / phase_deg_at_hz in its metrics; "
    "sorted, each once (no response for a run that does not sweep, nor at any of them if one lies outside the band it estimates)"
)


class RunIn(BaseModel):
    profile_id: int | None = Field(None, ge=1, le=2**31 - 1, description="a stored profile (its latest version)")
    profile: ProfileBody | None = Field(None, description="or an inline profile")
    controller: dict[str, Any] = Field(default_factory=dict, description="overrides of the bench's controller section")
    limits: dict[str, float] = Field(default_factory=dict, description="interlock limits that only tighten the bench's")
    allow_saturation: bool = Field(False, description="run even though the feasibility check flags saturation (audited)")
    response_at_hz: list[ResponseHz] = Field(default_factory=list, max_length=MAX_RESPONSE_FREQUENCIES, description=RESPONSE_AT_HZ)
    drive_id: int | None = Field(
        None,
        ge=1,
        le=2**31 - 1,
        description="a stored drive to play: the loop follows it while the target stays the profile's reference. It must be done, "
        "learnt for the profile's latest version (profile_id), on the bench configuration version in force, with the run's "
        "controller settings and no online compensator; else 422 naming drive_id (or controller)",
    )

    @field_validator("response_at_hz")
    @classmethod
    def _sorted_once(cls, freqs_hz: list[float]) -> list[float]:
        return sorted(set(freqs_hz))

    @model_validator(mode="after")
    def _one_profile(self):
        if (self.profile_id is None) == (self.profile is None):
            raise ValueError("give exactly one of profile_id and profile")
        return self


def get_run(session, run_id: str) -> Run:
    """The stored run, or NotFound."""
    run = session.get(Run, run_id)
    if run is None:
        raise NotFound(f"no run {run_id}")
    return run


def list_runs(session: Session, state: str | None, profile_name: str | None, limit: int, offset: int) -> list[Run]:
    """Stored runs, newest first; only those in ``state``, only those whose profile's name contains ``profile_name``."""
    query = select(Run).order_by(Run.created_at.desc())
    if state:
        query = query.where(Run.state == state)
    if profile_name:
        query = query.where(Run.profile_name.contains(profile_name))
    return list(session.scalars(query.limit(limit).offset(offset)))


def run_data(
    session: Session, run_id: str, names: list[str] | None, max_points: int, start_s: float | None, end_s: float | None
) -> Decimated:
    """A stored run's channels ``names`` (None: all) within [start_s, end_s], min/max decimated per
    channel to at most ``max_points`` times (see :func:`loadsim.storage.traces.read_decimated`)."""
    run = get_run(session, run_id)
    names = names or list(SIGNALS)
    unknown = [n for n in names if n not in SIGNALS]
    if unknown:
        raise Invalid(["query", "channels"], f"unknown channels {unknown}; channels are {list(SIGNALS)}")
    if max_points < 2 * len(names):
        raise Invalid(["query", "max_points"], f"at least 2 per channel asked for: {2 * len(names)} for {len(names)} channels")
    if start_s is not None and end_s is not None and end_s < start_s:
        raise Invalid(["query", "end_s"], f"end_s {end_s:g} is before start_s {start_s:g}")
    return read_decimated(session.get_bind(), run.id, run.period_s, names, max_points, start_s, end_s)


def run_events(session: Session, run_id: str) -> list[dict]:
    """A stored run's events in order, each its body with its kind, tick and time in the run."""
    run = get_run(session, run_id)
    rows = session.scalars(select(RunEvent).where(RunEvent.run_id == run.id).order_by(RunEvent.id))
    return [{**e.body, "tick": e.tick, "time_s": None if e.tick is None else e.tick * run.period_s, "kind": e.kind} for e in rows]


def run_frf(session: Session, run_id: str, input: str, output: str) -> dict:
    """The measured frequency response from channel ``input`` to ``output`` of a stored run, with its dual-ten frequencies."""
    run = get_run(session, run_id)
    for where, name in (("input", input), ("output", output)):
        if name not in SIGNALS:
            raise Invalid(["query", where], f"unknown channel {name!r}")
    _, rows = load_samples(session.get_bind(), run.id)
    response = estimate_frf(rows[:, SIGNALS.index(input)], rows[:, SIGNALS.index(output)], run.period_s)
    dual = response.dual_ten_hz()
    return {
        "input": input, "output": output, **response.as_dict(),
        "dual_ten_magnitude_hz": dual.magnitude_hz, "dual_ten_phase_hz": dual.phase_hz,
        "gain_tolerance_db": GAIN_TOLERANCE_DB, "phase_tolerance_deg": PHASE_TOLERANCE_DEG,
    }  # fmt: skip


def refuse_unstable_load(bench, load) -> None:
    """Invalid (naming the virtual load) when the loop it closes with the bench has too little margin."""
    verdict = load_analysis(bench, load).margins
    if not verdict.accepted:
        raise Invalid(
            ["body", "profile", "virtual_load"],
            f"the virtual load's loop with the bench has too little margin: {verdict.reason}",
            "value_error.virtual_load_margin",
            margins=finite_or_none(verdict.as_dict()),
        )


def checked_external_load(bench, profile: ProfileBody):
    """``profile`` with its load that is not compiled checked (Invalid naming the field) and an
    FMU's file pinned by SHA-256, so that the run's record names the very file it ran; and its
    feasibility (:func:`~loadsim.server.profiles.check_external_load`)."""
    info, check = check_external_load(bench, profile)
    if profile.virtual_load.model == "fmu":
        profile = profile.model_copy(update={"virtual_load": profile.virtual_load.model_copy(update={"sha256": info["sha256"]})})
    return profile, check


def _compensation(state, session, body: RunIn, version_number: int | None, run_bench, profile: ProfileBody) -> tuple[dict, Any]:
    """The run's compensator record as it starts (its final state comes with its end) and the
    drive it plays (None: none). Invalid naming the field for a drive that does not fit the run
    (:func:`loadsim.server.drives.playable`), beside an online compensator, or whose own
    saturation check fails (compensation cannot beat the valve) unless saturation is allowed."""
    method = compensator.method(run_bench.controller)
    if body.drive_id is None:
        settings = compensator.settings_of(run_bench.controller, method)
        return {"method": method, "settings": settings, "drive_id": None, "drive_iteration": None, "final": None}, None
    row, drive = drives.playable(state, session, body.drive_id, body.profile_id, version_number, run_bench.controller)
    if method != "none":
        raise Invalid(["body", "controller"], "a run playing a drive runs no online compensator: switch it off")
    check = drive_feasibility(run_bench, profile, drive)
    if not check.feasible and not body.allow_saturation:
        raise Invalid(
            ["body", "drive_id"], "the drive saturates the valve; iterate another or set allow_saturation", "value_error.saturation",
            **check.summary(),
        )  # fmt: skip
    record = {"method": "drive", "settings": None, "drive_id": row.id, "drive_iteration": row.final["kept_index"], "final": None}
    return {**record, "drive_saturation": finite_or_none(check.summary())}, drive


def start_run(state, session, user, body: RunIn, remote_addr: str = "", **audit_details) -> Run:
    """Start a run as ``user`` (who must hold the lease): feasibility, limits, audit, worker.

    The one way a run starts, for an operator's request and for a plan's step alike; refusals
    are Conflict (lease, bench), NotFound (profile) and Invalid (limits, controller, saturation,
    a drive that does not fit the run).
    """
    require_lease(state, user)
    version_id = version_number = None
    if body.profile_id is not None:
        _, version = load_version(session, body.profile_id)
        profile, version_id, version_number = ProfileBody.model_validate(version.body), version.id, version.version
    else:
        profile = body.profile
    try:
        tightened(state.bench.interlocks, body.limits)
    except LimitError as exc:
        raise Invalid(["body", "limits"], str(exc)) from None
    settings = controller_settings(state.bench, body.controller)
    compensator.refuse_inapplicable(profile, settings)
    for i, freq_hz in enumerate(body.response_at_hz):
        if problem := nyquist_problem(freq_hz, settings.period_s):
            raise Invalid(["body", "response_at_hz", i], problem)
    run_bench = state.bench.model_copy(update={"controller": settings})  # the check's bench when nothing is overridden
    check = None
    if profile.virtual_load is not None and profile.virtual_load.model not in COMPILED_MODELS:
        profile, check = checked_external_load(run_bench, profile)
    elif profile.virtual_load is not None:
        refuse_unstable_load(run_bench, profile.virtual_load)
    if profile.mode == "force":
        check = check or check_with_load(run_bench, profile)
        if not check.feasible and not body.allow_saturation:
            raise Invalid(
                ["body", "profile"],
                "the profile saturates the valve; fix it or set allow_saturation",
                "value_error.saturation",
                **check.summary(),
            )
    record, drive = _compensation(state, session, body, version_number, run_bench, profile)
    with _STARTING:  # the bench's state, read from the worker, holds until its start: no phantom runs
        busy = worker_status(state).state
        if busy not in ("idle", "armed"):
            raise Conflict(f"the bench is {busy}")
        run_id = uuid.uuid4().hex
        run = Run(
            id=run_id,
            bench_id=state.bench_id,
            bench_config_version_id=state.config_version_id,
            profile_version_id=version_id,
            operator_id=user.id,
            state="pending",
            profile_name=profile.name,
            bench_snapshot=state.bench.model_dump(mode="json"),
            controller=settings.model_dump(mode="json"),
            profile_snapshot=profile.model_dump(mode="json"),
            limits=body.limits,
            allow_saturation=body.allow_saturation,
            period_s=state.bench.controller.period_s,
            channels=list(CHANNELS),
            journal_path=str(state.settings.journal_dir / f"{run_id}.journal"),
            software_version=__version__,
            response_at_hz=body.response_at_hz,
            compensator=record,
        )
        session.add(run)
        session.commit()
        spec = {"run_id": run.id, "profile": run.profile_snapshot, "controller": body.controller, "limits": body.limits}
        if drive is not None:
            spec.update(drive_id=body.drive_id, drive=encode_drive(drive))
        try:
            worker_call(state, "start", run=spec)
        except ServiceError:
            session.delete(run)  # the worker refused it: no run took place
            session.commit()
            raise
        advance(run, RUNS, "start")
        run.started_at = datetime.now(UTC)
        audit.record(
            session, user, "run_started", run.id, remote_addr, allow_saturation=body.allow_saturation, profile=profile.name,
            drive_id=body.drive_id, **audit_details
        )  # fmt: skip
        session.commit()
        # Only now may the recorder finish it: a run shorter than a status poll cannot end before it is running.
        state.recorder.begin(run.id)
    return run


def end_run(state, session, user, run_id: str, command: str, remote_addr: str = "") -> dict:
    """Stop or abort (``command``) a stored running run; the worker decides whether it is still
    its run (the server's view of the worker lags by up to a heartbeat period)."""
    run = get_run(session, run_id)
    if run.state != "running":
        raise Conflict(f"run {run_id} is not running")
    result = worker_call(state, command, run_id=run_id)
    audit.record(session, user, f"run_{command}", run_id, remote_addr)
    session.commit()
    return result
