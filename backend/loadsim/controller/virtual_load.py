"""The virtual load models, compiled: one allocation-free ``force`` for every model kind.

A profile's :data:`~loadsim.profiles.virtual_load.VirtualLoad` is packed once (:func:`pack`)
into a parameter header, a table (a hinge table's axes and forces, flattened) and a state
(the start position and the backlash's spring end), so the tick passes three float64 arrays
whatever the model. Kind 0 is no load: :func:`force` returns 0.0 at once. A model that is
not compiled (an FMU: :data:`~loadsim.profiles.COMPILED_MODELS`) packs as kind EXTERNAL: the
caller evaluates it in Python between :func:`loadsim.controller.step.observe` and this, and
writes its force to the state's EXTERNAL_N, which :func:`force_and_rate` takes as the model's
force (then compensated and clamped like any other); a stream of a flight condition packs as
a HINGE_TABLE scheduled by that slot (SCHEDULE_INPUT) instead of by time. The motion and sign
conventions are those of :mod:`loadsim.profiles.virtual_load`.
"""

from __future__ import annotations

import numpy as np

from loadsim.compiled import njit
from loadsim.profiles import COMPILED_MODELS, HingeTable, SpringDamperMass, StreamLoad, VirtualLoad

__all__ = [
    "NONE",
    "SPRING_DAMPER_MASS",
    "HINGE_TABLE",
    "EXTERNAL",
    "EXTERNAL_N",
    "HEADER_SIZE",
    "STATE_SIZE",
    "no_load",
    "pack",
    "force_and_rate",
    "force",
    "evaluate",
    "on_motion",
]

# Model kinds.
NONE, SPRING_DAMPER_MASS, HINGE_TABLE, EXTERNAL = 0, 1, 2, 3
# Header layout.
KIND = 0
MAX_FORCE = 1
PRELOAD = 2
STIFFNESS = 3
DAMPING = 4  # a spring's damping, a table's rate term
MASS = 5
DEAD_BAND = 6
BACKLASH = 7
POSITIONS = 8  # a table's position points
ROWS = 9  # a table's schedule rows
LOAD_AWARE = 10  # 1.0: the reference feedforward takes the load's rate from the model
COMPENSATION = 11  # the bench inertia in kg the law cancels (0 for the load model alone)
SCHEDULE_INPUT = 12  # 1.0: a table scheduled by EXTERNAL_N (a streamed flight condition), not by time
HEADER_SIZE = 13
# State layout.
STARTED = 0
X_START = 1
SPRING_END = 2
EXTERNAL_N = 3  # an EXTERNAL model's force for this tick, written by its Python caller
STATE_SIZE = 4


def no_load() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (params, table, state) of no load: :func:`force` returns 0.0."""
    return np.zeros(HEADER_SIZE), np.zeros(1), np.zeros(STATE_SIZE)


def pack(load: VirtualLoad | None, compensated: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (params, table, state) arrays :func:`force` takes for ``load`` (a fresh state); with
    ``compensated`` false, the load model alone, without the law's inertia compensation."""
    params, table, state = no_load()
    if load is None:
        return params, table, state
    params[MAX_FORCE] = load.max_force_n
    params[LOAD_AWARE] = float(load.load_aware_ff)
    params[COMPENSATION] = load.inertia_compensation_kg if compensated else 0.0
    if isinstance(load, StreamLoad) and load.carries == "condition":
        params[KIND] = HINGE_TABLE
        params[SCHEDULE_INPUT] = 1.0
        params[LOAD_AWARE] = 0.0  # the condition's rate is not known
        params[DAMPING] = load.rate_n_s_per_mm
        params[POSITIONS] = len(load.position_mm)
        params[ROWS] = len(load.force_n)
        table = np.concatenate([load.position_mm, load.condition, np.ravel(load.force_n)]).astype(np.float64)
    elif load.model not in COMPILED_MODELS:
        params[KIND] = EXTERNAL
        params[LOAD_AWARE] = 0.0  # its rate is not known
    elif isinstance(load, SpringDamperMass):
        params[KIND] = SPRING_DAMPER_MASS
        params[PRELOAD] = load.preload_n
        params[STIFFNESS] = load.stiffness_n_per_mm
        params[DAMPING] = load.damping_n_s_per_mm
        params[MASS] = load.mass_kg
        params[DEAD_BAND] = load.dead_band_mm
        params[BACKLASH] = load.backlash_mm
    elif isinstance(load, HingeTable):
        params[KIND] = HINGE_TABLE
        params[DAMPING] = load.rate_n_s_per_mm
        params[POSITIONS] = len(load.position_mm)
        params[ROWS] = len(load.force_n)
        schedule_s = load.schedule_time_s or [0.0]
        table = np.concatenate([load.position_mm, schedule_s, np.ravel(load.force_n)]).astype(np.float64)
    else:
        raise TypeError(f"unknown virtual load {type(load).__name__}")
    return params, table, state


@njit(cache=True)
def _segment(axis, start, n, value):
    """(i, w): ``value`` lies at ``(1 - w) axis[start + i] + w axis[start + i + 1]``, clamped to the axis's ends."""
    if n < 2 or value <= axis[start]:
        return 0, 0.0
    if value >= axis[start + n - 1]:
        return n - 2, 1.0
    lo, hi = 0, n - 1  # axis[lo] < value < axis[hi]
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if axis[start + mid] <= value:
            lo = mid
        else:
            hi = mid
    return lo, (value - axis[start + lo]) / (axis[start + lo + 1] - axis[start + lo])


@njit(cache=True)
def _inside(axis, start, n, value):
    return n >= 2 and axis[start] < value < axis[start + n - 1]


@njit(cache=True)
def _table(params, table, x, t_s):
    """(force, dF/dx, dF/dt at fixed x): bilinear in x and the schedule, flat beyond the table's ends."""
    n = int(params[POSITIONS])
    rows = int(params[ROWS])
    i, w = _segment(table, 0, n, x)
    r, u = _segment(table, n, rows, t_s)
    base = n + rows + r * n
    width_mm = table[i + 1] - table[i]
    lower = (1.0 - w) * table[base + i] + w * table[base + i + 1]
    lower_slope = (table[base + i + 1] - table[base + i]) / width_mm
    if rows < 2:
        return lower, lower_slope if _inside(table, 0, n, x) else 0.0, 0.0
    upper = (1.0 - w) * table[base + n + i] + w * table[base + n + i + 1]
    upper_slope = (table[base + n + i + 1] - table[base + n + i]) / width_mm
    slope = (1.0 - u) * lower_slope + u * upper_slope if _inside(table, 0, n, x) else 0.0
    schedule_rate = (upper - lower) / (table[n + r + 1] - table[n + r]) if _inside(table, n, rows, t_s) else 0.0
    return (1.0 - u) * lower + u * upper, slope, schedule_rate


@njit(cache=True)
def force_and_rate(params, table, state, x_mm, v_mm_s, a_mm_s2, t_s):
    """(force N, known part N, its rate N/s): the load's force for the measured test-article
    position ``x_mm``, its speed and acceleration estimates and the run time ``t_s`` (the first
    call takes ``x_mm`` as the start); for a load-aware load the force again and its rate along
    the estimated motion (local slope times v, damping or rate term times a, a table's
    schedule rate; the mass's jerk left out; 0 while clamped), else 0.0 and 0.0: what
    :func:`loadsim.controller.step.command` takes as ``known_n`` and ``known_rate_n_s``."""
    kind = params[KIND]
    if kind == NONE:
        return 0.0, 0.0, 0.0
    if state[STARTED] == 0.0:
        state[X_START] = x_mm
        state[SPRING_END] = 0.0
        state[STARTED] = 1.0
    x = state[X_START] - x_mm  # toward the load actuator
    v = -v_mm_s
    a = -a_mm_s2
    if kind == EXTERNAL:
        f = state[EXTERNAL_N]
        rate = 0.0
    elif kind == SPRING_DAMPER_MASS:
        half_band = 0.5 * params[DEAD_BAND]
        engaged = True
        if x > half_band:
            x -= half_band
        elif x < -half_band:
            x += half_band
        else:
            x = 0.0
            engaged = half_band == 0.0  # inside a dead band the slope is 0
        half_play = 0.5 * params[BACKLASH]
        end = state[SPRING_END]
        if x - end > half_play:
            end = x - half_play
        elif x - end < -half_play:
            end = x + half_play
        else:
            engaged = engaged and half_play == 0.0  # within the play the spring's end holds
        state[SPRING_END] = end
        f = params[PRELOAD] + params[STIFFNESS] * end + params[DAMPING] * v + 1e-3 * params[MASS] * a
        rate = (params[STIFFNESS] * v if engaged else 0.0) + params[DAMPING] * a
    else:
        by_input = params[SCHEDULE_INPUT] != 0.0
        f, slope, schedule_rate = _table(params, table, x, state[EXTERNAL_N] if by_input else t_s)
        if by_input:
            schedule_rate = 0.0
        f += params[DAMPING] * v
        rate = slope * v + schedule_rate + params[DAMPING] * a
    f -= 1e-3 * params[COMPENSATION] * a  # the bench's residual inertia cancelled (its jerk left out of the rate)
    limit = params[MAX_FORCE]
    clamped = min(max(f, -limit), limit)
    if clamped != f:
        f, rate = clamped, 0.0
    if params[LOAD_AWARE] == 0.0:
        return f, 0.0, 0.0
    return f, f, rate


@njit(cache=True)
def force(params, table, state, x_mm, v_mm_s, a_mm_s2, t_s):
    """The load's force alone (:func:`force_and_rate`)."""
    return force_and_rate(params, table, state, x_mm, v_mm_s, a_mm_s2, t_s)[0]


@njit(cache=True)
def evaluate(params, table, x_mm, v_mm_s, a_mm_s2, t_s):
    """:func:`force` over a whole motion (fresh state, the first sample the start)."""
    state = np.zeros(STATE_SIZE)
    out = np.empty(x_mm.shape[0])
    for k in range(x_mm.shape[0]):
        out[k] = force(params, table, state, x_mm[k], v_mm_s[k], a_mm_s2[k], t_s[k])
    return out


def on_motion(load: VirtualLoad, position_mm: np.ndarray, period_s: float, speed_mm_s: np.ndarray | None = None) -> np.ndarray:
    """The load's force in N along a sampled test-article motion (its speed, unless given, and
    its acceleration by central differences), from run time 0: the load model evaluated on a
    planned or recorded motion (without the law's inertia compensation, which cancels the
    bench's, not the load's)."""
    position_mm = np.ascontiguousarray(position_mm, dtype=np.float64)
    if speed_mm_s is None:
        speed_mm_s = np.gradient(position_mm, period_s)
    speed_mm_s = np.ascontiguousarray(speed_mm_s, dtype=np.float64)
    accel_mm_s2 = np.gradient(speed_mm_s, period_s)
    params, table, _ = pack(load, compensated=False)
    return evaluate(params, table, position_mm, speed_mm_s, accel_mm_s2, np.arange(position_mm.size) * period_s)
