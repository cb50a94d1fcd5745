"""The worker's compiled tick: from the readings to the recorded row in one call per period.

:func:`prepare` sets the tick's targets (the run's profile sample plus its virtual load's force,
the unload ramp (:mod:`loadsim.controller.unload`; a virtual-load run's article going on along its
set-point), or the force and position held), steps the controller and checks every interlock; :func:`settle`
decides what goes to the valve; :func:`record` fills the record row, publishes it to the
trace ring, appends it to the run's journal buffer and advances the run and the unload.
On the simulated bench :func:`simulated_tick` does all of that around the bench's own
compiled read and write; any other bench is read and written by Python around them.
A run whose virtual load is evaluated in Python (an FMU) splits the tick at the observer:
:func:`observe` (or :func:`simulated_observe`) updates the estimates from this tick's reading,
the worker evaluates the load on them and writes its force to the load state
(:data:`loadsim.controller.virtual_load.EXTERNAL_N`), then :func:`prepare` (or
:func:`simulated_continue`) goes on without observing again.

The worker's state for the tick lives in one record (:data:`TICK_STATE`), so nothing on
the tick path allocates. Every function here takes the tick's arrays and parameters bound
once in a :class:`TickArgs` (:func:`bind`): one object to convert per call instead of some
twenty arrays and parameter tuples, which cost more than the tick's computation. Whatever needs Python is reported, not done: an interlock that
fired and has not been handled in this episode stops the tick before the write (the
worker builds the events, takes their actions, then finishes the tick with
:func:`simulated_resume` or :func:`settle` and :func:`record`); a run that finished, an
unload that completed and a run to close after a valve-off trip are bits of ``outcome``,
handled between ticks.
"""

from __future__ import annotations

import math

import numpy as np

from loadsim.analysis.predict import record_row
from loadsim.bench import simulated
from loadsim.compiled import njit, structref, types
from loadsim.controller import compensator, unload
from loadsim.controller import step as control
from loadsim.controller import virtual_load as vload
from loadsim.physics import sensors
from loadsim.runtime import interlocks
from loadsim.runtime.journal import append_row
from loadsim.runtime.ring import write_row

__all__ = [
    "TICK_STATE",
    "MODES",
    "FINISHED",
    "UNLOADED",
    "CLOSE_RUN",
    "FLUSH",
    "COMPENSATOR_HELD",
    "PENDING_SHIFT",
    "UNLOADED_FORCE_N",
    "UNLOADED_HOLD_S",
    "UNLOAD_GRACE_S",
    "UNLOAD_ENDS",
    "new_tick_state",
    "TickArgs",
    "bind",
    "set_controller",
    "begin_unload",
    "observe",
    "prepare",
    "settle",
    "record",
    "simulated_tick",
    "simulated_observe",
    "simulated_continue",
    "simulated_resume",
    "rehearse",
]

UNLOADED_FORCE_N, UNLOADED_HOLD_S, UNLOAD_GRACE_S = unload.UNLOADED_FORCE_N, unload.UNLOADED_HOLD_S, unload.UNLOAD_GRACE_S
UNLOAD_ENDS = unload.ENDS

#: Bench states the tick tells apart (any other state is 0).
MODES = {"idle": 1, "running": 2, "tripped": 3}
_IDLE, _RUNNING, _TRIPPED = MODES["idle"], MODES["running"], MODES["tripped"]

# Bits of ``outcome``: what the worker does between ticks.
FINISHED = 1  # the profile's last sample was applied: the run is done, its unload has begun
UNLOADED = 2  # the unload has completed: valve off, run closed
CLOSE_RUN = 4  # the valve is off after a trip: close the run
FLUSH = 8  # the journal buffer is full: flush it before the next tick
COMPENSATOR_HELD = 16  # an online compensator did not converge in its cycles: it holds its correction (an event)
CYCLES_END = 32  # the last sample of a stretch of cycles (a sine, a sweep) was applied: the compensators' state is what they learnt
#: :func:`simulated_tick` returns the causes to handle before the write shifted by this.
PENDING_SHIFT = 8

TICK_STATE = np.dtype(
    [
        ("tick", np.int64),  # the worker's tick number
        ("mode", np.int64),  # MODES of the bench state
        ("valve_off", np.bool_),
        ("ring", np.bool_),  # rows go to a trace ring
        ("has_run", np.bool_),
        ("open_loop", np.bool_),  # the run's reference is the valve command
        ("samples", np.int64),  # the run's profile samples
        ("index", np.int64),  # the run's next profile sample
        ("rows", np.int64),  # the run's rows recorded (profile and unload)
        ("hold_force_n", np.float64),  # reference last applied (held between runs)
        ("hold_known_n", np.float64),  # its part whose rate the controller was given (a load-aware load's)
        ("hold_mm", np.float64),  # test-article set-point last applied
        ("unloading", np.bool_),
        ("unload_from_n", np.float64),
        ("unload_elapsed_s", np.float64),
        ("unload_quiet_s", np.float64),
        ("follow", np.bool_),  # the run's unload follows the test article (a virtual-load run in force mode)
        ("follow_stop_mm_s", np.float64),  # ... until its mean speed stays below this
        ("follow_hold_s", np.float64),  # ... for this long
        ("follow_max_s", np.float64),  # ... or this long after the ramp has passed
        ("unload_anchor_mm", np.float64),  # where the article was when it last moved (a following unload)
        ("unload_end", np.int64),  # how the unload ended (UNLOAD_ENDS; 0: not yet)
        ("reported", np.int64),  # mask of tripping causes handled in this episode
        ("period_s", np.float64),
        ("unload_rate_n_per_s", np.float64),
        # this tick's targets and command, kept for the write and the record
        ("reference", np.float64),  # the target (force_ref_n)
        ("drive_n", np.float64),  # the reference the loop follows: the target plus a compensator's correction
        ("setpoint_mm", np.float64),
        ("speed_mm_s", np.float64),
        ("command_v", np.float64),
        ("load_n", np.float64),  # the virtual load's force in the reference
        ("observed", np.bool_),  # observe() ran in this tick: prepare() takes its result
        ("first", np.bool_),  # what it returned
        ("outcome", np.int64),
    ]
)


def new_tick_state(period_s: float) -> np.ndarray:
    """A (1,) record of TICK_STATE: tick 0, valve off, nothing running."""
    state = np.zeros(1, dtype=TICK_STATE)
    state[0]["valve_off"] = True
    state[0]["period_s"] = period_s
    return state


@structref.register
class TickArgsType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class TickArgs(structref.StructRefProxy):
    """The arrays and parameters one tick works on, bound once (see :func:`bind`)."""


structref.define_proxy(
    TickArgs,
    TickArgsType,
    [
        "k",  # the TICK_STATE record
        "io",  # the simulated bench's SimulatedIO, or 0 for any other bench
        "reading",
        "cstate",
        "cparams",
        "istate",
        "iparams",
        "reference",
        "frequency_hz",
        "setpoint_mm",
        "row",
        "ring_counters",
        "ring_ticks",
        "ring_values",
        "journal_fill",
        "journal_rows",
        "load_params",
        "load_table",
        "load_state",
        "compensator",  # amplitude-phase control: state, parameters, seed
        "drive",  # a stored drive the loop follows instead of the compensators' (empty: none)
    ],
)


@njit(cache=True)
def bind(
    k,
    io,
    reading,
    cstate,
    cparams,
    istate,
    iparams,
    reference,
    frequency_hz,
    setpoint_mm,
    row,
    ring_counters,
    ring_ticks,
    ring_values,
    journal_fill,
    journal_rows,
    load_params,
    load_table,
    load_state,
    compensator,
    drive,
):
    """The :class:`TickArgs` of these (the arrays are shared, not copied): the tick state, the
    bench I/O (``io``: the simulated bench's :class:`~loadsim.bench.simulated.SimulatedIO`,
    or 0), the reading buffer, controller state and parameters, interlock state and
    parameters, the run's samples (reference, commanded frequency, set-point), the record row,
    the ring's writer views, the journal's buffer (scratch arrays when there is no run or ring),
    the run's virtual load (:func:`loadsim.controller.virtual_load.pack`; no load between runs),
    the online compensators (:func:`loadsim.controller.compensator.new`) and the stored drive the
    run plays, one sample per profile sample (empty: the loop follows the compensators' drive)."""
    return TickArgs(
        k,
        io,
        reading,
        cstate,
        cparams,
        istate,
        iparams,
        reference,
        frequency_hz,
        setpoint_mm,
        row,
        ring_counters,
        ring_ticks,
        ring_values,
        journal_fill,
        journal_rows,
        load_params,
        load_table,
        load_state,
        compensator,
        drive,
    )


@njit(cache=True)
def set_controller(a, cparams):
    """Point ``a`` at new controller parameters of the same types: a controller change needs no
    whole :func:`bind` (the compensators' array is written in place)."""
    a.cparams = cparams


@njit(cache=True)
def observe(a):
    """The observer's update from this tick's reading, ahead of :func:`prepare` (which then
    skips it), so that a load evaluated in Python sees this tick's estimates."""
    st = a.k[0]
    if not st.valve_off and st.mode != _IDLE:
        st.first = control.observe(a.cstate, a.cparams, a.reading[sensors.TEST_POSITION])
        st.observed = True


@njit(cache=True)
def prepare(a, inputs_ok, late, heartbeat_age_s, io_lost):
    """Targets, control step and interlock checks; the mask of causes Python must handle (0: none)."""
    st = a.k[0]
    st.outcome = 0
    known_n = 0.0  # the reference's part whose rate is known, and that rate (a load-aware load's)
    known_rate_n_s = 0.0
    if st.mode == _RUNNING and st.has_run:
        i = st.index
        setpoint_mm = a.setpoint_mm
        following = setpoint_mm[i + 1] if i + 1 < setpoint_mm.shape[0] else setpoint_mm[i]
        st.hold_mm = setpoint_mm[i]
        st.hold_force_n = a.reference[i]
        st.hold_known_n = 0.0
        st.speed_mm_s = (following - setpoint_mm[i]) / st.period_s
    else:
        if st.unloading and st.follow:  # the article goes on along its set-point, as a flight computer would move it
            i = min(st.index, st.samples - 1)
            following = a.setpoint_mm[i + 1] if i + 1 < st.samples else a.setpoint_mm[i]
            st.hold_mm = a.setpoint_mm[i]
            st.speed_mm_s = (following - a.setpoint_mm[i]) / st.period_s
        else:
            st.speed_mm_s = 0.0
        if st.unloading:
            st.hold_force_n, known_n, known_rate_n_s = unload.ramp(
                st.unload_from_n, st.hold_known_n, st.unload_rate_n_per_s, st.unload_elapsed_s
            )
    st.reference = st.hold_force_n
    st.setpoint_mm = st.hold_mm
    open_loop = st.has_run and st.open_loop
    if open_loop and st.unloading:
        st.reference = 0.0  # an open-loop unload nulls the command
    controlling = not st.valve_off and st.mode != _IDLE
    reading = a.reading
    st.command_v = 0.0
    st.load_n = 0.0
    st.drive_n = st.reference
    observed, st.observed = st.observed, False
    if controlling:
        first = st.first if observed else control.observe(a.cstate, a.cparams, reading[sensors.TEST_POSITION])
        if st.mode == _RUNNING and st.has_run:  # the load acts while the profile runs, not in its unload
            st.load_n, known_n, known_rate_n_s = vload.force_and_rate(
                a.load_params,
                a.load_table,
                a.load_state,
                reading[sensors.TEST_POSITION],
                a.cstate[control.TEST_SPEED_EST],
                a.cstate[control.TEST_ACCEL_EST],
                st.index * st.period_s,
            )
            st.reference += st.load_n
            if a.drive.shape[0] > 0:  # a stored drive: no online compensator runs beside it (the run's settings refuse one)
                st.drive_n = a.drive[st.index]
            else:
                st.drive_n, held = compensator.drive(
                    a.compensator, st.reference, reading[sensors.FORCE], a.frequency_hz[st.index], st.period_s
                )
                if held:
                    st.outcome |= COMPENSATOR_HELD
                i = st.index
                if a.frequency_hz[i] > 0.0 and (i + 1 == a.frequency_hz.shape[0] or a.frequency_hz[i + 1] == 0.0):
                    st.outcome |= CYCLES_END
            st.hold_force_n = st.drive_n  # an unload ramps from the reference the loop followed last
            st.hold_known_n = known_n
        st.command_v = control.command(
            a.cstate, a.cparams, st.drive_n, reading[sensors.FORCE], reading[sensors.SPOOL], first, known_n, known_rate_n_s
        )
    fired = interlocks.check(
        a.istate, a.iparams, reading, st.command_v, st.drive_n, controlling and not open_loop, inputs_ok, late, heartbeat_age_s, io_lost
    )
    return fired & ~st.reported


@njit(cache=True)
def settle(a):
    """What the valve and the test article are told: nothing while the valve is off or the
    command not finite; the test article holds where it is unless a run is running or its
    unload follows the article."""
    st = a.k[0]
    if st.valve_off or not math.isfinite(st.command_v):
        st.command_v = 0.0
    if st.mode != _RUNNING and not (st.unloading and st.follow):
        st.speed_mm_s = 0.0


@njit(cache=True)
def record(a):
    """Record the tick's row (ring, journal buffer) and advance run and unload; the outcome bits."""
    st = a.k[0]
    row = a.row
    if st.has_run or st.ring:
        record_row(
            row, st.reference, st.drive_n, st.command_v, a.reading, a.cstate, st.setpoint_mm, st.load_n, a.load_state[vload.EXTERNAL_N]
        )
    if st.ring:
        write_row(a.ring_counters, a.ring_ticks, a.ring_values, st.tick, row)
    if st.has_run:
        append_row(a.journal_fill, a.journal_rows, st.rows, row)  # never full: the worker flushes on FLUSH
        st.rows += 1
        if a.journal_fill[0] == a.journal_rows.shape[0]:
            st.outcome |= FLUSH
    if st.mode == _RUNNING and st.has_run:
        st.index += 1
        if st.index >= st.samples:
            st.outcome |= FINISHED
            begin_unload(a.k)
    if st.unloading:
        ramp_s = abs(st.unload_from_n) / st.unload_rate_n_per_s
        if st.follow:
            st.index += 1  # the article's set-point goes on
            st.unload_elapsed_s, st.unload_quiet_s, st.unload_anchor_mm, st.unload_end = unload.follow(
                st.unload_elapsed_s,
                st.unload_quiet_s,
                st.unload_anchor_mm,
                a.reading[sensors.TEST_POSITION],
                ramp_s,
                st.follow_stop_mm_s,
                st.follow_hold_s,
                st.follow_max_s,
                st.period_s,
            )
        else:
            st.unload_elapsed_s, st.unload_quiet_s, st.unload_end = unload.standard(
                st.unload_elapsed_s, st.unload_quiet_s, a.reading[sensors.FORCE], ramp_s, st.has_run and st.open_loop, st.period_s
            )
        if st.unload_end:
            st.outcome |= UNLOADED
    elif st.valve_off and st.has_run and st.mode == _TRIPPED:
        st.outcome |= CLOSE_RUN
    return st.outcome


@njit(cache=True)
def begin_unload(k):
    """Ramp from the reference last applied (in the TICK_STATE record ``k``); the test article
    holds where it is, unless the unload follows it (``follow``: it goes on along its set-point)."""
    st = k[0]
    st.unloading = True
    st.unload_from_n = st.hold_force_n
    st.unload_elapsed_s = 0.0
    st.unload_quiet_s = 0.0
    st.unload_anchor_mm = math.nan  # a following unload takes the article's place when its ramp has passed
    st.unload_end = 0


@njit(cache=True)
def simulated_tick(a, late, heartbeat_age_s):
    """One whole period on the simulated bench: its outcome bits, or, when an interlock fired
    that Python must handle first, that mask shifted by PENDING_SHIFT (the tick then stopped
    before the write: finish it with :func:`simulated_resume`)."""
    simulated.read(a.io, a.reading)
    return simulated_continue(a, late, heartbeat_age_s)


@njit(cache=True)
def simulated_observe(a):
    """The first part of a split simulated tick: the bench's read and :func:`observe`."""
    simulated.read(a.io, a.reading)
    observe(a)


@njit(cache=True)
def simulated_continue(a, late, heartbeat_age_s):
    """The rest of :func:`simulated_tick` after the read (and :func:`simulated_observe`'s observer)."""
    pending = prepare(a, True, late, heartbeat_age_s, False)
    if pending:
        return pending << PENDING_SHIFT
    return simulated_resume(a)


@njit(cache=True)
def simulated_resume(a):
    """The rest of a simulated tick after :func:`prepare`: settle, write, record; the outcome bits."""
    settle(a)
    st = a.k[0]
    simulated.write(a.io, st.command_v, st.setpoint_mm, st.speed_mm_s, not st.valve_off)
    return record(a)


@njit(cache=True)
def rehearse(a, s):
    """A dry run of :func:`simulated_tick` on ``s``, an understudy of ``a``: the same types, its
    own arrays for everything a tick writes (the bench's from
    :meth:`~loadsim.bench.simulated.SimulatedBench.understudy`, a scratch ring), the same ones
    for what it only reads. ``a``'s state is copied into ``s`` first, so the dry run takes the
    branches the next tick will and brings its code and data into the caches; ``a`` is not
    changed, and the noise-free sensors draw no random number. Run shortly before a deadline,
    it cuts the cost of a tick after a sleep to about that of back-to-back ticks."""
    s.k[:] = a.k
    simulated.copy_state(a.io, s.io)
    s.reading[:] = a.reading
    s.cstate[:] = a.cstate
    s.istate[:] = a.istate
    s.row[:] = a.row
    s.ring_counters[0] = a.ring_counters[0]  # a scratch ring of its own size
    s.journal_fill[:] = a.journal_fill
    s.load_state[:] = a.load_state
    s.compensator[:] = a.compensator
    simulated_tick(s, False, math.nan)
