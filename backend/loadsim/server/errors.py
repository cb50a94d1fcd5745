"""Domain exceptions of the services; the API maps each class to one HTTP status."""

from __future__ import annotations

__all__ = ["Conflict", "NotFound", "Forbidden", "ServiceError"]


class ServiceError(Exception):
    """A request the service refuses, with a message for the user."""


class NotFound(ServiceError):
    """The thing asked for does not exist (404)."""


class Conflict(ServiceError):
    """The machine or the thing is not in a state that allows it (409)."""


class Forbidden(ServiceError):
    """The user may not do this to this thing (403)."""
