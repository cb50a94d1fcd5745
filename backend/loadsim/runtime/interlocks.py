"""Interlocks checked every tick, each with its configured action.

A check that holds for its set time raises an event; ``warn`` events are recorded once per
episode, ``unload`` and ``valve_off`` events trip the bench. Run limits may only tighten
the bench's (see :func:`tightened`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydantic import ValidationError

from loadsim.errors import describe_validation_error
from loadsim.physics import sensors as s
from loadsim.physics.bench import BenchConfig, Interlocks

__all__ = ["InterlockEvent", "InterlockMonitor", "RUN_LIMIT_KEYS", "tightened", "LimitError"]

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


class InterlockMonitor:
    """Per-tick interlock checks over the readings, command and reference of one bench."""

    def __init__(self, bench: BenchConfig, limits: Interlocks | None = None):
        self.limits = limits or bench.interlocks
        period_s = bench.controller.period_s
        lim = self.limits
        self._ticks = {
            "saturation": max(1, round(lim.saturation_time_s / period_s)),
            "tracking": max(1, round(lim.tracking_time_s / period_s)),
            "stuck": round(lim.sensor_stuck_s / period_s),
        }
        self._max_pressure_mpa = bench.supply.pressure_mpa + lim.pressure_margin_mpa
        self._max_command_v = bench.valve.max_command_v
        sen = bench.sensors
        self._force_range_n = sen.force_range_n
        self._pressure_range_mpa = sen.pressure_range_mpa
        # Only inputs that carry noise can be told stuck by not changing.
        self._noisy = [
            i
            for i, std in (
                (s.FORCE, sen.force_noise_std_n),
                (s.PRESSURE_A, sen.pressure_noise_std_mpa),
                (s.PRESSURE_B, sen.pressure_noise_std_mpa),
            )
            if std > 0
        ]
        self._counts = {"saturation": 0, "tracking": 0, "late": 0}
        self._unchanged = np.zeros(s.READINGS, dtype=np.int64)
        self._previous = np.full(s.READINGS, np.nan)
        self._warned: set[str] = set()

    def _event(self, cause: str, action: str, tick: int, message: str, **values) -> InterlockEvent:
        return InterlockEvent(cause, action, tick, message, {k: float(v) for k, v in values.items()})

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
        lim = self.limits
        found: list[InterlockEvent] = []
        force = reading[s.FORCE]
        if not inputs_ok:
            found.append(self._event("inputs", lim.inputs_action, tick, "emergency-stop chain open"))
        if io_lost:
            found.append(self._event("io_lost", lim.sensor_action, tick, "I/O target not answering"))
        if np.isnan(reading).any():
            found.append(self._event("sensor_invalid", lim.sensor_action, tick, "a sensor reads NaN"))
        elif abs(force) >= self._force_range_n:
            found.append(self._event("sensor_range", lim.sensor_action, tick, "force transducer at the end of its range", force_n=force))
        elif not (-1.0 < reading[s.PRESSURE_A] < self._pressure_range_mpa and -1.0 < reading[s.PRESSURE_B] < self._pressure_range_mpa):
            found.append(
                self._event(
                    "sensor_range",
                    lim.sensor_action,
                    tick,
                    "pressure transducer out of range",
                    pressure_a_mpa=reading[s.PRESSURE_A],
                    pressure_b_mpa=reading[s.PRESSURE_B],
                )
            )
        if self._ticks["stuck"]:
            for i in self._noisy:
                self._unchanged[i] = self._unchanged[i] + 1 if reading[i] == self._previous[i] else 0
                if self._unchanged[i] >= self._ticks["stuck"]:
                    found.append(
                        self._event(
                            "sensor_stuck", lim.sensor_action, tick, "an analog input stopped changing", channel=i, value=reading[i]
                        )
                    )
                    break
            self._previous[:] = reading
        if abs(force) > lim.force_limit_n:
            found.append(self._event("force_limit", lim.force_action, tick, f"|force| above {lim.force_limit_n:g} N", force_n=force))
        if abs(reading[s.LOAD_POSITION]) > lim.soft_stroke_mm:
            found.append(
                self._event(
                    "stroke_limit",
                    lim.stroke_action,
                    tick,
                    f"piston beyond ±{lim.soft_stroke_mm:g} mm",
                    load_position_mm=reading[s.LOAD_POSITION],
                )
            )
        high = max(reading[s.PRESSURE_A], reading[s.PRESSURE_B])
        if high > self._max_pressure_mpa:
            found.append(
                self._event("pressure_limit", lim.pressure_action, tick, f"chamber above {self._max_pressure_mpa:g} MPa", pressure_mpa=high)
            )
        self._counts["saturation"] = self._counts["saturation"] + 1 if abs(command_v) >= self._max_command_v else 0
        if self._counts["saturation"] >= self._ticks["saturation"]:
            found.append(
                self._event(
                    "valve_saturated", lim.saturation_action, tick, f"valve saturated for {lim.saturation_time_s:g} s", command_v=command_v
                )
            )
        error = 0.0 if force_ref_n is None else force_ref_n - force
        self._counts["tracking"] = self._counts["tracking"] + 1 if abs(error) > lim.tracking_error_n else 0
        if self._counts["tracking"] >= self._ticks["tracking"]:
            found.append(
                self._event(
                    "tracking_error",
                    lim.tracking_action,
                    tick,
                    f"|error| above {lim.tracking_error_n:g} N for {lim.tracking_time_s:g} s",
                    error_n=error,
                )
            )
        if heartbeat_age_s is not None and heartbeat_age_s > lim.heartbeat_timeout_s:
            found.append(
                self._event(
                    "lost_supervisor",
                    lim.heartbeat_action,
                    tick,
                    f"no heartbeat for {heartbeat_age_s:.2f} s",
                    heartbeat_age_s=heartbeat_age_s,
                )
            )
        self._counts["late"] = self._counts["late"] + 1 if late else 0
        if self._counts["late"] >= lim.late_ticks:
            found.append(self._event("late_ticks", lim.late_action, tick, f"{lim.late_ticks} consecutive late ticks"))
        fresh = []
        for event in found:
            if event.trips:
                fresh.append(event)
            elif event.cause not in self._warned:
                self._warned.add(event.cause)
                fresh.append(event)
        self._warned &= {e.cause for e in found}
        return fresh
