"""The networked bench: the console's side of a real-time I/O target that speaks UDP frames.

The target samples its inputs and sends one sensor frame per control period; the console
answers with one command frame per period (format in :mod:`loadsim.bench.frames`). The
target is the clock: :meth:`UdpBench.read` waits (briefly) for the sensor frame newer than
the one it returned last, so a worker loop that reads, steps its controller and writes runs
in step with the target's sampling. A period without a new frame reuses the last values and
counts toward ``stale``; an interlock trips on that, and the target's own watchdog nulls
the valve 20 ms after the last command whatever the console does.

Counters: ``lost`` counts sensor frames the target sent that never arrived (sequence gaps),
``timeouts`` counts reads that found no new frame within the read timeout, ``superseded``
counts frames that arrived but were replaced by a newer one before a read took them.

The loop delay is counted in the target's own ticks: a command written after reading sensor
frame k is acknowledged first (``last_command_sequence``) by frame k + n; n is what the
bench's ``io.command_delay_ticks`` and ``io.measurement_delay_ticks`` add up to (a target
that follows the timing contract has n >= 1). :meth:`UdpBench.probe` measures it without
moving anything (``loadsim probe-target``).
"""

from __future__ import annotations

import math
import select
import socket
import time
from urllib.parse import urlsplit

import numpy as np

from loadsim.bench.base import BenchIO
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
    CommandFrame,
    FrameError,
    SensorFrame,
    pack_command_frame,
    sequence_delta,
    unpack_sensor_frame,
)
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig
from loadsim.physics.sensors import (
    FORCE,
    LOAD_POSITION,
    LOAD_VELOCITY,
    PRESSURE_A,
    PRESSURE_B,
    READING_SIZE,
    READINGS,
    SPOOL,
    TEST_POSITION,
)

__all__ = ["UdpBench", "BenchIOError", "parse_target", "probe_target"]

#: Round trips are measured for the last this many commands (a power of two).
_RING = 256
#: A sensor frame this many sequence numbers behind the newest means the target restarted.
_RESTART_GAP = 1000
#: configure() re-sends its command this often while it waits for the target.
_CONFIGURE_RESEND_S = 0.01
#: One read drains at most this many datagrams (the receive buffer after a long stall).
_MAX_DRAIN = 100_000


def parse_target(url: str) -> tuple[str, int]:
    """``"udp://HOST:PORT"`` -> (host, port); ConfigError naming the problem otherwise.

    HOST is a name, an IPv4 address or a bracketed IPv6 address (``udp://[::1]:9000``).
    """
    text = str(url).strip()
    where = f"I/O target {url!r}"
    try:
        parts = urlsplit(text)
        port = parts.port
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc} (expected udp://HOST:PORT)") from None
    if parts.scheme != "udp":
        raise ConfigError(f"{where}: the scheme must be udp (expected udp://HOST:PORT)")
    if parts.username is not None or parts.password is not None:
        raise ConfigError(f"{where}: no user or password in a target address")
    if parts.path not in ("", "/") or parts.query or parts.fragment:
        raise ConfigError(f"{where}: nothing may follow HOST:PORT")
    host = parts.hostname
    if not host:
        raise ConfigError(f"{where}: the host is missing (expected udp://HOST:PORT)")
    if port is None:
        raise ConfigError(f"{where}: the port is missing (expected udp://HOST:PORT)")
    if not 1 <= port <= 65535:
        raise ConfigError(f"{where}: the port must be 1-65535")
    return host, port


def probe_target(bench: BenchConfig, target: str, commands: int = 1000) -> dict:
    """:meth:`UdpBench.probe` of the target at ``udp://HOST:PORT``, the socket closed afterwards."""
    with UdpBench(bench, target) as udp:
        return udp.probe(commands)


def _resolve(url: str, host: str, port: int) -> tuple[int, tuple]:
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise ConfigError(f"I/O target {url!r}: cannot resolve host {host!r} ({exc.strerror})") from None
    family, _, _, _, address = infos[0]
    return family, address


class UdpBench(BenchIO):
    """A bench whose sensors and actuators are a real-time I/O target at ``udp://HOST:PORT``.

    ``read_timeout_s`` (default two control periods) bounds how long a read waits for a new
    sensor frame; ``connect_timeout_s`` bounds :meth:`configure`'s wait for the target's first
    answer. ``local_address`` (host, port) binds the console's socket; by default the system
    chooses the interface and an ephemeral port. :attr:`stale` turns True after
    ``stale_limit`` reads in a row without a new frame (default: the reads, one a control
    period, in ``interlocks.io_stale_s``; 5 ms is up to about 10 ms with the read timeout,
    half the target's watchdog time). The raw channels are converted with ``bench.calibration``.
    """

    #: :meth:`read` waits for the target's next sample: the target is the loop's clock, and a
    #: loop around this bench should not pace itself on a second clock of its own.
    self_paced: bool = True

    def __init__(
        self,
        bench: BenchConfig,
        target: str,
        *,
        read_timeout_s: float | None = None,
        connect_timeout_s: float = 1.0,
        local_address: tuple[str, int] | None = None,
        stale_limit: int | None = None,
    ):
        host, port = parse_target(target)
        self.bench = bench
        self.target = target
        self._period_s = bench.controller.period_s
        self._cal = bench.calibration
        timeout = 2 * self._period_s if read_timeout_s is None else read_timeout_s
        if not (math.isfinite(timeout) and 0 <= timeout <= 1):
            raise ConfigError(f"read_timeout_s: {timeout!r} is not a time between 0 and 1 s")
        if not (math.isfinite(connect_timeout_s) and connect_timeout_s > 0):
            raise ConfigError(f"connect_timeout_s: {connect_timeout_s!r} is not a positive time")
        if stale_limit is None:
            stale_limit = bench.ticks_in(bench.interlocks.io_stale_s)
        if not (isinstance(stale_limit, int) and stale_limit >= 1):
            raise ConfigError(f"stale_limit: {stale_limit!r} is not a count of at least 1")
        self.stale_limit = stale_limit
        self._read_timeout_ns = int(timeout * 1e9)
        self._connect_timeout_s = connect_timeout_s
        family, address = _resolve(target, host, port)
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            if local_address is not None:
                self._sock.bind(local_address)
            # A connected datagram socket sends to the target and accepts only its frames.
            self._sock.connect(address)
        except OSError as exc:
            self._sock.close()
            raise BenchIOError(f"I/O target {target}: cannot open a socket to it ({exc.strerror or exc})") from None
        self._sock.setblocking(False)
        self._closed = False
        self._configured = False
        self._safe = True
        self._idle_enables = EN_DRIVE  # what safe() and close() leave on: the drive, holding
        self._setpoint_mm = 0.0
        self._reading = np.zeros(READING_SIZE)
        self._reading[READINGS:] = np.nan  # a real bench has no noise-free truth
        # commands
        self._seq = 0
        self._sent_ns = [0] * _RING
        self._answered = [-1] * _RING  # per command: the sensor frame it answered (-1: none)
        self._loop_delays = np.zeros(_RING, dtype=np.int64)  # ticks, the last acknowledgements
        self.acknowledged = 0
        self.sent = 0
        self.send_errors = 0
        # sensor frames
        self._newest: SensorFrame | None = None
        self._newest_used = True
        self._used: SensorFrame | None = None
        self._prev_load_mm: float | None = None
        self._last_ack: int | None = None
        self.received = 0
        self.lost = 0
        self.late = 0
        self.superseded = 0
        self.bad_frames = 0
        self.target_restarts = 0
        self.timeouts = 0
        self._stale = 0
        self.max_stale = 0
        self.round_trip_ms: float | None = None
        self.round_trip_max_ms: float | None = None
        self.inputs_ok = False

    # --- properties -------------------------------------------------------------------
    @property
    def stale(self) -> bool:
        """True once ``stale_limit`` reads in a row found no new sensor frame: the I/O is
        lost (an interlock trips on it); False again with the next frame."""
        return self._stale >= self.stale_limit

    @property
    def stale_reads(self) -> int:
        """Consecutive reads that found no new sensor frame (0 while frames arrive)."""
        return self._stale

    @property
    def loop_delay_ticks(self) -> int | None:
        """Median over the last acknowledged commands of the ticks from the sensor frame a
        command answered to the first frame acknowledging it (None before any)."""
        if self.acknowledged == 0:
            return None
        return int(np.median(self._loop_delays[: min(self.acknowledged, _RING)]))

    @property
    def local_address(self) -> tuple:
        """The console socket's own (host, port)."""
        return self._sock.getsockname()

    @property
    def last_frame(self) -> SensorFrame | None:
        """The raw sensor frame the last read returned."""
        return self._used

    # --- BenchIO ----------------------------------------------------------------------
    def configure(self, force_n: float, test_position_mm: float) -> None:
        """Send a first command (valve off, supply and drive on, test article held at
        ``test_position_mm``) and wait, at most ``connect_timeout_s``, for a sensor frame
        that acknowledges it; BenchIOError if none comes.

        A real bench cannot be put into an equilibrium: ``force_n`` is left to the
        controller, which starts from whatever force the bench holds.
        """
        self._check_open()
        self._setpoint_mm = float(test_position_mm)
        self._configured = True
        self._safe = False
        try:
            self._handshake(EN_SUPPLY | EN_DRIVE)
        except BenchIOError:
            self._configured = False
            self._safe = True
            raise

    def probe(self, commands: int = 1000) -> dict:
        """Measure the loop delay without moving anything: answer ``commands`` sensor frames
        with commands that switch every output off (valve, supply, test-article drive), as a
        worker answers them; the delays in ticks (min, median, max of the acknowledgements)
        and the round trip in ms. Run it on an idle bench; the outputs stay off."""
        if not (isinstance(commands, int) and 10 <= commands <= 1_000_000):
            raise ConfigError(f"commands: {commands!r} is not a count of 10 to 1000000")
        self._check_open()
        self._configured = False
        self._safe = True
        self._idle_enables = 0
        self._handshake(0)
        delays, round_trips_ms = [], []
        for _ in range(commands):
            seen = self.acknowledged
            self.read()
            if self.acknowledged > seen:
                delays += [int(self._loop_delays[i % _RING]) for i in range(seen, self.acknowledged)]
                round_trips_ms.append(self.round_trip_ms)
            self._send(0.0, self._setpoint_mm, 0.0, 0, answering=self._used.sequence)
        if not delays:
            raise BenchIOError(f"I/O target {self.target} acknowledged none of {commands} commands")
        delays.sort()
        return {
            "target": self.target,
            "period_s": self._period_s,
            "commands": commands,
            "acknowledged": len(delays),
            "lost": self.lost,
            "loop_delay_ticks": {"min": delays[0], "median": int(np.median(delays)), "max": delays[-1]},
            "round_trip_ms": {"p50": float(np.median(round_trips_ms)), "max": float(np.max(round_trips_ms))},
        }

    def _handshake(self, enables: int) -> None:
        """Send a first command (valve off, ``enables``) and wait, at most ``connect_timeout_s``,
        for a sensor frame that acknowledges it; BenchIOError if none comes."""
        first = None
        deadline = time.perf_counter() + self._connect_timeout_s
        next_send = 0.0
        while True:
            now = time.perf_counter()
            if now >= deadline:
                break
            if now >= next_send:
                self._send(0.0, self._setpoint_mm, 0.0, enables)
                first = self._seq if first is None else first
                next_send = now + _CONFIGURE_RESEND_S
            self._wait(min(deadline, next_send) - now)
            self._drain()
            frame = self._newest
            if frame is not None and sequence_delta(frame.last_command_sequence, first) >= 0:
                self._prev_load_mm = None
                self._consume(frame)
                return
        raise BenchIOError(
            f"I/O target {self.target} did not answer within {self._connect_timeout_s:g} s "
            f"({self.sent} command frames sent, {self.received} sensor frames received)"
        )

    def read(self) -> np.ndarray:
        """The newest sensor frame in working units, waiting at most the read timeout for
        one newer than the last; without one the last values are reused and ``stale_reads`` grows.
        """
        self._check_open()
        self._drain()
        if self._newest_used:
            deadline = time.perf_counter_ns() + self._read_timeout_ns
            while self._newest_used:
                remaining = deadline - time.perf_counter_ns()
                if remaining <= 0:
                    break
                self._wait(remaining * 1e-9)
                self._drain()
        if self._newest_used:
            if self._newest is None:
                raise BenchIOError(f"I/O target {self.target}: no sensor frame received yet (configure first)")
            self.timeouts += 1
            self._stale += 1
            if self._stale > self.max_stale:
                self.max_stale = self._stale
        else:
            self._consume(self._newest)
        return self._reading

    def write(self, command_v: float, setpoint_mm: float, setpoint_speed_mm_s: float, valve_enabled: bool) -> None:
        """One command frame; the valve stays off after :meth:`safe` until the next configure."""
        self._check_open()
        valve = bool(valve_enabled) and not self._safe
        enables = EN_DRIVE | (EN_SUPPLY if self._configured else 0) | (EN_VALVE if valve else 0)
        self._setpoint_mm = setpoint_mm
        answering = self._used.sequence if self._used is not None else -1
        self._send(command_v if valve else 0.0, setpoint_mm, setpoint_speed_mm_s, enables, answering)

    def safe(self) -> None:
        """Send valve 0 V with the valve disabled and the test article held at its last
        set-point; later writes keep the valve off until the next configure."""
        self._safe = True
        if not self._closed:
            self._send(0.0, self._setpoint_mm, 0.0, self._idle_enables | (EN_SUPPLY if self._configured else 0))

    def close(self) -> None:
        """Make safe, switch the supply request off and release the socket (idempotent)."""
        if self._closed:
            return
        self.safe()
        self._configured = False
        self._send(0.0, self._setpoint_mm, 0.0, self._idle_enables)
        self._closed = True
        self._sock.close()

    def status(self) -> dict:
        frame = self._used
        di = frame.digital_inputs if frame is not None else 0
        try:
            local = self._sock.getsockname()
            local_text = f"{local[0]}:{local[1]}"
        except OSError:
            local_text = None
        return {
            "target": self.target,
            "local_address": local_text,
            "configured": self._configured,
            "sent": self.sent,
            "send_errors": self.send_errors,
            "received": self.received,
            "lost": self.lost,
            "late": self.late,
            "superseded": self.superseded,
            "bad_frames": self.bad_frames,
            "target_restarts": self.target_restarts,
            "timeouts": self.timeouts,
            "stale": self._stale >= self.stale_limit,
            "stale_reads": self._stale,
            "max_stale_reads": self.max_stale,
            "round_trip_ms": self.round_trip_ms,
            "round_trip_max_ms": self.round_trip_max_ms,
            "loop_delay_ticks": self.loop_delay_ticks,
            "model_loop_delay_ticks": self.bench.io.command_delay_ticks + self.bench.io.measurement_delay_ticks,
            "last_sequence": frame.sequence if frame is not None else None,
            "target_time_s": frame.target_time_s if frame is not None else None,
            "estop_ok": bool(di & DI_ESTOP_OK),
            "supply_on": bool(di & DI_SUPPLY_ON),
            "valve_enabled": bool(di & DI_VALVE_ENABLED),
            "watchdog_tripped": bool(di & DI_WATCHDOG_TRIPPED),
            "drive_enabled": bool(di & DI_DRIVE_ENABLED),
        }

    def __enter__(self) -> UdpBench:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- internals --------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise BenchIOError(f"I/O target {self.target}: the bench is closed")

    def _send(self, command_v: float, setpoint_mm: float, speed_mm_s: float, enables: int, answering: int = -1) -> None:
        """One command frame; ``answering``: the sequence of the sensor frame it answers."""
        seq = (self._seq + 1) % SEQUENCE_MODULUS
        data = pack_command_frame(CommandFrame(seq, command_v, setpoint_mm, speed_mm_s, enables))
        self._seq = seq
        self._answered[seq & (_RING - 1)] = answering
        self._sent_ns[seq & (_RING - 1)] = time.perf_counter_ns()
        try:
            self._sock.send(data)
        except OSError:  # e.g. the target's port is closed (ICMP) or the network is down
            self.send_errors += 1
        else:
            self.sent += 1

    def _wait(self, seconds: float) -> None:
        if seconds > 0:
            select.select([self._sock], [], [], seconds)

    def _drain(self) -> None:
        sock = self._sock
        for _ in range(_MAX_DRAIN):
            try:
                data = sock.recv(256)
            except BlockingIOError:
                return
            except ConnectionRefusedError:  # an ICMP from a target not (yet) listening
                continue
            try:
                frame = unpack_sensor_frame(data)
            except FrameError:
                self.bad_frames += 1
                continue
            self._accept(frame, time.perf_counter_ns())

    def _accept(self, frame: SensorFrame, recv_ns: int) -> None:
        self.received += 1
        newest = self._newest
        if newest is not None:
            gap = sequence_delta(frame.sequence, newest.sequence)
            if gap <= 0:
                if gap > -_RESTART_GAP:  # a late or duplicated frame: it was counted lost, or seen
                    self.late += 1
                    if gap < 0 and self.lost > 0:
                        self.lost -= 1
                    return
                self.target_restarts += 1
                self._prev_load_mm = None
                self._last_ack = None
            else:
                self.lost += gap - 1
            if not self._newest_used:
                self.superseded += 1
        self._newest = frame
        self._newest_used = False
        ack = frame.last_command_sequence
        if ack != self._last_ack:
            self._last_ack = ack
            age = sequence_delta(self._seq, ack)
            if 0 <= age < _RING:
                rtt_ms = (recv_ns - self._sent_ns[ack & (_RING - 1)]) * 1e-6
                self.round_trip_ms = rtt_ms
                if self.round_trip_max_ms is None or rtt_ms > self.round_trip_max_ms:
                    self.round_trip_max_ms = rtt_ms
                answered = self._answered[ack & (_RING - 1)]
                if answered >= 0:
                    self._loop_delays[self.acknowledged % _RING] = sequence_delta(frame.sequence, answered)
                    self.acknowledged += 1

    def _consume(self, frame: SensorFrame) -> None:
        cal = self._cal
        r = self._reading
        r[FORCE] = cal.force_n(frame.force_v)
        r[SPOOL] = cal.spool_v(frame.spool_v)
        r[PRESSURE_A] = cal.pressure_a_mpa(frame.pressure_a_v)
        r[PRESSURE_B] = cal.pressure_b_mpa(frame.pressure_b_v)
        load_mm = cal.load_position_mm(frame.load_counts)
        r[LOAD_POSITION] = load_mm
        r[TEST_POSITION] = cal.test_position_mm(frame.test_counts)
        previous = self._used
        if self._prev_load_mm is not None and previous is not None:
            ticks = sequence_delta(frame.sequence, previous.sequence)
            r[LOAD_VELOCITY] = (load_mm - self._prev_load_mm) / (ticks * self._period_s) if ticks > 0 else 0.0
        else:
            r[LOAD_VELOCITY] = 0.0
        self._prev_load_mm = load_mm
        self._used = frame
        self._newest_used = True
        self._stale = 0
        self.inputs_ok = bool(frame.digital_inputs & DI_ESTOP_OK)
