"""The bench keys of issue 14 item 2: the valve's flow ratio per direction, its order and damping,
Coulomb friction and internal leakage, in the plant, the linear model, the speed limits and the fit.

Working units mm, N, MPa, s, tonne.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq, fsolve

from loadsim.analysis.estimate import FitRecord, estimate
from loadsim.analysis.predict import predict
from loadsim.errors import ConfigError
from loadsim.physics import linear, plant
from loadsim.physics.bench import BenchConfig, load_bench
from loadsim.physics.numerics import COULOMB_SPEED_MM_S
from loadsim.physics.saturation import check_locus, check_profile, speed_limits_mm_s
from loadsim.profiles import Profile
from loadsim.profiles.library import load_profile, profiles_dir
from tests.conftest import BENCHES

FREE_PISTON = BENCHES / "metu-2014-free-piston.yaml"
#: Every new key at its default, written out.
DEFAULTS = [
    "valve.flow_ratio_extension=1.0",
    "valve.flow_ratio_retraction=1.0",
    "cylinder.coulomb_friction_n=0",
    "cylinder.leakage_mm3_s_per_mpa=0",
    "valve.order=1",
    "valve.damping_ratio=0.7",
]
RATIOS = ["valve.flow_ratio_extension=0.9", "valve.flow_ratio_retraction=1.1"]


def _steady(bench: BenchConfig, command_v: float, duration_s: float = 0.4) -> np.ndarray:
    """The free piston's state after ``duration_s`` at a constant valve command (from mid-stroke)."""
    n = int(round(duration_s / bench.controller.period_s))
    return plant.simulate_open_loop(bench, np.full(n, command_v))[-1]


def _actuator_force_n(bench: BenchConfig, state: np.ndarray) -> float:
    return bench.area_a_mm2 * state[plant.P_A] - bench.area_b_mm2 * state[plant.P_B]


@pytest.mark.parametrize("path", [None, FREE_PISTON], ids=["shipped", "free piston"])
def test_defaults_written_out_change_nothing(path):
    """A prediction with the new keys written at their defaults is bit for bit the one without them."""
    profile_path = profiles_dir() / ("identification/valve-chirp-free-piston.yaml" if path else "thesis/force-tracking-chirp.yaml")
    profile = load_profile(profile_path)
    implicit, explicit = load_bench(path), load_bench(path, DEFAULTS)
    assert plant.plant_params(implicit) == plant.plant_params(explicit)
    a, b = predict(implicit, profile), predict(explicit, profile)
    assert a.samples.shape == b.samples.shape
    assert np.array_equal(a.samples, b.samples, equal_nan=True)


@pytest.mark.parametrize(
    ("setting", "match"),
    [
        ("valve.flow_ratio_extension=0", "flow_ratio_extension"),
        ("valve.flow_ratio_retraction=-1", "flow_ratio_retraction"),
        ("cylinder.coulomb_friction_n=-5", "coulomb_friction_n"),
        ("cylinder.leakage_mm3_s_per_mpa=-0.1", "leakage_mm3_s_per_mpa"),
        ("valve.order=3", "order"),
        ("valve.damping_ratio=0", "damping_ratio"),
    ],
)
def test_bad_values_are_refused(setting, match):
    with pytest.raises(ConfigError, match=match) as error:
        load_bench(None, [setting])
    assert "\n" not in str(error.value)


def test_flow_ratio_scales_the_speed_limits_and_the_feasibility():
    """Each direction's saturation speed scales by its own ratio; the check sees the slower valve."""
    base, scaled = load_bench(), load_bench(None, RATIOS)
    force = np.linspace(-10_000, 10_000, 21)
    (ext0, ret0), (ext1, ret1) = speed_limits_mm_s(base, force), speed_limits_mm_s(scaled, force)
    np.testing.assert_allclose(ext1, 0.9 * ext0, rtol=1e-12)
    np.testing.assert_allclose(ret1, 1.1 * ret0, rtol=1e-12)
    profile = load_profile(profiles_dir() / "thesis" / "loading-3kn-5hz.yaml")
    margins = check_profile(base, profile).margin, check_profile(scaled, profile).margin
    extending = check_profile(base, profile).speed_mm_s > 1.0
    # margin = 1 - |v| / limit: a 0.9 limit leaves 1 - (1 - m) / 0.9 of it while extending
    np.testing.assert_allclose(margins[1][extending], np.maximum(1 - (1 - margins[0][extending]) / 0.9, -1.0), rtol=1e-9, atol=1e-12)


def test_the_check_counts_coulomb_friction():
    """At a steady test-article speed the actuator must also overcome F_c: the margin is the speed
    limit's at the force b v + F_c (tanh(v / v_s) = 1 at 50 mm/s)."""
    bench = load_bench(None, ["cylinder.coulomb_friction_n=2000"])
    time_s = np.arange(200) * bench.controller.period_s
    for speed in (50.0, -50.0):
        result = check_locus(bench, time_s, np.zeros_like(time_s), np.full_like(time_s, speed))
        ext, ret = speed_limits_mm_s(bench, bench.cylinder.viscous_friction_n_s_per_mm * speed + math.copysign(2000.0, speed))
        limit = float(ext) if speed > 0 else float(ret)
        np.testing.assert_allclose(result.margin, 1 - abs(speed) / limit, rtol=1e-9)
        assert result.min_margin < check_locus(load_bench(), time_s, np.zeros_like(time_s), np.full_like(time_s, speed)).min_margin


@pytest.mark.parametrize(("command_v", "ratio"), [(2.0, 0.9), (-2.0, 1.1)])
def test_flow_ratio_sets_the_plants_steady_speed(command_v, ratio):
    """The free piston's steady speed is the speed limit at the command, times the direction's ratio,
    at the actuator force its viscous friction takes."""
    bench = load_bench(FREE_PISTON, RATIOS)
    state = _steady(bench, command_v)
    b = bench.cylinder.viscous_friction_n_s_per_mm
    share = abs(command_v) / bench.valve.max_command_v

    def balance(speed):
        ext, ret = speed_limits_mm_s(bench, b * speed)
        return speed - share * (float(ext) if command_v > 0 else -float(ret))

    expected = brentq(balance, -500, 500)
    assert state[plant.V_P] == pytest.approx(expected, rel=0.005)
    unscaled = _steady(load_bench(FREE_PISTON), command_v)[plant.V_P]
    assert state[plant.V_P] / unscaled == pytest.approx(ratio, rel=0.01)


@pytest.mark.parametrize("command_v", [2.0, -2.0])
def test_coulomb_friction_offsets_the_actuator_force(command_v):
    """At steady speed the actuator delivers b v + F_c (tanh(v / v_s) = 1 well above v_s)."""
    coulomb_n = 300.0
    bench = load_bench(FREE_PISTON, [f"cylinder.coulomb_friction_n={coulomb_n}"])
    state = _steady(bench, command_v)
    speed = state[plant.V_P]
    assert abs(speed) > 20 * COULOMB_SPEED_MM_S
    friction_n = bench.cylinder.viscous_friction_n_s_per_mm * speed + math.copysign(coulomb_n, speed)
    assert _actuator_force_n(bench, state) == pytest.approx(friction_n, abs=1.0)
    without = _steady(load_bench(FREE_PISTON), command_v)
    assert abs(speed) < abs(without[plant.V_P])  # the offset costs speed


def test_coulomb_friction_stays_stable_through_standstill():
    """The friction pole F_c / (v_s m) splits sub-steps: a reversing piston matches a run with
    eight times the sub-steps, and the plant reports the micro-steps it took."""
    bench = load_bench(FREE_PISTON, ["cylinder.coulomb_friction_n=600"])
    t = np.arange(600) * bench.controller.period_s
    command = 1.5 * np.sin(2 * math.pi * 5 * t)
    substeps = bench.simulation.substeps_per_period
    coarse = plant.simulate_open_loop(bench, command)
    fine = plant.simulate_open_loop(bench, command, substeps=8 * substeps)
    assert np.isfinite(coarse).all()
    np.testing.assert_allclose(coarse[:, plant.V_P], fine[:, plant.V_P], atol=0.05)
    params, work = plant.plant_params(bench), plant.new_workspace()
    h = bench.controller.period_s / substeps
    assert params.friction_pole_1_s == pytest.approx(600 / (COULOMB_SPEED_MM_S * bench.moving_mass_t))
    plant.step(np.zeros(plant.STATE_SIZE), 0.0, 0.0, 0.0, params, bench.controller.period_s, substeps, work)
    assert work[0] == math.ceil(params.friction_pole_1_s / plant.STIFF_CHAMBER_LAMBDA_H * h) > 1


def test_coulomb_friction_splits_no_sub_step_at_a_steady_speed():
    """Away from standstill the friction's pole (sech^2 of it) is nil: a piston at a steady speed
    well above v_s takes the micro-steps it takes without the friction, one per sub-step."""
    bench = load_bench(FREE_PISTON, ["cylinder.coulomb_friction_n=600"])
    state = _steady(bench, 2.0)
    assert abs(state[plant.V_P]) > 20 * COULOMB_SPEED_MM_S
    params, work = plant.plant_params(bench), plant.new_workspace()
    plant.step(state.copy(), 2.0, 0.0, 0.0, params, bench.controller.period_s, bench.simulation.substeps_per_period, work)
    assert work[0] == 1
    still = plant.initial_state(bench)  # at rest, about to move: split as at standstill
    plant.step(still, 2.0, 0.0, 0.0, params, bench.controller.period_s, bench.simulation.substeps_per_period, work)
    assert work[0] > 1


def test_leakage_drains_a_held_pressure_difference():
    """With the valve at null and the piston still, each chamber's pressure moves at beta C (p_A - p_B) / V."""
    leakage = 50.0
    bench = load_bench(None, ["test_article.model=rigid", f"cylinder.leakage_mm3_s_per_mpa={leakage}"])
    x = plant.initial_state(bench, 5000.0)
    out = np.empty(plant.STATE_SIZE)
    plant.derivative(x, 0.0, x[plant.X_D], 0.0, plant.plant_params(bench), out)
    flow = leakage * (x[plant.P_A] - x[plant.P_B])
    beta = bench.fluid.bulk_modulus_mpa
    v_a = bench.volume_a0_mm3 + bench.area_a_mm2 * x[plant.X_P]
    v_b = bench.volume_b0_mm3 - bench.area_b_mm2 * x[plant.X_P]
    assert out[plant.P_A] == pytest.approx(-beta * flow / v_a, rel=1e-9)
    assert out[plant.P_B] == pytest.approx(beta * flow / v_b, rel=1e-9)


def test_leakage_takes_its_steady_flow_from_the_valve():
    """At steady speed the valve feeds the piston and the leak: q_A = A_A v + C dp, q_B = A_B v + C dp
    through the orifice law, with the actuator force the friction's (solved here independently)."""
    leakage = 2000.0
    bench = load_bench(FREE_PISTON, [f"cylinder.leakage_mm3_s_per_mpa={leakage}"])
    command_v = 2.0
    state = _steady(bench, command_v, duration_s=0.6)
    kv = bench.flow_gain_mm3_s_v_sqrt_mpa
    lam2 = plant.laminar_drop_mpa(bench) ** 2
    ps = bench.supply.pressure_mpa

    def orifice(drop):
        return kv * command_v * drop / (drop * drop + lam2) ** 0.25

    def equations(unknowns):
        p_a, p_b, v = unknowns
        leak = leakage * (p_a - p_b)
        return [
            orifice(ps - p_a) - bench.area_a_mm2 * v - leak,
            orifice(p_b) - bench.area_b_mm2 * v - leak,
            (bench.area_a_mm2 * p_a - bench.area_b_mm2 * p_b - bench.cylinder.viscous_friction_n_s_per_mm * v) / 1000,
        ]

    p_a, p_b, v = fsolve(equations, [state[plant.P_A], state[plant.P_B], state[plant.V_P]], xtol=1e-12)
    assert state[plant.V_P] == pytest.approx(v, rel=1e-3)
    assert state[plant.P_A] == pytest.approx(p_a, abs=2e-3)
    assert state[plant.P_B] == pytest.approx(p_b, abs=2e-3)
    # on the free piston p_B A_B balances p_A A_A, so the leak runs from B to A: a visible share of the flow
    assert leakage * (p_b - p_a) > 0.01 * bench.area_a_mm2 * v


@pytest.mark.parametrize("direction", linear.DIRECTIONS)
def test_leakage_damps_the_linear_model(direction):
    """Leakage adds (1 + alpha r) C (1 + alpha^2) / (1 + alpha^3) to K_c: the force integrator becomes
    a lag with the finite static gain K_q A_p / K_c, and the hydraulic mode is damped more."""
    leakage = 100.0
    rigid = ["test_article.model=rigid"]
    dry, leaky = (
        linear.linearise(load_bench(None, rigid), direction),
        linear.linearise(load_bench(None, [*rigid, f"cylinder.leakage_mm3_s_per_mpa={leakage}"]), direction),
    )
    bench = load_bench(None, rigid)
    a, r = bench.area_ratio, bench.volume_a0_mm3 / bench.volume_b0_mm3
    coefficient = (1 + a * r) * leakage * (1 + a**2) / (1 + a**3)
    assert leaky.leakage_coefficient_mm3_s_mpa == pytest.approx(coefficient)
    assert leaky.pressure_flow_mm3_s_mpa - dry.pressure_flow_mm3_s_mpa == pytest.approx(coefficient)
    assert dry.den[3] == 0.0 and leaky.den[3] == pytest.approx(coefficient * bench.spring_stiffness_n_per_mm)
    static = np.polyval(leaky.fu_num, 0.0) / np.polyval(leaky.den, 0.0)
    assert static == pytest.approx(leaky.flow_gain_mm3_s_v * bench.area_a_mm2 / coefficient)

    def mode_damping(model):
        pole = max(model.poles_rad_s, key=lambda s: s.imag)
        return -pole.real / abs(pole)

    assert mode_damping(leaky) > mode_damping(dry)
    assert leaky.flow_gain_mm3_s_v == dry.flow_gain_mm3_s_v


@pytest.mark.parametrize(("direction", "ratio"), [("extension", 0.9), ("retraction", 1.1)])
def test_flow_ratio_scales_the_linear_flow_gain(direction, ratio):
    """Each direction's K_q takes its own ratio (K_c too at the critical point, where it is 0 anyway)."""
    rigid = ["test_article.model=rigid"]
    base = linear.linearise(load_bench(None, rigid), direction)
    scaled = linear.linearise(load_bench(None, rigid + RATIOS), direction)
    assert scaled.flow_gain_mm3_s_v == pytest.approx(ratio * base.flow_gain_mm3_s_v, rel=1e-12)
    assert scaled.reference_ff_gain_v_s_per_n == pytest.approx(base.reference_ff_gain_v_s_per_n / ratio, rel=1e-12)


def test_flow_ratios_and_coulomb_are_fitted_from_the_open_loop_valve_chirp():
    """Records of the shipped open-loop valve chirp on a free piston with flow ratios 0.9 / 1.1 and
    150 N of Coulomb friction give them back within 1 %, from ratios of 1 and a 100 N start."""
    truth = {"valve.flow_ratio_extension": 0.9, "valve.flow_ratio_retraction": 1.1, "cylinder.coulomb_friction_n": 150.0}
    profile = load_profile(profiles_dir() / "identification" / "valve-chirp-free-piston.yaml")
    record = predict(load_bench(FREE_PISTON, [f"{key}={value}" for key, value in truth.items()]), profile)
    start = load_bench(FREE_PISTON, ["cylinder.coulomb_friction_n=100"])
    result = estimate(start, [FitRecord(record, "valve chirp", True)], list(truth))
    for key, value in truth.items():
        estimate_ = result["parameters"][key]
        assert estimate_["value"] == pytest.approx(value, rel=0.01), key
        lo, hi = estimate_["ci95"]
        assert lo < estimate_["value"] < hi and hi - lo < 0.02 * value, key
    # the two directions' ratios correlate (their difference drives the piston's drift, which the
    # encoder sees), but both are pinned tightly: no warning
    assert abs(result["correlations"]["valve.flow_ratio_extension"]["valve.flow_ratio_retraction"]) > 0.95
    assert result["warnings"] == []


def test_a_fit_of_coulomb_friction_needs_a_positive_start():
    """Coulomb friction and leakage default to 0: the fit asks for a start (--set), as for any zero key."""
    record = predict(load_bench(FREE_PISTON), load_profile(profiles_dir() / "identification" / "valve-chirp-free-piston.yaml"))
    for key in ("cylinder.coulomb_friction_n", "cylinder.leakage_mm3_s_per_mpa"):
        with pytest.raises(ConfigError, match=f"{key} starts at 0.0; a fit needs a positive starting value"):
            estimate(load_bench(FREE_PISTON), [FitRecord(record, "valve chirp", True)], [key], max_iterations=1)


def _second_order_step_v(t_s: np.ndarray, zeta: float, w_n: float) -> np.ndarray:
    """The unit step response of w_n^2 / (s^2 + 2 zeta w_n s + w_n^2), 0 < zeta < 1."""
    w_d = w_n * math.sqrt(1 - zeta**2)
    phi = math.acos(zeta)
    return 1 - np.exp(-zeta * w_n * t_s) * np.sin(w_d * t_s + phi) / math.sqrt(1 - zeta**2)


@pytest.mark.parametrize("zeta", [0.4, 0.7])
def test_a_second_order_spool_follows_its_mode(zeta):
    """valve.order 2: the spool's step response is the second-order one at w_n = 2 pi bandwidth_hz
    (with its overshoot), and the spool speed is a state."""
    bench = load_bench(FREE_PISTON, ["valve.order=2", f"valve.damping_ratio={zeta}"])
    command_v = 2.0
    states = plant.simulate_open_loop(bench, np.full(40, command_v))
    t_s = np.arange(41) * bench.controller.period_s
    expected = command_v * _second_order_step_v(t_s, zeta, 2 * math.pi * bench.valve.bandwidth_hz)
    np.testing.assert_allclose(states[:, plant.X_V], expected, atol=2e-4)
    assert states[:, plant.X_V].max() > command_v * 1.01  # the overshoot a first-order lag has not
    w_n = 2 * math.pi * bench.valve.bandwidth_hz
    speed = command_v * w_n / math.sqrt(1 - zeta**2) * np.exp(-zeta * w_n * t_s) * np.sin(w_n * math.sqrt(1 - zeta**2) * t_s)
    np.testing.assert_allclose(states[:, plant.V_V], speed, atol=0.2)
    first = plant.simulate_open_loop(load_bench(FREE_PISTON), np.full(40, command_v))
    assert (first[:, plant.V_V] == 0).all() and first[:, plant.X_V].max() <= command_v


def test_a_fast_second_order_spool_splits_its_sub_steps():
    """A 2 kHz second-order spool (omega_n h = 2.5 on a sub-step) is split into micro-steps: it matches
    a run with eight times the sub-steps."""
    bench = load_bench(FREE_PISTON, ["valve.order=2", "valve.bandwidth_hz=2000", "valve.damping_ratio=0.5"])
    t = np.arange(300) * bench.controller.period_s
    command = 1.5 * np.sign(np.sin(2 * math.pi * 10 * t))
    coarse = plant.simulate_open_loop(bench, command)
    fine = plant.simulate_open_loop(bench, command, substeps=8 * bench.simulation.substeps_per_period)
    assert np.isfinite(coarse).all()
    np.testing.assert_allclose(coarse[:, plant.X_V], fine[:, plant.X_V], atol=1e-3)
    np.testing.assert_allclose(coarse[:, plant.V_P], fine[:, plant.V_P], atol=0.05)


def test_the_linear_model_takes_the_second_order_spool():
    """G_FU's spool poles are -zeta w_n +- j w_n sqrt(1 - zeta^2) in place of the lag's -1/T_a."""
    zeta = 0.6
    bench = load_bench(None, ["test_article.model=rigid", "valve.order=2", f"valve.damping_ratio={zeta}"])
    model = linear.linearise(bench, "extension")
    w_n = 2 * math.pi * bench.valve.bandwidth_hz
    spool = complex(-zeta * w_n, w_n * math.sqrt(1 - zeta**2))
    assert min(abs(pole - spool) for pole in model.poles_rad_s) < 1e-6 * w_n
    assert len(model.poles_rad_s) == 5
    s = 1j * np.array([10.0, 300.0, 3000.0])
    np.testing.assert_allclose(model.g_fu_at(s), [complex(model.g_fu(x)) for x in s], rtol=1e-9)


def test_damping_ratio_is_fitted_only_on_a_second_order_spool():
    record = predict(load_bench(FREE_PISTON), load_profile(profiles_dir() / "identification" / "valve-chirp-free-piston.yaml"))
    with pytest.raises(ConfigError, match="valve.damping_ratio: the bench's spool is first order"):
        estimate(load_bench(FREE_PISTON), [FitRecord(record, "valve chirp", True)], ["valve.damping_ratio"], max_iterations=1)


def test_a_second_order_spool_is_fitted_from_the_spool_channel():
    """On a second-order spool, bandwidth and damping come back from a short open-loop valve chirp."""
    truth = {"valve.bandwidth_hz": 90.0, "valve.damping_ratio": 0.5}
    profile = Profile.model_validate({
        "name": "open-loop valve chirp", "mode": "open_loop",
        "reference": [{"type": "chirp", "duration_s": 3, "amplitude": 1.5, "start_hz": 2, "end_hz": 120, "sweep": "linear"}],
    })  # fmt: skip
    record = predict(load_bench(FREE_PISTON, ["valve.order=2"] + [f"{key}={value}" for key, value in truth.items()]), profile)
    result = estimate(load_bench(FREE_PISTON, ["valve.order=2"]), [FitRecord(record, "valve chirp", True)], list(truth))
    for key, value in truth.items():
        assert result["parameters"][key]["value"] == pytest.approx(value, rel=0.01), key
        lo, hi = result["parameters"][key]["ci95"]
        assert lo <= value <= hi, key
