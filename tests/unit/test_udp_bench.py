"""The networked bench against the emulated I/O target, over loopback only.

Each session runs the emulator in a thread with a stop event and a duration bound, so it
ends by itself whatever a test does.
"""

import contextlib
import socket
import threading
import time

import numpy as np
import pytest

from loadsim.bench.emulator import TargetEmulator, main_emulate, run_target
from loadsim.bench.simulated import SimulatedBench
from loadsim.bench.udp import BenchIOError, UdpBench, parse_target, probe_target
from loadsim.errors import ConfigError
from loadsim.physics.bench import load_bench
from loadsim.physics.sensors import FORCE, LOAD_POSITION, LOAD_VELOCITY, PRESSURE_A, PRESSURE_B, READINGS, SPOOL, TEST_POSITION
from tests.conftest import BENCHES

PERIOD_S = 0.001


@contextlib.contextmanager
def emulated(bench, max_s: float = 8.0, **options):
    """An emulator on a free loopback port, running in a thread until the block ends."""
    emulator = TargetEmulator(bench, "127.0.0.1", 0, **options)
    stop = threading.Event()
    thread = threading.Thread(target=emulator.run, kwargs={"duration_s": max_s, "stop_event": stop}, daemon=True)
    thread.start()
    try:
        yield emulator
    finally:
        stop.set()
        thread.join(5)
        assert not thread.is_alive()


def run_ticks(
    udp: UdpBench, commands, setpoint_mm: float = 0.0, sequences: list | None = None, write_times: list | None = None
) -> np.ndarray:
    """Read, then write each command, paced at about 1 ms; the readings (and, into
    ``sequences``, the sequence number of the sensor frame behind each; into ``write_times``
    when each command went out)."""
    readings = np.empty((len(commands), READINGS))
    deadline = time.perf_counter()
    for k, command_v in enumerate(commands):
        readings[k] = udp.read()[:READINGS]  # the sensors (a real bench's truth slots are NaN)
        if sequences is not None:
            sequences.append(udp.last_frame.sequence)
        udp.write(command_v, setpoint_mm, 0.0, True)
        if write_times is not None:
            write_times.append(time.perf_counter())
        deadline += PERIOD_S
        pause = deadline - time.perf_counter()
        if pause > 0:
            time.sleep(pause)
    return readings


@pytest.mark.parametrize(
    ("url", "host", "port"),
    [("udp://127.0.0.1:9000", "127.0.0.1", 9000), ("udp://bench-io.lab:65535", "bench-io.lab", 65535), ("udp://[::1]:1", "::1", 1)],
)
def test_target_urls(url, host, port):
    assert parse_target(url) == (host, port)


@pytest.mark.parametrize(
    ("url", "reason"),
    [
        ("tcp://127.0.0.1:9000", "the scheme must be udp"),
        ("127.0.0.1:9000", "the scheme must be udp"),
        ("udp://127.0.0.1", "the port is missing"),
        ("udp://:9000", "the host is missing"),
        ("udp://127.0.0.1:0", "the port must be 1-65535"),
        ("udp://127.0.0.1:70000", "Port out of range"),
        ("udp://127.0.0.1:port", "Port could not be cast"),
        ("udp://127.0.0.1:9000/io", "nothing may follow HOST:PORT"),
        ("udp://me@127.0.0.1:9000", "no user or password"),
    ],
)
def test_bad_target_urls_are_refused(bench, url, reason):
    with pytest.raises(ConfigError, match=reason):
        UdpBench(bench, url)


def test_configure_without_a_target_fails_within_its_timeout(bench):
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a port that listens and never answers
    silent.bind(("127.0.0.1", 0))
    try:
        udp = UdpBench(bench, f"udp://127.0.0.1:{silent.getsockname()[1]}", connect_timeout_s=0.2)
        start = time.perf_counter()
        with pytest.raises(BenchIOError, match="did not answer within 0.2 s"):
            udp.configure(0.0, 0.0)
        assert time.perf_counter() - start < 0.5
        assert udp.status()["sent"] > 1 and udp.status()["received"] == 0
        with pytest.raises(BenchIOError, match="no sensor frame received yet"):
            udp.read()
        udp.close()
        with pytest.raises(BenchIOError, match="closed"):
            udp.read()
    finally:
        silent.close()


def test_loopback_session_moves_like_the_simulated_bench(bench):
    commands = [1.0] * 200 + [0.0] * 300  # open loop: +1 V for 0.2 s, then null
    sequences = []
    with emulated(bench, trace=True) as emulator, UdpBench(bench, emulator.url) as udp:
        udp.configure(0.0, 0.0)
        assert udp.inputs_ok
        readings = run_ticks(udp, commands, sequences=sequences)
        status = udp.status()
    x = readings[:, LOAD_POSITION]
    assert x[0] == pytest.approx(0.0, abs=0.002)
    assert x[200] > x[100] > x[10] + 1.0  # extends under +1 V
    assert x[-1] == pytest.approx(x[-100], abs=0.01)  # and the nulled valve locks it
    assert readings[150, LOAD_VELOCITY] > 10.0
    assert status["lost"] == 0 and status["bad_frames"] == 0 and status["send_errors"] == 0
    assert status["sent"] >= 500 and status["received"] >= 500
    assert 0 < status["round_trip_ms"] < 50
    assert status["estop_ok"] and status["supply_on"] and status["drive_enabled"]

    # The ideal simulated bench (no transport delay, exact pacing) goes about as far ...
    ideal = SimulatedBench(bench)
    ideal.configure(0.0, 0.0)
    for command_v in commands:
        ideal.write(command_v, 0.0, 0.0, True)
    assert x[-1] == pytest.approx(ideal.read()[LOAD_POSITION], rel=0.25)  # (host delays stretch the pulse)
    # ... and replaying what the target applied, tick by tick, through the simulated bench
    # gives the very readings the console received: the same model and the same noise.
    replay = SimulatedBench(bench)
    replay.configure(0.0, 0.0)
    expected = {}
    for sequence, command_v, setpoint_mm, speed_mm_s in emulator.applied:
        reading = replay.read()
        if sequence:
            expected[sequence] = reading.copy()
        replay.write(command_v, setpoint_mm, speed_mm_s, True)
    replayed = np.array([expected[s] for s in sequences])
    same = [FORCE, SPOOL, LOAD_POSITION, TEST_POSITION, PRESSURE_A, PRESSURE_B]
    tolerance = np.array([0.01, 1e-6, 1e-9, 1e-9, 1e-5, 1e-5])  # f32 volts on the wire
    assert np.all(np.abs(readings[:, same] - replayed[:, same]) <= tolerance)


def test_lost_frames_are_counted_and_the_session_goes_on(bench):
    ticks = 2000
    with emulated(bench, drop_fraction=0.01, seed=3) as emulator, UdpBench(bench, emulator.url) as udp:
        udp.configure(0.0, 0.0)
        write_times = []
        readings = run_ticks(udp, [0.0] * ticks, write_times=write_times)
        status = udp.status()
        lost_while_running = emulator.stats.frames_dropped
    assert np.isfinite(readings).all()
    assert 0.002 <= status["lost"] / status["received"] <= 0.03
    assert status["lost"] <= lost_while_running
    assert emulator.stats.commands_dropped > 0
    # Stale reads come from host delays (several ms on a shared VM), never for long.
    assert status["max_stale_reads"] < 20 and status["timeouts"] < 0.25 * ticks
    assert status["sent"] >= ticks
    # A dropped command never starves the target for long enough to trip its watchdog (unless
    # the host held this process up for longer than the watchdog time: then it trips, rightly).
    longest_gap_s = np.diff(write_times).max()
    tripped = any(event.valve_was_enabled for event in emulator.stats.watchdog_events)
    assert not tripped or longest_gap_s > 0.015, (longest_gap_s, emulator.stats.watchdog_events)


def test_watchdog_nulls_the_valve_within_20_ms_of_the_last_command(bench):
    with emulated(bench) as emulator, UdpBench(bench, emulator.url) as udp:
        udp.configure(0.0, 0.0)
        run_ticks(udp, [0.0] * 50)  # valve enabled, 0 V
        udp.read()
        assert udp.status()["valve_enabled"] and not udp.status()["watchdog_tripped"]
        # The console stops commanding; the target keeps sampling.
        for _ in range(60):
            udp.read()
            time.sleep(PERIOD_S)
        status = udp.status()
        assert status["watchdog_tripped"] and not status["valve_enabled"]
        assert status["stale_reads"] == 0  # frames still arrive
        events = list(emulator.stats.watchdog_events)
        # A command with the valve enabled re-arms it.
        run_ticks(udp, [0.0] * 10)
        assert not udp.status()["watchdog_tripped"] and udp.status()["valve_enabled"]
    assert len(events) == 1
    event = events[0]
    assert event.valve_was_enabled
    assert emulator.stats.valve_nulled_s == pytest.approx(event.nulled_s)
    # 20 ms, plus one tick of tolerance; a host delay of the emulator's own tick shows up as
    # its lateness and is allowed on top (this VM has maxima of several ms).
    assert 20.0 <= event.after_ms <= 22.0 + event.tick_lateness_ms


def test_safe_disables_the_valve_at_the_target(bench):
    with emulated(bench) as emulator, UdpBench(bench, emulator.url) as udp:
        udp.configure(0.0, 0.0)
        run_ticks(udp, [0.5] * 20)
        assert udp.status()["valve_enabled"]
        udp.safe()
        run_ticks(udp, [5.0] * 20)  # ignored until the next configure
        assert not udp.status()["valve_enabled"] and udp.status()["supply_on"]
        held = udp.read()[LOAD_POSITION]
        run_ticks(udp, [5.0] * 20)
        assert udp.read()[LOAD_POSITION] == pytest.approx(held, abs=0.005)
        udp.configure(0.0, 0.0)
        run_ticks(udp, [0.5] * 5)
        assert udp.status()["valve_enabled"]


def test_emergency_stop_opens_inputs_and_nulls_the_valve(bench):
    with emulated(bench) as emulator, UdpBench(bench, emulator.url) as udp:
        udp.configure(0.0, 0.0)
        run_ticks(udp, [0.0] * 10)
        assert udp.inputs_ok
        emulator.estop_open.set()
        run_ticks(udp, [1.0] * 10)
        assert not udp.inputs_ok
        status = udp.status()
        assert not status["estop_ok"] and not status["valve_enabled"]
        emulator.estop_open.clear()
        run_ticks(udp, [0.0] * 10)
        assert udp.inputs_ok


def test_calibration_round_trips_through_the_target():
    """The emulator's inverse calibration and the console's calibration agree, tables and signs included."""
    bench = load_bench(
        BENCHES / "metu-2014.yaml",
        [
            "test_article.model=rigid",
            "calibration.test_encoder_sign=-1",
            "calibration.test_encoder_zero_counts=5000",
            "calibration.load_encoder_zero_counts=-300",
            "calibration.force_offset_v=0.1",
            "calibration.pressure_a_table=[[0.0,0.0],[3.0,8.0],[10.0,26.0]]",
        ],
    )
    with emulated(bench, test_position_mm=2.0) as emulator:  # the plant at rest with x_d = x_p = 2 mm
        with UdpBench(bench, emulator.url) as udp:
            udp.configure(0.0, 2.0)
            readings = run_ticks(udp, [0.0] * 30, setpoint_mm=2.0)
            raw = udp.last_frame
    steady = readings[-1]
    assert steady[TEST_POSITION] == pytest.approx(2.0, abs=0.005)  # +x although the encoder counts down
    assert raw.test_counts < 5000
    assert steady[LOAD_POSITION] == pytest.approx(2.0, abs=0.002)
    assert steady[PRESSURE_A] == pytest.approx(3.56, abs=0.15)
    assert abs(steady[FORCE]) < 200


def test_reads_go_stale_when_the_target_stops(bench):
    with emulated(bench) as emulator:
        udp = UdpBench(bench, emulator.url, stale_limit=8)
        udp.configure(0.0, 0.0)
        run_ticks(udp, [0.0] * 10)
    last = udp.read().copy()  # at most one frame still in flight
    start = time.perf_counter()
    for _ in range(5):
        reading = udp.read()
    assert time.perf_counter() - start < 0.1  # each read waits at most ~2 ms
    assert udp.stale_reads >= 4 and udp.status()["timeouts"] >= 4
    assert np.array_equal(reading, last, equal_nan=True) or udp.stale_reads == 4  # the truth slots are NaN
    assert not udp.stale  # not yet lost: that takes stale_limit reads in a row
    for _ in range(udp.stale_limit):
        udp.read()
    assert udp.stale and udp.status()["stale"]
    udp.close()


def test_run_target_stops_by_itself(bench):
    start = time.perf_counter()
    stats = run_target(bench, "127.0.0.1", 0, duration_s=0.1)
    assert time.perf_counter() - start < 1.0
    assert 50 <= stats.ticks <= 101 and stats.frames_sent == 0 and stats.console is None  # no console came
    assert stats.as_dict()["ticks"] == stats.ticks


def test_emulate_target_command_line(capsys):
    assert main_emulate(["--port", "0", "--duration-s", "0.1"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("emulate-target: listening on udp://127.0.0.1:")
    assert out[-1].startswith("emulate-target: stopped after") and "ticks" in out[-1]


@pytest.mark.parametrize(
    ("argv", "reason"),
    [
        (["--port", "0", "--drop-fraction", "1.5"], "drop_fraction"),
        (["--port", "0", "--set", "valve.colour=red"], "valve.colour"),
        (["--port", "70000"], "port"),
        (["--port", "0", "--duration-s", "-1"], "--duration-s"),
    ],
)
def test_emulate_target_refuses_bad_options_in_one_line(capsys, argv, reason):
    assert main_emulate(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("loadsim emulate-target: ") and err.count("\n") == 1 and reason in err


def _delayed(command_ticks: int, measurement_ticks: int):
    return load_bench(
        BENCHES / "metu-2014.yaml", [f"io.command_delay_ticks={command_ticks}", f"io.measurement_delay_ticks={measurement_ticks}"]
    )


@pytest.mark.parametrize(("command_ticks", "measurement_ticks", "loop_ticks"), [(0, 0, 1), (1, 0, 1), (3, 2, 5)])
def test_the_probe_measures_the_emulated_loop_delay(command_ticks, measurement_ticks, loop_ticks):
    """The contract's one tick is the least; the emulator pads the command to the configured
    delay and ages the readings; the probe counts the sum in target ticks."""
    with emulated(_delayed(command_ticks, measurement_ticks)) as emulator:
        assert (emulator.command_delay_ticks, emulator.measurement_delay_ticks) == (max(command_ticks, 1), measurement_ticks)
        result = probe_target(_delayed(0, 0), emulator.url, commands=500)
    assert result["acknowledged"] > 400
    # The least is structural; the median too, unless the host held the probe up for most ticks.
    assert result["loop_delay_ticks"]["min"] == loop_ticks
    assert result["loop_delay_ticks"]["median"] == loop_ticks
    assert result["round_trip_ms"]["p50"] == pytest.approx(loop_ticks * PERIOD_S * 1e3, abs=0.9)
    stats = emulator.stats
    assert stats.answers > 400 and stats.answer_latency_us["p50"] < PERIOD_S * 1e6
    assert stats.late_answers < 0.25 * stats.answers


def test_the_emulator_delays_the_valve_command_and_ages_the_readings_exactly(bench):
    """Command delay 3, measurement delay 2, through loopback: every switch of the valve
    command reaches the plant 3 target ticks after the frame it answered (never sooner), and
    the readings in frame j are those of tick j - 2 of the very model the target runs."""
    commands = ([0.3] * 25 + [-0.3] * 25) * 8
    sequences = []
    with emulated(_delayed(3, 2), trace=True) as emulator, UdpBench(bench, emulator.url) as udp:
        udp.configure(0.0, 0.0)
        readings = run_ticks(udp, commands, sequences=sequences)
        status = udp.status()
    assert status["loop_delay_ticks"] == 5 and status["model_loop_delay_ticks"] == 0  # the console's bench says none
    applied = {sequence: command_v for sequence, command_v, _, _ in emulator.applied if sequence}
    lags = []
    for k in range(1, len(commands)):
        if commands[k] != commands[k - 1]:
            first = next(s for s in sorted(applied) if s > sequences[k] and abs(applied[s] - commands[k]) < 1e-6)  # f32 on the wire
            lags.append(first - sequences[k])
    assert min(lags) == 3 and float(np.median(lags)) == 3.0, lags
    # Replaying what was applied through the undelayed model gives the readings of each tick.
    replay = SimulatedBench(bench)
    replay.configure(0.0, 0.0)
    at_tick = {}
    for sequence, command_v, setpoint_mm, speed_mm_s in emulator.applied:
        reading = replay.read()
        if sequence:
            at_tick[sequence] = reading.copy()
        replay.write(command_v, setpoint_mm, speed_mm_s, True)
    aged = np.array([at_tick[s - 2] for s in sequences])
    assert np.all(np.abs(readings[:, [LOAD_POSITION, TEST_POSITION]] - aged[:, [LOAD_POSITION, TEST_POSITION]]) <= 1e-9)
    assert np.ptp(readings[:, LOAD_POSITION]) > 0.1  # the valve moved the piston (0.35 mm seen)


def test_probe_target_command_line(capsys):
    with emulated(_delayed(2, 1)) as emulator:
        from loadsim.cli.main import main

        assert main(["probe-target", emulator.url.removeprefix("udp://"), "--commands", "300", "--set", "io.command_delay_ticks=3"]) == 0
    out = capsys.readouterr().out
    assert "loop delay (command + measurement): 3 ticks = 3 ms" in out
    assert "--set io.command_delay_ticks=3 --set io.measurement_delay_ticks=0" in out
    assert "The bench now says 3 + 0 = 3 ticks: it matches." in out


def test_probe_target_without_a_target_is_one_line(capsys):
    from loadsim.cli.main import main

    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))
    try:
        assert main(["probe-target", f"udp://127.0.0.1:{silent.getsockname()[1]}"]) == 2
    finally:
        silent.close()
    err = capsys.readouterr().err
    assert err.startswith("loadsim probe-target: I/O target") and "did not answer" in err and err.count("\n") == 1
