"""Offline prediction: the closed loop (simulated sensors, controller step, plant) run as
fast as the machine allows, with the very functions the real-time worker calls per tick.

The bench's I/O delays (``io.command_delay_ticks``, ``io.measurement_delay_ticks``) sit
between them as on the simulated bench. A record row holds the readings the controller
used (delayed by the measurement delay) and the command it computed (before the command
delay), as the worker records them.
"""

from __future__ import annotations

import math
from functools import partial

import numpy as np

from loadsim.analysis.records import Record
from loadsim.channels import SIGNALS, column
from loadsim.compiled import njit
from loadsim.controller import compensator as comp
from loadsim.controller import step as control
from loadsim.controller import unload
from loadsim.controller import virtual_load as vload
from loadsim.controller.design import ControllerParams, design_controller
from loadsim.errors import ConfigError
from loadsim.physics import delay, plant, sensors
from loadsim.physics.bench import BenchConfig
from loadsim.profiles import COMPILED_MODELS, Profile, VirtualLoad, sample_profile

__all__ = ["predict", "run_loop", "replay", "RESIDUAL_CHANNELS"]

_REF = column("force_ref_n")
_FORCE = column("force_n")
_COMMAND = column("command_v")
_SPOOL = column("spool_v")
_LOAD_POS = column("load_position_mm")
_LOAD_VEL = column("load_velocity_mm_s")
_TEST_POS = column("test_position_mm")
_TEST_VEL = column("test_velocity_est_mm_s")
_PA = column("pressure_a_mpa")
_PB = column("pressure_b_mpa")
_SETPOINT = column("test_setpoint_mm")
_LOAD = column("virtual_load_n")
_FORCE_TRUE = column("force_true_n")
_TEST_POS_TRUE = column("test_position_true_mm")
_TEST_VEL_TRUE = column("test_velocity_true_mm_s")
_DRIVE = column("drive_n")
_LOAD_INPUT = column("virtual_load_input")

#: Channels compared between a record and its replay through the model.
RESIDUAL_CHANNELS = ("force_n", "command_v", "spool_v", "load_position_mm", "load_velocity_mm_s", "pressure_a_mpa", "pressure_b_mpa")


@njit(cache=True)
def record_row(row, reference, drive_n, command_v, reading, cstate, setpoint_mm, load_n, load_input):
    """Fill one record row from what a tick read (the plant's truth included), commanded and
    estimated (``reference`` the target, ``load_n`` the virtual load's part of it, ``drive_n``
    the reference the loop followed, ``load_input`` the input of a load evaluated outside the
    compiled step)."""
    row[_REF] = reference
    row[_DRIVE] = drive_n
    row[_FORCE] = reading[sensors.FORCE]
    row[_COMMAND] = command_v
    row[_SPOOL] = reading[sensors.SPOOL]
    row[_LOAD_POS] = reading[sensors.LOAD_POSITION]
    row[_LOAD_VEL] = reading[sensors.LOAD_VELOCITY]
    row[_TEST_POS] = reading[sensors.TEST_POSITION]
    row[_TEST_VEL] = cstate[control.TEST_SPEED_EST]
    row[_PA] = reading[sensors.PRESSURE_A]
    row[_PB] = reading[sensors.PRESSURE_B]
    row[_SETPOINT] = setpoint_mm
    row[_LOAD] = load_n
    row[_FORCE_TRUE] = reading[sensors.FORCE_TRUE]
    row[_TEST_POS_TRUE] = reading[sensors.TEST_POSITION_TRUE]
    row[_TEST_VEL_TRUE] = reading[sensors.TEST_VELOCITY_TRUE]
    row[_LOAD_INPUT] = load_input


@njit(cache=True)
def _buffers(command_line):
    """The loop's scratch: the plant's workspace, the reading, the applied command (the valve at rest)."""
    applied = np.zeros(1)
    delay.fill(command_line.ring, command_line.head, applied)  # the valve at rest before the first tick
    return np.zeros(1), np.empty(sensors.READING_SIZE), applied  # the first what plant.new_workspace() makes


# The per-tick pieces are inlined into the loops: a call per piece and tick, with these argument
# lists, cost about a fifth of the closed-loop tick (tests/perf/bench_predict.py).
@njit(cache=True, nogil=True, inline="always")
def _observe(k, x, cstate, cp, sp, measurement_line, reading):
    """Tick ``k``'s first half: the delayed reading (the plant's truth beside it) and the
    observer's update (what it returns)."""
    sensors.measure(x, sp, reading)
    sensors.measure_truth(x, sp, reading)
    if k == 0:
        delay.fill(measurement_line.ring, measurement_line.head, reading)  # the plant at rest before the first tick
    delay.shift(measurement_line.ring, measurement_line.head, reading)
    return control.observe(cstate, cp, reading[sensors.TEST_POSITION])


@njit(cache=True, nogil=True, inline="always")
def _finish(
    k, x, cstate, compensator, pp, cp, command_line, reference, frequency_hz, setpoint_mm, load, period_s, substeps, out, buffers, first
):
    """Tick ``k``'s second half: the load, the compensator's drive, the command, the record row
    and the plant's step; the drive and its part whose rate is known (where an unload ramps from)."""
    load_params, load_table, load_state = load
    reading = buffers[1]
    position_mm = reading[sensors.TEST_POSITION]
    load_n, known_n, known_rate_n_s = vload.force_and_rate(
        load_params, load_table, load_state, position_mm, cstate[control.TEST_SPEED_EST], cstate[control.TEST_ACCEL_EST], k * period_s
    )
    force_ref = reference[k] + load_n
    drive_n = comp.drive(compensator, force_ref, reading[sensors.FORCE], frequency_hz[k], period_s)[0]
    u = control.command(cstate, cp, drive_n, reading[sensors.FORCE], reading[sensors.SPOOL], first, known_n, known_rate_n_s)
    record_row(out[k], force_ref, drive_n, u, reading, cstate, setpoint_mm[k], load_n, load_state[vload.EXTERNAL_N])
    _apply(k, x, u, pp, command_line, setpoint_mm, period_s, substeps, buffers)
    return drive_n, known_n


@njit(cache=True, nogil=True, inline="always")
def _apply(k, x, u, pp, command_line, setpoint_mm, period_s, substeps, buffers):
    """The plant's step under the command ``u`` (through the command delay) while the test article
    is at set-point sample ``k`` (the last one held once they run out)."""
    work, _, applied = buffers
    n = setpoint_mm.shape[0]
    i = min(k, n - 1)
    applied[0] = u
    delay.shift(command_line.ring, command_line.head, applied)
    speed = (setpoint_mm[i + 1] - setpoint_mm[i]) / period_s if i + 1 < n else 0.0
    plant.step(x, applied[0], setpoint_mm[i], speed, pp, period_s, substeps, work)


@njit(cache=True, nogil=True)
def _loop(
    x,
    cstate,
    compensator,
    pp,
    cp,
    sp,
    command_line,
    measurement_line,
    reference,
    frequency_hz,
    setpoint_mm,
    load,
    period_s,
    substeps,
    out,
    buffers,
    stop,
):
    """Ticks 0 to ``stop`` - 1 of the profile; the last drive and its known part."""
    drive = (0.0, 0.0)
    for k in range(stop):
        first = _observe(k, x, cstate, cp, sp, measurement_line, buffers[1])
        drive = _finish(
            k,
            x,
            cstate,
            compensator,
            pp,
            cp,
            command_line,
            reference,
            frequency_hz,
            setpoint_mm,
            load,
            period_s,
            substeps,
            out,
            buffers,
            first,
        )
    return drive


def _external_loop(
    external,
    x,
    cstate,
    compensator,
    pp,
    cp,
    sp,
    command_line,
    measurement_line,
    reference,
    frequency_hz,
    setpoint_mm,
    load,
    period_s,
    substeps,
    out,
    buffers,
    stop,
):
    """:func:`_loop` with a load evaluated in Python between the halves of every tick, on the
    estimates of that tick, as the worker does (its force written to the load state)."""
    reading, load_state = buffers[1], load[2]
    drive = (0.0, 0.0)
    for k in range(stop):
        first = _observe(k, x, cstate, cp, sp, measurement_line, reading)
        load_state[vload.EXTERNAL_N] = external.evaluate(
            reading[sensors.TEST_POSITION], cstate[control.TEST_SPEED_EST], cstate[control.TEST_ACCEL_EST], k * period_s
        )
        drive = _finish(
            k,
            x,
            cstate,
            compensator,
            pp,
            cp,
            command_line,
            reference,
            frequency_hz,
            setpoint_mm,
            load,
            period_s,
            substeps,
            out,
            buffers,
            first,
        )
    load_state[vload.EXTERNAL_N] = 0.0  # not evaluated once the profile has ended, as the worker does
    return drive


@njit(cache=True, nogil=True)
def _unload(x, cstate, pp, cp, sp, command_line, measurement_line, setpoint_mm, load_state, period_s, substeps, out, buffers, begin, u):
    """The unload from tick ``begin`` on, as the worker's tick runs it (:mod:`loadsim.controller.unload`),
    then, while set-point samples are left, the valve nulled and the article going on; the row
    after the unload's last and how it ended.

    ``u``: the ramp's start and its known part (the drive last applied), its rate, whether it
    follows the article, the stop speed, hold and maximum times, whether the run is open-loop and
    whether it began within the profile's last tick (a normal end: that tick advanced it once)."""
    from_n, known_from_n, rate_n_per_s, follows, _, _, _, open_loop, at_end = u
    reading = buffers[1]
    motion = setpoint_mm if follows else setpoint_mm[begin - 1 : begin]  # a standard unload holds the article where it was
    ramp_s = abs(from_n) / rate_n_per_s
    elapsed_s = quiet_s = 0.0
    anchor_mm = math.nan
    end = 0
    k = begin
    if at_end:
        elapsed_s, quiet_s, anchor_mm, end = _advance(elapsed_s, quiet_s, anchor_mm, reading, ramp_s, u, period_s)
    while end == 0 and k < out.shape[0]:
        first = _observe(k, x, cstate, cp, sp, measurement_line, reading)
        force_ref, known_n, known_rate_n_s = unload.ramp(from_n, known_from_n, rate_n_per_s, elapsed_s)
        if open_loop:
            force_ref = 0.0  # an open-loop unload nulls the command
        command_v = control.command(cstate, cp, force_ref, reading[sensors.FORCE], reading[sensors.SPOOL], first, known_n, known_rate_n_s)
        position_mm = motion[min(k, motion.shape[0] - 1)]
        record_row(out[k], force_ref, force_ref, command_v, reading, cstate, position_mm, 0.0, load_state[vload.EXTERNAL_N])
        _apply(k, x, command_v, pp, command_line, motion, period_s, substeps, buffers)
        elapsed_s, quiet_s, anchor_mm, end = _advance(elapsed_s, quiet_s, anchor_mm, reading, ramp_s, u, period_s)
        k += 1
    closed = k
    while follows and k < setpoint_mm.shape[0] and k < out.shape[0]:  # the valve nulled at once (safe), the article moved on
        _observe(k, x, cstate, cp, sp, measurement_line, reading)
        record_row(out[k], 0.0, 0.0, 0.0, reading, cstate, setpoint_mm[k], 0.0, 0.0)
        speed = (setpoint_mm[k + 1] - setpoint_mm[k]) / period_s if k + 1 < setpoint_mm.shape[0] else 0.0
        plant.step(x, 0.0, setpoint_mm[k], speed, pp, period_s, substeps, buffers[0])
        k += 1
    return closed, k, end


@njit(cache=True, nogil=True)
def _advance(elapsed_s, quiet_s, anchor_mm, reading, ramp_s, u, period_s):
    """One period of the unload's progress, as :func:`loadsim.runtime.tick.record` makes it."""
    _, _, _, follows, stop_mm_s, hold_s, max_s, open_loop, _ = u
    if follows:
        return unload.follow(elapsed_s, quiet_s, anchor_mm, reading[sensors.TEST_POSITION], ramp_s, stop_mm_s, hold_s, max_s, period_s)
    elapsed_s, quiet_s, end = unload.standard(elapsed_s, quiet_s, reading[sensors.FORCE], ramp_s, open_loop, period_s)
    return elapsed_s, quiet_s, anchor_mm, end


def run_loop(
    bench: BenchConfig,
    reference: np.ndarray,
    setpoint_mm: np.ndarray,
    open_loop: bool = False,
    meta: dict | None = None,
    controller: ControllerParams | None = None,
    virtual_load: VirtualLoad | None = None,
    frequency_hz: np.ndarray | None = None,
    external=None,
    unload_at: int | None = None,
    initial_force_n: float | None = None,
) -> Record:
    """Run the loop over a sampled reference (N, or V when ``open_loop``) and test-article
    set-point, from the equilibrium that holds the first reference, sensor noise seeded.

    ``unload_at``: the sample before which the run is stopped (an abort, a trip whose action is
    ``unload``; the samples' length: its normal end), then the controlled unload as the worker
    runs it (:mod:`loadsim.controller.unload`: a virtual-load run's follows the test article
    along its set-point), recorded; its meta gives ``unload_from_row``, ``unload_rows`` and
    ``unload_ended`` (an ``ENDS`` name). A following unload's record then goes on over the
    set-point samples left with the valve nulled, as the bench would be once the worker closed it
    with the article moved on by something else (the journal ends with the unload).

    ``controller``: the parameters a record ran with (default: designed from this bench);
    ``virtual_load``: a load whose force is added to the reference every tick; ``external``:
    for a load not compiled (an FMU), the object that evaluates it
    (:class:`loadsim.runtime.external_load.ExternalLoad`: its ``evaluate`` called each tick);
    ``frequency_hz``: what the online compensators follow per sample
    (:func:`loadsim.controller.compensator.commanded_hz`; default 0: it passes through);
    ``initial_force_n``: the force the start's equilibrium holds (default: the first reference,
    none in open loop). With
    amplitude-phase control on, ``meta["compensator"]`` says whether it held its gain, at which
    cycle, and the gain (:func:`loadsim.controller.compensator.report`)."""
    compiled = virtual_load is None or virtual_load.model in COMPILED_MODELS
    if compiled != (external is None):
        raise ConfigError("a virtual load that is not compiled needs its external evaluator, and only such a load has one")
    reference = np.ascontiguousarray(reference, dtype=np.float64)
    n = reference.shape[0]
    if unload_at is not None and not 1 <= unload_at <= n:
        raise ConfigError(f"an unload begins after the first of the {n} samples and at their end at the latest, not at sample {unload_at}")
    frequency_hz = np.zeros_like(reference) if frequency_hz is None else np.ascontiguousarray(frequency_hz, dtype=np.float64)
    setpoint_mm = np.ascontiguousarray(setpoint_mm, dtype=np.float64)
    period_s = bench.controller.period_s
    substeps = bench.simulation.substeps_per_period
    pp = plant.plant_params(bench)
    if initial_force_n is None:
        initial_force_n = 0.0 if open_loop else float(reference[0])
    x = plant.initial_state(bench, initial_force_n, float(setpoint_mm[0]))
    out = np.empty((n, len(SIGNALS)), dtype=np.float32)
    sensors.seed(bench.simulation.seed)
    loop = _loop if external is None else partial(_external_loop, external)
    cstate, cp = control.new_state(), design_controller(bench, open_loop) if controller is None else controller
    sp = sensors.sensor_params(bench)
    command_line = delay.new_line(bench.io.command_delay_ticks, 1)
    measurement_line = delay.new_line(bench.io.measurement_delay_ticks, sensors.READING_SIZE)
    load = vload.pack(virtual_load)
    buffers = _buffers(command_line)
    stop = n if unload_at is None else unload_at
    compensator = comp.new(bench, open_loop=open_loop)
    args = (x, cstate, compensator, pp, cp, sp, command_line, measurement_line, reference, frequency_hz)
    drive_n, known_n = loop(*args, setpoint_mm, load, period_s, substeps, out, buffers, stop)
    meta = dict(meta or {}, bench=bench.name, seed=bench.simulation.seed)
    if (compensated := comp.report(compensator)) is not None:
        meta["compensator"] = compensated
    if unload_at is None:
        return Record(period_s, out, meta=meta)
    limits = bench.interlocks
    follows = virtual_load is not None and not open_loop
    longest_s = abs(drive_n) / limits.unload_rate_n_per_s + max(limits.unload_follow_max_s, unload.UNLOAD_GRACE_S) + 1.0
    rows = np.empty((max(n, stop + math.ceil(longest_s / period_s)), len(SIGNALS)), dtype=np.float32)
    rows[:stop] = out[:stop]
    u = (drive_n, known_n, limits.unload_rate_n_per_s, follows, limits.unload_follow_stop_mm_s, limits.unload_follow_hold_s)
    u += (limits.unload_follow_max_s, open_loop, stop == n)
    closed, length, end = _unload(
        x, cstate, pp, cp, sp, command_line, measurement_line, setpoint_mm, load[2], period_s, substeps, rows, buffers, stop, u
    )
    how = {code: name for name, code in unload.ENDS.items()}[end]
    return Record(period_s, rows[:length], meta=dict(meta, unload_from_row=stop, unload_rows=closed - stop, unload_ended=how))


def predict(bench: BenchConfig, profile: Profile, external=None, unload_at_s: float | None = None) -> Record:
    """The record a profile is predicted to give on this bench (``external``: as for :func:`run_loop`);
    ``unload_at_s``: with the run stopped at this time (the time of the unload's first row; past the
    profile's last sample: at its normal end) and unloaded, as :func:`run_loop`'s ``unload_at``."""
    samples = sample_profile(profile, bench.controller.period_s)
    return run_loop(
        bench,
        samples.reference,
        samples.test_position_mm,
        open_loop=profile.mode == "open_loop",
        meta={"profile": profile.name},
        virtual_load=profile.virtual_load,
        frequency_hz=comp.commanded_hz(profile, samples),
        external=external,
        unload_at=None if unload_at_s is None else min(round(unload_at_s / bench.controller.period_s), samples.reference.size),
    )


def replay(
    bench: BenchConfig,
    record: Record,
    open_loop: bool = False,
    controller: ControllerParams | None = None,
    through_article: bool = False,
    initial_force_n: float | None = None,
) -> tuple[Record, dict[str, dict[str, float]]]:
    """Drive the model with a record's measured test-article motion and its reference
    (closed loop, thesis 5.3) or its valve command (open loop, thesis 3.2); return the
    simulated record and the residuals (recorded minus simulated) per channel.

    ``controller``: the parameters the record ran with (default: designed from this bench);
    ``through_article``: drive the bench's own test-article model with the record's set-point
    instead, so that its motion is simulated too (and compared, as ``test_position_mm``);
    ``initial_force_n``: the force the start holds (:func:`run_loop`; a closed-loop record
    replayed from its command starts at its first reference)."""
    drive = record.channel("command_v" if open_loop else "force_ref_n")
    if np.isnan(drive).any():
        raise ConfigError(f"the record has no complete {'command_v' if open_loop else 'force_ref_n'} channel to replay")
    if through_article:
        model, motion = bench, record.channel("test_setpoint_mm")
        if np.isnan(motion).any():
            raise ConfigError("the record has no complete test_setpoint_mm channel to drive the test-article model with")
    else:
        model = bench.model_copy(update={"test_article": bench.test_article.model_copy(update={"model": "rigid"})})
        motion = np.nan_to_num(record.channel("test_position_mm"), nan=0.0)
    meta = {"replay_of": record.meta.get("profile", "")}
    simulated = run_loop(model, drive, motion, open_loop=open_loop, meta=meta, controller=controller, initial_force_n=initial_force_n)
    residuals = {}
    for name in RESIDUAL_CHANNELS + (("test_position_mm",) if through_article else ()):
        error = record.channel(name) - simulated.channel(name)
        if np.isnan(error).all():
            continue
        residuals[name] = {"rms": float(np.sqrt(np.nanmean(error**2))), "max_abs": float(np.nanmax(np.abs(error)))}
    return simulated, residuals
