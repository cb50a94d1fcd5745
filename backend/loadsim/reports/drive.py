"""A drive's report sections, from its stored row and samples: what it compensates and on what, its
final figures (the drive's own saturation margin among them), the iteration history with the error
per repeat, the responses it was learnt through, the target against the last kept force and the
drive against the target."""

from __future__ import annotations

import numpy as np

from loadsim.reports.page import Fragment, figure, json_block, paragraph, plot_layout, table
from loadsim.storage.drives import DriveSamples
from loadsim.storage.models import DriveRow
from loadsim.storage.traces import minmax_indices

__all__ = ["drive_sections"]


def _overview(row: DriveRow) -> Fragment:
    rows = [
        ("drive", row.id), ("profile", f"{row.profile_name} (id {row.profile_id}, version {row.profile_version})"),
        ("bench configuration version id", row.bench_config_version_id), ("method", row.method),
        ("learnt on", "the noise-free model alone" if row.model_only else "the simulated bench (sensor noise, reseeded per repeat)"),
        ("repeats asked for", row.max_iterations), ("target rms error (N)", row.target_rms_n or None), ("state", row.state),
        ("started by", row.created_by_name), ("created at", row.created_at), ("started at", row.started_at), ("ended at", row.ended_at),
    ]  # fmt: skip
    if row.error:
        rows.append(("error", row.error))
    html = paragraph("A drive is not a version of the profile: a plan or a run of the profile does not play it.")
    return Fragment("Drive", html + table(rows) + json_block(row.controller, "controller settings"))


def _final(final: dict) -> Fragment:
    check = final["drive_saturation"]
    rows = [
        ("rms error (N)", final["rms_error_n"]), ("first repeat's rms error (N)", final["initial_rms_error_n"]),
        ("reduction", final["reduction"]), ("max abs error (N)", final["max_abs_error_n"]),
        ("noise floor (N)", final["noise_floor_n"]), ("kept repeat", final["kept_index"]),
        ("repeats run / kept", f"{final['iterations_run']} / {final['iterations_kept']}"), ("stopped", final["stopped"]),
        ("valve saturated in the kept repeat", final["saturated"]),
        ("drive's own saturation check", "feasible" if check["feasible"] else f"{len(check['violations'])} violation(s)"),
        ("drive's own saturation margin", check["min_margin"]),
    ]  # fmt: skip
    return Fragment("Final figures", table(rows))


def _history(history: list[dict]) -> list[Fragment]:
    rows = [
        (h["index"], h["rms_error_n"], h["max_abs_error_n"], h["gain"], "kept" if h["accepted"] else f"refused: {h['reason']}")
        for h in history
    ]
    bars = [{
        "type": "bar", "x": [h["index"] for h in history], "y": [h["rms_error_n"] for h in history],
        "marker": {"color": ["seagreen" if h["accepted"] else "firebrick" for h in history]}, "name": "rms error",
    }]  # fmt: skip
    plot = figure("drive-error", bars, plot_layout("repeat", "rms error (N)", yaxis={"title": {"text": "rms error (N)"}, "type": "log"}))
    fragments = [Fragment("Iteration history", table(rows, ("repeat", "rms error N", "max abs error N", "gain", "result")) + plot)]
    learnt = [h for h in history if h.get("frf")]
    if learnt:
        magnitude = [
            {"type": "scatter", "x": h["frf"]["freq_hz"], "y": h["frf"]["magnitude"], "name": f"repeat {h['index']}"} for h in learnt
        ]
        phase = [{"type": "scatter", "x": h["frf"]["freq_hz"], "y": h["frf"]["phase_deg"], "name": f"repeat {h['index']}"} for h in learnt]
        coherence = [
            {"type": "scatter", "x": h["frf"]["freq_hz"], "y": h["frf"]["coherence"], "name": f"repeat {h['index']}"} for h in learnt
        ]
        log_x = {"title": {"text": "frequency (Hz)"}, "type": "log"}
        html = paragraph("Force over drive as each repeat's drive was learnt through it: the model's, blended with the response "
                         "measured over the repeats before where their coherence says it is known (coherence 0: the model's alone).")  # fmt: skip
        html += figure("drive-frf-magnitude", magnitude, plot_layout("frequency (Hz)", "magnitude", xaxis=log_x))
        html += figure("drive-frf-phase", phase, plot_layout("frequency (Hz)", "phase (deg)", xaxis=log_x))
        html += figure("drive-frf-coherence", coherence, plot_layout("frequency (Hz)", "coherence", xaxis=log_x))
        fragments.append(Fragment("Responses learnt through", html))
    return fragments


def _plots(samples: DriveSamples, max_points: int) -> Fragment:
    index = minmax_indices(np.column_stack([samples.target_n, samples.drive_n, samples.force_n]), max_points)
    t = samples.time_s[index].tolist()

    def line(name: str, values: np.ndarray) -> dict:
        return {"type": "scattergl", "mode": "lines", "x": t, "y": values[index].tolist(), "name": name}

    error = samples.target_n - samples.force_n
    html = figure("drive-force", [line("target", samples.target_n), line("force (last kept repeat)", samples.force_n)],
                  plot_layout("time (s)", "force (N)"))  # fmt: skip
    html += figure("drive-error-time", [line("target - force", error)], plot_layout("time (s)", "error (N)"))
    html += figure("drive-drive", [line("target", samples.target_n), line("drive", samples.drive_n)], plot_layout("time (s)", "force (N)"))
    return Fragment("Target, force and drive", html)


def drive_sections(row: DriveRow, samples: DriveSamples | None, max_points: int = 4000) -> list[Fragment]:
    """The report's sections; time plots min/max decimated to ``max_points``."""
    fragments = [_overview(row)]
    if row.final is not None:
        fragments.append(_final(row.final))
    fragments += _history(row.history)
    if samples is not None:
        fragments.append(_plots(samples, max_points))
    return fragments
