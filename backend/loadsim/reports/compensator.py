"""A run report's Compensator section: which compensator ran and its settings, the target against
the drive, the per-cycle errors it is judged by (the first-harmonic error for amplitude-phase
control, the peak and valley errors for peak-valley control) on the noise-free force where the
record has it, and the drive's own saturation margin."""

from __future__ import annotations

import numpy as np

from loadsim.analysis.cycles import cycles, peak_valley_error_pct
from loadsim.analysis.drive_iteration import drive_feasibility
from loadsim.analysis.harmonics import harmonic_error_pct, sine_frequency_hz
from loadsim.analysis.metrics import judged_force
from loadsim.analysis.records import Record
from loadsim.channels import SIGNALS
from loadsim.physics.bench import BenchConfig
from loadsim.profiles import Profile, sample_count
from loadsim.reports.page import Fragment, figure, json_block, paragraph, plot_layout, table
from loadsim.storage.models import Run

__all__ = ["ONLINE", "compensator_section", "online_compensator"]

#: The online compensators: settings key -> (the run record's name, the title shown).
ONLINE = {
    "amplitude_phase_control": ("apc", "amplitude-phase control"),
    "peak_valley_control": ("pvc", "peak-valley control"),
}
_BY_NAME = {name: key for key, (name, _) in ONLINE.items()}


#: What a run's compensator record may name besides the online ones.
_OTHER_TITLES = {"drive": "a stored drive (drive iteration)"}


def _record(run: Run) -> dict | None:
    """The run's own compensator record (which ran, its final state), on runs that carry one and
    ran a compensator (older runs have no record; one that names none is none)."""
    recorded = run.compensator
    return None if recorded is None or recorded["method"] == "none" else recorded


def _switches(run: Run, key: str) -> list[tuple[float, bool]]:
    """(time s, on) of every change of the run's settings history that switched ``key``."""
    switched = []
    for change in run.settings_history or []:
        section = (change.get("change") or {}).get(key)
        if isinstance(section, dict) and "enabled" in section:
            switched.append((float(change["time_s"]), bool(section["enabled"])))
    return switched


def online_compensator(run: Run) -> str | None:
    """The settings key of the online compensator that ran (they are exclusive): the run's record
    names it where it has one; else the one enabled at the start or switched on by a change."""
    recorded = _record(run)
    if recorded is not None:
        return _BY_NAME.get(recorded["method"])
    for key in ONLINE:
        if (run.controller.get(key) or {}).get("enabled") or any(on for _, on in _switches(run, key)):
            return key
    return None


def _cycle_rows(key: str, profile: Profile, period_s: float, target: np.ndarray, force: np.ndarray) -> tuple[list[tuple], str]:
    """(rows per cycle, a note): the first-harmonic error (APC) or the peak and valley errors
    (PVC) of every whole cycle of the profile's sine."""
    freq_hz = sine_frequency_hz(profile)
    if freq_hz is None:
        return [], "No per-cycle figures: the profile is not sines of one frequency."
    blocks = [part for part in cycles(profile, period_s, freq_hz) if part.stop <= min(target.size, force.size)]
    rows = []
    for index, part in enumerate(blocks):
        start_s = part.start * period_s
        if key == "amplitude_phase_control":
            rows.append((index, start_s, harmonic_error_pct(target[part], force[part], period_s, freq_hz)))
        else:
            rows.append((index, start_s, *peak_valley_error_pct(target[part], force[part])))
    return rows, f"Per cycle of {freq_hz:g} Hz, from the first sine sample."


def _cycle_plot(run: Run, key: str, rows: list[tuple]) -> str:
    start_s = [row[1] for row in rows]
    marker = {"mode": "lines+markers"}
    if key == "amplitude_phase_control":
        traces = [
            {
                "type": "scatter",
                "name": "first-harmonic error",
                "meta": "harmonic_error_pct",
                "x": start_s,
                "y": [r[2] for r in rows],
                **marker,
            }
        ]
        y_title = "first-harmonic error (% of the target's)"
    else:
        traces = [
            {"type": "scatter", "name": "peak error", "meta": "peak_error_pct", "x": start_s, "y": [r[2] for r in rows], **marker},
            {"type": "scatter", "name": "valley error", "meta": "valley_error_pct", "x": start_s, "y": [r[3] for r in rows], **marker},
        ]
        y_title = "target - force (% of the amplitude)"
    return figure(f"{run.id}-compensator-cycles", traces, plot_layout("cycle start (s)", y_title))


def _drive_plot(run: Run, time_s: np.ndarray, channels: dict[str, np.ndarray], force_name: str) -> str:
    def line(name: str, label: str) -> dict:
        return {"type": "scatter", "mode": "lines", "name": label, "meta": name, "x": time_s.tolist(), "y": channels[name].tolist()}

    force_label = "force (noise-free)" if force_name == "force_true_n" else "force"
    traces = [line("force_ref_n", "target"), line("drive_n", "drive"), line(force_name, force_label)]
    return figure(f"{run.id}-compensator-drive", traces, plot_layout("time (s)", "force (N)"))


def compensator_section(
    run: Run, profile: Profile, bench: BenchConfig, rows: np.ndarray, shown_time_s: np.ndarray, shown: dict[str, np.ndarray], level: int
) -> Fragment | None:
    """The section, or None when no compensator ran. ``rows`` are the run's stored samples (every
    signal); ``shown_time_s``/``shown`` the same decimated as the report's time plots."""
    recorded = _record(run)
    key = online_compensator(run)
    if key is None and recorded is None:
        return None
    title = ONLINE[key][1] if key is not None else _OTHER_TITLES[recorded["method"]]
    rows = np.asarray(rows, dtype=np.float64)
    n = min(len(rows), sample_count(profile, run.period_s))
    target, drive = rows[:n, SIGNALS.index("force_ref_n")], rows[:n, SIGNALS.index("drive_n")]
    force, force_name = judged_force(Record(run.period_s, rows[:n]))
    overview = [("compensator", title)]
    if key is not None:
        switched = _switches(run, key)
        overview += [
            ("on at the start", "yes" if (run.controller.get(key) or {}).get("enabled") else "no"),
            ("switched during the run", ", ".join(f"{'on' if on else 'off'} at {t:g} s" for t, on in switched) or "never"),
        ]
    overview += [
        ("largest |drive - target| (N)", float(np.max(np.abs(drive - target))) if n else None),
        ("figures judged on", force_name),
        ("noise floor, force sensor 1 sigma (N)", bench.sensors.force_noise_std_n),
    ]
    body = table(overview)
    if key is not None:
        body += f"<h4>Settings at the start</h4>{table(sorted((run.controller.get(key) or {}).items()))}"
    if recorded is not None:
        body += json_block(recorded, "The run's compensator record (JSON)")
    if n == sample_count(profile, run.period_s):  # the whole drive (a run ended early has only part of it)
        feasibility = drive_feasibility(bench, profile, drive)
        body += "<h4>The drive's own saturation check</h4>" + table(
            [("feasible", "yes" if feasibility.feasible else "no"), ("least margin", feasibility.min_margin)]
        )
    if n:
        body += "<h4>Target, drive and force</h4>" + _drive_plot(run, shown_time_s, shown, force_name)
    if key is not None and n:
        cycle_rows, note = _cycle_rows(key, profile, run.period_s, target, force)
        body += "<h4>Error per cycle</h4>" + paragraph(note)
        if cycle_rows:
            header = (
                ("#", "start (s)", "first-harmonic error (%)")
                if key == "amplitude_phase_control"
                else ("#", "start (s)", "peak error (%)", "valley error (%)")
            )
            final = cycle_rows[-1][2:]
            names = header[2:]
            body += table([("first", *cycle_rows[0][2:]), ("last", *final)], header=("cycle", *names))
            body += _cycle_plot(run, key, cycle_rows) + json_block(
                [dict(zip(header, row, strict=True)) for row in cycle_rows], "Every cycle (JSON)"
            )
    return Fragment("Compensator", body, level)
