"""A run through the networked I/O path: `loadsim run --io udp://…` against `loadsim emulate-target`."""

import gc
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
import tracemalloc

import numpy as np
import pytest
from numba.core.runtime import _nrt_python as nrt

from loadsim.analysis.records import read_record
from loadsim.bench import base, frame_codec, frames, udp
from loadsim.physics.bench import load_bench
from loadsim.physics.sensors import READING_SIZE
from loadsim.runtime.journal import read_journal
from tests.conftest import BENCHES, REPO
from tests.virtual_loads import fmu_profile

PROFILE = str(REPO / "profiles" / "thesis" / "loading-3kn-5hz.yaml")
CHIRP = str(REPO / "profiles" / "thesis" / "force-tracking-chirp.yaml")
#: Console and target share this 2-core machine with the test runner: the late-tick and
#: lost-I/O interlocks (tested on their own elsewhere) are relaxed so that a host stall of
#: a few tens of milliseconds does not end the run.
LENIENT = ("--set", "interlocks.late_time_s=0.5", "--set", "interlocks.io_stale_s=0.05")


def _as_a_target() -> None:
    """In the emulator's process: its own core (0; the console pins itself to 1) at SCHED_FIFO
    where permitted, as a lab's real-time target has; left as it is otherwise."""
    try:
        os.sched_setaffinity(0, {0})
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(40))
    except (OSError, AttributeError):
        pass


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def target(request):
    """An emulated I/O target on loopback; yields (url, process) and stops it afterwards."""
    port = _free_udp_port()
    extra = getattr(request, "param", [])
    process = subprocess.Popen(
        [sys.executable, "-m", "loadsim.cli.main", "emulate-target", "--port", str(port), "--duration-s", "120", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=_as_a_target,
    )
    assert "listening" in process.stdout.readline()
    yield f"udp://127.0.0.1:{port}", process
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()


def _nrt_counts() -> np.ndarray:
    """numba's runtime: data allocations and frees, meminfo allocations and frees."""
    return np.array(
        [nrt.memsys_get_stats_alloc(), nrt.memsys_get_stats_free(), nrt.memsys_get_stats_mi_alloc(), nrt.memsys_get_stats_mi_free()]
    )


def test_the_udp_tick_path_allocates_nothing_that_stays(target):
    """Issue 15: a tick's read decodes the target's datagram from a preallocated receive buffer
    into the tick's reading and its write encodes into a preallocated send buffer. Over 3000
    read/write pairs against the emulator (its own process) the compiled code allocates no array
    at all, and nothing allocated in the bench's modules, nor in the process, stays."""
    url, _ = target
    pairs = 3000
    watched = [tracemalloc.Filter(True, module.__file__) for module in (udp, frames, frame_codec, base)]
    out = np.zeros(READING_SIZE)
    stats_were_on = nrt.memsys_stats_enabled()

    def pairs_of(count: int) -> None:
        for _ in range(count):
            io.read_into(out)
            io.write(0.0, 0.0, 0.0, False)

    with udp.UdpBench(load_bench(BENCHES / "metu-2014.yaml"), url) as io:
        io.configure(0.0, 0.0)
        pairs_of(200)  # every branch of read and write taken
        gc.collect()
        nrt.memsys_enable_stats()
        tracemalloc.start()
        try:
            pairs_of(1000)  # traced, so that what the interpreter's free lists keep is traced before the count starts
            received = io.status()["received"]
            before, blocks, counts = tracemalloc.take_snapshot(), sys.getallocatedblocks(), _nrt_counts()
            positions = np.empty(pairs)
            for i in range(pairs):
                positions[i] = io.read_into(out)[0]
                io.write(0.0, 0.0, 0.0, False)
            counts, blocks = _nrt_counts() - counts, sys.getallocatedblocks() - blocks
            after = tracemalloc.take_snapshot()
        finally:
            tracemalloc.stop()
            if not stats_were_on:
                nrt.memsys_disable_stats()
        status = io.status()
    assert status["received"] - received >= 0.9 * pairs and status["bad_frames"] == 0  # real frames were decoded
    assert np.isfinite(positions).all() and np.ptp(positions) > 0  # the force reading moved with the sensor noise
    data_allocs, data_frees, meminfo_allocs, meminfo_frees = counts
    assert data_allocs == 0 and data_frees == 0, counts  # no array made in compiled code
    assert meminfo_allocs == meminfo_frees, counts  # the arguments' wrappers, all released
    grown = [stat for stat in after.filter_traces(watched).compare_to(before.filter_traces(watched), "lineno") if stat.size_diff > 0]
    # (some 15 blocks, 0.8 kB were seen after 3000 pairs and after 6000: the free lists' churn)
    assert sum(stat.count_diff for stat in grown) <= 50 and sum(stat.size_diff for stat in grown) <= 4096, [str(stat) for stat in grown]
    assert blocks < 100, blocks  # one block a tick would be 3000


def _run(url: str, tmp_path, *extra, profile: str = PROFILE):
    return subprocess.run(
        [sys.executable, "-m", "loadsim.cli.main", "run", profile, "--io", url, "--json", "--journal-dir", str(tmp_path), *LENIENT, *extra],
        capture_output=True,
        text=True,
        timeout=180,
    )


def test_a_run_through_the_emulated_target_completes(target, tmp_path):
    url, _ = target
    out = _run(url, tmp_path)
    result = json.loads(out.stdout)
    assert result["end_state"] == "done", (result["cause"], result["io"], result["timing"])
    assert out.returncode == 0
    assert result["io"]["lost"] == 0 and result["io"]["received"] >= result["samples"]
    # The force followed the 3 kN sine through the network (one period of delay: some
    # overshoot). The RMS error, not the peak: a host stall on this shared machine spikes the
    # peak force for a few ms (seen at 1.3 x), which barely moves the RMS (188 N measured
    # under load; a loop that does not track gives about 2 kN).
    assert result["peak_force_n"] > 0.75 * 3000
    assert result["rms_error_n"] < 0.15 * 3000, result["rms_error_n"]
    # a real bench has no noise-free truth: the record's truth channels are NaN, and no error is judged on them
    assert result["rms_error_true_n"] is None
    (journal,) = tmp_path.glob("*.journal")
    record = read_journal(journal).record(0.001)
    assert np.isnan(record.channel("force_true_n")).all() and np.isfinite(record.channel("force_n")).all()


def test_a_virtual_load_runs_through_the_emulated_target(target, tmp_path):
    """The 300 N/mm virtual spring on an I/O target (the tick read and written by Python): the
    load answers the measured motion through the network."""
    url, _ = target
    out = _run(url, tmp_path, profile=str(REPO / "profiles" / "hil" / "spring-300n-per-mm-2hz.yaml"))
    result = json.loads(out.stdout)
    assert result["end_state"] == "done", (result["cause"], result["io"], result["timing"])
    assert abs(result["rendered_stiffness_n_per_mm"] - 300) < 30 and -15 < result["rendered_phase_deg"] < 5
    assert result["virtual_load_error_rms_n"] < 0.15 * 300 * 5 / 2**0.5


def test_an_fmu_load_runs_through_the_emulated_target(target, tmp_path, spring_fmu):
    """The FMU spring on an I/O target: the tick split at the observer by Python around the
    compiled prepare, the FMU stepped in between, answers the measured motion through the network."""
    url, _ = target
    profile = tmp_path / "fmu.json"
    profile.write_text(json.dumps(fmu_profile(spring_fmu, duration_s=4.0)))
    out = _run(url, tmp_path, profile=str(profile))
    result = json.loads(out.stdout)
    assert result["end_state"] == "done", (result["cause"], result["io"], result["timing"])
    assert abs(result["rendered_stiffness_n_per_mm"] - 300) < 30 and -15 < result["rendered_phase_deg"] < 5


@pytest.mark.parametrize("target", [["--drop-fraction", "0.01"]], indirect=True)
def test_with_one_percent_of_frames_dropped_the_run_completes_and_counts_them(target, tmp_path):
    url, _ = target
    out = _run(url, tmp_path)
    result = json.loads(out.stdout)
    assert result["end_state"] == "done", (result["cause"], result["io"], result["timing"])
    assert out.returncode == 0
    lost_fraction = result["io"]["lost"] / result["io"]["received"]
    assert 0.002 < lost_fraction < 0.03


DELAYS = ("--set", "io.command_delay_ticks=2", "--set", "io.measurement_delay_ticks=1")


def _window_rms_n(record, samples: int, window: int = 1000) -> np.ndarray:
    """RMS force error of each whole window of ``window`` samples in the first ``samples``."""
    error = (record.channel("force_ref_n") - record.channel("force_n"))[: samples // window * window]
    return np.sqrt(np.mean(error.reshape(-1, window) ** 2, axis=1))


@pytest.mark.parametrize("target", [[*DELAYS, "--duration-s", "200"]], indirect=True)
def test_the_thesis_chirp_through_a_delayed_target_gives_the_predicted_rms_error(target, tmp_path):
    """Issue 15: the whole 60 s chirp through an emulated target that delays the valve command
    2 ticks and the readings 1 (3 ms around the loop), with the same bench keys on the console,
    tracks with the RMS force error its prediction says, within 5 % (178 N; the prediction
    without the delay says 114 N).

    A host stall of the console (20 ms to 0.7 s were seen on this shared VM, SCHED_FIFO or
    not) lets the target's watchdog null the valve, which is no part of the model and only adds
    error. So: second by second the RMS errors agree (the median of their ratios within 5 %),
    and the whole run's RMS error is within 5 % when no stall tripped the watchdog (else it
    may only be higher)."""
    url, emulator = target
    predicted_path, run_path = tmp_path / "predicted.npz", tmp_path / "run.npz"
    simulated = subprocess.run(
        [sys.executable, "-m", "loadsim.cli.main", "simulate", CHIRP, "--json", "--out", str(predicted_path), *DELAYS],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert simulated.returncode == 0, simulated.stderr
    predicted_n = json.loads(simulated.stdout)["rms_error_n"]
    out = _run(url, tmp_path, *DELAYS, "--out", str(run_path), profile=CHIRP)
    result = json.loads(out.stdout)
    assert result["end_state"] == "done", (result["cause"], result["io"], result["timing"])
    assert result["io"]["loop_delay_ticks"] == 3
    emulator.send_signal(signal.SIGINT)
    log = emulator.communicate(timeout=30)[0]
    stalls = [line for line in log.splitlines() if "watchdog tripped" in line and "was disabled" not in line]

    predicted, measured = read_record(predicted_path), read_record(run_path)
    ratios = _window_rms_n(measured, len(predicted)) / _window_rms_n(predicted, len(predicted))
    assert float(np.median(ratios)) == pytest.approx(1.0, abs=0.05), (ratios.round(3).tolist(), stalls)
    if stalls:
        assert result["rms_error_n"] > 0.95 * predicted_n, (result["rms_error_n"], predicted_n, stalls)
    else:
        assert result["rms_error_n"] == pytest.approx(predicted_n, rel=0.05), (result["rms_error_n"], predicted_n, result["timing"])


def test_the_target_nulls_the_valve_within_20_ms_when_the_console_is_killed(target, tmp_path):
    url, emulator = target
    console = subprocess.Popen(
        [sys.executable, "-m", "loadsim.cli.main", "run", PROFILE, "--io", url, "--journal-dir", str(tmp_path)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    lines = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # wait until the run has the valve enabled
            line = emulator.stdout.readline()
            lines.append(line)
            if "watchdog reset" in line or ("console connected" in line and list(tmp_path.glob("*.journal"))):
                break
        time.sleep(2.0)
        console.send_signal(signal.SIGKILL)
        console.wait(timeout=10)
        while time.monotonic() < deadline:
            line = emulator.stdout.readline()
            lines.append(line)
            if "watchdog tripped" in line and "was disabled" not in line:
                break
    finally:
        if console.poll() is None:
            console.kill()
    trips = [re.search(r"watchdog tripped ([\d.]+) ms", line) for line in lines if "tripped" in line and "was disabled" not in line]
    assert trips and trips[-1] is not None, "".join(lines)
    assert float(trips[-1].group(1)) <= 22.0
