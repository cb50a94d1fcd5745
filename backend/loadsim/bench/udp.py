"""The networked bench: the console's side of a real-time I/O target that speaks UDP frames.

The target samples its inputs and sends one sensor frame per control period; the console
answers with one command frame per period (format in :mod:`loadsim.bench.frames`). The
target is the clock: :meth:`UdpBench.read` waits (briefly) for the sensor frame newer than
the one it returned last, so a worker loop that reads, steps its controller and writes runs
in step with the target's sampling. A period without a new frame reuses the last values and
counts toward ``stale``; an interlock trips on that, and the target's own watchdog nulls
the valve 20 ms after the last command whatever the console does.

Counters (in :meth:`UdpBench.status`): ``lost`` counts sensor frames the target sent that
never arrived (sequence gaps), ``timeouts`` counts reads that found no new frame within the
read timeout, ``superseded`` counts frames that arrived but were replaced by a newer one
before a read took them.

Nothing on the tick path allocates: a read receives each datagram into a preallocated buffer
(``recv_into``) and one compiled call per datagram (:func:`receive`) decodes it
(:mod:`loadsim.bench.frame_codec`) and keeps the counters in a record; another (:func:`take`)
converts the newest frame into the caller's reading; a write encodes the command into a
preallocated send buffer (:func:`encode`) and sends it. The compiled functions work on the
bench's arrays bound once in a :class:`UdpLink`.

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

from loadsim.bench import frame_codec as codec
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
    SensorFrame,
    pack_error,
    sensor_frame,
    sequence_delta,
)
from loadsim.compiled import entry, njit, structref, types
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig
from loadsim.physics.sensors import LOAD_POSITION, LOAD_VELOCITY, READING_SIZE, READINGS

__all__ = ["UdpBench", "BenchIOError", "parse_target", "probe_target"]

#: Round trips are measured for the last this many commands (a power of two).
_RING = 256
#: A sensor frame this many sequence numbers behind the newest means the target restarted.
_RESTART_GAP = 1000
#: configure() re-sends its command this often while it waits for the target.
_CONFIGURE_RESEND_S = 0.01
#: One read drains at most this many datagrams (the receive buffer after a long stall).
_MAX_DRAIN = 100_000
#: The receive buffer: longer datagrams are cut to this and refused for their size.
_RX_BYTES = 256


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


# --- the compiled link: what read and write do per datagram, on preallocated arrays ----
#: The link's counters and flags, one record (see UdpBench's counters).
LINK_STATE = np.dtype(
    [
        ("received", np.int64),
        ("lost", np.int64),
        ("late", np.int64),
        ("superseded", np.int64),
        ("bad_frames", np.int64),
        ("target_restarts", np.int64),
        ("timeouts", np.int64),
        ("stale", np.int64),  # reads in a row without a new frame
        ("max_stale", np.int64),
        ("have_newest", np.bool_),  # a sensor frame has been accepted (``newest``)
        ("newest_used", np.bool_),  # ... and a read has taken it
        ("have_used", np.bool_),  # a read has taken a frame (``used``)
        ("prev_load_valid", np.bool_),  # the load position of the used frame gives a velocity
        ("prev_load_mm", np.float64),
        ("last_ack", np.int64),  # last_command_sequence of the newest frame (-1: none)
        ("seq", np.int64),  # the last command's sequence
        ("acknowledged", np.int64),
        ("round_trip_ms", np.float64),  # NaN: none yet
        ("round_trip_max_ms", np.float64),
        ("inputs_ok", np.bool_),
        ("period_s", np.float64),
    ]
)


@structref.register
class UdpLinkType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class UdpLink(structref.StructRefProxy):
    """A UdpBench's arrays, bound once (:func:`bind`) so that a compiled call converts one object."""


structref.define_proxy(
    UdpLink,
    UdpLinkType,
    [
        "state",  # the LINK_STATE record
        "rx",  # the receive buffer (uint8)
        "tx",  # the send buffer (uint8, one command frame)
        "frame",  # the fields of the datagram just decoded
        "newest",  # the fields of the newest sensor frame
        "used",  # the fields of the frame the last read took
        "sent_ns",  # per command (ring): when it was sent
        "answered",  # per command (ring): the sensor frame it answered (-1: none)
        "loop_delays",  # ring of the last acknowledgements' delays, ticks
        "cal",  # codec.calibration_array of the bench
        "reading",  # the reading in working units
        "out",  # the caller's reading array, a copy of ``reading`` after each read
    ],
)


@njit(cache=True)
def bind(state, rx, tx, frame, newest, used, sent_ns, answered, loop_delays, cal, reading, out):
    """The :class:`UdpLink` of these arrays (shared, not copied)."""
    return UdpLink(state, rx, tx, frame, newest, used, sent_ns, answered, loop_delays, cal, reading, out)


@njit(cache=True)
def receive(a, nbytes, recv_ns):
    """The datagram of ``nbytes`` in the receive buffer, received at ``recv_ns``: decoded, its
    sequence checked against the newest (lost, late, a restarted target), its acknowledgement
    timed; the decoder's code (not OK: counted as a bad frame and dropped)."""
    st = a.state[0]
    frame = a.frame
    code = codec.decode_sensor(a.rx, nbytes, frame)
    if code != codec.OK:
        st.bad_frames += 1
        return code
    st.received += 1
    sequence = np.int64(frame[codec.S_SEQUENCE])
    if st.have_newest:
        gap = sequence_delta(sequence, np.int64(a.newest[codec.S_SEQUENCE]))
        if gap <= 0:
            if gap > -_RESTART_GAP:  # a late or duplicated frame: it was counted lost, or seen
                st.late += 1
                if gap < 0 and st.lost > 0:
                    st.lost -= 1
                return codec.OK
            st.target_restarts += 1
            st.prev_load_valid = False
            st.last_ack = -1
        else:
            st.lost += gap - 1
        if not st.newest_used:
            st.superseded += 1
    a.newest[:] = frame
    st.have_newest = True
    st.newest_used = False
    ack = np.int64(frame[codec.S_LAST_COMMAND_SEQUENCE])
    if ack != st.last_ack:
        st.last_ack = ack
        age = sequence_delta(st.seq, ack)
        if 0 <= age < _RING:
            slot = ack & (_RING - 1)
            rtt_ms = (recv_ns - a.sent_ns[slot]) * 1e-6
            st.round_trip_ms = rtt_ms
            if not rtt_ms <= st.round_trip_max_ms:  # (NaN before the first)
                st.round_trip_max_ms = rtt_ms
            answered = a.answered[slot]
            if answered >= 0:
                a.loop_delays[st.acknowledged % _RING] = sequence_delta(sequence, answered)
                st.acknowledged += 1
    return codec.OK


@njit(cache=True)
def take(a):
    """The newest frame, if no read has taken it yet, in working units into the reading and
    the caller's (the load velocity from the previous frame taken); whether there was one."""
    st = a.state[0]
    if not st.have_newest or st.newest_used:
        return False
    frame, r = a.newest, a.reading
    codec.to_working(frame, a.cal, r)
    load_mm = r[LOAD_POSITION]
    if st.prev_load_valid and st.have_used:
        ticks = sequence_delta(np.int64(frame[codec.S_SEQUENCE]), np.int64(a.used[codec.S_SEQUENCE]))
        r[LOAD_VELOCITY] = (load_mm - st.prev_load_mm) / (ticks * st.period_s) if ticks > 0 else 0.0
    else:
        r[LOAD_VELOCITY] = 0.0
    st.prev_load_mm = load_mm
    st.prev_load_valid = True
    a.used[:] = frame
    st.have_used = True
    st.newest_used = True
    st.stale = 0
    st.inputs_ok = (np.int64(frame[codec.S_DIGITAL_INPUTS]) & DI_ESTOP_OK) != 0
    a.out[:] = r
    return True


@njit(cache=True)
def stale_read(a):
    """A read without a new frame: the last reading again into the caller's, counted; False if
    no frame was ever received."""
    st = a.state[0]
    if not st.have_newest:
        return False
    st.timeouts += 1
    st.stale += 1
    st.max_stale = max(st.max_stale, st.stale)
    a.out[:] = a.reading
    return True


@njit(cache=True)
def encode(a, command_v, setpoint_mm, speed_mm_s, enables, answer, now_ns):
    """The next command frame into the send buffer, its send time ``now_ns`` and (with
    ``answer``) the sensor frame it answers noted; the encoder's code (not OK: nothing changed)."""
    st = a.state[0]
    sequence = (st.seq + 1) % SEQUENCE_MODULUS
    code = codec.encode_command(sequence, command_v, setpoint_mm, speed_mm_s, enables, a.tx)
    if code != codec.OK:
        return code
    st.seq = sequence
    slot = sequence & (_RING - 1)
    a.answered[slot] = np.int64(a.used[codec.S_SEQUENCE]) if answer and st.have_used else -1
    a.sent_ns[slot] = now_ns
    return codec.OK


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
        self._poll = select.poll()
        self._poll.register(self._sock, select.POLLIN)
        self._closed = False
        self._configured = False
        self._safe = True
        self._idle_enables = EN_DRIVE  # what safe() and close() leave on: the drive, holding
        self._setpoint_mm = 0.0
        self.sent = 0
        self.send_errors = 0
        # Everything a read or a write touches, preallocated; the compiled link works on it.
        self._reading = np.zeros(READING_SIZE)
        self._reading[READINGS:] = np.nan  # a real bench has no noise-free truth
        self._state = np.zeros(1, dtype=LINK_STATE)
        self._st = self._state[0]
        self._st["last_ack"] = -1
        self._st["round_trip_ms"] = self._st["round_trip_max_ms"] = np.nan
        self._st["period_s"] = self._period_s
        self._rx = np.zeros(_RX_BYTES, dtype=np.uint8)
        self._tx = np.zeros(codec.COMMAND_FRAME_SIZE, dtype=np.uint8)
        self._newest = np.zeros(codec.SENSOR_FIELDS)
        self._used = np.zeros(codec.SENSOR_FIELDS)
        self._loop_delays = np.zeros(_RING, dtype=np.int64)
        self._arrays = (
            self._state,
            self._rx,
            self._tx,
            np.zeros(codec.SENSOR_FIELDS),  # the datagram just decoded
            self._newest,
            self._used,
            np.zeros(_RING, dtype=np.int64),  # per command: when it was sent
            np.full(_RING, -1, dtype=np.int64),  # per command: the sensor frame it answered (-1: none)
            self._loop_delays,
            codec.calibration_array(bench.calibration),
            self._reading,
        )
        self._link = link = bind(*self._arrays, self._reading)
        self._out = self._reading
        self._receive = entry(receive, link, 0, 0)
        self._take = entry(take, link)
        self._stale_read = entry(stale_read, link)
        self._encode = entry(encode, link, 0.0, 0.0, 0.0, 0, True, 0)

    # --- properties -------------------------------------------------------------------
    @property
    def stale(self) -> bool:
        """True once ``stale_limit`` reads in a row found no new sensor frame: the I/O is
        lost (an interlock trips on it); False again with the next frame."""
        return bool(self._st["stale"] >= self.stale_limit)

    @property
    def stale_reads(self) -> int:
        """Consecutive reads that found no new sensor frame (0 while frames arrive)."""
        return int(self._st["stale"])

    @property
    def inputs_ok(self) -> bool:
        """The emergency-stop chain of the last frame read is closed (False before any)."""
        return bool(self._st["inputs_ok"])

    @property
    def acknowledged(self) -> int:
        """Commands acknowledged by a sensor frame (their loop delays measured)."""
        return int(self._st["acknowledged"])

    @property
    def round_trip_ms(self) -> float | None:
        """From sending the newest acknowledged command to the frame acknowledging it (None before any)."""
        return _number(self._st["round_trip_ms"])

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
        return sensor_frame(self._used) if self._st["have_used"] else None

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
            self._send(0.0, self._setpoint_mm, 0.0, 0, answer=True)
        if not delays:
            raise BenchIOError(f"I/O target {self.target} acknowledged none of {commands} commands")
        delays.sort()
        return {
            "target": self.target,
            "period_s": self._period_s,
            "commands": commands,
            "acknowledged": len(delays),
            "lost": int(self._st["lost"]),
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
                first = int(self._st["seq"]) if first is None else first
                next_send = now + _CONFIGURE_RESEND_S
            self._wait(min(deadline, next_send) - now)
            self._drain()
            st = self._st
            if st["have_newest"] and sequence_delta(int(self._newest[codec.S_LAST_COMMAND_SEQUENCE]), first) >= 0:
                st["prev_load_valid"] = False
                st["newest_used"] = False
                self._take(self._link)
                return
        raise BenchIOError(
            f"I/O target {self.target} did not answer within {self._connect_timeout_s:g} s "
            f"({self.sent} command frames sent, {int(self._st['received'])} sensor frames received)"
        )

    def read(self) -> np.ndarray:
        """The newest sensor frame in working units, waiting at most the read timeout for
        one newer than the last; without one the last values are reused and ``stale_reads`` grows.
        The array is the bench's own, overwritten by the next read."""
        return self.read_into(self._reading)

    def read_into(self, out: np.ndarray) -> np.ndarray:
        """:meth:`read` into ``out`` (a C-contiguous float64 array of READING_SIZE), decoded and
        converted by compiled code from the preallocated receive buffer. ``out`` is bound to the
        bench until another array is given (the worker gives the tick's reading every period), so
        a read converts no array and allocates nothing that outlives the call."""
        if out is not self._out:
            self._bind_out(out)
        self._check_open()
        self._drain()
        link = self._link
        if self._take(link):
            return out
        deadline = time.perf_counter_ns() + self._read_timeout_ns
        while (remaining := deadline - time.perf_counter_ns()) > 0:
            self._wait(remaining * 1e-9)
            self._drain()
            if self._take(link):
                return out
        if not self._stale_read(link):
            raise BenchIOError(f"I/O target {self.target}: no sensor frame received yet (configure first)")
        return out

    def write(self, command_v: float, setpoint_mm: float, setpoint_speed_mm_s: float, valve_enabled: bool) -> None:
        """One command frame; the valve stays off after :meth:`safe` until the next configure."""
        self._check_open()
        valve = bool(valve_enabled) and not self._safe
        enables = EN_DRIVE | (EN_SUPPLY if self._configured else 0) | (EN_VALVE if valve else 0)
        self._setpoint_mm = setpoint_mm
        self._send(command_v if valve else 0.0, setpoint_mm, setpoint_speed_mm_s, enables, answer=True)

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
        frame = self.last_frame
        di = frame.digital_inputs if frame is not None else 0
        st = self._st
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
            **{key: int(st[key]) for key in ("received", "lost", "late", "superseded", "bad_frames", "target_restarts", "timeouts")},
            "stale": self.stale,
            "stale_reads": self.stale_reads,
            "max_stale_reads": int(st["max_stale"]),
            "round_trip_ms": self.round_trip_ms,
            "round_trip_max_ms": _number(st["round_trip_max_ms"]),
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
    def _bind_out(self, out: np.ndarray) -> None:
        same_type = isinstance(out, np.ndarray) and take.typeof_pyval(out) == take.typeof_pyval(self._reading)
        if not (same_type and out.shape == (READING_SIZE,)):
            raise ValueError(f"read_into: out must be a writable C-contiguous float64 array of {READING_SIZE} values")
        self._link = bind(*self._arrays, out)  # the same type: the entries stay valid
        self._out = out

    def _check_open(self) -> None:
        if self._closed:
            raise BenchIOError(f"I/O target {self.target}: the bench is closed")

    def _send(self, command_v: float, setpoint_mm: float, speed_mm_s: float, enables: int, answer: bool = False) -> None:
        """One command frame from the send buffer; with ``answer`` it answers the frame last read."""
        code = self._encode(self._link, float(command_v), float(setpoint_mm), float(speed_mm_s), enables, answer, time.perf_counter_ns())
        if code:
            sequence = (int(self._st["seq"]) + 1) % SEQUENCE_MODULUS
            raise pack_error(CommandFrame(sequence, command_v, setpoint_mm, speed_mm_s, enables), code)
        try:
            self._sock.send(self._tx)
        except OSError:  # e.g. the target's port is closed (ICMP) or the network is down
            self.send_errors += 1
        else:
            self.sent += 1

    def _wait(self, seconds: float) -> None:
        if seconds > 0:
            select.select([self._sock], [], [], seconds)

    def _drain(self) -> None:
        """Every datagram waiting, each through :func:`receive`. After one, a poll (about half
        the cost of a receive that fails, whose exception is the rest) says whether more wait."""
        sock, rx, receive, link, clock, waiting = self._sock, self._rx, self._receive, self._link, time.perf_counter_ns, self._poll.poll
        for _ in range(_MAX_DRAIN):
            try:
                nbytes = sock.recv_into(rx)
            except BlockingIOError:
                return
            except ConnectionRefusedError:  # an ICMP from a target not (yet) listening
                continue
            receive(link, nbytes, clock())
            if not waiting(0):
                return


def _number(value) -> float | None:
    """A NaN-for-none figure as a float or None."""
    return None if math.isnan(value) else float(value)
