"""The worker's local command channel: JSON lines over a Unix-domain socket.

Request ``{"id": 1, "command": "start", "args": {...}}``; answer ``{"id": 1, "ok": true,
"result": {...}}``, ``{"id": 1, "ok": false, "error": "why"}`` for a refusal, or with
``"internal": true`` added for a bug in the worker (its log has the traceback). The server
side never blocks: it is polled between ticks.
"""

from __future__ import annotations

import json
import os
import selectors
import socket
from collections.abc import Callable
from pathlib import Path

__all__ = ["CommandServer", "WorkerClient", "ChannelError", "WorkerInternalError", "MAX_LINE_BYTES"]

#: The longest command line (a run whose profile holds the largest table fits).
MAX_LINE_BYTES = 16 * 1024 * 1024


class ChannelError(RuntimeError):
    """The worker refused a command or could not be reached."""


class WorkerInternalError(RuntimeError):
    """A command failed on a bug in the worker, not on a refusal (the worker logged it)."""


class CommandServer:
    """Accepts clients and answers their requests when polled."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.exists():
            self.path.unlink()
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.bind(str(self.path))
        os.chmod(self.path, 0o600)
        self._sock.listen(8)
        self._sock.setblocking(False)
        self._selector = selectors.DefaultSelector()
        self._selector.register(self._sock, selectors.EVENT_READ)
        self._buffers: dict[socket.socket, bytearray] = {}

    def poll(self, handle: Callable[[socket.socket, str, dict], dict], on_close: Callable[[socket.socket], None]) -> None:
        """Answer every complete request waiting now; ``handle`` raises to refuse."""
        for key, _ in self._selector.select(timeout=0):
            sock = key.fileobj
            if sock is self._sock:
                conn, _ = self._sock.accept()
                conn.setblocking(False)
                self._selector.register(conn, selectors.EVENT_READ)
                self._buffers[conn] = bytearray()
                continue
            try:
                data = sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                data = b""
            if not data:
                self._drop(sock, on_close)
                continue
            buffer = self._buffers[sock]
            buffer += data
            if len(buffer) > MAX_LINE_BYTES:
                self._drop(sock, on_close)
                continue
            while b"\n" in buffer:
                line, _, rest = bytes(buffer).partition(b"\n")
                buffer[:] = rest
                self._answer(sock, line, handle)

    def _answer(self, sock: socket.socket, line: bytes, handle) -> None:
        request_id = None
        try:
            request = json.loads(line)
            request_id = request.get("id")
            result = handle(sock, str(request["command"]), dict(request.get("args") or {}))
            answer = {"id": request_id, "ok": True, "result": result}
        except WorkerInternalError as exc:
            answer = {"id": request_id, "ok": False, "error": str(exc), "internal": True}
        except Exception as exc:
            answer = {"id": request_id, "ok": False, "error": str(exc) or exc.__class__.__name__}
        try:
            sock.setblocking(True)
            sock.settimeout(0.05)
            sock.sendall(json.dumps(answer).encode() + b"\n")
        except OSError:
            pass
        finally:
            sock.setblocking(False)

    def _drop(self, sock: socket.socket, on_close) -> None:
        self._selector.unregister(sock)
        self._buffers.pop(sock, None)
        sock.close()
        on_close(sock)

    def close(self) -> None:
        for sock in list(self._buffers):
            sock.close()
        self._selector.close()
        self._sock.close()
        self.path.unlink(missing_ok=True)


class WorkerClient:
    """A blocking client: ``request("status")``; raises ChannelError on a refusal,
    WorkerInternalError on a bug in the worker."""

    def __init__(self, path: str | Path, timeout_s: float = 5.0):
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.settimeout(timeout_s)
        try:
            self._sock.connect(str(path))
        except OSError as exc:
            raise ChannelError(f"cannot reach the worker at {path}: {exc.strerror or exc}") from None
        self._file = self._sock.makefile("rb")
        self._next_id = 0

    def request(self, command: str, **args) -> dict:
        self._next_id += 1
        message = {"id": self._next_id, "command": command, "args": args}
        try:
            self._sock.sendall(json.dumps(message).encode() + b"\n")
            line = self._file.readline()
        except OSError as exc:
            raise ChannelError(f"worker channel: {exc}") from None
        if not line:
            raise ChannelError("the worker closed the channel")
        answer = json.loads(line)
        if not answer.get("ok"):
            if answer.get("internal"):
                raise WorkerInternalError(f"internal error in the worker: {answer.get('error')}")
            raise ChannelError(answer.get("error", "refused"))
        return answer["result"]

    def close(self) -> None:
        self._file.close()
        self._sock.close()
