"""Every request's context: its id (on its log records, echoed as ``X-Request-ID``), one
access-log line, the security headers of its response, and the 500 an unhandled exception
becomes (logged here, once, with its traceback).

A pure ASGI middleware: it never reads or buffers a body, so streamed responses stream.
Starlette's own handler for ``Exception`` would re-raise after answering, and the server
would log the traceback a second time; this one answers and stops there.
"""

from __future__ import annotations

import json
import logging
import time
import uuid

from loadsim.logs import REQUEST_ID

__all__ = ["RequestContext", "CONSOLE_CSP", "REPORT_CSP", "REQUEST_ID_HEADER"]

log = logging.getLogger("loadsim.api")

REQUEST_ID_HEADER = "X-Request-ID"
#: The console's pages: only their own scripts (plotly.js builds WebGL programs with
#: ``new Function``, hence ``'unsafe-eval'``), inline styles (plotly sets them), never framed.
CONSOLE_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-eval'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
    "connect-src 'self'; worker-src 'self' blob:; object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'"
)
#: A self-contained report: its inline plotly.js, script and style, nothing from anywhere else.
REPORT_CSP = (
    "default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval'; style-src 'unsafe-inline'; img-src data: blob:; "
    "font-src data:; worker-src blob:; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
)
_SECURITY_HEADERS = ((b"x-frame-options", b"DENY"), (b"x-content-type-options", b"nosniff"))


class RequestContext:
    """Wraps the application: request id, access log, security headers, last-resort 500."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        request_id = uuid.uuid4().hex[:16]
        token = REQUEST_ID.set(request_id)
        started = time.perf_counter()
        response: dict = {"status": None}

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                response["status"] = message["status"]
                headers = list(message.get("headers", []))
                names = {name.lower() for name, _ in headers}
                headers += [(name, value) for name, value in _SECURITY_HEADERS if name not in names]
                if b"content-security-policy" not in names:
                    headers.append((b"content-security-policy", CONSOLE_CSP.encode()))
                headers.append((REQUEST_ID_HEADER.lower().encode(), request_id.encode()))
                message = {**message, "headers": headers}
            await send(message)

        try:
            await self.app(scope, receive, send_with_headers if scope["type"] == "http" else send)
        except Exception:
            log.exception("unhandled exception in %s %s", scope.get("method", "WEBSOCKET"), scope["path"])
            if scope["type"] == "http" and response["status"] is None:
                body = {"detail": f"internal error (request {request_id}; the server's log has the details)", "request_id": request_id}
                await send_with_headers({"type": "http.response.start", "status": 500, "headers": [(b"content-type", b"application/json")]})
                await send({"type": "http.response.body", "body": json.dumps(body).encode()})
                response["status"] = 500
        finally:
            if scope["type"] == "http":
                elapsed_ms = (time.perf_counter() - started) * 1e3
                log.info("%s %s %s %.1f ms", scope["method"], scope["path"], response["status"], elapsed_ms)
            REQUEST_ID.reset(token)
