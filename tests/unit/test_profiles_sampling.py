"""Tests of profile sampling against values computed by hand."""

import math

import numpy as np
import pytest

from loadsim.errors import ConfigError
from loadsim.profiles import (
    ChirpSegment,
    HoldSegment,
    MultisineSegment,
    Profile,
    RampSegment,
    SineComponent,
    SineSegment,
    StepSegment,
    TableSegment,
    sample_profile,
)

PERIOD_S = 1e-3


def _sample(*reference, period_s=PERIOD_S, **fields):
    return sample_profile(Profile(name="test", reference=list(reference), **fields), period_s)


def _at(samples, time_s, values=None):
    """Value of ``values`` (default: reference) at the sample nearest ``time_s``."""
    index = int(np.argmin(np.abs(samples.time_s - time_s)))
    return (samples.reference if values is None else values)[index]


def _rising_zero_crossings_s(time_s, values):
    index = np.flatnonzero((values[:-1] < 0) & (values[1:] >= 0))
    fraction = -values[index] / (values[index + 1] - values[index])
    return time_s[index] + fraction * (time_s[index + 1] - time_s[index])


def test_sample_count_and_times():
    samples = _sample(HoldSegment(duration_s=2.5, value=1))
    assert len(samples.time_s) == 2501
    assert samples.time_s[-1] == 2.5
    assert samples.time_s[1234] == pytest.approx(1.234, abs=1e-12)
    for values in (samples.reference, samples.test_position_mm, samples.test_velocity_mm_s):
        assert values.shape == samples.time_s.shape and values.dtype == np.float64


def test_duration_not_a_multiple_of_the_period_ends_exactly_at_the_duration():
    samples = _sample(StepSegment(duration_s=0.0104, value=1))
    assert len(samples.time_s) == 11
    assert samples.time_s[-2] == pytest.approx(0.009)
    assert samples.time_s[-1] == 0.0104


def test_samples_are_read_only():
    samples = _sample(HoldSegment(duration_s=1))
    with pytest.raises(ValueError):
        samples.reference[0] = 1.0


def test_hold_step_and_hold_previous():
    samples = _sample(HoldSegment(duration_s=1, value=-20), StepSegment(duration_s=1, value=300), HoldSegment(duration_s=1))
    assert _at(samples, 0.5) == -20
    assert _at(samples, 1.0) == 300  # a boundary sample belongs to the next segment
    assert _at(samples, 2.5) == 300
    assert samples.reference[-1] == 300


def test_ramp_continues_from_the_previous_end_value():
    # sine 10 sin(2 pi 1.25 t) ends at 10 sin(2.5 pi) = 10, then ramps linearly to 0 over 1 s
    samples = _sample(SineSegment(duration_s=1, amplitude=10, freq_hz=1.25), RampSegment(duration_s=1, to=0))
    assert _at(samples, 0.999) == pytest.approx(10 * math.sin(2 * math.pi * 1.25 * 0.999))
    assert _at(samples, 1.0) == pytest.approx(10)
    assert _at(samples, 1.5) == pytest.approx(5)
    assert _at(samples, 1.75) == pytest.approx(2.5)
    assert samples.reference[-1] == pytest.approx(0)
    assert np.max(np.abs(np.diff(samples.reference))) < 10 * 2 * math.pi * 1.25 * PERIOD_S * 1.01


def test_ramp_with_explicit_start():
    samples = _sample(StepSegment(duration_s=1, value=50), RampSegment(duration_s=2, start=100, to=300))
    assert _at(samples, 0.5) == 50
    assert _at(samples, 1.0) == pytest.approx(100)
    assert _at(samples, 2.0) == pytest.approx(200)


def test_sine_values_and_offset_from_previous_level():
    samples = _sample(
        StepSegment(duration_s=1, value=100),
        SineSegment(duration_s=2, amplitude=20, freq_hz=2, phase_deg=30),
    )
    for tau_s in (0.0, 0.1, 0.125, 0.8):
        expected = 100 + 20 * math.sin(2 * math.pi * 2 * tau_s + math.pi / 6)
        assert _at(samples, 1 + tau_s) == pytest.approx(expected, abs=1e-9)


def test_sine_with_explicit_offset():
    samples = _sample(SineSegment(duration_s=1, amplitude=4, freq_hz=1, offset=-3))
    assert _at(samples, 0.25) == pytest.approx(1)
    assert _at(samples, 0.75) == pytest.approx(-7)


@pytest.mark.parametrize(
    ("sweep", "frequency_hz"),
    [
        ("linear", lambda t: 1 + (21 - 1) * t / 10),
        ("logarithmic", lambda t: 1 * 21 ** (t / 10)),
    ],
)
def test_chirp_instantaneous_frequency_from_zero_crossings(sweep, frequency_hz):
    samples = _sample(ChirpSegment(duration_s=10, amplitude=2, start_hz=1, end_hz=21, sweep=sweep), period_s=1e-4)
    assert samples.reference[0] == 0  # starts at phase 0
    crossings_s = _rising_zero_crossings_s(samples.time_s, samples.reference)
    midpoints_s = (crossings_s[1:] + crossings_s[:-1]) / 2
    measured_hz = 1 / np.diff(crossings_s)
    expected_hz = np.array([frequency_hz(t) for t in midpoints_s])
    np.testing.assert_allclose(measured_hz, expected_hz, rtol=5e-3)
    assert np.max(np.abs(samples.reference)) == pytest.approx(2, rel=1e-3)


def test_multisine_at_a_few_instants():
    samples = _sample(
        MultisineSegment(
            duration_s=2,
            offset=5,
            components=[SineComponent(amplitude=2, freq_hz=1), SineComponent(amplitude=1, freq_hz=3, phase_deg=90)],
        )
    )
    assert _at(samples, 0.0) == pytest.approx(5 + 0 + 1)
    assert _at(samples, 0.25) == pytest.approx(5 + 2 * 1 + math.cos(2 * math.pi * 3 * 0.25))
    assert _at(samples, 0.125) == pytest.approx(5 + 2 * math.sin(math.pi / 4) + math.cos(2 * math.pi * 0.375))
    assert _at(samples, 1.5) == pytest.approx(5 + 0 - 1)  # sin(3 pi) = 0, cos(9 pi) = -1
    assert _at(samples, 1.75) == pytest.approx(5 - 2 + 0, abs=1e-9)  # sin(3.5 pi) = -1, cos(10.5 pi) = 0


def test_table_interpolates_and_holds_the_last_value():
    samples = _sample(TableSegment(points=[(0, 0), (1, 10), (3, -10)], duration_s=4))
    assert _at(samples, 0.5) == pytest.approx(5)
    assert _at(samples, 2.0) == pytest.approx(0)
    assert _at(samples, 2.5) == pytest.approx(-5)
    assert _at(samples, 3.5) == -10
    assert samples.reference[-1] == -10


def test_fades_and_preload():
    samples = _sample(StepSegment(duration_s=10, value=100), preload_n=1000, fade_in_s=2, fade_out_s=4)
    assert samples.reference[0] == pytest.approx(1000)
    assert _at(samples, 1.0) == pytest.approx(1050)  # raised cosine is 1/2 half way
    assert _at(samples, 0.5) == pytest.approx(1000 + 100 * (1 - math.cos(math.pi / 4)) / 2)
    assert _at(samples, 5.0) == pytest.approx(1100)
    assert _at(samples, 8.0) == pytest.approx(1050)
    assert samples.reference[-1] == pytest.approx(1000)


def test_fades_meeting_in_the_middle():
    samples = _sample(StepSegment(duration_s=2, value=1), fade_in_s=1, fade_out_s=1)
    assert _at(samples, 1.0) == pytest.approx(1)
    assert _at(samples, 0.5) == pytest.approx(0.5) and _at(samples, 1.5) == pytest.approx(0.5)


def test_open_loop_has_no_preload_offset():
    samples = _sample(SineSegment(duration_s=1, amplitude=3, freq_hz=1), mode="open_loop")
    assert _at(samples, 0.25) == pytest.approx(3)
    assert samples.reference[0] == 0


def test_test_article_position_and_velocity():
    samples = _sample(
        HoldSegment(duration_s=4, value=0),
        test_article=[SineSegment(duration_s=4, amplitude=5, freq_hz=1)],
        fade_in_s=1,
        fade_out_s=1,
    )
    assert samples.test_position_mm[0] == 0 and samples.test_position_mm[-1] == pytest.approx(0)
    assert _at(samples, 2.25, samples.test_position_mm) == pytest.approx(5)
    assert _at(samples, 2.0, samples.test_velocity_mm_s) == pytest.approx(2 * math.pi * 5, rel=1e-4)
    assert _at(samples, 0.5, samples.test_position_mm) == pytest.approx(0.5 * 5 * math.sin(math.pi))
    np.testing.assert_array_equal(samples.reference, 0)


def test_still_test_article_is_zero():
    samples = _sample(SineSegment(duration_s=1, amplitude=100, freq_hz=1))
    assert not samples.test_position_mm.any() and not samples.test_velocity_mm_s.any()


def test_short_test_article_holds_its_last_value():
    samples = _sample(HoldSegment(duration_s=1), test_article=[RampSegment(duration_s=0.9995, to=10)])
    assert samples.test_position_mm[-1] == 10


def test_one_hour_profile():
    samples = _sample(
        ChirpSegment(duration_s=1800, amplitude=1000, start_hz=0.1, end_hz=15, sweep="logarithmic"),
        SineSegment(duration_s=1800, amplitude=500, freq_hz=5, offset=0),
        preload_n=2000,
        fade_in_s=1,
        fade_out_s=1,
        test_article=[ChirpSegment(duration_s=3600, amplitude=5, start_hz=0.1, end_hz=7)],
    )
    assert len(samples.time_s) == 3_600_001 == len(samples.reference) == len(samples.test_velocity_mm_s)
    assert samples.time_s[-1] == 3600
    assert samples.reference[0] == pytest.approx(2000) and samples.reference[-1] == pytest.approx(2000)
    assert np.max(np.abs(samples.reference - 2000)) <= 1000 + 1e-6


@pytest.mark.parametrize("period_s", [0.0, -1e-3, math.nan, math.inf])
def test_invalid_period_is_refused(period_s):
    with pytest.raises(ConfigError, match="period_s"):
        _sample(HoldSegment(duration_s=1), period_s=period_s)
