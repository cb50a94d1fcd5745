"""A small flight-simulator stand-in for the stream tests: a thread that sends virtual-load
frames (loadsim.runtime.external_load.FRAME) to a port on loopback at 1 kHz, then stops."""

from __future__ import annotations

import math
import socket
import threading
import time

from loadsim.runtime.external_load import FRAME, FRAME_MAGIC


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class StreamSender(threading.Thread):
    """Sends ``value(t_s)`` every ``period_s`` for ``duration_s``, each frame numbered (behind
    its schedule, it skips ahead rather than sending the missed frames at once); every
    ``repeat_every``-th frame is sent twice and, after it, the frame before it again (a
    duplicate and an out-of-order frame the receiver must drop)."""

    def __init__(self, port: int, value, duration_s: float, period_s: float = 0.001, repeat_every: int = 0):
        super().__init__(daemon=True)
        self.port, self.value, self.duration_s, self.period_s, self.repeat_every = port, value, duration_s, period_s, repeat_every
        self.sent = 0
        self._halt = threading.Event()

    def run(self) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
            start = time.monotonic()
            for sequence in range(1, 1 + math.ceil(self.duration_s / self.period_s)):
                if self._halt.is_set():
                    return
                t_s = sequence * self.period_s
                frame = FRAME.pack(FRAME_MAGIC, sequence, t_s, self.value(t_s))
                out.sendto(frame, ("127.0.0.1", self.port))
                self.sent += 1
                if self.repeat_every and sequence % self.repeat_every == 0:
                    out.sendto(frame, ("127.0.0.1", self.port))
                    out.sendto(FRAME.pack(FRAME_MAGIC, sequence - 1, t_s, 0.0), ("127.0.0.1", self.port))
                delay_s = start + t_s - time.monotonic()
                if delay_s > 0:
                    time.sleep(delay_s)
                elif delay_s < -10 * self.period_s:  # far behind (a stalled thread): go on from now, no burst
                    start -= delay_s

    def stop(self) -> None:
        self._halt.set()
        self.join(timeout=5)
