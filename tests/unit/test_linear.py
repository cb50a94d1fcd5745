"""Linear analysis against the thesis (eqs. 4.38-4.53, Tables 4-1 and 4-2) and hand calculations."""

import math

import numpy as np
import pytest

from loadsim.errors import ConfigError
from loadsim.physics.bench import load_bench
from loadsim.physics.figures import bench_figures
from loadsim.physics.linear import DIRECTIONS, closed_loop_figures, dual_ten_band_hz, linearise
from tests.conftest import BENCHES

# Thesis Table 4-2 (K_p = 0.0065 V/N): extension, retraction.
TABLE_4_2 = {
    "bandwidth_hz": (36.5, 30.6),
    "phase_margin_deg": (71.5, 73.8),
    "gain_margin_db": (26.9, 28.2),
    "dual_ten_magnitude_hz": (21.4, 17.2),
    "dual_ten_phase_hz": (4.6, 3.9),
    "velocity_error_constant_1_s": (164.8, 142.7),
}


@pytest.fixture(scope="module")
def figures(bench):
    return bench_figures(bench)


@pytest.mark.parametrize("key", sorted(TABLE_4_2))
def test_closed_loop_figures_reproduce_table_4_2(figures, key):
    ext, ret = TABLE_4_2[key]
    assert figures["extension"]["closed_loop"][key] == pytest.approx(ext, rel=0.02)
    assert figures["retraction"]["closed_loop"][key] == pytest.approx(ret, rel=0.02)


def test_integrator_gains_reproduce_eqs_4_38_and_4_40(figures):
    assert figures["extension"]["dc_gain_n_per_v_s"] == pytest.approx(2.53e4, rel=0.01)
    assert figures["retraction"]["dc_gain_n_per_v_s"] == pytest.approx(2.19e4, rel=0.01)


def test_feedforward_gains_reproduce_eqs_4_46_to_4_53(figures):
    assert figures["extension"]["disturbance_ff_gain_v_per_mm_s"] == pytest.approx(0.043, rel=0.02)
    assert figures["retraction"]["disturbance_ff_gain_v_per_mm_s"] == pytest.approx(0.051, rel=0.02)
    assert figures["extension"]["reference_ff_gain_v_s_per_n"] == pytest.approx(4.0e-5, rel=0.02)
    assert figures["retraction"]["reference_ff_gain_v_s_per_n"] == pytest.approx(4.6e-5, rel=0.02)


@pytest.mark.parametrize("direction", ["extension", "retraction"])
def test_poles_and_zeros_reproduce_table_4_1(figures, direction):
    poles = sorted(figures[direction]["poles_rad_s"])
    expected = sorted([[0.0, 0.0], [-500.0, 0.0], [-406.0, 2640.0], [-406.0, -2640.0]])
    for (re, im), (re0, im0) in zip(poles, expected):
        assert re == pytest.approx(re0, abs=0.02 * 500 + 1e-9)
        assert im == pytest.approx(im0, rel=0.02)
    zeros = sorted(figures[direction]["disturbance_zeros_rad_s"])
    assert [z[0] for z in zeros] == pytest.approx([-406, -406], rel=0.02)
    assert sorted(abs(z[1]) for z in zeros) == pytest.approx([2613, 2613], rel=0.02)


def test_disturbance_transfer_keeps_the_leading_minus(bench):
    """Erratum: G_FXd(0+) must be -k_s s/s -> negative: the article moving away unloads the spring."""
    g = linearise(bench, "extension").g_fxd
    assert np.real(g(1j * 1.0)) < 0
    assert abs(g(1j * 1.0)) == pytest.approx(bench.spring_stiffness_n_per_mm * 0.98, rel=0.02)


def test_no_load_maximum_speeds(figures):
    assert figures["max_speed_mm_s"]["extension"] == pytest.approx(229, abs=1.0)
    assert figures["max_speed_mm_s"]["retraction"] == pytest.approx(198, abs=1.0)


def _hand_figures(piston_mm, rod_mm, dead_mm, stroke_mm, mass_kg, b, ks, flow_l_min, drop_mpa, umax_v, ps, beta, kp):
    """The null-point linearisation done from first principles, independently of the code."""
    aa = math.pi / 4 * piston_mm**2
    ab = math.pi / 4 * (piston_mm**2 - rod_mm**2)
    alpha = ab / aa
    va = aa * (dead_mm + stroke_mm / 2)
    vb = ab * (dead_mm + stroke_mm / 2)
    kv = flow_l_min * 1e6 / 60 / umax_v / math.sqrt(drop_mpa)
    m = mass_kg / 1000
    # extension: p_A = alpha^3 ps / (1 + alpha^3), p_B = alpha^2 ps / (1 + alpha^3)
    pa = alpha**3 * ps / (1 + alpha**3)
    pb = alpha**2 * ps / (1 + alpha**3)
    kq = {"extension": kv * (math.sqrt(ps - pa) + alpha * va / vb * math.sqrt(pb))}
    # retraction: p_A = alpha ps / (1 + alpha^3), p_B = ps / (1 + alpha^3)
    pa = alpha * ps / (1 + alpha**3)
    pb = ps / (1 + alpha**3)
    kq["retraction"] = kv * (math.sqrt(pa) + alpha * va / vb * math.sqrt(ps - pb))
    c = va / beta
    area = (1 + alpha**2 * va / vb) * aa
    omega2 = (area * aa + c * ks) / (c * m)
    out = {}
    for d, q in kq.items():
        integ = q * ks * aa / (area * aa + c * ks)
        out[d] = {
            "dc_gain_n_per_v_s": integ,
            "disturbance_ff_gain_v_per_mm_s": area / q,
            "reference_ff_gain_v_s_per_n": 1 / integ,
            "mode_real_rad_s": -b / (2 * m),
            "mode_imag_rad_s": math.sqrt(omega2 - (b / (2 * m)) ** 2),
            "velocity_error_constant_1_s": kp * integ,
        }
    g = flow_l_min * 1e6 / 60 / math.sqrt(drop_mpa)
    out["max_speed_mm_s"] = {
        "extension": g / (aa * math.sqrt(1 + alpha**3)) * math.sqrt(ps),
        "retraction": g / (aa * math.sqrt(1 + alpha**3)) * math.sqrt(alpha * ps),
    }
    return out


@pytest.mark.parametrize(
    ("overrides", "hand"),
    [
        (["spring.stiffness_n_per_mm=565"], dict(ks=565, flow_l_min=25, ps=12)),
        (["valve.rated_flow_l_min=40", "supply.pressure_mpa=10"], dict(ks=1130, flow_l_min=40, ps=10)),
        (
            ["cylinder.piston_diameter_mm=80", "cylinder.rod_diameter_mm=50", "fluid.bulk_modulus_mpa=1600"],
            dict(ks=1130, flow_l_min=25, ps=12, piston_mm=80, rod_mm=50, beta=1600),
        ),
    ],
)
def test_other_benches_follow_the_physics(overrides, hand):
    bench = load_bench(BENCHES / "metu-2014.yaml", overrides)
    params = dict(piston_mm=60, rod_mm=30, dead_mm=15, stroke_mm=200, mass_kg=8, b=6.5, drop_mpa=3.5, umax_v=10, beta=1300, kp=0.0065)
    params.update(hand)
    expected = _hand_figures(**params)
    got = bench_figures(bench)
    for d in ("extension", "retraction"):
        for key in ("dc_gain_n_per_v_s", "disturbance_ff_gain_v_per_mm_s", "reference_ff_gain_v_s_per_n"):
            assert got[d][key] == pytest.approx(expected[d][key], rel=1e-6), (d, key)
        assert got[d]["closed_loop"]["velocity_error_constant_1_s"] == pytest.approx(expected[d]["velocity_error_constant_1_s"], rel=1e-4)
        mode = next(p for p in got[d]["poles_rad_s"] if p[1] > 0)
        assert mode[0] == pytest.approx(expected[d]["mode_real_rad_s"], rel=1e-6)
        assert mode[1] == pytest.approx(expected[d]["mode_imag_rad_s"], rel=1e-6)
    for d in ("extension", "retraction"):
        assert got["max_speed_mm_s"][d] == pytest.approx(expected["max_speed_mm_s"][d], rel=1e-9)


def test_a_stiffer_loop_has_less_phase_margin(bench):
    model = linearise(bench, "extension")
    soft = closed_loop_figures(model, 0.004)
    stiff = closed_loop_figures(model, 0.015)
    assert stiff["phase_margin_deg"] < soft["phase_margin_deg"]
    assert stiff["bandwidth_hz"] > soft["bandwidth_hz"]
    # Thesis 4.2.2: K_p = 0.015 gives a -3 dB bandwidth of about 86 Hz.
    assert stiff["bandwidth_hz"] == pytest.approx(86, rel=0.05)


def test_dual_ten_of_a_first_order_lag_by_hand():
    """1/(tau s + 1): |gain| = -1 dB at w tau = sqrt(10^0.1 - 1); phase -10 deg at w tau = tan 10 deg."""
    import control

    tau = 0.01
    lag = control.tf([1], [tau, 1])
    mag_hz, phase_hz = dual_ten_band_hz(lambda w: lag(1j * w))
    assert mag_hz == pytest.approx(math.sqrt(10**0.1 - 1) / tau / (2 * math.pi), rel=1e-6)
    assert phase_hz == pytest.approx(math.tan(math.radians(10)) / tau / (2 * math.pi), rel=1e-6)


def test_operating_point_away_from_null_adds_damping(bench):
    """Away from null K_c > 0: the integrator becomes a slow real pole and damping grows."""
    model = linearise(bench, "extension", spool_v=2.0, load_pressure_mpa=1.0)
    assert model.pressure_flow_mm3_s_mpa > 0
    assert all(p.real < 0 for p in model.poles_rad_s)
    with pytest.raises(ValueError):
        linearise(bench, "extension", spool_v=-1.0)


def test_free_piston_has_no_force_loop(free_piston):
    with pytest.raises(ConfigError, match="free piston"):
        linearise(free_piston, "extension")


@pytest.mark.parametrize("direction", DIRECTIONS)
@pytest.mark.parametrize("ticks", [1, 2, 5])
def test_an_io_delay_takes_omega_c_t_of_phase_margin_at_the_same_crossover(bench, direction, ticks):
    """e^(-sT) has unit gain and phase -wT: the crossover stays, the phase margin falls by
    360 f_c T degrees, and the gain margin falls too (the -180 deg crossing comes earlier)."""
    model = linearise(bench, direction)
    kp = bench.controller.kp_v_per_n
    plain = closed_loop_figures(model, kp)
    delay_s = ticks * bench.controller.period_s
    delayed = bench_figures(load_bench(BENCHES / "metu-2014.yaml", [f"io.command_delay_ticks={ticks}"]))[direction]["closed_loop"]
    f_c = plain["gain_crossover_hz"]
    assert 20 < f_c < 30  # K_p = 0.0065 V/N on the thesis bench
    assert delayed["gain_crossover_hz"] == pytest.approx(f_c, rel=1e-9)
    assert delayed["phase_margin_deg"] == pytest.approx(plain["phase_margin_deg"] - 360 * f_c * delay_s, abs=1e-3)
    assert delayed["gain_margin_db"] < plain["gain_margin_db"] - 3 * ticks
    assert delayed["velocity_error_constant_1_s"] == pytest.approx(plain["velocity_error_constant_1_s"], rel=1e-9)
    # Split between command and measurement, the same loop delay gives the same figures.
    split = load_bench(BENCHES / "metu-2014.yaml", [f"io.measurement_delay_ticks={ticks}"])
    assert bench_figures(split)[direction]["closed_loop"] == delayed


def test_the_exact_delay_agrees_with_a_high_order_pade_approximation(bench):
    """An independent check: python-control's margins of K_p G_FU with a 10th-order Padé
    approximation of 5 ms agree with the exact figures."""
    import control

    model = linearise(bench, "extension")
    kp = bench.controller.kp_v_per_n
    exact = closed_loop_figures(model, kp, 0.005)
    gm, pm, _, _ = control.margin(kp * model.g_fu * control.tf(*control.pade(0.005, 10)))
    assert exact["phase_margin_deg"] == pytest.approx(pm, abs=0.05)
    assert exact["gain_margin_db"] == pytest.approx(20 * math.log10(gm), abs=0.05)
    assert 20 < exact["phase_margin_deg"] < 35  # 71.5 deg without the delay, 45 deg less at 25 Hz
