"""The I/O delays: the bench keys, the compiled delay line, and where prediction puts them."""

import numpy as np
import pytest

from loadsim.analysis.predict import run_loop
from loadsim.errors import ConfigError
from loadsim.physics import delay
from loadsim.physics.bench import load_bench
from tests.conftest import BENCHES

#: Noise off: a reading is then a function of the plant state alone.
QUIET = ["sensors.force_noise_std_n=0", "sensors.pressure_noise_std_mpa=0", "sensors.spool_noise_std_v=0"]


def _bench(*overrides: str):
    return load_bench(BENCHES / "metu-2014.yaml", list(overrides))


def test_the_shipped_benches_have_no_io_delay(bench, free_piston):
    for b in (bench, free_piston):
        assert (b.io.command_delay_ticks, b.io.measurement_delay_ticks, b.io_delay_s) == (0, 0, 0.0)


def test_the_loop_delay_is_the_sum_in_seconds():
    b = _bench("io.command_delay_ticks=2", "io.measurement_delay_ticks=3", "controller.period_s=0.0005")
    assert b.io_delay_s == pytest.approx(0.0025)


@pytest.mark.parametrize(
    ("override", "reason"),
    [
        ("io.command_delay_ticks=-1", "greater than or equal to 0"),
        ("io.measurement_delay_ticks=51", "less than or equal to 50"),
        ("io.command_delay_ticks=1.5", "valid integer"),
        ("io.command_delay_ticks=many", "valid integer"),
        ("io.lag_ticks=1", "Extra inputs are not permitted"),
    ],
)
def test_bad_delays_are_refused_naming_the_key(override, reason):
    with pytest.raises(ConfigError) as info:
        _bench(override)
    message = str(info.value)
    assert "\n" not in message and override.split("=")[0] in message and reason in message


def test_a_line_returns_what_went_in_its_length_ago():
    line = delay.new_line(3, 2)
    delay.fill(*line, np.array([-1.0, -2.0]))
    out = []
    for k in range(6):
        values = np.array([k, 10.0 * k])
        delay.shift(*line, values)
        out.append(values.tolist())
    assert out == [[-1, -2], [-1, -2], [-1, -2], [0, 0], [1, 10], [2, 20]]


def test_a_line_of_no_ticks_passes_values_through():
    line = delay.new_line(0, 1)
    values = np.array([4.0])
    delay.shift(*line, values)
    assert values[0] == 4.0


def test_a_line_needs_a_sensible_shape():
    with pytest.raises(ValueError):
        delay.new_line(-1, 1)


def test_prediction_delays_the_command_and_the_readings_by_whole_ticks():
    """Open loop, noise off: with delays c and m each reading comes c + m ticks later than
    without; the recorded command is the one computed, not yet delayed."""
    n = 300
    command_v = np.where(np.arange(n) >= 20, 1.0, 0.0)
    command_v[150:] = -0.5
    setpoint_mm = np.zeros(n)
    plain = run_loop(_bench(*QUIET), command_v, setpoint_mm, open_loop=True)
    delayed = run_loop(_bench(*QUIET, "io.command_delay_ticks=2", "io.measurement_delay_ticks=3"), command_v, setpoint_mm, open_loop=True)
    np.testing.assert_array_equal(delayed.channel("command_v"), plain.channel("command_v"))
    for name in ("force_n", "spool_v", "load_position_mm", "pressure_a_mpa", "pressure_b_mpa"):
        np.testing.assert_array_equal(delayed.channel(name)[5:], plain.channel(name)[:-5], err_msg=name)
        np.testing.assert_array_equal(delayed.channel(name)[:5], np.full(5, plain.channel(name)[0]), err_msg=name)
    assert np.ptp(plain.channel("load_position_mm")) > 1.0  # the drive moved the piston
