"""The random segment: band-limited Gaussian noise that a seed repeats, at its rms, within its
band, sampled the same at any period, with its peaks checked against the profile limits."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from loadsim.analysis.predict import predict
from loadsim.physics.bench import load_bench
from loadsim.physics.saturation import check_profile
from loadsim.profiles import Profile, RandomSegment, load_profile, sample_profile
from tests.conftest import BENCHES, REPO


def _profile(**segment) -> Profile:
    return Profile(name="random", reference=[{"type": "random", "duration_s": 20, "rms": 400, "low_hz": 1, "high_hz": 15, **segment}])


def test_a_seed_gives_the_same_noise_and_another_seed_other_noise():
    a, b, c = (sample_profile(_profile(seed=s), 1e-3).reference for s in (7, 7, 8))
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_the_noise_has_its_rms_over_a_repetition_and_its_power_inside_the_band():
    samples = sample_profile(_profile(seed=3, offset=250), 1e-3)
    values = samples.reference[:-1] - 250  # 20 s: one whole repetition, the duplicate end sample left out
    assert np.sqrt(np.mean(values**2)) == pytest.approx(400, rel=1e-9)
    power = np.abs(np.fft.rfft(values)) ** 2
    freq_hz = np.fft.rfftfreq(values.size, 1e-3)
    inside = (freq_hz >= 1) & (freq_hz <= 15)
    assert power[~inside].sum() < 1e-12 * power[inside].sum()
    assert np.mean(np.abs(values) > 2 * 400) == pytest.approx(0.0455, abs=0.01)  # Gaussian: 4.55 % beyond 2 sigma


def test_sampling_at_another_period_gives_the_same_signal():
    profile = _profile(seed=5)
    fine, coarse = sample_profile(profile, 0.25e-3), sample_profile(profile, 1e-3)
    assert np.allclose(fine.reference[::4], coarse.reference, atol=1e-6)
    segment = profile.reference[0]
    assert segment.end_value(0.0) == pytest.approx(coarse.reference[-1], abs=1e-6)


def test_a_long_wide_band_keeps_a_bounded_number_of_components():
    segment = RandomSegment(duration_s=3600, rms=100, low_hz=0.1, high_hz=150)
    freq_hz, _, amplitude = segment.components()
    assert freq_hz.size <= 1000 and freq_hz[0] >= 0.1 and freq_hz[-1] <= 150
    assert amplitude == pytest.approx(100 * np.sqrt(2 / freq_hz.size))


def test_bad_bands_and_peaks_beyond_the_limit_are_refused_naming_the_field():
    with pytest.raises(ValidationError) as raised:
        _profile(low_hz=15, high_hz=10)
    [error] = raised.value.errors()
    assert error["loc"] == ("reference", 0, "high_hz") and "above low_hz (15 Hz)" in error["msg"]
    with pytest.raises(ValidationError) as raised:
        _profile(rms=20_000)
    [error] = raised.value.errors()
    assert error["loc"] == ("reference", 0, "rms") and error["msg"].endswith("N exceeds the 50000 N limit")


def test_the_shipped_random_profile_is_feasible_and_predicts():
    profile = load_profile(REPO / "profiles" / "compensation" / "random-500n-0p5-20hz.yaml")
    bench = load_bench(BENCHES / "metu-2014.yaml")
    assert check_profile(bench, profile).feasible
    record = predict(bench, profile)
    assert np.max(np.abs(record.channel("command_v"))) < bench.valve.max_command_v


def test_random_components_count_against_the_profile_wide_component_budget():
    wide = {"type": "random", "duration_s": 100, "rms": 10, "low_hz": 1, "high_hz": 150}
    with pytest.raises(ValidationError, match="2000 multisine and random components in all exceed the 1000 limit"):
        Profile(name="two wide randoms", reference=[wide, wide])
