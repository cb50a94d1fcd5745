"""A stand-in for a flight simulator: a stream load's frames (:data:`~loadsim.runtime.external_load.FRAME`)
sent over UDP to its port on loopback at a fixed rate for a given time, then it stops.

``loadsim stream-send`` runs it in the foreground (:mod:`loadsim.cli.stream_send`); the tests run
it as a thread. The value sent is a function of the sender's time: an expression in ``t``
(:func:`expression`) or a CSV column replayed (:func:`replayed`).
"""

from __future__ import annotations

import ast
import math
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from loadsim.errors import ConfigError
from loadsim.runtime.external_load import FRAME, FRAME_MAGIC

__all__ = ["HOST", "StreamSender", "expression", "replayed"]

#: Where the frames go: a stream load listens on 127.0.0.1 only.
HOST = "127.0.0.1"
_NAMES = {"t", "pi", "e", "tau"}
_FUNCTIONS = {name: getattr(math, name) for name in ("sin", "cos", "tan", "exp", "log", "sqrt", "floor", "ceil")}
_FUNCTIONS.update(abs=abs, min=min, max=max)
#: The syntax an expression may use besides numbers, names and calls.
_NODES = (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Load, ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.Mod, ast.USub, ast.UAdd)


class StreamSender(threading.Thread):
    """Sends ``value(t_s)`` every ``period_s`` for ``duration_s`` to ``port``, the frames numbered
    from 1 and stamped with ``t_s`` (behind its schedule by over 10 periods, a stalled sender
    goes on from now rather than sending the missed frames in a burst: ``resyncs`` counts it);
    every ``repeat_every``-th frame is sent twice and, after it, the frame before it again (a
    duplicate and an out-of-order frame, for the receiver to drop). :meth:`run` in the caller's
    thread sends in the foreground; :meth:`start` in a thread of its own."""

    def __init__(self, port: int, value: Callable[[float], float], duration_s: float, period_s: float = 0.001, repeat_every: int = 0):
        super().__init__(daemon=True)
        self.port, self.value, self.duration_s, self.period_s, self.repeat_every = port, value, duration_s, period_s, repeat_every
        self.sent = self.resyncs = 0
        self.elapsed_s = 0.0
        self._halt = threading.Event()

    def run(self) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as out:
            target = (HOST, self.port)
            start = time.monotonic()
            try:
                for sequence in range(1, 1 + math.ceil(self.duration_s / self.period_s - 1e-9)):
                    if self._halt.is_set():
                        return
                    t_s = sequence * self.period_s
                    frame = FRAME.pack(FRAME_MAGIC, sequence, t_s, self.value(t_s))
                    out.sendto(frame, target)
                    self.sent += 1
                    if self.repeat_every and sequence % self.repeat_every == 0:
                        out.sendto(frame, target)
                        out.sendto(FRAME.pack(FRAME_MAGIC, sequence - 1, t_s, 0.0), target)
                    delay_s = start + t_s - time.monotonic()
                    if delay_s > 0:
                        time.sleep(delay_s)
                    elif delay_s < -10 * self.period_s:
                        start -= delay_s
                        self.resyncs += 1
            finally:
                self.elapsed_s = time.monotonic() - start

    def stop(self) -> None:
        """Stop sending (from another thread) and wait for the thread to end."""
        self._halt.set()
        if self.is_alive():
            self.join(timeout=5)


def expression(text: str, option: str = "expression") -> Callable[[float], float]:
    """``text``, an arithmetic expression in the time ``t`` in s (numbers, + - * / ** %, pi, e,
    tau, and sin cos tan exp log sqrt floor ceil abs min max), as a function of ``t``;
    :class:`ConfigError` naming ``option`` for anything else or a value that is not finite at t = 0."""
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ConfigError(f"{option}: {text!r} is not an expression ({exc.msg})") from None
    for node in ast.walk(tree):
        allowed = isinstance(node, _NODES)
        allowed |= isinstance(node, ast.Constant) and type(node.value) in (int, float)
        allowed |= isinstance(node, ast.Name) and (node.id in _NAMES or node.id in _FUNCTIONS)
        allowed |= isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _FUNCTIONS and not node.keywords
        if not allowed:
            shown = ast.get_source_segment(text.strip(), node) or type(node).__name__
            raise ConfigError(f"{option}: {shown!r} is not allowed; use t, numbers, + - * / ** %, pi, e and {', '.join(_FUNCTIONS)}")
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant):
            node.value = float(node.value)  # so that 9 ** 9 ** 9 overflows at once, not in a long integer power
    scope = {"__builtins__": {}, "pi": math.pi, "e": math.e, "tau": math.tau, **_FUNCTIONS}
    code = compile(tree, option, "eval")

    def function(t_s: float) -> float:
        return float(eval(code, scope, {"t": t_s}))  # only the names and calls checked above

    _finite(function, 0.0, option)
    return function


def _finite(function: Callable[[float], float], t_s: float, option: str) -> None:
    try:
        value = float(function(t_s))
    except (ArithmeticError, ValueError, TypeError) as exc:
        raise ConfigError(f"{option}: fails at t = {t_s:g} s: {exc}") from None
    if not math.isfinite(value):
        raise ConfigError(f"{option}: is {value} at t = {t_s:g} s")


def replayed(path: Path, column: str | None = None) -> tuple[Callable[[float], float], float]:
    """A CSV file's ``column`` against its ``time_s`` column (a header row of names, e.g. a
    record written by ``loadsim run --out``), interpolated linearly and held at its ends, and
    the file's last time in s (the replay's length); ``column`` defaults to the one column
    other than ``time_s``. :class:`ConfigError` for a file that cannot be used."""
    option = "--replay"
    try:
        with path.open(encoding="utf-8") as handle:
            header = [name.strip() for name in handle.readline().split(",")]
            table = np.loadtxt(handle, delimiter=",", ndmin=2)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{option} {path}: {getattr(exc, 'strerror', None) or exc}") from None
    if "time_s" not in header:
        raise ConfigError(f"{option} {path.name}: no time_s column in its header")
    others = [name for name in header if name != "time_s"]
    if column is None and len(others) != 1:
        raise ConfigError(f"{option} {path.name}: name the column to send with --column (one of {', '.join(others)})")
    column = column or others[0]
    if column not in others:
        raise ConfigError(f"--column {column!r}: {path.name} has {', '.join(others)}")
    if table.shape[0] < 2 or table.shape[1] != len(header):
        raise ConfigError(f"{option} {path.name}: needs at least two rows of {len(header)} columns")
    time_s, values = table[:, header.index("time_s")], table[:, header.index(column)]
    if not (np.all(np.isfinite(time_s)) and np.all(np.diff(time_s) > 0)):
        raise ConfigError(f"{option} {path.name}: time_s must be finite and increasing")
    if not np.all(np.isfinite(values)):
        raise ConfigError(f"{option} {path.name}: {column} has values that are not finite")
    return (lambda t_s: float(np.interp(t_s, time_s, values))), float(time_s[-1])
