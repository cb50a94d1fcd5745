"""Sampling a profile at the control period into numpy arrays."""

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from loadsim.errors import ConfigError
from loadsim.profiles.schema import (
    ChirpSegment,
    HoldSegment,
    MultisineSegment,
    Profile,
    RampSegment,
    RandomSegment,
    Segment,
    SineSegment,
    StepSegment,
    TableSegment,
    segment_end_values,
)

__all__ = ["ProfileSamples", "sample_profile", "sample_count"]


@dataclass(frozen=True, eq=False)
class ProfileSamples:
    """A profile sampled at the control period; read-only float64 arrays of equal length.

    Attributes
    ----------
    time_s : ndarray
        Sample times in s, ``k * period_s``; the last sample is at the profile duration.
    reference : ndarray
        Force reference in N (force mode) or valve command in V (open loop).
    test_position_mm : ndarray
        Set-point position of the test article in mm.
    test_velocity_mm_s : ndarray
        Set-point velocity of the test article in mm/s.
    frequency_hz : ndarray
        The reference's frequency in Hz: a sine segment's, a chirp's instantaneous one, 0 in
        any other segment (what amplitude-phase control follows).
    """

    time_s: np.ndarray
    reference: np.ndarray
    test_position_mm: np.ndarray
    test_velocity_mm_s: np.ndarray
    frequency_hz: np.ndarray


def sample_profile(profile: Profile, period_s: float) -> ProfileSamples:
    """Sample a profile at a fixed period.

    Parameters
    ----------
    profile : Profile
        The validated profile.
    period_s : float
        Control period in s, e.g. 0.001 for 1 kHz.

    Returns
    -------
    ProfileSamples
        ``round(duration_s / period_s) + 1`` samples (at least 2). Sample k is at
        ``k * period_s`` except the last, which is at ``duration_s`` exactly so that
        the profile ends on its final value.

    Raises
    ------
    ConfigError
        If ``period_s`` is not a finite positive number.
    """
    if not (math.isfinite(period_s) and period_s > 0):
        raise ConfigError(f"period_s: must be a finite positive number of seconds, not {period_s!r}")
    duration_s = profile.duration_s
    time_s = np.arange(sample_count(profile, period_s)) * period_s
    time_s[-1] = duration_s
    envelope = _envelope(time_s, duration_s, profile.fade_in_s, profile.fade_out_s)
    reference = profile.preload_n + envelope * _sample_segments(profile.reference, time_s)
    if profile.test_article:
        position_mm = envelope * _sample_segments(profile.test_article, time_s)
        velocity_mm_s = np.gradient(position_mm, time_s)
    else:
        position_mm, velocity_mm_s = np.zeros_like(time_s), np.zeros_like(time_s)
    arrays = (time_s, reference, position_mm, velocity_mm_s, _frequencies(profile.reference, time_s))
    for array in arrays:
        array.flags.writeable = False
    return ProfileSamples(*arrays)


def sample_count(profile: Profile, period_s: float) -> int:
    """How many samples :func:`sample_profile` gives (at least 2)."""
    return max(1, round(profile.duration_s / period_s)) + 1


def _envelope(time_s: np.ndarray, duration_s: float, fade_in_s: float, fade_out_s: float) -> np.ndarray:
    """Raised-cosine envelope: 0 -> 1 over the fade-in, 1 -> 0 over the fade-out."""
    envelope = np.ones_like(time_s)
    if fade_in_s > 0:
        rising = time_s < fade_in_s
        envelope[rising] = 0.5 - 0.5 * np.cos(np.pi * time_s[rising] / fade_in_s)
    if fade_out_s > 0:
        falling = time_s > duration_s - fade_out_s
        fade = 0.5 - 0.5 * np.cos(np.pi * np.clip(duration_s - time_s[falling], 0.0, None) / fade_out_s)
        envelope[falling] = np.minimum(envelope[falling], fade)
    return envelope


def _spans(segments: Sequence[Segment], time_s: np.ndarray):
    """(segment, its start level, its samples' slice, their times from its start) per segment
    (the last segment's samples run on to the profile's end)."""
    durations_s = np.array([segment.duration_s for segment in segments])
    starts_s = np.concatenate(([0.0], np.cumsum(durations_s)[:-1]))
    first = np.searchsorted(time_s, starts_s, side="left")
    stops = np.append(first[1:], len(time_s))
    start_levels = [0.0, *segment_end_values(segments)[:-1]]
    for segment, start_s, lo, hi, start_level in zip(segments, starts_s, first, stops, start_levels):
        yield segment, start_level, slice(lo, hi), np.maximum(time_s[lo:hi] - start_s, 0.0)


def _sample_segments(segments: Sequence[Segment], time_s: np.ndarray) -> np.ndarray:
    """Concatenated segment signals at ``time_s``; past the last segment its end value is held."""
    values = np.empty_like(time_s)
    for segment, start_level, span, tau_s in _spans(segments, time_s):
        values[span] = _evaluate(segment, np.minimum(tau_s, segment.duration_s), start_level)
    return values


def _frequencies(segments: Sequence[Segment], time_s: np.ndarray) -> np.ndarray:
    """The frequency of sine and chirp segments at ``time_s`` (a chirp's instantaneous one), 0 elsewhere."""
    freq_hz = np.zeros_like(time_s)
    for segment, _, span, tau_s in _spans(segments, time_s):
        inside = tau_s <= segment.duration_s  # past the last segment its end value is held
        if isinstance(segment, SineSegment):
            freq_hz[span] = np.where(inside, segment.freq_hz, 0.0)
        elif isinstance(segment, ChirpSegment):
            freq_hz[span] = np.where(inside, segment.frequency_hz(tau_s), 0.0)
    return freq_hz


def _evaluate(segment: Segment, tau_s: np.ndarray, start_level: float) -> np.ndarray:
    """One segment's signal at times ``tau_s`` from its start."""
    match segment:
        case HoldSegment() | StepSegment():
            return np.full_like(tau_s, segment.end_value(start_level))
        case RampSegment():
            start = start_level if segment.start is None else segment.start
            return start + (segment.to - start) * (tau_s / segment.duration_s)
        case SineSegment():
            phase_rad = 2 * np.pi * segment.freq_hz * tau_s + np.radians(segment.phase_deg)
            return segment.resolved_offset(start_level) + segment.amplitude * np.sin(phase_rad)
        case ChirpSegment():
            phase_rad = 2 * np.pi * segment.cycles(tau_s)
            return segment.resolved_offset(start_level) + segment.amplitude * np.sin(phase_rad)
        case MultisineSegment():
            values = np.full_like(tau_s, segment.resolved_offset(start_level))
            for component in segment.components:
                phase_rad = 2 * np.pi * component.freq_hz * tau_s + np.radians(component.phase_deg)
                values += component.amplitude * np.sin(phase_rad)
            return values
        case RandomSegment():
            return segment.resolved_offset(start_level) + segment.values(tau_s)
        case TableSegment():
            times_s, levels = np.asarray(segment.points).T
            return np.interp(tau_s, times_s, levels)
        case _:
            raise TypeError(f"unknown segment type {type(segment).__name__}")
