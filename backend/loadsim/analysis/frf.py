"""Frequency responses measured from records: the H1 estimate, its coherence and the dual-ten index."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from loadsim.errors import ConfigError

__all__ = [
    "MIN_RECORD_S",
    "MIN_SEGMENT_S",
    "MIN_SEGMENT_SAMPLES",
    "SEGMENT_FRACTION",
    "OVERLAP",
    "SIGNIFICANT_DB",
    "GAIN_TOLERANCE_DB",
    "PHASE_TOLERANCE_DEG",
    "DualTen",
    "FrequencyResponse",
    "estimate_frf",
]

#: Shortest record an estimate is made from.
MIN_RECORD_S = 4.0
#: Default Welch segment: this fraction of the record, but at least MIN_SEGMENT_S (and at most half the record).
SEGMENT_FRACTION = 1 / 16
MIN_SEGMENT_S = 4.0
#: Fewest samples in a segment given explicitly.
MIN_SEGMENT_SAMPLES = 16
#: Hann segments overlap by 3/4: the squared windows then sum to a constant, so every instant of a
#: sweep weighs the same in the averaged spectra.
OVERLAP = 0.75
#: Without a band, keep the frequencies whose input spectrum is within this of its peak.
SIGNIFICANT_DB = 40.0
#: The dual-ten index: gain within 1 dB and phase within 10 degrees of the reference.
GAIN_TOLERANCE_DB = 1.0
PHASE_TOLERANCE_DEG = 10.0


def _phase_deg(response: np.ndarray) -> np.ndarray:
    """Unwrapped phase, shifted by whole turns to put the first point in (-180, 180]."""
    phase = np.degrees(np.unwrap(np.angle(response)))
    return phase - 360.0 * math.ceil((phase[0] - 180.0) / 360.0)


def _first_exceedance(freq_hz: np.ndarray, values: np.ndarray, limit: float) -> tuple[float, bool]:
    """First frequency, interpolated between bins, where |values| exceeds ``limit``.

    Returns ``(freq, limited_by_band)``; when |values| stays within the limit the frequency is
    the top bin and the flag is set.
    """
    over = np.abs(values) > limit
    if not over.any():
        return float(freq_hz[-1]), True
    i = int(np.argmax(over))
    if i == 0:
        return float(freq_hz[0]), False
    v0, v1 = values[i - 1], values[i]
    target = math.copysign(limit, v1)
    return float(freq_hz[i - 1] + (target - v0) / (v1 - v0) * (freq_hz[i] - freq_hz[i - 1])), False


@dataclass(frozen=True)
class DualTen:
    """Dual-ten bandwidths: the first frequency where |gain| exceeds 1 dB and where |phase| exceeds 10 degrees.

    A ``*_limited_by_band`` flag means the criterion held at every counted bin: the frequency
    is then the top counted bin, a lower bound of the true bandwidth.
    """

    magnitude_hz: float
    phase_hz: float
    magnitude_limited_by_band: bool
    phase_limited_by_band: bool


@dataclass(frozen=True, eq=False)
class FrequencyResponse:
    """An estimated frequency response: output over input at ``freq_hz`` (ascending), with coherence."""

    freq_hz: np.ndarray
    response: np.ndarray  # complex, output units per input unit
    coherence: np.ndarray  # magnitude-squared, 0..1

    @property
    def gain_db(self) -> np.ndarray:
        """20 log10 |response|."""
        return 20.0 * np.log10(np.abs(self.response))

    @property
    def phase_deg(self) -> np.ndarray:
        """Unwrapped phase, the lowest frequency's in (-180, 180]."""
        return _phase_deg(self.response)

    def at(self, freqs_hz: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(gain_db, phase_deg) at ``freqs_hz``, linear in frequency between bins.

        Raises ConfigError for a frequency outside the estimated band.
        """
        freqs_hz = np.asarray(freqs_hz, dtype=np.float64)
        low, high = self.freq_hz[0], self.freq_hz[-1]
        outside = ~((freqs_hz >= low) & (freqs_hz <= high))
        if np.any(outside):
            bad = np.atleast_1d(freqs_hz)[np.atleast_1d(outside)][0]
            raise ConfigError(f"{bad:g} Hz is outside the estimated band {low:g} to {high:g} Hz")
        return np.interp(freqs_hz, self.freq_hz, self.gain_db), np.interp(freqs_hz, self.freq_hz, self.phase_deg)

    def dual_ten_hz(self, min_coherence: float = 0.9) -> DualTen:
        """Dual-ten bandwidths from the low end, counting only bins with coherence >= ``min_coherence``.

        The phase is unwrapped over the counted bins alone. Raises ConfigError when no bin counts.
        """
        counted = self.coherence >= min_coherence
        if not counted.any():
            raise ConfigError(f"no frequency has coherence >= {min_coherence:g}: the measurement is too noisy")
        freq_hz = self.freq_hz[counted]
        response = self.response[counted]
        magnitude_hz, magnitude_limited = _first_exceedance(freq_hz, 20.0 * np.log10(np.abs(response)), GAIN_TOLERANCE_DB)
        phase_hz, phase_limited = _first_exceedance(freq_hz, _phase_deg(response), PHASE_TOLERANCE_DEG)
        return DualTen(magnitude_hz, phase_hz, magnitude_limited, phase_limited)

    def as_dict(self) -> dict[str, list[float]]:
        """Lists of floats for JSON: freq_hz, gain_db, phase_deg, coherence."""
        return {
            "freq_hz": self.freq_hz.tolist(),
            "gain_db": self.gain_db.tolist(),
            "phase_deg": self.phase_deg.tolist(),
            "coherence": self.coherence.tolist(),
        }


def _samples(values, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1:
        raise ConfigError(f"{name}: expected one channel (a 1-D array), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ConfigError(f"{name}: {int(np.sum(~np.isfinite(array)))} samples are NaN or infinite")
    return array


def _detrend(x: np.ndarray) -> np.ndarray:
    """``x`` less its least-squares straight line."""
    t = np.arange(x.size, dtype=np.float64) - 0.5 * (x.size - 1)
    return x - x.mean() - t * (np.dot(t, x) / np.dot(t, t))


def _welch(x: np.ndarray, y: np.ndarray, period_s: float, per_segment: int, overlap: int):
    """Welch's averaged one-sided spectral densities of x, y and their cross density (conj(X) Y).

    Periodic Hann segments of ``per_segment`` samples overlapping by ``overlap``, each less its
    mean, scaled to a density; the same estimates as scipy.signal's welch and csd.
    """
    window = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(per_segment) / per_segment)
    step = per_segment - overlap

    def spectra(v: np.ndarray) -> np.ndarray:
        segments = sliding_window_view(v, per_segment)[::step]
        return np.fft.rfft((segments - segments.mean(axis=1, keepdims=True)) * window, axis=1)

    fx, fy = spectra(x), spectra(y)
    scale = np.full(per_segment // 2 + 1, 2.0 * period_s / np.dot(window, window))
    scale[0] /= 2
    if per_segment % 2 == 0:
        scale[-1] /= 2
    pxx = (np.abs(fx) ** 2).mean(axis=0) * scale
    pyy = (np.abs(fy) ** 2).mean(axis=0) * scale
    pxy = (np.conj(fx) * fy).mean(axis=0) * scale
    return np.fft.rfftfreq(per_segment, period_s), pxx, pyy, pxy


def estimate_frf(
    input: np.ndarray,
    output: np.ndarray,
    period_s: float,
    band_hz: tuple[float, float] | None = None,
    segment_s: float | None = None,
) -> FrequencyResponse:
    """H1 estimate of output/input (cross spectrum over input auto spectrum) with its coherence.

    Both signals lose their linear trend over the record, then Welch-average Hann segments of
    ``segment_s`` (default: 1/16 of the record, at least 4 s, at most half the record) that
    overlap by 3/4, each segment losing its mean.

    Parameters
    ----------
    input, output
        Equal-length samples taken every ``period_s``.
    band_hz
        ``(low, high)``: keep the bins in this band (e.g. a chirp's start and end frequency).
        None keeps the bins, DC excluded, whose input spectrum is within 40 dB of its peak.
    segment_s
        Welch segment length; the frequency resolution is its inverse.

    Raises
    ------
    ConfigError
        Different lengths, NaNs, a constant input, fewer than 4 s of data, a segment shorter
        than 16 samples or longer than half the record, a band outside (0, Nyquist) or one holding fewer than two bins.
    """
    x = _samples(input, "input")
    y = _samples(output, "output")
    if x.size != y.size:
        raise ConfigError(f"input and output differ in length ({x.size} and {y.size} samples)")
    if not period_s > 0:
        raise ConfigError(f"period_s={period_s:g}: the sampling period must be positive")
    duration_s = x.size * period_s
    if duration_s < MIN_RECORD_S:
        raise ConfigError(f"{duration_s:.3g} s of data: a frequency response needs at least {MIN_RECORD_S:g} s")
    if np.ptp(x) == 0:
        raise ConfigError("the input is constant: nothing excites the response")
    if segment_s is None:
        segment_s = min(max(SEGMENT_FRACTION * duration_s, MIN_SEGMENT_S), duration_s / 2)
    elif not MIN_SEGMENT_SAMPLES * period_s <= segment_s <= duration_s / 2:
        raise ConfigError(
            f"segment_s={segment_s:g}: a segment spans at least {MIN_SEGMENT_SAMPLES} samples and at most "
            f"half the record ({duration_s / 2:g} s)"
        )
    per_segment = int(round(segment_s / period_s))
    freq_hz, pxx, pyy, pxy = _welch(_detrend(x), _detrend(y), period_s, per_segment, int(round(OVERLAP * per_segment)))

    if band_hz is None:
        above_dc = freq_hz > 0
        keep = above_dc & (pxx >= pxx[above_dc].max() * 10 ** (-SIGNIFICANT_DB / 10))
    else:
        low_hz, high_hz = band_hz
        nyquist_hz = 0.5 / period_s
        if not 0 < low_hz < high_hz < nyquist_hz:
            raise ConfigError(f"band_hz=({low_hz:g}, {high_hz:g}): the band must lie inside (0, {nyquist_hz:g}) Hz, low below high")
        keep = (freq_hz >= low_hz) & (freq_hz <= high_hz)
    if np.count_nonzero(keep) < 2:
        raise ConfigError(
            f"fewer than two frequencies to estimate at a resolution of {1 / segment_s:.3g} Hz: widen the band or lengthen the segment"
        )
    pxx, pyy, pxy = pxx[keep], pyy[keep], pxy[keep]
    tiny = np.finfo(np.float64).tiny
    coherence = np.clip(np.abs(pxy) ** 2 / np.maximum(pxx * pyy, tiny), 0.0, 1.0)
    response = pxy / np.maximum(pxx, tiny)
    arrays = (freq_hz[keep], response, coherence)
    for array in arrays:
        array.flags.writeable = False
    return FrequencyResponse(*arrays)
