"""The controlled unload, compiled: the force reference's ramp to zero and when the unload is
complete, shared by the worker's tick (:mod:`loadsim.runtime.tick`) and prediction
(:func:`loadsim.analysis.predict.run_loop`).

The reference ramps from the one last applied at a bounded rate. A standard unload completes
once |force| stays below :data:`UNLOADED_FORCE_N` for :data:`UNLOADED_HOLD_S` after the ramp (or
:data:`UNLOAD_GRACE_S` after it); the valve is then nulled, and the piston locked. A virtual-load
run's unload *follows* the test article instead: past the ramp the force loop (the disturbance
feedforward, which cancels the article's velocity, included) goes on holding zero force while
something else moves the article, until the article has stopped (its mean speed below the stop
speed over the hold time) or the maximum time has passed.
"""

from __future__ import annotations

import math

from loadsim.compiled import njit

__all__ = ["UNLOADED_FORCE_N", "UNLOADED_HOLD_S", "UNLOAD_GRACE_S", "ENDS", "ramp", "standard", "follow"]

#: A standard unload is complete once the reference is at zero and |force| stays below this ...
UNLOADED_FORCE_N = 300.0
#: ... for this long, or when this much time beyond the ramp has passed.
UNLOADED_HOLD_S = 0.05
UNLOAD_GRACE_S = 2.0

#: How an unload ended (0: not yet).
ENDS = {"article_stopped": 1, "timeout": 2, "force_released": 3}
_STOPPED, _TIMEOUT, _RELEASED = ENDS["article_stopped"], ENDS["timeout"], ENDS["force_released"]


@njit(cache=True, inline="always")
def ramp(from_n, known_from_n, rate_n_per_s, elapsed_s):
    """The reference ``elapsed_s`` into the ramp from ``from_n``, and its part whose rate is known
    (``known_from_n`` at the start, a load-aware load's) with that rate: the known part ramps with
    the rest, so the reference filter has no step to differentiate."""
    left = max(abs(from_n) - rate_n_per_s * elapsed_s, 0.0)
    known_n = 0.0
    known_rate_n_s = 0.0
    if known_from_n != 0.0 and from_n != 0.0:
        known_n = known_from_n * left / abs(from_n)
        known_rate_n_s = -known_from_n * rate_n_per_s / abs(from_n) if left > 0.0 else 0.0
    return math.copysign(left, from_n), known_n, known_rate_n_s


@njit(cache=True, inline="always")
def standard(elapsed_s, quiet_s, force_n, ramp_s, open_loop, period_s):
    """One period of a standard unload (``elapsed_s`` and ``quiet_s`` before it, ``force_n`` the
    measured force): the new times and the end (0: not yet); an open-loop run's is quiet at once."""
    elapsed_s += period_s
    quiet = abs(force_n) < UNLOADED_FORCE_N or open_loop
    quiet_s = quiet_s + period_s if quiet and elapsed_s >= ramp_s else 0.0
    end = 0
    if quiet_s >= UNLOADED_HOLD_S:
        end = _RELEASED
    elif elapsed_s > ramp_s + UNLOAD_GRACE_S:
        end = _TIMEOUT
    return elapsed_s, quiet_s, end


@njit(cache=True, inline="always")
def follow(elapsed_s, quiet_s, anchor_mm, position_mm, ramp_s, stop_mm_s, hold_s, max_s, period_s):
    """One period of a following unload (``position_mm`` the article's measured position): the new
    times, where the article was when it last moved, and the end (0: not yet). The article has
    stopped once it stays within ``stop_mm_s * hold_s`` of one place for ``hold_s`` (its mean speed
    below ``stop_mm_s``: the speed estimate's noise alone reaches some 1.5 mm/s on the shipped
    sensors); past the ramp by ``max_s`` the unload ends anyway."""
    elapsed_s += period_s
    if elapsed_s < ramp_s:
        return elapsed_s, 0.0, position_mm, 0
    if abs(position_mm - anchor_mm) <= stop_mm_s * hold_s:
        quiet_s += period_s
    else:
        anchor_mm = position_mm
        quiet_s = 0.0
    end = 0
    if quiet_s >= hold_s:
        end = _STOPPED
    elif elapsed_s - ramp_s >= max_s:
        end = _TIMEOUT
    return elapsed_s, quiet_s, anchor_mm, end
