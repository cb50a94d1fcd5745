"""Issue 14 item 4: the active test article (``test_article.model: active``), a position servo with
its own gain, velocity feedforward, a rate limit and a compliance to the load force; in the plant,
the linear model, the feasibility check and the fit. Working units mm, N, MPa, s, tonne."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from loadsim.analysis.estimate import FitRecord, article_alone_mm, estimate
from loadsim.analysis.harmonics import first_harmonic
from loadsim.analysis.predict import predict
from loadsim.analysis.records import Record
from loadsim.channels import column
from loadsim.errors import ConfigError
from loadsim.physics import plant
from loadsim.physics.bench import load_bench
from loadsim.physics.linear import article_compliance_mm_per_n
from loadsim.physics.saturation import loaded_test_velocity_mm_s
from loadsim.profiles import Profile, load_profile
from loadsim.profiles.library import profiles_dir
from tests.conftest import BENCHES

#: Every active-article key at its default, written out.
DEFAULTS = [
    "test_article.position_gain_1_s=100",
    "test_article.velocity_feedforward=1.0",
    "test_article.rate_limit_mm_s=250",
    "test_article.compliance_mm_per_kn=0.5",
]
ACTIVE = ["test_article.model=active"]
DISTURBANCE = load_profile(profiles_dir() / "thesis" / "disturbance-rejection.yaml")


def _bench(*overrides: str):
    return load_bench(BENCHES / "metu-2014.yaml", list(overrides))


@pytest.mark.parametrize("path", ["metu-2014.yaml", "metu-2014-rigid-article.yaml", "metu-2014-free-piston.yaml"])
def test_the_shipped_benches_are_unchanged_bit_for_bit(path):
    """The active keys written at their defaults change neither the plant nor a prediction of the others' models."""
    profile = load_profile(profiles_dir() / "thesis" / "loading-3kn-5hz.yaml")
    implicit, explicit = load_bench(BENCHES / path), load_bench(BENCHES / path, DEFAULTS)
    assert plant.plant_params(implicit) == plant.plant_params(explicit)
    assert np.array_equal(predict(implicit, profile).samples, predict(explicit, profile).samples, equal_nan=True)


@pytest.mark.parametrize(
    ("setting", "key"),
    [
        ("test_article.position_gain_1_s=0", "position_gain_1_s"),
        ("test_article.velocity_feedforward=-0.1", "velocity_feedforward"),
        ("test_article.rate_limit_mm_s=0", "rate_limit_mm_s"),
        ("test_article.compliance_mm_per_kn=-1", "compliance_mm_per_kn"),
        ("test_article.model=servo", "model"),
    ],
)
def test_bad_values_are_refused_naming_the_key(setting, key):
    with pytest.raises(ConfigError, match=f"test_article.{key}"):
        _bench(setting)


def _amplitude_ratio(record, freq_hz: float, cycles: int = 4) -> tuple[float, float]:
    """|first harmonic| of the true position over the set-point's, over ``cycles`` cycles of the chirp
    nearest ``freq_hz``, and the largest |true speed| there."""
    setpoint = record.channel("test_setpoint_mm")
    up = np.flatnonzero((setpoint[:-1] < 0) & (setpoint[1:] >= 0))
    cycle_hz = 1.0 / (np.diff(up) * record.period_s)
    i = int(np.argmin(np.abs(cycle_hz - freq_hz)))
    window = slice(up[max(i - cycles // 2, 0)], up[min(i + cycles // 2, up.size - 1)])
    local_hz = float(np.mean(cycle_hz[max(i - cycles // 2, 0) : i + cycles // 2]))
    true_mm = record.channel("test_position_true_mm")[window]
    ratio = abs(first_harmonic(true_mm - true_mm.mean(), record.period_s, local_hz)) / abs(
        first_harmonic(setpoint[window] - setpoint[window].mean(), record.period_s, local_hz)
    )
    return ratio, float(np.max(np.abs(record.channel("test_velocity_true_mm_s")[window])))


def test_the_article_holds_its_amplitude_under_load_up_to_its_rate_limit():
    """Thesis 5.1 without F_d: force errors up to ~1 kN. The stiff active article keeps its 5 mm to
    7 Hz (220 mm/s) where the catalogue's compliant one yields; with a 150 mm/s rate limit it holds
    up to 150 / (2 pi 5 mm) = 4.8 Hz and is cut to its limit above."""
    off = ["controller.disturbance_ff.enabled=false"]
    stiff = predict(_bench(*off, *ACTIVE, "test_article.compliance_mm_per_kn=0.1", "test_article.rate_limit_mm_s=250"), DISTURBANCE)
    limited = predict(_bench(*off, *ACTIVE, "test_article.compliance_mm_per_kn=0.1", "test_article.rate_limit_mm_s=150"), DISTURBANCE)
    compliant = predict(_bench(*off), DISTURBANCE)
    assert np.abs(stiff.channel("force_n")).max() > 900  # the load is there
    for freq_hz in (1.7, 4.0, 6.5):
        assert _amplitude_ratio(stiff, freq_hz)[0] == pytest.approx(1.0, abs=0.02)
        assert _amplitude_ratio(compliant, freq_hz)[0] < 0.9
    assert _amplitude_ratio(limited, 4.0)[0] == pytest.approx(1.0, abs=0.03)
    ratio, speed = _amplitude_ratio(limited, 6.5)
    assert ratio < 0.9  # a clipped speed: its first harmonic is above the limit, up to 4/pi of it
    assert speed == pytest.approx(150, abs=15)  # the rate limit, plus the yield K C F


def test_a_held_load_moves_it_by_its_compliance():
    """1 kN held against the article: its static yield is C F, from the first tick (initial state) on."""
    bench = _bench(*ACTIVE, "test_article.compliance_mm_per_kn=0.4")
    profile = Profile.model_validate({"name": "hold", "preload_n": 1000.0, "reference": [{"type": "hold", "duration_s": 1.0}]})
    record = predict(bench.without_sensor_noise(), profile)
    expected_mm = 0.4e-3 * record.channel("force_true_n")
    assert np.allclose(record.channel("test_position_true_mm"), expected_mm, atol=2e-3)
    assert expected_mm[-1] == pytest.approx(0.4, rel=0.02)


@pytest.mark.parametrize("freq_hz", [2.0, 8.0])
def test_the_linear_model_gives_the_plants_dynamic_stiffness(freq_hz):
    """A 1 kN force sine against the held article: the first harmonic of its true motion over the
    true force is the linear model's K C / (s + K) within 2 % and 2 deg."""
    bench = _bench(*ACTIVE, "test_article.position_gain_1_s=40", "test_article.compliance_mm_per_kn=0.8")
    profile = Profile.model_validate(
        {"name": "sine", "preload_n": 2000.0, "reference": [{"type": "sine", "duration_s": 4.0, "amplitude": 1000.0, "freq_hz": freq_hz}]}
    )
    record = predict(bench.without_sensor_noise(), profile)
    steady = slice(1000, None)
    measured = first_harmonic(record.channel("test_position_true_mm")[steady], record.period_s, freq_hz) / first_harmonic(
        record.channel("force_true_n")[steady], record.period_s, freq_hz
    )
    model = complex(article_compliance_mm_per_n(bench, np.array([2j * math.pi * freq_hz]))[0])
    assert abs(measured) == pytest.approx(abs(model), rel=0.02)
    assert math.degrees(cmath.phase(measured / model)) == pytest.approx(0.0, abs=2.0)


def test_the_feasibility_check_uses_the_articles_loaded_speed():
    """The check's test-article speed under the planned force is the plant's, rate limit included."""
    bench = _bench(*ACTIVE, "test_article.rate_limit_mm_s=150", "controller.disturbance_ff.enabled=false").without_sensor_noise()
    record = predict(bench, DISTURBANCE)
    speed = loaded_test_velocity_mm_s(bench, record.channel("force_true_n"), record.channel("test_setpoint_mm"), record.period_s)
    truth = record.channel("test_velocity_true_mm_s")
    # the check takes the set-point's speed over the coming tick, the plant's truth that over the last:
    # they differ by a tick of the set-point's acceleration, at most 9.7 mm/s at 7 Hz
    difference = np.abs(speed - truth)
    assert difference.max() < 12.0 and difference.mean() < 2.0
    assert 100 < np.abs(speed).max() < 160  # the 150 mm/s limit, less the yield K C F to the opposing load


#: The true article of the fit tests, and the starting values a fit is given (off by 15-25 %).
TRUE = {"position_gain_1_s": 80.0, "velocity_feedforward": 0.85, "compliance_mm_per_kn": 0.6, "rate_limit_mm_s": 180.0}
START = {"position_gain_1_s": 100.0, "velocity_feedforward": 1.0, "compliance_mm_per_kn": 0.5, "rate_limit_mm_s": 220.0}


#: The active article's experiments, short: the motion sweep's band in 6 s under its 1 kN hold, and
#: 5 mm swept up to 9 Hz (283 mm/s, past the true 180 mm/s rate limit and the 220 mm/s start).
ARTICLE_SWEEP = Profile.model_validate({
    "name": "short motion sweep", "mode": "force", "preload_n": 1000, "fade_in_s": 0.5, "fade_out_s": 0.5,
    "reference": [{"type": "hold", "duration_s": 6, "value": 0}],
    "test_article": [{"type": "chirp", "duration_s": 6, "amplitude": 1.5, "start_hz": 0.5, "end_hz": 12, "sweep": "logarithmic"}],
})  # fmt: skip
ARTICLE_DISTURBANCE = Profile.model_validate({
    "name": "short disturbance", "mode": "force", "fade_in_s": 0.5, "fade_out_s": 0.5,
    "reference": [{"type": "hold", "duration_s": 3, "value": 0}],
    "test_article": [{"type": "chirp", "duration_s": 3, "amplitude": 5, "start_hz": 4, "end_hz": 9, "sweep": "linear"}],
})  # fmt: skip


def _article(values: dict) -> list[str]:
    return [*ACTIVE, *(f"test_article.{k}={v}" for k, v in values.items())]


def test_the_article_is_fitted_back_from_a_simulated_motion_sweep():
    """The shipped motion sweep (1.5 mm, 0.5-12 Hz, at most 113 mm/s) pins gain, feedforward and
    compliance; the 5 mm disturbance chirp, reaching 220 mm/s, pins the rate limit. Each within 3 %
    with sensor noise on (measured: within 0.04 %, each interval covering it), from starts 15-25 % off."""
    sweep = load_profile(profiles_dir() / "identification" / "article-motion-sweep.yaml")
    truth = _bench(*_article(TRUE))
    records = [FitRecord(predict(truth, sweep), "sweep", False), FitRecord(predict(truth, DISTURBANCE), "disturbance", False)]
    keys = [f"test_article.{k}" for k in TRUE]
    result = estimate(_bench(*_article(START)), records, keys)
    for key, true in TRUE.items():
        fitted = result["parameters"][f"test_article.{key}"]
        assert fitted["value"] == pytest.approx(true, rel=0.03), (key, fitted, result["warnings"])
        assert fitted["ci95"][0] <= true <= fitted["ci95"][1], (key, fitted)
    assert result["warnings"] == []
    # the article replayed alone leaves the force noise through its compliance, 4 µm, above its encoder's 1.4
    assert 0.002 < result["residual_rms"]["test_position_mm"] < 0.008


@pytest.mark.parametrize("delay_ticks", [0, 2])
def test_the_article_replayed_alone_follows_the_plants(delay_ticks):
    """The direct stage's replay of the article alone, fed the plant's true force, gives the plant's
    true article position to a fifth of its encoder's count (5 µm), past the rate limit and with a
    measurement delay: the model of the fit's direct stage is the plant's, to well under the 4 µm
    that the measured force's noise leaves in the fit's residual."""
    bench = _bench(*_article(TRUE), f"io.measurement_delay_ticks={delay_ticks}").without_sensor_noise()
    record = predict(bench, ARTICLE_DISTURBANCE)
    samples = record.samples.copy()
    samples[:, column("force_n")] = record.channel("force_true_n")
    replayed = article_alone_mm(bench, Record(record.period_s, samples))
    truth = record.channel("test_position_true_mm")
    assert np.abs(record.channel("test_velocity_true_mm_s")).max() == pytest.approx(TRUE["rate_limit_mm_s"], rel=0.1)
    error_mm = replayed - truth
    assert np.abs(error_mm).max() < 1e-3  # measured 0.56 and 0.70 µm
    assert np.sqrt(np.mean(error_mm**2)) < 4e-4  # measured 0.26 and 0.28 µm, against the fit's 4 µm of residual


def test_article_keys_belong_to_their_model():
    with pytest.raises(ConfigError, match="test_article.position_gain_1_s belongs to the active test article; the bench's is compliant"):
        estimate(_bench(), [], ["test_article.position_gain_1_s"])
    with pytest.raises(ConfigError, match="test_article.stiffness_n_per_mm belongs to the compliant"):
        estimate(_bench(*ACTIVE), [], ["test_article.stiffness_n_per_mm"])


def test_the_articles_intervals_cover_the_truth_over_noise_seeds():
    """Over 8 noise seeds each 95 % interval of the four article keys covers the truth at least 6
    times (issue 14's 15 of 20), each estimate within 3 % (the fits of
    :func:`tests.unit.identification_coverage.article_fit_seed`, whose table docs/identification.md
    shows). The direct stage replays the article alone from its set-point and the measured force;
    the first stage alone (through the controller) kept a bias its intervals missed (compliance
    [0.600002, 0.60052] for a truth of 0.6)."""
    from tests.unit.identification_coverage import ARTICLE_SEEDS, article_fit_seed, summary  # it imports this module

    rows = summary([article_fit_seed(seed) for seed in range(ARTICLE_SEEDS)])
    assert set(rows) == {f"test_article.{key}" for key in TRUE}
    for key, row in rows.items():
        assert row["covered"] >= 6, (key, row)
        assert row["largest_error"] < 0.03, (key, row)
