"""Benchmark of the UDP bench's tick path against ``loadsim emulate-target`` on loopback.

Run from the repository root: ``PYTHONPATH=. .venv/bin/python tests/perf/bench_udp.py
[--ticks 5000] [--duration-s 10]``. Not collected by pytest.

It prints, p50/p99 in us:

- the compiled codec alone, called from Python as the bench calls it: a sensor frame decoded
  from its receive buffer into the reading (calibration included), a command encoded into its
  send buffer (absent on a tree without the compiled codec: the row says so);
- the bench's ``read`` when the target's frame is already waiting (receive, decode, convert)
  and its ``write`` (encode, send), and the two together, the I/O's share of a tick, against
  the goal tick cost p99 <= 20 us;
- the loopback round trip as the emulator measures it (kernel time stamps): from its sensor
  frame to the console's answer;
- a whole ``loadsim run`` of a 10 s 3 kN sine through the emulator (``--duration-s``):
  period jitter, late ticks against the goal <= 0.1 %, frames lost.

The emulator runs in its own process, so its pacing does not hold this one's interpreter lock.
"""

from __future__ import annotations

import argparse
import json
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from perfkit import print_table

from loadsim.bench.udp import UdpBench
from loadsim.physics.bench import load_bench

REPO = Path(__file__).resolve().parents[2]
BENCH = REPO / "profiles" / "benches" / "metu-2014.yaml"
SINE = REPO / "profiles" / "thesis" / "loading-3kn-5hz.yaml"
LENIENT = ("--set", "interlocks.late_time_s=0.5", "--set", "interlocks.io_stale_s=0.05")
GOAL_TICK_US = 20.0


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _emulator(duration_s: float) -> tuple[str, subprocess.Popen]:
    port = _port()
    process = subprocess.Popen(
        [sys.executable, "-m", "loadsim.cli.main", "emulate-target", "--port", str(port), "--duration-s", str(duration_s)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert "listening" in process.stdout.readline()
    return f"udp://127.0.0.1:{port}", process


def _stop(process: subprocess.Popen) -> str:
    process.send_signal(signal.SIGINT)
    return process.communicate(timeout=30)[0]


def _us(samples_ns) -> tuple[str, str]:
    """``p50 / p99`` and the unit."""
    values = np.asarray(samples_ns) / 1e3
    return f"{np.median(values):.2f} / {np.percentile(values, 99):.2f}", "us"


def codec_rows(udp: UdpBench, calls: int = 20_000) -> list[tuple[str, str, str, str]]:
    """The bench's compiled receive + take (decode, sequence checks, calibration into the
    reading) of the last frame it received, its sequence bumped each call, and its encode."""
    if not hasattr(udp, "_link"):
        return [("codec alone", "-", "us", "no compiled codec in this tree")]
    link, receive, take, encode = udp._link, udp._receive, udp._take, udp._encode
    sequence = udp._rx[:48].view(np.uint32)  # the last datagram received: a sensor frame
    clock = time.perf_counter_ns
    decode_ns, encode_ns = np.empty(calls), np.empty(calls)
    for i in range(calls):
        sequence[1] += 1
        t0 = clock()
        receive(link, 48, 0)
        take(link)
        t1 = clock()
        encode(link, 0.0, 0.0, 0.0, 7, True, 0)
        t2 = clock()
        decode_ns[i], encode_ns[i] = t1 - t0, t2 - t1
    return [
        ("decode + calibrate, compiled", *_us(decode_ns), "one frame from the receive buffer into the reading (2 calls)"),
        ("encode, compiled", *_us(encode_ns), "one command into the send buffer"),
    ]


def io_rows(url: str, ticks: int) -> tuple[list, UdpBench]:
    """The bench's read with a frame waiting, its write, and both."""
    bench = load_bench(BENCH)
    udp = UdpBench(bench, url)
    udp.configure(0.0, 0.0)
    clock = time.perf_counter_ns
    read_ns, write_ns = np.empty(ticks), np.empty(ticks)
    for _ in range(500):  # warm-up
        select.select([udp._sock], [], [], 0.01)
        udp.read()
        udp.write(0.0, 0.0, 0.0, False)
    for i in range(ticks):
        select.select([udp._sock], [], [], 0.01)  # the target's next frame is here
        t0 = clock()
        udp.read()
        t1 = clock()
        udp.write(0.0, 0.0, 0.0, False)
        t2 = clock()
        read_ns[i], write_ns[i] = t1 - t0, t2 - t1
    both = read_ns + write_ns
    p99 = np.percentile(both, 99) / 1e3
    rows = [
        ("read (frame waiting)", *_us(read_ns), f"{ticks} ticks"),
        ("write", *_us(write_ns), ""),
        ("read + write", *_us(both), f"p99 is {p99 / GOAL_TICK_US:.2f} of the whole tick's goal (p99 <= {GOAL_TICK_US:g} us)"),
    ]
    return rows, udp


def round_trip_rows(log: str) -> list:
    for line in log.splitlines():
        if "loopback latency" in line:
            figures = line.split("p50/p99/max ")[1].split(" us")[0]
            p50, p99, top = figures.split("/")
            return [("loopback answer (emulator)", f"{p50} / {p99}", "us", f"max {top} us: sensor frame to the console's answer")]
    return [("loopback answer (emulator)", "-", "us", "not reported")]


def run_rows(duration_s: float) -> list:
    """A whole `loadsim run` of the 3 kN sine through a fresh emulator."""
    url, emulator = _emulator(duration_s + 60)
    try:
        out = subprocess.run(
            [sys.executable, "-m", "loadsim.cli.main", "run", str(SINE), "--io", url, "--json", *LENIENT],
            capture_output=True,
            text=True,
            timeout=duration_s + 120,
        )
    finally:
        _stop(emulator)
    result = json.loads(out.stdout)
    timing, io = result["timing"], result["io"]
    ticks, late = timing["ticks"], timing["late_ticks"]
    jitter = timing["period_jitter_us"]
    return [
        ("run: period jitter", f"{jitter['p50']:.1f} / {jitter['p99']:.1f}", "us", f"max {jitter['max']:.0f} us"),
        ("run: late ticks", f"{late} of {ticks}", "ticks", f"{100 * late / ticks:.3f} % (goal <= 0.1 %); end {result['end_state']}"),
        (
            "run: frames lost",
            str(io["lost"]),
            "frames",
            f"max stale reads {io['max_stale_reads']}, rms error {result['rms_error_n']:.0f} N",
        ),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=5000)
    parser.add_argument("--duration-s", type=float, default=10.0, help="the sine's length is fixed; this bounds the emulator")
    args = parser.parse_args()
    url, emulator = _emulator(args.ticks / 1000 + 60)
    try:
        rows, udp = io_rows(url, args.ticks)
        rows = codec_rows(udp) + rows  # after the I/O rows: it bends the bench's counters
        udp.close()
    finally:
        log = _stop(emulator)
    rows += round_trip_rows(log)
    rows += run_rows(args.duration_s)
    print_table("UDP bench tick path on loopback, p50 / p99 (a shared machine: figures are noisy)", rows)


if __name__ == "__main__":
    main()
