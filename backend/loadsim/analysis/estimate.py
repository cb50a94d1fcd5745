"""Bench parameters fitted to records: nonlinear least squares of the one-loop replay (issue 14).

Each record is replayed through :func:`loadsim.analysis.predict.replay` (with its measured
test-article motion; for a fit of a test-article key its set-point through the article's model
instead). The model's sensors are noise-free and fine-grained, so a replay gives the model's
own outputs. The residual of each output channel (recorded minus simulated) is divided by the
channel's noise level, from the bench's sensor section or from a rest record. The fit runs in
log-ratios to the starting values, within a factor :data:`BOUND_RATIO` either side, in two
stages when a record ran in closed loop:

1. *Through the controller*: a closed-loop record's reference through the controller it ran
   with (designed once from the starting bench and its stored settings, never redesigned per
   candidate). The loop keeps the replay near the record from far starts, but a noise-free
   replay of a noisy loop is biased: in the record the fed-back force noise dithers the spool
   across null, where the orifice law is not linear, and the replay does not dither.
2. *Direct*: from there, every record is replayed from its recorded valve command, which is
   what the valve received, dither and clipping included (the direct method of closed-loop
   identification). The plant integrates the command, so this replay drifts from a far start,
   but near the estimate its residuals are the sensor noise alone, and its fit is unbiased.
   It starts at rest where the record did, holding its first reference (a preload: with the
   valve's command replayed, the force is integrated from there). On a coupled bench that rest
   is at the first test-article reading, which the encoder gives to half a count: a constant
   error of the spring's deflection for the whole replay, which the fit would take up in the
   parameters. So each record's offset of that reading (in counts, within
   :data:`FIRST_READING_BOUND_COUNTS`) is fitted beside them.

An open-loop record is replayed from its valve command in both stages. A fit of an active
test article's keys replays, in the direct stage, the article alone (:func:`article_alone_mm`:
its model driven by its set-point and the measured force, compared with its reading); a
compliant article's keys keep to the first stage (the plant's direct replay against the
simulated article drifts).

The start: the frequency-domain fit of the linear model (:mod:`loadsim.analysis.frequency_start`)
when its cost through the controller is below the bench's (one evaluation each); it lies near
enough for the direct stage alone. Otherwise, or with ``start="bench"``, the bench.

Confidence intervals: closed-loop residuals are coloured (the loop filters the sensor noise it
feeds back), so the plain Jacobian interval is too narrow. Each parameter's variance is the
Jacobian (sandwich) one with the long-run covariance of the per-tick scores ``J_t^T r_t``
(Bartlett kernel, Newey-West, bandwidth where the scores' autocorrelation has died out):
the plain interval inflated by the scores' effective sample size, never deflated below it.
A replay takes the measured test-article motion as an input, which the article's encoder
quantises: each of :data:`MOTION_DRAWS` draws of white noise of one count (uniform) moves the
motion, and the linearised move of the estimate it causes (the first reading's offset fitted
with it) adds to the variance. White, because an article that crosses a count on most ticks
(90-96 % of them in the shipped experiments) has a quantisation error that is: its
autocorrelation is under 0.02 at lags 1-50, its spread 1/sqrt(12) of a count.
Correlations come from the Jacobian, with the bounds as a weak prior (so a pair that only a
combination of pins shows as a correlation near +-1 rather than a singular matrix).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from pydantic import ValidationError
from scipy.optimize import least_squares

from loadsim.analysis.frequency_start import bench_value, frequency_start
from loadsim.analysis.predict import replay, run_loop
from loadsim.analysis.records import Record
from loadsim.channels import column
from loadsim.controller.design import ControllerParams, design_controller
from loadsim.errors import ConfigError, describe_validation_error
from loadsim.physics.article import track_mm
from loadsim.physics.bench import BenchConfig, ControllerDefaults, merge

__all__ = [
    "ARTICLE_CHANNEL",
    "article_alone_mm",
    "BOUND_RATIO",
    "bench_with",
    "FIT_CHANNELS",
    "FIT_KEYS",
    "FitRecord",
    "estimate",
    "looks_open_loop",
    "noise_levels",
    "parse_fit_keys",
    "START_METHODS",
]

#: The test article's measured motion: compared with the model's when a fit moves a test-article
#: key (the replay then drives the article's model with the recorded set-point, not the motion).
ARTICLE_CHANNEL = "test_position_mm"
#: The plant parameters a fit may move (dotted bench keys as ``--set`` takes them), each with the
#: channels that inform it most directly (a record set without any of them draws a warning). A key
#: whose default is 0 (Coulomb friction, leakage) is fitted from a positive start given with --set.
FIT_KEYS: dict[str, tuple[str, ...]] = {
    "valve.rated_flow_l_min": ("force_n", "load_velocity_mm_s"),
    "valve.flow_ratio_extension": ("force_n", "load_velocity_mm_s"),
    "valve.flow_ratio_retraction": ("force_n", "load_velocity_mm_s"),
    "valve.rated_drop_mpa": ("force_n", "load_velocity_mm_s"),
    "valve.bandwidth_hz": ("spool_v",),
    "valve.damping_ratio": ("spool_v",),
    "supply.pressure_mpa": ("pressure_a_mpa", "pressure_b_mpa"),
    "fluid.bulk_modulus_mpa": ("pressure_a_mpa", "pressure_b_mpa"),
    "spring.stiffness_n_per_mm": ("force_n",),
    "cylinder.viscous_friction_n_s_per_mm": ("pressure_a_mpa", "pressure_b_mpa"),
    "cylinder.coulomb_friction_n": ("pressure_a_mpa", "pressure_b_mpa"),
    "cylinder.leakage_mm3_s_per_mpa": ("pressure_a_mpa", "pressure_b_mpa"),
    "cylinder.moving_mass_kg": ("pressure_a_mpa", "pressure_b_mpa"),
    "cylinder.dead_length_mm": ("pressure_a_mpa", "pressure_b_mpa"),
    "test_article.stiffness_n_per_mm": (ARTICLE_CHANNEL,),
    "test_article.damping_n_s_per_mm": (ARTICLE_CHANNEL,),
    "test_article.mass_kg": (ARTICLE_CHANNEL,),
    "test_article.position_gain_1_s": (ARTICLE_CHANNEL,),
    "test_article.velocity_feedforward": (ARTICLE_CHANNEL,),
    "test_article.rate_limit_mm_s": (ARTICLE_CHANNEL,),
    "test_article.compliance_mm_per_kn": (ARTICLE_CHANNEL,),
}
#: The test-article model each of its keys belongs to.
_ARTICLE_MODEL = {
    "test_article.stiffness_n_per_mm": "compliant",
    "test_article.damping_n_s_per_mm": "compliant",
    "test_article.mass_kg": "compliant",
    "test_article.position_gain_1_s": "active",
    "test_article.velocity_feedforward": "active",
    "test_article.rate_limit_mm_s": "active",
    "test_article.compliance_mm_per_kn": "active",
}
#: Output channels compared with the replay. The valve command is left out: in open loop it is
#: the input, in closed loop the controller's function of the recorded force (no news).
FIT_CHANNELS = ("force_n", "spool_v", "load_position_mm", "load_velocity_mm_s", "pressure_a_mpa", "pressure_b_mpa")
#: Pairs whose product or ratio is what the data pins, and the experiment that separates them.
_COMBINATIONS = {
    frozenset({"valve.rated_flow_l_min", "supply.pressure_mpa"}): (
        "flow gain x sqrt(supply) in the force response; the chamber-pressure levels (pressure_a_mpa, pressure_b_mpa) separate them"
    ),
    frozenset({"valve.rated_flow_l_min", "valve.rated_drop_mpa"}): "the flow gain rated flow / sqrt(rated drop); fix one of them",
    frozenset({"valve.rated_flow_l_min", "valve.flow_ratio_extension"}): (
        "the flow gain per direction, rated flow x flow ratio; fit the rated flow or both flow ratios, not all three"
    ),
    frozenset({"valve.rated_flow_l_min", "valve.flow_ratio_retraction"}): (
        "the flow gain per direction, rated flow x flow ratio; fit the rated flow or both flow ratios, not all three"
    ),
}
#: Where the fit starts: the frequency-domain fit when it is nearer the records, or the bench.
START_METHODS = ("auto", "bench")
#: A fit moves each parameter at most this factor away from its starting value.
BOUND_RATIO = 3.0
#: Finite-difference step of the Jacobian, in log-ratio (the replay's outputs are float32).
DIFF_STEP = 1e-3
CORRELATION_WARNING = 0.95
#: A parameter whose 95 % interval's half-width exceeds this share of its value is loose (a third
#: of issue 14's 3 % goal): a correlated pair is warned of only when it leaves one of them loose.
LOOSE_HALF_WIDTH = 0.01
#: Share of a closed-loop record's samples at the command limit above which a bias is warned of.
MIN_ROWS = 500
#: The simulated rest that gives the noise levels when no rest record is given: this long, after as long to settle.
REST_S = 1.5
Z95 = 1.959964
#: The direct replay starts from the equilibrium at the first test-article reading, which the
#: encoder knows to half a count: that reading's offset (in counts, within this bound) is fitted
#: per record on a coupled bench (a constant error of the start's spring deflection, k_s x 2.5 µm
#: = 2.8 N on the shipped bench, moved the spring's estimate by up to 1 %).
FIRST_READING_BOUND_COUNTS = 1.0
#: Draws of the test-article encoder's quantisation whose effect on the estimate gives the
#: measured motion's part of the variance.
MOTION_DRAWS = 16
#: The model's sensors in a replay: no noise, 24-bit analog inputs, micrometre encoders.
_EXACT_SENSORS = {
    "force_noise_std_n": 0.0, "pressure_noise_std_mpa": 0.0, "spool_noise_std_v": 0.0,
    "adc_bits": 24, "load_encoder_resolution_mm": 1e-6, "test_encoder_resolution_mm": 1e-6,
}  # fmt: skip


@dataclass(frozen=True)
class FitRecord:
    """A record to fit, with what it ran with: ``controller`` its settings (default: the
    bench's) and ``bench`` the bench it was recorded on, when known (checked against the fit's)."""

    record: Record
    name: str
    open_loop: bool
    controller: ControllerDefaults | None = None
    bench: BenchConfig | None = None


def parse_fit_keys(given: Sequence[str], bench: BenchConfig) -> list[str]:
    """The keys of a fit, stripped and checked: known, once each, positive at the start."""
    keys = [str(key).strip() for key in given]
    if not keys or not all(keys):
        raise ConfigError("fit: give one or more bench keys separated by commas, e.g. valve.bandwidth_hz")
    for key in keys:
        if key not in FIT_KEYS:
            raise ConfigError(f"fit: {key!r} is not a bench parameter a fit can move; one of {', '.join(FIT_KEYS)}")
        if keys.count(key) > 1:
            raise ConfigError(f"fit: {key} is given twice")
        if bench.spring.coupled is False and key == "spring.stiffness_n_per_mm":
            raise ConfigError(f"fit: {key}: the bench's spring is uncoupled (a free piston), its records hold no spring")
        if key == "valve.damping_ratio" and bench.valve.order == 1:
            raise ConfigError(f"fit: {key}: the bench's spool is first order (valve.order 1), which has no damping ratio")
        model = _ARTICLE_MODEL.get(key)
        if model is not None and bench.test_article.model != model:
            raise ConfigError(
                f"fit: {key} belongs to the {model} test article; the bench's is {bench.test_article.model} (test_article.model)"
            )
        if not bench_value(bench, key) > 0:
            raise ConfigError(f"fit: {key} starts at {bench_value(bench, key)!r}; a fit needs a positive starting value (--set it)")
    return keys


def looks_open_loop(record: Record, max_command_v: float) -> bool:
    """True when the record's reference is its valve command (an open-loop run records it so)."""
    reference, command = record.channel("force_ref_n"), record.channel("command_v")
    rows = np.isfinite(reference) & np.isfinite(command)
    if not rows.any():
        return False
    return bool(np.allclose(np.clip(reference[rows], -max_command_v, max_command_v), command[rows], atol=1e-3))


def _quantisation(bench: BenchConfig) -> dict[str, float]:
    """Each fitted channel's quantisation noise (1 sigma) from the sensor section; the speed as
    differenced encoder counts."""
    s = bench.sensors
    sigma = 2.0 / 2.0**s.adc_bits / math.sqrt(12)  # one code of a +-range input, per unit range
    return {
        "force_n": sigma * s.force_range_n,
        "spool_v": sigma * bench.valve.max_command_v * 1.1,
        "load_position_mm": s.load_encoder_resolution_mm / math.sqrt(12),
        "load_velocity_mm_s": s.load_encoder_resolution_mm / bench.controller.period_s / math.sqrt(6),
        "pressure_a_mpa": sigma * s.pressure_range_mpa,
        "pressure_b_mpa": sigma * s.pressure_range_mpa,
        ARTICLE_CHANNEL: s.test_encoder_resolution_mm / math.sqrt(12),
    }


def noise_levels(bench: BenchConfig, open_loop: bool = False, rest: Record | None = None) -> dict[str, float]:
    """Noise level (1 sigma) of each fitted channel: its spread about a straight line through a
    rest record, never below the quantisation of the sensor section.

    Without a measured ``rest`` record, a rest is simulated on ``bench`` with its sensor noise
    (held at zero force, or at a null valve command when ``open_loop``) and its last
    :data:`REST_S` used, once the chamber pressures have settled: in a closed loop the fed-back
    force noise moves the spool, the piston and the pressures, and these spreads are what a
    replay without noise cannot follow.
    """
    if rest is None:
        ticks = int(round(REST_S / bench.controller.period_s))
        rest = run_loop(bench, np.zeros(2 * ticks), np.zeros(2 * ticks), open_loop=open_loop)
        rest = Record(rest.period_s, rest.samples[ticks:])
    elif len(rest) < MIN_ROWS:
        raise ConfigError(f"the rest record has {len(rest)} samples; noise levels need at least {MIN_ROWS}")
    levels = _quantisation(bench)
    ticks = np.arange(len(rest), dtype=np.float64)
    for name in levels:
        values = rest.channel(name)
        finite = np.isfinite(values)
        if finite.sum() >= MIN_ROWS:
            line = np.polyval(np.polyfit(ticks[finite], values[finite], 1), ticks[finite])
            levels[name] = max(float(np.std(values[finite] - line)), levels[name])
    return levels


def bench_with(start: dict, keys: list[str], values) -> BenchConfig:
    """The bench ``start`` (a configuration dict) with each dotted key of ``keys`` set to its value in ``values``."""
    overrides: dict = {}
    for key, value in zip(keys, values):
        section, name = key.split(".")
        overrides.setdefault(section, {})[name] = float(value)
    try:
        return BenchConfig.model_validate(merge(start, overrides))
    except ValidationError as exc:
        raise ConfigError(f"the fit reached a bench that is not valid: {describe_validation_error(exc)}") from None


@dataclass
class _Prepared:
    item: FitRecord
    controller: ControllerParams
    channels: list[str]
    recorded: np.ndarray  # (rows, channels), NaN where missing
    scale: np.ndarray  # 1 / noise level per channel, in the replay through the controller
    direct_scale: np.ndarray  # 1 / noise level per channel, in the replay from the valve command


def _check(bench: BenchConfig, items: Sequence[FitRecord], warnings: list[str]) -> None:
    if not items:
        raise ConfigError("give at least one record to fit")
    plant = ("cylinder", "valve", "supply", "fluid", "spring")
    for item in items:
        record = item.record
        if not math.isclose(record.period_s, bench.controller.period_s, rel_tol=1e-6):
            raise ConfigError(
                f"{item.name}: sampled every {record.period_s * 1e3:g} ms, the bench's control period is "
                f"{bench.controller.period_s * 1e3:g} ms; a replay needs the period the record ran at"
            )
        if len(record) < MIN_ROWS:
            raise ConfigError(f"{item.name}: {len(record)} samples; a fit needs at least {MIN_ROWS} per record")
        for drive in ("command_v",) if item.open_loop else ("force_ref_n", "command_v"):
            if not np.isfinite(record.channel(drive)).all():
                raise ConfigError(f"{item.name}: no complete {drive} channel to replay ({'open' if item.open_loop else 'closed'} loop)")
        if item.bench is not None:
            differs = [s for s in plant if getattr(item.bench, s) != getattr(bench, s)]
            if item.bench.name != bench.name or differs:
                what = f"with other {', '.join(differs)} values" if differs else f"named {item.bench.name!r}"
                warnings.append(f"{item.name} was recorded on another bench ({what}); it is replayed on {bench.name!r}")


def _through_article(keys: Sequence[str]) -> bool:
    """Whether the replays drive the test-article model (a fit of one of its keys)."""
    return any(key in _ARTICLE_MODEL for key in keys)


def _prepare(bench: BenchConfig, items: Sequence[FitRecord], keys: list[str], rest: Record | None, warnings: list[str]) -> list[_Prepared]:
    prepared = []
    noise = {loop: noise_levels(bench, loop, rest) for loop in {True} | {item.open_loop for item in items}}
    compared = FIT_CHANNELS + ((ARTICLE_CHANNEL,) if _through_article(keys) else ())
    drives = ("test_setpoint_mm", "force_n") if bench.test_article.model == "active" else ("test_setpoint_mm",)
    for item in items:
        for name in drives if _through_article(keys) else ():
            if not np.isfinite(item.record.channel(name)).all():
                raise ConfigError(f"{item.name}: no complete {name} channel to replay the test article's model with (a fit of its keys)")
        channels = []
        for name in compared:
            if np.isfinite(item.record.channel(name)).any():
                channels.append(name)
            else:
                warnings.append(f"{item.name} has no {name}: left out of its residuals")
        if not channels:
            raise ConfigError(f"{item.name}: none of the channels {', '.join(compared)} to compare with the model")
        recorded = np.column_stack([item.record.channel(name) for name in channels])
        prepared.append(
            _Prepared(
                item, design_controller(bench, item.open_loop, item.controller), channels, recorded,
                np.array([1.0 / noise[item.open_loop][name] for name in channels]),
                np.array([1.0 / noise[True][name] for name in channels]),
            )
        )  # fmt: skip
    for key in _uninformed(prepared, keys):
        warnings.append(f"{key}: no record has {' or '.join(FIT_KEYS[key])}, which inform it most directly")
    return prepared


def _uninformed(prepared: Sequence[_Prepared], keys: Sequence[str]) -> list[str]:
    """The keys for which no record has any of the channels that inform them most directly."""
    return [key for key in keys if not any(name in p.channels for p in prepared for name in FIT_KEYS[key])]


def _long_run_covariance(scores: np.ndarray) -> np.ndarray:
    """Bartlett-kernel long-run covariance of one record's per-tick scores (rows: ticks).

    The bandwidth is the first lag at which every score's autocorrelation has fallen below
    0.05, doubled, and at most a quarter of the record."""
    n = scores.shape[0]
    size = 1 << int(math.ceil(math.log2(2 * n)))
    spectrum = np.fft.rfft(scores, size, axis=0)
    auto = np.fft.irfft(np.abs(spectrum) ** 2, size, axis=0)[:n]
    rho = auto / np.where(auto[0] > 0, auto[0], 1.0)
    low = np.all(np.abs(rho) < 0.05, axis=1)
    first = int(np.argmax(low)) if low.any() else n
    bandwidth = int(min(max(2 * first, 1), n // 4))
    cov = scores.T @ scores
    for lag in range(1, bandwidth + 1):
        gamma = scores[lag:].T @ scores[:-lag]
        cov += (1 - lag / (bandwidth + 1)) * (gamma + gamma.T)
    return cov


def estimate(
    bench: BenchConfig,
    records: Sequence[FitRecord],
    keys: Sequence[str],
    rest: Record | None = None,
    max_iterations: int = 40,
    progress: Callable[[int, float], None] | None = None,
    start: str = "auto",
) -> dict:
    """Fit ``keys`` of ``bench`` to ``records`` by nonlinear least squares of their replays.

    ``progress(iteration, cost)`` is called after each iteration (an exception it raises stops
    the fit). ``start="auto"`` starts from the frequency-domain fit of the linear model
    (:mod:`loadsim.analysis.frequency_start`) when its cost is below the bench's, ``"bench"``
    from the bench. Returns ``{"parameters": {key: {"value", "ci95": [lo, hi], "initial"}},
    "correlations": {key: {key: r}}, "residual_rms": {channel: value}, "warnings": [...],
    "start": {"method": "frequency" | "bench", key: value}}`` (``initial`` is the bench's value);
    raises ConfigError for keys, records or a rest record that cannot be fitted.
    """
    if start not in START_METHODS:
        raise ValueError(f"start={start!r}: one of {', '.join(START_METHODS)}")
    keys = parse_fit_keys(keys, bench)
    warnings: list[str] = []
    _check(bench, records, warnings)
    if rest is not None and not math.isclose(rest.period_s, bench.controller.period_s, rel_tol=1e-6):
        raise ConfigError(
            f"the rest record is sampled every {rest.period_s * 1e3:g} ms, the bench's period is {bench.controller.period_s * 1e3:g} ms"
        )
    prepared = _prepare(bench, records, keys, rest, warnings)
    exact = bench.model_dump()
    exact["sensors"] = {**exact["sensors"], **_EXACT_SENSORS}
    initial = np.array([bench_value(bench, key) for key in keys])
    through_article = _through_article(keys)
    # the direct stage replays an active article alone, from its set-point and the measured force
    article_alone = through_article and bench.test_article.model == "active"
    plant_keys = any(key not in _ARTICLE_MODEL for key in keys)
    open_controller = design_controller(bench, True)

    step_mm = bench.sensors.test_encoder_resolution_mm
    offsets = len(prepared) if bench.spring.coupled and plant_keys else 0  # the direct stage's first-reading offsets, one per record

    def compared(p: _Prepared, direct: bool) -> list[int]:
        """The columns of ``p``'s channels in a stage's residuals: in the direct stage of a fit of
        the article's keys alone, its position only (the plant's replay does not depend on them)."""
        if direct and article_alone and not plant_keys:
            return [p.channels.index(ARTICLE_CHANNEL)] if ARTICLE_CHANNEL in p.channels else []
        return list(range(len(p.channels)))

    def simulate(theta: np.ndarray, direct: bool, motion_shifts_mm: list | None = None) -> list[tuple[_Prepared, np.ndarray]]:
        """Each record's error (recorded minus replayed), replayed from its valve command when
        ``direct`` (its first test-article reading moved by its offset in ``theta``, in counts), its
        measured test-article motion moved by ``motion_shifts_mm`` (per record) if given."""
        candidate = bench_with(exact, keys, initial * np.exp(theta[: len(keys)]))
        first_mm = theta[len(keys) :] * step_mm if direct else np.zeros(0)
        out = []
        for i, p in enumerate(prepared):
            open_loop = p.item.open_loop or direct
            controller = p.controller if open_loop == p.item.open_loop else open_controller
            shift_mm = None if motion_shifts_mm is None else motion_shifts_mm[i]
            if first_mm.size:
                shift_mm = np.zeros(len(p.item.record)) if shift_mm is None else shift_mm.copy()
                shift_mm[0] += first_mm[i]
            record = p.item.record if shift_mm is None else _moved(p.item.record, shift_mm)
            error = np.full(p.recorded.shape, np.nan)
            alone = direct and article_alone
            if not alone or plant_keys:
                held_n = 0.0 if p.item.open_loop else float(record.channel("force_ref_n")[0])  # the record's start
                simulated, _ = replay(
                    candidate,
                    record,
                    open_loop,
                    controller=controller,
                    through_article=through_article and not alone,
                    initial_force_n=held_n,
                )
                error = p.recorded - np.column_stack([simulated.channel(name) for name in p.channels])
            if alone and ARTICLE_CHANNEL in p.channels:
                j = p.channels.index(ARTICLE_CHANNEL)
                error[:, j] = p.recorded[:, j] - article_alone_mm(candidate, p.item.record)
            out.append((p, error))
        return out

    last: list = [None, None]  # the latest ((theta, direct), residuals): scipy asks the Jacobian where it last evaluated

    def weighted(errors: list[tuple[_Prepared, np.ndarray]], direct: bool) -> np.ndarray:
        return np.concatenate(
            [np.nan_to_num((error * (p.direct_scale if direct else p.scale))[:, compared(p, direct)]).ravel() for p, error in errors]
        )

    def residuals(theta: np.ndarray, direct: bool) -> np.ndarray:
        if last[0] is None or last[0][1] != direct or not np.array_equal(last[0][0], theta):
            last[:] = (theta.copy(), direct), weighted(simulate(theta, direct), direct)
        return last[1]

    bound = math.log(BOUND_RATIO)

    def upper(direct: bool) -> np.ndarray:
        """Each fitted value's upper bound (the lower is its negative): the keys' log-ratio bound,
        then in the direct stage the first readings' offsets, in counts."""
        return np.concatenate([np.full(len(keys), bound), np.full(offsets if direct else 0, FIRST_READING_BOUND_COUNTS)])

    def jacobian(theta: np.ndarray, direct: bool) -> np.ndarray:
        """Forward differences of DIFF_STEP (log-ratio, or counts), backward at the upper bound
        (scipy's own steps are relative to theta, which starts at 0)."""
        base = residuals(theta, direct)
        top = upper(direct)
        columns = []
        for i in range(theta.size):
            step = DIFF_STEP if theta[i] + DIFF_STEP <= top[i] else -DIFF_STEP
            moved = theta.copy()
            moved[i] += step
            columns.append((residuals(moved, direct) - base) / step)
        return np.column_stack(columns)

    done = [0]  # iterations of the stages before

    def callback(intermediate_result) -> None:  # the name scipy looks for
        if progress is not None:
            progress(done[0] + int(intermediate_result.nit), float(intermediate_result.cost))

    closed = any(not item.open_loop for item in records)
    # a fit of the compliant article's keys stays with the loop: the direct replay of the integrating
    # plant against a simulated article wanders (active: position gain 69 from a start of 100, truth 80)
    stages = ((False,) if through_article and not article_alone else (False, True)) if closed else (True,)
    theta, method = np.zeros(len(keys)), "bench"
    if start == "auto":
        found = frequency_start(bench, [item.record for item in records], keys)
        warnings += found.warnings
        if found.values:
            candidate = np.clip([math.log(found.values.get(key, value) / value) for key, value in zip(keys, initial)], -bound, bound)
            bench_cost = float(np.sum(residuals(theta, stages[0]) ** 2))
            if float(np.sum(residuals(candidate, stages[0]) ** 2)) < bench_cost:
                theta, method = candidate, "frequency"
                # near the records already: the direct stage can start here (the loop's stage is for far starts)
                stages = stages[-1:]
    first = initial * np.exp(theta)
    for direct in stages:
        theta = np.concatenate([theta[: len(keys)], np.zeros(offsets if direct else 0)])
        top = upper(direct)
        fit = least_squares(
            residuals, theta, jac=jacobian, bounds=(-top, top), x_scale=1.0, max_nfev=max_iterations, callback=callback, args=(direct,)
        )
        theta, done[0] = fit.x, done[0] + int(fit.njev)
        if fit.status <= 0:
            stage = "from the valve commands" if direct else "through the controller"
            warnings.append(
                f"the fit {stage} did not converge in {max_iterations} iterations ({fit.message}); the estimates are where it stopped"
            )
    values = initial * np.exp(fit.x[: len(keys)])
    if stages[-1]:
        for p, offset in zip(prepared[:offsets], fit.x[len(keys) :]):
            if abs(offset) >= FIRST_READING_BOUND_COUNTS * (1 - 1e-3):
                warnings.append(
                    f"{p.item.name}: the replay's start, at rest at the first test-article reading, needed that reading moved "
                    f"{FIRST_READING_BOUND_COUNTS:g} count or more; the record does not start at the rest the replay assumes"
                )
    motion_shifts = []  # the residuals' change with the article motion moved by its encoder's quantisation
    if stages[-1] and plant_keys and (article_alone or not through_article):
        rng = np.random.default_rng(0)
        base = residuals(fit.x, True)
        for _ in range(MOTION_DRAWS):
            shifts_mm = [rng.uniform(-step_mm / 2, step_mm / 2, len(p.item.record)) for p in prepared]
            motion_shifts.append(weighted(simulate(fit.x, True, shifts_mm), True) - base)
    shapes = [(len(p.item.record), len(compared(p, stages[-1]))) for p in prepared]
    variance, correlation = _uncertainty(fit.jac, fit.fun, shapes, upper(stages[-1]), motion_shifts)
    variance, correlation = variance[: len(keys)], correlation[: len(keys), : len(keys)]
    half = Z95 * np.sqrt(variance)
    result = {
        "parameters": {
            key: {
                "value": float(values[i]),
                "ci95": [float(values[i] * math.exp(-half[i])), float(values[i] * math.exp(half[i]))],
                "initial": float(initial[i]),
            }
            for i, key in enumerate(keys)
        },
        "correlations": {a: {b: float(correlation[i, j]) for j, b in enumerate(keys)} for i, a in enumerate(keys)},
        "residual_rms": _residual_rms(simulate(fit.x, stages[-1])),
        "warnings": warnings,
        "start": {"method": method, **{key: float(first[i]) for i, key in enumerate(keys)}},
    }
    _judge(result, fit.x[: len(keys)], bound, _uninformed(prepared, keys), warnings)
    return result


def article_alone_mm(bench: BenchConfig, record: Record) -> np.ndarray:
    """The active test article's position replayed alone: its model driven by the record's
    set-point and measured force, from its first reading, in the readings' delay (the row of a
    reading holds the plant's state ``io.measurement_delay_ticks`` periods back). Without the
    plant and its controller in the loop, nothing integrates the command, so it stays on the
    record from a far start, and the force noise enters as an input, not a bias of the loop."""
    delay, rows = bench.io.measurement_delay_ticks, len(record)
    force_n = record.channel("force_n").astype(np.float64)
    force_n = np.concatenate([force_n[delay:], np.repeat(force_n[-1], delay)])  # the force of each state
    start_mm = float(record.channel(ARTICLE_CHANNEL)[delay])  # else its static yield under the first force
    positions_mm, _ = track_mm(
        bench, force_n, record.channel("test_setpoint_mm"), record.period_s, start_mm if math.isfinite(start_mm) else None
    )
    return np.concatenate([np.repeat(positions_mm[0], delay), positions_mm[: rows - delay]])


def _moved(record: Record, shift_mm: np.ndarray) -> Record:
    """``record`` with its measured test-article motion moved by ``shift_mm`` (per sample)."""
    samples = record.samples.copy()
    samples[:, column(ARTICLE_CHANNEL)] += shift_mm
    return Record(record.period_s, samples, meta=record.meta)


def _uncertainty(
    jac: np.ndarray, fun: np.ndarray, shapes: list[tuple[int, int]], bounds: np.ndarray, motion_shifts: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Variances (of each fitted value: log-ratio, or counts) inflated for coloured residuals, plus
    the measured motion's part, and correlations (see the module's docstring); ``shapes`` gives
    each record's (ticks, channels) in the residual vector, ``bounds`` each value's bound,
    ``motion_shifts`` the residuals' change with the motion input moved by each draw of its quantisation."""
    dof = max(fun.size - jac.shape[1], 1)
    sigma2 = float(fun @ fun) / dof
    information = jac.T @ jac + sigma2 * np.diag(1.0 / bounds**2)  # the bounds as a weak prior
    inverse = np.linalg.inv(information)
    plain = sigma2 * np.diag(inverse)
    long_run = np.zeros_like(information)
    at = 0
    for ticks, channels in shapes:
        rows = slice(at, at + ticks * channels)
        at += ticks * channels
        # one score per tick: a tick's channels are consecutive entries of the residual vector
        scores = (jac[rows] * fun[rows, None]).reshape(ticks, channels, jac.shape[1]).sum(axis=1)
        long_run += _long_run_covariance(scores)
    sandwich = np.diag(inverse @ long_run @ inverse)
    variance = np.maximum(plain, sandwich)
    if motion_shifts:
        moves = inverse @ (jac.T @ np.column_stack(motion_shifts))  # the estimate's move for each draw
        variance = variance + np.mean(moves**2, axis=1)
    scale = np.sqrt(np.diag(inverse))
    return variance, inverse / np.outer(scale, scale)


def _residual_rms(errors: list[tuple[_Prepared, np.ndarray]]) -> dict[str, float]:
    sums: dict[str, list[float]] = {}
    for p, error in errors:
        for j, name in enumerate(p.channels):
            column = error[:, j]
            finite = column[np.isfinite(column)]
            total = sums.setdefault(name, [0.0, 0])
            total[0] += float(finite @ finite)
            total[1] += finite.size
    return {name: math.sqrt(s / n) for name, (s, n) in sums.items() if n}


def _judge(result: dict, theta: np.ndarray, bound: float, uninformed: list[str], warnings: list[str]) -> None:
    """Warnings for what the data cannot pin: a bound reached, a wide interval, a correlated pair
    that leaves one of them loose: its interval's half-width over :data:`LOOSE_HALF_WIDTH`, or no
    record with the channels that inform it (``uninformed``; then the pair's split rests on a weak
    effect, and its interval, linearised, can be narrow yet miss). A pair pinned tightly in both by
    records that carry those channels is identified, however correlated."""
    keys = list(result["parameters"])
    for i, key in enumerate(keys):
        estimate = result["parameters"][key]
        if abs(theta[i]) >= bound * (1 - 1e-3):
            side = "upper" if theta[i] > 0 else "lower"
            warnings.append(
                f"{key} stopped at its {side} bound ({BOUND_RATIO:g} times its start either way): the records do not pin it, or the start is far off"
            )
        lo, hi = estimate["ci95"]
        if hi - lo > abs(estimate["value"]):
            warnings.append(f"{key}: the 95 % interval [{lo:.4g}, {hi:.4g}] is wider than the value itself; these records barely inform it")
    half_width = {key: estimate["ci95"][1] / estimate["value"] - 1 for key, estimate in result["parameters"].items()}
    for i, a in enumerate(keys):
        for b in keys[i + 1 :]:
            r = result["correlations"][a][b]
            loose = [key for key in (a, b) if half_width[key] > LOOSE_HALF_WIDTH or key in uninformed]
            if abs(r) > CORRELATION_WARNING and loose:
                what = _COMBINATIONS.get(frozenset({a, b}), "a combination of them")
                widths = " and ".join(
                    f"{key} +-{half_width[key]:.2%}" + (f" without {' or '.join(FIT_KEYS[key])}" if key in uninformed else "")
                    for key in loose
                )
                warnings.append(
                    f"{a} and {b} are correlated (r = {r:.3f}), which leaves {widths}: only {what} is identifiable from these records"
                )
