"""The real-time worker driven tick by tick: interlocks trip on the right tick and end safe.

A ``FaultyBench`` wraps the simulated bench and injects sensor faults from a chosen tick;
it records everything the worker writes, so the tests can check what the valve was told
on every tick. The simulated bench steps one nominal period per write, so the worker runs
unpaced here: a call to ``worker.tick()`` is one control period.
"""

from __future__ import annotations

import gc
import math
import time
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from loadsim.bench.base import BenchIO
from loadsim.bench.simulated import SimulatedBench
from loadsim.channels import SIGNALS, column
from loadsim.physics import sensors as s
from loadsim.physics.bench import BenchConfig, load_bench
from loadsim.physics.plant import X_D, X_P
from loadsim.profiles import Profile, sample_profile
from loadsim.runtime import worker as worker_module
from loadsim.runtime.journal import read_journal
from loadsim.runtime.loop import run_paced
from loadsim.runtime.ring import TraceRing
from loadsim.runtime.status import LastRun
from loadsim.runtime.worker import UNLOADED_FORCE_N, CommandError, Worker
from tests.conftest import BENCHES

RATE = 20_000.0  # the shipped bench's unload_rate_n_per_s


# --- the faulty bench ------------------------------------------------------------------------


class FaultyBench(BenchIO):
    """The simulated bench with faults injected into its readings from a given tick.

    ``inject(kind, ...)`` takes effect from the next ``read`` (the worker's next tick):
    ``nan`` (channel reads NaN), ``stuck`` (channel holds the value it reads on that tick),
    ``offset`` (value added), ``set`` (channel reads value), ``estop`` (inputs_ok False),
    ``raise`` (read raises). ``ticks`` limits the fault to that many ticks.
    """

    def __init__(self, bench: BenchConfig):
        self.sim = SimulatedBench(bench)
        self.reads = 0  # read() calls so far; the worker's tick number is reads - 1
        self.readings: list[np.ndarray] = []
        self.writes: list[tuple[int, float, float, float, bool]] = []  # (tick, command_v, setpoint, speed, enabled)
        self.safe_ticks: list[int] = []
        self.configures: list[tuple[float, float]] = []
        self._fault: dict | None = None
        self._estop = False
        self.raised_at: int | None = None

    def inject(self, kind: str, channel: int = s.FORCE, value: float = 0.0, ticks: int | None = None) -> int:
        """Fault from the next tick on; returns that tick."""
        self._fault = {"kind": kind, "channel": channel, "value": value, "from": self.reads, "ticks": ticks, "held": None}
        return self.reads

    def clear(self) -> None:
        self._fault = None

    def _active(self, tick: int) -> dict | None:
        f = self._fault
        if f is None or tick < f["from"] or (f["ticks"] is not None and tick >= f["from"] + f["ticks"]):
            return None
        return f

    @property
    def inputs_ok(self) -> bool:  # read by the worker after read() in the same tick
        return not self._estop

    def configure(self, force_n: float, test_position_mm: float) -> None:
        self.configures.append((force_n, test_position_mm))
        self.sim.configure(force_n, test_position_mm)

    def read(self) -> np.ndarray:
        tick = self.reads
        self.reads += 1
        reading = self.sim.read().copy()
        f = self._active(tick)
        self._estop = f is not None and f["kind"] == "estop"
        if f is not None:
            c = f["channel"]
            if f["kind"] == "raise":
                self._fault = None  # once
                self.raised_at = tick
                raise RuntimeError("I/O read failed (injected)")
            if f["kind"] == "nan":
                reading[c] = math.nan
            elif f["kind"] == "stuck":
                if f["held"] is None:
                    f["held"] = reading[c]
                reading[c] = f["held"]
            elif f["kind"] == "offset":
                reading[c] += f["value"]
            elif f["kind"] == "set":
                reading[c] = f["value"]
        self.readings.append(reading.copy())
        return reading

    def write(self, command_v: float, setpoint_mm: float, setpoint_speed_mm_s: float, valve_enabled: bool) -> None:
        self.writes.append((self.reads - 1, float(command_v), float(setpoint_mm), float(setpoint_speed_mm_s), bool(valve_enabled)))
        self.sim.write(command_v, setpoint_mm, setpoint_speed_mm_s, valve_enabled)

    def safe(self) -> None:
        self.safe_ticks.append(self.reads - 1)
        self.sim.safe()

    def writes_from(self, tick: int) -> list[tuple[int, float, float, float, bool]]:
        return [w for w in self.writes if w[0] >= tick]


# --- helpers ---------------------------------------------------------------------------------


def bench_with(*overrides: str) -> BenchConfig:
    return load_bench(BENCHES / "metu-2014.yaml", ["test_article.model=rigid", *overrides])


def hold(force_n: float = 2000.0, duration_s: float = 2.0, motion: bool = False) -> Profile:
    data = {"name": "hold", "preload_n": force_n, "reference": [{"type": "hold", "duration_s": duration_s}]}
    if motion:
        data["test_article"] = [{"type": "sine", "duration_s": duration_s, "amplitude": 2.0, "freq_hz": 1.0}]
    return Profile.model_validate(data)


def spec(profile: Profile, run_id: str = "run", limits: dict | None = None, controller: dict | None = None) -> dict:
    return {"profile": profile.model_dump(mode="json"), "controller": controller or {}, "limits": limits or {}, "run_id": run_id}


class Rig:
    """A connected worker on a FaultyBench, journals in a temporary directory."""

    made: ClassVar[list[Rig]] = []

    def __init__(self, bench: BenchConfig, journal_dir: Path, supervised: bool = False):
        Rig.made.append(self)
        self.bench = bench
        self.io = FaultyBench(bench)
        self.dir = journal_dir
        self.worker = Worker(bench, self.io, journal_dir, supervised=supervised)
        self.worker.connect()
        self.start_tick = 0

    def start(self, profile: Profile, run_id: str = "run", **kw) -> dict:
        self.start_tick = self.worker.tick_count
        self.run_id = run_id
        return self.worker.command("start", {"run": spec(profile, run_id, **kw)})

    def ticks(self, n: int, **kw) -> None:
        for _ in range(n):
            self.worker.tick(**kw)

    def tick_until(self, done, limit: int = 20_000) -> int:
        for i in range(limit):
            if done():
                return i
            self.worker.tick()
        raise AssertionError(f"condition not reached in {limit} ticks (state {self.worker.state})")

    def finish(self, limit: int = 20_000) -> dict:
        """Tick until the run has ended; its summary."""
        self.tick_until(lambda: self.worker.run is None, limit)
        return self.worker.last_run

    def journal(self, run_id: str | None = None):
        contents = read_journal(self.dir / f"{run_id or self.run_id}.journal")
        return contents, contents.record()

    def row(self, tick: int) -> int:
        """Journal row of a worker tick of the current run."""
        return tick - self.start_tick


@pytest.fixture(autouse=True)
def _end_runs_left_open():
    """A run left open by a failing test would keep the garbage collector disabled: end it."""
    yield
    for rig in Rig.made:
        if rig.worker.run is not None:
            rig.worker.fail("left open by the test")
    Rig.made.clear()
    assert gc.isenabled()


@pytest.fixture
def rig(rigid_bench, tmp_path) -> Rig:
    return Rig(rigid_bench, tmp_path)


def assert_controlled_unload(rig: Rig, event_row: int, from_n: float, rate: float = RATE) -> None:
    """After ``event_row`` the force reference ramps from ``from_n`` to 0 at ``rate``, the valve
    stays under control during the ramp, and the valve ends disabled with the piston held."""
    _, record = rig.journal()
    ref = record.channel("force_ref_n")[event_row + 1 :]
    period = record.period_s
    # the ramp starts from the last reference applied (on the event's tick or the next one)
    assert from_n - rate * period - 1.0 <= ref[0] <= from_n
    assert np.all(ref <= ref[0])
    ramp = ref[(ref > 0.02 * from_n) & (ref < 0.98 * from_n)]
    assert ramp.size >= 0.9 * from_n / rate / period - 2
    slopes = np.diff(ramp) / period
    assert np.all(slopes < 0)
    assert -np.mean(slopes) == pytest.approx(rate, rel=0.03)
    assert np.all(np.abs(np.diff(ref)) <= rate * period * 1.03)  # never faster than the rate
    assert ref[-1] == 0.0 and np.all(ref[-10:] == 0.0)
    assert abs(record.channel("force_n")[-1]) < UNLOADED_FORCE_N
    # the valve stays enabled during the ramp (controlled, not snapped off) ...
    event_tick = rig.start_tick + event_row
    during = [w for w in rig.io.writes if event_tick < w[0] < rig.start_tick + len(record)]
    assert during and all(w[4] for w in during)
    # ... and is nulled and disabled afterwards, the piston holding
    assert rig.worker.status().valve_enabled is False
    rig.ticks(300)
    after = rig.io.writes[-300:]
    assert all(w[1] == 0.0 and not w[4] for w in after)
    x = rig.io.sim.state[X_P]
    rig.ticks(200)
    assert abs(rig.io.sim.state[X_P] - x) < 0.01  # mm in 0.2 s


def assert_valve_off_at(rig: Rig, tick: int) -> None:
    """From ``tick`` on every write is 0 V with the valve disabled, and the bench was made safe then."""
    writes = rig.io.writes_from(tick)
    assert writes and writes[0][0] == tick
    assert all(w[1] == 0.0 and w[4] is False for w in writes)
    assert tick in rig.io.safe_ticks
    assert rig.io.writes_from(tick - 1)[0][4] is True  # it was enabled until then
    assert rig.worker.status().valve_enabled is False


def assert_tripped(rig: Rig, cause: str, tick: int) -> dict:
    """Latched trip with cause and tick, in status, the run summary and the journal trailer."""
    w = rig.worker
    assert w.state == "tripped"
    assert w.trip is not None and (w.trip.cause, w.trip.tick) == (cause, tick)
    status = w.status()
    assert status.state == "tripped" and status.trip.cause == cause and status.trip.tick == tick
    summary = rig.finish()
    assert summary["end_state"] == "tripped"
    assert summary["cause"]["cause"] == cause and summary["cause"]["tick"] == tick
    contents, _ = rig.journal()
    assert contents.trailer["end_state"] == "tripped" and contents.trailer["cause"]["cause"] == cause
    assert any(e.get("kind") == "interlock" and e["cause"] == cause for e in contents.trailer["events"])
    return summary


# --- each interlock on the running worker ------------------------------------------------------

FAULTS = {
    # name: (inject kwargs, cause, ticks from injection to the trip, safe action)
    "nan_force": (dict(kind="nan", channel=s.FORCE), "sensor_invalid", 0, "valve_off"),
    "nan_pressure": (dict(kind="nan", channel=s.PRESSURE_B), "sensor_invalid", 0, "valve_off"),
    "stuck_force": (dict(kind="stuck", channel=s.FORCE), "sensor_stuck", 250, "valve_off"),
    "force_out_of_range": (dict(kind="set", channel=s.FORCE, value=20_000.0), "sensor_range", 0, "valve_off"),
    "estop": (dict(kind="estop"), "inputs", 0, "valve_off"),
    "force_limit": (dict(kind="offset", channel=s.FORCE, value=15_500.0, ticks=3), "force_limit", 0, "unload"),
    "soft_stroke": (dict(kind="set", channel=s.LOAD_POSITION, value=95.5), "stroke_limit", 0, "unload"),
    "pressure": (dict(kind="set", channel=s.PRESSURE_A, value=13.2), "pressure_limit", 0, "unload"),
}


@pytest.mark.parametrize("name", list(FAULTS))
def test_interlock_trips_on_its_tick_and_makes_safe(rig, name):
    """Each interlock trips in exactly the tick it should, latches its cause in status, summary and
    journal, and takes its safe action: a controlled unload at the configured rate, or the valve
    nulled and disabled at once when the sensors cannot be trusted."""
    fault, cause, delay, action = FAULTS[name]
    rig.start(hold(2000.0, 3.0))
    rig.ticks(200)
    injected = rig.io.inject(**fault)
    trip_tick = injected + delay
    rig.ticks(trip_tick - injected)
    assert rig.worker.trip is None and rig.worker.state == "running"  # not a tick early
    rig.ticks(1)
    assert rig.worker.trip is not None, "did not trip on the expected tick"
    if action == "valve_off":
        assert_valve_off_at(rig, trip_tick)
        summary = assert_tripped(rig, cause, trip_tick)
        assert summary["rows"] == rig.row(trip_tick) + 1  # the run ends in the trip tick
        rig.ticks(200)  # and the valve stays off while tripped
        assert all(w[1] == 0.0 and not w[4] for w in rig.io.writes_from(trip_tick))
    else:
        assert_tripped(rig, cause, trip_tick)
        assert_controlled_unload(rig, rig.row(trip_tick), 2000.0)
    assert rig.worker.state == "tripped"  # latched until reset


@pytest.mark.parametrize("name", ["nan_force", "force_out_of_range", "estop"])
def test_untrusted_sensors_turn_the_valve_off_even_if_configured_to_unload(tmp_path, name):
    """An unload closes the force loop, so it needs healthy sensors: with sensor_action and
    inputs_action set to unload, NaN, out-of-range and e-stop still disable the valve at once."""
    rig = Rig(bench_with("interlocks.sensor_action=unload", "interlocks.inputs_action=unload"), tmp_path)
    fault, cause, _, _ = FAULTS[name]
    rig.start(hold(2000.0, 3.0))
    rig.ticks(100)
    tick = rig.io.inject(**fault)
    rig.ticks(1)
    assert rig.worker.trip.action == "unload"
    assert_valve_off_at(rig, tick)
    assert_tripped(rig, cause, tick)


def test_unload_follows_the_configured_rate(tmp_path):
    """The unload ramps at the bench's unload_rate_n_per_s, here 10 kN/s from 3 kN."""
    rig = Rig(bench_with("interlocks.unload_rate_n_per_s=10000"), tmp_path)
    rig.start(hold(3000.0, 3.0))
    rig.ticks(300)
    tick = rig.io.inject("set", s.LOAD_POSITION, -96.0)
    rig.ticks(1)
    assert_tripped(rig, "stroke_limit", tick)
    assert_controlled_unload(rig, rig.row(tick), 3000.0, rate=10_000.0)


def test_tracking_error_trips_after_its_time(rig):
    """A force reference the bench cannot follow trips once |error| exceeded the run's tightened
    500 N for tracking_time_s, on the very tick the error has lasted that long, then unloads."""
    profile = Profile.model_validate(
        {
            "name": "too fast",
            "preload_n": 1000.0,
            "reference": [
                {"type": "hold", "duration_s": 0.1},
                {"type": "ramp", "duration_s": 0.02, "to": 9000.0},
                {"type": "hold", "duration_s": 1.0},
            ],
        }
    )
    rig.start(profile, limits={"tracking_error_n": 500.0, "tracking_time_s": 0.01})
    assert rig.worker.status().limits.tracking_error_n == 500.0
    rig.tick_until(lambda: rig.worker.trip is not None, 2000)
    reference = sample_profile(profile, rig.bench.controller.period_s).reference
    count, expected = 0, None
    for row, reading in enumerate(rig.io.readings[rig.start_tick :]):
        count = count + 1 if abs(reference[row] - reading[s.FORCE]) > 500.0 else 0
        if count >= 10:
            expected = rig.start_tick + row
            break
    assert expected is not None and rig.row(expected) > 100  # during the fast ramp, not before it
    summary = assert_tripped(rig, "tracking_error", expected)
    assert summary["cause"]["values"]["error_n"] > 500.0
    assert_controlled_unload(rig, rig.row(expected), float(reference[rig.row(expected)]))


def test_valve_saturated_trips_when_configured_to_unload(tmp_path):
    """With saturation_action unload and 5 ms, the 5th consecutive saturated command trips; then unload."""
    rig = Rig(bench_with("interlocks.saturation_action=unload", "interlocks.saturation_time_s=0.005"), tmp_path)
    profile = Profile.model_validate(
        {
            "name": "step",
            "preload_n": 1000.0,
            "reference": [{"type": "hold", "duration_s": 0.1}, {"type": "step", "duration_s": 1.0, "value": 7000.0}],
        }
    )
    rig.start(profile)
    rig.tick_until(lambda: rig.worker.trip is not None, 1000)
    count, expected = 0, None
    for tick, command, *_ in rig.io.writes:
        count = count + 1 if abs(command) >= rig.bench.valve.max_command_v else 0
        if count == 5:
            expected = tick
            break
    assert expected is not None
    summary = assert_tripped(rig, "valve_saturated", expected)
    assert abs(summary["cause"]["values"]["command_v"]) == 10.0
    assert_controlled_unload(rig, rig.row(expected), 8000.0)


def test_saturation_only_warns_by_default(rig):
    """By default a saturated valve is recorded once as a warning and the run goes on to done."""
    profile = Profile.model_validate(
        {
            "name": "step",
            "preload_n": 1000.0,
            "reference": [{"type": "hold", "duration_s": 0.05}, {"type": "step", "duration_s": 0.3, "value": 7000.0}],
        }
    )
    # a saturation of 1 s would be needed to warn; shorten it through the run's limits
    rig.start(profile, limits={"saturation_time_s": 0.003})
    summary = rig.finish()
    assert summary["end_state"] == "done" and rig.worker.trip is None
    warnings = [e for e in summary["events"] if e.get("kind") == "interlock"]
    assert [(e["cause"], e["action"]) for e in warnings] == [("valve_saturated", "warn")]


class FakeTime:
    """Stands in for the ``time`` module inside the worker: a clock the test moves."""

    def __init__(self):
        self.ns = 1_000_000_000

    def perf_counter_ns(self) -> int:
        return self.ns

    def monotonic(self) -> float:
        return self.ns / 1e9


def test_lost_heartbeat_trips_and_unloads(rigid_bench, tmp_path, monkeypatch):
    """A supervised worker whose supervisor stops sending heartbeats trips 'lost_supervisor' on the
    first tick more than heartbeat_timeout_s (1 s) after the last one, and unloads."""
    clock = FakeTime()
    monkeypatch.setattr(worker_module, "time", clock)
    rig = Rig(rigid_bench, tmp_path, supervised=True)
    rig.start(hold(2000.0, 3.0))
    for _ in range(100):  # heartbeats keep it alive: 1 ms per tick
        rig.worker.command("heartbeat")
        clock.ns += 1_000_000
        rig.worker.tick()
    last = rig.worker.heartbeat_ns
    while rig.worker.trip is None:
        assert rig.worker.tick_count < 2000
        clock.ns += 1_000_000
        rig.worker.tick()
    trip_tick = rig.worker.trip.tick
    assert (clock.ns - last) == pytest.approx(1.001e9)  # the first tick over the timeout
    assert rig.worker.trip.values["heartbeat_age_s"] > 1.0
    rig.worker.command("heartbeat")  # a late heartbeat does not undo the trip
    assert rig.worker.state == "tripped"
    assert_tripped(rig, "lost_supervisor", trip_tick)
    assert_controlled_unload(rig, rig.row(trip_tick), 2000.0)


def test_unsupervised_worker_needs_no_heartbeat(rig):
    """Without a supervisor there is no heartbeat interlock: a long run completes."""
    rig.start(hold(2000.0, 1.5))
    assert rig.finish()["end_state"] == "done"


def test_consecutive_late_ticks_trip(rig):
    """late_ticks (20) consecutive late ticks trip on the 20th; one on-time tick restarts the count."""
    rig.start(hold(2000.0, 3.0))
    rig.ticks(100)
    rig.ticks(19, late=True)
    rig.ticks(1)
    rig.ticks(19, late=True)
    assert rig.worker.trip is None
    tick = rig.worker.tick_count
    rig.ticks(1, late=True)
    assert_tripped(rig, "late_ticks", tick)
    assert_controlled_unload(rig, rig.row(tick), 2000.0)


# --- the test article holds after every event -------------------------------------------------


@pytest.mark.parametrize("event", ["stop", "abort", "trip_unload", "trip_valve_off"])
def test_test_article_setpoint_holds_after_the_event(rig, event):
    """Stop, abort or a trip freezes the test article's set-point where it is: the journal's
    test_setpoint_mm is constant from the event on, and the set-point speed written is 0."""
    rig.start(hold(2000.0, 3.0, motion=True))
    rig.ticks(1130)  # mid-motion, set-point moving at ~ -12 mm/s
    moving = rig.io.writes[-1]
    assert abs(moving[3]) > 5.0
    if event in ("stop", "abort"):
        rig.worker.command(event)
        event_tick = rig.worker.tick_count - 1  # the last tick that followed the profile
    else:
        event_tick = rig.io.inject("set", s.LOAD_POSITION, 97.0) if event == "trip_unload" else rig.io.inject("estop")
        rig.ticks(1)
        assert rig.worker.trip.tick == event_tick
    summary = rig.finish()
    assert summary["end_state"] == {"stop": "stopped", "abort": "aborted"}.get(event, "tripped")
    rig.ticks(200)
    _, record = rig.journal()
    setpoint = record.channel("test_setpoint_mm")
    held = setpoint[rig.row(event_tick)]
    assert np.all(setpoint[rig.row(event_tick) :] == held)
    later = rig.io.writes_from(event_tick + 1)
    assert later and all(w[2] == pytest.approx(held, abs=1e-6) and w[3] == 0.0 for w in later)
    assert rig.io.sim.state[X_D] == pytest.approx(held, abs=1e-6)  # the rigid article stands there


# --- ends of a run ---------------------------------------------------------------------------


@pytest.mark.parametrize(("command", "end"), [("stop", "stopped"), ("abort", "aborted")])
def test_stop_and_abort_end_in_a_controlled_unload(rig, command, end):
    """Stop and abort ramp the force down under control, then null and disable the valve; the bench
    returns to idle and the run ends stopped / aborted."""
    rig.start(hold(2500.0, 3.0))
    rig.ticks(300)
    assert rig.worker.command(command)["state"] == "unloading"
    event_row = rig.row(rig.worker.tick_count - 1)
    assert rig.worker.status().run.end_state == end
    summary = rig.finish()
    assert summary["end_state"] == end and summary["cause"] is None
    assert rig.worker.state == "idle" and rig.worker.trip is None
    contents, _ = rig.journal()
    assert contents.trailer["end_state"] == end
    assert_controlled_unload(rig, event_row, 2500.0)


def test_stop_or_abort_of_a_named_run_is_refused_once_it_is_not_running(rig):
    """A stop or abort naming a run acts only on that run; the worker, not the API's cached view, decides."""
    rig.start(hold(2000.0, 1.0))
    rig.ticks(10)
    with pytest.raises(CommandError, match="run other is not running"):
        rig.worker.command("abort", {"run_id": "other"})
    assert rig.worker.state == "running"
    assert rig.worker.command("abort", {"run_id": "run"})["state"] == "unloading"
    assert rig.finish()["end_state"] == "aborted"
    with pytest.raises(CommandError, match="run run is not running"):
        rig.worker.command("stop", {"run_id": "run"})


def test_disarm_closes_the_valve_of_an_armed_bench(rig):
    """Armed with no force held, disarm goes straight to idle with the valve off."""
    rig.worker.command("arm")
    rig.ticks(20)
    assert rig.worker.status().valve_enabled
    assert rig.worker.command("disarm")["state"] == "idle"
    safe_from = len(rig.io.safe_ticks)
    rig.ticks(1)
    assert not rig.worker.status().valve_enabled and safe_from >= 2  # connect, then disarm
    assert rig.io.writes[-1][4] is False and rig.io.writes[-1][1] == 0.0
    assert rig.worker.events[-1]["event"] == "disarm"
    with pytest.raises(CommandError, match="cannot disarm while idle"):
        rig.worker.command("disarm")


def test_disarm_holding_a_force_ramps_it_down_first(rig):
    """Armed holding a force, disarm unloads at the bounded rate before the valve closes."""
    rig.worker.command("arm", {"force_n": 2000.0})
    rig.ticks(300)
    assert rig.worker.command("disarm")["state"] == "unloading"
    ticks = rig.tick_until(lambda: rig.worker.state == "idle")
    assert ticks >= 2000.0 / RATE / rig.worker.period_s - 1  # no faster than the unload rate
    rig.ticks(1)
    assert not rig.worker.status().valve_enabled and rig.io.writes[-1][4] is False
    assert [e["event"] for e in rig.worker.events if e["kind"] == "state"][-2:] == ["unload", "unloaded"]


def test_completed_profile_ends_done(rig):
    """A profile played to its end finishes 'done': every profile sample recorded, then the unload, then idle."""
    profile = hold(2000.0, 0.5)
    rig.start(profile)
    samples = sample_profile(profile, rig.bench.controller.period_s).reference.size
    summary = rig.finish()
    assert summary["end_state"] == "done" and summary["profile_samples"] == samples
    assert summary["rows"] > samples
    assert rig.worker.state == "idle" and not rig.worker.status().valve_enabled
    contents, record = rig.journal()
    assert contents.trailer["end_state"] == "done" and len(record) == summary["rows"]
    assert_controlled_unload(rig, samples - 1, 2000.0)


def test_the_ring_gets_every_tick_under_the_workers_tick_and_a_run_at_its_first_tick(rigid_bench, tmp_path):
    """Idle rows go to the ring (a live view shows the bench before arming) but never to a
    journal; the run's rows are in the ring at worker ticks first_tick + row, equal to the journal's."""
    ring = TraceRing.create(None, 20_000, len(SIGNALS))
    try:
        worker = Worker(rigid_bench, SimulatedBench(rigid_bench), tmp_path, ring=ring)
        worker.connect()
        for _ in range(300):
            worker.tick()
        assert ring.written == 300 and list(tmp_path.iterdir()) == []
        worker.command("start", {"run": spec(hold(2000.0, 0.3), "ringed")})
        first_tick = worker.status().run.first_tick
        assert first_tick == 300
        while worker.run is not None:
            worker.tick()
        summary = worker.last_run
        for _ in range(200):
            worker.tick()
        ticks, rows, _, lost = ring.read_since(0)
        assert lost == 0 and list(ticks) == list(range(worker.tick_count))
        record = read_journal(tmp_path / "ringed.journal").record()
        assert summary["first_tick"] == first_tick and len(record) == summary["rows"]
        np.testing.assert_array_equal(rows[first_tick : first_tick + summary["rows"]], record.samples)
        pressure = rows[:first_tick, column("pressure_a_mpa")]
        assert np.all(np.isfinite(pressure)) and np.all(pressure > 0)  # the idle bench's signals are live
    finally:
        ring.close()
        ring.unlink()


def test_reset_only_after_the_trip_unload_finished(rig):
    """A trip latches: reset is refused while its unload runs, accepted after it, and clears the trip."""
    with pytest.raises(CommandError, match="cannot reset while idle"):
        rig.worker.command("reset")
    rig.start(hold(2000.0, 3.0))
    rig.ticks(200)
    rig.io.inject("set", s.LOAD_POSITION, 96.0, ticks=1)
    rig.ticks(10)
    assert rig.worker.state == "tripped" and rig.worker.run is not None
    with pytest.raises(CommandError, match="unload is still running"):
        rig.worker.command("reset")
    with pytest.raises(CommandError, match="cannot start while tripped"):
        rig.worker.command("start", {"run": spec(hold(), "other")})
    assert rig.worker.state == "tripped"
    rig.finish()
    assert rig.worker.state == "tripped"
    rig.ticks(50)
    assert rig.worker.state == "tripped"  # still latched: nothing but reset leaves it
    assert rig.worker.command("reset") == {"state": "idle"}
    assert rig.worker.status().trip is None and rig.worker.state == "idle"
    rig.start(hold(1000.0, 0.2), run_id="after-reset")  # the bench can run again
    assert rig.finish()["end_state"] == "done"


def test_trip_while_idle_latches_with_the_valve_off(rig):
    """An interlock (here the e-stop chain) also trips an idle bench: latched, valve off, reset needed."""
    rig.ticks(20)
    tick = rig.io.inject("estop", ticks=5)
    rig.ticks(10)
    assert rig.worker.state == "tripped" and rig.worker.trip.cause == "inputs" and rig.worker.trip.tick == tick
    assert all(w[1] == 0.0 and not w[4] for w in rig.io.writes)
    with pytest.raises(CommandError, match="cannot start while tripped"):
        rig.start(hold())
    assert rig.worker.command("reset") == {"state": "idle"}


def test_trip_during_a_stop_unload_latches_and_keeps_ramping(rig):
    """A trip during an operator stop's unload latches (state tripped, cause in status) and the ramp
    goes on from where it was, not from the start."""
    rig.start(hold(2000.0, 3.0))
    rig.ticks(200)
    rig.worker.command("stop")
    rig.ticks(20)
    tick = rig.io.inject("set", s.LOAD_POSITION, 96.0, ticks=1)
    rig.ticks(1)
    assert rig.worker.state == "tripped" and rig.worker.status().trip.cause == "stroke_limit"
    assert rig.worker.status().trip.tick == tick
    rig.finish()
    _, record = rig.journal()
    ref = record.channel("force_ref_n")[200:]
    assert np.all(np.diff(ref) <= 0.0) and ref[-1] == 0.0
    assert rig.worker.state == "tripped" and not rig.worker.status().valve_enabled


def test_start_while_running_is_refused(rig):
    """A second start while a run is in progress is refused with the reason; the run goes on."""
    rig.start(hold(2000.0, 0.5))
    rig.ticks(50)
    with pytest.raises(CommandError, match="cannot start while running"):
        rig.worker.command("start", {"run": spec(hold(), "second")})
    assert rig.worker.state == "running" and rig.worker.run.spec.run_id == "run"
    assert not (rig.dir / "second.journal").exists()
    assert rig.finish()["end_state"] == "done"


@pytest.mark.parametrize(
    ("limits", "match"),
    [
        ({"force_limit_n": 20_000.0}, "looser than the bench's"),
        ({"soft_stroke_mm": 99.0, "force_limit_n": 5000.0}, "looser than the bench's"),
        ({"unload_rate_n_per_s": 50_000.0}, "not a run limit"),
        ({"heartbeat_timeout_s": 5.0}, "not a run limit"),
    ],
)
def test_start_with_looser_limits_changes_nothing(rig, limits, match):
    """A run whose limits would loosen the bench's is refused before anything happens: still idle,
    valve disabled, the bench's limits in force, no journal written, nothing configured."""
    before = rig.worker.status().limits
    with pytest.raises(CommandError, match=match):
        rig.start(hold(), run_id="loose", limits=limits)
    assert rig.worker.state == "idle" and rig.worker.run is None
    assert rig.worker.status().valve_enabled is False
    assert rig.worker.status().limits == before
    assert list(rig.dir.iterdir()) == []
    assert rig.io.configures == []
    rig.ticks(10)
    assert all(not w[4] and w[1] == 0.0 for w in rig.io.writes)


def test_invalid_run_spec_is_refused(rig):
    """A malformed run (unknown field) is a CommandError with the reason, not a crash."""
    bad = spec(hold())
    bad["surprise"] = 1
    with pytest.raises(CommandError, match="surprise"):
        rig.worker.command("start", {"run": bad})
    assert rig.worker.state == "idle" and list(rig.dir.iterdir()) == []


def test_duplicate_run_id_leaves_the_first_journal_intact(rig):
    """A run id that already has a journal is refused and the old journal is not touched."""
    rig.start(hold(1000.0, 0.1))
    rig.finish()
    data = (rig.dir / "run.journal").read_bytes()
    with pytest.raises(CommandError, match="run_id has a journal already"):
        rig.start(hold(1000.0, 0.1))
    assert (rig.dir / "run.journal").read_bytes() == data
    assert rig.worker.state == "idle" and rig.worker.run is None


class NoPacer:
    """A pacer that does not wait: every tick on time, no real time spent."""

    def restart(self) -> None:
        pass

    def wait(self, warm=None):
        return 0.001, False


def test_worker_error_in_the_paced_loop_fails_the_run_valve_off(rig):
    """An exception in a tick (the bench's read raising) makes the bench safe at once: the run ends
    'failed' with the error, the valve is off, and the loop goes on answering in the safe state."""
    rig.start(hold(2000.0, 3.0))
    ticks = {"n": 0}

    def should_stop() -> bool:
        ticks["n"] += 1
        if ticks["n"] == 150:
            rig.io.inject("raise")
        return ticks["n"] > 400

    run_paced(rig.worker, should_stop, pacer=NoPacer())
    failing = rig.io.raised_at
    assert failing is not None and rig.io.reads == 400  # the loop went on ticking
    summary = rig.worker.last_run
    assert summary is not None and summary["end_state"] == "failed"
    assert summary["cause"]["cause"] == "worker_error" and "injected" in summary["cause"]["message"]
    assert summary["rows"] == rig.row(failing)  # the failing tick recorded nothing
    assert rig.worker.state == "tripped" and rig.worker.status().valve_enabled is False
    # the failing tick made the bench safe and wrote nothing; every later write is 0 V, disabled
    assert failing in rig.io.safe_ticks
    assert all(w[0] != failing for w in rig.io.writes)
    assert all(w[4] for w in rig.io.writes if w[0] < failing)
    later = rig.io.writes_from(failing)
    assert len(later) == 399 - failing and all(w[1] == 0.0 and not w[4] for w in later)
    contents, _ = rig.journal()
    assert contents.trailer["end_state"] == "failed"
    assert rig.worker.command("status")["state"] == "tripped"  # still answering
    assert rig.worker.command("reset") == {"state": "idle"}


def test_worker_fail_ends_the_run_failed(rig):
    """Worker.fail (any worker error) disables the valve at once and ends the run failed."""
    rig.start(hold(2000.0, 3.0))
    rig.ticks(100)
    rig.worker.fail("boom")
    assert rig.worker.last_run["end_state"] == "failed" and rig.worker.last_run["cause"]["message"] == "boom"
    rig.ticks(5)
    assert all(w[1] == 0.0 and not w[4] for w in rig.io.writes_from(100))


# --- bumpless controller change ----------------------------------------------------------------


def max_step_around_switch(bench: BenchConfig, tmp_path: Path, controller: dict, switch_row: int = 400):
    rig = Rig(bench, tmp_path)
    profile = Profile.model_validate(
        {"name": "sine", "preload_n": 2000.0, "reference": [{"type": "sine", "duration_s": 1.0, "amplitude": 1000.0, "freq_hz": 5.0}]}
    )
    rig.start(profile)
    rig.ticks(switch_row)
    reply = rig.worker.command("set_controller", {"controller": controller})
    assert rig.finish()["end_state"] == "done"
    _, record = rig.journal()
    du = np.abs(np.diff(record.channel("command_v")))
    return reply, du[switch_row - 2 : switch_row + 100].max(), du[100 : switch_row - 2].max()


def test_controller_change_mid_run_is_bumpless(tmp_path):
    """Switching the reference feedforward off mid-sine (at its steepest) changes the command per
    tick no more than the run changes it anyway; the same switch without the blend would jump."""
    quiet = bench_with("sensors.force_noise_std_n=0", "sensors.pressure_noise_std_mpa=0", "sensors.spool_noise_std_v=0")
    reply, at_switch, typical = max_step_around_switch(quiet, tmp_path / "a", {"reference_ff": {"enabled": False}})
    assert reply["controller"]["reference_ff"]["enabled"] is False
    assert at_switch <= 1.1 * typical
    # control experiment: with an instant blend the same metric sees the bump
    _, bump, typical2 = max_step_around_switch(quiet, tmp_path / "b", {"reference_ff": {"enabled": False}, "blend_time_s": 1e-6})
    assert bump > 5 * typical2


def test_controller_change_with_noise_is_bumpless(rig):
    """On the noisy bench too, a gain change mid-run is no larger a step than the run's own."""
    profile = Profile.model_validate(
        {"name": "sine", "preload_n": 2000.0, "reference": [{"type": "sine", "duration_s": 1.0, "amplitude": 1000.0, "freq_hz": 5.0}]}
    )
    rig.start(profile)
    rig.ticks(400)
    rig.worker.command("set_controller", {"controller": {"reference_ff": {"enabled": False}, "kp_v_per_n": 0.004}})
    rig.finish()
    _, record = rig.journal()
    du = np.abs(np.diff(record.channel("command_v")))
    assert du[398:500].max() <= 1.2 * du[50:398].max()


def test_invalid_controller_change_refused(rig):
    """A controller change that does not validate is refused with the reason and changes nothing."""
    rig.start(hold(2000.0, 0.3))
    rig.ticks(10)
    before = rig.worker.status().controller
    with pytest.raises(CommandError, match="kp_v_per_n"):
        rig.worker.command("set_controller", {"controller": {"kp_v_per_n": -1}})
    assert rig.worker.status().controller == before
    assert rig.finish()["end_state"] == "done"


# --- regressions: bugs found by these tests, fixed ---------------------------------------------


@pytest.mark.parametrize("fault", [dict(kind="nan", channel=s.FORCE), dict(kind="estop")])
def test_untrusted_sensor_during_a_trip_unload_turns_the_valve_off(rig, fault):
    """Once tripped with an unload, a NaN force or an open e-stop chain must still null and disable
    the valve at once: the unload may only close the loop while the sensors are healthy."""
    rig.start(hold(2000.0, 3.0))
    rig.ticks(100)
    rig.io.inject("offset", s.FORCE, 16_000.0, ticks=1)
    rig.ticks(10)
    assert rig.worker.trip.cause == "force_limit"
    bad = rig.io.inject(**fault)
    rig.ticks(5)
    writes = rig.io.writes_from(bad)
    assert all(np.isfinite(w[1]) for w in writes), "NaN volts written to the valve"
    assert all(w[1] == 0.0 and not w[4] for w in writes)


def test_abort_during_an_unload_never_raises_the_force_reference(rig):
    """An abort while a stop is already unloading must not take the force reference back up."""
    rig.start(hold(2000.0, 3.0))
    rig.ticks(100)
    rig.worker.command("stop")
    rig.ticks(50)  # reference now ~1000 N
    rig.worker.command("abort")
    rig.finish()
    _, record = rig.journal()
    ref = record.channel("force_ref_n")[100:]
    assert np.all(np.diff(ref) <= 0.0), f"reference rose by {np.diff(ref).max():.0f} N in one tick"


def test_a_run_start_collects_no_garbage_and_the_collector_rests_during_the_run(rig, monkeypatch):
    """The worker froze its start-up heap when it connected; a start that collected it held the
    loop some 65 ms (50-odd late ticks at every run's start). The start collects nothing, the
    collector is off during the run and on again after it."""
    assert gc.get_freeze_count() > 0
    collections: list[int] = []
    monkeypatch.setattr(gc, "collect", lambda *generation: collections.append(1) or 0)
    rig.start(hold(duration_s=0.05))
    assert collections == [] and not gc.isenabled()
    rig.finish()
    assert gc.isenabled() and collections == []


def test_a_status_between_ticks_leaves_the_tick_bound(rig, monkeypatch):
    """The supervisor asks for the status every heartbeat: it rebinds nothing (a rebind and the
    percentiles' Python loop made it 1 ms, a late tick every heartbeat); an arm rebinds."""
    rebinds: list[int] = []
    bind = rig.worker._bind
    monkeypatch.setattr(rig.worker, "_bind", lambda: rebinds.append(1) or bind())
    rig.start(hold(duration_s=0.05))
    rig.ticks(20)
    rebinds.clear()
    for command in ("status", "heartbeat", "hello"):
        rig.worker.command(command)
    assert rebinds == []
    rig.worker.command("abort")
    assert rebinds == [1]
    rig.finish()


def test_a_runs_end_is_split_the_controller_restored_a_tick_later_or_before_a_command(rig, monkeypatch):
    """The tick that completes the unload ends the run (valve off, the summary, the whole journal;
    its fsync on a thread) but leaves the closed loop's redesign and the rebind, together some
    0.5 ms, to the next tick's ``after_tick``, or to a command that comes before it."""
    designs: list[int] = []
    design = worker_module.design_controller
    monkeypatch.setattr(worker_module, "design_controller", lambda *a, **kw: designs.append(1) or design(*a, **kw))
    for then in ("tick", "command"):
        rig.start(hold(duration_s=0.05), run_id=then)
        designs.clear()
        rig.tick_until(lambda: rig.worker.run is None)
        contents, record = rig.journal()
        assert contents.trailer["end_state"] == "done" and len(record) == rig.worker.last_run["rows"]
        assert rig.worker.status().valve_enabled is False and designs == []
        if then == "tick":
            rig.ticks(1)
        else:
            rig.worker.command("heartbeat")
        assert designs == [1]
        rig.ticks(5)
        assert designs == [1]


def test_the_status_reports_the_last_run_that_ended_each_time(rig):
    """The status keeps the last run's record (made once), and a newer run's end replaces it:
    what it reports is the worker's summary, events apart."""
    assert rig.worker.status().last_run is None
    for run_id in ("first", "second"):
        rig.start(hold(duration_s=0.05), run_id)
        summary = rig.finish()
        last = rig.worker.status().last_run
        assert last.run_id == run_id and rig.worker.status().last_run is last
        assert last == LastRun.model_validate({k: v for k, v in summary.items() if k != "events"})


def test_a_run_started_between_paced_ticks_has_its_first_period_from_the_start(rig, monkeypatch):
    """In the server a start comes between two paced ticks and holds the loop for its own time
    (some 2 ms; 50 ms here): the run's first period begins at its end, as that of a run started
    before the loop (``loadsim run``) does, so the start is not the run's first tick, late."""
    worker, start = rig.worker, Worker._cmd_start
    monkeypatch.setattr(Worker, "_cmd_start", lambda self, run: (start(self, run), time.sleep(0.05))[0])
    ticks = []

    def between_ticks():
        ticks.append(1)
        if len(ticks) == 20:
            worker.command("start", {"run": spec(hold(duration_s=0.05))})

    run_paced(worker, lambda: len(ticks) > 20 and worker.run is None, between_ticks)
    timing = worker.last_run["timing"]
    assert timing["ticks"] > 50 and timing["period_jitter_us"]["max"] < 25_000  # 50 ms and more without


def test_a_controller_change_mid_run_sets_its_field_and_records_as_a_whole_rebind_does(rigid_bench, tmp_path, monkeypatch):
    """A ``set_controller`` during a run points the tick (and its rehearsal's understudy) at the new
    parameters without a whole rebind; the record is the one a whole rebind gives, sample for sample."""
    profile = Profile.model_validate(
        {"name": "sine", "preload_n": 2000.0, "reference": [{"type": "sine", "duration_s": 0.6, "amplitude": 1000.0, "freq_hz": 5.0}]}
    )
    change = {"controller": {"reference_ff": {"enabled": False}, "kp_v_per_n": 0.004}}
    records = {}
    for how in ("field", "whole"):
        worker = Worker(rigid_bench, SimulatedBench(rigid_bench), tmp_path / how)
        worker.connect()
        worker.command("start", {"run": spec(profile, how)})
        for _ in range(300):
            worker.rehearse()
            worker.tick()
        binds: list[int] = []
        if how == "whole":
            monkeypatch.setattr(worker, "_bind_controller", worker._bind)
        else:
            monkeypatch.setattr(worker, "_bind", lambda binds=binds: binds.append(1))
        worker.command("set_controller", change)
        monkeypatch.undo()
        assert binds == []
        while worker.run is not None:
            worker.rehearse()
            worker.tick()
        records[how] = read_journal(tmp_path / how / f"{how}.journal").record()
    for name in ("command_v", "force_n", "force_ref_n"):
        assert np.array_equal(records["field"].channel(name), records["whole"].channel(name))


def test_connect_loads_the_compiled_code_that_commands_call_between_ticks(rigid_bench, tmp_path, monkeypatch):
    """The first stop's unload, controller change and feedforward switch of a worker's life find
    their compiled code loaded at connect: at its first call from Python during a run, its load
    held the loop 7-11 ms. Connect calls each on the worker's own types."""
    called = []

    def spy(module, name):
        compiled = getattr(module, name)
        monkeypatch.setattr(module, name, lambda a: (called.append((name, a.dtype)), compiled(a)))

    spy(worker_module.kernel, "begin_unload")
    spy(worker_module.compensator, "restart")
    worker = Worker(rigid_bench, SimulatedBench(rigid_bench), tmp_path)
    worker.connect()
    assert called == [("begin_unload", worker._k.dtype), ("restart", worker._compensator.dtype)]
    assert worker._set_controller is not None  # the controller change's entry, made for the bound types
