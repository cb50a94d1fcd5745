"""The streamed virtual load: its schema, its frames (kept, dropped, counted), staleness, and
worker runs fed by a sender on loopback that prediction replays sample for sample."""

import math
import socket
import time

import numpy as np
import pytest
from pydantic import ValidationError

from loadsim.analysis.predict import predict
from loadsim.bench.simulated import SimulatedBench
from loadsim.profiles import Profile
from loadsim.runtime.external_load import FRAME, FRAME_MAGIC, LoadFault, LoadRefused, Replayed, open_external
from loadsim.runtime.journal import read_journal
from loadsim.runtime.stream_sender import StreamSender
from loadsim.runtime.worker import Worker
from loadsim.server.errors import Invalid
from loadsim.server.profiles import prediction
from tests.virtual_loads import free_udp_port, stream_profile

TABLE = {"carries": "condition", "position_mm": [-6, 0, 6], "force_n": [[-600, 0, 600], [-1800, 0, 1800]], "condition": [0, 10]}


@pytest.mark.parametrize(
    ("change", "loc", "reason"),
    [
        ({"port": 80}, ("virtual_load", "port"), "greater than or equal to 1024"),
        ({"position_mm": [0, 1]}, ("virtual_load", "condition"), "carries the force has no table"),
        ({"carries": "condition"}, ("virtual_load", "condition"), "needs a table"),
        ({**TABLE, "condition": [0]}, ("virtual_load", "condition"), "has 1 values for 2 rows"),
        ({**TABLE, "condition": [10, 0]}, ("virtual_load", "condition"), "strictly increasing"),
        ({"stale_after_s": 0}, ("virtual_load", "stale_after_s"), "greater than 0"),
    ],
)
def test_schema_errors_name_the_field(change, loc, reason):
    with pytest.raises(ValidationError) as caught:
        body = stream_profile(5000)
        body["virtual_load"].update(change)
        Profile.model_validate(body)
    errors = {tuple(error["loc"]): error["msg"] for error in caught.value.errors()}
    assert loc in errors and reason in errors[loc], errors


def _stream(port: int, **load):
    return open_external(Profile.model_validate(stream_profile(port, **load)).virtual_load, 0.001)


def test_frames_newest_kept_duplicates_and_out_of_order_dropped_and_counted():
    port = free_udp_port()
    stream = _stream(port)
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
            for sequence, value in ((1, 10.0), (3, 30.0), (2, 20.0), (3, 31.0)):
                out.sendto(FRAME.pack(FRAME_MAGIC, sequence, 0.0, value), ("127.0.0.1", port))
            out.sendto(b"not a frame", ("127.0.0.1", port))
            out.sendto(FRAME.pack(b"XXXX", 9, 0.0, 1.0), ("127.0.0.1", port))
            time.sleep(0.02)
            assert stream.evaluate(0.0, 0.0, 0.0, 0.0) == 30.0  # the newest of those kept
            out.sendto(FRAME.pack(FRAME_MAGIC, 4, 0.0, 40.0), ("127.0.0.1", port))
            time.sleep(0.02)
            assert stream.evaluate(0.0, 0.0, 0.0, 0.001) == 40.0
        info = stream.info()
    finally:
        stream.close()
    assert (info["frames"], info["dropped"], info["malformed"], info["lost"]) == (3, 2, 2, 1)
    assert info["late"] == 1 and info["max_gap_s"] >= 0.015  # frame 4 came 20 ms after frame 3


def test_a_silent_stream_is_stale():
    stream = _stream(free_udp_port(), stale_after_s=0.05)
    try:
        assert stream.evaluate(0.0, 0.0, 0.0, 0.0) == 0.0  # no frame yet: no force
        time.sleep(0.06)
        with pytest.raises(LoadFault, match=r"is stale: no frame for 0\.0\d+ s \(since the run's first tick"):
            stream.evaluate(0.0, 0.0, 0.0, 0.06)
    finally:
        stream.close()


def test_a_stream_cannot_be_predicted_before_it_runs(bench):
    profile = Profile.model_validate(stream_profile(5000))
    with pytest.raises(LoadRefused, match="not known before it runs") as caught:
        open_external(profile.virtual_load, 0.001, predicting=True)
    assert caught.value.field == ("model",)
    with pytest.raises(Invalid) as refused:  # the console's prediction: a 422 naming the field
        prediction(bench, profile)
    assert refused.value.loc == ["body", "profile", "virtual_load", "model"]


def test_a_port_in_use_is_refused_naming_the_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        with pytest.raises(LoadRefused) as caught:
            _stream(taken.getsockname()[1])
    assert caught.value.field == ("port",) and "cannot listen" in caught.value.reason


def _paced_run(worker: Worker, body: dict, limit_ticks: int, sender: StreamSender):
    """Start a run of ``body``, then the sender, and tick the worker at about its period until
    the run ends (the sender after the start: the tick's first compilation holds the GIL)."""
    run_id = worker.command("start", {"run": {"profile": body}})["run_id"]
    sender.start()
    start = time.monotonic()
    for k in range(limit_ticks):
        if worker.run is None:
            break
        worker.tick()
        delay_s = start + (k + 1) * worker.period_s - time.monotonic()
        if delay_s > 0:
            time.sleep(delay_s)
    return run_id


@pytest.mark.parametrize("load", [{}, TABLE], ids=["force", "condition"])
def test_a_streamed_run_is_replayed_by_prediction_sample_for_sample(bench, tmp_path, load):
    """The worker reads the sender's frames each tick (a 2 Hz force, or a condition from 0 to
    10 scheduling the table); prediction fed the values the run recorded gives its record."""
    port = free_udp_port()
    body = stream_profile(port, duration_s=2.0, **load)
    profile = Profile.model_validate(body)
    value = (lambda t: 400 * math.sin(2 * math.pi * 2 * t)) if not load else (lambda t: 5 * t)
    sender = StreamSender(port, value, duration_s=30.0, repeat_every=97)
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    try:
        run_id = _paced_run(worker, body, 10_000, sender)
    finally:
        sender.stop()
    summary = worker.last_run
    assert summary["end_state"] == "done", summary["cause"]
    stats = summary["virtual_load"]
    assert stats["model"] == "stream" and stats["frames"] > 1000 and stats["dropped"] >= 10
    record = read_journal(tmp_path / f"{run_id}.journal").record(bench.controller.period_s)
    samples = summary["profile_samples"]
    received = record.channel("virtual_load_input")[:samples]
    assert np.ptp(received) > (500 if not load else 5)  # the stream's values reached the load
    expected = predict(bench, profile, Replayed(received))
    np.testing.assert_array_equal(record.samples[:samples], expected.samples)
    if load:  # the condition (5 t) schedules the table: its stiffness grows from 100 N/mm at 0 to 300 at 10
        x_mm = record.channel("test_position_mm")[0] - record.channel("test_position_mm")[:samples]
        stiffness = record.channel("virtual_load_n")[:samples] / np.where(np.abs(x_mm) > 1, x_mm, np.nan)
        early, late = np.nanmedian(stiffness[250:1000]), np.nanmedian(stiffness[1000:2000])
        assert 120 < early < 200 and 200 < late < 300


def test_a_stream_that_stops_unloads_the_run_as_stale(bench, tmp_path):
    port = free_udp_port()
    sender = StreamSender(port, lambda t: 300.0, duration_s=1.0)
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    try:
        _paced_run(worker, stream_profile(port, duration_s=3.0, stale_after_s=0.1), 10_000, sender)
    finally:
        sender.stop()
    summary = worker.last_run
    assert summary["end_state"] == "tripped"
    assert summary["cause"]["cause"] == "virtual_load" and "is stale" in summary["cause"]["message"]
    assert 0.9 < summary["cause"]["values"]["time_s"] < 1.6
    assert not worker.status().valve_enabled
