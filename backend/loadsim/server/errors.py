"""Domain exceptions of the services; the API maps each class to one HTTP status, in one place."""

from __future__ import annotations

__all__ = ["Conflict", "Forbidden", "Invalid", "NotFound", "ServiceError", "Throttled", "Unauthenticated"]


class ServiceError(Exception):
    """A request the service refuses, with a message for the user."""


class NotFound(ServiceError):
    """The thing asked for does not exist (404)."""


class Conflict(ServiceError):
    """The machine or the thing is not in a state that allows it (409)."""


class Forbidden(ServiceError):
    """The user may not do this to this thing (403)."""


class Unauthenticated(ServiceError):
    """Wrong or missing credentials (401)."""


class Throttled(ServiceError):
    """Too many failed attempts from one address for one name; try again later (429)."""


class Invalid(ServiceError):
    """A value the service cannot use (422), at ``loc`` (as FastAPI's own errors name fields),
    with ``extra`` fields for the client (e.g. a saturation check's summary)."""

    def __init__(self, loc: list, message: str, kind: str = "value_error", **extra):
        super().__init__(message)
        self.loc, self.kind, self.extra = loc, kind, extra

    def detail(self) -> list[dict]:
        return [{"loc": self.loc, "msg": str(self), "type": self.kind, **self.extra}]
