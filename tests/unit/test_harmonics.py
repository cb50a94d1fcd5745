"""analysis.harmonics.first_harmonic: whole periods of whole samples give the Fourier coefficient;
a period that is no whole number of samples (15 Hz at 1 kHz) is read to the same accuracy, one
cycle cut at the nearest samples included; a record short of a period is refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loadsim.analysis.harmonics import first_harmonic, harmonic_error_pct

PERIOD_S = 0.001


def tone(n: int, freq_hz: float, amplitude: float = 3.0, phase_rad: float = -0.5, mean: float = 1.0, start: int = 0) -> np.ndarray:
    t = (start + np.arange(n)) * PERIOD_S
    return amplitude * np.cos(2 * np.pi * freq_hz * t + phase_rad) + mean


def test_whole_periods_of_whole_samples_give_the_fourier_coefficient():
    values = tone(450, 10.0) + np.random.default_rng(1).normal(0.0, 0.3, 450)  # 4.5 periods: the tail dropped
    t = np.arange(400) * PERIOD_S
    fourier = 2.0 / 400 * np.sum(values[:400] * np.exp(-2j * np.pi * 10.0 * t))
    assert first_harmonic(values, PERIOD_S, 10.0) == pytest.approx(fourier, abs=1e-12)


@pytest.mark.parametrize("n", [66, 67, 133, 200, 1000])
def test_a_period_that_is_no_whole_number_of_samples(n):
    value = first_harmonic(tone(n, 15.0), PERIOD_S, 15.0)
    assert abs(value) == pytest.approx(3.0, rel=1e-9) and np.angle(value) == pytest.approx(-0.5, abs=1e-9)


def test_every_cycle_cut_at_the_nearest_samples_reads_the_same_error():
    """As `loadsim compensate` cuts a 15 Hz record: cycle k from sample round(k x 66.7)."""
    per_cycle = 1.0 / (15.0 * PERIOD_S)
    reference = tone(2000, 15.0, 1500.0, 0.0, 0.0)
    force = tone(2000, 15.0, 1500.0 * 0.9, math.radians(-10.0), 20.0)
    expected = 100.0 * abs(1.0 - 0.9 * np.exp(1j * math.radians(-10.0)))
    for k in range(29):
        lo, hi = round(k * per_cycle), round((k + 1) * per_cycle)
        assert hi - lo in (66, 67)
        assert harmonic_error_pct(reference[lo:hi], force[lo:hi], PERIOD_S, 15.0) == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize(("n", "freq_hz"), [(65, 15.0), (98, 10.0), (0, 10.0)])
def test_a_record_short_of_a_period_is_refused(n, freq_hz):
    with pytest.raises(ValueError, match="shorter than one period"):
        first_harmonic(tone(n, freq_hz), PERIOD_S, freq_hz)
