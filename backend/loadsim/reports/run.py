"""A run's report sections, from its stored row and samples: summary, metrics, settings, the
virtual load, the compensator, plots, frequency response, load locus, events and timing.

The time plots show the samples decimated exactly as ``GET /runs/{id}/data`` with every
channel and the same ``max_points`` (:func:`loadsim.storage.traces.decimate`: every signal
keeps its own minimum and maximum of every bucket), so a plot and that endpoint give the same
numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

import loadsim
from loadsim.analysis.frf import GAIN_TOLERANCE_DB, PHASE_TOLERANCE_DEG, estimate_frf
from loadsim.analysis.metric_registry import METRICS, metric
from loadsim.analysis.metrics import excitation_band_hz
from loadsim.channels import SIGNALS, UNITS
from loadsim.errors import ConfigError
from loadsim.exports.metadata import STREAM_COUNTS, run_load, utc_text
from loadsim.physics.bench import BenchConfig
from loadsim.physics.saturation import saturation_curves
from loadsim.profiles import Profile, sample_count
from loadsim.reports.compensator import compensator_section
from loadsim.reports.page import Fragment, figure, json_block, paragraph, table
from loadsim.storage.models import BenchConfigVersion, Run, RunEvent, User
from loadsim.storage.traces import decimate, load_samples

__all__ = ["DEFAULT_MAX_POINTS", "MIN_MAX_POINTS", "actuator_force_n", "run_sections"]

#: Points per time plot: the default of ``GET /runs/{id}/data``.
DEFAULT_MAX_POINTS = 2000
#: The fewest points per time plot: a minimum and a maximum of every signal (one bucket).
MIN_MAX_POINTS = 2 * len(SIGNALS)
_NO_SAMPLES = "No samples were stored for this run."


def _line(x, y, name: str, meta: str, **extra) -> dict:
    """A line trace; ``meta`` names the channel (or derived quantity) it shows."""
    return {
        "type": "scatter",
        "mode": "lines",
        "name": name,
        "meta": meta,
        "x": np.asarray(x).tolist(),
        "y": np.asarray(y).tolist(),
        **extra,
    }


def _layout(y_title: str, x_title: str = "time (s)", **extra) -> dict:
    return {
        "margin": {"l": 70, "r": 20, "t": 20, "b": 50},
        "xaxis": {"title": {"text": x_title}},
        "yaxis": {"title": {"text": y_title}},
        "legend": {"orientation": "h", "y": -0.2},
        **extra,
    }


def _labelled(name: str, label: str) -> str:
    return f"{label} ({UNITS[name]})"


def _time_plots(run: Run, profile: Profile, bench: BenchConfig, time_s, channels: dict[str, np.ndarray], level: int) -> list[Fragment]:
    open_loop = profile.mode == "open_loop"
    lines = {name: _line(time_s, channels[name], label, name) for name, label in (
        ("force_ref_n", "command reference (V)" if open_loop else "force reference"), ("force_n", "force"),
        ("command_v", "command"), ("spool_v", "spool"), ("test_position_mm", "position"),
        ("test_velocity_est_mm_s", "estimated speed"), ("pressure_a_mpa", "chamber A"), ("pressure_b_mpa", "chamber B"),
    )}  # fmt: skip
    max_v = bench.valve.max_command_v
    band = [
        {"type": "rect", "xref": "paper", "x0": 0, "x1": 1, "y0": -max_v, "y1": max_v, "fillcolor": "rgba(0,128,0,0.06)", "line": {"width": 0}, "layer": "below"},
        *({"type": "line", "xref": "paper", "x0": 0, "x1": 1, "y0": v, "y1": v, "line": {"dash": "dash", "color": "firebrick", "width": 1}} for v in (-max_v, max_v)),
    ]  # fmt: skip
    force = [lines["force_n"]] if open_loop else [lines["force_ref_n"], lines["force_n"]]
    valve = [lines["command_v"], lines["spool_v"], *([lines["force_ref_n"]] if open_loop else [])]
    motion = [lines["test_position_mm"], {**lines["test_velocity_est_mm_s"], "yaxis": "y2"}]
    second_axis = {
        "yaxis2": {"title": {"text": "estimated speed (mm/s)"}, "overlaying": "y", "side": "right"},
        "margin": {"l": 70, "r": 70, "t": 20, "b": 50},
    }
    plots = [
        ("Force tracking", "force", force, _layout("force (N)")),
        ("Valve command and spool", "valve", valve, _layout("volts (V)", shapes=band, annotations=[{
            "xref": "paper", "x": 1, "y": max_v, "text": f"±{max_v:g} V saturation", "showarrow": False, "yanchor": "bottom", "xanchor": "right"}])),
        ("Test-article motion", "motion", motion, _layout(_labelled("test_position_mm", "position"), **second_axis)),
        ("Chamber pressures", "pressures", [lines["pressure_a_mpa"], lines["pressure_b_mpa"]], _layout("pressure (MPa)")),
    ]  # fmt: skip
    if not open_loop:
        error = _line(time_s, channels["force_ref_n"] - channels["force_n"], "force error", "force_error_n")
        plots.insert(1, ("Force error", "error", [error], _layout("reference - force (N)")))
    return [Fragment(title, figure(f"{run.id}-{key}", traces, layout), level) for title, key, traces, layout in plots]


def _frequency_response(run: Run, profile: Profile, rows: np.ndarray, band_hz: tuple[float, float], level: int) -> Fragment:
    part = rows[: sample_count(profile, run.period_s)]
    try:
        response = estimate_frf(part[:, SIGNALS.index("force_ref_n")], part[:, SIGNALS.index("force_n")], run.period_s, band_hz=band_hz)
    except ConfigError as exc:
        return Fragment("Frequency response", paragraph(f"No frequency response: {exc}"), level)
    freq = response.freq_hz
    traces = [
        _line(freq, response.gain_db, "gain", "gain_db"),
        _line(freq, response.phase_deg, "phase", "phase_deg", yaxis="y2"),
    ]
    shapes = [
        {"type": "rect", "xref": "paper", "x0": 0, "x1": 1, "yref": axis, "y0": -limit, "y1": limit, "fillcolor": "rgba(0,128,0,0.1)", "line": {"width": 0}, "layer": "below"}
        for axis, limit in (("y", GAIN_TOLERANCE_DB), ("y2", PHASE_TOLERANCE_DEG))
    ]  # fmt: skip
    try:
        dual = response.dual_ten_hz()
    except ConfigError as exc:
        summary = paragraph(f"No dual-ten bandwidth: {exc}")
    else:
        for freq_hz, axis in ((dual.magnitude_hz, "y"), (dual.phase_hz, "y2")):
            shapes.append(
                {
                    "type": "line",
                    "x0": freq_hz,
                    "x1": freq_hz,
                    "yref": f"{axis} domain",
                    "y0": 0,
                    "y1": 1,
                    "line": {"dash": "dot", "color": "firebrick"},
                }
            )
        summary = table([
            ("dual-ten magnitude (Hz)", dual.magnitude_hz, "limited by the band" if dual.magnitude_limited_by_band else ""),
            ("dual-ten phase (Hz)", dual.phase_hz, "limited by the band" if dual.phase_limited_by_band else ""),
            ("dual-ten bandwidth (Hz)", min(dual.magnitude_hz, dual.phase_hz), ""),
        ], header=("", "value", "note"))  # fmt: skip
    layout = _layout("gain (dB)", "frequency (Hz)", shapes=shapes)
    layout["xaxis"].update(type="log", anchor="y2")
    layout["yaxis"]["domain"] = [0.55, 1]
    layout["yaxis2"] = {"title": {"text": "phase (deg)"}, "domain": [0, 0.45], "anchor": "x"}
    note = paragraph(
        f"Force over force reference, {band_hz[0]:g} to {band_hz[1]:g} Hz (the profile's sweep); shaded: the dual-ten band "
        f"(±{GAIN_TOLERANCE_DB:g} dB, ±{PHASE_TOLERANCE_DEG:g} deg); dotted: where the response leaves it."
    )
    return Fragment("Frequency response", note + figure(f"{run.id}-frf", traces, layout) + summary, level)


def _load_locus(run: Run, bench: BenchConfig, channels: dict[str, np.ndarray], level: int) -> Fragment:
    curves = saturation_curves(bench)
    traces = [
        _line(curves["force_n"], curves["extension_speed_mm_s"], "extension saturation", "extension_speed_mm_s"),
        _line(curves["force_n"], curves["retraction_speed_mm_s"], "retraction saturation", "retraction_speed_mm_s"),
        _line(
            actuator_force_n(bench, channels), channels["load_velocity_mm_s"], "measured", "load_locus", mode="markers", marker={"size": 3}
        ),
    ]
    note = paragraph(
        "Actuator force from the chamber pressures (p_A A_A - p_B A_B) against load-piston speed; the curves bound the speed"
        " the fully open valve gives at each actuator force."
    )
    return Fragment("Load locus", note + figure(f"{run.id}-locus", traces, _layout("load-piston speed (mm/s)", "force (N)")), level)


def actuator_force_n(bench: BenchConfig, channels: dict[str, np.ndarray]) -> np.ndarray:
    """The hydraulic force on the load piston, from the measured chamber pressures (MPa x mm^2 = N)."""
    return channels["pressure_a_mpa"] * bench.area_a_mm2 - channels["pressure_b_mpa"] * bench.area_b_mm2


def _metric_rows(metrics: dict) -> list[tuple]:
    """(metric, value, unit, description) rows in the registry's order; one row per frequency of an at-Hz metric."""
    rows = []
    for entry in METRICS:
        if entry.name not in metrics:
            continue
        value = metrics[entry.name]
        if isinstance(value, dict):
            rows += [(f"{entry.name}[{key}]", item, entry.unit, entry.description) for key, item in value.items()]
        else:
            rows.append((entry.name, value, entry.unit, entry.description))
    return rows


def _summary(session: Session, run: Run, profile: Profile, level: int) -> Fragment:
    operator = session.get(User, run.operator_id) if run.operator_id is not None else None
    config_version = session.scalar(select(BenchConfigVersion.version).where(BenchConfigVersion.id == run.bench_config_version_id))
    rows = [
        ("run", run.id), ("profile", run.profile_name), ("mode", profile.mode), ("state", run.state),
        ("operator", operator.username if operator else "none"),
        ("created at", utc_text(run.created_at)), ("started at", utc_text(run.started_at) or "not started"),
        ("ended at", utc_text(run.ended_at) or "not ended"),
        ("duration (s)", run.duration_s), ("samples", run.samples), ("period (s)", run.period_s),
        ("trip cause", run.trip_cause or "none"), ("saturation allowed", "yes" if run.allow_saturation else "no"),
        ("bench configuration", f"version {config_version} (id {run.bench_config_version_id})"),
        ("loadsim version (run)", run.software_version or "not recorded"),
        ("loadsim version (this report)", loadsim.__version__),
    ]  # fmt: skip
    load = profile.virtual_load
    if load is not None:
        rows.append(("virtual load", load.model))
    if load is not None and load.model == "fmu":
        rows.append(("FMU", f"{Path(load.path).name}, SHA-256 {load.sha256 or 'not recorded'}"))
    stream = (run.timing or {}).get("virtual_load") or {}
    if stream.get("model") == "stream":
        rows.append(("stream (frames, dropped, malformed, lost, late)", ", ".join(str(stream[key]) for key in STREAM_COUNTS)))
        rows.append(("stream's longest gap (s)", stream["max_gap_s"]))
    return Fragment("Run summary", table(rows), level)


def _load_analysis(analysis: dict | None) -> list[tuple]:
    """The rows of a virtual load's analysis before its run (none without one)."""
    if analysis is None:
        return []
    margins, band = analysis["margins"], analysis["rendered_dual_ten_hz"] or {}
    verdict = "accepted" if margins["accepted"] else f"refused: {margins['reason']}"
    return [
        ("gain margin of the load loop (dB)", margins["gain_margin_db"]), ("phase margin of the load loop (deg)", margins["phase_margin_deg"]),
        ("gain crossover (Hz)", margins["gain_crossover_hz"]), ("static loop gain k / k_article", margins["static_loop_gain"]),
        ("stable", "yes" if margins["stable"] else "no"), ("verdict", verdict),
        ("rendered dual-ten, 1 dB (Hz)", band.get("gain_hz")), ("rendered dual-ten, 10 deg (Hz)", band.get("phase_hz")),
        ("rendered dual-ten, both (Hz)", band.get("combined_hz")),
    ]  # fmt: skip


def _virtual_load(load: dict, level: int) -> Fragment:
    """The run's virtual load (:func:`loadsim.exports.metadata.run_load`): its parameters, the
    analysis it was admitted by, and what the run measured of it."""
    scalars = [(name, value) for name, value in load["parameters"].items() if not isinstance(value, list | dict)]
    tables = {name: value for name, value in load["parameters"].items() if isinstance(value, list | dict)}
    analysis = _load_analysis(load["analysis"])
    measured = [(name, value, metric(name).unit) for name, value in load["measured"].items()]
    body = (
        f"<h4>Model: {load['model']}</h4>" + table(scalars, header=("parameter", "value"))
        + "".join(json_block(value, f"{name} (JSON)") for name, value in tables.items())
        + "<h4>Analysis before the run (the run's bench and controller)</h4>"
        + (table(analysis) if analysis else paragraph("A load evaluated outside the compiled step (an FMU, a stream) has no linear analysis."))
        + "<h4>Measured</h4>"
        + (table(measured, header=("metric", "value", "unit")) if measured else paragraph("No rendered-stiffness metrics were measured."))
    )  # fmt: skip
    return Fragment("Virtual load", body, level)


def _events(session: Session, run: Run, level: int) -> Fragment:
    events = session.scalars(select(RunEvent).where(RunEvent.run_id == run.id).order_by(RunEvent.id)).all()
    if not events:
        return Fragment("Events", paragraph("No events were recorded."), level)
    rows = [
        (None if e.tick is None else e.tick * run.period_s, e.kind, {k: v for k, v in e.body.items() if k not in ("kind", "run_tick")})
        for e in events
    ]
    return Fragment("Events", table(rows, header=("time (s)", "kind", "details")), level)


def run_sections(session: Session, run: Run, max_points: int = DEFAULT_MAX_POINTS, level: int = 2) -> list[Fragment]:
    """Every section of a run's report, headings at ``level``; time plots decimated to ``max_points``."""
    profile = Profile.model_validate(run.profile_snapshot)
    bench = BenchConfig.model_validate(run.bench_snapshot)
    ticks, rows = load_samples(session.get_bind(), run.id)
    sections = [
        _summary(session, run, profile, level),
        Fragment(
            "Metrics",
            table(_metric_rows(run.metrics), header=("metric", "value", "unit", "meaning")) if run.metrics else paragraph("No metrics: too few samples."),
            level,
        ),
        Fragment("Bench and controller", (
            "<h4>Controller</h4>" + table(sorted(run.controller.items()))
            + "<h4>Controller changes during the run</h4>"
            + (table([(c["time_s"], c["user"], c["change"]) for c in run.settings_history], header=("time (s)", "user", "change"))
               if run.settings_history else paragraph("None."))
            + "<h4>Interlock limits (tightened)</h4>"
            + (table(sorted(run.limits.items())) if run.limits else paragraph("The bench's own."))
            + json_block(run.bench_snapshot, "Bench configuration (JSON)") + json_block(run.profile_snapshot, "Profile (JSON)")
        ), level),
    ]  # fmt: skip
    load = run_load(run)
    if load is not None:
        sections.append(_virtual_load(load, level))
    if len(ticks):
        shown = decimate(ticks, rows, run.period_s, SIGNALS, max_points)
        compensated = compensator_section(run, profile, bench, rows, shown.time_s, shown.channels, level)
        sections += [compensated] if compensated is not None else []
        sections += _time_plots(run, profile, bench, shown.time_s, shown.channels, level)
        band_hz = excitation_band_hz(profile)
        if band_hz is not None:
            sections.append(_frequency_response(run, profile, rows, band_hz, level))
        sections.append(_load_locus(run, bench, shown.channels, level))
    else:
        sections.append(Fragment("Plots", paragraph(_NO_SAMPLES), level))
    sections.append(_events(session, run, level))
    sections.append(Fragment("Timing", table(sorted(run.timing.items())) if run.timing else paragraph("No timing was recorded."), level))
    return sections
