"""``loadsim stream-send``: send a stream load's frames to its UDP port on loopback, as a flight
simulator would, at a fixed rate until the duration is over (or Ctrl-C), then print one line."""

from __future__ import annotations

import argparse
from pathlib import Path

from loadsim.errors import ConfigError

__all__ = ["MAX_RATE_HZ", "register"]

#: The fastest frame rate the sender accepts (ten frames per 1 kHz tick).
MAX_RATE_HZ = 10_000.0


def register(sub, parser_class: type[argparse.ArgumentParser]) -> None:
    """Add ``stream-send`` to the ``loadsim`` sub-commands."""
    send = sub.add_parser(
        "stream-send",
        help="send a stream load's UDP frames on loopback (a flight-simulator stand-in) for a while, then stop",
        description="send frames (docs/virtual-loads.md) to a stream load's port on 127.0.0.1 at a fixed rate, "
        "each value an expression in t (s) or a CSV column replayed; stop after --duration-s and print a summary",
    )
    send.add_argument("--port", type=int, required=True, help="the stream load's UDP port (its virtual_load.port)")
    send.add_argument("--rate-hz", type=float, default=1000.0, help="frames per second (default 1000)")
    send.add_argument("--duration-s", type=float, help="how long to send (default: a replay's length; required otherwise)")
    value = send.add_mutually_exclusive_group(required=True)
    value.add_argument("--force-n", metavar="EXPR", help="the force in N as an expression in t, e.g. '400*sin(2*pi*2*t)'")
    value.add_argument("--condition", metavar="EXPR", help="the flight condition (for carries: condition) as an expression in t")
    value.add_argument("--replay", type=Path, metavar="FILE.csv", help="a CSV file's column against its time_s column")
    send.add_argument("--column", help="the --replay file's column to send (default: its one column other than time_s)")
    send.add_argument("--duplicate-every", type=int, default=0, metavar="N", help="send every Nth frame twice and the one before it again")
    send.add_argument("--json", action="store_true", help="print one JSON object")
    send.set_defaults(handler=stream_send)


def stream_send(args) -> tuple[dict, str]:
    """Send in the foreground; the summary of what was sent."""
    from loadsim.runtime.stream_sender import HOST, StreamSender, expression, replayed

    if not 1 <= args.port <= 65535:
        raise ConfigError(f"--port {args.port}: a UDP port is 1 to 65535")
    if not 0 < args.rate_hz <= MAX_RATE_HZ:
        raise ConfigError(f"--rate-hz {args.rate_hz:g}: above 0 and at most {MAX_RATE_HZ:g}")
    if args.duplicate_every < 0:
        raise ConfigError(f"--duplicate-every {args.duplicate_every}: 0 (none) or more")
    if args.column is not None and args.replay is None:
        raise ConfigError("--column goes with --replay")
    if args.replay is not None:
        value, length_s = replayed(args.replay, args.column)
        source = f"{args.replay.name}" + (f" column {args.column}" if args.column else "")
    else:
        option, text = ("--force-n", args.force_n) if args.force_n is not None else ("--condition", args.condition)
        value, length_s = expression(text, option), None
        source = f"{option} {text}"
    duration_s = args.duration_s if args.duration_s is not None else length_s
    if duration_s is None:
        raise ConfigError("--duration-s: needed with an expression (how long to send)")
    if not 0 < duration_s <= 86_400:
        raise ConfigError(f"--duration-s {duration_s:g}: above 0 and at most a day")
    sender = StreamSender(args.port, value, duration_s, period_s=1.0 / args.rate_hz, repeat_every=args.duplicate_every)
    interrupted = False
    try:
        sender.run()
    except KeyboardInterrupt:
        interrupted = True
    except (ArithmeticError, ValueError, TypeError) as exc:
        raise ConfigError(f"{source}: failed after {sender.sent} frames: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"sending to {HOST}:{args.port}: {exc.strerror or exc}") from None
    result = {
        "port": args.port,
        "rate_hz": args.rate_hz,
        "frames": sender.sent,
        "elapsed_s": sender.elapsed_s,
        "resyncs": sender.resyncs,
        "interrupted": interrupted,
    }
    ended = "interrupted" if interrupted else "done"
    text = (
        f"stream-send: {ended}, {sender.sent} frames ({source}) to {HOST}:{args.port} at {args.rate_hz:g} Hz "
        f"in {sender.elapsed_s:.3f} s, {sender.resyncs} resyncs after a stall"
    )
    return result, text
