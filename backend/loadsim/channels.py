"""The record channels: one name and unit per signal, shared by every record, export and stream."""

__all__ = ["CHANNELS", "UNITS", "SIGNALS", "column"]

#: Channel name -> unit, in record order. ``time_s`` is the tick times the period.
UNITS: dict[str, str] = {
    "time_s": "s",
    "force_ref_n": "N",  # force reference (or valve command in V for open-loop profiles)
    "force_n": "N",  # measured spring force, positive in compression of the test article
    "command_v": "V",  # valve command after saturation
    "spool_v": "V",  # measured spool position (LVDT)
    "load_position_mm": "mm",  # load piston position, 0 at mid-stroke
    "load_velocity_mm_s": "mm/s",
    "test_position_mm": "mm",  # measured (encoder) test-article position
    "test_velocity_est_mm_s": "mm/s",  # Kalman estimate of the test-article speed
    "pressure_a_mpa": "MPa",  # piston-side chamber
    "pressure_b_mpa": "MPa",  # rod-side chamber
    "test_setpoint_mm": "mm",  # test-article set-point from the profile
}
CHANNELS: tuple[str, ...] = tuple(UNITS)
#: The stored columns: every channel but time, which follows from the tick.
SIGNALS: tuple[str, ...] = CHANNELS[1:]


def column(name: str) -> int:
    """Column of a signal in a record's sample array."""
    return SIGNALS.index(name)
