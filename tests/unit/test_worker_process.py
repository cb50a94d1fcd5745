"""`loadsim worker` as a process: commanded over its socket, streaming into its ring."""

import contextlib
import subprocess
import sys
import time

import numpy as np
import pytest

from loadsim.analysis.predict import predict
from loadsim.physics.bench import load_bench
from loadsim.profiles import load_profile
from loadsim.runtime.channel import ChannelError, WorkerClient, WorkerInternalError
from loadsim.runtime.journal import read_journal
from loadsim.runtime.ring import TraceRing
from loadsim.runtime.status import WorkerStatus
from tests.conftest import BENCHES, REPO

FOUR_KHZ = "controller.period_s=0.00025"


def _wait(predicate, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


@contextlib.contextmanager
def _worker_process(tmp_path, *overrides: str):
    """A `loadsim worker` process with a short heartbeat timeout and these bench overrides."""
    socket_path = tmp_path / "worker.sock"
    ring = f"loadsim-test-{int(time.time() * 1e6)}"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "loadsim.cli.main",
            "worker",
            "--socket",
            str(socket_path),
            "--journal-dir",
            str(tmp_path / "journals"),
            "--ring",
            ring,
            "--exit-when-orphaned",
            *(arg for override in ("interlocks.heartbeat_timeout_s=0.3", *overrides) for arg in ("--set", override)),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait(lambda: socket_path.exists() or process.poll() is not None, 120, "the worker socket")
        assert process.poll() is None, process.stderr.read()
        yield process, socket_path, ring, tmp_path / "journals"
    finally:
        if process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()


@pytest.fixture
def worker_process(tmp_path):
    with _worker_process(tmp_path) as started:
        yield started


@pytest.fixture
def worker_process_4khz(tmp_path):
    with _worker_process(tmp_path, FOUR_KHZ) as started:
        yield started


def _short(duration_s: float):
    """The thesis 3 kN 5 Hz loading, ``duration_s`` long with short fades."""
    profile = load_profile(REPO / "profiles" / "thesis" / "loading-3kn-5hz.yaml")
    return profile.model_copy(
        update={"reference": [profile.reference[0].model_copy(update={"duration_s": duration_s})], "fade_in_s": 0.2, "fade_out_s": 0.2}
    )


def test_a_run_over_the_socket_streams_into_the_ring(worker_process):
    _process, socket_path, ring_name, journals = worker_process
    client = WorkerClient(socket_path)
    assert client.request("hello", supervisor=True)["state"] == "idle"
    short = _short(1.0)
    started = client.request("start", run={"profile": short.model_dump(mode="json"), "run_id": "socket-run"})
    assert started == {"state": "running", "run_id": "socket-run"}
    with pytest.raises(ChannelError, match="cannot start while running"):
        client.request("start", run={"profile": short.model_dump(mode="json")})
    ring = TraceRing.attach(ring_name)
    try:
        seen = _wait(lambda: client.request("heartbeat") and ring.written > 200 and ring.written, 30, "rows in the ring")
        ticks, _rows, _cursor, lost = ring.read_since(0)
        assert lost == 0 and len(ticks) >= seen and list(ticks[:3]) == [0, 1, 2]
        _wait(lambda: client.request("heartbeat")["state"] == "idle", 30, "the run to end")
    finally:
        ring.close()
    status = WorkerStatus.model_validate(client.request("status"))  # the contract, over the real channel
    assert status.state == "idle" and status.run is None and status.valve_enabled is False
    assert status.last_run.run_id == "socket-run" and status.last_run.end_state == "done" and status.last_run.cause is None
    assert status.last_run.rows > status.last_run.profile_samples and status.last_run.timing.ticks > 0
    contents = read_journal(journals / "socket-run.journal")
    assert contents.trailer["end_state"] == "done" and contents.contiguous
    client.close()


def test_a_4_khz_run_paced_live_equals_its_4_khz_prediction(worker_process_4khz):
    """At period_s 0.25 ms the worker paces the simulated bench live at 4 kHz (a 3 s run takes
    its 3 s, periods 250 us apart) and its record equals the 4 kHz prediction sample for
    sample; the run reports its late ticks (woken over 0.5 ms late)."""
    _process, socket_path, _ring, journals = worker_process_4khz
    bench = load_bench(BENCHES / "metu-2014.yaml", [FOUR_KHZ])
    profile = _short(3.0)
    expected = predict(bench, profile)
    client = WorkerClient(socket_path)
    assert client.request("hello", supervisor=True)["period_s"] == 0.00025
    began = time.monotonic()
    client.request("start", run={"profile": profile.model_dump(mode="json"), "run_id": "four-khz"})
    _wait(lambda: client.request("heartbeat")["state"] == "idle", 60, "the run to end")
    elapsed_s = time.monotonic() - began
    last = WorkerStatus.model_validate(client.request("status")).last_run
    client.close()
    assert last.end_state == "done" and last.profile_samples == len(expected) == 12_001
    assert elapsed_s >= 3.0  # paced, not run as fast as possible
    timing = last.timing
    assert timing.ticks >= last.rows - 1 and isinstance(timing.late_ticks, int)  # all but the tick that ends it
    assert timing.period_jitter_us.p50 < 100.0  # periods of 250 us (1 kHz would be 750 us off)
    contents = read_journal(journals / "four-khz.journal")
    assert contents.header["period_s"] == 0.00025 and contents.trailer["timing"]["late_ticks"] == timing.late_ticks
    record = contents.record(0.00025)
    np.testing.assert_array_equal(record.samples[: len(expected)], expected.samples)
    print(f"4 kHz live run: {timing.late_ticks} late of {timing.ticks} ticks, jitter p99 {timing.period_jitter_us.p99:.1f} us")


def test_a_lost_supervisor_unloads_and_the_worker_exits(worker_process):
    process, socket_path, _, journals = worker_process
    client = WorkerClient(socket_path)
    client.request("hello", supervisor=True)
    profile = load_profile(REPO / "profiles" / "thesis" / "loading-3kn-5hz.yaml")
    client.request("start", run={"profile": profile.model_dump(mode="json"), "run_id": "orphan"})
    time.sleep(0.5)
    client.close()  # the supervisor vanishes mid-run without a word
    process.wait(timeout=30)
    contents = read_journal(journals / "orphan.journal")
    assert contents.trailer["end_state"] == "tripped"
    assert contents.trailer["cause"]["cause"] == "lost_supervisor"
    assert abs(contents.record(0.001).channel("force_ref_n")[-1]) < 1.0


def test_any_supervisor_command_counts_as_a_heartbeat(worker_process):
    """A supervisor's commands show it alive (a long start holds its heartbeats back); once it
    says nothing at all, the heartbeat interlock still orphans the worker, which exits."""
    process, socket_path, _, _ = worker_process
    client = WorkerClient(socket_path)
    client.request("hello", supervisor=True)
    deadline = time.monotonic() + 1.0  # over three heartbeat timeouts (0.3 s) of status requests only
    while time.monotonic() < deadline:
        assert client.request("status")["state"] == "idle"
        time.sleep(0.05)
    assert process.poll() is None
    _wait(lambda: process.poll() is not None, 10, "the orphaned worker to exit")
    client.close()


def test_a_command_handler_that_raises_is_an_internal_error_logged_once_with_its_traceback(worker_process):
    process, socket_path, _ring, _journals = worker_process
    client = WorkerClient(socket_path)
    with pytest.raises(ChannelError, match="unexpected keyword argument 'force'"):
        client.request("arm", force=1.0)  # a wrong argument is the caller's mistake: a refusal
    with pytest.raises(WorkerInternalError, match=r"internal error in the worker: arm: TypeError: float\(\) argument"):
        client.request("arm", force_n=[1.0])  # float([1.0]) inside the handler: a bug, not a refusal
    assert client.request("status")["state"] == "idle"  # the worker goes on, the bench untouched
    client.close()
    process.terminate()
    _output, log = process.communicate(timeout=30)
    assert log.count("Traceback (most recent call last)") == 1, log
    assert "ERROR loadsim.worker: command arm failed" in log and "TypeError: float() argument" in log
