"""A supervisor's heartbeats from a process of their own: ``python -m loadsim.runtime.heartbeat``.

The API process starts it with a pipe on stdin and writes a byte into it every heartbeat
period. It sends the worker a heartbeat every period for as long as the API has written
within ``stall_s``: a request holding the API's GIL for a while (parsing a large body,
sampling a long profile) cannot hold the heartbeats back, but a hung API stops them. It
exits when the pipe closes (the API has exited or died); the worker then notices the
silence and unloads. It imports nothing but the command channel, so it starts in a moment.
"""

from __future__ import annotations

import argparse
import os
import select
import sys
import time
from pathlib import Path

from loadsim.runtime.channel import ChannelError, WorkerClient

__all__ = ["beat", "STALL_S"]

#: How long the API may be silent before its heartbeats stop (the worker trips 1 s later).
STALL_S = 5.0


def beat(socket_path: Path, period_s: float, stall_s: float = STALL_S, pipe_fd: int = 0) -> None:
    """Heartbeats to the worker at ``socket_path`` until ``pipe_fd`` reaches its end."""
    client: WorkerClient | None = None
    heard = time.monotonic()
    due = heard
    while True:
        readable, _, _ = select.select([pipe_fd], [], [], max(due - time.monotonic(), 0.0))
        if readable:
            if not os.read(pipe_fd, 4096):
                break  # the API is gone
            heard = time.monotonic()
            continue
        due = time.monotonic() + period_s
        if time.monotonic() - heard > stall_s:
            continue  # the API has stopped: let the worker notice
        try:
            if client is None:
                client = WorkerClient(socket_path, timeout_s=max(5 * period_s, 1.0))
                client.request("hello", supervisor=True)
            client.request("heartbeat")
        except ChannelError:  # the worker is being replaced: reconnect next period
            if client is not None:
                client.close()
            client = None
    if client is not None:
        client.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m loadsim.runtime.heartbeat", description=__doc__.splitlines()[0])
    parser.add_argument("--socket", type=Path, required=True, help="the worker's command socket")
    parser.add_argument("--period-s", type=float, required=True, help="heartbeat period (s)")
    parser.add_argument("--stall-s", type=float, default=STALL_S, help="stop beating after the API is silent this long (s)")
    args = parser.parse_args(argv)
    beat(args.socket, args.period_s, args.stall_s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
