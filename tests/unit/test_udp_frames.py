"""UDP frames of the I/O target (the compiled codec and its wrappers), and the calibration of its raw channels: no sockets."""

import math
import struct

import numpy as np
import pytest

from loadsim.bench import frame_codec as codec
from loadsim.bench import frames
from loadsim.bench.frames import (
    COMMAND_FRAME_SIZE,
    SENSOR_FRAME_SIZE,
    CommandFrame,
    FrameError,
    SensorFrame,
    pack_command_frame,
    pack_sensor_frame,
    sequence_delta,
    unpack_command_frame,
    unpack_sensor_frame,
)
from loadsim.errors import ConfigError
from loadsim.physics import sensors
from loadsim.physics.bench import Calibration, load_bench
from tests.conftest import BENCHES, REPO

SENSOR = SensorFrame(
    sequence=4_000_000_123,
    target_time_s=12.345678901234,
    force_v=-1.25,
    spool_v=0.5,
    pressure_a_v=1.4375,
    pressure_b_v=1.9,  # not exact in f32
    load_counts=-123_456,
    test_counts=2_000_000_000,
    digital_inputs=frames.DI_ESTOP_OK | frames.DI_VALVE_ENABLED,
    last_command_sequence=4_294_967_295,
)
COMMAND = CommandFrame(sequence=7, valve_command_v=-9.75, setpoint_mm=12.5, setpoint_speed_mm_s=-100.0, enables=0b111)


def test_sizes_are_the_documented_ones():
    assert SENSOR_FRAME_SIZE == 48 and COMMAND_FRAME_SIZE == 24
    assert len(pack_sensor_frame(SENSOR)) == 48
    assert len(pack_command_frame(COMMAND)) == 24


def test_sensor_frame_round_trip():
    back = unpack_sensor_frame(pack_sensor_frame(SENSOR))
    assert back.sequence == SENSOR.sequence
    assert back.target_time_s == SENSOR.target_time_s  # f64: exact
    assert back.force_v == -1.25 and back.spool_v == 0.5 and back.pressure_a_v == 1.4375
    assert back.pressure_b_v == pytest.approx(1.9, rel=1e-7)  # f32
    assert (back.load_counts, back.test_counts) == (-123_456, 2_000_000_000)
    assert back.digital_inputs == SENSOR.digital_inputs
    assert back.last_command_sequence == 4_294_967_295


def test_command_frame_round_trip():
    assert unpack_command_frame(pack_command_frame(COMMAND)) == COMMAND


def test_byte_layout_matches_the_table():
    """Offsets and types as a lab would read them from the docstring's table."""
    data = pack_sensor_frame(SENSOR)
    assert data[0:4] == b"LSS1"
    assert int.from_bytes(data[4:8], "little") == SENSOR.sequence
    assert struct.unpack_from("<d", data, 8)[0] == SENSOR.target_time_s
    assert struct.unpack_from("<f", data, 16)[0] == -1.25
    assert struct.unpack_from("<f", data, 20)[0] == 0.5
    assert struct.unpack_from("<f", data, 24)[0] == 1.4375
    assert struct.unpack_from("<i", data, 32)[0] == -123_456
    assert struct.unpack_from("<i", data, 36)[0] == 2_000_000_000
    assert int.from_bytes(data[40:44], "little") == 0b101
    assert int.from_bytes(data[44:48], "little") == 4_294_967_295
    cmd = pack_command_frame(COMMAND)
    assert cmd[0:4] == b"LSC1"
    assert int.from_bytes(cmd[4:8], "little") == 7
    assert struct.unpack_from("<fff", cmd, 8) == (-9.75, 12.5, -100.0)
    assert int.from_bytes(cmd[20:24], "little") == 0b111


def test_docs_list_every_field():
    doc = (REPO / "docs" / "io-target-frames.md").read_text()
    for name in SensorFrame._fields + CommandFrame._fields:
        assert name in frames.__doc__, name
        assert name in doc, name


@pytest.mark.parametrize(
    ("unpack", "data", "message"),
    [
        (unpack_sensor_frame, pack_sensor_frame(SENSOR)[:-1], "sensor frame: 47 bytes, expected 48"),
        (unpack_sensor_frame, pack_sensor_frame(SENSOR) + b"\0", "sensor frame: 49 bytes, expected 48"),
        (unpack_sensor_frame, b"XXXX" + pack_sensor_frame(SENSOR)[4:], "sensor frame: magic b'XXXX', expected b'LSS1'"),
        (unpack_command_frame, pack_sensor_frame(SENSOR), "command frame: 48 bytes, expected 24"),
        (unpack_command_frame, b"LSS1" + pack_command_frame(COMMAND)[4:], "command frame: magic b'LSS1'"),
        (unpack_command_frame, b"", "command frame: 0 bytes"),
    ],
)
def test_wrong_size_or_magic_is_refused(unpack, data, message):
    with pytest.raises(FrameError, match=message.replace("(", r"\(").replace(")", r"\)")):
        unpack(data)


def test_frame_error_is_a_value_error():
    assert issubclass(FrameError, ValueError)


@pytest.mark.parametrize(
    "frame",
    [
        COMMAND._replace(sequence=-1),
        COMMAND._replace(sequence=2**32),
        COMMAND._replace(valve_command_v=1e39),  # beyond f32
        COMMAND._replace(enables=-1),
    ],
)
def test_values_that_do_not_fit_are_refused(frame):
    with pytest.raises(FrameError, match="command frame: cannot pack"):
        pack_command_frame(frame)


def test_sequence_delta_wraps():
    assert sequence_delta(5, 4) == 1
    assert sequence_delta(0, 2**32 - 1) == 1
    assert sequence_delta(2**32 - 1, 0) == -1
    assert sequence_delta(3, 3) == 0


# --- calibration ---------------------------------------------------------------------
def _working(cal: Calibration, volts=(0.0, 0.0, 0.0, 0.0), counts=(0, 0)) -> np.ndarray:
    """The reading the compiled calibration makes of a sensor frame's (force, spool, pressure A,
    pressure B) volts and (load, test) encoder counts."""
    fields = np.zeros(codec.SENSOR_FIELDS)
    fields[codec.S_FORCE_V : codec.S_PRESSURE_B_V + 1] = volts
    fields[codec.S_LOAD_COUNTS : codec.S_TEST_COUNTS + 1] = counts
    reading = np.zeros(sensors.READING_SIZE)
    codec.to_working(fields, codec.calibration_array(cal), reading)
    return reading


def _raw(cal: Calibration, reading: np.ndarray) -> np.ndarray:
    """The sensor fields the compiled calibration makes of ``reading`` (an emulator's way)."""
    fields = np.zeros(codec.SENSOR_FIELDS)
    codec.to_raw(reading, codec.calibration_array(cal), fields)
    return fields


def _reading(**values: float) -> np.ndarray:
    reading = np.zeros(sensors.READING_SIZE)
    for name, value in values.items():
        reading[getattr(sensors, name.upper())] = value
    return reading


def test_default_calibration_spans_the_sensor_ranges(bench):
    cal = bench.calibration
    assert _working(cal, (10.0, 0.0, 10.0, 0.0))[sensors.FORCE] == pytest.approx(bench.sensors.force_range_n)
    assert _working(cal, (10.0, 0.0, 10.0, 0.0))[sensors.PRESSURE_A] == pytest.approx(bench.sensors.pressure_range_mpa)
    assert cal.load_encoder_mm_per_count == bench.sensors.load_encoder_resolution_mm
    assert cal.test_encoder_mm_per_count == bench.sensors.test_encoder_resolution_mm


def test_gain_and_offset_both_ways():
    cal = Calibration(
        force_n_per_v=-1990.0,
        force_offset_v=0.02,
        spool_v_per_v=1.05,
        spool_offset_v=-0.01,
        pressure_mpa_per_v=2.4,
        pressure_a_offset_v=0.05,
        pressure_b_offset_v=-0.03,
    )
    reading = _working(cal, (1.02, 0.99, 5.05, -0.03))
    assert reading[sensors.FORCE] == pytest.approx(-1990.0)
    assert reading[sensors.SPOOL] == pytest.approx(1.05)
    assert reading[sensors.PRESSURE_A] == pytest.approx(12.0)
    assert reading[sensors.PRESSURE_B] == pytest.approx(0.0)
    back = _working(cal, _raw(cal, _reading(force=12_345.0, spool=-7.5, pressure_b=4.75))[codec.S_FORCE_V : codec.S_PRESSURE_B_V + 1])
    assert back[[sensors.FORCE, sensors.SPOOL, sensors.PRESSURE_B]] == pytest.approx([12_345.0, -7.5, 4.75])


def test_pressure_table_interpolates_and_extrapolates_both_ways():
    table = [[0.02, 0.0], [2.0, 4.9], [4.0, 10.1], [8.0, 20.0]]
    cal = Calibration(pressure_a_table=table, pressure_b_offset_v=0.1)

    def pressure_a_mpa(volts: float) -> float:
        return _working(cal, (0.0, 0.0, volts, 0.0))[sensors.PRESSURE_A]

    assert pressure_a_mpa(2.0) == pytest.approx(4.9)
    assert pressure_a_mpa(3.0) == pytest.approx(7.5)  # halfway between rows 1 and 2
    assert pressure_a_mpa(10.0) == pytest.approx(20.0 + 2 * (20.0 - 10.1) / 4)  # above the table: keeps rising
    assert pressure_a_mpa(0.0) < 0.0  # below the table, along the first segment
    for mpa in (-0.5, 0.0, 3.56, 4.9, 12.0, 24.0):
        assert pressure_a_mpa(_raw(cal, _reading(pressure_a=mpa))[codec.S_PRESSURE_A_V]) == pytest.approx(mpa)
    assert _working(cal, (0.0, 0.0, 0.0, 2.1))[sensors.PRESSURE_B] == pytest.approx(5.0)  # the other channel keeps gain/offset


def test_encoders_with_zero_and_sign():
    cal = Calibration(load_encoder_zero_counts=100_000, test_encoder_sign=-1, test_encoder_zero_counts=-40)
    assert _working(cal, counts=(100_000, 0))[sensors.LOAD_POSITION] == 0.0
    assert _working(cal, counts=(112_345, 0))[sensors.LOAD_POSITION] == pytest.approx(12.345)
    assert _raw(cal, _reading(load_position=12.345))[codec.S_LOAD_COUNTS] == 112_345
    assert _working(cal, counts=(0, -40 - 200))[sensors.TEST_POSITION] == pytest.approx(1.0)  # counts down while x_d increases
    assert _raw(cal, _reading(test_position=1.0))[codec.S_TEST_COUNTS] == -240
    assert _raw(cal, _working(cal, counts=(0, -12_345)))[codec.S_TEST_COUNTS] == -12_345


@pytest.mark.parametrize(
    ("override", "reason"),
    [
        (
            "calibration.pressure_a_table=[[0,0],[5,12],[4,20]]",
            "pressure_a_table: volts must be strictly increasing (4 V after 5 V at row 2)",
        ),
        ("calibration.pressure_b_table=[[0,0],[5,12],[6,12]]", "pressure_b_table: MPa must be strictly increasing"),
        ("calibration.pressure_a_table=[[1,2]]", "pressure_a_table needs at least two [volts, MPa] pairs"),
        ("calibration.pressure_a_table=[[1,2,3],[4,5]]", "calibration.pressure_a_table.0: Tuple should have at most 2 items"),
        ("calibration.force_n_per_v=0", "force_n_per_v must not be zero"),
        (
            "calibration={pressure_a_offset_v: 0.1, pressure_a_table: [[0, 0], [10, 25]]}",
            "pressure_a_offset_v has no effect with pressure_a_table",
        ),
        ("calibration.test_encoder_sign=2", "calibration.test_encoder_sign: Input should be 1 or -1"),
        ("calibration.load_encoder_mm_per_count=0", "calibration.load_encoder_mm_per_count: Input should be greater than 0"),
        ("calibration.gain=3", "calibration.gain: Extra inputs are not permitted"),
    ],
)
def test_bad_calibration_is_refused_in_one_line(override, reason):
    with pytest.raises(ConfigError) as info:
        load_bench(BENCHES / "metu-2014.yaml", [override])
    message = str(info.value)
    assert "\n" not in message and message.startswith("metu-2014.yaml: ")
    assert reason in message


def test_calibration_from_overrides():
    bench = load_bench(BENCHES / "metu-2014.yaml", ["calibration.pressure_a_table=[[0,0],[10,25.5]]", "calibration.test_encoder_sign=-1"])
    assert bench.calibration.pressure_a_table == ((0.0, 0.0), (10.0, 25.5))
    reading = _working(bench.calibration, (0.0, 0.0, 5.0, 0.0), (0, 200))
    assert reading[sensors.TEST_POSITION] == pytest.approx(-1.0)
    assert math.isclose(reading[sensors.PRESSURE_A], 12.75)


# --- the compiled codec --------------------------------------------------------------
def _random_frames(count: int, seed: int = 7):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        f32 = rng.standard_normal(4).astype(np.float32) * 10
        yield (
            SensorFrame(
                int(rng.integers(0, 2**32)),
                float(rng.random() * 1e4),
                *map(float, f32),
                int(rng.integers(-(2**31), 2**31)),
                int(rng.integers(-(2**31), 2**31)),
                int(rng.integers(0, 32)),
                int(rng.integers(0, 2**32)),
            ),
            CommandFrame(int(rng.integers(0, 2**32)), *map(float, f32[:3]), int(rng.integers(0, 8))),
        )


def test_the_codec_writes_the_bytes_struct_writes():
    """Bit-identical to the documented ``struct`` formats, both ways, at the ranges' ends too."""
    cases = [*_random_frames(200), (SENSOR, COMMAND)]
    cases.append((SENSOR._replace(sequence=0, load_counts=-(2**31), test_counts=2**31 - 1), COMMAND._replace(sequence=2**32 - 1)))
    for sensor, command in cases:
        data = pack_sensor_frame(sensor)
        assert data == struct.pack("<4sIdffffiiII", b"LSS1", *sensor)
        assert unpack_sensor_frame(data) == struct.unpack("<4sIdffffiiII", data)[1:]
        cmd = pack_command_frame(command)
        assert cmd == struct.pack("<4sIfffI", b"LSC1", *command)
        assert unpack_command_frame(cmd) == struct.unpack("<4sIfffI", cmd)[1:]


def test_the_codec_decodes_a_preallocated_buffer_and_returns_codes():
    buf = np.zeros(256, dtype=np.uint8)
    fields = np.zeros(codec.SENSOR_FIELDS)
    data = pack_sensor_frame(SENSOR)
    buf[:48] = np.frombuffer(data, dtype=np.uint8)
    assert codec.decode_sensor(buf, 48, fields) == codec.OK
    assert frames.sensor_frame(fields) == unpack_sensor_frame(data)
    assert codec.decode_sensor(buf, 47, fields) == codec.WRONG_SIZE
    assert codec.decode_sensor(buf, 256, fields) == codec.WRONG_SIZE
    command = np.zeros(codec.COMMAND_FIELDS)
    assert codec.decode_command(buf, 24, command) == codec.WRONG_MAGIC  # a sensor frame's magic
    out = np.full(24, 0xAA, dtype=np.uint8)
    assert codec.encode_command(7.0, 1e39, 0.0, 0.0, 0.0, out) == codec.CANNOT_PACK + codec.C_VALVE_COMMAND_V
    assert codec.encode_command(-1.0, 0.0, 0.0, 0.0, 0.0, out) == codec.CANNOT_PACK + codec.C_SEQUENCE
    assert codec.encode_command(1.0, 0.0, 0.0, 0.0, 0.5, out) == codec.CANNOT_PACK + codec.C_ENABLES  # not whole
    assert (out == 0xAA).all()  # nothing written
    assert codec.encode_command(7.0, math.inf, math.nan, 0.0, 7.0, out) == codec.OK  # as struct: inf and NaN pack
    assert out.tobytes() == struct.pack("<4sIfffI", b"LSC1", 7, math.inf, math.nan, 0.0, 7)


def test_a_field_that_does_not_fit_is_named():
    with pytest.raises(FrameError, match=r"sensor frame: cannot pack .* \(test_counts: 2147483648 does not fit i32\)"):
        pack_sensor_frame(SENSOR._replace(test_counts=2**31))
    with pytest.raises(FrameError, match=r"command frame: cannot pack .* \(valve_command_v: 1e\+39 does not fit f32\)"):
        pack_command_frame(COMMAND._replace(valve_command_v=1e39))
    with pytest.raises(FrameError, match="command frame: cannot pack"):
        pack_command_frame(COMMAND._replace(setpoint_mm=[1, 2]))  # not a number


CALIBRATIONS = [
    Calibration(),
    Calibration(
        force_n_per_v=-1990.0,
        force_offset_v=0.02,
        spool_v_per_v=1.05,
        spool_offset_v=-0.01,
        pressure_mpa_per_v=2.4,
        pressure_a_table=[[0.02, 0.0], [2.0, 4.9], [4.0, 10.1], [8.0, 20.0]],
        pressure_b_offset_v=-0.03,
        load_encoder_zero_counts=100_000,
        load_encoder_sign=-1,
        test_encoder_sign=-1,
        test_encoder_zero_counts=-40,
    ),
    Calibration(pressure_a_table=[[0.0, 0.0], [10.0, 25.0]], pressure_b_table=[[0.0, 0.1], [3.0, 8.0], [10.0, 26.0]]),
]


@pytest.mark.parametrize("cal", CALIBRATIONS)
def test_the_calibration_goes_there_and_back(cal):
    """Volts come back to within rounding and counts exactly; a position half a count off rounds
    half to even, as Python's ``round``."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        volts = rng.uniform(-12, 12, 4)
        counts = rng.integers(-(2**31), 2**31, 2)
        reading = _working(cal, volts, counts)
        fields = _raw(cal, reading)
        assert fields[codec.S_FORCE_V : codec.S_PRESSURE_B_V + 1] == pytest.approx(volts, rel=1e-12, abs=1e-12)
        assert list(fields[codec.S_LOAD_COUNTS : codec.S_TEST_COUNTS + 1]) == list(counts)
        reading[sensors.LOAD_POSITION] += 0.5 * cal.load_encoder_mm_per_count * cal.load_encoder_sign  # a tie
        tie = cal.load_encoder_sign * reading[sensors.LOAD_POSITION] / cal.load_encoder_mm_per_count
        assert _raw(cal, reading)[codec.S_LOAD_COUNTS] == round(tie) + cal.load_encoder_zero_counts
