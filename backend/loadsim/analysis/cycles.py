"""Whole cycles of a sine profile's record, and the peak and valley errors that peak-valley
control is judged by per cycle."""

from __future__ import annotations

import numpy as np

from loadsim.controller.compensator import commanded_hz
from loadsim.profiles import Profile, sample_profile

__all__ = ["cycles", "peak_valley_error_pct"]


def cycles(profile: Profile, period_s: float, freq_hz: float) -> list[slice]:
    """Consecutive whole cycles of ``freq_hz`` from the profile's first sine sample over the
    sines' span, each bounded to the nearest sample (a period need not be a whole number of
    samples: :func:`loadsim.analysis.harmonics.first_harmonic` fits over fractional periods)."""
    samples_per_cycle = 1.0 / (freq_hz * period_s)
    cyclic = commanded_hz(profile, sample_profile(profile, period_s)) > 0.0
    if not cyclic.any():
        return []
    start, stop = int(np.argmax(cyclic)), cyclic.size - int(np.argmax(cyclic[::-1]))  # the sines' first and past their last sample
    bounds = [start + int(round(k * samples_per_cycle)) for k in range(int((stop - start) / samples_per_cycle + 1e-9) + 1)]
    return [slice(lo, hi) for lo, hi in zip(bounds, bounds[1:], strict=False)]


def peak_valley_error_pct(target: np.ndarray, force: np.ndarray) -> tuple[float, float]:
    """(peak, valley) errors of ``force`` against ``target`` over whole cycles, target - force in
    % of the target's amplitude."""
    amplitude_n = 0.5 * float(target.max() - target.min())
    return 100.0 * float(target.max() - force.max()) / amplitude_n, 100.0 * float(target.min() - force.min()) / amplitude_n
