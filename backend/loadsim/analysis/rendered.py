"""Virtual loads before anything moves: the impedance the bench renders, its dual-ten band, and
the margins of the loop the load closes through the test article.

The load law is F_ref = F_profile + F_load with F_load = k x + c v + m a (k N/mm, c N s/mm,
m kg): x the test article's measured position, v and a its Kalman estimates. A positive k
*resists* the article's displacement (a restoring spring, the air load on a stable surface):
in the bench's coordinates of domain.md (x_d along the load actuator's extension, F positive
in compression pushing the article toward +x) the force commanded is -(k x_d + c v_d + m a_d),
and the impedance is the restoring one, -F/X_d. A negative k is then the negative-slope region
of a hinge-moment table.

The loop, in extension at the critical point, in the frequency domain (numpy; scipy solves the
Kalman filter's Riccati equation):

    F = G H e^{-sT} u + G_FXd X_d                      the linearised bench (physics.linear)
    u = K_p (F_ref - F) + ff + g_d v_est               the controller (controller.step)
    F_ref = -Z_est X_d,  Z_est = k + c E_v + m E_a     the load law on the measured motion
    m_t s^2 X_d = (k_t + c_t s)(X_sp - X_d) + F        the test article's servo (bench.test_article)

G = G_FU, H = (1 - e^{-s T_s}) / (s T_s) the zero-order hold of the sampled command, T the
I/O path's delay (exact), ff the reference feedforward K* g_u s/(T_LP s + 1) F_ref (or, load
aware, K* g_u (k v_est + c a_est): s F_load from the model and the estimated motion, jerk
left out), g_d the disturbance feedforward. The sampled controller is taken at its discrete
frequency response, z = e^{s T_s}: the Kalman estimates are its actual steady-state filter
E(z) from the measured position (the a-posteriori estimate of the same tick, as the step uses
it), the reference filter its Tustin form. Aliasing is neglected (an emulation model, good
well below the 500 Hz Nyquist frequency of a 1 kHz loop). With N = K_p Z_est + ff and
B = G H e^{-sT} g_d E_v + G_FXd:

    rendered impedance  Z_r = -F/X_d = (G H e^{-sT} N - B) / (1 + K_p G H e^{-sT})
    load loop           L = P_a G H e^{-sT} N / (1 + K_p G H e^{-sT} - P_a B),
                        P_a = 1 / (m_t s^2 + c_t s + k_t)  (an active article's K C / (s + K))

L is the return ratio at the load law's output: the loop the virtual load closes through
the force loop, the article's own servo and the I/O delay (L = 0 without a load, so its
margins are the load's alone; the bench without a load, its force loop and the article's
passive coupling, is assumed stable: ``analyze`` reports the force loop's own margins). A delay of the load's own path (a model computed elsewhere) multiplies L by
e^{-s T_load} and leaves Z_r's other terms alone. Stability is judged from the Nyquist plot's
encirclements of -1 (the open loop being stable), so a static divergence (L(0) = k/k_t below
-1) is caught where no crossing of the negative real axis exists.
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
from collections import OrderedDict
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from loadsim.analysis.frf import FrequencyResponse
from loadsim.controller.design import design_controller
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig
from loadsim.physics.linear import article_compliance_mm_per_n, linearise, margins

__all__ = [
    "ANALYSIS_CACHE_SIZE",
    "BODE_FREQ_HZ",
    "MIN_GAIN_MARGIN_DB",
    "MIN_PHASE_MARGIN_DEG",
    "LoadAnalysis",
    "LoadLaw",
    "RenderedImpedance",
    "RenderedDualTen",
    "MarginShortfall",
    "VirtualLoadMargins",
    "kalman_steady_gain",
    "load_laws",
    "load_analysis",
    "rendered_impedance",
    "rendered_dual_ten_hz",
    "virtual_load_margins",
]

#: A load whose loop has less margin than these is refused before arming.
MIN_GAIN_MARGIN_DB = 6.0
MIN_PHASE_MARGIN_DEG = 45.0

#: Frequencies over which the dual-ten band is searched (up to a 1 kHz loop's Nyquist frequency).
_BAND_GRID_HZ = np.logspace(-2, math.log10(500.0), 4000)
#: Frequencies over which the load loop's encirclements of -1 are counted.
_NYQUIST_GRID_RAD_S = np.logspace(-4, 5, 40000)
_KG_TO_T = 1e-3
#: Frequencies of the rendered-impedance Bode plot of a virtual load, Hz.
BODE_FREQ_HZ = np.logspace(-1, 2, 200)
#: Analyses kept by :func:`load_analysis` (a few benches times the loads being edited and run).
ANALYSIS_CACHE_SIZE = 32
_CACHE: OrderedDict[str, LoadAnalysis] = OrderedDict()
_CACHE_LOCK = threading.Lock()


class RenderedImpedance(NamedTuple):
    """The restoring impedance the bench renders and the one commanded, N/mm, at ``freq_hz``."""

    freq_hz: np.ndarray
    rendered_n_per_mm: np.ndarray  # complex
    commanded_n_per_mm: np.ndarray  # complex: k + c jw + m (jw)^2

    @property
    def ratio(self) -> np.ndarray:
        """Rendered over commanded: 1 where the bench renders the load exactly."""
        return self.rendered_n_per_mm / self.commanded_n_per_mm


@dataclass(frozen=True)
class RenderedDualTen:
    """Highest frequency up to which the rendered impedance stays within 1 dB (gain), within 10
    degrees (phase) and within both (combined) of the commanded one; Hz."""

    gain_hz: float
    phase_hz: float

    @property
    def combined_hz(self) -> float:
        return min(self.gain_hz, self.phase_hz)

    def as_dict(self) -> dict[str, float]:
        return {"gain_hz": self.gain_hz, "phase_hz": self.phase_hz, "combined_hz": self.combined_hz}


@dataclass(frozen=True)
class MarginShortfall:
    """One margin under its refusal threshold: ``value`` against ``limit``, short by ``by``."""

    name: str  # "gain_margin_db" or "phase_margin_deg"
    value: float
    limit: float

    @property
    def by(self) -> float:
        return self.limit - self.value

    def __str__(self) -> str:
        return f"{self.name} {self.value:.3g} is {self.by:.3g} under the {self.limit:g} required"


@dataclass(frozen=True)
class VirtualLoadMargins:
    """Margins of the loop a virtual load closes, and the verdict against the refusal thresholds.

    ``gain_margin_db`` is negative (and ``stable`` false) when the loop's gain must fall for
    stability, as for a negative stiffness beyond the article's own; infinite without a
    crossing of the negative real axis. ``phase_margin_deg`` is infinite without a gain crossover.
    """

    gain_margin_db: float
    phase_margin_deg: float
    gain_crossover_hz: float  # the highest frequency where |L| crosses 1 (NaN without one)
    static_loop_gain: float  # L(0) = k / k_article
    stable: bool
    shortfalls: tuple[MarginShortfall, ...]

    @property
    def accepted(self) -> bool:
        """Stable with at least 6 dB and 45 degrees of margin."""
        return self.stable and not self.shortfalls

    @property
    def reason(self) -> str:
        """Why the load is refused ('' when accepted)."""
        parts = [] if self.stable else ["the loop is unstable"]
        return "; ".join(parts + [str(s) for s in self.shortfalls])

    def as_dict(self) -> dict:
        return {
            "gain_margin_db": self.gain_margin_db,
            "phase_margin_deg": self.phase_margin_deg,
            "gain_crossover_hz": self.gain_crossover_hz,
            "static_loop_gain": self.static_loop_gain,
            "stable": self.stable,
            "accepted": self.accepted,
            "reason": self.reason,
            "shortfalls": [{"name": s.name, "value": s.value, "limit": s.limit, "by": s.by} for s in self.shortfalls],
        }


def kalman_steady_gain(bench: BenchConfig) -> np.ndarray:
    """The Kalman filter's steady-state gain (position, speed, acceleration) for the bench's Q and R."""
    from scipy.linalg import solve_discrete_are

    params = design_controller(bench)
    h = np.array([[1.0, 0.0, 0.0]])
    predicted = solve_discrete_are(params.kalman_phi.T, h.T, params.kalman_q, np.array([[params.kalman_r_mm2]]))
    return (predicted @ h.T / (predicted[0, 0] + params.kalman_r_mm2)).ravel()


@dataclass(frozen=True)
class LoadLaw:
    """One linear law a virtual load acts as, with the paths that render it.

    ``stiffness_n_per_mm`` k, ``damping_n_s_per_mm`` c, ``mass_kg`` m: the commanded impedance
    k + c s + m s^2. ``reference_ff`` / ``disturbance_ff`` switch the controller's feedforward
    paths (None: as the bench's controller section sets them); ``load_aware_ff`` feeds the
    reference feedforward K* g_u (k v_est + c a_est) instead of differentiating the reference;
    ``inertia_compensation_kg`` takes that mass off the law's (the bench's residual inertia
    cancelled), not off the commanded impedance; ``load_delay_s`` is a delay of the load's own
    path on top of the bench's I/O delay (a model evaluated elsewhere, a stream), e^{-s T_load}
    on the loop. ConfigError for a parameter that is not finite or a negative delay.
    """

    stiffness_n_per_mm: float
    damping_n_s_per_mm: float = 0.0
    mass_kg: float = 0.0
    reference_ff: bool | None = None
    disturbance_ff: bool | None = None
    load_aware_ff: bool = False
    inertia_compensation_kg: float = 0.0
    load_delay_s: float = 0.0

    def __post_init__(self):
        for name in ("stiffness_n_per_mm", "damping_n_s_per_mm", "mass_kg", "inertia_compensation_kg"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ConfigError(f"{name}={value}: the virtual load's parameters must be finite numbers")
        if not (math.isfinite(self.load_delay_s) and self.load_delay_s >= 0):
            raise ConfigError(f"load_delay_s={self.load_delay_s}: give a delay of zero or more seconds")

    @property
    def zero(self) -> bool:
        """True for a law that commands no impedance."""
        return self.stiffness_n_per_mm == 0 and self.damping_n_s_per_mm == 0 and self.mass_kg == 0


class _LoadLoop:
    """The module docstring's loop for one bench and load law, built once and then evaluated
    cheaply at any frequencies (the margin search calls it many times)."""

    def __init__(self, bench: BenchConfig, law: LoadLaw):
        if not bench.spring.coupled:
            raise ConfigError("spring.coupled is false: a free piston renders no load")
        if bench.test_article.model == "rigid":
            raise ConfigError("test_article.model is rigid: a rigid article does not yield, so no loop closes through it")
        paths = {
            name: {"enabled": getattr(bench.controller, name).enabled if on is None else on}
            for name, on in (("reference_ff", law.reference_ff), ("disturbance_ff", law.disturbance_ff))
        }
        settings = bench.controller.model_copy(
            update={name: getattr(bench.controller, name).model_copy(update=value) for name, value in paths.items()}
        )
        self.params = design_controller(bench, False, settings)
        self.model = linearise(bench, "extension")
        self.bench = bench
        self.law = law
        self.k, self.c, self.m = law.stiffness_n_per_mm, law.damping_n_s_per_mm, law.mass_kg * _KG_TO_T
        self.m_law = (law.mass_kg - law.inertia_compensation_kg) * _KG_TO_T  # the law's mass: the load's less the compensated inertia
        self.load_aware_ff = law.load_aware_ff
        gain = kalman_steady_gain(bench)
        self.kalman_gain = gain.astype(complex)
        self.kalman_closed = (np.eye(3) - np.outer(gain, [1.0, 0.0, 0.0])) @ self.params.kalman_phi

    def estimators(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """E_v(z), E_a(z): speed and acceleration estimates per measured position (1/s, 1/s^2).

        The steady filter x_k = (I - K H) Phi x_(k-1) + K z_k, so X(z) = (I - (I - K H) Phi z^-1)^-1 K.
        """
        systems = np.eye(3) - self.kalman_closed[None, :, :] / z[:, None, None]
        rhs = np.broadcast_to(self.kalman_gain, (z.size, 3))[..., None]
        estimates = np.linalg.solve(systems, rhs)[..., 0]
        return estimates[:, 1], estimates[:, 2]

    def paths(self, w_rad_s):
        """(N, B, G H e^{-sT}, P_a, commanded impedance) at ``w_rad_s``."""
        p, model, bench = self.params, self.model, self.bench
        period_s = bench.controller.period_s
        s = 1j * np.atleast_1d(np.asarray(w_rad_s, dtype=float))
        z = np.exp(s * period_s)
        e_v, e_a = self.estimators(z)
        hold = (1.0 - 1.0 / z) / (s * period_s)
        plant = model.g_fu_at(s)
        forward = plant * hold * np.exp(-s * bench.io_delay_s)
        z_est = self.k + self.c * e_v + self.m_law * e_a
        if self.load_aware_ff:
            ff = p.reference_gain_extension_v_s_per_n * (self.k * e_v + self.c * e_a)
        else:
            tustin = p.reference_filter_gain_1_s * (1.0 - 1.0 / z) / (1.0 - p.reference_filter_pole / z)
            ff = p.reference_gain_extension_v_s_per_n * tustin * z_est
        n = p.kp_v_per_n * z_est + ff
        b = forward * p.disturbance_gain_extension_v_per_mm_s * e_v + np.polyval(model.fxd_num, s) / np.polyval(model.den, s)
        p_a = article_compliance_mm_per_n(bench, s)
        return n, b, forward, p_a, self.k + self.c * s + self.m * s**2

    def rendered(self, w_rad_s) -> np.ndarray:
        """Z_r = (G H e^{-sT} N - B) / (1 + K_p G H e^{-sT})."""
        n, b, forward, _, _ = self.paths(w_rad_s)
        return (forward * n - b) / (1.0 + self.params.kp_v_per_n * forward)

    def loop(self, w_rad_s) -> np.ndarray:
        """L = e^{-s T_load} P_a G H e^{-sT} N / (1 + K_p G H e^{-sT} - P_a B)."""
        n, b, forward, p_a, _ = self.paths(w_rad_s)
        delay = np.exp(-1j * np.atleast_1d(np.asarray(w_rad_s, dtype=float)) * self.law.load_delay_s)
        return delay * p_a * forward * n / (1.0 + self.params.kp_v_per_n * forward - p_a * b)


def rendered_impedance(bench: BenchConfig, law: LoadLaw, freq_hz: np.ndarray) -> RenderedImpedance:
    """The restoring impedance -F/X_d the closed loop renders against the commanded k + c s + m s^2.

    ConfigError for a free piston or a rigid test article.
    """
    return _rendered(_LoadLoop(bench, law), freq_hz)


def _rendered(loop: _LoadLoop, freq_hz) -> RenderedImpedance:
    freq_hz = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    if freq_hz.size == 0 or not np.all(freq_hz > 0):
        raise ConfigError("freq_hz: give positive frequencies")
    w = 2 * np.pi * freq_hz
    return RenderedImpedance(freq_hz, loop.rendered(w), loop.paths(w)[-1])


def rendered_dual_ten_hz(bench: BenchConfig, law: LoadLaw) -> RenderedDualTen:
    """Dual-ten band of the rendered impedance over the commanded one, by frf.py's definition
    (from the low end; the top of a 1 kHz loop's band, 500 Hz, when it never leaves)."""
    if law.zero:
        raise ConfigError("the virtual load is zero: there is no impedance to render")
    return _dual_ten(_LoadLoop(bench, law))


def _dual_ten(loop: _LoadLoop) -> RenderedDualTen:
    rendered = _rendered(loop, _BAND_GRID_HZ)
    ratio = FrequencyResponse(rendered.freq_hz, rendered.ratio, np.ones(rendered.freq_hz.size))
    band = ratio.dual_ten_hz()
    return RenderedDualTen(band.magnitude_hz, band.phase_hz)


def virtual_load_margins(bench: BenchConfig, law: LoadLaw) -> VirtualLoadMargins:
    """Gain and phase margins of the loop the virtual load closes, and the refusal verdict."""
    return _margins(_LoadLoop(bench, law))


def _margins(model: _LoadLoop) -> VirtualLoadMargins:
    loop = model.loop
    static = model.k / model.bench.test_article.stiffness_n_per_mm
    gm, pm = margins(loop)
    if static < 0 and (not math.isfinite(gm) or abs(math.log(-static)) < abs(math.log(gm))):
        gm = 1 / -static  # the loop sits on the negative real axis at 0 Hz
    gain_margin_db = 20 * math.log10(gm) if math.isfinite(gm) else math.inf
    crossover_hz = _last_crossover_hz(loop)
    shortfalls = []
    if gain_margin_db < MIN_GAIN_MARGIN_DB:
        shortfalls.append(MarginShortfall("gain_margin_db", gain_margin_db, MIN_GAIN_MARGIN_DB))
    if pm < MIN_PHASE_MARGIN_DEG:
        shortfalls.append(MarginShortfall("phase_margin_deg", pm, MIN_PHASE_MARGIN_DEG))
    return VirtualLoadMargins(gain_margin_db, pm, crossover_hz, static, _encirclements(loop) == 0, tuple(shortfalls))


def _encirclements(loop) -> int:
    """Net encirclements of -1 by L(jw) over all w (twice the half plot's, by symmetry)."""
    angle = np.unwrap(np.angle(1.0 + loop(_NYQUIST_GRID_RAD_S)))
    return int(round((angle[-1] - angle[0]) / np.pi))


def _last_crossover_hz(loop) -> float:
    """The highest frequency where |L| crosses 1, interpolated in log between grid points (NaN without one)."""
    log_gain = np.log(np.abs(loop(_NYQUIST_GRID_RAD_S)))
    above = np.flatnonzero(log_gain >= 0)
    if above.size == 0 or above[-1] == log_gain.size - 1:
        return math.nan
    i = above[-1]
    log_w = np.log(_NYQUIST_GRID_RAD_S[i : i + 2])
    fraction = log_gain[i] / (log_gain[i] - log_gain[i + 1])
    return float(np.exp(log_w[0] + fraction * (log_w[1] - log_w[0])) / (2 * math.pi))


def load_laws(load) -> list[LoadLaw]:
    """The linear laws a profile's virtual load acts as, with its ``load_aware_ff`` and
    ``inertia_compensation_kg``: a spring-damper-mass its own; a hinge table its softest and its
    stiffest local slope over every row, each with the rate term as damping."""
    paths = {"load_aware_ff": load.load_aware_ff, "inertia_compensation_kg": load.inertia_compensation_kg}
    if load.model == "spring_damper_mass":
        return [LoadLaw(load.stiffness_n_per_mm, load.damping_n_s_per_mm, load.mass_kg, **paths)]
    position = np.asarray(load.position_mm)
    slopes = np.diff(np.asarray(load.force_n), axis=1) / np.diff(position)
    return list(dict.fromkeys(LoadLaw(float(k), load.rate_n_s_per_mm, **paths) for k in (slopes.min(), slopes.max())))


@dataclass(frozen=True)
class LoadAnalysis:
    """A profile's virtual load before it runs: the margins of its least stable linear law (a
    refused one first, else the smallest gain margin), and for its stiffest law (a hinge table
    at its stiffest slope) the rendered dual-ten band and the rendered against the commanded
    impedance at :data:`BODE_FREQ_HZ` (both None for a load that renders no impedance)."""

    margins: VirtualLoadMargins
    stiffest: LoadLaw
    band: RenderedDualTen | None
    bode: RenderedImpedance | None

    def as_dict(self, bode: bool = True) -> dict:
        """margins, rendered_dual_ten_hz and (with ``bode``) bode: dB of N/mm and degrees, with the stiffest law's k, c and m."""
        figures = {"margins": self.margins.as_dict(), "rendered_dual_ten_hz": None if self.band is None else self.band.as_dict()}
        return {**figures, "bode": None if self.bode is None else self._bode()} if bode else figures

    def _bode(self) -> dict:
        def bode(values: np.ndarray) -> tuple[list[float], list[float]]:
            return (20 * np.log10(np.abs(values))).tolist(), np.degrees(np.unwrap(np.angle(values))).tolist()

        rendered_db, rendered_deg = bode(self.bode.rendered_n_per_mm)
        commanded_db, commanded_deg = bode(self.bode.commanded_n_per_mm)
        law = self.stiffest
        return {
            "stiffness_n_per_mm": law.stiffness_n_per_mm,
            "damping_n_s_per_mm": law.damping_n_s_per_mm,
            "mass_kg": law.mass_kg,
            "freq_hz": self.bode.freq_hz.tolist(),
            "rendered_gain_db": rendered_db,
            "rendered_phase_deg": rendered_deg,
            "commanded_gain_db": commanded_db,
            "commanded_phase_deg": commanded_deg,
        }


def load_analysis(bench: BenchConfig, load) -> LoadAnalysis:
    """The :class:`LoadAnalysis` of ``load`` on ``bench`` (its controller section as the run will
    have it), each law's loop built once; the last :data:`ANALYSIS_CACHE_SIZE` are kept, keyed by
    a hash of the bench and the load's laws, so the check, its Bode plot and the run's start
    share one analysis."""
    laws = tuple(load_laws(load))
    key = hashlib.sha256(json.dumps([bench.model_dump(mode="json"), [asdict(law) for law in laws]], sort_keys=True).encode()).hexdigest()
    with _CACHE_LOCK:
        if key in _CACHE:
            _CACHE.move_to_end(key)
            return _CACHE[key]
    loops = {law: _LoadLoop(bench, law) for law in laws}
    worst = min((_margins(loop) for loop in loops.values()), key=lambda m: (m.accepted, m.gain_margin_db))
    stiffest = max(laws, key=lambda law: law.stiffness_n_per_mm)
    zero = stiffest.zero
    analysis = LoadAnalysis(
        worst, stiffest, None if zero else _dual_ten(loops[stiffest]), None if zero else _rendered(loops[stiffest], BODE_FREQ_HZ)
    )
    with _CACHE_LOCK:
        _CACHE[key] = analysis
        while len(_CACHE) > ANALYSIS_CACHE_SIZE:
            _CACHE.popitem(last=False)
    return analysis
