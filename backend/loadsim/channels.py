"""The record-channel registry: one name, unit and description per signal, shared by every record,
journal, ring, stored chunk, export and stream.

A feature that records a new signal adds a row to :data:`REGISTRY` (at the end, so the columns
of what is already recorded keep their places); each run stores the channel names it was
recorded with, so runs stored before a channel existed keep reading.

The ``*_true_*`` channels are the simulated plant's own values at the instant of the readings
beside them, so that estimators and metrics can be judged against the truth. A real bench has
no truth: its records carry the columns as NaN (a record file without them reads the same).
"""

from dataclasses import dataclass

__all__ = ["CHANNELS", "REGISTRY", "SIGNALS", "UNITS", "Channel", "column"]


@dataclass(frozen=True)
class Channel:
    name: str
    unit: str
    description: str


#: Every channel, in record order. ``time_s`` is the tick times the period.
REGISTRY: tuple[Channel, ...] = (
    Channel("time_s", "s", "run time: the tick times the period"),
    Channel("force_ref_n", "N", "force reference (the valve command in V for open-loop profiles)"),
    Channel("force_n", "N", "measured spring force, positive in compression of the test article"),
    Channel("command_v", "V", "valve command after saturation"),
    Channel("spool_v", "V", "measured spool position (LVDT)"),
    Channel("load_position_mm", "mm", "load piston position, 0 at mid-stroke"),
    Channel("load_velocity_mm_s", "mm/s", "load piston speed"),
    Channel("test_position_mm", "mm", "measured (encoder) test-article position"),
    Channel("test_velocity_est_mm_s", "mm/s", "Kalman estimate of the test-article speed"),
    Channel("pressure_a_mpa", "MPa", "piston-side chamber pressure"),
    Channel("pressure_b_mpa", "MPa", "rod-side chamber pressure"),
    Channel("test_setpoint_mm", "mm", "test-article set-point from the profile"),
    Channel("virtual_load_n", "N", "the virtual load's force, included in force_ref_n (0 without a load)"),
    Channel("force_true_n", "N", "the simulated plant's noise-free spring force (NaN from a real bench)"),
    Channel("test_position_true_mm", "mm", "the simulated test article's position, unquantised (NaN from a real bench)"),
    Channel("test_velocity_true_mm_s", "mm/s", "the simulated test article's speed (NaN from a real bench)"),
    Channel("drive_n", "N", "the reference the loop follows: force_ref_n plus a compensator's correction (equal without one)"),
    Channel(
        "virtual_load_input",
        "-",
        "the input of a virtual load evaluated outside the compiled step, per tick, in the load's unit: an FMU's force "
        "in N, a stream's received value (its force in N, or the flight condition in the unit of its table); 0 otherwise",
    ),
)
#: Channel name -> unit, in record order.
UNITS: dict[str, str] = {c.name: c.unit for c in REGISTRY}
CHANNELS: tuple[str, ...] = tuple(UNITS)
#: The stored columns: every channel but time, which follows from the tick.
SIGNALS: tuple[str, ...] = CHANNELS[1:]


def column(name: str) -> int:
    """Column of a signal in a record's sample array."""
    return SIGNALS.index(name)
