"""Offline prediction: the closed loop (simulated sensors, controller step, plant) run as
fast as the machine allows, with the very functions the real-time worker calls per tick.

The bench's I/O delays (``io.command_delay_ticks``, ``io.measurement_delay_ticks``) sit
between them as on the simulated bench. A record row holds the readings the controller
used (delayed by the measurement delay) and the command it computed (before the command
delay), as the worker records them.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from loadsim.analysis.records import Record
from loadsim.channels import SIGNALS, column
from loadsim.compiled import njit
from loadsim.controller import compensator as comp
from loadsim.controller import step as control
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


@njit(cache=True, nogil=True)
def _observe(k, x, cstate, cp, sp, measurement_line, reading):
    """Tick ``k``'s first half: the delayed reading (the plant's truth beside it) and the
    observer's update (what it returns)."""
    sensors.measure(x, sp, reading)
    sensors.measure_truth(x, sp, reading)
    if k == 0:
        delay.fill(measurement_line.ring, measurement_line.head, reading)  # the plant at rest before the first tick
    delay.shift(measurement_line.ring, measurement_line.head, reading)
    return control.observe(cstate, cp, reading[sensors.TEST_POSITION])


@njit(cache=True, nogil=True)
def _finish(
    k, x, cstate, compensator, pp, cp, command_line, reference, frequency_hz, setpoint_mm, load, period_s, substeps, out, buffers, first
):
    """Tick ``k``'s second half: the load, the compensator's drive, the command, the record row
    and the plant's step."""
    load_params, load_table, load_state = load
    work, reading, applied = buffers
    n = reference.shape[0]
    position_mm = reading[sensors.TEST_POSITION]
    load_n, known_n, known_rate_n_s = vload.force_and_rate(
        load_params, load_table, load_state, position_mm, cstate[control.TEST_SPEED_EST], cstate[control.TEST_ACCEL_EST], k * period_s
    )
    force_ref = reference[k] + load_n
    drive_n = comp.drive(compensator, force_ref, reading[sensors.FORCE], frequency_hz[k], period_s)[0]
    u = control.command(cstate, cp, drive_n, reading[sensors.FORCE], reading[sensors.SPOOL], first, known_n, known_rate_n_s)
    record_row(out[k], force_ref, drive_n, u, reading, cstate, setpoint_mm[k], load_n, load_state[vload.EXTERNAL_N])
    applied[0] = u
    delay.shift(command_line.ring, command_line.head, applied)
    speed = (setpoint_mm[k + 1] - setpoint_mm[k]) / period_s if k + 1 < n else 0.0
    plant.step(x, applied[0], setpoint_mm[k], speed, pp, period_s, substeps, work)


@njit(cache=True, nogil=True)
def _loop(
    x, cstate, compensator, pp, cp, sp, command_line, measurement_line, reference, frequency_hz, setpoint_mm, load, period_s, substeps, out
):
    buffers = _buffers(command_line)
    for k in range(reference.shape[0]):
        first = _observe(k, x, cstate, cp, sp, measurement_line, buffers[1])
        _finish(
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
):
    """:func:`_loop` with a load evaluated in Python between the halves of every tick, on the
    estimates of that tick, as the worker does (its force written to the load state)."""
    buffers = _buffers(command_line)
    reading, load_state = buffers[1], load[2]
    for k in range(reference.shape[0]):
        first = _observe(k, x, cstate, cp, sp, measurement_line, reading)
        load_state[vload.EXTERNAL_N] = external.evaluate(
            reading[sensors.TEST_POSITION], cstate[control.TEST_SPEED_EST], cstate[control.TEST_ACCEL_EST], k * period_s
        )
        _finish(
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
) -> Record:
    """Run the loop over a sampled reference (N, or V when ``open_loop``) and test-article
    set-point, from the equilibrium that holds the first reference, sensor noise seeded.

    ``controller``: the parameters a record ran with (default: designed from this bench);
    ``virtual_load``: a load whose force is added to the reference every tick; ``external``:
    for a load not compiled (an FMU), the object that evaluates it
    (:class:`loadsim.runtime.external_load.ExternalLoad`: its ``evaluate`` called each tick);
    ``frequency_hz``: what the online compensators follow per sample
    (:func:`loadsim.controller.compensator.commanded_hz`; default 0: it passes through). With
    amplitude-phase control on, ``meta["compensator"]`` says whether it held its gain, at which
    cycle, and the gain (:func:`loadsim.controller.compensator.report`)."""
    compiled = virtual_load is None or virtual_load.model in COMPILED_MODELS
    if compiled != (external is None):
        raise ConfigError("a virtual load that is not compiled needs its external evaluator, and only such a load has one")
    reference = np.ascontiguousarray(reference, dtype=np.float64)
    frequency_hz = np.zeros_like(reference) if frequency_hz is None else np.ascontiguousarray(frequency_hz, dtype=np.float64)
    setpoint_mm = np.ascontiguousarray(setpoint_mm, dtype=np.float64)
    period_s = bench.controller.period_s
    substeps = bench.simulation.substeps_per_period
    pp = plant.plant_params(bench)
    x = plant.initial_state(bench, 0.0 if open_loop else float(reference[0]), float(setpoint_mm[0]))
    out = np.empty((reference.shape[0], len(SIGNALS)), dtype=np.float32)
    sensors.seed(bench.simulation.seed)
    loop = _loop if external is None else partial(_external_loop, external)
    compensator = comp.new(bench, open_loop=open_loop)
    loop(
        x,
        control.new_state(),
        compensator,
        pp,
        design_controller(bench, open_loop) if controller is None else controller,
        sensors.sensor_params(bench),
        delay.new_line(bench.io.command_delay_ticks, 1),
        delay.new_line(bench.io.measurement_delay_ticks, sensors.READING_SIZE),
        reference,
        frequency_hz,
        setpoint_mm,
        vload.pack(virtual_load),
        period_s,
        substeps,
        out,
    )
    meta = dict(meta or {}, bench=bench.name, seed=bench.simulation.seed)
    if (compensated := comp.report(compensator)) is not None:
        meta["compensator"] = compensated
    return Record(period_s, out, meta=meta)


def predict(bench: BenchConfig, profile: Profile, external=None) -> Record:
    """The record a profile is predicted to give on this bench (``external``: as for :func:`run_loop`)."""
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
    )


def replay(
    bench: BenchConfig,
    record: Record,
    open_loop: bool = False,
    controller: ControllerParams | None = None,
    through_article: bool = False,
) -> tuple[Record, dict[str, dict[str, float]]]:
    """Drive the model with a record's measured test-article motion and its reference
    (closed loop, thesis 5.3) or its valve command (open loop, thesis 3.2); return the
    simulated record and the residuals (recorded minus simulated) per channel.

    ``controller``: the parameters the record ran with (default: designed from this bench);
    ``through_article``: drive the bench's own test-article model with the record's set-point
    instead, so that its motion is simulated too (and compared, as ``test_position_mm``)."""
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
    simulated = run_loop(model, drive, motion, open_loop=open_loop, meta=meta, controller=controller)
    residuals = {}
    for name in RESIDUAL_CHANNELS + (("test_position_mm",) if through_article else ()):
        error = record.channel(name) - simulated.channel(name)
        if np.isnan(error).all():
            continue
        residuals[name] = {"rms": float(np.sqrt(np.nanmean(error**2))), "max_abs": float(np.nanmax(np.abs(error)))}
    return simulated, residuals
