"""Run metrics: the figures a record is graded by (tracking error, saturation, dual-ten, virtual load).

Every key :func:`run_metrics` returns is a row of :mod:`loadsim.analysis.metric_registry`.
"""

from __future__ import annotations

import numpy as np

from loadsim.analysis.frf import FrequencyResponse, estimate_frf
from loadsim.analysis.harmonics import first_harmonic, motion_frequency_hz
from loadsim.analysis.records import Record
from loadsim.errors import ConfigError
from loadsim.profiles import COMPILED_MODELS, ChirpSegment, MultisineSegment, Profile, sample_profile

__all__ = [
    "judged_force",
    "TRUTH_CHANNELS",
    "excitation_band_hz",
    "on_truth",
    "run_metrics",
    "steady_part",
    "virtual_load_error_n",
    "virtual_load_metrics",
]


def excitation_band_hz(profile: Profile) -> tuple[float, float] | None:
    """The frequency band a chirp or multisine force reference sweeps, or None."""
    return _swept_band_hz(profile.reference) if profile.mode == "force" else None


def _swept_band_hz(segments) -> tuple[float, float] | None:
    """The band the chirp and multisine segments of a channel sweep, or None."""
    freqs: list[float] = []
    for segment in segments:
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

    Force-error metrics are None for open-loop records, whose reference is a command in V;
    ``rms_error_true_n`` is None too for a record without the noise-free force (a real bench's).
    """
    force = record.channel("force_n")
    command = record.channel("command_v")
    metrics: dict = {
        "rms_error_n": None,
        "max_abs_error_n": None,
        "rms_error_true_n": None,
        "saturated_fraction": float(np.mean(np.abs(command) >= max_command_v * (1 - 1e-6))),
        "peak_force_n": float(np.max(np.abs(force))),
        "duration_s": record.duration_s,
        "samples": len(record),
    }
    if not open_loop:
        error = record.channel("force_ref_n") - force
        metrics["rms_error_n"] = float(np.sqrt(np.mean(error**2)))
        metrics["max_abs_error_n"] = float(np.max(np.abs(error)))
        judged, channel = judged_force(record)
        if channel == "force_true_n":
            metrics["rms_error_true_n"] = float(np.sqrt(np.mean((record.channel("force_ref_n") - judged) ** 2)))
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


def steady_part(profile: Profile, period_s: float, samples: int) -> slice:
    """The samples of a record of ``profile`` between its fade-in and its fade-out."""
    start = round(profile.fade_in_s / period_s)
    stop = min(samples, round((profile.duration_s - profile.fade_out_s) / period_s) + 1)
    return slice(start, max(start, stop))


#: The noise-free channels of a simulated record that the virtual-load error is judged on, by
#: the measured channel each stands for (NaN in a real bench's record).
TRUTH_CHANNELS = {"force_n": "force_true_n", "test_position_mm": "test_position_true_mm", "test_velocity_mm_s": "test_velocity_true_mm_s"}


def judged_force(record: Record) -> tuple[np.ndarray, str]:
    """The force that tracking figures are judged on, and its channel: the noise-free
    force_true_n where the record has it throughout (a simulated bench), else the measured
    force_n (a real bench records NaN truth)."""
    true_force = record.channel("force_true_n")
    if np.isfinite(true_force).all():
        return true_force, "force_true_n"
    return record.channel("force_n"), "force_n"


def on_truth(record: Record) -> bool:
    """Whether ``record`` carries the noise-free channels (:data:`TRUTH_CHANNELS`) throughout:
    a simulated bench's record does, a real bench's (NaN) does not."""
    return all(np.isfinite(record.channel(name)).all() for name in TRUTH_CHANNELS.values())


def virtual_load_error_n(record: Record, profile: Profile) -> np.ndarray:
    """The force minus the reference the profile asks for on the article's motion: its own
    reference plus its virtual load evaluated on the recorded motion (not the recorded
    virtual_load_n, which the loop computed from its estimates). Judged on the noise-free
    channels where the record has them (:func:`on_truth`: force_true_n, and the load on
    test_position_true_mm with test_velocity_true_mm_s), else on the measured ones (force_n, and
    the load on test_position_mm, its speed by central differences). A load not compiled (an
    FMU, a stream) cannot be evaluated offline: its recorded virtual_load_n stands in."""
    from loadsim.controller.virtual_load import on_motion  # compiled: imported when a load is evaluated

    n = len(record)
    planned = sample_profile(profile, record.period_s).reference[:n]
    truth = on_truth(record)
    force = record.channel(TRUTH_CHANNELS["force_n"] if truth else "force_n")
    if profile.virtual_load.model not in COMPILED_MODELS:
        load_n = record.channel("virtual_load_n")
    elif truth:
        position, speed = (record.channel(TRUTH_CHANNELS[name]) for name in ("test_position_mm", "test_velocity_mm_s"))
        load_n = on_motion(profile.virtual_load, position, record.period_s, speed)
    else:
        load_n = on_motion(profile.virtual_load, record.channel("test_position_mm"), record.period_s)
    return force - (planned + load_n)


def virtual_load_metrics(record: Record, profile: Profile) -> dict:
    """The metrics of a virtual-load run of ``profile`` over its steady part (none without a load).

    ``virtual_load_error_rms_n`` is the RMS of :func:`virtual_load_error_n`, and
    ``virtual_load_error_on_truth`` says whether it was judged on the noise-free channels
    (:func:`on_truth`) or, as on a real bench, on the measured ones. For a test-article
    motion whose dynamic segments are all sines of one frequency (:func:`motion_frequency_hz`)
    the rendered dynamic stiffness at that frequency is the first harmonic of force_n over the
    first harmonic of the article's displacement toward the load actuator (minus
    test_position_mm, the virtual load's convention): its magnitude ``rendered_stiffness_n_per_mm``
    and its phase ``rendered_phase_deg`` (0 for a pure spring, positive for a damper's lead).
    Any other motion has no single frequency to render at, nor a run that ended before a whole
    cycle of it, and these two keys are absent. A
    spring-damper-mass against a swept motion (chirp or multisine) gets the dual-ten band of its
    rendered impedance measured from the sweep: ``rendered_dual_ten_gain_hz`` (within 1 dB of the
    commanded) and ``rendered_dual_ten_phase_hz`` (within 10 degrees), from the low end.
    """
    if profile.virtual_load is None or len(record) < 2:
        return {}
    steady = steady_part(profile, record.period_s, len(record))
    error = virtual_load_error_n(record, profile)[steady]
    metrics = {
        "virtual_load_error_rms_n": float(np.sqrt(np.mean(error**2))) if error.size else None,
        "virtual_load_error_on_truth": on_truth(record),
    }
    freq_hz = motion_frequency_hz(profile)
    if freq_hz is not None and len(range(len(record))[steady]) * record.period_s * freq_hz >= 1.0:  # a run ended early may hold no cycle
        force = first_harmonic(record.channel("force_n")[steady], record.period_s, freq_hz)
        motion = first_harmonic(-record.channel("test_position_mm")[steady], record.period_s, freq_hz)
        rendered = force / motion
        metrics["rendered_stiffness_n_per_mm"] = abs(rendered)
        metrics["rendered_phase_deg"] = float(np.degrees(np.angle(rendered)))
    band = _swept_band_hz(profile.test_article)
    if band is not None and profile.virtual_load.model == "spring_damper_mass":
        metrics.update(_rendered_band(record, profile, steady, band))
    return metrics


def _rendered_band(record: Record, profile: Profile, steady: slice, band_hz: tuple[float, float]) -> dict:
    """The dual-ten band of the rendered impedance measured from a sweep of the test article: the
    frequency response of force_n over the article's displacement toward the load actuator,
    divided by the commanded k + c jw + m (jw)^2, from the low end."""
    load = profile.virtual_load
    response = estimate_frf(-record.channel("test_position_mm")[steady], record.channel("force_n")[steady], record.period_s, band_hz)
    jw = 2j * np.pi * response.freq_hz
    commanded = load.stiffness_n_per_mm + load.damping_n_s_per_mm * jw + load.mass_kg * 1e-3 * jw**2
    try:
        band = FrequencyResponse(response.freq_hz, response.response / commanded, response.coherence).dual_ten_hz()
    except ConfigError:  # no coherent bin: nothing measured
        return {"rendered_dual_ten_gain_hz": None, "rendered_dual_ten_phase_hz": None}
    return {"rendered_dual_ten_gain_hz": band.magnitude_hz, "rendered_dual_ten_phase_hz": band.phase_hz}
