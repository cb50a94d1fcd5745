"""The real-time worker: owns one bench, runs the force loop, keeps the machine safe.

Each tick: ``read -> controller.step -> interlocks -> write``, then the tick's row goes to
the trace ring (every tick, run or not, under the worker's own tick number, so a live view
shows the bench before it is armed) and, during a run, to the run's journal. The tick is
compiled (:mod:`loadsim.runtime.tick`): one call per period on the simulated bench, Python
only for the I/O of any other bench. Commands (arm, disarm, start, stop, abort, set
controller, reset, status, heartbeat), journal flushes and the state changes the tick
reports are handled between ticks; a start from idle arms and starts
before the next tick, so a run on the simulated bench reproduces the offline prediction.
Every stop, abort, trip or lost supervisor ends in a controlled unload: the force ramps to
zero at a bounded rate, the test article holds where it is, then the valve is nulled and
disabled (at once, if the sensors cannot be trusted, or on the operator's ``valve_off``). A
virtual-load run's unload follows the test article instead (:mod:`loadsim.controller.unload`):
zero force held while the article moves on, until it stops; an ``unload`` event says how it ended.
"""

from __future__ import annotations

import functools
import gc
import inspect
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from loadsim.bench.base import BenchIO
from loadsim.bench.simulated import SimulatedBench
from loadsim.channels import CHANNELS, SIGNALS
from loadsim.compiled import entry
from loadsim.controller import compensator
from loadsim.controller import step as control
from loadsim.controller import virtual_load as vload
from loadsim.controller.design import design_controller
from loadsim.errors import ConfigError, describe_validation_error
from loadsim.physics import sensors
from loadsim.physics.bench import BenchConfig
from loadsim.physics.saturation import check_load_clamp
from loadsim.profiles import sample_profile
from loadsim.runtime import tick as kernel
from loadsim.runtime.channel import WorkerInternalError
from loadsim.runtime.external_load import ExternalLoad, LoadFault, open_external
from loadsim.runtime.interlocks import CAUSES, InterlockEvent, InterlockMonitor, LimitError, tightened
from loadsim.runtime.journal import JournalWriter, start_background_sync
from loadsim.runtime.runspec import RunSpec, controller_settings
from loadsim.runtime.states import BenchState, TransitionError, transition
from loadsim.runtime.status import LastRun, RunProgress, Timing, Trip, WorkerStatus
from loadsim.runtime.timing import TimingStats

__all__ = ["Worker", "CommandError", "UNLOADED_FORCE_N"]

log = logging.getLogger("loadsim.worker")

UNLOADED_FORCE_N = kernel.UNLOADED_FORCE_N
#: Causes after which the sensors cannot be trusted to close a force loop.
_UNTRUSTED = {"sensor_invalid", "sensor_range", "sensor_stuck", "io_lost", "inputs"}
#: Commands that change nothing the compiled tick is bound to, or bind what they change themselves.
_NO_REBIND = frozenset({"status", "hello", "heartbeat", "set_controller"})
#: Scratch arrays the compiled tick takes in place of a ring or a journal it does not have.
_NO_RING = (np.zeros(1, np.uint64), np.zeros(2, np.uint64), np.zeros((2, len(SIGNALS)), np.float32))
_NO_JOURNAL = (np.zeros(3, np.int64), np.zeros((1, len(SIGNALS)), np.float32))
_NO_SAMPLES = np.zeros(1)
_NO_DRIVE = np.zeros(0)  # the tick's sign that the loop follows the compensators' drive
_NO_LOAD = vload.no_load()  # never written: force() returns at once for no load
#: How a following unload ended, by its code in the tick state.
_ENDS = {code: how for how, code in kernel.UNLOAD_ENDS.items()}


class _Field:
    """A worker attribute kept in the compiled tick's state record (a Python value when read)."""

    def __init__(self, key: str):
        self.key = key

    def __get__(self, worker: Worker, owner=None):
        return worker._k[0][self.key].item()

    def __set__(self, worker: Worker, value) -> None:
        worker._k[0][self.key] = value


@functools.cache
def _signature(function) -> inspect.Signature:
    """A command handler's signature, made once per handler (it took some 20 us a command)."""
    return inspect.signature(function)


class CommandError(ValueError):
    """A command the worker refuses; the message says why."""


@dataclass
class _Run:
    """The run in progress: its samples, journal, and how it ends (its progress is the tick's)."""

    spec: RunSpec
    reference: np.ndarray
    frequency_hz: np.ndarray  # what the online compensators follow (compensator.commanded_hz)
    setpoint_mm: np.ndarray
    open_loop: bool
    journal: JournalWriter
    first_tick: int  # the worker tick of the run's first row (its ring tick; the journal's is 0)
    load: tuple[np.ndarray, np.ndarray, np.ndarray]  # the virtual load, packed (vload.pack)
    external: ExternalLoad | None = None  # the evaluator of a load not compiled (an FMU)
    drive: np.ndarray = field(default_factory=lambda: _NO_DRIVE)  # the stored drive the loop follows, one per profile sample (empty: none)
    compensator: str = "none"  # the compensator that ran last (compensator.method)
    compensator_final: dict | None = None  # its state at the end of its last stretch of cycles (compensator.final_state)
    end: str | None = None
    cause: dict | None = None
    events: list[dict] = field(default_factory=list)

    @property
    def follows(self) -> bool:
        """Its unload follows the test article: a virtual load closes a loop through it."""
        return self.spec.profile.virtual_load is not None and not self.open_loop


class Worker:
    """The bench's owner. Drive it with :meth:`tick` (once per period) and :meth:`command`."""

    tick_count = _Field("tick")
    _valve_off = _Field("valve_off")
    _hold_force_n = _Field("hold_force_n")
    _hold_mm = _Field("hold_mm")
    _unloading = _Field("unloading")
    _reported = _Field("reported")  # mask of CAUSES recorded in this episode

    def __init__(self, bench: BenchConfig, io: BenchIO, journal_dir: Path, ring=None, supervised: bool = False):
        self.bench = bench
        self.io = io
        self.journal_dir = Path(journal_dir)
        self.journal_dir.mkdir(parents=True, exist_ok=True)
        self.ring = ring
        self.period_s = bench.controller.period_s
        self._k = kernel.new_tick_state(self.period_s)
        self._k[0]["ring"] = ring is not None
        self._tick = self._k["tick"]  # a view: the cheapest way to count from Python
        self._outcome = 0  # of the tick just run, for after_tick
        self.kernel_ns = 0  # time spent in compiled code in the tick just run
        self.state: BenchState = "offline"
        self.run: _Run | None = None
        self.last_run: dict | None = None
        self._last_run_status: LastRun | None = None  # last_run as the status has it, made on the first status after it
        self.trip: InterlockEvent | None = None
        self.events: list[dict] = []
        self.timing = TimingStats(self.period_s)
        self.supervised = supervised
        self.heartbeat_ns = time.perf_counter_ns()
        self.realtime: dict[str, str] = {}
        self._settings = bench.controller
        self._params = design_controller(bench)
        self._cstate = control.new_state()
        self._compensator = compensator.new(bench)
        self._monitor = InterlockMonitor(bench)
        self._row = np.empty(len(SIGNALS), dtype=np.float32)
        self._reading = np.zeros(sensors.READING_SIZE)
        self._simulated = isinstance(io, SimulatedBench)
        self._understudy_io = io.understudy() if self._simulated else None
        self._bind()

    def _bind(self) -> None:
        """Point the compiled tick at the current controller, limits, run, ring and journal.

        Called after anything that changes them (every command, a run's end); it also
        compiles the tick for these argument types, or loads it, if not done yet.
        """
        self._restore_due = False
        self._set_controller = None  # its entry for these types, made by the first controller change
        run = self.run
        self._bind_run()
        k, limits = self._k[0], self._monitor.limits
        k["unload_rate_n_per_s"] = limits.unload_rate_n_per_s
        k["follow_stop_mm_s"] = limits.unload_follow_stop_mm_s
        k["follow_hold_s"] = limits.unload_follow_hold_s
        k["follow_max_s"] = limits.unload_follow_max_s
        ring = _NO_RING if self.ring is None else self.ring.arrays
        journal = _NO_JOURNAL if run is None else run.journal.buffer
        samples = (_NO_SAMPLES, _NO_SAMPLES, _NO_SAMPLES) if run is None else (run.reference, run.frequency_hz, run.setpoint_mm)
        load = _NO_LOAD if run is None else run.load
        drive = _NO_DRIVE if run is None else run.drive
        m = self._monitor
        io = self.io.io if self._simulated else 0
        self._args = kernel.bind(
            self._k,
            io,
            self._reading,
            self._cstate,
            self._params,
            m.state,
            m.params,
            *samples,
            self._row,
            *ring,
            *journal,
            *load,
            self._compensator,
            drive,
        )
        if self._simulated:
            params, table, load_state = load
            self._understudy = kernel.bind(
                np.empty_like(self._k),
                self._understudy_io,
                np.empty_like(self._reading),
                np.empty_like(self._cstate),
                self._params,
                np.empty_like(m.state),
                m.params,
                *samples,
                np.empty_like(self._row),
                *_NO_RING,
                *(np.empty_like(x) for x in journal),
                params,
                table,
                np.empty_like(load_state),
                np.empty_like(self._compensator),
                drive,
            )
            self._rehearse = entry(kernel.rehearse, self._args, self._understudy)
            self._simulated_tick = entry(kernel.simulated_tick, self._args, False, math.nan)
            self._simulated_resume = entry(kernel.simulated_resume, self._args)
            if self._external is not None:
                self._simulated_observe = entry(kernel.simulated_observe, self._args)
                self._simulated_continue = entry(kernel.simulated_continue, self._args, False, math.nan)
        else:
            self._prepare = entry(kernel.prepare, self._args, True, False, math.nan, False)
            self._settle = entry(kernel.settle, self._args)
            self._record = entry(kernel.record, self._args)
            if self._external is not None:
                self._observe = entry(kernel.observe, self._args)

    def _bind_controller(self) -> None:
        """Point the tick (and its understudy) at the controller parameters now in force: one field
        set (some 90 us less than a whole :meth:`_bind` between two ticks of a run)."""
        if self._set_controller is None:
            self._set_controller = entry(kernel.set_controller, self._args, self._params)
        self._set_controller(self._args, self._params)
        if self._simulated:
            self._set_controller(self._understudy, self._params)

    def _bind_run(self) -> None:
        """Tell the tick whether a run is on, and its kind and length (enough, without a
        rebind, to stop recording a run that ended)."""
        run, k = self.run, self._k[0]
        k["has_run"] = run is not None
        k["open_loop"] = run is not None and run.open_loop
        k["samples"] = 0 if run is None else run.reference.size
        k["follow"] = run is not None and run.follows
        self._external = None if run is None else run.external

    # --- commands -------------------------------------------------------------------

    def connect(self) -> None:
        """Take the bench: offline -> idle, valve off.

        The heap made so far (modules, compiled code, schemas) is collected once and frozen:
        the collector never walks it again, so a run's start need not collect (a full
        collection of it took some 65 ms, 50-odd late ticks), and a collection between runs is short.
        """
        self.io.safe()
        self._go("connect")
        self._bind()
        self._load_compiled()
        start_background_sync()  # the journals' fsyncs, off the paced thread
        gc.collect()
        gc.freeze()

    def _load_compiled(self) -> None:
        """Load the compiled code that commands call between ticks, beside the tick's own entries
        (:meth:`_bind`): loaded from numba's cache at its first use, during a run, it held the loop
        7 ms (the first stop or abort's unload), 8 ms (a controller change) and 11 ms (a feedforward
        switch). Each runs here on scratch copies or as a no-op."""
        kernel.begin_unload(np.empty_like(self._k))
        compensator.restart(np.empty_like(self._compensator))
        self._bind_controller()

    def command(self, name: str, args: dict[str, Any] | None = None) -> dict:
        """Handle one command; refusals raise CommandError with the reason. Any other exception
        is a bug: logged here with its traceback, it raises WorkerInternalError."""
        args = args or {}
        if self._restore_due:
            self._restore_controller()
        handler = getattr(self, f"_cmd_{name}", None)
        if handler is None:
            raise CommandError(f"unknown command {name!r}")
        try:
            _signature(handler.__func__).bind(self, **args)
        except TypeError as exc:
            raise CommandError(f"{name}: {exc}") from None
        try:
            return handler(**args) or {}
        except CommandError:
            raise
        except (TransitionError, ConfigError, LimitError) as exc:
            raise CommandError(str(exc)) from None
        except FileExistsError:
            raise CommandError(f"{name}: that run_id has a journal already; run ids are unique") from None
        except ValidationError as exc:
            raise CommandError(describe_validation_error(exc)) from None
        except Exception as exc:
            log.exception("command %s failed", name)
            raise WorkerInternalError(f"{name}: {type(exc).__name__}: {exc}") from None
        finally:
            if name not in _NO_REBIND:  # a status every heartbeat need not rebind the tick
                self._bind()

    def _go(self, event: str) -> None:
        old = self.state
        self.state = transition(self.state, event)
        self._k[0]["mode"] = kernel.MODES.get(self.state, 0)
        self._event({"kind": "state", "from": old, "to": self.state, "event": event})

    @property
    def run_rows(self) -> int:
        """Rows the run in progress has recorded (profile and unload); 0 without a run."""
        return int(self._k[0]["rows"]) if self.run is not None else 0

    def _event(self, event: dict) -> None:
        event = {"tick": self.tick_count, **event}
        if self.run is not None:
            event["run_tick"] = self.run_rows
        self.events.append(event)
        del self.events[:-200]
        if self.run is not None:
            self.run.events.append(event)

    def _cmd_status(self) -> dict:
        return self.status().model_dump(mode="json")

    def _cmd_hello(self, supervisor: bool = False) -> dict:
        """A client introduces itself; a supervisor must then send heartbeats."""
        if supervisor:
            self.supervised = True
            self.heartbeat_ns = time.perf_counter_ns()
        return {"state": self.state, "period_s": self.period_s, "channels": list(CHANNELS)}

    @property
    def orphaned(self) -> bool:
        """Supervised, the supervisor gone quiet, and nothing left to unload."""
        age_s = (time.perf_counter_ns() - self.heartbeat_ns) / 1e9
        return self.supervised and age_s > self._monitor.limits.heartbeat_timeout_s and self.run is None and not self._unloading

    def _cmd_heartbeat(self) -> dict:
        self.heartbeat_ns = time.perf_counter_ns()
        return {"state": self.state}

    def _cmd_arm(self, force_n: float = 0.0) -> dict:
        transition(self.state, "arm")
        self._arm(float(force_n), self._hold_mm)
        return {"state": self.state}

    def _arm(self, force_n: float, position_mm: float) -> None:
        self.io.configure(force_n, position_mm)
        self._hold_force_n, self._hold_mm = force_n, position_mm
        self._cstate = control.new_state()
        self._reported = 0
        self._monitor = InterlockMonitor(self.bench, self._monitor.limits if self.run else self.bench.interlocks)
        self._valve_off = False
        self._go("arm")

    def _cmd_start(self, run: dict) -> dict:
        if self.state not in ("idle", "armed"):
            transition(self.state, "start")
        spec = RunSpec.model_validate(run)
        limits = tightened(self.bench.interlocks, spec.limits)
        check_load_clamp(spec.profile, limits.force_limit_n)
        settings = controller_settings(self.bench, spec.controller)
        samples = sample_profile(spec.profile, self.period_s)
        open_loop = spec.profile.mode == "open_loop"
        drive = spec.drive_n()
        if drive is not None:
            if drive.size != samples.reference.size:
                raise CommandError(f"the drive has {drive.size} samples; the profile has {samples.reference.size}")
            if open_loop or compensator.method(settings) != "none":
                raise CommandError("a drive is played by a force profile with no online compensator switched on")
        external = open_external(spec.profile.virtual_load, self.period_s, measure=False)  # checked at run start
        try:
            journal = self._journal(spec, samples, limits, external)
        except BaseException:
            if external is not None:
                external.close()
            raise
        # Writable copies: the compiled tick was compiled for writable arrays, and a read-only one
        # (as sampling gives them) is another type that would compile again inside this command.
        reference = np.array(samples.reference, dtype=np.float64)
        setpoint_mm = np.array(samples.test_position_mm, dtype=np.float64)
        frequency_hz = compensator.commanded_hz(spec.profile, samples)
        load = vload.pack(spec.profile.virtual_load)
        self.run = _Run(spec, reference, frequency_hz, setpoint_mm, open_loop, journal, self.tick_count, load, external)
        if drive is not None:
            self.run.drive, self.run.compensator = drive, "drive"
        else:
            self.run.compensator = compensator.method(settings)
        compensator.reset(self._compensator)
        compensator.configure(self._compensator, self.bench, settings, open_loop)
        self._k[0]["index"] = 0
        self._k[0]["rows"] = 0
        self._settings = settings
        self._params = design_controller(self.bench, open_loop, settings)
        if self.state == "idle":
            self._arm(0.0 if open_loop else float(samples.reference[0]), float(samples.test_position_mm[0]))
        self._monitor = InterlockMonitor(self.bench, limits)
        self._reported = 0
        self.timing = TimingStats(self.period_s)
        self._go("start")
        gc.disable()  # no collection during the run (its start stays short: nothing collected here)
        return {"state": self.state, "run_id": spec.run_id}

    def _journal(self, spec: RunSpec, samples, limits, external: ExternalLoad | None) -> JournalWriter:
        """The run's journal, its header written."""
        return JournalWriter(
            self.journal_dir / f"{spec.run_id}.journal",
            {
                "run_id": spec.run_id,
                "period_s": self.period_s,
                "channels": list(CHANNELS),
                "profile_samples": int(samples.reference.size),
                "spec": spec.model_dump(mode="json"),
                "bench": self.bench.model_dump(mode="json"),
                "limits": limits.model_dump(mode="json"),
                "realtime": self.realtime,
                "virtual_load": None if external is None else external.info(),
            },
        )

    def _cmd_disarm(self) -> dict:
        """Armed -> idle, valve closed: at once, or through the unload ramp if a force is held."""
        transition(self.state, "disarm")
        if self._hold_force_n:
            self._begin_unload()
            self._go("unload")
        else:
            self._valve_off = True
            self.io.safe()
            self._go("disarm")
        return {"state": self.state}

    def _cmd_stop(self, run_id: str | None = None) -> dict:
        return self._end_early("stop", "stopped", run_id)

    def _cmd_abort(self, run_id: str | None = None) -> dict:
        return self._end_early("abort", "aborted", run_id)

    def _end_early(self, event: str, end: str, run_id: str | None) -> dict:
        """Stop or abort; given a ``run_id``, only that run (refused once it is not this worker's)."""
        if run_id is not None and (self.run is None or self.run.spec.run_id != run_id):
            raise CommandError(f"run {run_id} is not running")
        transition(self.state, event)
        if self.run is not None and self.run.end is None:
            self.run.end = end
        if not self._unloading:
            self._begin_unload()
        self._keep_compensator()
        compensator.reset(self._compensator)
        self._go(event)
        return {"state": self.state}

    def _cmd_set_controller(self, controller: dict) -> dict:
        """New controller settings take effect through the blend: no bump in the command. During a
        run they change the run's settings in force (what a change does not name stays as it is)."""
        run = self.run
        settings = controller_settings(self.bench, controller, self._settings if run else None)
        open_loop = run.open_loop if run else False
        switched_on = compensator.method(settings)
        if run is not None and run.drive.size and switched_on != "none":
            raise CommandError("the run plays a stored drive: no online compensator runs beside it")
        if (settings.reference_ff.enabled, settings.disturbance_ff.enabled) != (
            self._settings.reference_ff.enabled,
            self._settings.disturbance_ff.enabled,
        ):
            compensator.restart(self._compensator)  # what it learnt was for the other paths
        self._params = design_controller(self.bench, open_loop, settings)
        compensator.configure(self._compensator, self.bench, settings, open_loop)
        self._bind_controller()
        self._settings = settings
        if run is not None and switched_on != "none":
            run.compensator = switched_on
        self._event({"kind": "controller", "settings": controller})
        return {
            "controller": settings.model_dump(mode="json"),
            "run_id": run.spec.run_id if run else None,
            "time_s": self.run_rows * self.period_s if run else None,
        }

    def _cmd_reset(self) -> dict:
        if self.state == "tripped" and (self._unloading or self.run is not None):
            raise CommandError("cannot reset while the trip's unload is still running")
        transition(self.state, "reset")
        self.trip = None
        self._reported = 0
        self._go("reset")
        return {"state": self.state}

    # --- the tick ------------------------------------------------------------------

    def _begin_unload(self) -> None:
        """Ramp from the reference last applied (:func:`loadsim.runtime.tick.begin_unload`)."""
        kernel.begin_unload(self._k)

    def rehearse(self) -> None:
        """Ahead of a deadline, warm the caches for the next tick with a dry run of it on copies
        (:func:`~loadsim.runtime.tick.rehearse`): the simulated bench's ticks only, nothing changes."""
        if self._simulated:
            self._rehearse(self._args, self._understudy)

    def tick(self, late: bool = False) -> None:
        """One control period: :meth:`control_tick`, then :meth:`after_tick`."""
        self.control_tick(late)
        self.after_tick()

    def control_tick(self, late: bool = False) -> None:
        """The period's deadline work: read, control, check, write, record.

        On the simulated bench this is one compiled call; an interlock that fired is acted
        on before the write (it may turn the valve off in this very tick).
        """
        clock = time.perf_counter_ns
        heartbeat_age_s = (clock() - self.heartbeat_ns) / 1e9 if self.supervised else math.nan
        late = bool(late)
        external = self._external
        if self._simulated:
            start_ns = clock()
            if external is None:
                outcome = self._simulated_tick(self._args, late, heartbeat_age_s)
            else:
                self._simulated_observe(self._args)
                self._evaluate(external)
                outcome = self._simulated_continue(self._args, late, heartbeat_age_s)
            self.kernel_ns = clock() - start_ns
            if outcome >> kernel.PENDING_SHIFT:
                self._interlocks(outcome >> kernel.PENDING_SHIFT)
                start_ns = clock()
                outcome = self._simulated_resume(self._args)
                self.kernel_ns += clock() - start_ns
            self._outcome = outcome
            return
        self.io.read_into(self._reading)
        io_lost = bool(getattr(self.io, "stale", False))
        start_ns = clock()
        if external is not None:
            self._observe(self._args)
            self._evaluate(external)
        pending = self._prepare(self._args, bool(self.io.inputs_ok), late, heartbeat_age_s, io_lost)
        self.kernel_ns = clock() - start_ns
        if pending:
            self._interlocks(pending)
        self._settle(self._args)
        k = self._k[0]
        self.io.write(float(k["command_v"]), float(k["setpoint_mm"]), float(k["speed_mm_s"]), not k["valve_off"])
        start_ns = clock()
        self._outcome = self._record(self._args)
        self.kernel_ns += clock() - start_ns

    def _evaluate(self, external: ExternalLoad) -> None:
        """While the profile runs, the load evaluated in Python on this tick's reading and
        estimates, its force written for :func:`~loadsim.runtime.tick.prepare`; a failure trips
        the run to a controlled unload in this tick (cause ``virtual_load``)."""
        load_state = self.run.load[2]
        if self.state != "running":
            load_state[vload.EXTERNAL_N] = 0.0  # recorded: no input once the profile has ended
            return
        t_s = self._k[0]["index"] * self.period_s
        try:
            load_state[vload.EXTERNAL_N] = external.evaluate(
                self._reading[sensors.TEST_POSITION], self._cstate[control.TEST_SPEED_EST], self._cstate[control.TEST_ACCEL_EST], t_s
            )
        except LoadFault as exc:
            load_state[vload.EXTERNAL_N] = 0.0
            self._interlock(InterlockEvent("virtual_load", "unload", self.tick_count, str(exc), {"time_s": float(t_s)}))

    def after_tick(self) -> float:
        """Between ticks: the state changes the tick reported, the journal flush (its time in
        seconds is returned: 0.0 when none was due), the tick count."""
        outcome = self._outcome
        if outcome & kernel.CYCLES_END:
            self._keep_compensator(True)
        if outcome & kernel.FINISHED:
            self.run.end = "done"
            self._go("finish")
        if outcome & kernel.COMPENSATOR_HELD:
            self._compensator_held()
        if outcome & kernel.UNLOADED:
            if self.run is not None and self.run.follows:
                self._unload_ended(_ENDS[self._k[0]["unload_end"]])
            self._finish_unload()
        elif outcome & kernel.CLOSE_RUN:
            self._end_run()
        elif self._restore_due:  # the tick after a run's end
            self._restore_controller()
        run = self.run
        flush_s = 0.0
        if run is not None:
            start_ns = time.perf_counter_ns()
            if outcome & kernel.FLUSH:
                run.journal.flush()
                flushed = True
            else:
                flushed = run.journal.flush_if_due(time.monotonic())
            if flushed:
                flush_s = (time.perf_counter_ns() - start_ns) / 1e9
        self._tick[0] += 1
        return flush_s

    def _compensator_held(self) -> None:
        """The event of the compensator switched on (they are exclusive) that holds its correction."""
        pvc, apc = self._settings.peak_valley_control, self._settings.amplitude_phase_control
        if pvc.enabled:
            name, message = (
                "peak_valley",
                f"peak-valley control did not converge within {pvc.max_cycles:g} cycles: it holds its corrections",
            )
        else:
            name, message = (
                "amplitude_phase",
                f"amplitude-phase control did not converge within {apc.max_cycles:g} cycles: it holds its gain",
            )
        self._event({"kind": "compensator", "compensator": name, "message": message})

    def _keep_compensator(self, cycles_end: bool = False) -> None:
        """Keep the state of the run's compensator: at the end of a stretch of cycles (after it the
        compensator fades out and forgets), or when the running profile is ended within one (before
        the reset); at the run's end, what it has if nothing was kept."""
        run = self.run
        if run is None:
            return
        index = min(int(self._k[0]["index"]), run.frequency_hz.size - 1)
        within = self.state == "running" and run.frequency_hz[index] > 0.0
        if cycles_end or within or run.compensator_final is None:
            run.compensator_final = compensator.final_state(self._compensator, run.compensator)

    def _interlocks(self, fired: int) -> None:
        for event in self._monitor.events(fired, self.tick_count):
            self._interlock(event)

    def _interlock(self, event: InterlockEvent) -> None:
        """Record an event (a trip once per episode: the tick reports only causes not yet
        recorded); a trip latches its first cause and unloads, and any later event that
        distrusts the sensors turns the valve off at once."""
        self._event({"kind": "interlock", **event.as_dict()})
        if not event.trips:
            return
        if event.cause in CAUSES:  # a virtual load's fault is not one of the tick's interlocks
            self._reported |= 1 << CAUSES.index(event.cause)
        self._keep_compensator()
        compensator.reset(self._compensator)
        if self.trip is None:
            self.trip = event
        if self.run is not None and self.run.end in (None, "done", "stopped", "aborted") and self.run.cause is None:
            self.run.end = "tripped"
            self.run.cause = event.as_dict()
        if event.action == "valve_off" or event.cause in _UNTRUSTED or self.state in ("idle", "offline"):
            self._valve_off = True
            self.io.safe()
            self._unloading = False
        elif not self._unloading and not self._valve_off:
            self._begin_unload()
        if self.state != "tripped":
            self._go("trip")

    def _unload_ended(self, how: str) -> None:
        """The event that says how a following unload (or any, for the operator's valve-off) ended."""
        limits = self._monitor.limits
        message = {
            "article_stopped": f"the test article stopped (mean speed below {limits.unload_follow_stop_mm_s:g} mm/s "
            f"for {limits.unload_follow_hold_s:g} s): the valve closed with no force held",
            "timeout": f"the test article still moved {limits.unload_follow_max_s:g} s after the unload's ramp: "
            "the valve was nulled (unload_follow_max_s)",
            "valve_closed": "the operator closed the valve",
        }[how]
        self._event({"kind": "unload", "ended": how, "message": message})

    def _cmd_valve_off(self) -> dict:
        """Close the valve at once, whatever is under way: a run is aborted, an unload (one that
        follows the test article too) ends there (the operator's; a valve_off trip does the same)."""
        if self._valve_off:
            raise CommandError("the valve is already closed")
        if self.state == "running":
            self._end_early("abort", "aborted", None)
        if self.state == "armed":
            self._valve_off = True
            self.io.safe()
            self._go("disarm")
            return {"state": self.state}
        self._unload_ended("valve_closed")
        self._finish_unload()
        return {"state": self.state}

    def _finish_unload(self) -> None:
        self._unloading = False
        self._valve_off = True
        self.io.safe()
        self._hold_force_n = 0.0
        if self.state == "unloading":
            self._go("unloaded")
        self._end_run()

    def _end_run(self) -> None:
        run = self.run
        if run is None:
            return
        gc.enable()
        self._keep_compensator()
        summary = {
            "run_id": run.spec.run_id,
            "first_tick": run.first_tick,
            "end_state": run.end or "failed",
            "cause": run.cause,
            "rows": self.run_rows,
            "profile_samples": int(run.reference.size),
            "duration_s": self.run_rows * self.period_s,
            "timing": self.timing.summary(),
            "io": self.io.status(),
            "realtime": self.realtime,
            "virtual_load": None if run.external is None else run.external.info(),
            "events": run.events[-100:],
            "compensator": {
                "method": run.compensator,
                "settings": compensator.settings_of(self._settings, run.compensator),
                "final": run.compensator_final,
            },
        }
        if run.external is not None:
            run.external.close()
        run.journal.close(summary, wait=False)  # its fsync on a thread: it took up to 16 ms
        self.last_run = summary
        self._last_run_status = None
        self.run = None
        self._bind_run()
        self._restore_due = True  # the rest in the next tick's after_tick, or before the next command

    def _restore_controller(self) -> None:
        """After a run, with the valve off: the closed loop of the run's settings (after an
        open-loop run too), the tick rebound without the run's arrays."""
        self._params = design_controller(self.bench, False, self._settings)
        compensator.configure(self._compensator, self.bench, self._settings)
        self._bind()

    def fail(self, reason: str) -> None:
        """A worker error: make the bench safe at once and end the run as failed."""
        self.trip = InterlockEvent("worker_error", "valve_off", self.tick_count, reason)
        self._valve_off = True
        self.io.safe()
        self._unloading = False
        if self.run is not None and self.run.end is None:
            self.run.end = "failed"
            self.run.cause = self.trip.as_dict()
        if self.state != "offline":
            self._go("fail")
        self._end_run()
        if self._restore_due:
            self._restore_controller()
        else:
            self._bind()

    def status(self) -> WorkerStatus:
        run = self.run
        if self._last_run_status is None and self.last_run is not None:
            self._last_run_status = LastRun.model_validate({k: v for k, v in self.last_run.items() if k != "events"})
        return WorkerStatus(
            state=self.state,
            tick=self.tick_count,
            valve_enabled=not self._valve_off,
            trip=None if self.trip is None else Trip(**self.trip.as_dict()),
            run=None
            if run is None
            else RunProgress(
                run_id=run.spec.run_id,
                first_tick=run.first_tick,
                rows=self.run_rows,
                profile_samples=int(run.reference.size),
                end_state=run.end,
                virtual_load=None if run.spec.profile.virtual_load is None else run.spec.profile.virtual_load.model,
            ),
            last_run=self._last_run_status,
            controller=self._settings,
            limits=self._monitor.limits,
            timing=Timing.model_validate(self.timing.summary()),
            io=self.io.status(),
            realtime=self.realtime,
            events=self.events[-20:],
        )
