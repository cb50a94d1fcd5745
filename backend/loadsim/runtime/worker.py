"""The real-time worker: owns one bench, runs the force loop, keeps the machine safe.

Each tick: ``read -> controller.step -> interlocks -> write``, then the tick's row goes to
the trace ring (every tick, run or not, under the worker's own tick number, so a live view
shows the bench before it is armed) and, during a run, to the run's journal. Commands (arm, disarm, start, stop, abort, set
controller, reset, status, heartbeat) are handled between ticks; a start from idle arms and starts
before the next tick, so a run on the simulated bench reproduces the offline prediction.
Every stop, abort, trip or lost supervisor ends in a controlled unload: the force ramps to
zero at a bounded rate, the test article holds where it is, then the valve is nulled and
disabled (at once, if the sensors cannot be trusted).
"""

from __future__ import annotations

import gc
import inspect
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from loadsim.analysis.predict import record_row
from loadsim.bench.base import BenchIO
from loadsim.channels import CHANNELS, SIGNALS
from loadsim.controller import step as control
from loadsim.controller.design import design_controller
from loadsim.errors import ConfigError, describe_validation_error
from loadsim.physics import sensors
from loadsim.physics.bench import BenchConfig
from loadsim.profiles import sample_profile
from loadsim.runtime.channel import WorkerInternalError
from loadsim.runtime.interlocks import InterlockEvent, InterlockMonitor, LimitError, tightened
from loadsim.runtime.journal import JournalWriter
from loadsim.runtime.runspec import RunSpec, controller_settings
from loadsim.runtime.states import BenchState, TransitionError, transition
from loadsim.runtime.status import LastRun, RunProgress, Timing, Trip, WorkerStatus
from loadsim.runtime.timing import TimingStats

__all__ = ["Worker", "CommandError", "UNLOADED_FORCE_N"]

log = logging.getLogger("loadsim.worker")

#: An unload is complete once the reference is at zero and |force| stays below this ...
UNLOADED_FORCE_N = 300.0
#: ... for this long, or when this much time beyond the ramp has passed.
UNLOADED_HOLD_S = 0.05
UNLOAD_GRACE_S = 2.0
#: Causes after which the sensors cannot be trusted to close a force loop.
_UNTRUSTED = {"sensor_invalid", "sensor_range", "sensor_stuck", "io_lost", "inputs"}


class CommandError(ValueError):
    """A command the worker refuses; the message says why."""


@dataclass
class _Run:
    """The run in progress: its samples, journal, and how far it got."""

    spec: RunSpec
    reference: np.ndarray
    setpoint_mm: np.ndarray
    open_loop: bool
    journal: JournalWriter
    first_tick: int  # the worker tick of the run's first row (its ring tick; the journal's is 0)
    index: int = 0  # next profile sample
    rows: int = 0  # rows recorded (profile and unload)
    end: str | None = None
    cause: dict | None = None
    events: list[dict] = field(default_factory=list)


class Worker:
    """The bench's owner. Drive it with :meth:`tick` (once per period) and :meth:`command`."""

    def __init__(self, bench: BenchConfig, io: BenchIO, journal_dir: Path, ring=None, supervised: bool = False):
        self.bench = bench
        self.io = io
        self.journal_dir = Path(journal_dir)
        self.journal_dir.mkdir(parents=True, exist_ok=True)
        self.ring = ring
        self.period_s = bench.controller.period_s
        self.state: BenchState = "offline"
        self.tick_count = 0
        self.run: _Run | None = None
        self.last_run: dict | None = None
        self.trip: InterlockEvent | None = None
        self.events: list[dict] = []
        self.timing = TimingStats(self.period_s)
        self.supervised = supervised
        self.heartbeat_ns = time.perf_counter_ns()
        self.realtime: dict[str, str] = {}
        self._settings = bench.controller
        self._params = design_controller(bench)
        self._cstate = control.new_state()
        self._monitor = InterlockMonitor(bench)
        self._row = np.empty(len(SIGNALS), dtype=np.float32)
        self._hold_force_n = 0.0
        self._hold_mm = 0.0
        self._unload: dict[str, float] | None = None
        self._valve_off = True
        self._reported: set[str] = set()  # interlock causes recorded in this episode
        self._warm_up()

    def _warm_up(self) -> None:
        """Load the compiled kernels now, not in the first tick of a run."""
        scratch = np.zeros(sensors.READINGS)
        control.step(control.new_state(), self._params, 0.0, 0.0, 0.0, 0.0)
        record_row(self._row, 0.0, 0.0, scratch, control.new_state(), 0.0)

    # --- commands -------------------------------------------------------------------

    def connect(self) -> None:
        """Take the bench: offline -> idle, valve off."""
        self.io.safe()
        self._go("connect")

    def command(self, name: str, args: dict[str, Any] | None = None) -> dict:
        """Handle one command; refusals raise CommandError with the reason. Any other exception
        is a bug: logged here with its traceback, it raises WorkerInternalError."""
        args = args or {}
        handler = getattr(self, f"_cmd_{name}", None)
        if handler is None:
            raise CommandError(f"unknown command {name!r}")
        try:
            inspect.signature(handler).bind(**args)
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

    def _go(self, event: str) -> None:
        old = self.state
        self.state = transition(self.state, event)
        self._event({"kind": "state", "from": old, "to": self.state, "event": event})

    def _event(self, event: dict) -> None:
        event = {"tick": self.tick_count, **event}
        if self.run is not None:
            event["run_tick"] = self.run.rows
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
        return self.supervised and age_s > self._monitor.limits.heartbeat_timeout_s and self.run is None and self._unload is None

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
        self._reported.clear()
        self._monitor = InterlockMonitor(self.bench, self._monitor.limits if self.run else self.bench.interlocks)
        self._valve_off = False
        self._go("arm")

    def _cmd_start(self, run: dict) -> dict:
        if self.state not in ("idle", "armed"):
            transition(self.state, "start")
        spec = RunSpec.model_validate(run)
        limits = tightened(self.bench.interlocks, spec.limits)
        settings = controller_settings(self.bench, spec.controller)
        samples = sample_profile(spec.profile, self.period_s)
        open_loop = spec.profile.mode == "open_loop"
        journal = JournalWriter(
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
            },
        )
        self.run = _Run(spec, np.array(samples.reference), np.array(samples.test_position_mm), open_loop, journal, self.tick_count)
        self._settings = settings
        self._params = design_controller(self.bench, open_loop, settings)
        if self.state == "idle":
            self._arm(0.0 if open_loop else float(samples.reference[0]), float(samples.test_position_mm[0]))
        self._monitor = InterlockMonitor(self.bench, limits)
        self._reported.clear()
        self.timing = TimingStats(self.period_s)
        self._go("start")
        gc.collect()
        gc.freeze()
        gc.disable()
        return {"state": self.state, "run_id": spec.run_id}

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
        if self._unload is None:
            self._begin_unload()
        self._go(event)
        return {"state": self.state}

    def _cmd_set_controller(self, controller: dict) -> dict:
        """New controller settings take effect through the blend: no bump in the command."""
        settings = controller_settings(self.bench, controller)
        open_loop = self.run.open_loop if self.run else False
        self._params = design_controller(self.bench, open_loop, settings)
        self._settings = settings
        self._event({"kind": "controller", "settings": controller})
        run = self.run
        return {
            "controller": settings.model_dump(mode="json"),
            "run_id": run.spec.run_id if run else None,
            "time_s": run.rows * self.period_s if run else None,
        }

    def _cmd_reset(self) -> dict:
        if self.state == "tripped" and (self._unload is not None or self.run is not None):
            raise CommandError("cannot reset while the trip's unload is still running")
        transition(self.state, "reset")
        self.trip = None
        self._reported.clear()
        self._go("reset")
        return {"state": self.state}

    # --- the tick ------------------------------------------------------------------

    def _begin_unload(self) -> None:
        """Ramp from the reference last applied; the test article holds where it is."""
        self._unload = {"from_n": self._hold_force_n, "elapsed_s": 0.0, "quiet_s": 0.0}

    def _targets(self) -> tuple[float, float, float]:
        """Reference, test-article set-point and its speed for this tick."""
        run = self.run
        if self.state == "running" and run is not None:
            k = run.index
            nxt = run.setpoint_mm[k + 1] if k + 1 < run.setpoint_mm.size else run.setpoint_mm[k]
            self._hold_mm = float(run.setpoint_mm[k])
            self._hold_force_n = float(run.reference[k])
            return float(run.reference[k]), float(run.setpoint_mm[k]), float((nxt - run.setpoint_mm[k]) / self.period_s)
        if self._unload is not None:
            rate = self._monitor.limits.unload_rate_n_per_s
            start = self._unload["from_n"]
            left = max(abs(start) - rate * self._unload["elapsed_s"], 0.0)
            self._hold_force_n = float(np.copysign(left, start))
            return self._hold_force_n, self._hold_mm, 0.0
        return self._hold_force_n, self._hold_mm, 0.0

    def tick(self, late: bool = False) -> None:
        """One control period: read, control, check, write, record."""
        reading = self.io.read()
        reference, setpoint_mm, speed_mm_s = self._targets()
        open_loop = self.run is not None and self.run.open_loop
        if open_loop and self._unload is not None:
            reference = 0.0  # an open-loop unload nulls the command
        controlling = not self._valve_off and self.state != "idle"
        command_v = 0.0
        if controlling:
            command_v = control.step(
                self._cstate, self._params, reference, reading[sensors.FORCE], reading[sensors.SPOOL], reading[sensors.TEST_POSITION]
            )
        heartbeat_age_s = (time.perf_counter_ns() - self.heartbeat_ns) / 1e9 if self.supervised else None
        io_lost = bool(getattr(self.io, "stale", False))
        force_ref = reference if controlling and not open_loop else None
        for event in self._monitor.check(self.tick_count, reading, command_v, force_ref, self.io.inputs_ok, late, heartbeat_age_s, io_lost):
            self._interlock(event)
        if self._valve_off or not np.isfinite(command_v):
            command_v = 0.0
        if self.state != "running":
            speed_mm_s = 0.0  # the test article holds where it is
        self.io.write(command_v, setpoint_mm, speed_mm_s, not self._valve_off)
        if self.run is not None or self.ring is not None:
            record_row(self._row, reference, command_v, reading, self._cstate, setpoint_mm)
        if self.ring is not None:
            self.ring.write(self.tick_count, self._row)
        if self.run is not None:
            self.run.journal.append(self.run.rows, self._row)
            self.run.rows += 1
            self.run.journal.flush_if_due(time.monotonic())
        self._advance(reading)
        self.tick_count += 1

    def _interlock(self, event: InterlockEvent) -> None:
        """Record an event once per episode; a trip latches its first cause and unloads, and
        any later event that distrusts the sensors turns the valve off at once."""
        if event.trips and event.cause in self._reported:
            return
        self._event({"kind": "interlock", **event.as_dict()})
        if not event.trips:
            return
        self._reported.add(event.cause)
        if self.trip is None:
            self.trip = event
        if self.run is not None and self.run.end in (None, "done", "stopped", "aborted") and self.run.cause is None:
            self.run.end = "tripped"
            self.run.cause = event.as_dict()
        if event.action == "valve_off" or event.cause in _UNTRUSTED or self.state in ("idle", "offline"):
            self._valve_off = True
            self.io.safe()
            self._unload = None
        elif self._unload is None and not self._valve_off:
            self._begin_unload()
        if self.state != "tripped":
            self._go("trip")

    def _advance(self, reading: np.ndarray) -> None:
        run = self.run
        if self.state == "running" and run is not None:
            run.index += 1
            if run.index >= run.reference.size:
                run.end = "done"
                self._begin_unload()
                self._go("finish")
        if self._unload is not None:
            u = self._unload
            u["elapsed_s"] += self.period_s
            ramp_s = abs(u["from_n"]) / self._monitor.limits.unload_rate_n_per_s
            quiet = abs(reading[sensors.FORCE]) < UNLOADED_FORCE_N or (run is not None and run.open_loop)
            u["quiet_s"] = u["quiet_s"] + self.period_s if quiet and u["elapsed_s"] >= ramp_s else 0.0
            if u["quiet_s"] >= UNLOADED_HOLD_S or u["elapsed_s"] > ramp_s + UNLOAD_GRACE_S:
                self._finish_unload()
        elif self._valve_off and run is not None and self.state == "tripped":
            self._end_run()

    def _finish_unload(self) -> None:
        self._unload = None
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
        gc.unfreeze()
        summary = {
            "run_id": run.spec.run_id,
            "first_tick": run.first_tick,
            "end_state": run.end or "failed",
            "cause": run.cause,
            "rows": run.rows,
            "profile_samples": int(run.reference.size),
            "duration_s": run.rows * self.period_s,
            "timing": self.timing.summary(),
            "io": self.io.status(),
            "realtime": self.realtime,
            "events": run.events[-100:],
        }
        run.journal.close(summary)
        self.last_run = summary
        self.run = None
        self._params = design_controller(self.bench, False, self._settings)

    def fail(self, reason: str) -> None:
        """A worker error: make the bench safe at once and end the run as failed."""
        self.trip = InterlockEvent("worker_error", "valve_off", self.tick_count, reason)
        self._valve_off = True
        self.io.safe()
        self._unload = None
        if self.run is not None and self.run.end is None:
            self.run.end = "failed"
            self.run.cause = self.trip.as_dict()
        if self.state != "offline":
            self._go("fail")
        self._end_run()

    def status(self) -> WorkerStatus:
        run = self.run
        last = self.last_run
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
                rows=run.rows,
                profile_samples=int(run.reference.size),
                end_state=run.end,
            ),
            last_run=None if last is None else LastRun.model_validate({k: v for k, v in last.items() if k != "events"}),
            controller=self._settings,
            limits=self._monitor.limits,
            timing=Timing.model_validate(self.timing.summary()),
            io=self.io.status(),
            realtime=self.realtime,
            events=self.events[-20:],
        )
