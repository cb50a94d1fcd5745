"""The discrete force controller: designed gains, each path's sign and size, saturation,
open loop, bumpless switching and purity of ``step``."""

import math

import numpy as np
import pytest

from loadsim.controller import step as control
from loadsim.controller.design import design_controller, designed_gains
from loadsim.physics.bench import load_bench
from loadsim.physics.linear import linearise
from tests.conftest import BENCHES

SHIPPED = BENCHES / "metu-2014.yaml"
EXTENDING_V, RETRACTING_V = 0.5, -0.5  # measured spool positions
REF_RATE_N_S = 50_000.0
TEST_SPEED_MM_S = 20.0
PERIOD_S = 1e-3  # the shipped bench's control period


def _bench(*overrides: str):
    return load_bench(SHIPPED, list(overrides))


def _run(state, params, ticks, first_tick=0, ref_rate_n_s=0.0, error_n=0.0, speed_mm_s=0.0, spool_v=EXTENDING_V):
    """Commands of ``ticks`` steps from global tick ``first_tick``: force reference ramping at
    ``ref_rate_n_s``, measured force ``error_n`` below it, test article at exactly ``speed_mm_s``."""
    commands = np.empty(ticks)
    for i in range(ticks):
        t_s = (first_tick + i) * PERIOD_S
        ref_n = ref_rate_n_s * t_s
        commands[i] = control.step(state, params, ref_n, ref_n - error_n, spool_v, speed_mm_s * t_s)
    return commands


# ---------------------------------------------------------------- design


def test_designed_gains_follow_the_linear_model(bench):
    """Reference gain = K* x 1/(force integrator gain), disturbance gain = A/K_q, per direction."""
    p = design_controller(bench)
    ref = bench.controller.reference_ff
    assert (ref.scale_extension, ref.scale_retraction) == (0.75, 0.78)
    ext, ret = linearise(bench, "extension"), linearise(bench, "retraction")
    assert p.reference_gain_extension_v_s_per_n == pytest.approx(0.75 * ext.reference_ff_gain_v_s_per_n, rel=1e-12)
    assert p.reference_gain_retraction_v_s_per_n == pytest.approx(0.78 * ret.reference_ff_gain_v_s_per_n, rel=1e-12)
    assert p.disturbance_gain_extension_v_per_mm_s == pytest.approx(ext.disturbance_ff_gain_v_per_mm_s, rel=1e-12)
    assert p.disturbance_gain_retraction_v_per_mm_s == pytest.approx(ret.disturbance_ff_gain_v_per_mm_s, rel=1e-12)
    # thesis eq. 4.43: about 0.043 / 0.051 V per mm/s
    assert p.disturbance_gain_extension_v_per_mm_s == pytest.approx(0.043, rel=0.05)
    assert p.disturbance_gain_retraction_v_per_mm_s == pytest.approx(0.051, rel=0.05)
    assert p.kp_v_per_n == bench.controller.kp_v_per_n == 0.0065
    assert p.max_command_v == bench.valve.max_command_v
    assert bench.controller.period_s == PERIOD_S


def test_configured_gains_override_the_designed_ones(bench):
    """A gain given in the bench replaces the designed one (the reference gain still times K*)."""
    p = design_controller(
        _bench(
            "controller.reference_ff.gain_extension_v_s_per_n=5e-5",
            "controller.disturbance_ff.gain_retraction_v_per_mm_s=0.1",
        )
    )
    designed = designed_gains(bench)
    assert p.reference_gain_extension_v_s_per_n == pytest.approx(0.75 * 5e-5, rel=1e-12)
    assert p.reference_gain_retraction_v_s_per_n == pytest.approx(0.78 * designed["reference_retraction_v_s_per_n"], rel=1e-12)
    assert p.disturbance_gain_retraction_v_per_mm_s == pytest.approx(0.1, rel=1e-12)
    assert p.disturbance_gain_extension_v_per_mm_s == pytest.approx(designed["disturbance_extension_v_per_mm_s"], rel=1e-12)


def test_disabled_path_has_zero_gains(bench):
    """Switching one feedforward path off zeroes both its gains and leaves the other path alone."""
    on = design_controller(bench)
    no_ref = design_controller(_bench("controller.reference_ff.enabled=false"))
    assert no_ref.reference_gain_extension_v_s_per_n == no_ref.reference_gain_retraction_v_s_per_n == 0.0
    assert no_ref.disturbance_gain_extension_v_per_mm_s == on.disturbance_gain_extension_v_per_mm_s
    no_dist = design_controller(_bench("controller.disturbance_ff.enabled=false"))
    assert no_dist.disturbance_gain_extension_v_per_mm_s == no_dist.disturbance_gain_retraction_v_per_mm_s == 0.0
    assert no_dist.reference_gain_extension_v_s_per_n == on.reference_gain_extension_v_s_per_n
    assert no_ref.kp_v_per_n == no_dist.kp_v_per_n == on.kp_v_per_n


def test_open_loop_params_have_zero_gains(bench):
    """Open loop: no feedback, no feedforward."""
    p = design_controller(bench, open_loop=True)
    assert p.open_loop == 1.0
    assert p.kp_v_per_n == 0.0
    assert p.reference_gain_extension_v_s_per_n == p.reference_gain_retraction_v_s_per_n == 0.0
    assert p.disturbance_gain_extension_v_per_mm_s == p.disturbance_gain_retraction_v_per_mm_s == 0.0


def test_free_piston_designs_without_feedforward(free_piston):
    """An uncoupled spring has no force loop: the design gives zero feedforward instead of failing."""
    assert set(designed_gains(free_piston).values()) == {0.0}
    p = design_controller(free_piston)
    assert p.reference_gain_extension_v_s_per_n == p.disturbance_gain_retraction_v_per_mm_s == 0.0


# ---------------------------------------------------------------- the paths of u


def test_proportional_feedback_sign_and_size(bench):
    """Feedforward off: F_ref - F = +100 N gives u = +K_p 100 V, -100 N gives -K_p 100 V."""
    p = design_controller(_bench("controller.reference_ff.enabled=false", "controller.disturbance_ff.enabled=false"))
    for error_n in (100.0, -100.0):
        u = _run(control.new_state(), p, 20, ref_rate_n_s=0.0, error_n=error_n)
        np.testing.assert_allclose(u, bench.controller.kp_v_per_n * error_n, rtol=1e-12)
    # with a moving reference the feedback sees only the error
    u = _run(control.new_state(), p, 20, ref_rate_n_s=REF_RATE_N_S, error_n=100.0, spool_v=RETRACTING_V)
    np.testing.assert_allclose(u, 0.65, rtol=1e-12)


@pytest.mark.parametrize(("spool_v", "direction"), [(EXTENDING_V, "extension"), (0.0, "extension"), (RETRACTING_V, "retraction")])
def test_reference_feedforward_on_a_ramp(bench, spool_v, direction):
    """A force ramp of R N/s with zero feedback error settles to u = K* g R within the T_LP = 1 ms
    filter transient; the gain follows the sign of the measured spool (null counts as extension)."""
    p = design_controller(bench)
    scale = 0.75 if direction == "extension" else 0.78
    expected_v = scale * linearise(bench, direction).reference_ff_gain_v_s_per_n * REF_RATE_N_S
    u = _run(control.new_state(), p, 60, ref_rate_n_s=REF_RATE_N_S, spool_v=spool_v)
    assert expected_v > 1.0  # a clearly visible contribution
    assert u[0] == 0.0  # first tick: no reference history yet
    assert 0.5 * expected_v < u[1] < expected_v  # rising, no overshoot
    np.testing.assert_allclose(u[5:], expected_v, rtol=0.01)  # settled after 5 ms
    assert u[-1] == pytest.approx(expected_v, rel=1e-9)


@pytest.mark.parametrize(("spool_v", "direction"), [(EXTENDING_V, "extension"), (RETRACTING_V, "retraction")])
@pytest.mark.parametrize("speed_mm_s", [TEST_SPEED_MM_S, -TEST_SPEED_MM_S])
def test_disturbance_feedforward_on_a_position_ramp(bench, spool_v, direction, speed_mm_s):
    """Test article at V mm/s (exact positions): once the Kalman filter converges u = g_d V,
    with the gain of the measured spool's sign."""
    p = design_controller(bench)
    state = control.new_state()
    u = _run(state, p, 1000, speed_mm_s=speed_mm_s, spool_v=spool_v)
    expected_v = linearise(bench, direction).disturbance_ff_gain_v_per_mm_s * speed_mm_s
    assert state[control.TEST_SPEED_EST] == pytest.approx(speed_mm_s, rel=1e-6)
    np.testing.assert_allclose(u[-300:], expected_v, rtol=1e-4)


def test_command_saturates(bench):
    """|u| never exceeds max_command_v, in either direction."""
    p = design_controller(bench)
    limit_v = bench.valve.max_command_v
    for error_n, expected_v in ((1e4, limit_v), (-1e4, -limit_v), (limit_v / 0.0065 * 1.05, limit_v), (1000.0, 6.5)):
        u = _run(control.new_state(), p, 5, error_n=error_n)
        np.testing.assert_allclose(u, expected_v, rtol=1e-12)


def test_open_loop_passes_the_reference_through_saturated(bench):
    """Open loop: the reference is the valve command in V, whatever the sensors read, within +-max."""
    p = design_controller(bench, open_loop=True)
    state = control.new_state()
    rng = np.random.default_rng(0)
    refs_v = np.concatenate([np.linspace(-14.0, 14.0, 57), [3.0, -3.0, 0.0]])
    for k, ref_v in enumerate(refs_v):
        u = control.step(state, p, ref_v, rng.normal(0, 500), rng.normal(0, 2), 0.01 * k)
        assert u == min(max(ref_v, -10.0), 10.0)


# ---------------------------------------------------------------- bumpless switching


def _switch(bench, before, after, error_n=0.0, settle_ticks=600, after_ticks=400):
    """Run a steady situation (reference ramp, moving test article) with ``before``, switch to
    ``after`` without resetting the state; commands before and after the switch."""
    state = control.new_state()
    kwargs = dict(ref_rate_n_s=REF_RATE_N_S, error_n=error_n, speed_mm_s=TEST_SPEED_MM_S, spool_v=EXTENDING_V)
    u_before = _run(state, before, settle_ticks, **kwargs)
    u_after = _run(state, after, after_ticks, first_tick=settle_ticks, **kwargs)
    return u_before, u_after


def _assert_bumpless(bench, u_before, u_after, expected_new_v):
    blend_time_s, period_s = bench.controller.blend_time_s, bench.controller.period_s
    old_v = u_before[-1]
    contribution_v = old_v - expected_new_v
    assert abs(contribution_v) > 0.3
    assert np.ptp(u_before[-100:]) < 1e-6 * abs(old_v)  # steady before the switch
    steps = np.abs(np.diff(np.concatenate([u_before[-1:], u_after])))
    per_tick = 1 - math.exp(-period_s / blend_time_s)  # the blend's first-tick fraction
    assert steps.max() <= per_tick * abs(contribution_v) * (1 + 1e-6)
    assert steps.max() < 0.02 * abs(contribution_v)
    ticks_5_tau = int(round(5 * blend_time_s / period_s))
    remaining = np.abs(u_after[ticks_5_tau:] - expected_new_v)
    assert remaining.max() < 0.01 * abs(contribution_v)
    assert u_after[-1] == pytest.approx(expected_new_v, abs=1e-3 * abs(contribution_v))


@pytest.mark.parametrize("path", ["reference_ff", "disturbance_ff"])
def test_switching_a_path_off_is_bumpless(bench, path):
    """Disabling a feedforward path mid-run fades its contribution out with the blend time:
    no tick moves the command more than ~2 % of it, and it is gone within 5 time constants."""
    before = design_controller(bench)
    after = design_controller(_bench(f"controller.{path}.enabled=false"))
    u_before, u_after = _switch(bench, before, after)
    ext = linearise(bench, "extension")
    ref_v = 0.75 * ext.reference_ff_gain_v_s_per_n * REF_RATE_N_S
    dist_v = ext.disturbance_ff_gain_v_per_mm_s * TEST_SPEED_MM_S
    assert u_before[-1] == pytest.approx(ref_v + dist_v, rel=1e-4)
    _assert_bumpless(bench, u_before, u_after, dist_v if path == "reference_ff" else ref_v)


def test_switching_a_path_on_is_bumpless(bench):
    """Enabling the reference feedforward mid-run fades its contribution in."""
    before = design_controller(_bench("controller.reference_ff.enabled=false"))
    u_before, u_after = _switch(bench, before, design_controller(bench))
    ext = linearise(bench, "extension")
    new_v = (0.75 * ext.reference_ff_gain_v_s_per_n * REF_RATE_N_S) + ext.disturbance_ff_gain_v_per_mm_s * TEST_SPEED_MM_S
    _assert_bumpless(bench, u_before, u_after, new_v)


def test_changing_kp_is_bumpless(bench):
    """A new K_p given through ``settings=`` takes effect through the blend, not in one tick."""
    error_n = 100.0
    kp_new = 2 * bench.controller.kp_v_per_n
    settings = bench.controller.model_copy(update={"kp_v_per_n": kp_new})
    after = design_controller(bench, settings=settings)
    assert after.kp_v_per_n == kp_new
    u_before, u_after = _switch(bench, design_controller(bench), after, error_n=error_n)
    _assert_bumpless(bench, u_before, u_after, u_before[-1] + (kp_new - bench.controller.kp_v_per_n) * error_n)


# ---------------------------------------------------------------- purity


def test_step_is_pure(bench):
    """Same state and inputs give the same command and the same next state."""
    p = design_controller(bench)
    state = control.new_state()
    _run(state, p, 200, ref_rate_n_s=REF_RATE_N_S, error_n=30.0, speed_mm_s=TEST_SPEED_MM_S)
    twin = state.copy()
    args = (812.0, 790.0, -0.3, 4.1234)
    u1, u2 = control.step(state, p, *args), control.step(twin, p, *args)
    assert u1 == u2
    np.testing.assert_array_equal(state, twin)


def test_step_touches_only_its_own_state(bench):
    """A step writes its state array and nothing else: parameters and other states are untouched."""
    p = design_controller(bench)
    copies = {name: getattr(p, name).copy() for name in ("kalman_phi", "kalman_q", "kalman_p0")}
    other = control.new_state()
    _run(other, p, 10, ref_rate_n_s=REF_RATE_N_S, speed_mm_s=TEST_SPEED_MM_S)
    other_before = other.copy()
    state = control.new_state()
    assert state.shape == (control.STATE_SIZE,) and not state.any()
    _run(state, p, 300, ref_rate_n_s=REF_RATE_N_S, error_n=10.0, speed_mm_s=-TEST_SPEED_MM_S, spool_v=RETRACTING_V)
    np.testing.assert_array_equal(other, other_before)
    for name, value in copies.items():
        np.testing.assert_array_equal(getattr(p, name), value)
    assert state[control.STARTED] == 1.0 and state[control.TEST_SPEED_EST] != 0.0
