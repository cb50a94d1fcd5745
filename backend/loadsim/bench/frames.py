"""The UDP frames between the console and a bench's real-time I/O target. Pure: bytes in, tuples out.

One sensor frame per control period from the target to the console, one command frame per
period from the console to the target, each a single UDP datagram. All fields are
little-endian, packed without padding (Python ``struct`` ``"<"``); ``f32``/``f64`` are
IEEE 754 binary32/binary64, ``u32``/``i32`` are unsigned / two's-complement 32-bit integers.

Sensor frame, target -> console, 48 bytes (``struct`` format ``<4sIdffffiiII``):

======  =====  =======================  ======  ===============================================
offset  type   field                    unit    meaning
======  =====  =======================  ======  ===============================================
0       4 B    magic                    --      ``b"LSS1"`` (0x4C 0x53 0x53 0x31)
4       u32    sequence                 --      +1 per sample tick, wraps at 2^32
8       f64    target_time_s            s       sampling instant since the target started
16      f32    force_v                  V       force transducer amplifier input
20      f32    spool_v                  V       spool LVDT input
24      f32    pressure_a_v             V       piston-side (A) pressure transducer input
28      f32    pressure_b_v             V       rod-side (B) pressure transducer input
32      i32    load_counts              count   load-piston encoder counter
36      i32    test_counts              count   test-article encoder counter
40      u32    digital_inputs           bits    see ``DI_*`` below
44      u32    last_command_sequence    --      sequence of the newest command frame applied
======  =====  =======================  ======  ===============================================

Digital inputs: bit 0 ``DI_ESTOP_OK`` emergency-stop chain closed (1 = OK, 0 = open: the
console must treat the bench as stopped); bit 1 ``DI_SUPPLY_ON`` hydraulic supply on; bit 2
``DI_VALVE_ENABLED`` the valve output is live (enabled, supplied, not tripped); bit 3
``DI_WATCHDOG_TRIPPED`` the target's command watchdog has nulled the valve; bit 4
``DI_DRIVE_ENABLED`` the test-article drive is enabled; bits 5-31 reserved, sent as 0.

Command frame, console -> target, 24 bytes (``struct`` format ``<4sIfffI``):

======  =====  =======================  ======  ===============================================
offset  type   field                    unit    meaning
======  =====  =======================  ======  ===============================================
0       4 B    magic                    --      ``b"LSC1"`` (0x4C 0x53 0x43 0x31)
4       u32    sequence                 --      +1 per command sent, wraps at 2^32
8       f32    valve_command_v          V       valve drive for the coming period (+ extends)
12      f32    setpoint_mm              mm      test-article position set-point
16      f32    setpoint_speed_mm_s      mm/s    test-article set-point speed
20      u32    enables                  bits    see ``EN_*`` below
======  =====  =======================  ======  ===============================================

Enables: bit 0 ``EN_VALVE`` valve output enabled; bit 1 ``EN_SUPPLY`` hydraulic supply on;
bit 2 ``EN_DRIVE`` test-article drive enabled; bits 3-31 reserved, sent as 0.

A receiver discards a datagram of the wrong size or magic (:class:`FrameError` here).
The frames are decoded and encoded by the compiled codec of :mod:`loadsim.bench.frame_codec`
(into preallocated buffers, on the tick path); the NamedTuples and the ``pack``/``unpack``
functions here wrap it for what runs off the tick (tests, status, a target written in Python).
The timing contract, the target's watchdog and the calibration of the raw channels are in
``docs/io-target-frames.md``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from loadsim.bench import frame_codec as codec
from loadsim.bench.frame_codec import COMMAND_FRAME_SIZE, SENSOR_FRAME_SIZE, SEQUENCE_MODULUS, sequence_delta

__all__ = [
    "FrameError",
    "BenchIOError",
    "SENSOR_MAGIC",
    "COMMAND_MAGIC",
    "SENSOR_FRAME_SIZE",
    "COMMAND_FRAME_SIZE",
    "DI_ESTOP_OK",
    "DI_SUPPLY_ON",
    "DI_VALVE_ENABLED",
    "DI_WATCHDOG_TRIPPED",
    "DI_DRIVE_ENABLED",
    "EN_VALVE",
    "EN_SUPPLY",
    "EN_DRIVE",
    "SEQUENCE_MODULUS",
    "SensorFrame",
    "CommandFrame",
    "sensor_frame",
    "command_frame",
    "decode_error",
    "pack_error",
    "pack_sensor_frame",
    "unpack_sensor_frame",
    "pack_command_frame",
    "unpack_command_frame",
    "sequence_delta",
]

SENSOR_MAGIC = b"LSS1"
COMMAND_MAGIC = b"LSC1"

DI_ESTOP_OK = 1 << 0
DI_SUPPLY_ON = 1 << 1
DI_VALVE_ENABLED = 1 << 2
DI_WATCHDOG_TRIPPED = 1 << 3
DI_DRIVE_ENABLED = 1 << 4

EN_VALVE = 1 << 0
EN_SUPPLY = 1 << 1
EN_DRIVE = 1 << 2


class FrameError(ValueError):
    """A datagram that is not a frame of the expected kind, or values that do not fit one."""


class BenchIOError(RuntimeError):
    """The I/O target does not answer or cannot be reached."""


class SensorFrame(NamedTuple):
    """One sample of the target's raw inputs (volts and counts)."""

    sequence: int
    target_time_s: float
    force_v: float
    spool_v: float
    pressure_a_v: float
    pressure_b_v: float
    load_counts: int
    test_counts: int
    digital_inputs: int
    last_command_sequence: int


class CommandFrame(NamedTuple):
    """The console's outputs for the coming period."""

    sequence: int
    valve_command_v: float
    setpoint_mm: float
    setpoint_speed_mm_s: float
    enables: int


#: What a field that does not fit should have been, by frame kind and field index.
_FIELD_TYPES = {
    "sensor": ("u32", "f64", "f32", "f32", "f32", "f32", "i32", "i32", "u32", "u32"),
    "command": ("u32", "f32", "f32", "f32", "u32"),
}
_INTEGER_FIELDS = {
    SensorFrame: (codec.S_SEQUENCE, codec.S_LOAD_COUNTS, codec.S_TEST_COUNTS, codec.S_DIGITAL_INPUTS, codec.S_LAST_COMMAND_SEQUENCE),
    CommandFrame: (codec.C_SEQUENCE, codec.C_ENABLES),
}


def _frame(kind: type, fields: np.ndarray) -> NamedTuple:
    integers = _INTEGER_FIELDS[kind]
    return kind._make(int(value) if i in integers else float(value) for i, value in enumerate(fields))


def sensor_frame(fields: np.ndarray) -> SensorFrame:
    """The SensorFrame of decoded sensor fields (:mod:`loadsim.bench.frame_codec`)."""
    return _frame(SensorFrame, fields)


def command_frame(fields: np.ndarray) -> CommandFrame:
    """The CommandFrame of decoded command fields (:mod:`loadsim.bench.frame_codec`)."""
    return _frame(CommandFrame, fields)


def decode_error(kind: str, code: int, datagram: bytes | np.ndarray, nbytes: int) -> FrameError:
    """The FrameError of a decoder's ``code`` for the first ``nbytes`` of ``datagram``."""
    size, magic = (SENSOR_FRAME_SIZE, SENSOR_MAGIC) if kind == "sensor" else (COMMAND_FRAME_SIZE, COMMAND_MAGIC)
    if code == codec.WRONG_SIZE:
        return FrameError(f"{kind} frame: {nbytes} bytes, expected {size}")
    return FrameError(f"{kind} frame: magic {bytes(datagram[:4])!r}, expected {magic!r}")


def pack_error(frame: SensorFrame | CommandFrame, code: int) -> FrameError:
    """The FrameError of an encoder's ``code`` (CANNOT_PACK + field) for ``frame``."""
    kind = "sensor" if isinstance(frame, SensorFrame) else "command"
    i = code - codec.CANNOT_PACK
    return FrameError(f"{kind} frame: cannot pack {frame!r} ({frame._fields[i]}: {frame[i]!r} does not fit {_FIELD_TYPES[kind][i]})")


def _fields(frame: SensorFrame | CommandFrame, kind: str) -> np.ndarray:
    try:
        return np.array(frame, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise FrameError(f"{kind} frame: cannot pack {frame!r} ({exc})") from None


def pack_sensor_frame(frame: SensorFrame) -> bytes:
    """The 48 bytes of a sensor frame."""
    buf = np.zeros(SENSOR_FRAME_SIZE, dtype=np.uint8)
    code = codec.encode_sensor(_fields(frame, "sensor"), buf)
    if code:
        raise pack_error(frame, code)
    return buf.tobytes()


def unpack_sensor_frame(data: bytes) -> SensorFrame:
    """A sensor frame from its 48 bytes; FrameError on a wrong size or magic."""
    fields = np.zeros(codec.SENSOR_FIELDS)
    code = codec.decode_sensor(np.frombuffer(data, dtype=np.uint8).copy(), len(data), fields)
    if code:
        raise decode_error("sensor", code, data, len(data))
    return sensor_frame(fields)


def pack_command_frame(frame: CommandFrame) -> bytes:
    """The 24 bytes of a command frame."""
    fields = _fields(frame, "command")
    if fields.shape != (codec.COMMAND_FIELDS,):
        raise FrameError(f"command frame: cannot pack {frame!r} (expected {codec.COMMAND_FIELDS} fields)")
    buf = np.zeros(COMMAND_FRAME_SIZE, dtype=np.uint8)
    code = codec.encode_command(*fields, buf)
    if code:
        raise pack_error(frame, code)
    return buf.tobytes()


def unpack_command_frame(data: bytes) -> CommandFrame:
    """A command frame from its 24 bytes; FrameError on a wrong size or magic."""
    fields = np.zeros(codec.COMMAND_FIELDS)
    code = codec.decode_command(np.frombuffer(data, dtype=np.uint8).copy(), len(data), fields)
    if code:
        raise decode_error("command", code, data, len(data))
    return command_frame(fields)
