"""An I/O target emulator: the bench's plant behind the UDP frames, paced at the control period.

It stands in for a lab's real-time target. Each tick (absolute deadlines from
``time.perf_counter_ns``: sleep most of the period, spin the last ~150 us) it

1. takes the newest command frame received (non-blocking socket; the console's address is
   learned from the commands),
2. runs its own watchdog: no command for 20 ms nulls the valve, clears the valve enable and
   sets the watchdog bit, until a command arrives with the valve enabled again; the
   test-article set-point then holds where it is,
3. samples the plant through the simulated sensors (the very model of
   :class:`~loadsim.bench.simulated.SimulatedBench`), converts the readings to raw volts and
   counts with the inverse of ``bench.calibration`` and sends the sensor frame,
4. steps the plant one control period with the applied valve command and set-point.

A command received at tick k answers the sensor frame of tick k - 1 (the timing contract's one
period of transport delay): that is the least command delay a target can have, and the one
the loopback path gives. The emulator pads it to the bench's ``io.command_delay_ticks``
(``command_delay_ticks - 1`` more ticks of the valve command) and sends readings
``io.measurement_delay_ticks`` old, each frame acknowledging the command that was applied
when its readings were taken; so a console's prediction with the same bench keys sees the
same loop. It measures the loopback latency, from sending a sensor frame to the arrival of
the console's answer (kernel receive time stamps), and counts answers that came later than
one period (each cost a tick more than the contract's one; a frame unanswered for
``RESYNC_PERIODS`` periods counts as lost, not late).

Between commands the test-article set-point moves on at the last commanded speed (as a
drive interpolating set-points would). ``drop_fraction`` drops that fraction of frames in
both directions (seeded) to exercise loss counting; ``estop_open`` (an Event) opens the
emulated emergency-stop chain, which nulls the valve and clears the e-stop bit.

``loadsim emulate-target`` runs it from the command line (:func:`main_emulate`).
"""

from __future__ import annotations

import argparse
import math
import random
import signal
import socket
import struct
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from loadsim.bench import frame_codec as codec
from loadsim.bench.frame_codec import C_ENABLES, C_SEQUENCE, C_SETPOINT_MM, C_SETPOINT_SPEED_MM_S, C_VALVE_COMMAND_V
from loadsim.bench.frames import (
    DI_DRIVE_ENABLED,
    DI_ESTOP_OK,
    DI_SUPPLY_ON,
    DI_VALVE_ENABLED,
    DI_WATCHDOG_TRIPPED,
    EN_DRIVE,
    EN_SUPPLY,
    EN_VALVE,
    SEQUENCE_MODULUS,
    BenchIOError,
    pack_error,
    sensor_frame,
)
from loadsim.compiled import entry
from loadsim.errors import ConfigError
from loadsim.physics import delay, plant, sensors
from loadsim.physics.bench import BenchConfig
from loadsim.physics.sensors import READINGS

__all__ = [
    "WATCHDOG_S",
    "WatchdogEvent",
    "TargetStats",
    "TargetEmulator",
    "run_target",
    "add_emulate_arguments",
    "emulate_from_args",
    "main_emulate",
]

#: The target nulls the valve this long after the last command frame.
WATCHDOG_S = 0.020
#: Spin (rather than sleep) this last part of each period.
SPIN_S = 150e-6
#: Later than this many periods, the emulator skips the missed deadlines instead of catching up.
RESYNC_PERIODS = 10
#: Linux's SO_TIMESTAMPNS (kernel receive time stamps, CLOCK_REALTIME), where Python lacks the name.
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_TIMESPEC = struct.Struct("qq")
#: Answer latencies are kept for the last this many answers.
_LATENCY_RING = 1 << 16
#: The receive buffer: longer datagrams are cut to this and refused for their size.
_RX_BYTES = 256


@dataclass(frozen=True)
class WatchdogEvent:
    """One trip: target times of the last command received and of the valve being nulled;
    ``tick_lateness_ms``: how late the emulator's tick that nulled it ran (host delays)."""

    last_command_s: float
    nulled_s: float
    after_ms: float  # from the last command to the null, from the integer clock
    valve_was_enabled: bool
    tick_lateness_ms: float = 0.0


@dataclass
class TargetStats:
    """Counters of one emulator run (target times in s since it started); live while it runs."""

    ticks: int = 0
    frames_sent: int = 0
    frames_dropped: int = 0
    send_errors: int = 0
    commands_received: int = 0
    commands_dropped: int = 0
    bad_frames: int = 0
    late_ticks: int = 0
    max_lateness_ms: float = 0.0
    skipped_periods: int = 0
    console: str | None = None
    last_command_s: float | None = None
    valve_nulled_s: float | None = None
    watchdog_trips: int = 0
    watchdog_events: list[WatchdogEvent] = field(default_factory=list)
    answers: int = 0
    late_answers: int = 0  # answers later than one period after their sensor frame
    answer_latency_us: dict[str, float] | None = None  # p50, p99, max of the last answers, at the end
    elapsed_s: float = 0.0

    def as_dict(self) -> dict:
        return asdict(self)


def _bind(host: str, port: int) -> socket.socket:
    if not isinstance(port, int) or not 0 <= port <= 65535:
        raise ConfigError(f"port: {port!r} is not 0-65535")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM, flags=socket.AI_PASSIVE)
    except socket.gaierror as exc:
        raise ConfigError(f"host: cannot resolve {host!r} ({exc.strerror})") from None
    family, _, _, _, address = infos[0]
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.bind(address)
    except OSError as exc:
        sock.close()
        raise BenchIOError(f"cannot listen on udp://{host}:{port} ({exc.strerror or exc})") from None
    sock.setblocking(False)
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    except OSError:  # no kernel time stamps: answer latencies are not measured
        pass
    return sock


def _receive_ns(ancillary) -> int | None:
    """The kernel's receive time (ns, CLOCK_REALTIME) from a datagram's ancillary data."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
            seconds, nanoseconds = _TIMESPEC.unpack_from(data)
            return seconds * 1_000_000_000 + nanoseconds
    return None


def _format_address(address) -> str:
    host, port = address[0], address[1]
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


class TargetEmulator:
    """The emulated I/O target of ``bench`` listening on ``host:port`` (port 0: ephemeral,
    see :attr:`address`). :meth:`run` is one-shot and closes the socket when it ends.

    ``log`` receives one line per notable event (console connected, watchdog tripped ...).
    The plant starts at rest in the equilibrium holding ``force_n`` with the test article
    at ``test_position_mm``. ``trace`` keeps what was applied at every tick in :attr:`applied`
    (a test's replay through :class:`~loadsim.bench.simulated.SimulatedBench`).
    :attr:`command_delay_ticks` and :attr:`measurement_delay_ticks` are the delays it emulates.
    """

    def __init__(
        self,
        bench: BenchConfig,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        drop_fraction: float = 0.0,
        seed: int = 0,
        watchdog_s: float = WATCHDOG_S,
        spin_s: float = SPIN_S,
        log: Callable[[str], None] | None = None,
        force_n: float = 0.0,
        test_position_mm: float = 0.0,
        trace: bool = False,
    ):
        if not (isinstance(drop_fraction, (int, float)) and 0.0 <= drop_fraction < 1.0):
            raise ConfigError(f"drop_fraction: {drop_fraction!r} is not in [0, 1)")
        if not (math.isfinite(watchdog_s) and watchdog_s > 0):
            raise ConfigError(f"watchdog_s: {watchdog_s!r} is not a positive time")
        self.bench = bench
        self.drop_fraction = float(drop_fraction)
        self.watchdog_s = watchdog_s
        self.stats = TargetStats()
        self.estop_open = threading.Event()
        self._log = log or (lambda text: None)
        self._rng = random.Random(seed)
        self._period_s = bench.controller.period_s
        self._spin_ns = int(spin_s * 1e9)
        self._substeps = bench.simulation.substeps_per_period
        self._plant = plant.plant_params(bench)
        self._sensors = sensors.sensor_params(bench)
        self._work = plant.new_workspace()
        self._reading = np.zeros(READINGS + 1)  # the readings and the command applied when taken
        io = bench.io
        #: The contract's one period of transport delay is the least a target has.
        self.command_delay_ticks = max(io.command_delay_ticks, 1)
        self.measurement_delay_ticks = io.measurement_delay_ticks
        self._command = np.zeros(2)  # valve command V, its sequence
        self._command_line = delay.new_line(self.command_delay_ticks - 1, 2)
        self._measurement_line = delay.new_line(self.measurement_delay_ticks, READINGS + 1)
        self._latency_ns = np.zeros(_LATENCY_RING, dtype=np.int64)
        # The frames' buffers and fields, and the codec's entries (compiled or loaded now).
        self._rx = np.zeros(_RX_BYTES, dtype=np.uint8)
        self._tx = np.zeros(codec.SENSOR_FRAME_SIZE, dtype=np.uint8)
        self._incoming = np.zeros(codec.COMMAND_FIELDS)
        self._outgoing = np.zeros(codec.SENSOR_FIELDS)
        self._cal = codec.calibration_array(bench.calibration)
        self._decode = entry(codec.decode_command, self._rx, 0, self._incoming)
        self._to_raw = entry(codec.to_raw, self._reading, self._cal, self._outgoing)
        self._encode = entry(codec.encode_sensor, self._outgoing, self._tx)
        self.state = plant.initial_state(bench, force_n, test_position_mm)
        self._setpoint_mm = float(test_position_mm)
        self._sock = _bind(host, port)
        self.address = self._sock.getsockname()
        self._closed = False
        #: With ``trace``: per tick (sequence sent or 0, valve V, set-point mm, speed mm/s) applied.
        self.applied: list[tuple[int, float, float, float]] | None = [] if trace else None
        # Load the compiled plant and sensors now, not on the first tick.
        scratch = self.state.copy()
        plant.step(scratch, 0.0, self._setpoint_mm, 0.0, self._plant, self._period_s, self._substeps, self._work)
        sensors.measure(scratch, self._sensors, self._reading)
        delay.shift(*self._command_line, self._command)
        delay.fill(*self._command_line, self._command)
        sensors.seed(bench.simulation.seed)

    @property
    def url(self) -> str:
        """``udp://HOST:PORT`` of the emulator, for :class:`~loadsim.bench.udp.UdpBench`."""
        return f"udp://{_format_address(self.address)}"

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._sock.close()

    def __enter__(self) -> TargetEmulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self, duration_s: float | None = None, stop_event: threading.Event | None = None) -> TargetStats:
        """Tick until ``stop_event`` is set or ``duration_s`` has passed; the stats."""
        if self._closed:
            raise BenchIOError("the emulator's socket is closed (run is one-shot)")
        if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
            raise ConfigError(f"duration_s: {duration_s!r} is not a positive time")
        try:
            self._loop(duration_s, stop_event)
        finally:
            self.close()
        return self.stats

    # --- the loop ---------------------------------------------------------------------
    def _loop(self, duration_s: float | None, stop_event: threading.Event | None) -> None:
        stats = self.stats
        period_s = self._period_s
        period_ns = round(period_s * 1e9)
        late_ns = round(self.bench.interlocks.late_tick_s * 1e9)
        watchdog_ns = round(self.watchdog_s * 1e9)
        spin_ns = self._spin_ns
        sock = self._sock
        rng = self._rng
        drop = self.drop_fraction
        reading = self._reading
        command_out = self._command
        latency_ns = self._latency_ns
        log = self._log
        rx, tx, incoming, outgoing, cal = self._rx, self._tx, self._incoming, self._outgoing, self._cal
        decode, to_raw, encode = self._decode, self._to_raw, self._encode
        rx_buffers = [rx]

        sensors.seed(self.bench.simulation.seed)  # the noise stream of this thread
        console = None
        command = np.zeros(codec.COMMAND_FIELDS)  # the fields of the newest command applied
        commanded = False  # since the first command
        command_enables = 0
        last_command_ns = 0
        tripped = False
        estop_was_ok = True
        setpoint_mm = self._setpoint_mm
        speed_mm_s = 0.0
        sequence = 0
        frame_sent_ns = None  # wall time of the oldest sensor frame not yet answered

        start_ns = time.perf_counter_ns()
        end_ns = start_ns + round(duration_s * 1e9) if duration_s is not None else None
        deadline = start_ns
        now = start_ns
        while True:
            if stop_event is not None and stop_event.is_set():
                break
            if end_ns is not None and deadline >= end_ns:
                break
            # Pace: sleep most of the period, spin the rest.
            remaining = deadline - time.perf_counter_ns() - spin_ns
            if remaining > 0:
                time.sleep(remaining * 1e-9)
            now = time.perf_counter_ns()
            while now < deadline:
                now = time.perf_counter_ns()
            lateness = now - deadline
            if lateness > late_ns:
                stats.late_ticks += 1
            if lateness * 1e-6 > stats.max_lateness_ms:
                stats.max_lateness_ms = lateness * 1e-6
            t_ns = now - start_ns
            t_s = t_ns * 1e-9

            # 1. The newest command.
            fresh = False
            while True:
                try:
                    nbytes, ancillary, _, sender = sock.recvmsg_into(rx_buffers, 64)
                except (BlockingIOError, InterruptedError):
                    break
                except ConnectionError:
                    continue
                if decode(rx, nbytes, incoming) != codec.OK or not (
                    math.isfinite(incoming[C_VALVE_COMMAND_V])
                    and math.isfinite(incoming[C_SETPOINT_MM])
                    and math.isfinite(incoming[C_SETPOINT_SPEED_MM_S])
                ):
                    stats.bad_frames += 1
                    continue
                if drop and rng.random() < drop:
                    stats.commands_dropped += 1
                    continue
                stats.commands_received += 1
                received_ns = _receive_ns(ancillary)
                if frame_sent_ns is not None and received_ns is not None:
                    answer_ns = received_ns - frame_sent_ns
                    latency_ns[stats.answers % _LATENCY_RING] = answer_ns
                    stats.answers += 1
                    if answer_ns > period_ns:
                        stats.late_answers += 1
                    frame_sent_ns = None
                if sender != console:
                    console = sender
                    stats.console = _format_address(sender)
                    log(f"[{t_s:9.3f} s] console connected from {stats.console}")
                command[:] = incoming
                fresh = commanded = True
            if fresh:
                command_enables = int(command[C_ENABLES])
                last_command_ns = t_ns
                stats.last_command_s = t_s
                if tripped and command_enables & EN_VALVE:
                    tripped = False
                    log(f"[{t_s:9.3f} s] watchdog reset: commands resumed with the valve enabled")
                if command_enables & EN_DRIVE:
                    setpoint_mm = float(command[C_SETPOINT_MM])
                    speed_mm_s = float(command[C_SETPOINT_SPEED_MM_S])
                else:
                    speed_mm_s = 0.0

            # 2. The watchdog.
            if commanded and not tripped and t_ns - last_command_ns >= watchdog_ns:
                tripped = True
                was_enabled = bool(command_enables & EN_VALVE)
                event = WatchdogEvent(last_command_ns * 1e-9, t_s, (t_ns - last_command_ns) * 1e-6, was_enabled, lateness * 1e-6)
                stats.watchdog_events.append(event)
                stats.watchdog_trips += 1
                stats.valve_nulled_s = t_s
                speed_mm_s = 0.0
                log(
                    f"[{t_s:9.3f} s] watchdog tripped {event.after_ms:.1f} ms after the last command: "
                    f"valve nulled{'' if was_enabled else ' (it was disabled)'}, test article held"
                )

            # 3. Outputs for this period, inputs now.
            estop_ok = not self.estop_open.is_set()
            if estop_ok != estop_was_ok:
                estop_was_ok = estop_ok
                log(f"[{t_s:9.3f} s] emergency-stop chain {'closed' if estop_ok else 'opened: valve nulled'}")
            enables = command_enables
            supply = estop_ok and bool(enables & EN_SUPPLY)
            valve = supply and bool(enables & EN_VALVE) and not tripped
            drive = bool(enables & EN_DRIVE)
            if not drive:
                speed_mm_s = 0.0
            # The valve command through the added command delay, the readings through the
            # measurement delay together with the sequence of the command then applied.
            command_out[0] = command[C_VALVE_COMMAND_V] if command_enables & EN_VALVE else 0.0
            command_out[1] = command[C_SEQUENCE]
            delay.shift(*self._command_line, command_out)
            command_v = command_out[0] if valve else 0.0
            sensors.measure(self.state, self._sensors, reading)
            reading[READINGS] = command_out[1]
            if stats.ticks == 0:
                delay.fill(*self._measurement_line, reading)
            delay.shift(*self._measurement_line, reading)
            if console is not None:
                sequence = (sequence + 1) % SEQUENCE_MODULUS
                digital = (
                    (DI_ESTOP_OK if estop_ok else 0)
                    | (DI_SUPPLY_ON if supply else 0)
                    | (DI_VALVE_ENABLED if valve else 0)
                    | (DI_WATCHDOG_TRIPPED if tripped else 0)
                    | (DI_DRIVE_ENABLED if drive else 0)
                )
                outgoing[codec.S_SEQUENCE] = sequence
                outgoing[codec.S_TARGET_TIME_S] = t_s
                to_raw(reading, cal, outgoing)
                outgoing[codec.S_DIGITAL_INPUTS] = digital
                outgoing[codec.S_LAST_COMMAND_SEQUENCE] = reading[READINGS]
                code = encode(outgoing, tx)
                if code:
                    raise pack_error(sensor_frame(outgoing), code)
                if drop and rng.random() < drop:
                    stats.frames_dropped += 1
                else:
                    sent_ns = time.time_ns()  # before: the console may answer before sendto returns
                    try:
                        sock.sendto(tx, console)
                        if frame_sent_ns is None or sent_ns - frame_sent_ns > RESYNC_PERIODS * period_ns:
                            frame_sent_ns = sent_ns  # (an older one unanswered this long: its answer was lost)
                        stats.frames_sent += 1
                    except OSError:
                        stats.send_errors += 1

            # 4. One period of the plant.
            if self.applied is not None:
                self.applied.append((sequence if console is not None else 0, command_v, setpoint_mm, speed_mm_s))
            plant.step(self.state, command_v, setpoint_mm, speed_mm_s, self._plant, period_s, self._substeps, self._work)
            setpoint_mm += speed_mm_s * period_s
            stats.ticks += 1

            deadline += period_ns
            behind = time.perf_counter_ns() - deadline
            if behind > RESYNC_PERIODS * period_ns:
                skipped = behind // period_ns
                deadline += skipped * period_ns
                stats.skipped_periods += skipped
        stats.elapsed_s = (time.perf_counter_ns() - start_ns) * 1e-9
        if stats.answers:
            kept = latency_ns[: min(stats.answers, _LATENCY_RING)] * 1e-3
            stats.answer_latency_us = {"p50": float(np.median(kept)), "p99": float(np.percentile(kept, 99)), "max": float(kept.max())}


def run_target(
    bench: BenchConfig,
    host: str = "127.0.0.1",
    port: int = 0,
    duration_s: float | None = None,
    drop_fraction: float = 0.0,
    seed: int = 0,
    stop_event: threading.Event | None = None,
    log: Callable[[str], None] | None = None,
) -> TargetStats:
    """Run an emulated I/O target of ``bench`` on ``host:port`` until ``stop_event`` or
    ``duration_s``; the counters and watchdog events of the run."""
    return TargetEmulator(bench, host, port, drop_fraction=drop_fraction, seed=seed, log=log).run(duration_s, stop_event)


# --- command line ---------------------------------------------------------------------
def _say(text: str) -> None:
    print(text, flush=True)


def add_emulate_arguments(parser: argparse.ArgumentParser, bench_options: bool = True) -> argparse.ArgumentParser:
    """The options of ``loadsim emulate-target`` (``--bench``/``--set`` only if ``bench_options``)."""
    parser.add_argument("--port", type=int, required=True, help="UDP port to listen on (0: any free port)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    if bench_options:
        parser.add_argument("--bench", type=Path, help="bench configuration YAML (default: the shipped METU 2014 bench)")
        parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a bench value; repeatable")
    parser.add_argument("--drop-fraction", type=float, default=0.0, help="drop this fraction of frames both ways (testing)")
    parser.add_argument("--duration-s", type=float, default=None, help="stop after this long (default: until Ctrl-C)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the frame dropping")
    return parser


def emulate_from_args(args: argparse.Namespace) -> int:
    """Run the emulator from parsed options; prints one line per event; exit status.

    Errors (bad bench, port in use) are one line on stderr and status 2. SIGINT and SIGTERM
    stop it cleanly (when called from the main thread).
    """
    from loadsim.physics.bench import load_bench

    try:
        bench = load_bench(args.bench, args.set)
        emulator = TargetEmulator(bench, args.host, args.port, drop_fraction=args.drop_fraction, seed=args.seed, log=_say)
        if args.duration_s is not None and not (math.isfinite(args.duration_s) and args.duration_s > 0):
            emulator.close()
            raise ConfigError(f"--duration-s: {args.duration_s!r} is not a positive time")
    except (ConfigError, BenchIOError) as exc:
        print(f"loadsim emulate-target: {exc}", file=sys.stderr, flush=True)
        return 2
    stop = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        _say(
            f"emulate-target: listening on {emulator.url} for bench {bench.name!r}: period "
            f"{bench.controller.period_s * 1e3:g} ms, watchdog {emulator.watchdog_s * 1e3:g} ms, "
            f"drop fraction {emulator.drop_fraction:g}, command delay {_ticks(emulator.command_delay_ticks)} "
            f"(1 by the frame contract{f', {emulator.command_delay_ticks - 1} added' if emulator.command_delay_ticks > 1 else ''}), "
            f"measurement delay {_ticks(emulator.measurement_delay_ticks)}"
        )
        if bench.io.command_delay_ticks < emulator.command_delay_ticks:
            _say(
                f"emulate-target: io.command_delay_ticks is {bench.io.command_delay_ticks}, but a target answers a frame "
                f"at the next tick at the earliest: set io.command_delay_ticks=1 for the console's model to match"
            )
        stats = emulator.run(args.duration_s, stop)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    _say(
        f"emulate-target: stopped after {stats.elapsed_s:.3f} s: {stats.ticks} ticks, "
        f"{stats.commands_received} commands received ({stats.commands_dropped} dropped, {stats.bad_frames} bad), "
        f"{stats.frames_sent} sensor frames sent ({stats.frames_dropped} dropped), "
        f"{stats.late_ticks} late ticks (max {stats.max_lateness_ms:.2f} ms), "
        f"{stats.skipped_periods} skipped periods, {stats.watchdog_trips} watchdog trips"
    )
    latency = stats.answer_latency_us
    if latency is not None:
        _say(
            f"emulate-target: loopback latency, sensor frame to the console's answer: p50/p99/max "
            f"{latency['p50']:.0f}/{latency['p99']:.0f}/{latency['max']:.0f} us; {stats.late_answers} of "
            f"{stats.answers} answers later than one period (a tick more of command delay each)"
        )
    return 0


def _ticks(count: int) -> str:
    return f"{count} tick{'' if count == 1 else 's'}"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        self.exit(2, f"loadsim emulate-target: {message}\n")


def main_emulate(argv: list[str] | None = None) -> int:
    """``loadsim emulate-target --port P [--host H] [--bench F] [--set k=v]... [--drop-fraction X]
    [--duration-s T] [--seed N]``; the exit status."""
    parser = _Parser(prog="loadsim emulate-target", description="emulate a bench's real-time I/O target over UDP")
    return emulate_from_args(add_emulate_arguments(parser).parse_args(argv))


if __name__ == "__main__":
    sys.exit(main_emulate())
