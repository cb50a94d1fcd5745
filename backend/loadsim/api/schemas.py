"""Shared helpers of the API's responses."""

from __future__ import annotations

from fastapi import HTTPException

__all__ = ["unprocessable"]


def unprocessable(loc: list, message: str) -> HTTPException:
    """A 422 naming the field (``loc``, as FastAPI's own errors do) and the reason."""
    return HTTPException(422, [{"loc": loc, "msg": message, "type": "value_error"}])
