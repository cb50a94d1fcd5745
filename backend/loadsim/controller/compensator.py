"""The online compensators of the one control path in one float64 array: amplitude-phase
control (:mod:`loadsim.controller.amplitude_phase`) from index 0, peak-valley control
(:mod:`loadsim.controller.peak_valley`) after it. The two are exclusive (the bench's settings
refuse both on), so :func:`drive` chains them: one passes the target through untouched."""

from __future__ import annotations

import numpy as np

from loadsim.compiled import njit
from loadsim.controller import amplitude_phase as apc
from loadsim.controller import peak_valley as pvc
from loadsim.physics.bench import BenchConfig, ControllerDefaults

__all__ = ["new", "configure", "reset", "restart", "drive", "commanded_hz", "method", "settings_of", "final_state"]

commanded_hz = apc.commanded_hz


def new(bench: BenchConfig, settings: ControllerDefaults | None = None, open_loop: bool = False) -> np.ndarray:
    """The compensators configured for ``bench`` and its (or the given) controller settings, not yet run."""
    a = np.zeros(pvc.SIZE)
    reset(a)
    configure(a, bench, settings, open_loop)
    return a


def configure(a: np.ndarray, bench: BenchConfig, settings: ControllerDefaults | None = None, open_loop: bool = False) -> None:
    """Write both compensators' parameters into ``a`` in place; their state is kept."""
    apc.configure(a, bench, settings, open_loop)
    pvc.configure(a, settings or bench.controller, open_loop)


@njit(cache=True)
def reset(s):
    """Forget everything (a trip, an abort, a new run, the end of a run)."""
    apc.reset(s)
    pvc.reset(s)


@njit(cache=True)
def restart(s):
    """Forget what was learnt (a feedforward path switched)."""
    apc.restart(s)
    pvc.restart(s)


@njit(cache=True)
def drive(s, target_n, force_n, freq_hz, period_s):
    """(drive_n, held): the reference the loop follows (see either module's ``drive``)."""
    after_apc, apc_held = apc.drive(s, target_n, force_n, freq_hz, period_s)
    drive_n, pvc_held = pvc.drive(s, after_apc, force_n, freq_hz, period_s)
    return drive_n, apc_held or pvc_held


def method(settings: ControllerDefaults) -> str:
    """The online compensator these settings switch on: ``apc``, ``pvc`` or ``none`` (they are exclusive)."""
    if settings.amplitude_phase_control.enabled:
        return "apc"
    return "pvc" if settings.peak_valley_control.enabled else "none"


def settings_of(settings: ControllerDefaults, name: str) -> dict | None:
    """The settings section of compensator ``name`` (None for ``none`` and a stored ``drive``)."""
    section = {"apc": settings.amplitude_phase_control, "pvc": settings.peak_valley_control}.get(name)
    return None if section is None else section.model_dump(mode="json")


_STATUS = {apc.ADAPTING: "adapting", apc.CONVERGED: "converged", apc.HELD: "held"}


def final_state(a: np.ndarray, name: str) -> dict:
    """What compensator ``name`` holds in ``a`` now: APC's complex gain G (the drive's first harmonic
    over the target's) as gain and phase; PVC's amplitude and mean corrections and the last whole
    cycle's filtered peak and valley errors; with its status, held or not, and cycles. Empty for
    ``none`` and ``drive``."""
    if name == "apc":
        gain = complex(a[apc.GAIN], a[apc.GAIN + 1])
        status, cycles = a[apc.STATUS], a[apc.CYCLES]
        figures = {"gain": abs(gain), "phase_deg": float(np.degrees(np.angle(gain)))}
    elif name == "pvc":
        status, cycles = a[pvc.STATUS], a[pvc.CYCLES]
        peak_n, valley_n = pvc.peak_valley_errors_n(a)
        figures = {
            "amplitude_correction": float(a[pvc.AMP]),
            "mean_correction_n": float(a[pvc.SHIFT]),
            "peak_error_n": peak_n,
            "valley_error_n": valley_n,
        }
    else:
        return {}
    return {**figures, "status": _STATUS[float(status)], "held": bool(status == apc.HELD), "cycles": int(cycles)}
