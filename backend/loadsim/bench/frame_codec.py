"""The compiled codec of the I/O target's UDP frames, and the calibration of their raw channels.

The layout is :mod:`loadsim.bench.frames`'s (48-byte sensor frame, 24-byte command frame,
little-endian). A frame's fields travel as a float64 array in the order of its table
(``SENSOR_FIELDS`` or ``COMMAND_FIELDS`` values, indices ``S_*`` and ``C_*``; the integers
are exact in float64). Datagrams live in preallocated ``np.uint8`` buffers (``recv_into``,
``send``), so decoding and encoding allocate nothing. Nothing here raises: each function
returns a code (``OK``, ``WRONG_SIZE``, ``WRONG_MAGIC``, or ``CANNOT_PACK`` plus the index of
the field that does not fit) that :func:`loadsim.bench.frames.frame_error` turns into a
FrameError.

:func:`calibration_array` packs a bench's :class:`~loadsim.physics.bench.Calibration` for
:func:`to_working` (raw fields to the reading vector, on the console) and :func:`to_raw` (the
reverse, on a target's emulator): the one implementation of the conversions its docstring
states.
"""

from __future__ import annotations

import sys

import numpy as np

from loadsim.compiled import njit
from loadsim.physics.bench import Calibration
from loadsim.physics.sensors import FORCE, LOAD_POSITION, PRESSURE_A, PRESSURE_B, SPOOL, TEST_POSITION

__all__ = [
    "SENSOR_FRAME_SIZE",
    "COMMAND_FRAME_SIZE",
    "SENSOR_FIELDS",
    "COMMAND_FIELDS",
    "OK",
    "WRONG_SIZE",
    "WRONG_MAGIC",
    "CANNOT_PACK",
    "calibration_array",
    "decode_sensor",
    "encode_sensor",
    "decode_command",
    "encode_command",
    "to_working",
    "to_raw",
    "SEQUENCE_MODULUS",
    "sequence_delta",
]

if sys.byteorder != "little":  # the frames are little-endian and decoded through native views
    raise ImportError("loadsim.bench.frame_codec needs a little-endian host (x86-64, ARM64)")

SENSOR_FRAME_SIZE = 48
COMMAND_FRAME_SIZE = 24
#: The magics as little-endian u32 words (b"LSS1", b"LSC1").
SENSOR_MAGIC_WORD = int.from_bytes(b"LSS1", "little")
COMMAND_MAGIC_WORD = int.from_bytes(b"LSC1", "little")

#: Sensor fields (SensorFrame's order).
S_SEQUENCE, S_TARGET_TIME_S, S_FORCE_V, S_SPOOL_V, S_PRESSURE_A_V, S_PRESSURE_B_V = 0, 1, 2, 3, 4, 5
S_LOAD_COUNTS, S_TEST_COUNTS, S_DIGITAL_INPUTS, S_LAST_COMMAND_SEQUENCE = 6, 7, 8, 9
SENSOR_FIELDS = 10
#: Command fields (CommandFrame's order).
C_SEQUENCE, C_VALVE_COMMAND_V, C_SETPOINT_MM, C_SETPOINT_SPEED_MM_S, C_ENABLES = 0, 1, 2, 3, 4
COMMAND_FIELDS = 5
SEQUENCE_MODULUS = 1 << 32

OK, WRONG_SIZE, WRONG_MAGIC = 0, 1, 2
#: ``CANNOT_PACK + i``: field ``i`` does not fit its type (an integer out of range or not
#: whole, a finite float beyond binary32).
CANNOT_PACK = 16

_U32_END = float(1 << 32)
_I32_MIN, _I32_END = -float(1 << 31), float(1 << 31)

# calibration_array's layout: gains and offsets, then the pressure tables' lengths and rows.
_FORCE_GAIN, _FORCE_OFFSET, _SPOOL_GAIN, _SPOOL_OFFSET, _PRESSURE_GAIN, _PA_OFFSET, _PB_OFFSET = 0, 1, 2, 3, 4, 5, 6
_LOAD_SIGN, _LOAD_MM, _LOAD_ZERO, _TEST_SIGN, _TEST_MM, _TEST_ZERO, _PA_ROWS, _PB_ROWS = 7, 8, 9, 10, 11, 12, 13, 14
_TABLES = 15


def calibration_array(cal: Calibration) -> np.ndarray:
    """``cal`` as the float64 array :func:`to_working` and :func:`to_raw` take."""
    tables = [cal.pressure_a_table or (), cal.pressure_b_table or ()]
    head = [
        cal.force_n_per_v,
        cal.force_offset_v,
        cal.spool_v_per_v,
        cal.spool_offset_v,
        cal.pressure_mpa_per_v,
        cal.pressure_a_offset_v,
        cal.pressure_b_offset_v,
        cal.load_encoder_sign,
        cal.load_encoder_mm_per_count,
        cal.load_encoder_zero_counts,
        cal.test_encoder_sign,
        cal.test_encoder_mm_per_count,
        cal.test_encoder_zero_counts,
        len(tables[0]),
        len(tables[1]),
    ]
    return np.array(head + [value for table in tables for row in table for value in row], dtype=np.float64)


# --- frames ---------------------------------------------------------------------------
@njit(cache=True)
def _u32(value):
    return 0.0 <= value < _U32_END and value == np.floor(value)


@njit(cache=True)
def _i32(value):
    return _I32_MIN <= value < _I32_END and value == np.floor(value)


@njit(cache=True)
def _f32(value):
    """``value`` fits binary32: not a finite number that rounds to infinity (as ``struct`` says)."""
    return not (np.isinf(np.float32(value)) and np.isfinite(value))


@njit(cache=True)
def decode_sensor(buf, nbytes, fields):
    """The sensor frame in the first ``nbytes`` of ``buf`` into ``fields``; a code."""
    if nbytes != SENSOR_FRAME_SIZE:
        return WRONG_SIZE
    frame = buf[:SENSOR_FRAME_SIZE]
    u32 = frame.view(np.uint32)
    if u32[0] != SENSOR_MAGIC_WORD:
        return WRONG_MAGIC
    f32 = frame.view(np.float32)
    i32 = frame.view(np.int32)
    fields[S_SEQUENCE] = u32[1]
    fields[S_TARGET_TIME_S] = frame.view(np.float64)[1]
    fields[S_FORCE_V] = f32[4]
    fields[S_SPOOL_V] = f32[5]
    fields[S_PRESSURE_A_V] = f32[6]
    fields[S_PRESSURE_B_V] = f32[7]
    fields[S_LOAD_COUNTS] = i32[8]
    fields[S_TEST_COUNTS] = i32[9]
    fields[S_DIGITAL_INPUTS] = u32[10]
    fields[S_LAST_COMMAND_SEQUENCE] = u32[11]
    return OK


@njit(cache=True)
def encode_sensor(fields, buf):
    """The sensor frame of ``fields`` into the first 48 bytes of ``buf``; a code (nothing
    written unless OK)."""
    for i in (S_SEQUENCE, S_DIGITAL_INPUTS, S_LAST_COMMAND_SEQUENCE):
        if not _u32(fields[i]):
            return CANNOT_PACK + i
    for i in (S_LOAD_COUNTS, S_TEST_COUNTS):
        if not _i32(fields[i]):
            return CANNOT_PACK + i
    for i in range(S_FORCE_V, S_PRESSURE_B_V + 1):
        if not _f32(fields[i]):
            return CANNOT_PACK + i
    frame = buf[:SENSOR_FRAME_SIZE]
    u32 = frame.view(np.uint32)
    f32 = frame.view(np.float32)
    i32 = frame.view(np.int32)
    u32[0] = SENSOR_MAGIC_WORD
    u32[1] = np.uint32(fields[S_SEQUENCE])
    frame.view(np.float64)[1] = fields[S_TARGET_TIME_S]
    f32[4] = fields[S_FORCE_V]
    f32[5] = fields[S_SPOOL_V]
    f32[6] = fields[S_PRESSURE_A_V]
    f32[7] = fields[S_PRESSURE_B_V]
    i32[8] = np.int32(fields[S_LOAD_COUNTS])
    i32[9] = np.int32(fields[S_TEST_COUNTS])
    u32[10] = np.uint32(fields[S_DIGITAL_INPUTS])
    u32[11] = np.uint32(fields[S_LAST_COMMAND_SEQUENCE])
    return OK


@njit(cache=True)
def decode_command(buf, nbytes, fields):
    """The command frame in the first ``nbytes`` of ``buf`` into ``fields``; a code."""
    if nbytes != COMMAND_FRAME_SIZE:
        return WRONG_SIZE
    frame = buf[:COMMAND_FRAME_SIZE]
    u32 = frame.view(np.uint32)
    if u32[0] != COMMAND_MAGIC_WORD:
        return WRONG_MAGIC
    f32 = frame.view(np.float32)
    fields[C_SEQUENCE] = u32[1]
    fields[C_VALVE_COMMAND_V] = f32[2]
    fields[C_SETPOINT_MM] = f32[3]
    fields[C_SETPOINT_SPEED_MM_S] = f32[4]
    fields[C_ENABLES] = u32[5]
    return OK


@njit(cache=True)
def encode_command(sequence, valve_command_v, setpoint_mm, setpoint_speed_mm_s, enables, buf):
    """The command frame of these fields into the first 24 bytes of ``buf``; a code (nothing
    written unless OK)."""
    if not _u32(sequence):
        return CANNOT_PACK + C_SEQUENCE
    if not _f32(valve_command_v):
        return CANNOT_PACK + C_VALVE_COMMAND_V
    if not _f32(setpoint_mm):
        return CANNOT_PACK + C_SETPOINT_MM
    if not _f32(setpoint_speed_mm_s):
        return CANNOT_PACK + C_SETPOINT_SPEED_MM_S
    if not _u32(enables):
        return CANNOT_PACK + C_ENABLES
    frame = buf[:COMMAND_FRAME_SIZE]
    u32 = frame.view(np.uint32)
    f32 = frame.view(np.float32)
    u32[0] = COMMAND_MAGIC_WORD
    u32[1] = np.uint32(sequence)
    f32[2] = valve_command_v
    f32[3] = setpoint_mm
    f32[4] = setpoint_speed_mm_s
    u32[5] = np.uint32(enables)
    return OK


@njit(cache=True)
def sequence_delta(newer, older):
    """``newer - older`` across the 2^32 wrap, in [-2^31, 2^31): 1 for the next frame."""
    return ((newer - older + (1 << 31)) % SEQUENCE_MODULUS) - (1 << 31)


# --- calibration ----------------------------------------------------------------------
@njit(cache=True)
def _interpolate(x, cal, start, rows, column):
    """Piecewise-linear through the ``rows`` [volts, MPa] pairs at ``cal[start:]``, from their
    ``column`` (0: volts, 1: MPa) to the other, extrapolated along the end segments."""
    other = 1 - column
    last = rows - 1
    i = 1
    while i < last and x > cal[start + 2 * i + column]:
        i += 1
    x0, y0 = cal[start + 2 * (i - 1) + column], cal[start + 2 * (i - 1) + other]
    x1, y1 = cal[start + 2 * i + column], cal[start + 2 * i + other]
    return y0 + (x - x0) * (y1 - y0) / (x1 - x0)


@njit(cache=True)
def _pressure(value, cal, channel, column):
    """Channel 0 (A) or 1 (B) from volts (column 0) or to volts (column 1)."""
    rows = int(cal[_PA_ROWS + channel])
    if rows:
        start = _TABLES + (2 * int(cal[_PA_ROWS]) if channel else 0)
        return _interpolate(value, cal, start, rows, column)
    offset = cal[_PA_OFFSET + channel]
    if column == 0:
        return cal[_PRESSURE_GAIN] * (value - offset)
    return value / cal[_PRESSURE_GAIN] + offset


@njit(cache=True)
def to_working(fields, cal, reading):
    """The sensor fields' volts and counts in working units into the reading vector (force,
    spool, pressures, positions; the load velocity is the caller's)."""
    reading[FORCE] = cal[_FORCE_GAIN] * (fields[S_FORCE_V] - cal[_FORCE_OFFSET])
    reading[SPOOL] = cal[_SPOOL_GAIN] * (fields[S_SPOOL_V] - cal[_SPOOL_OFFSET])
    reading[PRESSURE_A] = _pressure(fields[S_PRESSURE_A_V], cal, 0, 0)
    reading[PRESSURE_B] = _pressure(fields[S_PRESSURE_B_V], cal, 1, 0)
    reading[LOAD_POSITION] = cal[_LOAD_SIGN] * cal[_LOAD_MM] * (fields[S_LOAD_COUNTS] - cal[_LOAD_ZERO])
    reading[TEST_POSITION] = cal[_TEST_SIGN] * cal[_TEST_MM] * (fields[S_TEST_COUNTS] - cal[_TEST_ZERO])


@njit(cache=True)
def to_raw(reading, cal, fields):
    """The reading vector's force, spool, pressures and positions as the volts and counts of
    a sensor frame into ``fields`` (encoders rounded half to even, as Python's ``round``)."""
    fields[S_FORCE_V] = reading[FORCE] / cal[_FORCE_GAIN] + cal[_FORCE_OFFSET]
    fields[S_SPOOL_V] = reading[SPOOL] / cal[_SPOOL_GAIN] + cal[_SPOOL_OFFSET]
    fields[S_PRESSURE_A_V] = _pressure(reading[PRESSURE_A], cal, 0, 1)
    fields[S_PRESSURE_B_V] = _pressure(reading[PRESSURE_B], cal, 1, 1)
    fields[S_LOAD_COUNTS] = np.rint(cal[_LOAD_SIGN] * reading[LOAD_POSITION] / cal[_LOAD_MM]) + cal[_LOAD_ZERO]
    fields[S_TEST_COUNTS] = np.rint(cal[_TEST_SIGN] * reading[TEST_POSITION] / cal[_TEST_MM]) + cal[_TEST_ZERO]
