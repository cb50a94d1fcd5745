"""Checks of the H1 frequency-response estimate against known discrete LTI systems.

Signals are synthetic, sampled at 1 kHz: a 1000 N linear chirp 0.1-15 Hz over 60 s (the
thesis's force-tracking sweep) or a multisine, through a bilinear-discretised system, with
force-sensor noise (std 33 N) on the output. The exact response is the discrete system's.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import signal
from scipy.optimize import brentq

from loadsim.analysis.frf import estimate_frf
from loadsim.errors import ConfigError

PERIOD_S = 0.001
FS_HZ = 1 / PERIOD_S
DURATION_S = 60.0
NOISE_N = 33.0
CHIRP_HZ = (0.1, 15.0)
CHECK_HZ = np.array([1.0, 5.0, 10.0])
#: 2nd-order lag at 30 Hz, damping 0.7, and a 5 ms pure delay.
WN_RAD_S = 2 * math.pi * 30
ZETA = 0.7
DELAY_SAMPLES = 5


def _time_s(duration_s: float = DURATION_S) -> np.ndarray:
    return np.arange(int(round(duration_s / PERIOD_S))) * PERIOD_S


def _chirp_n(duration_s: float = DURATION_S) -> np.ndarray:
    """1000 N linear sweep from 0.1 to 15 Hz, phase 0 at the start."""
    t = _time_s(duration_s)
    f0, f1 = CHIRP_HZ
    return 1000 * np.sin(2 * np.pi * (f0 * t + (f1 - f0) * t**2 / (2 * duration_s)))


def _multisine_n() -> np.ndarray:
    """Schroeder-phased tones every 0.5 Hz from 0.5 to 15 Hz, scaled to a 1000 N peak."""
    t = _time_s()
    freqs = np.arange(1, 31) * 0.5
    k = np.arange(1, freqs.size + 1)
    phases = -np.pi * k * (k - 1) / freqs.size
    x = np.sin(2 * np.pi * np.outer(t, freqs) + phases).sum(axis=1)
    return 1000 * x / np.abs(x).max()


def _second_order() -> tuple[np.ndarray, np.ndarray]:
    return signal.bilinear([WN_RAD_S**2], [1, 2 * ZETA * WN_RAD_S, WN_RAD_S**2], FS_HZ)


def _first_order(tau_s: float) -> tuple[np.ndarray, np.ndarray]:
    return signal.bilinear([1.0], [tau_s, 1.0], FS_HZ)


def _through(x: np.ndarray, b, a, delay_samples: int = 0, noise_n: float = NOISE_N, seed: int = 0) -> np.ndarray:
    """Filter, delay by whole samples, add white noise."""
    y = signal.lfilter(b, a, x)
    y = np.concatenate([np.zeros(delay_samples), y[: y.size - delay_samples]])
    return y + np.random.default_rng(seed).normal(0.0, noise_n, y.size)


def _exact(b, a, freqs_hz, delay_samples: int = 0) -> np.ndarray:
    _, h = signal.freqz(b, a, worN=np.atleast_1d(freqs_hz), fs=FS_HZ)
    return h * np.exp(-2j * np.pi * np.atleast_1d(freqs_hz) * delay_samples * PERIOD_S)


@pytest.fixture(scope="module")
def chirp_run():
    """The 2nd-order + delay system driven by the chirp, with sensor noise."""
    b, a = _second_order()
    x = _chirp_n()
    return x, _through(x, b, a, DELAY_SAMPLES), (b, a)


@pytest.mark.parametrize("excitation", [_chirp_n, _multisine_n])
def test_gain_and_phase_match_the_exact_response(excitation):
    """Gain within 0.2 dB and phase within 2 degrees at 1, 5 and 10 Hz, for a chirp and a multisine."""
    b, a = _second_order()
    x = excitation()
    frf = estimate_frf(x, _through(x, b, a, DELAY_SAMPLES), PERIOD_S)
    gain_db, phase_deg = frf.at(CHECK_HZ)
    h = _exact(b, a, CHECK_HZ, DELAY_SAMPLES)
    np.testing.assert_allclose(gain_db, 20 * np.log10(np.abs(h)), atol=0.2)
    np.testing.assert_allclose(phase_deg, np.degrees(np.angle(h)), atol=2.0)


def test_chirp_band_restricts_and_keeps_accuracy(chirp_run):
    """band_hz keeps only bins inside the sweep; the estimate there is as accurate."""
    x, y, (b, a) = chirp_run
    frf = estimate_frf(x, y, PERIOD_S, band_hz=CHIRP_HZ)
    assert frf.freq_hz[0] >= CHIRP_HZ[0] and frf.freq_hz[-1] <= CHIRP_HZ[1]
    assert frf.freq_hz[-1] == pytest.approx(CHIRP_HZ[1])
    h = _exact(b, a, frf.freq_hz, DELAY_SAMPLES)
    inner = frf.freq_hz >= 0.5
    np.testing.assert_allclose(frf.gain_db[inner], 20 * np.log10(np.abs(h[inner])), atol=0.2)
    np.testing.assert_allclose(frf.phase_deg[inner], np.degrees(np.angle(h[inner])), atol=2.0)


def test_default_band_is_where_the_input_is_significant(chirp_run):
    """Without a band the estimate spans the sweep (DC excluded) and stops shortly above it."""
    x, y, _ = chirp_run
    frf = estimate_frf(x, y, PERIOD_S)
    assert 0 < frf.freq_hz[0] <= 0.25
    assert 15.0 <= frf.freq_hz[-1] <= 17.0


def test_default_segment_is_a_sixteenth_of_the_record_but_at_least_4_s(chirp_run):
    """Bins are 1/4 Hz apart for 60 s (4 s segments) and 1/10 Hz for 160 s (10 s segments)."""
    x, y, _ = chirp_run
    assert np.diff(estimate_frf(x, y, PERIOD_S).freq_hz).min() == pytest.approx(0.25)
    long_x = _chirp_n(160.0)
    b, a = _second_order()
    assert np.diff(estimate_frf(long_x, _through(long_x, b, a), PERIOD_S).freq_hz).min() == pytest.approx(0.1)
    assert np.diff(estimate_frf(x, y, PERIOD_S, segment_s=8.0).freq_hz).min() == pytest.approx(0.125)


def test_coherence_near_one_in_band_and_low_outside(chirp_run):
    """Coherence > 0.99 across the sweep; in the unexcited 20-100 Hz band it is small."""
    x, y, _ = chirp_run
    in_band = estimate_frf(x, y, PERIOD_S, band_hz=(0.5, 14.5))
    assert in_band.coherence.min() > 0.99
    outside = estimate_frf(x, y, PERIOD_S, band_hz=(20.0, 100.0))
    assert outside.coherence.mean() < 0.1
    assert outside.coherence.max() < 0.5


def test_pure_noise_has_low_coherence():
    """Independent white noise in and out: coherence near the 1/segments bias floor."""
    rng = np.random.default_rng(3)
    n = int(DURATION_S / PERIOD_S)
    frf = estimate_frf(rng.normal(0, 1000, n), rng.normal(0, NOISE_N, n), PERIOD_S)
    assert frf.coherence.mean() < 0.05
    assert frf.coherence.max() < 0.5
    with pytest.raises(ConfigError, match="coherence"):
        frf.dual_ten_hz()


def test_offset_and_drift_on_the_output_are_ignored(chirp_run):
    """A 5000 N offset and a slow drift on the output (e.g. a loaded run) leave the estimate unchanged."""
    x, y, (b, a) = chirp_run
    drift = 5000 + 300 * _time_s() / DURATION_S
    gain_db, phase_deg = estimate_frf(x, y + drift, PERIOD_S).at(CHECK_HZ)
    h = _exact(b, a, CHECK_HZ, DELAY_SAMPLES)
    np.testing.assert_allclose(gain_db, 20 * np.log10(np.abs(h)), atol=0.2)
    np.testing.assert_allclose(phase_deg, np.degrees(np.angle(h)), atol=2.0)


def test_phase_is_unwrapped_from_near_zero():
    """A 50 ms delay turns the phase through -270 degrees by 15 Hz: unwrapped, starting near 0."""
    b, a = _second_order()
    x = _chirp_n()
    delay = 50
    frf = estimate_frf(x, _through(x, b, a, delay), PERIOD_S, band_hz=CHIRP_HZ)
    assert abs(frf.phase_deg[0]) < 10
    assert np.all(np.diff(frf.phase_deg) < 0)
    _, phase_deg = frf.at(CHECK_HZ)
    exact_deg = np.degrees(np.unwrap(np.angle(_exact(b, a, np.r_[0.25, CHECK_HZ], delay))))[1:]
    assert phase_deg[-1] < -180
    np.testing.assert_allclose(phase_deg, exact_deg, atol=2.0)


def test_dual_ten_of_a_first_order_lag_matches_the_analytic_frequencies():
    """1/(tau s + 1) with a 20 Hz corner: -1 dB at w tau = sqrt(10^0.1 - 1), -10 deg at w tau = tan 10 deg."""
    tau_s = 1 / (2 * math.pi * 20)
    b, a = _first_order(tau_s)
    x = _chirp_n()
    dual = estimate_frf(x, _through(x, b, a), PERIOD_S, band_hz=CHIRP_HZ).dual_ten_hz()
    magnitude_hz = math.sqrt(10**0.1 - 1) / tau_s / (2 * math.pi)
    phase_hz = math.tan(math.radians(10)) / tau_s / (2 * math.pi)
    assert dual.magnitude_hz == pytest.approx(magnitude_hz, rel=0.03)
    assert dual.phase_hz == pytest.approx(phase_hz, rel=0.03)
    assert not dual.magnitude_limited_by_band and not dual.phase_limited_by_band


def test_dual_ten_flags_a_criterion_that_holds_to_the_top_of_the_band(chirp_run):
    """The 30 Hz 2nd-order lag stays within 1 dB to 15 Hz (flagged, top bin); its phase crossing is exact."""
    x, y, (b, a) = chirp_run
    frf = estimate_frf(x, y, PERIOD_S, band_hz=CHIRP_HZ)
    dual = frf.dual_ten_hz()
    assert dual.magnitude_limited_by_band
    assert dual.magnitude_hz == pytest.approx(frf.freq_hz[-1])
    exact_hz = brentq(lambda f: np.degrees(np.angle(_exact(b, a, f, DELAY_SAMPLES)[0])) + 10, 0.5, 10)
    assert not dual.phase_limited_by_band
    assert dual.phase_hz == pytest.approx(exact_hz, rel=0.03)


def test_at_refuses_frequencies_outside_the_band(chirp_run):
    """at() interpolates inside the estimated band only."""
    x, y, _ = chirp_run
    frf = estimate_frf(x, y, PERIOD_S, band_hz=CHIRP_HZ)
    gain_db, _ = frf.at(frf.freq_hz[-1])
    assert gain_db == pytest.approx(frf.gain_db[-1])
    for freq_hz in (0.1, 20.0, [1.0, 16.0]):
        with pytest.raises(ConfigError, match="outside the estimated band"):
            frf.at(freq_hz)


def test_as_dict_is_json_lists(chirp_run):
    """as_dict gives equal-length float lists that JSON encodes."""
    x, y, _ = chirp_run
    data = estimate_frf(x, y, PERIOD_S, band_hz=CHIRP_HZ).as_dict()
    assert set(data) == {"freq_hz", "gain_db", "phase_deg", "coherence"}
    assert len({len(values) for values in data.values()}) == 1
    assert all(isinstance(v, float) for values in data.values() for v in values)
    json.dumps(data)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda x: (x, x[:-1], {}), "differ in length"),
        (lambda x: (x[:3000], x[:3000], {}), "at least 4 s"),
        (lambda x: (np.where(np.arange(x.size) == 10, np.nan, x), x, {}), "NaN"),
        (lambda x: (x, np.where(np.arange(x.size) == 10, np.nan, x), {}), "NaN"),
        (lambda x: (np.zeros_like(x), x, {}), "constant"),
        (lambda x: (x, x, {"band_hz": (0.0, 10.0)}), "inside \\(0, 500\\) Hz"),
        (lambda x: (x, x, {"band_hz": (-1.0, 10.0)}), "inside \\(0, 500\\) Hz"),
        (lambda x: (x, x, {"band_hz": (1.0, 600.0)}), "inside \\(0, 500\\) Hz"),
        (lambda x: (x, x, {"band_hz": (10.0, 5.0)}), "low below high"),
        (lambda x: (x, x, {"band_hz": (10.0, 10.1)}), "fewer than two frequencies"),
        (lambda x: (x, x, {"segment_s": 40.0}), "half the record"),
        (lambda x: (x, x, {"segment_s": 0.005}), "at least 16 samples"),
    ],
)
def test_refusals(make, match):
    """Unusable inputs raise ConfigError with a one-line reason."""
    x, y, kwargs = make(_chirp_n())
    with pytest.raises(ConfigError, match=match):
        estimate_frf(x, y, PERIOD_S, **kwargs)


@pytest.mark.parametrize(("samples", "per_segment", "period_s"), [(60_000, 4000, 1e-3), (10_001, 333, 1e-3), (5000, 16, 4e-3)])
def test_the_spectra_are_scipy_signals_welch_and_csd(samples, per_segment, period_s):
    """The numpy Welch estimate (no scipy.signal import on the prediction path) equals scipy's to rounding."""
    from loadsim.analysis.frf import _detrend, _welch

    rng = np.random.default_rng(samples)
    x = rng.normal(size=samples).cumsum() + np.linspace(0, 5, samples)
    y = np.convolve(x, [0.5, 0.3, 0.2], "same") + rng.normal(size=samples)
    overlap = int(round(0.75 * per_segment))
    welch = dict(fs=1 / period_s, window="hann", nperseg=per_segment, noverlap=overlap, detrend="constant")
    xd, yd = signal.detrend(x), signal.detrend(y)
    np.testing.assert_allclose(_detrend(x), xd, rtol=0, atol=1e-9 * np.abs(x).max())
    expected = (*signal.welch(xd, **welch), signal.welch(yd, **welch)[1], signal.csd(xd, yd, **welch)[1])
    for got, want in zip(_welch(_detrend(x), _detrend(y), period_s, per_segment, overlap), expected):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
