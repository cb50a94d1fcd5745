"""InterlockMonitor.check on crafted readings: each interlock fires at exactly the right tick."""

from __future__ import annotations

import math

import numpy as np
import pytest

from loadsim.errors import ConfigError
from loadsim.physics import sensors as s
from loadsim.physics.bench import Interlocks, load_bench
from loadsim.runtime.interlocks import RUN_LIMIT_KEYS, InterlockMonitor, LimitError, tightened
from tests.conftest import BENCHES

SUPPLY_MPA = 12.0  # the shipped bench


def bench_with(*overrides: str):
    return load_bench(BENCHES / "metu-2014.yaml", list(overrides))


class Feed:
    """Healthy, slightly changing readings (so nothing looks stuck) fed tick by tick."""

    def __init__(self, monitor: InterlockMonitor):
        self.monitor = monitor
        self.tick = 0

    @staticmethod
    def reading(tick: int, **values: float) -> np.ndarray:
        r = np.zeros(s.READINGS)
        wiggle = 0.5 * ((tick % 7) - 3)  # never equal on consecutive ticks
        r[s.FORCE] = 2000.0 + wiggle
        r[s.SPOOL] = 0.01
        r[s.LOAD_POSITION] = 1.0
        r[s.TEST_POSITION] = 0.0
        r[s.PRESSURE_A] = 6.0 + 0.001 * wiggle
        r[s.PRESSURE_B] = 5.0 - 0.001 * wiggle
        for name, value in values.items():
            r[getattr(s, name.upper())] = value
        return r

    def step(self, reading=None, command_v=0.5, force_ref_n=2000.0, **kwargs):
        if reading is None:
            reading = self.reading(self.tick)
        events = self.monitor.check(self.tick, reading, command_v, force_ref_n, **kwargs)
        self.tick += 1
        return events

    def run(self, ticks: int, **kwargs):
        """Events of ``ticks`` ticks as (tick, event) pairs."""
        out = []
        for _ in range(ticks):
            tick = self.tick
            out += [(tick, e) for e in self.step(**kwargs)]
        return out


def causes(events):
    return [e.cause for e in events]


@pytest.fixture
def feed(bench):
    return Feed(InterlockMonitor(bench))


def test_healthy_readings_raise_nothing(feed):
    """Normal operation well inside every limit raises no event in a second of ticks."""
    assert feed.run(1000) == []


# --- limits on one tick ------------------------------------------------------------------


@pytest.mark.parametrize("force", [17_000.5, -17_000.5, 19_000.0])
def test_force_limit_trips_with_unload(feed, force):
    """|force| above 17 kN trips (either sign) on that very tick, with the unload action and the value."""
    feed.run(5)
    (event,) = feed.step(Feed.reading(5, force=force), force_ref_n=force)
    assert (event.cause, event.action, event.tick, event.trips) == ("force_limit", "unload", 5, True)
    assert event.values == {"force_n": force}


def test_force_at_the_limit_does_not_trip(feed):
    """17 kN exactly is still allowed; the limit is 'above'."""
    assert feed.step(Feed.reading(0, force=17_000.0), force_ref_n=17_000.0) == []


@pytest.mark.parametrize("position", [95.001, -95.001, 99.0])
def test_soft_stroke_trips(feed, position):
    """The load piston beyond +-95 mm (inside the 100 mm half stroke) trips with unload."""
    (event,) = feed.step(Feed.reading(0, load_position=position))
    assert (event.cause, event.action, event.tick) == ("stroke_limit", "unload", 0)
    assert event.values["load_position_mm"] == position
    assert feed.step(Feed.reading(1, load_position=95.0)) == []


@pytest.mark.parametrize("channel", ["pressure_a", "pressure_b"])
def test_pressure_above_supply_plus_margin_trips(feed, channel):
    """A chamber above supply (12 MPa) plus the 1 MPa margin trips with unload; 13 MPa itself does not."""
    assert feed.step(Feed.reading(0, **{channel: SUPPLY_MPA + 1.0})) == []
    (event,) = feed.step(Feed.reading(1, **{channel: SUPPLY_MPA + 1.01}))
    assert (event.cause, event.action, event.tick) == ("pressure_limit", "unload", 1)
    assert event.values["pressure_mpa"] == pytest.approx(13.01)


def test_pressure_margin_is_configurable():
    """The margin comes from the bench: with 0.5 MPa, 12.6 MPa trips."""
    feed = Feed(InterlockMonitor(bench_with("interlocks.pressure_margin_mpa=0.5")))
    assert causes(feed.step(Feed.reading(0, pressure_a=12.6))) == ["pressure_limit"]


@pytest.mark.parametrize("channel", ["force", "spool", "load_position", "load_velocity", "test_position", "pressure_a", "pressure_b"])
def test_nan_on_any_channel_turns_the_valve_off(feed, channel):
    """A NaN on any input is an untrusted sensor: valve_off at once, on that tick."""
    feed.run(3)
    events = feed.step(Feed.reading(3, **{channel: math.nan}))
    assert causes(events)[0] == "sensor_invalid"
    assert events[0].action == "valve_off" and events[0].tick == 3


@pytest.mark.parametrize(
    ("values", "key"),
    [
        ({"force": 20_000.0}, "force_n"),
        ({"force": -20_000.0}, "force_n"),
        ({"pressure_a": 25.0}, "pressure_a_mpa"),
        ({"pressure_b": -1.0}, "pressure_b_mpa"),
    ],
)
def test_out_of_range_sensor_turns_the_valve_off(feed, values, key):
    """A transducer at the end of its range cannot be trusted: sensor_range, valve_off."""
    events = feed.step(Feed.reading(0, **values))
    assert events[0].cause == "sensor_range" and events[0].action == "valve_off"
    assert key in events[0].values


def test_inputs_open_turns_the_valve_off(feed):
    """An open emergency-stop chain raises 'inputs' with valve_off on that tick."""
    feed.run(2)
    (event,) = feed.step(inputs_ok=False)
    assert (event.cause, event.action, event.tick) == ("inputs", "valve_off", 2)


def test_io_lost_turns_the_valve_off(feed):
    """An I/O target that stopped answering is an untrusted sensor."""
    (event,) = feed.step(io_lost=True)
    assert (event.cause, event.action) == ("io_lost", "valve_off")


def test_heartbeat_timeout(feed):
    """A supervisor silent for more than heartbeat_timeout_s (1 s) trips with unload; None means unsupervised."""
    assert feed.step(heartbeat_age_s=1.0) == []
    assert feed.step(heartbeat_age_s=None) == []
    (event,) = feed.step(heartbeat_age_s=1.001)
    assert (event.cause, event.action, event.tick) == ("lost_supervisor", "unload", 2)


def test_actions_are_configurable():
    """Each interlock takes the action the bench configures for it."""
    monitor = InterlockMonitor(bench_with("interlocks.force_action=valve_off", "interlocks.stroke_action=warn"))
    events = monitor.check(0, Feed.reading(0, force=18_000.0, load_position=96.0), 0.0, 18_000.0)
    assert {(e.cause, e.action, e.trips) for e in events} == {("force_limit", "valve_off", True), ("stroke_limit", "warn", False)}


# --- limits held for a time ----------------------------------------------------------------


def first_ticks(pairs, cause):
    return [t for t, e in pairs if e.cause == cause]


def test_saturation_fires_on_the_tenth_saturated_tick():
    """saturation_time_s 0.01 s at 1 ms: the 10th consecutive saturated tick fires, not the 9th."""
    feed = Feed(InterlockMonitor(bench_with("interlocks.saturation_time_s=0.01", "interlocks.saturation_action=unload")))
    feed.run(5)
    assert feed.run(9, command_v=10.0) == []  # ticks 5..13: nine saturated ticks
    (event,) = feed.step(command_v=-10.0)  # tick 14: the tenth (either sign counts)
    assert (event.cause, event.action, event.tick) == ("valve_saturated", "unload", 14)


def test_saturation_count_restarts_when_the_command_leaves_the_limit():
    """One unsaturated tick restarts the count: 9 + 9 saturated ticks do not fire."""
    feed = Feed(InterlockMonitor(bench_with("interlocks.saturation_time_s=0.01", "interlocks.saturation_action=unload")))
    assert feed.run(9, command_v=10.0) == []
    assert feed.run(1, command_v=9.99) == []
    assert feed.run(9, command_v=10.0) == []
    assert first_ticks(feed.run(1, command_v=10.0), "valve_saturated") == [19]


def test_saturation_warns_by_default_once_per_episode(bench):
    """By default saturation only warns, reported once per saturated episode and again after it cleared."""
    feed = Feed(InterlockMonitor(bench))  # saturation_time_s 1 s -> 1000 ticks
    pairs = feed.run(1500, command_v=10.0)
    assert [(t, e.action, e.trips) for t, e in pairs] == [(999, "warn", False)]
    feed.run(1, command_v=0.0)
    pairs = feed.run(1000, command_v=10.0)
    assert first_ticks(pairs, "valve_saturated") == [1501 + 999]


def test_tripping_events_repeat_every_tick():
    """A tripping event is not deduplicated like a warning: it is raised on every tick it holds."""
    feed = Feed(InterlockMonitor(bench_with("interlocks.saturation_time_s=0.003", "interlocks.saturation_action=unload")))
    assert first_ticks(feed.run(6, command_v=10.0), "valve_saturated") == [2, 3, 4, 5]


def test_tracking_error_fires_after_its_time():
    """|ref - force| above 4 kN for tracking_time_s 0.02 s: the 20th consecutive tick trips, not the 19th."""
    feed = Feed(InterlockMonitor(bench_with("interlocks.tracking_time_s=0.02")))
    feed.run(3)
    assert feed.run(19, force_ref_n=6100.0) == []  # force ~2000: error ~4100 N
    (event,) = feed.step(force_ref_n=6100.0)
    assert (event.cause, event.action, event.tick) == ("tracking_error", "unload", 22)
    assert event.values["error_n"] == pytest.approx(4100.0, abs=5)


def test_tracking_error_at_the_limit_and_interrupted_does_not_fire():
    """An error of exactly the limit does not count, and one good tick restarts the count."""
    feed = Feed(InterlockMonitor(bench_with("interlocks.tracking_time_s=0.02")))
    for _ in range(50):
        reading = Feed.reading(feed.tick, force=2000.0)
        assert feed.step(reading, force_ref_n=6000.0) == []  # exactly 4000 N
    assert feed.run(19, force_ref_n=-2100.0) == []
    assert feed.run(1, force_ref_n=2000.0) == []
    assert feed.run(19, force_ref_n=-2100.0) == []


def test_tracking_is_not_checked_without_a_force_reference(bench):
    """force_ref_n None (no force loop: idle, open loop) never raises a tracking error."""
    feed = Feed(InterlockMonitor(bench, tightened(bench.interlocks, {"tracking_time_s": 0.0})))
    assert feed.run(100, force_ref_n=None) == []


def test_tracking_time_zero_trips_on_the_first_tick(bench):
    """A time of 0 s trips on the first violating tick."""
    feed = Feed(InterlockMonitor(bench, tightened(bench.interlocks, {"tracking_time_s": 0.0, "tracking_error_n": 500.0})))
    assert feed.step(force_ref_n=2400.0) == []
    assert causes(feed.step(force_ref_n=2600.0)) == ["tracking_error"]


def test_late_ticks_fire_on_the_nth_consecutive(bench):
    """late_ticks 20: the 20th consecutive late tick trips; an on-time tick restarts the count."""
    feed = Feed(InterlockMonitor(bench))
    assert feed.run(19, late=True) == []
    assert feed.run(1, late=False) == []
    assert feed.run(19, late=True) == []
    (event,) = feed.step(late=True)
    assert (event.cause, event.action, event.tick) == ("late_ticks", "unload", 39)


def test_late_time_is_configurable():
    """late_time_s 3 ms at 1 kHz trips on the third late tick."""
    feed = Feed(InterlockMonitor(bench_with("interlocks.late_time_s=0.003")))
    assert first_ticks(feed.run(3, late=True), "late_ticks") == [2]


# --- the same times at every rate ----------------------------------------------------------

FAULTS = {
    # cause: (one tick of the fault, which holds from tick ``start`` on; the bench's time for it in s)
    "late_ticks": (lambda feed, start: feed.step(late=True), 0.02),
    "tracking_error": (lambda feed, start: feed.step(force_ref_n=7000.0), 0.5),
    "valve_saturated": (lambda feed, start: feed.step(command_v=10.0), 1.0),
    "sensor_stuck": (lambda feed, start: feed.step(Feed.reading(start - 1)), 0.25),  # the value read before
}


@pytest.mark.parametrize("cause", FAULTS)
def test_a_fault_trips_at_the_same_time_in_seconds_at_1_and_4_khz(cause):
    """The same fault, held from 0.1 s on, fires once it has held the bench's time for it, in
    seconds, at 1, 2 and 4 kHz (1, 2 and 4 times the ticks): times convert with the run's period."""
    fault, time_s = FAULTS[cause]
    fired_s = {}
    for period_s in (0.001, 0.0005, 0.00025):
        feed = Feed(InterlockMonitor(bench_with(f"controller.period_s={period_s}")))
        start = round(0.1 / period_s)
        assert feed.run(start) == []
        while not any(e.cause == cause for e in fault(feed, start)):
            assert feed.tick < start + 2 * time_s / period_s, f"{cause} never fired at {period_s} s"
        fired_s[period_s] = (feed.tick - start) * period_s  # the ticks it held, the firing one included
    assert fired_s == pytest.approx(dict.fromkeys(fired_s, time_s), abs=1e-9), fired_s


def test_bench_files_counting_ticks_are_converted_with_their_own_period():
    """Old keys in ticks (late_ticks, io_stale_reads) become the times they meant at the file's period."""
    old = bench_with("interlocks.late_ticks=8", "interlocks.io_stale_reads=4", "controller.period_s=0.00025")
    assert (old.interlocks.late_time_s, old.interlocks.io_stale_s) == pytest.approx((0.002, 0.001))
    assert InterlockMonitor(old).params.late_ticks == 8 and old.ticks_in(old.interlocks.io_stale_s) == 4
    assert "late_ticks" not in old.interlocks.model_dump()


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (("interlocks.late_ticks=3", "interlocks.late_time_s=0.01"), "late_ticks is the old form of interlocks.late_time_s"),
        (("interlocks.io_stale_reads=0",), "io_stale_reads: a whole number of ticks >= 1"),
        (("interlocks.late_ticks=2.5",), "late_ticks: a whole number of ticks >= 1"),
    ],
)
def test_old_tick_keys_that_cannot_be_converted_are_refused(overrides, message):
    with pytest.raises(ConfigError, match=message):
        bench_with(*overrides)


# --- stuck sensors -----------------------------------------------------------------------


def frozen(feed: Feed, channel: int, ticks: int):
    """Feed ``ticks`` ticks in which ``channel`` holds the value it had on the first of them."""
    value = Feed.reading(feed.tick)[channel]
    out = []
    for _ in range(ticks):
        reading = Feed.reading(feed.tick)
        reading[channel] = value
        tick = feed.tick
        out += [(tick, e) for e in feed.step(reading)]
    return out


@pytest.mark.parametrize("channel", [s.FORCE, s.PRESSURE_A, s.PRESSURE_B])
def test_stuck_input_detected_after_sensor_stuck_s(bench, channel):
    """A noisy input frozen from tick T is stuck at T + 0.25 s / 1 ms = T + 250, not a tick earlier."""
    feed = Feed(InterlockMonitor(bench))
    feed.run(10)
    pairs = frozen(feed, channel, 251)  # T = 10
    assert first_ticks(pairs, "sensor_stuck")[:1] == [260]
    event = next(e for _, e in pairs if e.cause == "sensor_stuck")
    assert event.action == "valve_off" and event.values["channel"] == channel


def test_stuck_counter_restarts_when_the_input_moves(bench):
    """A value that changes once in a while is not stuck."""
    feed = Feed(InterlockMonitor(bench))
    assert frozen(feed, s.FORCE, 250) == []  # 249 unchanged ticks
    assert frozen(feed, s.FORCE, 250) == []


def test_stuck_only_on_channels_with_noise():
    """A noiseless input is not told stuck by not changing; the noisy ones still are."""
    feed = Feed(InterlockMonitor(bench_with("sensors.force_noise_std_n=0")))
    assert frozen(feed, s.FORCE, 1000) == []
    pairs = frozen(feed, s.PRESSURE_A, 251)
    assert first_ticks(pairs, "sensor_stuck")[:1] == [1250]


def test_encoders_and_spool_never_stuck(bench):
    """Quantised encoders (no noise) standing still are normal: no stuck event."""
    feed = Feed(InterlockMonitor(bench))
    for channel in (s.LOAD_POSITION, s.TEST_POSITION, s.SPOOL, s.LOAD_VELOCITY):
        assert frozen(feed, channel, 300) == []


def test_stuck_detection_off_with_zero_time():
    """sensor_stuck_s 0 turns stuck detection off."""
    feed = Feed(InterlockMonitor(bench_with("interlocks.sensor_stuck_s=0")))
    assert frozen(feed, s.FORCE, 1000) == []


# --- warnings once per episode -------------------------------------------------------------


def test_warn_reported_once_per_episode_and_again_after_clearing():
    """A warn-only interlock is reported once while it holds, and again when it comes back."""
    feed = Feed(InterlockMonitor(bench_with("interlocks.force_action=warn")))
    over = dict(force=18_000.0)
    pairs = [(t, e) for t in range(5) for e in feed.step(Feed.reading(feed.tick, **over), force_ref_n=18_000.0)]
    assert [(t, e.cause, e.action) for t, e in pairs] == [(0, "force_limit", "warn")]
    assert feed.run(3) == []
    again = feed.step(Feed.reading(feed.tick, **over), force_ref_n=18_000.0)
    assert [(e.cause, e.tick) for e in again] == [("force_limit", 8)]


def test_warnings_are_per_cause():
    """Two warn-only interlocks are each reported once; clearing one re-arms only that one."""
    feed = Feed(InterlockMonitor(bench_with("interlocks.force_action=warn", "interlocks.stroke_action=warn")))
    both = dict(force=18_000.0, load_position=96.0)
    assert sorted(causes(feed.step(Feed.reading(0, **both), force_ref_n=18_000.0))) == ["force_limit", "stroke_limit"]
    assert feed.step(Feed.reading(1, **both), force_ref_n=18_000.0) == []
    assert feed.step(Feed.reading(2, load_position=96.0)) == []  # force cleared, stroke still on
    assert causes(feed.step(Feed.reading(3, **both), force_ref_n=18_000.0)) == ["force_limit"]


def test_event_as_dict_carries_cause_tick_and_values(feed):
    """What a trip latches: cause, action, tick, message and the values that made it fire."""
    (event,) = feed.step(Feed.reading(0, force=17_500.0), force_ref_n=17_500.0)
    d = event.as_dict()
    assert d["cause"] == "force_limit" and d["tick"] == 0 and d["action"] == "unload"
    assert "17000" in d["message"] and d["values"] == {"force_n": 17_500.0}


# --- run limits only tighten -----------------------------------------------------------------


def test_tightened_applies_tighter_limits(bench):
    """Run limits below the bench's take effect; the rest stay the bench's; the bench is unchanged."""
    base = bench.interlocks
    tight = tightened(base, {"force_limit_n": 5000.0, "tracking_error_n": 500.0, "tracking_time_s": 0.1})
    assert (tight.force_limit_n, tight.tracking_error_n, tight.tracking_time_s) == (5000.0, 500.0, 0.1)
    assert tight.soft_stroke_mm == base.soft_stroke_mm and tight.force_action == base.force_action
    assert base.force_limit_n == 17_000.0 and isinstance(tight, Interlocks)


def test_tightened_limits_act_in_the_monitor(bench):
    """A monitor built on tightened limits trips at the run's limit, not the bench's."""
    feed = Feed(InterlockMonitor(bench, tightened(bench.interlocks, {"force_limit_n": 5000.0, "soft_stroke_mm": 50.0})))
    assert causes(feed.step(Feed.reading(0, force=5001.0), force_ref_n=5001.0)) == ["force_limit"]
    assert causes(feed.step(Feed.reading(1, load_position=-50.5))) == ["stroke_limit"]


def test_tightened_accepts_equal_limits(bench):
    """A run limit equal to the bench's is not looser."""
    assert tightened(bench.interlocks, {"force_limit_n": 17_000.0}) == bench.interlocks


@pytest.mark.parametrize("key", RUN_LIMIT_KEYS)
def test_tightened_refuses_looser_limits(bench, key):
    """Any run limit above the bench's is refused, naming the key and the bench's value."""
    bench_value = getattr(bench.interlocks, key)
    with pytest.raises(LimitError, match=rf"limits\.{key}: .* looser than the bench's"):
        tightened(bench.interlocks, {key: bench_value * 1.01 + 0.001})


@pytest.mark.parametrize("key", ["unload_rate_n_per_s", "heartbeat_timeout_s", "late_time_s", "sensor_stuck_s", "force_action", "bogus"])
def test_tightened_refuses_keys_a_run_cannot_set(bench, key):
    """A run cannot change keys outside the run-limit list (e.g. a faster unload or a longer timeout)."""
    with pytest.raises(LimitError, match=rf"limits\.{key}: not a run limit"):
        tightened(bench.interlocks, {key: 1.0})


@pytest.mark.parametrize("value", [-1.0, math.nan, math.inf, "100"])
def test_tightened_refuses_non_numbers_and_negatives(bench, value):
    """Negative, NaN, infinite or non-numeric limits are refused."""
    with pytest.raises(LimitError, match="non-negative number"):
        tightened(bench.interlocks, {"force_limit_n": value})


def test_one_bad_key_refuses_the_whole_set(bench):
    """A single looser limit refuses all of them (nothing partially applied)."""
    with pytest.raises(LimitError):
        tightened(bench.interlocks, {"force_limit_n": 1000.0, "soft_stroke_mm": 99.0})
