"""What a request must pass before its body is read: a body no larger than its endpoint
allows, a valid token or session cookie for an endpoint that needs one, and, for a
state-changing request authenticated by the session cookie, the console's own origin.

A pure ASGI middleware, so nothing is parsed (FastAPI reads and parses a body before any
dependency runs): a ``Content-Length`` over the limit is refused at once with 413; a
chunked body is counted as it arrives and cut at the limit with 413; an unauthenticated
body to an authenticated endpoint gets its 401 after one indexed lookup of the token.

Cross-site requests: a browser sends the session cookie with any same-site request (a form
on another port of the same host is same-site), so a state-changing request that comes
with the cookie (and no bearer token, which a page cannot make another site's browser send)
must carry an ``Origin``, or without one a ``Referer``, equal to the console's own origin
(the scheme and ``Host`` of the request) or one of the configured CORS origins; otherwise
403. The WebSocket applies the same rule (:func:`origin_allowed`) before it accepts.
"""

from __future__ import annotations

import json
from urllib.parse import urlsplit

import anyio
from starlette.requests import HTTPConnection
from starlette.routing import compile_path

from loadsim.api.deps import SESSION_COOKIE, bearer_token, token_from
from loadsim.server.accounts import token_user

__all__ = ["Gate", "MAX_BODY_BYTES", "DEFAULT_MAX_BODY_BYTES", "PUBLIC", "origin_allowed", "STATE_CHANGING"]

KIB, MIB = 1024, 1024 * 1024
DEFAULT_MAX_BODY_BYTES = 1 * MIB
#: Larger (or smaller) bodies by method and path template under the API prefix.
MAX_BODY_BYTES = {
    ("POST", "/auth/token"): 16 * KIB,
    ("POST", "/profiles"): 16 * MIB,  # a table profile of 240 001 points (60 s at 4 kHz) is about 8 MB of JSON
    ("PUT", "/profiles/{profile_id}"): 16 * MIB,
    ("POST", "/profiles/sample"): 16 * MIB,
    ("POST", "/profiles/check"): 16 * MIB,
    ("POST", "/runs"): 16 * MIB,
    ("POST", "/plans"): 16 * MIB,
    ("PUT", "/plans/{plan_id}"): 16 * MIB,
    ("POST", "/bench/config"): 2 * MIB,
}
#: The API's endpoints that need no user (every other one does; a unit test holds the two together).
PUBLIC = frozenset({("POST", "/auth/token")})
STATE_CHANGING = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def origin_allowed(connection: HTTPConnection, extra_origins: list[str]) -> bool:
    """The request's ``Origin`` (else its ``Referer``'s origin) is the console's own or a configured one."""
    origin = connection.headers.get("origin")
    if origin is None and (referer := connection.headers.get("referer")):
        parts = urlsplit(referer)
        origin = f"{parts.scheme}://{parts.netloc}"
    if not origin:
        return False
    scheme = "https" if connection.url.scheme in ("https", "wss") else "http"
    own = f"{scheme}://{connection.headers.get('host', '')}"
    return origin.lower() in {own.lower(), *(o.lower() for o in extra_origins)}


async def _answer(send, status: int, detail: str, headers: tuple = ()) -> None:
    body = json.dumps({"detail": detail}).encode()
    start_headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()), *headers]
    await send({"type": "http.response.start", "status": status, "headers": start_headers})
    await send({"type": "http.response.body", "body": body})


class Gate:
    """The checks above, in front of the FastAPI application (``prefix``: the API's)."""

    def __init__(self, app, prefix: str, cors_origins: list[str]):
        self.app = app
        self.prefix = prefix
        self.cors_origins = list(cors_origins)
        self._limits = [(method, compile_path(prefix + template)[0], max_bytes) for (method, template), max_bytes in MAX_BODY_BYTES.items()]
        self._public = [(method, compile_path(prefix + template)[0]) for method, template in PUBLIC]

    def _rules(self, method: str, path: str) -> tuple[int, bool]:
        """The body limit of the endpoint at ``path``, and whether it needs a user."""
        max_bytes = next((n for m, pattern, n in self._limits if m == method and pattern.match(path)), DEFAULT_MAX_BODY_BYTES)
        public = not path.startswith(self.prefix + "/") or any(m == method and pattern.match(path) for m, pattern in self._public)
        return max_bytes, not public

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        connection = HTTPConnection(scope)
        max_bytes, needs_user = self._rules(scope["method"], scope["path"])
        length_text = connection.headers.get("content-length")
        try:
            length = int(length_text) if length_text is not None else None
        except ValueError:
            await _answer(send, 400, f"Content-Length {length_text!r} is not a number")
            return
        if length is not None and length > max_bytes:
            await _answer(send, 413, f"the body is {length} bytes; this endpoint takes at most {max_bytes}")
            return
        has_body = bool(length) or "transfer-encoding" in connection.headers
        if needs_user and has_body and not await anyio.to_thread.run_sync(self._authenticated, scope, connection):
            await _answer(send, 401, "not authenticated", ((b"www-authenticate", b"Bearer"),))
            return
        # Checked: what comes with the cookie, or from a page (a login form), unless it has a bearer token.
        from_browser = SESSION_COOKIE in connection.cookies or "origin" in connection.headers
        cross_site_checked = scope["method"] in STATE_CHANGING and from_browser and bearer_token(connection) is None
        if cross_site_checked and not origin_allowed(connection, self.cors_origins):
            seen = connection.headers.get("origin") or connection.headers.get("referer") or "none"
            await _answer(send, 403, f"cross-site request refused: origin {seen} is not this console's")
            return
        await self._capped(scope, receive, send, max_bytes)

    @staticmethod
    def _authenticated(scope, connection: HTTPConnection) -> bool:
        with scope["app"].state.loadsim.sessions() as session:
            return token_user(session, token_from(connection)) is not None  # a password change has a body too

    async def _capped(self, scope, receive, send, max_bytes: int) -> None:
        """Run the app on a body cut at ``max_bytes``: past it, 413, and the app sees a disconnect."""
        received = 0
        refused = False
        started = False

        async def counting_receive():
            nonlocal received, refused
            message = await receive()
            if message["type"] == "http.request" and not refused:
                received += len(message.get("body", b""))
                if received > max_bytes:
                    refused = True
                    if not started:
                        await _answer(send, 413, f"the body is over {max_bytes} bytes, the most this endpoint takes")
                    return {"type": "http.disconnect"}
            return message

        async def guarded_send(message):
            nonlocal started
            if refused:
                return  # the 413 has been sent; what the interrupted app answers goes nowhere
            started = True
            await send(message)

        await self.app(scope, counting_receive, guarded_send)
