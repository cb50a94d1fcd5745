"""Interlocks checked every tick, each with its configured action.

A check that holds for its set time raises an event; ``warn`` events are recorded once per
episode, ``unload`` and ``valve_off`` events trip the bench. Run limits may only tighten
the bench's (see :func:`tightened`).

The per-tick check is compiled (:func:`check`): it works over a small state array (counters
per interlock, the previous reading) and an :class:`InterlockParams` tuple built once from
the limits, and returns a bit mask of the interlocks that fired (0: nothing), one bit per
cause in :data:`CAUSES` order. Only when something fires does Python build the
:class:`InterlockEvent` (message, values) from the mask (:meth:`InterlockMonitor.events`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from pydantic import ValidationError

from loadsim.compiled import njit
from loadsim.errors import describe_validation_error
from loadsim.physics import sensors as s
from loadsim.physics.bench import BenchConfig, Interlocks

__all__ = [
    "CAUSES",
    "InterlockEvent",
    "InterlockMonitor",
    "InterlockParams",
    "LimitError",
    "RUN_LIMIT_KEYS",
    "check",
    "interlock_params",
    "new_state",
    "tightened",
]

#: Interlock values a run may tighten (lower); times and counts included.
RUN_LIMIT_KEYS = (
    "force_limit_n",
    "soft_stroke_mm",
    "pressure_margin_mpa",
    "saturation_time_s",
    "tracking_error_n",
    "tracking_time_s",
)


class LimitError(ValueError):
    """A run limit looser than the bench's."""


def tightened(limits: Interlocks, run_limits: dict[str, float]) -> Interlocks:
    """The bench's interlocks with a run's limits applied; looser ones are refused."""
    for key, value in run_limits.items():
        if key not in RUN_LIMIT_KEYS:
            raise LimitError(f"limits.{key}: not a run limit (allowed: {', '.join(RUN_LIMIT_KEYS)})")
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise LimitError(f"limits.{key}: must be a non-negative number")
        bench_value = getattr(limits, key)
        if value > bench_value:
            raise LimitError(f"limits.{key}: {value:g} is looser than the bench's {bench_value:g}; run limits only tighten")
    try:
        return Interlocks.model_validate({**limits.model_dump(), **run_limits})
    except ValidationError as exc:
        raise LimitError(describe_validation_error(exc, "limits.")) from None


@dataclass(frozen=True)
class InterlockEvent:
    """One interlock that fired: what, what it does, when, and the values that made it fire."""

    cause: str
    action: str
    tick: int
    message: str
    values: dict = field(default_factory=dict)

    @property
    def trips(self) -> bool:
        return self.action != "warn"

    def as_dict(self) -> dict:
        return {"cause": self.cause, "action": self.action, "tick": self.tick, "message": self.message, "values": self.values}


#: Every interlock, in the order it is checked (and its events listed); bit ``i`` of a mask is ``CAUSES[i]``.
CAUSES = (
    "inputs",
    "io_lost",
    "sensor_invalid",
    "sensor_range",
    "sensor_stuck",
    "force_limit",
    "stroke_limit",
    "pressure_limit",
    "valve_saturated",
    "tracking_error",
    "lost_supervisor",
    "late_ticks",
)
(
    INPUTS,
    IO_LOST,
    SENSOR_INVALID,
    SENSOR_RANGE,
    SENSOR_STUCK,
    FORCE_LIMIT,
    STROKE_LIMIT,
    PRESSURE_LIMIT,
    SATURATED,
    TRACKING,
    SUPERVISOR,
    LATE,
) = (1 << i for i in range(len(CAUSES)))
#: The ``Interlocks`` field holding each cause's action.
_ACTION_KEYS = (
    "inputs_action",
    "sensor_action",
    "sensor_action",
    "sensor_action",
    "sensor_action",
    "force_action",
    "stroke_action",
    "pressure_action",
    "saturation_action",
    "tracking_action",
    "heartbeat_action",
    "late_action",
)

# Layout of the monitor's state array.
SATURATED_TICKS = 0
TRACKING_TICKS = 1
LATE_TICKS = 2
WARNED = 3  # mask of the warn-only causes reported in the current episode
UNCHANGED = 4  # READINGS counters: ticks each input has read the same value
PREVIOUS = UNCHANGED + s.READINGS  # READINGS values: the previous reading
VALUES = PREVIOUS + s.READINGS  # 3 values per cause: what made it fire (see InterlockMonitor.events)
_SLOTS = 3
STATE_SIZE = VALUES + _SLOTS * len(CAUSES)


class InterlockParams(NamedTuple):
    """The limits in the form the compiled check reads; build it with :func:`interlock_params`."""

    force_range_n: float
    pressure_range_mpa: float
    stuck_ticks: int  # 0: stuck detection off
    stuck_force: bool  # inputs with noise: only those can be told stuck by not changing
    stuck_pressure_a: bool
    stuck_pressure_b: bool
    force_limit_n: float
    soft_stroke_mm: float
    max_pressure_mpa: float
    max_command_v: float
    saturation_ticks: int
    tracking_error_n: float
    tracking_ticks: int
    heartbeat_timeout_s: float
    late_ticks: int
    warn_mask: int  # causes whose action is warn


def interlock_params(bench: BenchConfig, limits: Interlocks) -> InterlockParams:
    """The compiled check's parameters for ``limits`` on ``bench``: its times (s) as counts of ticks of its period."""
    period_s = bench.controller.period_s
    sen = bench.sensors
    warn_mask = sum(1 << i for i, key in enumerate(_ACTION_KEYS) if getattr(limits, key) == "warn")
    return InterlockParams(
        force_range_n=sen.force_range_n,
        pressure_range_mpa=sen.pressure_range_mpa,
        stuck_ticks=round(limits.sensor_stuck_s / period_s),
        stuck_force=sen.force_noise_std_n > 0,
        stuck_pressure_a=sen.pressure_noise_std_mpa > 0,
        stuck_pressure_b=sen.pressure_noise_std_mpa > 0,
        force_limit_n=limits.force_limit_n,
        soft_stroke_mm=limits.soft_stroke_mm,
        max_pressure_mpa=bench.supply.pressure_mpa + limits.pressure_margin_mpa,
        max_command_v=bench.valve.max_command_v,
        saturation_ticks=bench.ticks_in(limits.saturation_time_s),
        tracking_error_n=limits.tracking_error_n,
        tracking_ticks=bench.ticks_in(limits.tracking_time_s),
        heartbeat_timeout_s=limits.heartbeat_timeout_s,
        late_ticks=bench.ticks_in(limits.late_time_s),
        warn_mask=warn_mask,
    )


def new_state() -> np.ndarray:
    """The state of a monitor that has seen no tick yet."""
    state = np.zeros(STATE_SIZE)
    state[PREVIOUS : PREVIOUS + s.READINGS] = np.nan
    return state


@njit(cache=True, inline="always")
def _stuck(st, reading, i, limit_ticks):
    """Count one more unchanged tick of input ``i`` (or restart); True once it is stuck."""
    st[UNCHANGED + i] = st[UNCHANGED + i] + 1.0 if reading[i] == st[PREVIOUS + i] else 0.0
    return st[UNCHANGED + i] >= limit_ticks


@njit(cache=True)
def check(st, p, reading, command_v, force_ref_n, controlled, inputs_ok, late, heartbeat_age_s, io_lost):
    """One tick's checks: the mask of causes to report now (0: nothing).

    ``force_ref_n`` counts only when ``controlled`` (a force loop is closed);
    ``heartbeat_age_s`` is NaN when no supervisor is expected. Tripping causes are reported
    on every tick they hold; a warn-only cause once per episode. What made each cause fire
    is left in the state's ``VALUES`` slots.
    """
    v = st[VALUES:]
    found = 0
    force = reading[s.FORCE]
    pressure_a = reading[s.PRESSURE_A]
    pressure_b = reading[s.PRESSURE_B]
    if not inputs_ok:
        found |= INPUTS
    if io_lost:
        found |= IO_LOST
    invalid = False
    for i in range(s.READINGS):
        invalid = invalid or math.isnan(reading[i])
    if invalid:
        found |= SENSOR_INVALID
    elif abs(force) >= p.force_range_n:
        found |= SENSOR_RANGE
        v[3 * _SLOTS] = 0.0
        v[3 * _SLOTS + 1] = force
    elif not (-1.0 < pressure_a < p.pressure_range_mpa and -1.0 < pressure_b < p.pressure_range_mpa):
        found |= SENSOR_RANGE
        v[3 * _SLOTS] = 1.0
        v[3 * _SLOTS + 1] = pressure_a
        v[3 * _SLOTS + 2] = pressure_b
    if p.stuck_ticks:
        stuck = -1
        if p.stuck_force and _stuck(st, reading, s.FORCE, p.stuck_ticks):
            stuck = s.FORCE
        elif p.stuck_pressure_a and _stuck(st, reading, s.PRESSURE_A, p.stuck_ticks):
            stuck = s.PRESSURE_A
        elif p.stuck_pressure_b and _stuck(st, reading, s.PRESSURE_B, p.stuck_ticks):
            stuck = s.PRESSURE_B
        if stuck >= 0:
            found |= SENSOR_STUCK
            v[4 * _SLOTS] = stuck
            v[4 * _SLOTS + 1] = reading[stuck]
        st[PREVIOUS : PREVIOUS + s.READINGS] = reading[: s.READINGS]
    if abs(force) > p.force_limit_n:
        found |= FORCE_LIMIT
        v[5 * _SLOTS] = force
    if abs(reading[s.LOAD_POSITION]) > p.soft_stroke_mm:
        found |= STROKE_LIMIT
        v[6 * _SLOTS] = reading[s.LOAD_POSITION]
    high = pressure_b if pressure_b > pressure_a else pressure_a  # as Python's max, NaN included
    if high > p.max_pressure_mpa:
        found |= PRESSURE_LIMIT
        v[7 * _SLOTS] = high
    st[SATURATED_TICKS] = st[SATURATED_TICKS] + 1.0 if abs(command_v) >= p.max_command_v else 0.0
    if st[SATURATED_TICKS] >= p.saturation_ticks:
        found |= SATURATED
        v[8 * _SLOTS] = command_v
    error = force_ref_n - force if controlled else 0.0
    st[TRACKING_TICKS] = st[TRACKING_TICKS] + 1.0 if abs(error) > p.tracking_error_n else 0.0
    if st[TRACKING_TICKS] >= p.tracking_ticks:
        found |= TRACKING
        v[9 * _SLOTS] = error
    if heartbeat_age_s > p.heartbeat_timeout_s:
        found |= SUPERVISOR
        v[10 * _SLOTS] = heartbeat_age_s
    st[LATE_TICKS] = st[LATE_TICKS] + 1.0 if late else 0.0
    if st[LATE_TICKS] >= p.late_ticks:
        found |= LATE
    warns = found & p.warn_mask
    fresh = (found & ~p.warn_mask) | (warns & ~np.int64(st[WARNED]))
    st[WARNED] = warns
    return fresh


class InterlockMonitor:
    """Per-tick interlock checks over the readings, command and reference of one bench."""

    def __init__(self, bench: BenchConfig, limits: Interlocks | None = None):
        self.limits = limits or bench.interlocks
        self.params = interlock_params(bench, self.limits)
        self.state = new_state()
        self._actions = tuple(getattr(self.limits, key) for key in _ACTION_KEYS)

    def check(
        self,
        tick: int,
        reading: np.ndarray,
        command_v: float,
        force_ref_n: float | None,
        inputs_ok: bool = True,
        late: bool = False,
        heartbeat_age_s: float | None = None,
        io_lost: bool = False,
    ) -> list[InterlockEvent]:
        """Events raised at this tick; ``force_ref_n`` is None while the force is not controlled."""
        fired = check(
            self.state,
            self.params,
            np.asarray(reading, dtype=np.float64),
            float(command_v),
            0.0 if force_ref_n is None else float(force_ref_n),
            force_ref_n is not None,
            bool(inputs_ok),
            bool(late),
            math.nan if heartbeat_age_s is None else float(heartbeat_age_s),
            bool(io_lost),
        )
        return self.events(fired, tick)

    def events(self, fired: int, tick: int) -> list[InterlockEvent]:
        """The events of a mask :func:`check` returned, with their messages and values."""
        found = []
        v = self.state[VALUES:]
        lim = self.limits
        for i, cause in enumerate(CAUSES):
            if not fired >> i & 1:
                continue
            a, b, c = (float(x) for x in v[_SLOTS * i : _SLOTS * i + _SLOTS])
            message, values = _describe(i, lim, self.params, a, b, c)
            found.append(InterlockEvent(cause, self._actions[i], tick, message, values))
        return found


def _describe(i: int, lim: Interlocks, p: InterlockParams, a: float, b: float, c: float) -> tuple[str, dict]:
    """Message and values of cause ``CAUSES[i]`` from its three value slots."""
    bit = 1 << i
    if bit == INPUTS:
        return "emergency-stop chain open", {}
    if bit == IO_LOST:
        return "I/O target not answering", {}
    if bit == SENSOR_INVALID:
        return "a sensor reads NaN", {}
    if bit == SENSOR_RANGE:
        if a == 0.0:
            return "force transducer at the end of its range", {"force_n": b}
        return "pressure transducer out of range", {"pressure_a_mpa": b, "pressure_b_mpa": c}
    if bit == SENSOR_STUCK:
        return "an analog input stopped changing", {"channel": a, "value": b}
    if bit == FORCE_LIMIT:
        return f"|force| above {lim.force_limit_n:g} N", {"force_n": a}
    if bit == STROKE_LIMIT:
        return f"piston beyond ±{lim.soft_stroke_mm:g} mm", {"load_position_mm": a}
    if bit == PRESSURE_LIMIT:
        return f"chamber above {p.max_pressure_mpa:g} MPa", {"pressure_mpa": a}
    if bit == SATURATED:
        return f"valve saturated for {lim.saturation_time_s:g} s", {"command_v": a}
    if bit == TRACKING:
        return f"|error| above {lim.tracking_error_n:g} N for {lim.tracking_time_s:g} s", {"error_n": a}
    if bit == SUPERVISOR:
        return f"no heartbeat for {a:.2f} s", {"heartbeat_age_s": a}
    return f"{p.late_ticks} consecutive late ticks ({lim.late_time_s:g} s)", {}
