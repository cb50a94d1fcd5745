"""The worker's status: what it answers to ``status`` on its command channel, as one typed model.

The worker builds a :class:`WorkerStatus`, the channel carries its JSON, and the server
validates it once on receipt; every reader then uses attributes. A worker that is gone is
:meth:`WorkerStatus.offline`.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from loadsim.physics.bench import ControllerDefaults, InterlockAction, Interlocks
from loadsim.runtime.states import BenchState, RunEnd

__all__ = ["Trip", "RunProgress", "Percentiles", "Timing", "LastRun", "WorkerStatus"]

_CONTRACT = ConfigDict(extra="forbid", frozen=True)


class Trip(BaseModel):
    """An interlock that tripped (or a worker error): the first cause latches until a reset."""

    model_config = _CONTRACT
    cause: str = Field(description="force_limit, stroke_limit, sensor_invalid, lost_supervisor, worker_error, ...")
    action: InterlockAction = Field(description="what it did: unload (controlled ramp to zero) or valve_off (at once)")
    tick: int = Field(description="the worker's tick (since it started) at which it fired")
    message: str
    values: dict[str, float] = Field(default_factory=dict, description="the readings that made it fire, units in the keys")


class RunProgress(BaseModel):
    """The run the worker is running (or unloading after)."""

    model_config = _CONTRACT
    run_id: str
    first_tick: int = Field(description="the worker tick of the run's first row (its row k is worker tick first_tick + k)")
    rows: int = Field(description="samples recorded so far, the unload's included")
    profile_samples: int = Field(description="samples of the profile, one per control period")
    end_state: RunEnd | None = Field(description="how it ends, once decided (the unload may still be running)")
    virtual_load: str | None = Field(
        None, description="the model of the run's virtual load (its profile's virtual_load.model); null without one"
    )


class Percentiles(BaseModel):
    """Percentiles of a per-tick quantity, in microseconds."""

    model_config = _CONTRACT
    p50: float
    p99: float
    max: float | None = None


class Timing(BaseModel):
    """The loop's timing since the current (or last) run started (percentiles within 0.5 %, maxima exact)."""

    model_config = _CONTRACT
    ticks: int
    late_ticks: int = Field(description="ticks woken later than the late-tick bound")
    period_jitter_us: Percentiles | None = Field(description="|measured period - nominal period| (us); null before the first tick")
    tick_cost_us: Percentiles | None = Field(description="time to compute one tick (us); null before the first tick")
    breakdown_us: dict[str, Percentiles | None] | None = Field(
        None,
        description="kernel: the tick's compiled part; between: the worker's Python between ticks; flush: journal flushes (us)",
    )


class LastRun(BaseModel):
    """How the worker's previous run ended (its journal trailer, without the events)."""

    model_config = _CONTRACT
    run_id: str
    end_state: RunEnd
    cause: Trip | None = Field(description="what ended it, for a tripped or failed run")
    first_tick: int = Field(description="the worker tick of the run's first row")
    rows: int
    profile_samples: int
    duration_s: float = Field(description="recorded duration, the unload included")
    timing: Timing
    io: dict[str, Any] = Field(description="the bench I/O's counters (e.g. frames sent, lost)")
    realtime: dict[str, str] = Field(description="real-time privileges asked for, and whether each was granted")
    virtual_load: dict[str, Any] | None = Field(
        None, description="a virtual load evaluated outside the compiled step: what it was (an FMU's hash) and a stream's statistics"
    )
    compensator: dict[str, Any] | None = Field(
        None, description="the compensator that ran (method: none, apc, pvc or drive), its settings and its final state"
    )


class WorkerStatus(BaseModel):
    """The worker's answer to ``status``: bench state, valve, trip, run, settings in force, timing."""

    model_config = _CONTRACT
    state: BenchState = Field(description="offline, idle, armed, running, unloading or tripped")
    tick: int = Field(0, description="ticks since the worker started")
    valve_enabled: bool = False
    trip: Trip | None = Field(None, description="the latched trip, until a reset")
    run: RunProgress | None = None
    last_run: LastRun | None = None
    controller: ControllerDefaults | None = Field(None, description="the controller settings in force (gains in V/N, V s/N, V/(mm/s))")
    limits: Interlocks | None = Field(None, description="the interlock limits in force")
    timing: Timing | None = Field(None, description="period jitter and tick cost of the current (or last) run")
    io: dict[str, Any] = Field(default_factory=dict, description="the bench I/O's counters")
    realtime: dict[str, str] = Field(default_factory=dict, description="real-time privileges asked for, and whether each was granted")
    events: list[dict[str, Any]] = Field(
        default_factory=list, description="the newest events (state changes, interlocks, controller changes), each with its tick"
    )
    error: str | None = Field(None, description="why the status is offline, when the worker cannot be reached")

    @classmethod
    def offline(cls, error: str | None = None) -> WorkerStatus:
        """The status of a worker that is gone (or not yet there)."""
        return cls(state="offline", error=error)
