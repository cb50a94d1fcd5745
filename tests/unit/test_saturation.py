"""Saturation curves, feasibility of load loci and the loading-limit table (thesis chapter 2)."""

import math

import numpy as np
import pytest

from loadsim.errors import ConfigError
from loadsim.physics.saturation import (
    check_locus,
    check_profile,
    loaded_test_velocity_mm_s,
    loading_limits,
    saturation_curves,
    speed_limits_mm_s,
)
from loadsim.profiles import Profile


def _sine_profile(amplitude_n: float, freq_hz: float, duration_s: float = 3.0) -> Profile:
    return Profile.model_validate(
        {
            "name": f"{amplitude_n} N at {freq_hz} Hz",
            "reference": [{"type": "sine", "duration_s": duration_s, "amplitude": amplitude_n, "freq_hz": freq_hz}],
        }
    )


def test_curves_follow_the_corrected_orifice_law(bench):
    """Eqs. 2.2/2.3 with the erratum fixed: alpha^3 under the root and alpha p_s in retraction."""
    g = bench.full_open_conductance_mm3_s_sqrt_mpa
    aa, a, ps = bench.area_a_mm2, bench.area_ratio, bench.supply.pressure_mpa
    force = np.array([-10_000.0, 0.0, 10_000.0])
    ext, ret = speed_limits_mm_s(bench, force)
    assert ext == pytest.approx(g / (aa * math.sqrt(1 + a**3)) * np.sqrt(ps - force / aa))
    assert ret == pytest.approx(g / (aa * math.sqrt(1 + a**3)) * np.sqrt(a * ps + force / aa))
    assert float(ext[1]) == pytest.approx(229, abs=1) and float(ret[1]) == pytest.approx(198, abs=1)


def test_curves_end_at_the_static_force_capability(bench):
    curves = saturation_curves(bench, points=11)
    aa, a, ps = bench.area_a_mm2, bench.area_ratio, bench.supply.pressure_mpa
    assert curves["force_n"][0] == pytest.approx(-a * ps * aa)
    assert curves["force_n"][-1] == pytest.approx(ps * aa)
    assert curves["extension_speed_mm_s"][-1] == 0.0
    assert curves["retraction_speed_mm_s"][0] == 0.0
    assert all(v <= 0 for v in curves["retraction_speed_mm_s"])


def test_friction_and_inertia_lower_the_zero_force_limit(rigid_bench):
    """With v_p = dF/dt/k_s, friction b_p v_p takes force: 223.9/193.2 mm/s at F = 0 (domain.md)."""
    t = np.arange(0, 0.011, 1e-3)
    for speed, limit in ((1.0, 223.9), (-1.0, 193.2)):
        margins = []
        for ratio in (0.998, 1.002):
            force = rigid_bench.spring_stiffness_n_per_mm * speed * limit * ratio * (t - t[5])
            margins.append(check_locus(rigid_bench, t, force, np.zeros_like(t)).margin[5])
        assert margins[0] > 0 > margins[1]


def test_15_kn_sine_passes_at_2_hz_and_is_flagged_at_3_hz(rigid_bench):
    assert check_profile(rigid_bench, _sine_profile(15_000, 2.0)).feasible
    result = check_profile(rigid_bench, _sine_profile(15_000, 3.0))
    assert not result.feasible
    # 15 kN at 3 Hz needs 2 pi 3 15000 / 1130 = 250 mm/s through F = 0.
    worst = min(result.violations, key=lambda v: abs(v.worst_force_n))
    assert abs(worst.required_speed_mm_s) == pytest.approx(250.2, rel=0.02)
    assert all(v.end_s >= v.start_s for v in result.violations)
    assert {v.direction for v in result.violations} == {"extension", "retraction"}


def test_compliant_test_article_flags_10_kn_at_1_hz(bench, rigid_bench):
    profile = _sine_profile(10_000, 1.0)
    assert check_profile(rigid_bench, profile).feasible
    result = check_profile(bench, profile)
    assert not result.feasible
    assert result.min_margin < 0


def test_compliant_article_speed_matches_its_impedance(bench):
    """Steady sine: |v_d| = w F / |k - m w^2 + j c w| (about 250 mm/s at 10 kN, 1 Hz)."""
    period_s = 1e-3
    t = np.arange(0, 10, period_s)
    force = 10_000 * np.sin(2 * math.pi * t)
    speed = loaded_test_velocity_mm_s(bench, force, np.zeros_like(t), period_s)
    art = bench.test_article
    w = 2 * math.pi
    expected = w * 10_000 / abs(complex(art.stiffness_n_per_mm - art.mass_kg * 1e-3 * w**2, art.damping_n_s_per_mm * w))
    assert np.abs(speed[-2000:]).max() == pytest.approx(expected, rel=0.01)
    assert expected == pytest.approx(250, rel=0.03)


def test_compliant_article_follows_a_slow_setpoint(bench):
    period_s = 1e-3
    t = np.arange(0, 20, period_s)
    setpoint = 5 * np.sin(2 * math.pi * 0.2 * t)
    speed = loaded_test_velocity_mm_s(bench, np.zeros_like(t), setpoint, period_s)
    assert speed[-5000:] == pytest.approx(np.gradient(setpoint, period_s)[-5000:], abs=0.3)


def test_margin_fraction_asks_for_headroom(rigid_bench):
    profile = _sine_profile(15_000, 2.0)
    plain = check_profile(rigid_bench, profile)
    assert 0 < plain.min_margin < 0.5
    assert check_profile(rigid_bench, profile, margin_fraction=plain.min_margin * 0.9).feasible
    assert not check_profile(rigid_bench, profile, margin_fraction=plain.min_margin * 1.1).feasible
    with pytest.raises(ConfigError):
        check_profile(rigid_bench, profile, margin_fraction=1.5)


def test_force_beyond_the_actuator_is_flagged(rigid_bench):
    over = 1.01 * rigid_bench.supply.pressure_mpa * rigid_bench.area_a_mm2
    t = np.arange(0, 1, 1e-3)
    result = check_locus(rigid_bench, t, np.full_like(t, over), np.zeros_like(t))
    assert not result.feasible and result.min_margin == -1.0


def test_open_loop_profiles_have_no_force_locus(bench):
    profile = Profile.model_validate(
        {"name": "valve", "mode": "open_loop", "reference": [{"type": "sine", "duration_s": 1, "amplitude": 3, "freq_hz": 1}]}
    )
    with pytest.raises(ConfigError, match="open_loop"):
        check_profile(bench, profile)


def _ellipse_limit_hz(bench, amplitude_n, v_d):
    """Brute force over a dense (amplitude, phase) grid, without friction or inertia terms."""
    ks = bench.spring_stiffness_n_per_mm
    theta = np.linspace(0, 2 * math.pi, 4001)
    best = 0.0
    for f in np.arange(0.02, 40, 0.02):
        ok = True
        for vd in (v_d, -v_d):
            v = amplitude_n * 2 * math.pi * f * np.cos(theta) / ks + vd
            ext, ret = speed_limits_mm_s(bench, amplitude_n * np.sin(theta))
            if np.any(np.where(v >= 0, v > ext, -v > ret)):
                ok = False
        if not ok:
            break
        best = f
    return best


def test_loading_limits_are_computed_not_copied(rigid_bench):
    """Table 2-3 rounds down; table 2-2's 5 kN at 6 Hz does not follow from the model."""
    at_rest = {row["amplitude_n"]: row["max_frequency_hz"] for row in loading_limits(rigid_bench, [1000, 15_000])}
    assert at_rest[15_000] >= 2.0  # table 2-3 says 2 Hz
    assert at_rest[15_000] == pytest.approx(_ellipse_limit_hz(rigid_bench, 15_000, 0.0), rel=0.05)
    moving = {row["amplitude_n"]: row["max_frequency_hz"] for row in loading_limits(rigid_bench, [1000, 5000], 100.0)}
    assert moving[5000] < 6.0  # table 2-2 prints 6 Hz; the physics allows well under that
    assert moving[5000] == pytest.approx(_ellipse_limit_hz(rigid_bench, 5000, 100.0), rel=0.05)
    assert moving[1000] >= 10.0  # the 1 kN entry of table 2-2 holds


def test_loading_limit_is_zero_beyond_the_actuator(rigid_bench):
    too_big = 2 * rigid_bench.supply.pressure_mpa * rigid_bench.area_a_mm2
    assert loading_limits(rigid_bench, [too_big])[0]["max_frequency_hz"] == 0.0
