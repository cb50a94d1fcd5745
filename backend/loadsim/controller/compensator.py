"""The online compensators of the one control path in one float64 array: amplitude-phase
control (:mod:`loadsim.controller.amplitude_phase`) from index 0, peak-valley control
(:mod:`loadsim.controller.peak_valley`) after it. The two are exclusive (the bench's settings
refuse both on), so :func:`drive` chains them: one passes the target through untouched."""

from __future__ import annotations

import numpy as np

from loadsim.compiled import njit
from loadsim.controller import amplitude_phase as apc
from loadsim.controller import peak_valley as pvc
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig, ControllerDefaults
from loadsim.profiles import ChirpSegment, Profile, SineSegment

__all__ = [
    "new",
    "configure",
    "reset",
    "restart",
    "drive",
    "report",
    "inapplicable",
    "refuse_inapplicable",
    "commanded_hz",
    "method",
    "settings_of",
    "final_state",
]

commanded_hz = apc.commanded_hz
_NAMES = {"amplitude_phase_control": "amplitude-phase control", "peak_valley_control": "peak-valley control"}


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


def report(a: np.ndarray) -> dict | None:
    """What the online compensator switched on did so far (amplitude-phase control: whether and
    at which cycle it held, and its gain; :func:`loadsim.controller.amplitude_phase.report`), None
    with amplitude-phase control off. Peak-valley control has none here: it forgets what it did
    once its cycles fade out (a run keeps :func:`final_state` from the end of its cycles)."""
    return {"method": "apc", **apc.report(a)} if a[apc.ON] > 0.0 else None


def inapplicable(profile: Profile, settings: ControllerDefaults) -> tuple[str, str] | None:
    """(``controller.<compensator>.enabled``, why) when an online compensator switched on in
    ``settings`` cannot apply to ``profile`` (it would pass the target through): an open-loop
    profile, one with a virtual load, or one without a sine or sweep segment (:func:`commanded_hz`
    is 0 throughout); None when it applies or none is on."""
    for key, name in _NAMES.items():
        if not getattr(settings, key).enabled:
            continue
        if profile.mode != "force":
            reason = "an open-loop profile has no force loop to compensate"
        elif profile.virtual_load is not None:
            reason = "a virtual load's reference depends on the motion and does not repeat"
        elif not any(isinstance(s, (SineSegment, ChirpSegment)) for s in profile.reference):
            reason = "the profile has no sine or sweep segment to follow"
        else:
            continue
        return f"controller.{key}.enabled", f"{name} cannot apply to “{profile.name}”: {reason}"
    return None


def refuse_inapplicable(profile: Profile, settings: ControllerDefaults) -> None:
    """ConfigError ``controller.<compensator>.enabled: why`` when an online compensator switched on
    in ``settings`` cannot apply to ``profile`` (:func:`inapplicable`)."""
    if (problem := inapplicable(profile, settings)) is not None:
        raise ConfigError(": ".join(problem))


def method(settings: ControllerDefaults) -> str:
    """The online compensator these settings switch on: ``apc``, ``pvc`` or ``none`` (they are exclusive)."""
    if settings.amplitude_phase_control.enabled:
        return "apc"
    return "pvc" if settings.peak_valley_control.enabled else "none"


def settings_of(settings: ControllerDefaults, name: str) -> dict | None:
    """The settings section of compensator ``name`` (None for ``none`` and a stored ``drive``)."""
    section = {"apc": settings.amplitude_phase_control, "pvc": settings.peak_valley_control}.get(name)
    return None if section is None else section.model_dump(mode="json")


_MODULES = {"apc": apc, "pvc": pvc}
_STATUS = {apc.ADAPTING: "adapting", apc.CONVERGED: "converged", apc.HELD: "held"}


def final_state(a: np.ndarray, name: str) -> dict:
    """What compensator ``name`` holds in ``a`` now: its report (APC's complex gain G, the drive's
    first harmonic over the target's, as gain and phase; PVC's amplitude and mean corrections and
    the last whole cycle's filtered peak and valley errors; each saying whether it held), with its
    status and cycles. Empty for ``none`` and ``drive``."""
    module = _MODULES.get(name)
    if module is None:
        return {}
    return {**module.report(a), "status": _STATUS[float(a[module.STATUS])], "cycles": int(a[module.CYCLES])}
