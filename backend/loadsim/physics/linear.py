"""Linear models of the bench (thesis chapter 4) and the closed-loop figures they give.

The valve's orifice equations are linearised about an operating point (by default the
critical point x_v = 0, p_L = 0, where the flow gain is largest and the damping least),
separately for extension and retraction, giving the transfer functions

    G_FU(s)  = F(s)/U(s)   = K_q k_s A_p / (S(s) D(s)),  S(s) = T_a s + 1 (the spool's lag)
    G_FXd(s) = F(s)/X_d(s) = -k_s (C m s^3 + (C b + K_c m) s^2 + (K_c b + A A_p) s) / D(s)
    D(s)     = C m s^3 + (C b + K_c m) s^2 + (K_c b + A A_p + C k_s) s + K_c k_s

with the leading minus of G_FXd that the thesis's own m-file dropped (see domain.md). A
second-order spool has S(s) = s^2/w_n^2 + 2 zeta s/w_n + 1 instead.

The valve's flow ratio of the direction scales K_v. Internal leakage across the piston,
q = C_l (p_A - p_B), adds to K_c the leakage coefficient (1 + alpha V_A/V_B) C_l
(1 + alpha^2)/(1 + alpha^3): p_A - p_B moves by that share of p_L along the steady pressures;
the constant leakage flow at the operating point is a bias the loop absorbs, left out. The
Coulomb friction is taken as zero: at the critical point the smoothed tanh's slope is the
regularisation's, not the bench's, and away from standstill it is a constant force.

The model's gains are plain arithmetic; python-control is imported only when a transfer
function is asked for, so that the controller design (and so every prediction) does not pay
for it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Literal

import numpy as np

from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig
from loadsim.physics.plant import steady_pressures_mpa

if TYPE_CHECKING:
    import control

__all__ = [
    "Direction",
    "DIRECTIONS",
    "LinearModel",
    "linearise",
    "loop_response",
    "closed_response",
    "margins",
    "gain_crossover_hz",
    "closed_loop_figures",
    "dual_ten_band_hz",
    "article_compliance_mm_per_n",
]

Direction = Literal["extension", "retraction"]
DIRECTIONS: tuple[Direction, Direction] = ("extension", "retraction")

#: Frequency grid used to locate the first crossings before refining them.
_GRID_RAD_S = np.logspace(-1, 5, 6000)


@dataclass(frozen=True)
class LinearModel:
    """The linearised bench in one direction of motion (working units)."""

    direction: Direction
    flow_gain_mm3_s_v: float  # K_q (equivalent, eq. 4.30)
    pressure_flow_mm3_s_mpa: float  # K_c (equivalent, eq. 4.31)
    capacitance_mm3_mpa: float  # C = V_A / beta
    effective_area_mm2: float  # A = (1 + alpha^2 V_A/V_B) A_p
    dc_gain_n_per_v_s: float  # force integrator gain, K_q k_s A_p / (s-coefficient of D)
    disturbance_ff_gain_v_per_mm_s: float  # velocity term of -G_FXd/G_FU (eq. 4.43)
    spool_den: tuple[float, ...]  # S(s), the spool's transfer function 1 / S(s)
    leakage_coefficient_mm3_s_mpa: float  # the internal leakage's share of K_c
    fu_num: tuple[float, ...]  # of K_q k_s A_p / D(s), before the valve's lag
    fxd_num: tuple[float, ...]
    den: tuple[float, ...]  # D(s)

    @cached_property
    def g_fu(self) -> control.TransferFunction:
        """F(s)/U(s), N / V."""
        import control

        return control.tf(list(self.fu_num), list(self.den)) * control.tf([1.0], list(self.spool_den))

    def g_fu_at(self, s: np.ndarray) -> np.ndarray:
        """G_FU evaluated at the complex frequencies ``s``, without python-control."""
        return np.polyval(self.fu_num, s) / np.polyval(self.den, s) / np.polyval(self.spool_den, s)

    @cached_property
    def g_fxd(self) -> control.TransferFunction:
        """F(s)/X_d(s), N / mm."""
        import control

        return control.tf(list(self.fxd_num), list(self.den))

    @property
    def reference_ff_gain_v_s_per_n(self) -> float:
        """F_u gain before the scale K*: the inverse of the force integrator gain (eq. 4.50)."""
        return 1.0 / self.dc_gain_n_per_v_s

    @property
    def poles_rad_s(self) -> np.ndarray:
        """Poles of G_FU, sorted by real part then imaginary part."""
        import control

        return _sorted(control.poles(self.g_fu))

    @property
    def disturbance_zeros_rad_s(self) -> np.ndarray:
        """Zeros of G_FXd after cancelling the common pole at the origin."""
        import control

        return _sorted(control.zeros(control.minreal(self.g_fxd, verbose=False)))


def _sorted(values: np.ndarray) -> np.ndarray:
    values = np.asarray(values, dtype=complex)
    return values[np.lexsort((values.imag, -values.real))]


def linearise(
    bench: BenchConfig,
    direction: Direction,
    spool_v: float = 0.0,
    load_pressure_mpa: float = 0.0,
) -> LinearModel:
    """Linear model about (x_v, p_L); the default is the critical point (0, 0).

    ``spool_v`` must have the sign of the direction (>= 0 extension, <= 0 retraction).
    """
    if not bench.spring.coupled:
        raise ConfigError("spring.coupled is false: a free piston has no force loop to linearise")
    extending = direction == "extension"
    if (extending and spool_v < 0) or (not extending and spool_v > 0):
        raise ValueError(f"spool_v={spool_v} does not belong to {direction}")
    a = bench.area_ratio
    ps, pt = bench.supply.pressure_mpa, bench.supply.tank_pressure_mpa
    kv = bench.flow_gain_mm3_s_v_sqrt_mpa * bench.valve.flow_ratio(extending)
    p_a, p_b = steady_pressures_mpa(bench, load_pressure_mpa, extending)
    # Drops across the two open metering edges (eqs. 4.18-4.21): supply->A, B->tank when
    # extending; A->tank, supply->B when retracting.
    drop_a = ps - p_a if extending else p_a - pt
    drop_b = p_b - pt if extending else ps - p_b
    if drop_a <= 0 or drop_b <= 0:
        raise ConfigError(f"load pressure {load_pressure_mpa} MPa is beyond what the supply can hold")
    kq_a, kq_b = kv * math.sqrt(drop_a), kv * math.sqrt(drop_b)
    sign = 1.0 if extending else -1.0
    kc_a = sign * kv * spool_v / (2 * math.sqrt(drop_a))
    kc_b = -sign * kv * spool_v / (2 * math.sqrt(drop_b))

    v_a, v_b = bench.volume_a0_mm3, bench.volume_b0_mm3
    r = v_a / v_b
    kq = kq_a + a * r * kq_b
    leakage = (1 + a * r) * bench.cylinder.leakage_mm3_s_per_mpa * (1 + a**2) / (1 + a**3)
    kc = (kc_a - a**3 * r * kc_b) / (1 + a**3) + leakage
    c = v_a / bench.fluid.bulk_modulus_mpa
    ap = bench.area_a_mm2
    area = (1 + a**2 * r) * ap
    m = bench.moving_mass_t
    b = bench.cylinder.viscous_friction_n_s_per_mm
    ks = bench.spring_stiffness_n_per_mm

    den = (c * m, c * b + kc * m, kc * b + area * ap + c * ks, kc * ks)
    return LinearModel(
        direction=direction,
        flow_gain_mm3_s_v=kq,
        pressure_flow_mm3_s_mpa=kc,
        capacitance_mm3_mpa=c,
        effective_area_mm2=area,
        dc_gain_n_per_v_s=kq * ks * ap / den[2],
        disturbance_ff_gain_v_per_mm_s=(kc * b + area * ap) / (kq * ap),
        spool_den=bench.spool_den,
        leakage_coefficient_mm3_s_mpa=leakage,
        fu_num=(kq * ks * ap,),
        fxd_num=(-ks * c * m, -ks * (c * b + kc * m), -ks * (kc * b + area * ap), 0.0),
        den=den,
    )


def article_compliance_mm_per_n(bench: BenchConfig, s: np.ndarray) -> np.ndarray:
    """X_d(s)/F(s): how the test article yields to the load force, the inverse of its dynamic
    stiffness as the load sees it, at the complex frequencies ``s`` (set-point held).

    Compliant: 1 / (m s^2 + c s + k). Active, inside its rate limit: K C / (s + K), a static
    stiffness 1/C rising above its loop's corner K (:mod:`loadsim.physics.article`). Rigid: 0.
    """
    s = np.asarray(s, dtype=complex)
    art = bench.test_article
    if art.model == "compliant":
        return 1.0 / (art.mass_kg * 1e-3 * s**2 + art.damping_n_s_per_mm * s + art.stiffness_n_per_mm)
    if art.model == "active":
        gain = art.position_gain_1_s
        return gain * art.compliance_mm_per_kn * 1e-3 / (s + gain)
    return np.zeros_like(s)


def loop_response(model: LinearModel, kp_v_per_n: float, w_rad_s: np.ndarray, delay_s: float = 0.0) -> np.ndarray:
    """L(jw) = K_p G_FU(jw) e^(-jwT): the open force loop with the I/O path's pure delay T,
    evaluated exactly at the frequencies ``w_rad_s``."""
    s = 1j * np.asarray(w_rad_s, dtype=float)
    return kp_v_per_n * model.g_fu_at(s) * np.exp(-s * delay_s)


def closed_response(open_loop: np.ndarray) -> np.ndarray:
    """L / (1 + L): the force reference to the force, unity feedback."""
    return open_loop / (1.0 + open_loop)


def _first_crossing_hz(metric, w_rad_s: np.ndarray) -> float:
    """First frequency where ``metric(w)`` (negative inside the band) turns positive."""
    values = metric(w_rad_s)
    outside = np.flatnonzero(values > 0)
    if outside.size == 0:
        return math.inf
    i = outside[0]
    if i == 0:
        return w_rad_s[0] / (2 * math.pi)
    return _root(metric, w_rad_s[i - 1], w_rad_s[i]) / (2 * math.pi)


def _root(metric, w0: float, w1: float) -> float:
    from scipy.optimize import brentq

    return brentq(lambda x: float(metric(np.array([x]))[0]), w0, w1, xtol=1e-9, rtol=1e-12)


def _crossings(metric, w_rad_s: np.ndarray) -> np.ndarray:
    """Every frequency of the grid's span where ``metric`` changes sign, refined."""
    values = metric(w_rad_s)
    where = np.flatnonzero(np.sign(values[:-1]) * np.sign(values[1:]) < 0)
    return np.array([_root(metric, w_rad_s[i], w_rad_s[i + 1]) for i in where])


def margins(loop) -> tuple[float, float]:
    """Gain margin (a factor) and phase margin (deg) of the open loop ``loop(w) -> L(jw)``.

    As python-control's ``margin`` reports them: over every crossing of the negative real
    axis the gain margin nearest to 1 (in log), over every gain crossover the phase margin
    nearest to 0, each infinite without a crossing; found on a grid up to 10^5 rad/s and
    refined, so a pure delay's endless phase is exact rather than approximated.
    """
    w180 = _crossings(lambda w: loop(w).imag, _GRID_RAD_S)
    w180 = w180[loop(w180).real < 0] if w180.size else w180
    gm = math.inf
    if w180.size:
        factors = 1.0 / np.abs(loop(w180))
        gm = float(factors[np.argmin(np.abs(np.log(factors)))])
    wc = _crossings(lambda w: np.abs(loop(w)) - 1.0, _GRID_RAD_S)
    pm = math.inf
    if wc.size:
        phases = np.remainder(np.degrees(np.angle(loop(wc))), 360.0) - 180.0
        pm = float(phases[np.argmin(np.abs(phases))])
    return gm, pm


def gain_crossover_hz(loop) -> float:
    """The first frequency where |L| falls through 1 (the loop's bandwidth as a feedback loop)."""
    return _first_crossing_hz(lambda w: 1.0 - np.abs(loop(w)), _GRID_RAD_S)


def dual_ten_band_hz(response) -> tuple[float, float]:
    """Dual-ten bandwidths of a reference-to-output response ``response(w) -> T(jw)``.

    Returns the first frequency where |gain| leaves +-1 dB and the first where |phase|
    exceeds 10 degrees.
    """

    def magnitude(w):
        return np.abs(20 * np.log10(np.abs(response(w)))) - 1.0

    def phase(w):
        return np.abs(np.degrees(np.angle(response(w)))) - 10.0

    return _first_crossing_hz(magnitude, _GRID_RAD_S), _first_crossing_hz(phase, _GRID_RAD_S)


def closed_loop_figures(model: LinearModel, kp_v_per_n: float, delay_s: float = 0.0) -> dict[str, float]:
    """Thesis Table 4-2 for proportional feedback ``kp_v_per_n`` (reference feedforward off),
    with the I/O path's pure delay ``delay_s`` in the loop (exact, e^(-sT))."""

    def loop(w):
        return loop_response(model, kp_v_per_n, w, delay_s)

    def closed(w):
        return closed_response(loop(w))

    def below_3db(w):
        return -3.0 - 20 * np.log10(np.abs(closed(w)))

    gm, pm = margins(loop)
    dual_mag_hz, dual_phase_hz = dual_ten_band_hz(closed)
    w0 = 1e-9  # velocity error constant: lim s->0 of s L(s)
    return {
        "bandwidth_hz": _first_crossing_hz(below_3db, _GRID_RAD_S),
        "phase_margin_deg": pm,
        "gain_margin_db": float(20 * math.log10(gm)) if np.isfinite(gm) else math.inf,
        "gain_crossover_hz": gain_crossover_hz(loop),
        "dual_ten_magnitude_hz": dual_mag_hz,
        "dual_ten_phase_hz": dual_phase_hz,
        "velocity_error_constant_1_s": float(abs(w0 * loop(np.array([w0]))[0])),
    }
