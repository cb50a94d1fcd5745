"""The profile library as the services give it: stored profiles and their versions (the shipped
ones read-only), and what is computed of a profile for the page: its samples, its feasibility,
a prediction of its run, each min/max decimated per series for plotting."""

from __future__ import annotations

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from loadsim.analysis.load_check import check_with_load
from loadsim.analysis.metrics import excitation_band_hz, run_metrics, virtual_load_metrics
from loadsim.analysis.predict import predict
from loadsim.analysis.rendered import load_analysis
from loadsim.controller import compensator
from loadsim.jsonsafe import finite_or_none
from loadsim.physics.bench import BenchConfig
from loadsim.physics.saturation import FRICTION_AND_INERTIA_INCLUDED, Feasibility, saturation_curves
from loadsim.profiles import COMPILED_MODELS, sample_profile
from loadsim.profiles import Profile as ProfileBody
from loadsim.runtime.external_load import LoadFault, LoadRefused, open_external
from loadsim.runtime.runspec import controller_settings
from loadsim.server import audit, versions
from loadsim.server.errors import Forbidden, Invalid
from loadsim.server.heavy import heavy
from loadsim.storage.models import Profile, ProfileVersion, User
from loadsim.storage.traces import minmax_indices

__all__ = [
    "PLOT_POINTS",
    "create_profile",
    "feasibility",
    "library_profile",
    "list_profiles",
    "load_version",
    "prediction",
    "profile_versions",
    "sampled",
    "update_profile",
]

#: The most samples of a series given for plotting.
PLOT_POINTS = 2000
#: The channels of a predicted run given for plotting (and its time).
PREDICTED = ("force_ref_n", "force_n", "command_v", "spool_v", "test_position_mm")


def load_version(session: Session, profile_id: int, version: int | None = None) -> tuple[Profile, ProfileVersion]:
    """A stored profile and one of its versions (default the latest); NotFound naming what is missing."""
    return versions.load_version(session, Profile, ProfileVersion.profile_id, profile_id, version, "profile")


def profile_versions(session: Session, profile_id: int) -> list[int]:
    return versions.version_numbers(session, ProfileVersion.profile_id, [profile_id])[profile_id]


def library_profile(session: Session, key: str) -> Profile | None:
    """The stored row of the shipped library's profile ``key`` (e.g. thesis/loading-3kn-5hz), or None."""
    return session.scalar(select(Profile).where(Profile.library_key == key))


def list_profiles(session: Session) -> list[tuple[Profile, ProfileVersion, list[int]]]:
    """Every stored profile with its latest version and its version numbers, the library's first."""
    return versions.latest_versions(session, Profile, ProfileVersion.profile_id, Profile.source, Profile.name)


def create_profile(session: Session, user: User, body: ProfileBody, remote_addr: str) -> tuple[Profile, ProfileVersion]:
    row = Profile(name=body.name, source="user", owner_id=user.id)
    version = versions.create(session, row, ProfileVersion.profile_id, body.model_dump(mode="json"), user.id)
    audit.record(session, user, "profile_created", str(row.id), remote_addr)
    session.commit()
    return row, version


def update_profile(session: Session, user: User, profile_id: int, body: ProfileBody, remote_addr: str) -> tuple[Profile, ProfileVersion]:
    """A new version of a user's profile (versions are never changed); Forbidden for a shipped one."""
    row, _ = load_version(session, profile_id)
    if row.source == "library":
        raise Forbidden("shipped profiles are read-only; create your own copy")
    version = versions.add_version(session, row, ProfileVersion.profile_id, body.name, body.model_dump(mode="json"), user.id)
    audit.record(session, user, "profile_version", str(row.id), remote_addr, version=row.latest_version)
    session.commit()
    return row, version


def _plotted(series: dict[str, np.ndarray], keep: tuple[str, ...]) -> dict[str, np.ndarray]:
    """``series`` at the samples where any of the ``keep`` series has a bucket's minimum or maximum."""
    index = minmax_indices(np.column_stack([series[name] for name in keep]), PLOT_POINTS)
    return {name: values[index] for name, values in series.items()}


def feasibility(bench: BenchConfig, profile: ProfileBody, margin_fraction: float) -> dict:
    """Violations, the load locus (min/max decimated per series) and both saturation curves."""
    if profile.virtual_load is not None and profile.virtual_load.model not in COMPILED_MODELS:
        external, result = check_external_load(bench, profile, margin_fraction)
    else:
        external, result = None, check_with_load(bench, profile, margin_fraction)
    series = {"time_s": result.time_s, "force_n": result.force_n, "speed_mm_s": result.speed_mm_s, "margin": result.margin}
    locus = _plotted(series, ("force_n", "speed_mm_s", "margin"))
    checked = {
        **result.summary(),
        "locus": {name: values.tolist() for name, values in locus.items()},
        "saturation_curves": saturation_curves(bench),
        "friction_and_inertia_included": FRICTION_AND_INERTIA_INCLUDED,
    }
    if external is not None:
        checked["virtual_load"] = {"external": external}
    elif profile.virtual_load is not None:
        checked["virtual_load"] = finite_or_none(load_analysis(bench, profile.virtual_load).as_dict())
    return checked


def opened_external(bench: BenchConfig, load, predicting: bool = False):
    """A load that is not compiled, opened as a run opens it (its file, variables and step cost
    checked at the bench's period; for a prediction, a stream refused); Invalid naming the field
    under ``body.profile.virtual_load``."""
    try:
        return open_external(load, bench.controller.period_s, predicting=predicting)
    except LoadRefused as exc:
        raise Invalid(["body", "profile", "virtual_load", *exc.field], exc.reason, "value_error.virtual_load") from None


def check_external_load(bench: BenchConfig, profile: ProfileBody, margin_fraction: float = 0.0) -> tuple[dict, Feasibility]:
    """What :func:`opened_external` finds (an FMU's name, file hash and step cost, and
    ``planned_force_known``), and the feasibility: an FMU's along its noise-free prediction; a
    stream's, whose force is not known before it runs, and an FMU's that fails on the predicted
    motion (its ``planned_fault`` says how; a run of it trips when it fails), along the profile's
    own reference."""
    external = opened_external(bench, profile.virtual_load)
    try:
        info, checked = external.info(), None
        if profile.virtual_load.model == "fmu":
            try:
                checked = check_with_load(bench, profile, margin_fraction, external)
            except LoadFault as exc:
                info["planned_fault"] = f"on the predicted motion: {exc}"
        info["planned_force_known"] = checked is not None
        return info, check_with_load(bench, profile, margin_fraction) if checked is None else checked
    finally:
        external.close()


def sampled(bench: BenchConfig, profile: ProfileBody) -> dict:
    """The profile sampled at the control period (on a low-priority thread): its reference and the
    test article's set-point, min/max decimated per series, and how many samples the whole profile has."""
    samples = heavy(sample_profile, profile, bench.controller.period_s)
    series = {"time_s": samples.time_s, "reference": samples.reference, "test_position_mm": samples.test_position_mm}
    shown = heavy(_plotted, series, ("reference", "test_position_mm"))
    return {"duration_s": profile.duration_s, "reference_unit": profile.reference_unit, "samples": int(samples.time_s.size), **shown}


def prediction(bench: BenchConfig, profile: ProfileBody, controller: dict | None = None) -> dict:
    """The offline prediction of a run of ``profile`` (on a low-priority thread) with ``controller``'s
    overrides of the bench's controller section, as a run takes them (ConfigError naming the field,
    a compensator that cannot apply too): the metrics it would be graded by, its trace, min/max
    decimated per channel, and amplitude-phase control's report (``compensator``, whether it held
    its gain: :func:`loadsim.controller.compensator.report`; None with it off)."""
    settings = controller_settings(bench, controller or {})
    compensator.refuse_inapplicable(profile, settings)
    bench = bench.model_copy(update={"controller": settings})
    external = None if profile.virtual_load is None else heavy(opened_external, bench, profile.virtual_load, True)
    try:
        record = heavy(predict, bench, profile, external)
    finally:
        if external is not None:
            external.close()
    metrics = heavy(run_metrics, record, bench.valve.max_command_v, profile.mode == "open_loop", excitation_band_hz(profile))
    metrics.update(heavy(virtual_load_metrics, record, profile))
    trace = heavy(_plotted, {name: record.channel(name) for name in ("time_s", *PREDICTED)}, PREDICTED)
    trace = {name: values.tolist() for name, values in trace.items()}
    return {"metrics": metrics, "trace": trace, "compensator": record.meta.get("compensator")}
