"""The first harmonic of a signal at a known frequency, and the tracking error it gives for a sine."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from loadsim.profiles import Profile, Segment, SineSegment

__all__ = ["first_harmonic", "harmonic_error_pct", "motion_frequency_hz", "sine_frequency_hz"]


def first_harmonic(values: np.ndarray, period_s: float, freq_hz: float) -> complex:
    """Complex amplitude of ``values`` at ``freq_hz`` over the whole periods the record holds (the tail dropped).

    A least-squares fit of a mean and the sinusoid at ``freq_hz`` over the samples that span those
    periods to within a sample, so a period need not be a whole number of samples (66.7 at 15 Hz
    and 1 kHz: a cycle cut at the nearest samples holds 66 or 67); over whole periods of whole
    samples it is the discrete Fourier coefficient. ValueError for a record shorter than one
    period by more than a sample.
    """
    per_cycle = 1.0 / (freq_hz * period_s)
    cycles = math.floor((values.size + 1) / per_cycle + 1e-9)
    if cycles < 1:
        raise ValueError(f"the record is shorter than one period of {freq_hz:g} Hz")
    n = min(values.size, round(cycles * per_cycle))
    angle = 2.0 * np.pi * freq_hz * period_s * np.arange(n)
    basis = np.column_stack([np.ones(n), np.cos(angle), np.sin(angle)])
    (_, re, minus_im), *_ = np.linalg.lstsq(basis, np.asarray(values[:n], dtype=np.float64), rcond=None)
    return complex(re, -minus_im)


def _single_sine_hz(segments: Sequence[Segment]) -> float | None:
    """The frequency of segments whose dynamic ones are all sines of one frequency, else None."""
    freqs = {s.freq_hz for s in segments if isinstance(s, SineSegment)}
    dynamic = [s for s in segments if s.type not in ("hold", "ramp", "step")]
    return freqs.pop() if len(freqs) == 1 and all(isinstance(s, SineSegment) for s in dynamic) else None


def sine_frequency_hz(profile: Profile) -> float | None:
    """The frequency of a force profile whose dynamic segments are all sines of one frequency, else None."""
    return _single_sine_hz(profile.reference) if profile.mode == "force" else None


def motion_frequency_hz(profile: Profile) -> float | None:
    """The frequency of a test-article motion whose dynamic segments are all sines of one frequency, else None."""
    return _single_sine_hz(profile.test_article)


def harmonic_error_pct(reference: np.ndarray, force: np.ndarray, period_s: float, freq_hz: float) -> float:
    """|first harmonic of (reference - force)| over |first harmonic of the reference|, in %."""
    return 100.0 * abs(first_harmonic(reference - force, period_s, freq_hz)) / abs(first_harmonic(reference, period_s, freq_hz))
