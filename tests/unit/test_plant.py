"""Checks of the nonlinear plant against the physics of domain.md and the linear model.

Benches are the shipped YAML files; working units mm, N, MPa, s, tonne.
"""

from __future__ import annotations

import math
from pathlib import Path

import control
import numpy as np
import pytest

from loadsim.errors import ConfigError
from loadsim.physics import linear, plant
from loadsim.physics.bench import BenchConfig, load_bench

BENCHES = Path(__file__).resolve().parents[2] / "profiles" / "benches"
SHIPPED = BENCHES / "metu-2014.yaml"
FREE_PISTON = BENCHES / "metu-2014-free-piston.yaml"
RIGID = ["test_article.model=rigid"]
#: A second bench: half the spring, a bigger valve, a lower supply.
OTHER_BENCH = RIGID + [
    "spring.stiffness_n_per_mm=565",
    "valve.rated_flow_l_min=40",
    "supply.pressure_mpa=10",
]


def _bench(path: Path, overrides: list[str] | None = None) -> BenchConfig:
    return load_bench(path, overrides or [])


def _speed_limit_coefficient(bench: BenchConfig, command_v: float) -> float:
    """(u / u_max) g / (A_A sqrt(1 + alpha^3)): the no-load speed per sqrt(MPa) at command u."""
    g = bench.full_open_conductance_mm3_s_sqrt_mpa
    alpha = bench.area_ratio
    return command_v / bench.valve.max_command_v * g / (bench.area_a_mm2 * math.sqrt(1 + alpha**3))


def _sub_step_trace(bench: BenchConfig, x0: np.ndarray, command_v: float, duration_s: float, dt_s: float) -> np.ndarray:
    """States every ``dt_s`` (one RK4 step each), rigid article held at x_d = 0."""
    params = plant.plant_params(bench)
    work = plant.new_workspace()
    x = np.array(x0, dtype=float)
    n = int(round(duration_s / dt_s))
    out = np.empty((n + 1, plant.STATE_SIZE))
    out[0] = x
    for k in range(n):
        plant.step(x, command_v, 0.0, 0.0, params, dt_s, 1, work)
        out[k + 1] = x
    return out


def _matrix_pencil_poles(y: np.ndarray, dt_s: float, order: int) -> np.ndarray:
    """Continuous-time poles of a sum of ``order`` damped exponentials sampled every ``dt_s``."""
    n = y.size
    rows = n // 3
    hankel = np.array([y[i : i + rows + 1] for i in range(n - rows)])
    _, _, vt = np.linalg.svd(hankel, full_matrices=False)
    v = vt[:order].T
    z = np.linalg.eigvals(np.linalg.pinv(v[:-1]) @ v[1:])
    return np.log(z.astype(complex)) / dt_s


# --- open-loop validation (thesis 3.2) -------------------------------------------------------


@pytest.fixture(scope="module")
def open_loop_run():
    """Free piston, 3 V 1 Hz valve sine for 5 s from mid-stroke, default sub-steps."""
    bench = _bench(FREE_PISTON)
    period_s = bench.controller.period_s
    n = int(round(5.0 / period_s))
    t_s = np.arange(n) * period_s
    states = plant.simulate_open_loop(bench, 3.0 * np.sin(2 * np.pi * 1.0 * t_s))
    return bench, states, int(round(1.0 / period_s))


def test_open_loop_drifts_toward_extension_every_cycle(open_loop_run):
    """A differential cylinder under a symmetric sine extends faster than it retracts, so it creeps out."""
    _, states, per_cycle = open_loop_run
    x_p = states[::per_cycle, plant.X_P]  # position at every cycle boundary
    assert x_p.size == 6
    drift_mm = np.diff(x_p)
    assert np.all(drift_mm > 0.5), drift_mm
    assert np.ptp(drift_mm) < 0.05 * drift_mm.mean(), drift_mm


def test_open_loop_drift_per_cycle_matches_speed_asymmetry(open_loop_run):
    """Drift per 1 Hz cycle is (v_ext - v_ret)/pi: the integral of the two half-sine speed peaks."""
    bench, states, per_cycle = open_loop_run
    c = _speed_limit_coefficient(bench, 3.0)
    ps = bench.supply.pressure_mpa
    expected_mm = c * (math.sqrt(ps) - math.sqrt(bench.area_ratio * ps)) / math.pi
    drift_mm = np.diff(states[::per_cycle, plant.X_P])
    assert drift_mm[1:].mean() == pytest.approx(expected_mm, rel=0.05)


def test_open_loop_peak_speeds_match_orifice_prediction(open_loop_run):
    """Peak speeds at 3 V are the steady orifice limits: extension sqrt(p_s), retraction sqrt(alpha p_s)."""
    bench, states, _ = open_loop_run
    c = _speed_limit_coefficient(bench, 3.0)
    ps = bench.supply.pressure_mpa
    v_ext_mm_s = c * math.sqrt(ps)
    v_ret_mm_s = c * math.sqrt(bench.area_ratio * ps)
    v_p = states[:, plant.V_P]
    assert v_p.max() > -v_p.min()
    assert v_p.max() == pytest.approx(v_ext_mm_s, rel=0.03)
    assert -v_p.min() == pytest.approx(v_ret_mm_s, rel=0.03)


# --- hydraulic mode -----------------------------------------------------------------------


@pytest.mark.parametrize(("direction", "command_v"), [("extension", 0.02), ("retraction", -0.02)])
def test_hydraulic_mode_matches_linear_pole_pair(direction, command_v):
    """The piston-speed ringing after a small valve step is the oil-column mode of the linear model.

    Retraction starts from the retraction-steady pressures, the point that linearise uses.
    """
    bench = _bench(SHIPPED, RIGID)
    x0 = plant.initial_state(bench)
    if direction == "retraction":
        x0[plant.P_A], x0[plant.P_B] = plant.steady_pressures_mpa(bench, 0.0, extending=False)
    dt_s = 1e-5
    v_p = _sub_step_trace(bench, x0, command_v, 0.02, dt_s)[:, plant.V_P]
    decimate = 5
    # constant speed + spool lag + the complex pair
    poles = _matrix_pencil_poles(v_p[::decimate], dt_s * decimate, order=4)
    fitted = poles[np.argmax(poles.imag)]
    model = linear.linearise(bench, direction).poles_rad_s
    expected = model[np.argmax(model.imag)]
    assert abs(fitted) == pytest.approx(abs(expected), rel=0.05)
    assert -fitted.real / abs(fitted) == pytest.approx(-expected.real / abs(expected), rel=0.05)
    # the slow terms are what the brief expects: a spool lag at 1/T_a and a near-zero pole
    real = np.sort(poles[np.abs(poles.imag) < 1.0].real)
    assert real[0] == pytest.approx(-1 / bench.spool_time_constant_s, rel=0.05)
    assert abs(real[-1]) < 1.0


# --- convergence of the fixed-step integrator -------------------------------------------


def _force_errors(bench: BenchConfig, command_v: np.ndarray, substeps: list[int], reference: int) -> dict[int, float]:
    ref = plant.spring_force_n(plant.simulate_open_loop(bench, command_v, substeps=reference), bench)
    scale_n = np.max(np.abs(ref))
    errors = {}
    for s in substeps:
        force = plant.spring_force_n(plant.simulate_open_loop(bench, command_v, substeps=s), bench)
        errors[s] = float(np.max(np.abs(force - ref)) / scale_n)
    return errors


@pytest.fixture(scope="module")
def sine_errors():
    """Relative max force error against 160 sub-steps, 2 V 20 Hz sine for 0.5 s on the shipped bench."""
    bench = _bench(SHIPPED)
    t_s = np.arange(500) * bench.controller.period_s
    return _force_errors(bench, 2.0 * np.sin(2 * np.pi * 20 * t_s), [3, 10, 20, 40, 80], reference=160)


def test_sub_steps_converge(sine_errors):
    """More RK4 sub-steps per period give a smaller force error, >= 16x from 10 to 80 sub-steps.

    (The spool crossing null, a kink in the flow law, lowers RK4's order; see the next test.)
    """
    errors = [sine_errors[s] for s in (10, 20, 40, 80)]
    assert all(a > b for a, b in zip(errors, errors[1:])), sine_errors
    assert sine_errors[10] / sine_errors[80] >= 16, sine_errors


def test_default_sub_steps_accurate(sine_errors):
    """The default sub-steps, the fewest for the 425 Hz hydraulic mode (3 per 1 ms), are within
    1e-3 of the converged force."""
    assert _bench(SHIPPED).simulation.substeps_per_period == 3
    assert sine_errors[3] < 1e-3, sine_errors


@pytest.mark.parametrize(
    ("path", "overrides", "substeps"),
    [
        (SHIPPED, [], 3),
        (FREE_PISTON, [], 5),  # 3 kg: a 694 Hz hydraulic mode
        (SHIPPED, ["controller.period_s=0.002"], 6),
    ],
    ids=["shipped", "free-piston", "500-hz"],
)
def test_default_sub_steps_are_the_fewest_the_bench_allows(path, overrides, substeps):
    """Unless configured, a bench gets the fewest sub-steps with omega h <= 1 on its hydraulic
    mode: accepted, and one fewer refused."""
    bench = _bench(path, overrides)
    assert bench.simulation.substeps_per_period == substeps
    plant.plant_params(bench)
    with pytest.raises(ConfigError, match=rf"use at least {substeps}$"):
        plant.plant_params(bench, substeps - 1)


def test_sub_steps_follow_the_configuration_and_the_period():
    """Configured sub-steps are kept; at 4 kHz one sub-step per period resolves the shipped bench."""
    assert _bench(SHIPPED, ["simulation.substeps_per_period=12"]).simulation.substeps_per_period == 12
    assert _bench(SHIPPED, ["controller.period_s=0.00025"]).simulation.substeps_per_period == 1


def test_laminar_band_is_a_property_of_the_model_not_of_the_sub_step():
    """The default band puts the stiffest chamber pole at 20 000 1/s whatever the sub-steps."""
    bench = _bench(SHIPPED)
    band_mpa = plant.laminar_drop_mpa(bench)
    assert band_mpa == pytest.approx(0.2071, abs=1e-4)
    assert plant.laminar_drop_mpa(_bench(SHIPPED, ["simulation.substeps_per_period=40"])) == band_mpa
    assert plant.plant_params(bench, 4).laminar_drop_mpa == plant.plant_params(bench, 40).laminar_drop_mpa


def test_stiff_chambers_and_end_stops_split_their_sub_step():
    """Mid-stroke a sub-step is one RK4 step; a wide-open valve into the dead volume, or the
    end-stop contact, splits it."""
    bench = _bench(SHIPPED)
    params = plant.plant_params(bench)
    work = plant.new_workspace()
    period_s, substeps = bench.controller.period_s, bench.simulation.substeps_per_period
    x = plant.initial_state(bench)
    plant.step(x, 10.0, 0.0, 0.0, params, period_s, substeps, work)
    assert work[0] == 1
    x = plant.initial_state(bench)
    x[plant.X_P] = bench.half_stroke_mm - 1.0
    x[plant.X_V] = -10.0
    plant.step(x, -10.0, 0.0, 0.0, params, period_s, substeps, work)
    # pole ~19 000 1/s near the rod-side dead volume: 19 000 x 333 us / 2 -> 4 micro-steps
    assert work[0] == 4
    x = plant.initial_state(bench)
    x[plant.X_P] = bench.half_stroke_mm + 0.1
    plant.step(x, 0.0, 0.0, 0.0, params, period_s, substeps, work)
    # 3535 rad/s on the contact: 3535 x 333 us -> 2 micro-steps
    assert work[0] == 2


def test_too_few_sub_steps_are_refused():
    """One RK4 step per 1 ms (omega h ~ 2.7 on the 420 Hz mode) is refused, naming the key and the fix."""
    bench = _bench(SHIPPED)
    with pytest.raises(ConfigError, match=r"simulation.substeps_per_period: 1 sub-steps .* use at least \d+"):
        plant.simulate_open_loop(bench, np.zeros(10), substeps=1)
    with pytest.raises(ConfigError, match="substeps_per_period"):
        plant.plant_params(_bench(SHIPPED, ["simulation.substeps_per_period=2"]))


def test_fourth_order_away_from_valve_null():
    """With the spool kept open one way (smooth orifice law) RK4 shows its 4th order: ~16x per halving.

    The zero-lapped valve's flow law has a kink at x_v = 0, which lowers the order when the
    spool crosses null (the sine case above).
    """
    bench = _bench(SHIPPED)
    t_s = np.arange(500) * bench.controller.period_s
    command_v = 1.0 + 0.5 * np.sin(2 * np.pi * 20 * t_s)
    errors = _force_errors(bench, command_v, [10, 20, 40], reference=160)
    assert errors[10] / errors[20] > 12, errors
    assert errors[20] / errors[40] > 12, errors


# --- numerical linearisation cross-check ---------------------------------------------------

_REDUCED = [plant.X_V, plant.P_A, plant.P_B, plant.X_P, plant.V_P]


def _finite_difference_model(bench: BenchConfig, direction: str) -> control.StateSpace:
    """State-space (x_v, p_A, p_B, x_p, v_p) from (u, x_d) to F, by differencing ``derivative``.

    Spool position and command are differenced one-sided, on the side of the direction.
    """
    params = plant.plant_params(bench)
    extending = direction == "extension"
    side = 1.0 if extending else -1.0
    x_eq = np.zeros(plant.STATE_SIZE)
    x_eq[plant.P_A], x_eq[plant.P_B] = plant.steady_pressures_mpa(bench, 0.0, extending=extending)

    def f(z: np.ndarray, u_v: float, x_d_mm: float) -> np.ndarray:
        x = x_eq.copy()
        x[_REDUCED] = z
        x[plant.X_D] = x_d_mm
        out = np.empty(plant.STATE_SIZE)
        plant.derivative(x, u_v, x_d_mm, 0.0, params, out)
        return out[_REDUCED]

    z0 = x_eq[_REDUCED]
    f0 = f(z0, 0.0, 0.0)
    assert np.allclose(f0, 0.0, atol=1e-6), f0  # it is an equilibrium
    a = np.empty((5, 5))
    for j, h in enumerate([1e-4, 1e-4, 1e-4, 1e-4, 1e-3]):
        dz = np.zeros(5)
        if j == 0:
            dz[j] = side * h
            a[:, j] = (f(z0 + dz, 0.0, 0.0) - f0) / (side * h)
        else:
            dz[j] = h
            a[:, j] = (f(z0 + dz, 0.0, 0.0) - f(z0 - dz, 0.0, 0.0)) / (2 * h)
    b = np.empty((5, 2))
    b[:, 0] = (f(z0, side * 1e-3, 0.0) - f0) / (side * 1e-3)
    b[:, 1] = (f(z0, 0.0, 1e-4) - f(z0, 0.0, -1e-4)) / 2e-4
    ks = bench.spring_stiffness_n_per_mm
    c = np.array([[0.0, 0.0, 0.0, ks, 0.0]])
    d = np.array([[0.0, -ks]])
    return control.ss(a, b, c, d)


@pytest.mark.parametrize("direction", linear.DIRECTIONS)
@pytest.mark.parametrize("overrides", [RIGID, OTHER_BENCH], ids=["shipped", "other"])
def test_linear_model_matches_numerical_jacobian(overrides, direction):
    """G_FU and G_FXd of linearise equal the Jacobian of the nonlinear derivative at the critical point."""
    bench = _bench(SHIPPED, overrides)
    numerical = _finite_difference_model(bench, direction)
    model = linear.linearise(bench, direction)
    for f_hz in (1.0, 10.0, 100.0, 400.0):
        s = 2j * math.pi * f_hz
        for inp, tf in ((0, model.g_fu), (1, model.g_fxd)):
            got = complex(control.evalfr(numerical[0, inp], s))
            want = complex(tf(s))
            assert abs(got) == pytest.approx(abs(want), rel=0.01), (f_hz, inp)
            assert abs(math.degrees(np.angle(got / want))) < 1.0, (f_hz, inp)


# --- equilibrium, end stops, signs -------------------------------------------------------


@pytest.mark.parametrize("overrides", [[], RIGID], ids=["compliant", "rigid"])
def test_initial_state_holds_force(overrides):
    """initial_state(force_n=5000) is an equilibrium: nulled valve, nothing moves, F stays 5000 N."""
    bench = _bench(SHIPPED, overrides)
    x0 = plant.initial_state(bench, force_n=5000.0)
    n = int(round(1.0 / bench.controller.period_s))
    states = plant.simulate_open_loop(bench, np.zeros(n), x0=x0)
    force_n = plant.spring_force_n(states, bench)
    assert np.all(np.abs(force_n - 5000.0) < 1.0)
    assert np.allclose(states[:, [plant.P_A, plant.P_B]], x0[[plant.P_A, plant.P_B]], rtol=0, atol=1e-6)
    assert np.allclose(states[:, [plant.X_P, plant.X_D]], x0[[plant.X_P, plant.X_D]], rtol=0, atol=1e-6)
    # the pressures really carry the load: A_A p_A - A_B p_B = F
    piston_n = bench.area_a_mm2 * x0[plant.P_A] - bench.area_b_mm2 * x0[plant.P_B]
    assert piston_n == pytest.approx(5000.0, abs=1.0)


def _end_stop_run(command_v: float) -> tuple[BenchConfig, np.ndarray]:
    bench = _bench(FREE_PISTON)
    n = int(round(1.5 / bench.controller.period_s))  # full stroke at ~230 mm/s takes ~0.45 s
    return bench, plant.simulate_open_loop(bench, np.full(n, command_v))


@pytest.mark.parametrize("command_v", [10.0, -10.0], ids=["extend", "retract"])
def test_free_piston_stops_at_end_of_stroke(command_v):
    """Full command drives a free piston onto its end stop, which holds it within 1 mm of half stroke."""
    bench, states = _end_stop_run(command_v)
    assert np.all(np.isfinite(states))
    x_p = np.sign(command_v) * states[:, plant.X_P]
    half = bench.half_stroke_mm
    assert x_p[-1] == pytest.approx(half, abs=1.0)
    assert x_p.max() < half + 1.0
    assert np.all(states[:, [plant.P_A, plant.P_B]] >= 0.0)


@pytest.mark.parametrize(
    "command_v",
    [pytest.param(10.0, id="extend"), pytest.param(-10.0, id="retract")],
)
def test_free_piston_at_rest_on_end_stop(command_v):
    """Held on its stop, the piston is at rest and its chamber pressures lie between tank and supply.

    A regression check: with a laminar band too narrow for the sub-step, the fully open
    orifice into the small end-of-stroke chamber is a pole beyond RK4's stability region and
    the integrator settles on a state that is not an equilibrium (v_p = 1.6 mm/s, x_p frozen).
    """
    bench, states = _end_stop_run(command_v)
    final = states[-1]
    assert abs(final[plant.V_P]) < 0.01
    ps = bench.supply.pressure_mpa
    assert final[plant.P_A] <= ps + 1e-6 and final[plant.P_B] <= ps + 1e-6


@pytest.mark.parametrize("command_v", [1.0, -1.0])
def test_command_sign_moves_force_and_piston(command_v):
    """A positive command opens P->A: the piston extends and the spring force (compression) rises."""
    bench = _bench(SHIPPED, RIGID)
    n = int(round(0.02 / bench.controller.period_s))
    states = plant.simulate_open_loop(bench, np.full(n, command_v))
    force_n = plant.spring_force_n(states, bench)
    assert np.sign(command_v) * force_n[-1] > 100.0
    assert np.sign(command_v) * states[-1, plant.X_P] > 0.0
    assert np.all(np.sign(command_v) * np.diff(force_n) >= -1e-9)  # monotone, no reversal
