"""Run metrics: the figures a record is graded by (tracking error, saturation, dual-ten).

Every key :func:`run_metrics` returns is a row of :mod:`loadsim.analysis.metric_registry`.
"""

from __future__ import annotations

import numpy as np

from loadsim.analysis.frf import estimate_frf
from loadsim.analysis.records import Record
from loadsim.profiles import ChirpSegment, MultisineSegment, Profile

__all__ = ["excitation_band_hz", "run_metrics"]


def excitation_band_hz(profile: Profile) -> tuple[float, float] | None:
    """The frequency band a chirp or multisine force reference sweeps, or None."""
    if profile.mode != "force":
        return None
    freqs: list[float] = []
    for segment in profile.reference:
        if isinstance(segment, ChirpSegment):
            freqs += [segment.start_hz, segment.end_hz]
        elif isinstance(segment, MultisineSegment):
            freqs += [c.freq_hz for c in segment.components]
    return (min(freqs), max(freqs)) if freqs else None


def _key(freq_hz: float) -> str:
    return f"{freq_hz:g}"


def run_metrics(
    record: Record,
    max_command_v: float,
    open_loop: bool = False,
    band_hz: tuple[float, float] | None = None,
    at_hz: tuple[float, ...] = (),
) -> dict:
    """Metrics of a record; with ``band_hz`` (a swept reference) also its tracking response.

    Force-error metrics are None for open-loop records, whose reference is a command in V.
    """
    force = record.channel("force_n")
    command = record.channel("command_v")
    metrics: dict = {
        "rms_error_n": None,
        "max_abs_error_n": None,
        "saturated_fraction": float(np.mean(np.abs(command) >= max_command_v * (1 - 1e-6))),
        "peak_force_n": float(np.max(np.abs(force))),
        "duration_s": record.duration_s,
        "samples": len(record),
    }
    if not open_loop:
        error = record.channel("force_ref_n") - force
        metrics["rms_error_n"] = float(np.sqrt(np.mean(error**2)))
        metrics["max_abs_error_n"] = float(np.max(np.abs(error)))
    if band_hz is not None and not open_loop:
        response = estimate_frf(record.channel("force_ref_n"), force, record.period_s, band_hz=band_hz)
        dual = response.dual_ten_hz()
        metrics["dual_ten_magnitude_hz"] = dual.magnitude_hz
        metrics["dual_ten_phase_hz"] = dual.phase_hz
        metrics["dual_ten_bandwidth_hz"] = min(dual.magnitude_hz, dual.phase_hz)
        if at_hz:
            gain_db, phase_deg = response.at(np.asarray(at_hz))
            metrics["gain_db_at_hz"] = {_key(f): float(g) for f, g in zip(at_hz, gain_db)}
            metrics["phase_deg_at_hz"] = {_key(f): float(p) for f, p in zip(at_hz, phase_deg)}
    return metrics
