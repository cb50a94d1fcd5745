"""Drive iteration: a drive (the reference the loop follows) learnt over repeats of a profile so
that the force follows the profile's reference (the target) where the loop alone cannot.

    drive_{k+1} = drive_k + gain · Q(e_k / T),    e_k = target - force_k

computed over the whole record in the frequency domain: T is the loop's force-over-drive
response (the linear model's to start, then the one measured from the previous iterations,
weighted by its coherence) and Q a zero-phase low-pass, flat to the profile's top frequency,
that keeps the learning off the bands the loop cannot follow. Each candidate drive is
predicted before it is accepted: one that saturates the valve or makes the error grow is
refused and the gain halved. In model-only mode the repeats are predictions of the noise-free
bench, so the first real run already starts from a compensated drive; otherwise each repeat is
the simulated bench with its sensor noise, reseeded per repeat (its seed + the repeat's index)
so that the iteration cannot learn the noise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from loadsim.analysis.frf import estimate_frf
from loadsim.analysis.metrics import excitation_band_hz, judged_force
from loadsim.analysis.predict import run_loop
from loadsim.analysis.records import Record
from loadsim.analysis.tracking import linear_tracking
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig
from loadsim.physics.saturation import Feasibility, check_locus, check_profile, loaded_test_velocity_mm_s
from loadsim.profiles import Profile, sample_profile

__all__ = [
    "DEFAULT_CUTOFF_HZ",
    "FRF_POINTS",
    "MIN_GAIN",
    "DriveIteration",
    "Iteration",
    "drive_feasibility",
    "final_figures",
    "iterate_drive",
]

#: Q's pass band ends here for a profile that sweeps no band (sines, tables, random).
DEFAULT_CUTOFF_HZ = 30.0
#: Q is flat to 1.5 × the profile's top frequency and rolls off (raised cosine) over one more octave.
CUTOFF_FACTOR = 1.5
#: Below this the learning gain has been halved too often: the iteration stops.
MIN_GAIN = 1.0 / 16
#: Measured response bins weighted by coherence; below this they count for nothing.
MIN_COHERENCE = 0.5
#: The response an iteration learnt through is kept at this many log-spaced frequencies (Q's band).
FRF_POINTS = 120


@dataclass(frozen=True)
class Iteration:
    """One repeat: its error, the learning gain it was made with, and whether its drive was kept."""

    index: int
    rms_error_n: float
    max_abs_error_n: float
    gain: float
    accepted: bool
    reason: str = ""  # why a drive was refused
    record: Record | None = field(default=None, repr=False, compare=False)
    #: the force-over-drive response this drive was learnt through (none for the first repeat):
    #: freq_hz, magnitude, phase_deg, coherence (of the measured part; 0 where the model's alone)
    frf: dict[str, list[float]] | None = field(default=None, repr=False, compare=False)
    #: the rms error on the noise-free force (None where the record has no truth); the iteration
    #: itself judges by the measured one, as it would on a real bench
    rms_error_true_n: float | None = None

    def as_dict(self) -> dict:
        return {
            "index": self.index,
            "rms_error_n": self.rms_error_n,
            "rms_error_true_n": self.rms_error_true_n,
            "max_abs_error_n": self.max_abs_error_n,
            "gain": self.gain,
            "accepted": self.accepted,
            "reason": self.reason,
        }


@dataclass
class DriveIteration:
    """The drive reached, the target it compensates, every iteration, and the last kept record."""

    target_n: np.ndarray
    drive_n: np.ndarray
    record: Record
    iterations: list[Iteration] = field(default_factory=list)
    stopped: str = "done"  # done (target, count or gain reached) or cancelled

    @property
    def kept(self) -> list[Iteration]:
        return [i for i in self.iterations if i.accepted]


def _true_rms(target_n: np.ndarray, record: Record) -> float | None:
    """The rms error on the noise-free force, None where the record has no truth."""
    force, channel = judged_force(record)
    return _rms(target_n - force) if channel == "force_true_n" else None


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2)))


def _low_pass(freq_hz: np.ndarray, pass_hz: float) -> np.ndarray:
    """Q: 1 to ``pass_hz``, a raised-cosine roll-off to 2 × ``pass_hz``, 0 beyond (real: zero phase)."""
    x = np.clip((freq_hz - pass_hz) / pass_hz, 0.0, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * x))


def _response(
    bench: BenchConfig, freq_hz: np.ndarray, history: list[tuple[np.ndarray, np.ndarray]], period_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Force over drive at ``freq_hz``: the linear model's, blended with the one measured over
    the kept iterations where their coherence says it is known; and the coherence there (0: the model's alone)."""
    linear = linear_tracking(bench, freq_hz)
    coherence = np.zeros(freq_hz.shape)
    if not history:
        return linear, coherence
    drive = np.concatenate([d for d, _ in history])
    force = np.concatenate([f for _, f in history])
    try:
        measured = estimate_frf(drive, force, period_s)
    except ConfigError:
        return linear, coherence
    inside = (freq_hz >= measured.freq_hz[0]) & (freq_hz <= measured.freq_hz[-1])
    weight = np.clip((measured.coherence - MIN_COHERENCE) / (1.0 - MIN_COHERENCE), 0.0, 1.0)
    blended = linear.copy()
    f = freq_hz[inside]
    w = np.interp(f, measured.freq_hz, weight)
    h = np.interp(f, measured.freq_hz, measured.response.real) + 1j * np.interp(f, measured.freq_hz, measured.response.imag)
    blended[inside] = w * h + (1.0 - w) * linear[inside]
    coherence[inside] = np.interp(f, measured.freq_hz, measured.coherence)
    return blended, coherence


def _frf(freq_hz: np.ndarray, response: np.ndarray, coherence: np.ndarray, pass_hz: float) -> dict[str, list[float]]:
    """The response used, at FRF_POINTS log-spaced bins up to the end of Q's roll-off (2 × ``pass_hz``)."""
    first = freq_hz[1]
    wanted = np.geomspace(first, max(2.0 * pass_hz, 2.0 * first), FRF_POINTS)
    index = np.unique(np.clip(np.searchsorted(freq_hz, wanted), 1, freq_hz.size - 1))
    h = response[index]
    return {
        "freq_hz": freq_hz[index].tolist(),
        "magnitude": np.abs(h).tolist(),
        "phase_deg": np.degrees(np.angle(h)).tolist(),
        "coherence": coherence[index].tolist(),
    }


def drive_feasibility(bench: BenchConfig, profile: Profile, drive_n: np.ndarray) -> Feasibility:
    """The saturation check of the drive itself as the loop's reference, with the test article's
    motion as the profile plans it: the drive's own margin."""
    period_s = bench.controller.period_s
    samples = sample_profile(profile, period_s)
    reference = np.asarray(drive_n, dtype=np.float64)
    speed_mm_s = loaded_test_velocity_mm_s(bench, reference, samples.test_position_mm, period_s)
    return check_locus(bench, samples.time_s, reference, speed_mm_s)


def _correction(error_n: np.ndarray, response: np.ndarray, q: np.ndarray, size: int) -> np.ndarray:
    """Q(e / T) over the record, zero-padded against wrap-around."""
    spectrum = np.fft.rfft(error_n, size)
    return np.fft.irfft(q * spectrum / response, size)[: error_n.size]


def final_figures(bench: BenchConfig, profile: Profile, result: DriveIteration, model_only: bool) -> dict:
    """What the iteration reached: the kept drive's errors against the first repeat's, the noise
    floor beside them, whether its record saturates the valve, and the drive's own saturation check."""
    first, last = result.iterations[0], result.kept[-1]
    return {
        "rms_error_n": last.rms_error_n,
        "max_abs_error_n": last.max_abs_error_n,
        "initial_rms_error_n": first.rms_error_n,
        "rms_error_true_n": last.rms_error_true_n,
        "initial_rms_error_true_n": first.rms_error_true_n,
        "reduction": first.rms_error_n / last.rms_error_n if last.rms_error_n > 0 else None,
        "kept_index": last.index,
        "iterations_run": len(result.iterations) - 1,
        "iterations_kept": len(result.kept) - 1,
        "noise_floor_n": 0.0 if model_only else bench.sensors.force_noise_std_n,
        "saturated": bool(np.max(np.abs(result.record.channel("command_v"))) >= bench.valve.max_command_v),
        "drive_saturation": drive_feasibility(bench, profile, result.drive_n).summary(),
        "stopped": result.stopped,
    }


def iterate_drive(
    bench: BenchConfig,
    profile: Profile,
    iterations: int = 5,
    target_rms_n: float = 0.0,
    gain: float = 1.0,
    cutoff_hz: float | None = None,
    model_only: bool = True,
    drive_n: np.ndarray | None = None,
    progress: Callable[[Iteration], None] | None = None,
    cancelled: Callable[[], bool] | None = None,
) -> DriveIteration:
    """Learn a drive for ``profile`` on ``bench``: at most ``iterations`` repeats after the first,
    which plays ``drive_n`` (default: the reference itself, uncompensated), stopping early once
    the RMS error is at most ``target_rms_n``. ``progress`` is told of every repeat as it ends;
    ``cancelled`` is asked before each further one, and once it says so the iteration stops
    with what it has (``stopped`` is then ``cancelled``). ConfigError for an open-loop or virtual-load profile, a free
    piston, a reference the saturation check rejects (compensation cannot beat the valve) or a
    drive of another length."""
    if profile.mode != "force":
        raise ConfigError("drive iteration compensates a force profile; this one commands the valve (open_loop)")
    if profile.virtual_load is not None:
        raise ConfigError("a virtual load's reference depends on the motion and does not repeat: no drive compensates it")
    if not check_profile(bench, profile).feasible:
        raise ConfigError(f"“{profile.name}” saturates the valve on {bench.name}: no drive can make the force follow it")
    if not (0.0 < gain <= 1.0):
        raise ConfigError(f"gain {gain:g}: must lie in (0, 1]")
    period_s = bench.controller.period_s
    samples = sample_profile(profile, period_s)
    target = samples.reference
    if drive_n is not None and np.shape(drive_n) != target.shape:
        raise ConfigError(f"the drive has {np.size(drive_n)} samples; the profile has {target.size} at this bench's period")
    band = excitation_band_hz(profile)
    pass_hz = cutoff_hz or (CUTOFF_FACTOR * band[1] if band else DEFAULT_CUTOFF_HZ)
    nyquist_hz = 0.5 / period_s
    if not (0.0 < pass_hz < nyquist_hz / 2):
        raise ConfigError(f"cutoff {pass_hz:g} Hz: must lie between 0 and {nyquist_hz / 2:g} Hz (half the Nyquist frequency)")
    size = 1 << math.ceil(math.log2(2 * target.size))
    freq_hz = np.fft.rfftfreq(size, period_s)
    q = _low_pass(freq_hz, pass_hz)
    limit_v = bench.valve.max_command_v

    quiet = bench.without_sensor_noise()
    seed = bench.simulation.seed

    def attempt(drive: np.ndarray, index: int) -> tuple[Record, np.ndarray]:
        repeat = (
            quiet if model_only else bench.model_copy(update={"simulation": bench.simulation.model_copy(update={"seed": seed + index})})
        )
        record = run_loop(repeat, drive, samples.test_position_mm, meta={"profile": profile.name, "repeat": index})
        return record, target - record.channel("force_n")

    drive = target.copy() if drive_n is None else np.asarray(drive_n, dtype=np.float64).copy()
    record, error = attempt(drive, 0)
    result = DriveIteration(target, drive, record)
    first = Iteration(0, _rms(error), float(np.max(np.abs(error))), 0.0, True, record=record, rms_error_true_n=_true_rms(target, record))
    result.iterations.append(first)
    if progress:
        progress(first)
    history = [(drive, record.channel("force_n"))]
    for index in range(1, iterations + 1):
        if result.kept[-1].rms_error_n <= target_rms_n or gain < MIN_GAIN:
            break
        if cancelled is not None and cancelled():
            result.stopped = "cancelled"
            break
        response, coherence = _response(bench, freq_hz, history, period_s)
        candidate = drive + gain * _correction(error, response, q, size)
        trial, trial_error = attempt(candidate, index)
        saturated = bool(np.any(np.abs(trial.channel("command_v")) >= limit_v))
        grew = not _rms(trial_error) < result.kept[-1].rms_error_n  # NaN included
        reason = "the valve saturates" if saturated else "the error grew" if grew else ""
        frf = _frf(freq_hz, response, coherence, pass_hz)
        step = Iteration(
            index, _rms(trial_error), float(np.max(np.abs(trial_error))), gain, not reason, reason, trial, frf, _true_rms(target, trial)
        )
        result.iterations.append(step)
        if progress:
            progress(step)
        history.append((candidate, trial.channel("force_n")))
        if reason:
            gain /= 2
            continue
        drive, error, record = candidate, trial_error, trial
        result.drive_n, result.record = drive, record
    return result
